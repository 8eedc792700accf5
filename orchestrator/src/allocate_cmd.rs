//! `orchestrator allocate`: one allocation round at t = 0, printed as a table or JSON.

use std::path::PathBuf;

use agent::allocate::{run_start, Options, Round};
use agent::mission::Scenario;
use agent::position::Method;

#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML).
    scenario: PathBuf,
    /// Print the documented JSON (see docs/formats.md, "Allocation JSON") instead of tables.
    #[arg(long)]
    json: bool,
    /// Write the JSON to this file as well.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Skip the max-min improvement phase (the paper's algorithm alone).
    #[arg(long)]
    no_improve: bool,
    /// Do not end an iteration early when an agent prefers the void coalition (Remark 2).
    #[arg(long)]
    no_remark2: bool,
    /// Position allocation method: sort (Proposition 4), exact (assignment), auto.
    #[arg(long, value_enum, default_value = "auto")]
    method: MethodArg,
    /// Ignore the scenario's R_comm: everyone hears everyone.
    #[arg(long)]
    complete: bool,
    /// Smallest message delay, µs.
    #[arg(long, default_value_t = 1000)]
    delay_min_us: u64,
    /// Largest message delay, µs (above --delay-min-us: random order of delivery).
    #[arg(long, default_value_t = 1000)]
    delay_max_us: u64,
    /// Probability that a delivery is lost (needs --retransmit-ms).
    #[arg(long, default_value_t = 0.0)]
    loss: f64,
    /// Re-broadcast the current state every this many ms of simulated time.
    #[arg(long)]
    retransmit_ms: Option<u64>,
    /// Back-off slot in µs (0: every agent acts at once; default: the largest delay).
    #[arg(long)]
    slot_us: Option<u64>,
    /// Do not claim the states a mover waits to evolve (claims save messages when
    /// deliveries are slower than the slots and change no outcome; see docs/allocation.md).
    #[arg(long)]
    no_claims: bool,
    /// Delivery seed (default: the scenario's seed).
    #[arg(long)]
    net_seed: Option<u64>,
    /// Also solve Problem 2 exactly (MILP) and report the ratio to the optimum.
    #[arg(long)]
    exact: bool,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum MethodArg {
    Sort,
    Exact,
    Auto,
}

pub fn run(a: Args) -> Result<(), String> {
    let s = Scenario::load(&a.scenario).map_err(|e| e.to_string())?;
    if !(0.0..1.0).contains(&a.loss) {
        return Err(format!("--loss {} is not in [0, 1)", a.loss));
    }
    if a.loss > 0.0 && a.retransmit_ms.is_none() {
        return Err("--loss needs --retransmit-ms, or lost messages are never repaired".into());
    }
    if a.delay_max_us < a.delay_min_us {
        return Err("--delay-max-us is below --delay-min-us".into());
    }
    let mut opts = Options::for_scenario(&s);
    opts.round.coalition.improve = !a.no_improve;
    opts.round.coalition.remark2 = !a.no_remark2;
    opts.round.coalition.retransmit_us = a.retransmit_ms.map(|m| m * 1000);
    opts.use_r_comm = !a.complete;
    opts.round.method = match a.method {
        MethodArg::Sort => Method::Sort,
        MethodArg::Exact => Method::Exact,
        MethodArg::Auto => Method::Auto,
    };
    opts.net.delay_us = (a.delay_min_us, a.delay_max_us);
    opts.round.coalition.slot_us = a.slot_us.unwrap_or(a.delay_max_us);
    opts.round.coalition.claims = !a.no_claims;
    opts.net.loss = a.loss;
    if let Some(seed) = a.net_seed {
        opts.net.seed = seed;
    }
    let t0 = std::time::Instant::now();
    let round = run_start(&s, &opts).map_err(|e| e.to_string())?;
    let wall = t0.elapsed();
    tracing::info!(
        wall_ms = wall.as_secs_f64() * 1e3,
        "allocation round finished"
    );
    let exact = if a.exact {
        let t = std::time::Instant::now();
        let r = exact_optimum(&round.instance)?;
        tracing::info!(
            ms = t.elapsed().as_secs_f64() * 1e3,
            "exact optimum of Problem 2 found"
        );
        Some(r)
    } else {
        None
    };
    let json = crate::report_json::allocation(&s, &round, &opts, exact.as_ref());
    let text = serde_json::to_string_pretty(&json).map_err(|e| e.to_string())?;
    if let Some(p) = &a.out {
        std::fs::write(p, &text).map_err(|e| format!("cannot write {}: {e}", p.display()))?;
    }
    if a.json {
        println!("{text}");
    } else {
        print_tables(&s, &round, exact.map(|e| e.0), wall);
    }
    Ok(())
}

