//! `orchestrator run SCENARIO --spawn`: the real deployment, one agent per OS process over
//! Zenoh, the whole mission in lockstep.
//!
//! The orchestrator embeds the router (a session in router mode, loopback by default) or
//! connects to one, answers the agents' request for the mission, waits for every expected
//! agent's liveliness token (naming the missing ones on timeout), and then runs the mission
//! loop of the in-process simulator ([`agent::mission_loop::run_with`]) with the rounds
//! decided by the agent processes: the **lockstep clock**. For each round it publishes
//! `Control::Round` (round, epoch, window start, live members) and waits until every live
//! member has published its `RoundReport` (state, decision, plan); only then does mission
//! time advance over the window, so the results do not depend on CPU speed. It flies the
//! reported plans exactly as the agents do (each agent's reported start state is checked
//! against it, bit for bit), injects the scenario's failures (and `--kill-random`) at their
//! mission time (a failure command the agents obey by closing their sessions and exiting;
//! a spawned one that does not is SIGKILLed) and waits until their tokens are gone before
//! the next round. It writes the same results.json, timings.json, figures and summary.md
//! as `sim`, plus `run.json` (the deployment's own numbers: start-up, wall time, frames
//! and bytes per agent per round, compute versus waiting), and publishes the results on `keys::results`. With `--spawn` it
//! launches the agents itself (one log file each in `DIR/logs/`) and kills every one of them
//! on exit, Ctrl-C and error.
//!
//! An agent lost without the orchestrator's doing (its liveliness token gone, and not back
//! within `--token-grace`: routers that restart or die under their clients take tokens
//! away for a moment, and no grace runs while the orchestrator's own link is down) is out:
//! the round restarts among the others (epoch + 1 per lost agent, event `lost`), whose
//! orders carry the plan it counts as flying so that they keep clear of it, and it is taken
//! back at the next round once its token is there again (event `rejoined`;
//! `agent::mission_loop`). With `--clock realtime` mission time runs at `--time-scale` × wall time
//! instead: each round is announced when the window before it begins (or at the failure
//! that restarts it) with its deadline (how long until its window begins), failures happen
//! at their wall time. An agent whose plan has not settled when the window begins, by its
//! own clock, stops planning there and flies its latest iterate (event `cut`, counted in
//! run.json), which is safe beside whatever iterates the others stopped at
//! (`agent::planner`, (h)); a round whose last report comes after its window began is
//! recorded as a missed deadline (Assumption 9; event `deadline_missed`). Cut plans change
//! the mission, as they would for real, but never its safety. In real time the agents need
//! this process only to watch, fail and collect: if it dies they run the schedule
//! themselves to t_f, and `collect` assembles the results from their flight records
//! (with `--spawn` its router is then a process of its own, `start::router`).

mod acl;
mod deployment;
mod interrupt;
mod limit;
mod record;
mod start;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use agent::mission::scenario::FailureSpec;
use agent::mission::Scenario;
use agent::mission_loop::{self, EventKind, Progress};
use agent_net::{self as runtime, Mode};
use protocol::control::Control;
use protocol::{keys, AgentId};
use zenoh::qos::CongestionControl;

pub use acl::policy as acl_policy;
use deployment::Deployment;
pub use interrupt::Interrupt;
use interrupt::INTERRUPTED;
use record::RunRecord;
use start::{start, Fleet, Started};

