//! `orchestrator bench`: printed benchmark tables (never timed assertions).
//!
//! - `quality`: ratio of the minimum RSI found to the exact optimum of Problem 2 (MILP,
//!   HiGHS; needs the `milp` feature) over a seeded random suite, with and without the
//!   max-min improvement phase.
//! - `speed`: coalition formation + position allocation on a scenario (default: the paper's)
//!   repeated, medians; and how time, evolutions and messages grow with agents and tasks.
//! - `plan`: path planning over a whole mission, and its growth with agents.

use std::path::PathBuf;
use std::time::Instant;

use agent::allocate::{run_start, Options, Round};
use agent::mission::generate::{family, FamilyParams};

use agent::mission::Scenario;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(clap::Subcommand)]
enum What {
    /// Answer quality against the exact optimum (build with `--features milp`).
    Quality {
        /// Number of random instances (30–60 agents, 3–5 tasks).
        #[arg(long, default_value_t = 20)]
        instances: u64,
        /// First seed of the suite.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Time limit of the MILP per instance, s. When it is hit, the ratio is taken
        /// against HiGHS's proven upper bound (so it is a lower bound on the true ratio).
        #[arg(long, default_value_t = 120.0)]
        time_limit: f64,
        /// Skip the MILP: print only the minimum RSIs the suite reaches (no feature needed).
        #[arg(long)]
        values_only: bool,
    },
    /// Speed of coalition formation + position allocation, and its growth with size.
    Speed {
        /// Scenario of the headline figure (default: scenarios/jamming-50.toml).
        #[arg(long, default_value = "scenarios/jamming-50.toml")]
        scenario: PathBuf,
        /// Repetitions of the headline scenario (medians are reported).
        #[arg(long, default_value_t = 21)]
        repeat: usize,
        /// Agent counts of the growth table.
        #[arg(long, value_delimiter = ',', default_value = "50,100,200,500,1000")]
        agents: Vec<usize>,
        /// Task counts of the growth table.
        #[arg(long, value_delimiter = ',', default_value = "3,10")]
        tasks: Vec<usize>,
    },
    /// Path planning (Alg. 3) over the whole mission of a scenario: time per agent per
    /// horizon, solves, time per solve, the swarm, the mission's wall time, path quality;
    /// then its growth with agents on the first round of generated scenarios.
    Plan {
        #[arg(long, default_value = "scenarios/jamming-50.toml")]
        scenario: PathBuf,
        /// Repetitions of the mission (medians are reported).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        /// Agent counts of the growth table.
        #[arg(long, value_delimiter = ',', default_value = "10,50,100,200")]
        agents: Vec<usize>,
    },
}

