//! Figures and the summary of a mission directory (placeholder until the drawing lands).

pub fn draw(_dir: &std::path::Path) -> Result<(), String> {
    Ok(())
}