#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (TOML).
    pub scenario: PathBuf,
    /// Launch one agent process per scenario agent (else wait for agents started by hand,
    /// e.g. with scripts/launch.sh).
    #[arg(long)]
    pub spawn: bool,
    /// Endpoint the embedded router listens on. On a LAN give the host's own address, e.g.
    /// tcp/192.168.1.10:7447 (not 0.0.0.0).
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub listen: String,
    /// Connect to existing routers instead of embedding one (e.g. ones started with
    /// `orchestrator router`); the orchestrator is then a client of the first that
    /// answers, and moves to another when it goes. Repeat for several; spawned agents get
    /// the same list.
    #[arg(long)]
    pub connect: Vec<String>,
    /// A token that goes counts as a lost agent only if it is not back within this many
    /// seconds (a router restarting or a client moving to another router takes tokens away
    /// for a moment); agents the orchestrator failed itself count at once. Spawned agents
    /// get the same grace.
    #[arg(long, default_value_t = 1.5)]
    pub token_grace: f64,
    /// With --connect: how long the link to the router may be down before the mission
    /// ends with an error, s (no grace runs meanwhile). Spawned agents get it too.
    #[arg(long, default_value_t = agent::round::LINK_GRACE_US as f64 * 1e-6)]
    pub link_grace: f64,
    /// A Zenoh configuration file (JSON5) for anything else.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// A secure deployment with the credentials in DIR (`orchestrator keys`): every link
    /// QUIC with mutual TLS authentication (tcp/ endpoints become quic/, UDP on the same
    /// port), and the router's policy lets each agent speak only for itself and the
    /// observer only listen: the embedded router's, or with --connect the standalone
    /// routers' (`orchestrator router --secure DIR --scenario SCENARIO`). Spawned agents
    /// get `--secure DIR` too.
    #[arg(long, value_name = "DIR")]
    pub secure: Option<PathBuf>,
    /// The agent binary to spawn (default: `agent` next to this binary).
    #[arg(long)]
    pub agent_bin: Option<PathBuf>,
    /// Seconds to wait for every agent's token, and then for each round's reports.
    #[arg(long, default_value_t = 60.0)]
    pub timeout: f64,
    /// Fail K random live agents at mission time T s (a failure command they obey by
    /// exiting; a spawned one that does not is SIGKILLed 2 s later), besides the scenario's
    /// failures, e.g. 1@30. The agents are drawn with the scenario's seed.
    #[arg(long, value_parser = parse_kill)]
    pub kill_random: Option<(usize, f64)>,
    /// The mission clock: `lockstep` advances mission time only when every live agent has
    /// reported the round (results independent of CPU speed); `realtime` runs mission time
    /// at --time-scale × wall time, announces each round when its window's predecessor
    /// begins (or at the failure that restarts it), with its deadline: an agent whose plan
    /// has not settled when the window begins flies its latest iterate (event `cut`). In
    /// real time the agents fly on without this process (with --spawn its router is a
    /// process of its own): if it dies, `orchestrator collect DIR/records` gives the
    /// results.
    #[arg(long, value_enum, default_value_t = ClockMode::Lockstep)]
    pub clock: ClockMode,
    /// Mission seconds per wall second in `realtime` (e.g. 4: a 180 s mission in 45 s).
    #[arg(long, default_value_t = 1.0, value_parser = parse_scale)]
    pub time_scale: f64,
    /// Also fly the mission in the in-process simulator and compare partitions, positions
    /// and trajectories with the deployment's (written to run.json; a difference is an
    /// error, unless a real-time deadline cut some agent's planning short).
    #[arg(long)]
    pub compare: bool,
    /// Refuse a mission whose estimated memory (flown samples, every agent's copy of its
    /// neighbours' plans, round records) exceeds this many GiB.
    #[arg(long, default_value_t = 4.0)]
    pub memory_limit_gib: f64,
    /// Output directory: results.json, timings.json, figures, summary.md, run.json, logs/.
    #[arg(long, default_value = "out/run")]
    pub out: PathBuf,
}

/// How mission time advances.
#[derive(Debug, Clone, Copy, PartialEq, clap::ValueEnum)]
pub enum ClockMode {
    Lockstep,
    Realtime,
}

fn parse_scale(v: &str) -> Result<f64, String> {
    let x: f64 = v.parse().map_err(|_| format!("`{v}` is not a number"))?;
    if !(x.is_finite() && x > 0.0) {
        return Err(format!("{v}: the time scale must be positive"));
    }
    Ok(x)
}

fn parse_kill(v: &str) -> Result<(usize, f64), String> {
    let (k, t) = v
        .split_once('@')
        .ok_or_else(|| format!("`{v}`: expected K@T, e.g. 1@30"))?;
    let k = k
        .parse()
        .map_err(|_| format!("`{k}` is not a count of agents"))?;
    let t: f64 = t
        .parse()
        .map_err(|_| format!("`{t}` is not a time in seconds"))?;
    if t.is_nan() || t < 0.0 {
        return Err(format!("{t} s: the time must be non-negative"));
    }
    Ok((k, t))
}

