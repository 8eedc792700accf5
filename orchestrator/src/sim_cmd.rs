//! `orchestrator sim`: the whole mission (Algorithm 4) in the in-process driver, written to
//! a directory: results.json, timings.json, figures and a summary (see `report`).

use std::path::{Path, PathBuf};

use agent::mission::Scenario;
use agent::mission_loop::{self, Options, Progress};

#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    /// Output directory (created if missing): results.json, timings.json, *.svg, summary.md.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Encode every message through the wire codec in the simulator.
    #[arg(long)]
    pub codec: bool,
    /// Refuse a mission whose estimated memory (flown samples, every agent's copy of its
    /// neighbours' plans, round records) exceeds this many GiB.
    #[arg(long, default_value_t = 4.0)]
    pub memory_limit_gib: f64,
}

pub fn run(a: Args) -> Result<(), String> {
    let s = Scenario::load(&a.scenario).map_err(|e| e.to_string())?;
    s.check_memory(crate::gib_bytes(a.memory_limit_gib))?;
    let mut opts = Options::for_scenario(&s);
    opts.net.codec = a.codec;
    let bar = crate::progress::Rounds::new();
    let (results, timings) =
        mission_loop::run(&s, &opts, &mut |p: Progress| bar.show(p)).map_err(|e| e.to_string())?;
    drop(bar);
    write_outputs(&a.out, &results, &timings)?;
    println!("{}", headline(&s, &results, &a.out));
    Ok(())
}

/// Writes results.json, timings.json, the figures and summary.md into `dir`.
pub fn write_outputs(
    dir: &Path,
    results: &mission_loop::Results,
    timings: &mission_loop::Timings,
) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    write_json(&dir.join("results.json"), results)?;
    write_json(&dir.join("timings.json"), timings)?;
    crate::report::draw(dir)
}

/// One line on the outcome of a mission.
pub fn headline(s: &Scenario, results: &mission_loop::Results, dir: &Path) -> String {
    let o = &results.outcome;
    format!(
        "{}: J_A = {:.4}, RSI at t_f = [{}], Prop. 6 bound J_A/J*_LHR = {:.4}; collision-free: {} (min separation {:.2} m, obstacle clearance {:.2} m); all parked: {}; {} events. Wrote {}",
        s.name,
        o.j_a,
        o.rsi.iter().map(|r| format!("{r:.3}")).collect::<Vec<_>>().join(", "),
        o.bound,
        o.check.holds,
        o.check.min_separation,
        o.check.min_obstacle_clearance,
        o.all_parked,
        results.events.len(),
        dir.display()
    )
}

pub fn write_json<T: serde::Serialize>(path: &Path, v: &T) -> Result<(), String> {
    let text = serde_json::to_string_pretty(v).map_err(|e| e.to_string())?;
    std::fs::write(path, text + "\n").map_err(|e| format!("cannot write {}: {e}", path.display()))
}
