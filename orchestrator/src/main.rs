//! The swarm-decide orchestrator command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod allocate_cmd;
mod bench;
mod check_cmd;
mod collect_cmd;
mod generate_cmd;
mod keys_cmd;
mod progress;
mod report;
mod report_json;
mod router_cmd;
mod run_cmd;
mod sim_cmd;

/// swarm-decide: decentralised coalition formation, position allocation and path planning
/// for a heterogeneous aerial swarm (the framework of "An Integrated Decision-making
/// Framework of a Heterogeneous Aerial Robotic Swarm for Cooperative Tasks with Minimum
/// Requirements", Sec. 2–8).
///
/// Logs go to stderr; set RUST_LOG (e.g. RUST_LOG=debug) to see more.
#[derive(Parser)]
#[command(name = "orchestrator", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Runs coalition formation (Alg. 1, 2, 5 + max-min improvement) and position
    /// allocation (Sec. 5) for the scenario's start state, every agent's state machine in
    /// one process with simulated message delivery, and prints the result.
    Allocate(allocate_cmd::Args),
    /// Flies the whole mission (Algorithm 4: coalition formation, position allocation and
    /// path planning every replanning interval, the scenario's failures) with every agent's
    /// state machines in one process (on every core; RAYON_NUM_THREADS=N for N threads, the
    /// same results), and writes DIR/results.json, DIR/timings.json, SVG figures and
    /// DIR/summary.md.
    Sim(sim_cmd::Args),
    /// The real deployment: embeds the Zenoh router, (with --spawn) launches one agent
    /// process per agent, and flies the whole mission across the processes with a lockstep
    /// clock (and the scenario's failures); writes the same files as `sim` plus DIR/run.json.
    Run(run_cmd::Args),
    /// Assembles a mission's results (the same files as `sim` and `run`) from its agents'
    /// flight records (`agent --record DIR`; `run --spawn` keeps them in DIR/records): for
    /// a real-time mission whose ground station died and whose agents finished it alone.
    Collect(collect_cmd::Args),
    /// Redraws the figures and summary.md of a mission directory from its results.json
    /// (and timings.json).
    Report {
        /// Directory written by `sim`.
        dir: PathBuf,
    },
    /// Checks a scenario file and prints what it holds, or every problem found.
    Check(check_cmd::Args),
    /// Writes a valid random scenario of the jamming-50 family (agents in a block in the
    /// west, radars in the east, obstacles between) to stdout or --out.
    Generate(generate_cmd::Args),
    /// Writes the credentials of a secure deployment (`run --secure DIR`): a mission
    /// certificate authority and a certificate and key for every agent, the orchestrator
    /// and a read-only observer.
    Keys(keys_cmd::Args),
    /// Runs a standalone Zenoh router (no mission of its own) for deployments whose
    /// connectivity must outlive any one process: `run --connect` and `agent --connect`
    /// to it; link two with --connect so that either may die.
    Router(router_cmd::Args),
    /// Prints benchmark tables: answer quality against the exact optimum, and the speed
    /// of coalition formation + position allocation at growing sizes.
    Bench(bench::Args),
}

fn main() -> ExitCode {
    agent_net::init_logging();
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Allocate(a) => allocate_cmd::run(a),
        Cmd::Sim(a) => sim_cmd::run(a),
        Cmd::Run(a) => run_cmd::run(a),
        Cmd::Collect(a) => collect_cmd::run(a),
        Cmd::Report { dir } => report::draw(&dir),
        Cmd::Check(a) => check_cmd::run(a),
        Cmd::Generate(a) => generate_cmd::run(a),
        Cmd::Keys(a) => keys_cmd::run(a),
        Cmd::Router(a) => router_cmd::run(a),
        Cmd::Bench(a) => bench::run(a),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// GiB as bytes, for `--memory-limit-gib` (saturating; NaN and negatives are 0).
pub fn gib_bytes(gib: f64) -> u64 {
    let b = gib * (1u64 << 30) as f64;
    if b.is_nan() || b <= 0.0 {
        0
    } else if b >= u64::MAX as f64 {
        u64::MAX
    } else {
        b as u64
    }
}