/// How long the agents get to exit after the stop command before the fleet guard kills
/// what is left.
const STOP_GRACE: Duration = Duration::from_millis(1500);

/// `--kill-random K@T` as a scheduled failure: K agents drawn with the scenario's seed
/// (those already failed by then are skipped).
fn random_failure(s: &Scenario, k: usize, t: f64) -> FailureSpec {
    let mut ids: Vec<AgentId> = s.agents.iter().map(|a| a.id).collect();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(s.seed ^ 0x6b11);
    rand::seq::SliceRandom::shuffle(ids.as_mut_slice(), &mut rng);
    ids.truncate(k);
    FailureSpec {
        at: t,
        agents: ids,
        task: None,
        fraction: None,
    }
}

/// Whether `run` starts a router process of its own: real time with agents of its own and
/// no router given.
fn own_router(a: &Args) -> bool {
    a.clock == ClockMode::Realtime && a.spawn && a.connect.is_empty()
}

/// How long a router `run` started for a real-time mission waits after the last token of
/// the mission went, s.
const ROUTER_IDLE_S: f64 = 5.0;

/// The lease the orchestrator announces on a secure link to its routers on the real-time
/// clock, ms (Zenoh's default is 10 s). A router drops a link whose peer is silent for the
/// lease the peer announced; over QUIC that is the only way it learns of a killed
/// orchestrator (no socket closes), and the agents go on alone once its token is gone.
/// Keep-alives go every quarter of it, from Zenoh's own threads. The price: an orchestrator
/// or router stalled for longer is taken for dead, as a crash would be, and the agents fly
/// on without it. In lockstep that would end the simulation, so the default stays there.
const SECURE_LEASE_MS: u64 = 3_000;

/// `cfg` with the orchestrator's lease of [`SECURE_LEASE_MS`], unless a Zenoh file is
/// given (then its settings, or Zenoh's defaults, hold).
fn short_lease(mut cfg: zenoh::Config, from_file: bool) -> Result<zenoh::Config, String> {
    if !from_file {
        cfg.insert_json5("transport/link/tx/lease", &SECURE_LEASE_MS.to_string())
            .map_err(|e| format!("Zenoh config transport/link/tx/lease: {e}"))?;
    }
    Ok(cfg)
}