pub fn run(a: Args) -> Result<(), String> {
    match a.what {
        What::Quality {
            instances,
            seed,
            values_only: true,
            ..
        } => values(instances, seed),
        What::Quality {
            instances,
            seed,
            time_limit,
            ..
        } => quality(instances, seed, time_limit),
        What::Speed {
            scenario,
            repeat,
            agents,
            tasks,
        } => speed(&scenario, repeat, &agents, &tasks),
        What::Plan {
            scenario,
            repeat,
            agents,
        } => plan(&scenario, repeat, &agents),
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

/// The suite: instance k has 30 + (k·7 mod 31) agents and 3 + (k mod 3) tasks.
fn suite_params(k: u64, seed: u64) -> FamilyParams {
    FamilyParams {
        agents: 30 + ((k * 7) % 31) as usize,
        tasks: 3 + (k % 3) as usize,
        obstacles: 2,
        seed: seed + k,
        r_comm: None,
        failure: false,
    }
}

/// The minimum RSI of the paper's algorithm and of the improved one on each instance.
fn values(instances: u64, seed: u64) -> Result<(), String> {
    println!(
        "{:>4} {:>6} {:>5} {:>9} {:>9} {:>9}",
        "#", "agents", "tasks", "J_LHR", "paper", "improved"
    );
    for k in 0..instances {
        let (s, paper, imp) = suite_runs(k, seed)?;
        println!(
            "{:>4} {:>6} {:>5} {:>9.5} {:>9.5} {:>9.5}",
            k,
            s.agents.len(),
            s.tasks.len(),
            imp.lhr,
            paper.min_rsi,
            imp.min_rsi
        );
    }
    Ok(())
}

/// Instance k of the suite, run without and with the improvement phase.
fn suite_runs(k: u64, seed: u64) -> Result<(Scenario, Round, Round), String> {
    let s = family(suite_params(k, seed));
    let mut opts = Options::for_scenario(&s);
    opts.use_r_comm = false;
    opts.round.coalition.improve = false;
    let paper = run_start(&s, &opts).map_err(|e| format!("instance {k}: {e}"))?;
    opts.round.coalition.improve = true;
    let imp = run_start(&s, &opts).map_err(|e| format!("instance {k}: {e}"))?;
    Ok((s, paper, imp))
}

#[cfg(feature = "milp")]
fn quality(instances: u64, seed: u64, time_limit: f64) -> Result<(), String> {
    println!("Answer quality: minimum RSI found / exact optimum of Problem 2 (HiGHS MILP, time limit {time_limit} s)");
    println!(
        "{:>4} {:>6} {:>5} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8}",
        "#", "agents", "tasks", "optimum", "proven", "paper", "ratio", "improved", "ratio"
    );
    let (mut r_paper, mut r_imp) = (Vec::new(), Vec::new());
    let mut unproven = 0;
    for k in 0..instances {
        let (s, paper, imp) = suite_runs(k, seed)?;
        let ans = agent::milp::solve_problem2(&imp.instance, time_limit)
            .ok_or(format!("instance {k}: the MILP failed"))?;
        // Reference: the proven optimum, or the proven upper bound when not proven.
        let reference = if ans.optimal {
            ans.value.max(imp.min_rsi).max(paper.min_rsi)
        } else {
            ans.bound
        };
        if !ans.optimal {
            unproven += 1;
        }
        let (a, b) = (paper.min_rsi / reference, imp.min_rsi / reference);
        r_paper.push(a);
        r_imp.push(b);
        println!(
            "{:>4} {:>6} {:>5} {:>9.5} {:>9} {:>9.5} {:>9.5} {:>9.5} {:>8.5}",
            k,
            s.agents.len(),
            s.tasks.len(),
            reference,
            if ans.optimal { "yes" } else { "bound" },
            paper.min_rsi,
            a,
            imp.min_rsi,
            b
        );
    }
    let stats = |v: &[f64]| {
        (
            v.iter().sum::<f64>() / v.len() as f64,
            v.iter().copied().fold(f64::INFINITY, f64::min),
        )
    };
    let (pm, pw) = stats(&r_paper);
    let (im, iw) = stats(&r_imp);
    println!();
    println!("paper's algorithm (Alg. 1 + 2 + 5): mean ratio {pm:.5}, worst {pw:.5}");
    println!("with the max-min improvement phase: mean ratio {im:.5}, worst {iw:.5}");
    if unproven > 0 {
        println!("({unproven} instance(s) not proven optimal in the time limit: their ratios are against the upper bound, i.e. lower bounds)");
    }
    Ok(())
}

#[cfg(not(feature = "milp"))]
fn quality(_: u64, _: u64, _: f64) -> Result<(), String> {
    Err("bench quality needs the exact MILP: run `cargo run --release -p orchestrator --features milp -- bench quality` (needs cmake and libclang)".into())
}

struct Row {
    wall_ms: f64,
    cf_total_ms: f64,
    cf_max_agent_ms: f64,
    cf_median_agent_ms: f64,
    pa_median_agent_ms: f64,
    r: u32,
    proposals: u64,
    broadcasts: u64,
    deliveries: u64,
    iterations: u32,
    min_rsi: f64,
    lhr: f64,
}

fn measure(s: &Scenario, opts: &Options) -> Result<Row, String> {
    let t0 = Instant::now();
    let r: Round = run_start(s, opts).map_err(|e| e.to_string())?;
    let wall_ms = t0.elapsed().as_secs_f64() * 1e3;
    let mut per: Vec<f64> = r
        .sim
        .compute_ns()
        .iter()
        .zip(&r.costs_ns)
        .map(|(a, b)| (a + b) as f64 / 1e6)
        .collect();
    let total = per.iter().sum();
    let max = per.iter().copied().fold(0.0, f64::max);
    let mut pa: Vec<f64> = r.position_ns.iter().map(|&x| x as f64 / 1e6).collect();
    Ok(Row {
        wall_ms,
        cf_total_ms: total,
        cf_max_agent_ms: max,
        cf_median_agent_ms: median(&mut per),
        pa_median_agent_ms: median(&mut pa),
        r: r.decision.r,
        proposals: r.stats.iter().map(|x| x.evolutions).sum(),
        broadcasts: r.sim.broadcasts,
        deliveries: r.sim.deliveries,
        iterations: r.decision.iterations,
        min_rsi: r.min_rsi,
        lhr: r.lhr,
    })
}

fn speed(
    path: &std::path::Path,
    repeat: usize,
    agents: &[usize],
    tasks: &[usize],
) -> Result<(), String> {
    let s = Scenario::load(path).map_err(|e| e.to_string())?;
    let opts = Options::for_scenario(&s);
    let mut rows = Vec::new();
    for _ in 0..repeat.max(1) {
        rows.push(measure(&s, &opts)?);
    }
    let med = |f: &dyn Fn(&Row) -> f64| median(&mut rows.iter().map(f).collect::<Vec<_>>());
    println!(
        "Coalition formation + position allocation, {} ({} agents, {} tasks), {} runs, medians:",
        s.name,
        s.agents.len(),
        s.tasks.len(),
        rows.len()
    );
    let lines = [
        (
            "wall time of the in-process round",
            format!("{:>9.3} ms", med(&|r| r.wall_ms)),
        ),
        (
            "compute, whole swarm (coalition formation)",
            format!(
                "{:>9.3} ms   (paper, MATLAB: 101 ms)",
                med(&|r| r.cf_total_ms)
            ),
        ),
        (
            "compute per agent, median / max",
            format!(
                "{:>9.3} / {:.3} ms",
                med(&|r| r.cf_median_agent_ms),
                med(&|r| r.cf_max_agent_ms)
            ),
        ),
        (
            "position allocation per agent, median",
            format!(
                "{:>9.4} ms   (paper, MATLAB: 45 ms)",
                med(&|r| r.pa_median_agent_ms)
            ),
        ),
    ];
    for (what, value) in lines {
        println!("  {what:<43}{value}");
    }
    println!(
        "  min RSI {:.4} of J_LHR {:.4}; {} Alg. 1 iterations; r = {}",
        rows[0].min_rsi, rows[0].lhr, rows[0].iterations, rows[0].r
    );
    println!();
    println!("Growth with agents and tasks (generated family, complete graph, one run each):");
    println!(
        "{:>6} {:>5} {:>10} {:>11} {:>10} {:>10} {:>5} {:>8} {:>9} {:>10} {:>12} {:>8}",
        "agents",
        "tasks",
        "wall ms",
        "swarm ms",
        "agent max",
        "agent med",
        "iter",
        "r",
        "proposed",
        "broadcasts",
        "deliveries",
        "min/LHR"
    );
    for &t in tasks {
        for &n in agents {
            if n <= t {
                continue;
            }
            let s = family(FamilyParams {
                agents: n,
                tasks: t,
                obstacles: 2,
                seed: 1,
                r_comm: None,
                failure: false,
            });
            let mut o = Options::for_scenario(&s);
            o.use_r_comm = false;
            let r = measure(&s, &o)?;
            println!(
                "{:>6} {:>5} {:>10.1} {:>11.1} {:>10.3} {:>10.3} {:>5} {:>8} {:>9} {:>10} {:>12} {:>8.4}",
                n,
                t,
                r.wall_ms,
                r.cf_total_ms,
                r.cf_max_agent_ms,
                r.cf_median_agent_ms,
                r.iterations,
                r.r,
                r.proposals,
                r.broadcasts,
                r.deliveries,
                r.min_rsi / r.lhr
            );
        }
    }
    Ok(())
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn plan(path: &std::path::Path, repeat: usize, agents: &[usize]) -> Result<(), String> {
    use agent::geometry::{dist, ObstacleMap};
    use agent::mission_loop::{self, Options};
    let s = Scenario::load(path).map_err(|e| e.to_string())?;
    let opts = Options::for_scenario(&s);
    let (mut per_agent, mut per_solve, mut solves, mut swarm, mut wall) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut last = None;
    for _ in 0..repeat.max(1) {
        let t0 = Instant::now();
        let (res, tim) = mission_loop::run(&s, &opts, &mut |_| {}).map_err(|e| e.to_string())?;
        wall.push(t0.elapsed().as_secs_f64());
        for rd in &tim.rounds {
            swarm.push(rd.swarm_planning_ms);
            for a in &rd.agents {
                per_agent.push(a.planning_ms);
                solves.push(f64::from(a.solves));
                if a.solves > 0 {
                    per_solve.push(a.planning_ms / f64::from(a.solves));
                }
            }
        }
        last = Some(res);
    }
    let res = last.expect("one run");
    // Path quality: flown length against the shortest obstacle-avoiding path from the start
    // to where the agent ended (survivors only).
    let map = ObstacleMap::new(&s.circles());
    let mut ratios = Vec::new();
    for tr in res
        .agents
        .iter()
        .filter(|a| a.failed_at.is_none() && a.unrecorded_from.is_none())
    {
        let p: Vec<[f64; 2]> = tr.samples.iter().map(|x| x.p).collect();
        let flown: f64 = p.windows(2).map(|w| dist(w[0], w[1])).sum();
        let best = map
            .path_length(p[0], *p.last().expect("samples"))
            .map_err(|e| e.to_string())?;
        if best > 1.0 {
            ratios.push(flown / best);
        }
    }
    println!(
        "Path planning over the whole mission of {} ({} agents, {} rounds), {} run(s), the simulator on {} thread(s), medians:",
        s.name,
        s.agents.len(),
        res.rounds.len(),
        repeat.max(1),
        agent::sim::threads()
    );
    println!(
        "  per agent per horizon: median {:.2} ms, p95 {:.2} ms; SOCP solves per agent per horizon median {}, p95 {}; time per solve median {:.2} ms",
        percentile(&mut per_agent.clone(), 0.5),
        percentile(&mut per_agent, 0.95),
        percentile(&mut solves.clone(), 0.5),
        percentile(&mut solves, 0.95),
        percentile(&mut per_solve, 0.5)
    );
    println!(
        "  swarm per horizon (the agents' planning times added up): median {:.1} ms, max {:.1} ms",
        percentile(&mut swarm.clone(), 0.5),
        swarm.iter().copied().fold(0.0, f64::max)
    );
    println!(
        "  whole {} s mission in process: median {:.2} s wall",
        s.horizon.t_f,
        percentile(&mut wall, 0.5)
    );
    println!(
        "  path quality (flown / shortest obstacle-avoiding path to the final position, {} survivors): median {:.4}, max {:.4}",
        ratios.len(),
        percentile(&mut ratios.clone(), 0.5),
        ratios.iter().copied().fold(0.0, f64::max)
    );
    println!("\nGrowth: first round (allocation + Alg. 3 from the start) of generated scenarios, 3 tasks, 2 obstacles, R_comm 615 m:");
    println!("| agents | mean neighbours | iterations | solves per agent | per agent median (ms) | per agent max (ms) | swarm (ms) | converged | min separation (m) |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for &n in agents {
        let g = family(FamilyParams {
            agents: n,
            tasks: 3,
            obstacles: 2,
            seed: 1,
            r_comm: Some(615.0),
            failure: false,
        });
        let o = Options::for_scenario(&g);
        let (rec, tim) =
            mission_loop::first_round(&g, &o).map_err(|e| format!("{n} agents: {e}"))?;
        let mut ms: Vec<f64> = tim.agents.iter().map(|a| a.planning_ms).collect();
        let max = ms.iter().copied().fold(0.0, f64::max);
        println!(
            "| {n} | {:.1} | {} | {:.1} | {:.2} | {:.2} | {:.0} | {}/{} | {:.2} |",
            rec.planning.mean_neighbours,
            rec.planning.iterations,
            f64::from(rec.planning.solves) / n as f64,
            percentile(&mut ms, 0.5),
            max,
            tim.swarm_planning_ms,
            rec.planning.converged,
            n,
            rec.planning.min_separation
        );
    }
    Ok(())
}
