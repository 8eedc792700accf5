//! `orchestrator check SCENARIO`: validates a scenario file and prints what it holds (or
//! every problem found, each naming its field).

use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
}

pub fn run(a: Args) -> Result<(), String> {
    let path = &a.scenario;
    let s = agent::mission::Scenario::load(path).map_err(|e| e.to_string())?;
    let inst = agent::mission::costs::abstract_instance_at_start(&s).map_err(|e| e.to_string())?;
    let need = s.memory_estimate();
    println!(
        "{}: valid. Mission {:016x}: {} agents, {} tasks, {} obstacles, {} failure(s); J_LHR = {:.4}; about {:.2} GiB of memory to fly{}",
        path.display(),
        s.mission_id(),
        s.agents.len(),
        s.tasks.len(),
        s.obstacles.len(),
        s.failures.len(),
        inst.lhr(),
        need as f64 / (1u64 << 30) as f64,
        if need > agent::mission::limits::DEFAULT_MEMORY_LIMIT {
            " (more than sim's and run's default --memory-limit-gib)"
        } else {
            ""
        }
    );
    Ok(())
}
