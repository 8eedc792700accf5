//! The swarm-decide orchestrator command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod allocate_cmd;
mod bench;
mod progress;
mod report;
mod report_json;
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
    /// state machines in one process, and writes DIR/results.json, DIR/timings.json, SVG
    /// figures and DIR/summary.md.
    Sim(sim_cmd::Args),
    /// The real deployment: embeds the Zenoh router, (with --spawn) launches one agent
    /// process per agent, and flies the whole mission across the processes with a lockstep
    /// clock (failures by SIGKILL); writes the same files as `sim` plus DIR/run.json.
    Run(run_cmd::Args),
    /// Redraws the figures and summary.md of a mission directory from its results.json
    /// (and timings.json).
    Report {
        /// Directory written by `sim`.
        dir: PathBuf,
    },
    /// Checks a scenario file and prints what it holds, or every problem found.
    Check {
        /// Scenario file (TOML).
        scenario: PathBuf,
    },
    /// Writes a valid random scenario of the jamming-50 family (agents in a block in the
    /// west, radars in the east, obstacles between) to stdout or --out.
    Generate {
        #[arg(long)]
        agents: usize,
        #[arg(long)]
        tasks: usize,
        #[arg(long, default_value_t = 2)]
        obstacles: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Communication radius R_comm in metres (default: everyone hears everyone).
        #[arg(long)]
        r_comm: Option<f64>,
        /// Schedule the paper's failure: half of the first task's agents at t = 35 s.
        #[arg(long)]
        failure: bool,
        /// Output file (default: stdout).
        #[arg(long)]
        out: Option<PathBuf>,
    },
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
        Cmd::Report { dir } => report::draw(&dir),
        Cmd::Check { scenario } => check(&scenario),
        Cmd::Generate {
            agents,
            tasks,
            obstacles,
            seed,
            r_comm,
            failure,
            out,
        } => generate(agents, tasks, obstacles, seed, r_comm, failure, out),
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

fn check(path: &std::path::Path) -> Result<(), String> {
    let s = agent::mission::Scenario::load(path).map_err(|e| e.to_string())?;
    let inst = agent::mission::costs::abstract_instance_at_start(&s).map_err(|e| e.to_string())?;
    let need = s.memory_estimate();
    println!(
        "{}: valid. {} agents, {} tasks, {} obstacles, {} failure(s); J_LHR = {:.4}; about {:.2} GiB of memory to fly{}",
        path.display(),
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

fn generate(
    agents: usize,
    tasks: usize,
    obstacles: usize,
    seed: u64,
    r_comm: Option<f64>,
    failure: bool,
    out: Option<PathBuf>,
) -> Result<(), String> {
    if tasks == 0 || agents <= tasks {
        return Err(format!(
            "--agents ({agents}) must exceed --tasks ({tasks}), and --tasks must be at least 1"
        ));
    }
    let s = agent::mission::generate::family(agent::mission::generate::FamilyParams {
        agents,
        tasks,
        obstacles,
        seed,
        r_comm,
        failure,
    });
    let errors = s.validate();
    if !errors.is_empty() {
        let list: Vec<String> = errors.iter().map(|e| format!("  - {e}")).collect();
        return Err(format!(
            "the generated scenario is not valid (please report this):\n{}",
            list.join("\n")
        ));
    }
    if s.obstacles.len() < obstacles {
        tracing::warn!(
            "placed only {} of {} obstacles clear of agents, radars and positions",
            s.obstacles.len(),
            obstacles
        );
    }
    let text = format!(
        "# Generated by `orchestrator generate --agents {agents} --tasks {tasks} --obstacles {obstacles} --seed {seed}{}{}`.\n# Layout: see agent/src/mission/generate.rs.\n{}",
        r_comm.map(|r| format!(" --r-comm {r}")).unwrap_or_default(),
        if failure { " --failure" } else { "" },
        s.to_toml()
    );
    match out {
        Some(p) => {
            std::fs::write(&p, text).map_err(|e| format!("cannot write {}: {e}", p.display()))
        }
        None => {
            print!("{text}");
            Ok(())
        }
    }
}
