//! A mission's progress, round by round: a bar with an estimate of the time left when
//! stderr is a terminal, a log line per round otherwise.

use agent::mission_loop::Progress;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;

pub struct Rounds {
    bar: Option<ProgressBar>,
}

impl Rounds {
    pub fn new() -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
            if let Ok(style) = ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] round {pos}/{len}, {msg} (about {eta} left)",
            ) {
                bar.set_style(style.progress_chars("=> "));
            }
            bar
        });
        Self { bar }
    }

    /// A round has been decided.
    pub fn show(&self, p: Progress) {
        let msg = format!(
            "window from t = {:.1} s, {} live agents, min RSI {:.3}",
            p.t, p.live, p.min_rsi
        );
        match &self.bar {
            Some(bar) => {
                bar.set_length(u64::from(p.rounds));
                bar.set_position(u64::from(p.round) + 1);
                bar.set_message(msg);
            }
            None => tracing::info!("round {:>2}/{}: {msg}", p.round, p.rounds),
        }
    }
}

impl Drop for Rounds {
    fn drop(&mut self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
