//! `orchestrator sim`: the whole mission (Algorithm 4) in the in-process driver, written to
//! a directory: results.json, timings.json, figures and a summary (see `report`).

use std::io::IsTerminal;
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
}

pub fn run(a: Args) -> Result<(), String> {
    let s = Scenario::load(&a.scenario).map_err(|e| e.to_string())?;
    let mut opts = Options::for_scenario(&s);
    opts.alloc.net.codec = a.codec;
    opts.plan_net.codec = a.codec;
    let tty = std::io::stderr().is_terminal();
    let mut show = |p: Progress| {
        let line = format!(
            "round {:>2}/{}: window from t = {:>5.1} s, {} live agents, min RSI {:.3}",
            p.round, p.rounds, p.t, p.live, p.min_rsi
        );
        if tty {
            eprint!("\r{line}   ");
        } else {
            tracing::info!("{line}");
        }
    };
    let (results, timings) = mission_loop::run(&s, &opts, &mut show).map_err(|e| {
        if tty {
            eprintln!();
        }
        e.to_string()
    })?;
    if tty {
        eprintln!();
    }
    std::fs::create_dir_all(&a.out)
        .map_err(|e| format!("cannot create {}: {e}", a.out.display()))?;
    write_json(&a.out.join("results.json"), &results)?;
    write_json(&a.out.join("timings.json"), &timings)?;
    crate::report::draw(&a.out)?;
    let o = &results.outcome;
    println!(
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
        a.out.display()
    );
    Ok(())
}

pub fn write_json<T: serde::Serialize>(path: &Path, v: &T) -> Result<(), String> {
    let text = serde_json::to_string_pretty(v).map_err(|e| e.to_string())?;
    std::fs::write(path, text + "\n").map_err(|e| format!("cannot write {}: {e}", path.display()))
}