pub fn run(a: Args) -> Result<(), String> {
    let rt = runtime::async_runtime()?;
    let interrupt = Interrupt::install(&rt);
    let mut s = Scenario::load(&a.scenario).map_err(|e| e.to_string())?;
    s.check_memory(crate::gib_bytes(a.memory_limit_gib))?;
    if let Some((k, t)) = a.kill_random {
        if k >= s.agents.len() {
            return Err(format!(
                "--kill-random {k}@{t} would kill every agent of the mission ({}): nobody would be left to fly it",
                s.agents.len()
            ));
        }
        if t > s.horizon.t_f {
            return Err(format!(
                "--kill-random at {t} s is after the mission's end (t_f = {} s)",
                s.horizon.t_f
            ));
        }
        s.failures.push(random_failure(&s, k, t));
    }
    // The agents get the mission as flown (with --kill-random's failure): one mission id.
    let text = s.to_toml();
    let mission = s.mission_id();
    // Flight records are this run's alone (an agent goes on with a record it finds).
    let _ = std::fs::remove_dir_all(a.out.join("records"));
    std::fs::create_dir_all(a.out.join("logs"))
        .map_err(|e| format!("cannot create {}: {e}", a.out.display()))?;
    for (flag, v) in [
        ("--token-grace", a.token_grace),
        ("--link-grace", a.link_grace),
    ] {
        if !(v.is_finite() && (0.0..=86_400.0).contains(&v)) {
            return Err(format!("{flag} {v}: expected seconds between 0 and 86400"));
        }
    }
    // Real time with agents of its own: the router is a process of its own, so that the
    // agents fly on when this one dies; it ends after the mission's last token.
    // A secure one enforces the policy of the mission as flown (with --kill-random's
    // failure, its id differs from the file's), which it reads from DIR/mission.toml.
    let mut router = if own_router(&a) {
        let flown = a.out.join("mission.toml");
        if a.secure.is_some() {
            std::fs::write(&flown, &text)
                .map_err(|e| format!("cannot write {}: {e}", flown.display()))?;
        }
        let secure = a.secure.as_deref().map(|dir| (dir, flown.as_path()));
        Some(start::router(&a.listen, ROUTER_IDLE_S, &a.out, secure)?)
    } else {
        None
    };
    let connect: Vec<String> = match (&router, &a.connect[..]) {
        (Some(_), _) => vec![a.listen.clone()],
        (None, c) => c.to_vec(),
    };
    let given = match &connect[..] {
        [] => std::slice::from_ref(&a.listen),
        c => c,
    };
    let endpoints = runtime::endpoints(given, a.secure.is_some());
    let endpoint = endpoints.join(",");
    let cfg = match (connect.is_empty(), &a.secure) {
        (false, Some(dir)) => {
            // The routers (`orchestrator router --secure`) enforce the mission's policy.
            let cfg = runtime::config(Mode::Client, &[], &endpoints, a.zenoh_config.as_deref())?;
            let cfg = runtime::with_tls(cfg, Mode::Client, dir, runtime::ORCHESTRATOR_CERT)?;
            match a.clock {
                ClockMode::Realtime => short_lease(cfg, a.zenoh_config.is_some())?,
                ClockMode::Lockstep => cfg,
            }
        }
        (false, None) => runtime::config(Mode::Client, &[], &endpoints, a.zenoh_config.as_deref())?,
        (true, secure) => {
            let cfg = runtime::config(Mode::Router, &endpoints, &[], a.zenoh_config.as_deref())?;
            match secure {
                Some(dir) => {
                    let cfg =
                        runtime::with_tls(cfg, Mode::Router, dir, runtime::ORCHESTRATOR_CERT)?;
                    let ids: Vec<AgentId> = s.agents.iter().map(|a| a.id).collect();
                    runtime::with_acl(cfg, &acl::policy(mission, &ids).to_string())?
                }
                None => cfg,
            }
        }
    };
    let timeout = Duration::from_secs_f64(a.timeout);
    let started = Instant::now();
    let mut fleet = Fleet(Vec::new());
    let setup = rt.block_on(async {
        tokio::select! {
            r = start(&a, &s, &text, cfg, &endpoints, &mut fleet, router.as_mut()) => r,
            _ = interrupt.wait() => Err(INTERRUPTED.into()),
        }
    });
    let Started {
        session,
        _token,
        alive,
        telemetry,
        serve,
        queries,
    } = setup?;
    let startup_s = started.elapsed().as_secs_f64();
    tracing::info!(
        startup_s,
        "every agent is live; starting the lockstep clock"
    );
    let mut dep = Deployment {
        rt: &rt,
        session: session.clone(),
        alive,
        telemetry,
        fleet,
        mission,
        timeout,
        gone: Default::default(),
        out: Default::default(),
        returned: Default::default(),
        tokens: Default::default(),
        graces: agent::round::tokens::Graces::from_secs(Some(a.token_grace), None, a.link_grace),
        clock: agent_net::Clock::start(),
        blinked: Vec::new(),
        link_checked: (!connect.is_empty()).then(Instant::now),
        rounds: Vec::new(),
        killed: Vec::new(),
        realtime: (a.clock == ClockMode::Realtime).then_some((a.time_scale, None)),
        early: Vec::new(),
        refused: Default::default(),
        interrupt,
    };
    let t_mission = Instant::now();
    let bar = crate::progress::Rounds::new();
    let mut show = |p: Progress| bar.show(p);
    let flown = mission_loop::run_recorded(&s, &mut dep, mission_loop::TOLERANCE, &mut show);
    drop(bar);
    // Real time: the mission ends at t_f, not when its last round is in (an interrupt
    // meanwhile stops it, with the results flown).
    let waited = match &flown {
        Ok(_) => dep.wait_for(s.horizon.t_f).err(),
        Err(_) => None,
    };
    let mission_s = t_mission.elapsed().as_secs_f64();
    // Stop the agents whatever happened, give them a moment, then the fleet guard kills
    // the rest.
    rt.block_on(async {
        let _ = session
            .put(keys::control(mission), Control::Stop { mission }.to_json())
            .congestion_control(CongestionControl::Block)
            .await;
        let wait_until = Instant::now() + STOP_GRACE;
        for (_, c) in &mut dep.fleet.0 {
            while Instant::now() < wait_until {
                if let Ok(Some(_)) = c.try_wait() {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    });
    let Deployment {
        fleet,
        rounds,
        killed,
        refused,
        ..
    } = dep;
    drop(fleet);
    let run_record = |events: &[mission_loop::Event], in_process, error| RunRecord {
        schema: record::RUN_SCHEMA,
        scenario: s.name.clone(),
        mission_id: format!("{mission:016x}"),
        endpoint: endpoint.clone(),
        clock: match a.clock {
            ClockMode::Lockstep => record::Clock::Lockstep,
            ClockMode::Realtime => record::Clock::Realtime {
                time_scale: a.time_scale,
            },
        },
        deadlines_missed: events
            .iter()
            .filter(|e| e.kind == EventKind::DeadlineMissed)
            .count(),
        links_lost: events
            .iter()
            .filter(|e| e.kind == EventKind::LinkLost)
            .count(),
        lost: events.iter().filter(|e| e.kind == EventKind::Lost).count(),
        cuts: events.iter().filter(|e| e.kind == EventKind::Cut).count(),
        rejoined: events
            .iter()
            .filter(|e| e.kind == EventKind::Rejoined)
            .count(),
        agents: s.agents.len(),
        spawned: a.spawn,
        startup_s,
        mission_wall_s: mission_s,
        killed: killed
            .iter()
            .map(|&(t, agent)| record::Killed { t, agent })
            .collect(),
        per_agent_per_round: record::PerAgent::mean(&rounds),
        refused: record::total_refused(refused.values()),
        mission_queries: queries.counts(),
        rounds: rounds.clone(),
        in_process,
        error,
    };
    let (results, timings) = match flown {
        Ok(r) => r,
        Err(stopped) => {
            // What it had flown, and the deployment's numbers, for a person to read.
            let path = a.out.join("partial.json");
            crate::sim_cmd::write_json(&path, &stopped.partial)?;
            let run = run_record(&stopped.partial.events, None, Some(stopped.to_string()));
            crate::sim_cmd::write_json(&a.out.join("run.json"), &run)?;
            rt.block_on(async {
                serve.abort();
                let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
            });
            return Err(format!(
                "{stopped} (what was flown until then: {}, up to t = {} s)",
                path.display(),
                stopped.partial.t
            ));
        }
    };
    crate::sim_cmd::write_outputs(&a.out, &results, &timings)?;

    let comparison = if a.compare {
        let (local, _) =
            mission_loop::run(&s, &mission_loop::Options::for_scenario(&s), &mut |_| {})
                .map_err(|e| format!("the in-process run failed: {e}"))?;
        Some(record::compare(&results, &local))
    } else {
        None
    };
    let waited = waited.map(|e| e.to_string());
    let run = run_record(&results.events, comparison.clone(), waited.clone());
    crate::sim_cmd::write_json(&a.out.join("run.json"), &run)?;
    rt.block_on(async {
        let body = serde_json::to_vec(&results).unwrap_or_default();
        if let Err(e) = session
            .put(keys::results(mission), body)
            .congestion_control(CongestionControl::Block)
            .await
        {
            tracing::warn!("could not publish the results: {e}");
        }
        serve.abort();
        let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
    });
    println!(
        "{} (deployment, {} agent processes, {:?} clock): mission in {:.1} s wall, start-up {:.2} s; {}",
        s.name,
        s.agents.len(),
        a.clock,
        mission_s,
        startup_s,
        crate::sim_cmd::headline(&s, &results, &a.out)
    );
    if let Some(c) = comparison {
        println!("same as the in-process simulator: {}", c.same);
        let cuts = results
            .events
            .iter()
            .filter(|e| e.kind == EventKind::Cut)
            .count();
        if cuts > 0 {
            println!(
                "({cuts} plans were cut short by their deadline, so the missions may differ: see the `cut` events)"
            );
        } else if !c.same {
            return Err(format!(
                "the deployment differs from the in-process simulator: {}",
                c.first_difference.unwrap_or_default()
            ));
        }
    }
    match waited {
        Some(e) => Err(e),
        None => Ok(()),
    }
}