fn print_tables(s: &Scenario, r: &Round, exact: Option<f64>, wall: std::time::Duration) {
    println!(
        "Scenario {} — {} agents, {} tasks, {} obstacles, seed {}",
        s.name,
        s.agents.len(),
        s.tasks.len(),
        s.obstacles.len(),
        s.seed
    );
    println!(
        "Min RSI {:.4}   J_LHR {:.4} (bound, Eq. 32)   ratio {:.4}{}",
        r.min_rsi,
        r.lhr,
        r.min_rsi / r.lhr,
        exact
            .map(|z| format!("   exact optimum {z:.4} (ratio {:.4})", r.min_rsi / z))
            .unwrap_or_default()
    );
    println!(
        "Proposition 6: J*_LHR of the dummy problem {:.4} (J_A / J*_LHR lower-bounds suboptimality once the mission has flown)",
        r.dummy_lhr
    );
    println!(
        "Algorithm 1: {} iterations{}; final evolution counter r = {}",
        r.decision.iterations,
        if r.decision.guard {
            " (termination guard fired)"
        } else {
            ""
        },
        r.decision.r
    );
    println!();
    println!(
        "{:<12} {:>11} {:>7} {:>12} {:>8}",
        "task", "R_j", "agents", "Σ w̄_ij", "RSI"
    );
    for (j, t) in s.tasks.iter().enumerate() {
        let ks: Vec<usize> = (0..r.members.len())
            .filter(|&k| r.placements[k].as_ref().is_some_and(|p| p.task == j))
            .collect();
        let sum: f64 = ks.iter().map(|&k| r.instance.w(k, j)).sum();
        println!(
            "{:<12} {:>11.4e} {:>7} {:>12.4e} {:>8.4}",
            t.name,
            r.instance.r[j],
            ks.len(),
            sum,
            r.rsi[j]
        );
    }
    println!();
    println!(
        "{:>5} {:>8} {:<10} {:>9} {:>11} {:>5} {:>17} {:>6}",
        "agent", "k_A", "task", "d̄ (m)", "w̄_ij", "pos", "position (m)", "η"
    );
    for (k, id) in r.members.iter().enumerate() {
        let ag = s
            .agents
            .iter()
            .find(|a| a.id == *id)
            .expect("member of the scenario");
        match &r.placements[k] {
            Some(p) => println!(
                "{:>5} {:>8.5} {:<10} {:>9.1} {:>11.4e} {:>5} {:>17} {:>6.3}",
                id,
                ag.k_a,
                s.tasks[p.task].name,
                r.d[k][p.task],
                r.instance.w(k, p.task),
                p.index,
                format!("({:.1}, {:.1})", p.position[0], p.position[1]),
                p.eta
            ),
            None => println!("{:>5} {:>8.5} {:<10}", id, ag.k_a, "(void)"),
        }
    }
    println!();
    let mut cf: Vec<u64> = r
        .sim
        .compute_ns()
        .iter()
        .zip(&r.costs_ns)
        .map(|(a, b)| a + b)
        .collect();
    cf.sort_unstable();
    let total_cf: u64 = cf.iter().sum();
    let mut pa = r.position_ns.clone();
    pa.sort_unstable();
    let sent: u64 = r.stats.iter().map(|x| x.sent).sum();
    let evol: u64 = r.stats.iter().map(|x| x.evolutions).sum();
    println!(
        "Network: {} broadcasts, {} deliveries, {} evolutions proposed, {:.1} ms simulated",
        sent,
        r.sim.deliveries,
        evol,
        r.sim.end_us as f64 / 1e3
    );
    println!(
        "Compute: coalition formation {:.2} ms for the swarm (median {:.1} µs per agent, max {:.1} µs); position allocation median {:.1} µs per agent; wall {:.2} ms",
        total_cf as f64 / 1e6,
        cf[cf.len() / 2] as f64 / 1e3,
        cf[cf.len() - 1] as f64 / 1e3,
        pa[pa.len() / 2] as f64 / 1e3,
        wall.as_secs_f64() * 1e3
    );
}

/// The exact optimum of Problem 2 and an optimal partition: MILP (feature `milp`), else
/// brute force for ≤ 9 agents.
fn exact_optimum(
    inst: &agent::mission::Instance,
) -> Result<(f64, agent::partition::Partition), String> {
    #[cfg(feature = "milp")]
    {
        let a = agent::milp::solve_problem2(inst, 600.0).ok_or("the MILP solver failed")?;
        if !a.optimal {
            return Err(format!(
                "the MILP was not solved to optimality in 600 s (best {:.5}, bound {:.5})",
                a.value, a.bound
            ));
        }
        Ok((a.value, a.partition))
    }
    #[cfg(not(feature = "milp"))]
    {
        if inst.n_agents > 9 {
            return Err("--exact for more than 9 agents needs the MILP: build with `--features milp` (needs cmake and libclang)".into());
        }
        Ok(agent::exact::brute_force_problem2(inst))
    }
}
