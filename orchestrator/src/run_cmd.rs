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
//! mission time (SIGKILL with `--spawn`, else a failure command the agent obeys by exiting)
//! and waits until their tokens are gone before the next round. It writes the same
//! results.json, timings.json, figures and summary.md as `sim`, plus `run.json` (the
//! deployment's own numbers: start-up, wall time, frames and bytes per agent per round,
//! compute versus waiting), and publishes the results on `keys::results`. With `--spawn` it
//! launches the agents itself (one log file each in `DIR/logs/`) and kills every one of them
//! on exit, Ctrl-C and error.
//!
//! An agent lost without the orchestrator's doing (its liveliness token gone) is dropped
//! at the start of the window being decided, and that round restarts among the others
//! (epoch + 1 per lost agent, event `lost`); the agents still deciding the round see the
//! token go too and restart it by themselves under the same rule, without waiting for the
//! announcement. With `--clock realtime` mission time runs at `--time-scale` × wall time
//! instead: each round is announced when the window before it begins (or at the failure
//! that restarts it), failures happen at their wall time, and a round whose reports come in
//! after its window began is recorded as a missed deadline (Assumption 9; event
//! `deadline_missed`, counted in run.json). When any agent's report came late, that agent had
//! no new plan when the window began, and a new plan is proved safe only beside the plans
//! of its own round: so every agent flies the plan it had through that window (event
//! `late_plan`; the next round's announcement says so, and every reported start state of
//! that round is checked like any other). Late plans change the mission, as they would for
//! real, but never its safety.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use agent::mission::scenario::FailureSpec;
use agent::mission::Scenario;
use agent::mission_loop::{self, Decider, Decisions, MissionError, Progress, RoundCall};
use agent_net::{self as runtime, Mode};
use protocol::control::{Control, RoundReport, Telemetry};
use protocol::{keys, AgentId, MissionId};
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};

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
    /// Connect to an existing router instead of embedding one (the orchestrator is then a
    /// client).
    #[arg(long)]
    pub connect: Option<String>,
    /// A Zenoh configuration file (JSON5) for anything else.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// The agent binary to spawn (default: `agent` next to this binary).
    #[arg(long)]
    pub agent_bin: Option<PathBuf>,
    /// Seconds to wait for every agent's token, and then for each round's reports.
    #[arg(long, default_value_t = 60.0)]
    pub timeout: f64,
    /// Kill K random live agents at mission time T s (SIGKILL with --spawn, else a failure
    /// command they obey by exiting), besides the scenario's failures, e.g. 1@30. The
    /// agents are drawn with the scenario's seed.
    #[arg(long, value_parser = parse_kill)]
    pub kill_random: Option<(usize, f64)>,
    /// The mission clock: `lockstep` advances mission time only when every live agent has
    /// reported the round (results independent of CPU speed); `realtime` runs mission time
    /// at --time-scale × wall time, announces each round when its window's predecessor
    /// begins (or at the failure that restarts it), and records every round decided after
    /// its window began as a missed deadline (Assumption 9); when any plan came late, every
    /// agent flies its previous plan through that window.
    #[arg(long, value_enum, default_value_t = ClockMode::Lockstep)]
    pub clock: ClockMode,
    /// Mission seconds per wall second in `realtime` (e.g. 4: a 180 s mission in 45 s).
    #[arg(long, default_value_t = 1.0, value_parser = parse_scale)]
    pub time_scale: f64,
    /// Also fly the mission in the in-process simulator and compare partitions, positions
    /// and trajectories with the deployment's (written to run.json; a difference is an
    /// error, unless a real-time plan came late and was not flown).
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

/// Kills and reaps every spawned agent when dropped (normal exit, error, or panic).
struct Fleet(Vec<(AgentId, Child)>);

impl Drop for Fleet {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            let _ = c.kill();
        }
        for (_, c) in &mut self.0 {
            let _ = c.wait();
        }
    }
}

type Sub = Subscriber<FifoChannelHandler<Sample>>;

/// How long the clock takes in further lost tokens before it announces the restart of a
/// round (the agents still deciding it restart at once by themselves).
const LOSS_GRACE: Duration = Duration::from_millis(250);

/// Measured per round of the deployment.
#[derive(Debug, Clone, serde::Serialize)]
struct RoundNet {
    index: u32,
    epoch: u32,
    t: f64,
    agents: usize,
    /// Wall time from the round's announcement to the last report, s.
    wall_s: f64,
    frames_per_agent: f64,
    bytes_per_agent: f64,
    /// Mean CPU time of an agent in the round (all stages), ms.
    compute_ms_per_agent: f64,
    /// compute_ms_per_agent over the round's wall time: the rest of the round an agent
    /// waited (on the network and on the other processes sharing the CPU).
    compute_share: f64,
    dropped_per_agent: f64,
}

/// The lockstep clock's side of the deployment: publishes rounds, collects reports,
/// injects failures.
struct Deployment<'r> {
    rt: &'r tokio::runtime::Runtime,
    session: zenoh::Session,
    alive: Sub,
    telemetry: Sub,
    fleet: Fleet,
    mission: MissionId,
    timeout: Duration,
    gone: std::collections::BTreeSet<AgentId>,
    rounds: Vec<RoundNet>,
    killed: Vec<(f64, AgentId)>,
    /// `realtime`: mission seconds per wall second, and the wall time of t = 0 (set when
    /// round 0, decided before the start, is in).
    realtime: Option<(f64, Option<Instant>)>,
    /// The agents late in the last round decided (told with the next round).
    late: Vec<AgentId>,
    /// Reports of a later epoch of the round being decided, kept for it with the mission
    /// time they came in at.
    early: Vec<(RoundReport, Option<f64>)>,
}

fn driver(m: impl Into<String>) -> MissionError {
    MissionError::Driver(m.into())
}

impl Deployment<'_> {
    /// With the real-time clock, waits until mission time `t` (once the clock runs).
    fn wait_for(&self, t: f64) {
        if let Some((scale, Some(t0))) = self.realtime {
            let at = t0 + Duration::from_secs_f64((t / scale).max(0.0));
            let now = Instant::now();
            if at > now {
                std::thread::sleep(at - now);
            }
        }
    }

    /// Mission time now (real-time clock running), s.
    fn mission_now(&self) -> Option<f64> {
        match self.realtime {
            Some((scale, Some(t0))) => Some(t0.elapsed().as_secs_f64() * scale),
            _ => None,
        }
    }

    /// Notes an agent's lost token from a liveliness sample; returns the agent when it is
    /// newly gone.
    fn note_gone(&mut self, sample: &Sample) -> Option<AgentId> {
        if sample.kind() != SampleKind::Delete {
            return None;
        }
        let id = keys::agent_of_frames_key(sample.key_expr().as_str())?;
        self.gone.insert(id).then_some(id)
    }
}

impl Decider for Deployment<'_> {
    fn decide(&mut self, _s: &Scenario, call: &RoundCall) -> Result<Decisions, MissionError> {
        let members: Vec<AgentId> = call.live.iter().map(|a| a.id).collect();
        let (mission, timeout) = (self.mission, self.timeout);
        let control = Control::Round {
            mission,
            round: call.index,
            epoch: call.epoch,
            t: call.t,
            members: members.clone(),
            late: self.late.clone(),
        };
        // Real time: the round is computed while the window before it is flown.
        self.wait_for(call.computed_at);
        let t0 = Instant::now();
        let rt = self.rt;
        // Reports by agent, with the mission time they came in at (real-time clock).
        let mut got: std::collections::BTreeMap<AgentId, (RoundReport, Option<f64>)> =
            Default::default();
        // Agents that restarted this round by themselves (they saw a member's token go
        // first) may have reported it before it was announced here.
        for (r, at) in std::mem::take(&mut self.early) {
            if r.round == call.index && r.epoch == call.epoch && members.contains(&r.agent) {
                got.insert(r.agent, (r, at));
            } else if r.round == call.index && r.epoch > call.epoch {
                self.early.push((r, at));
            }
        }
        // Members whose tokens were already gone (lost between rounds).
        let gone: Vec<AgentId> = members
            .iter()
            .copied()
            .filter(|i| self.gone.contains(i))
            .collect();
        if !gone.is_empty() {
            return Ok(Decisions {
                reports: Vec::new(),
                wall_ms: 0.0,
                late_s: None,
                late: Vec::new(),
                lost: gone,
            });
        }
        let lost = rt.block_on(async {
            self.session
                .put(keys::control(mission), control.to_json())
                .congestion_control(CongestionControl::Block)
                .await
                .map_err(|e| driver(format!("publishing round {}: {e}", call.index)))?;
            let deadline = tokio::time::Instant::now() + timeout;
            while got.len() < members.len() {
                tokio::select! {
                    r = self.telemetry.recv_async() => {
                        let Ok(sample) = r else {
                            return Err(driver("the telemetry subscription closed"));
                        };
                        match Telemetry::from_json(&sample.payload().to_bytes()) {
                            Ok(Telemetry::Round(r))
                                if r.mission == mission
                                    && r.round == call.index
                                    && r.epoch == call.epoch
                                    && members.contains(&r.agent) =>
                            {
                                got.insert(r.agent, (*r, self.mission_now()));
                            }
                            Ok(Telemetry::Round(r))
                                if r.mission == mission
                                    && r.round == call.index
                                    && r.epoch > call.epoch =>
                            {
                                self.early.push((*r, self.mission_now()));
                            }
                            Ok(Telemetry::Error { agent, mission: m, round, reason, .. })
                                if m == mission && members.contains(&agent) =>
                            {
                                return Err(MissionError::Agent { agent, round, t: call.t, reason });
                            }
                            Ok(_) => {}
                            Err(e) => tracing::warn!("ignored telemetry: {e}"),
                        }
                    }
                    r = self.alive.recv_async() => {
                        let Ok(sample) = r else {
                            return Err(driver("the liveliness subscription closed"));
                        };
                        if let Some(id) = self.note_gone(&sample) {
                            if members.contains(&id) {
                                // The members still deciding the round restart it by
                                // themselves; the announcement (for those already done)
                                // waits a moment to take in other tokens going at the
                                // same time, so that one restart covers them all.
                                let mut lost = vec![id];
                                let until = tokio::time::Instant::now() + LOSS_GRACE;
                                while let Ok(Ok(s)) = tokio::time::timeout_at(until, self.alive.recv_async()).await {
                                    if let Some(more) = self.note_gone(&s) {
                                        if members.contains(&more) {
                                            lost.push(more);
                                        }
                                    }
                                }
                                tracing::warn!(agents = ?lost, round = call.index, "lost agents' tokens during the round: restarting it without them");
                                return Ok(lost);
                            }
                        }
                    }
                    _ = tokio::time::sleep_until(deadline) => {
                        let missing: Vec<String> = members
                            .iter()
                            .filter(|i| !got.contains_key(*i))
                            .map(|i| i.to_string())
                            .collect();
                        return Err(driver(format!(
                            "round {} (t = {} s): no report within {} s from agents {}",
                            call.index,
                            call.t,
                            timeout.as_secs_f64(),
                            missing.join(", ")
                        )));
                    }
                    _ = tokio::signal::ctrl_c() => {
                        return Err(driver("interrupted (Ctrl-C): every agent process was stopped"));
                    }
                }
            }
            Ok(Vec::new())
        })?;
        if !lost.is_empty() {
            return Ok(Decisions {
                reports: Vec::new(),
                wall_ms: t0.elapsed().as_secs_f64() * 1e3,
                late_s: None,
                late: Vec::new(),
                lost,
            });
        }
        let wall_s = t0.elapsed().as_secs_f64();
        // Real time: an agent whose report came after the window began did not have its
        // plan when it had to fly (round 0 is decided before the clock starts).
        let late: Vec<AgentId> = got
            .iter()
            .filter(|(_, (_, at))| at.is_some_and(|at| at > call.t))
            .map(|(&id, _)| id)
            .collect();
        // How long after the window began the last report came.
        let late_s = got
            .values()
            .filter_map(|(_, at)| *at)
            .reduce(f64::max)
            .map(|at| at - call.t)
            .filter(|&l| l > 0.0);
        let reports: Vec<RoundReport> = got.into_values().map(|(r, _)| r).collect();
        let n = reports.len().max(1) as f64;
        let mean = |f: &dyn Fn(&RoundReport) -> f64| reports.iter().map(f).sum::<f64>() / n;
        let compute = mean(&|r| {
            r.times.costs_ms + r.times.coalition_ms + r.times.position_ms + r.times.planning_ms
        });
        self.rounds.push(RoundNet {
            index: call.index,
            epoch: call.epoch,
            t: call.t,
            agents: reports.len(),
            wall_s,
            frames_per_agent: mean(&|r| (r.coalition_frames + r.planning_frames) as f64),
            bytes_per_agent: mean(&|r| r.bytes as f64),
            compute_ms_per_agent: compute,
            compute_share: compute / (wall_s * 1e3).max(1e-9),
            dropped_per_agent: mean(&|r| r.dropped as f64),
        });
        tracing::info!(
            round = call.index,
            epoch = call.epoch,
            t = call.t,
            agents = reports.len(),
            wall_s,
            "round decided by the agent processes"
        );
        if let Some((scale, None)) = self.realtime {
            // Round 0 is decided before the start: the clock starts now.
            self.realtime = Some((scale, Some(Instant::now())));
        }
        if let Some(l) = late_s {
            tracing::warn!(
                round = call.index,
                late_s = l,
                late_agents = late.len(),
                "the round missed its deadline: every agent flies its previous plan through the window"
            );
        }
        // The next round's announcements say who was late (every agent then keeps its plan).
        self.late = late.clone();
        Ok(Decisions {
            reports,
            wall_ms: wall_s * 1e3,
            late_s,
            late,
            lost: Vec::new(),
        })
    }

    fn fail(&mut self, agents: &[AgentId], t: f64) -> Result<(), MissionError> {
        self.wait_for(t);
        let mission = self.mission;
        let mut by_command = Vec::new();
        for &id in agents {
            match self.fleet.0.iter_mut().find(|(i, _)| *i == id) {
                Some((_, child)) => {
                    let _ = child.kill();
                }
                None => by_command.push(id),
            }
            self.killed.push((t, id));
        }
        tracing::warn!(?agents, t, "failures injected");
        let rt = self.rt;
        rt.block_on(async {
            if !by_command.is_empty() {
                self.session
                    .put(
                        keys::control(mission),
                        Control::Fail {
                            mission,
                            agents: by_command,
                        }
                        .to_json(),
                    )
                    .congestion_control(CongestionControl::Block)
                    .await
                    .map_err(|e| driver(format!("publishing a failure: {e}")))?;
            }
            // The next round waits until every failed agent's token is gone.
            let deadline = tokio::time::Instant::now() + self.timeout;
            while agents.iter().any(|i| !self.gone.contains(i)) {
                tokio::select! {
                    r = self.alive.recv_async() => {
                        let Ok(sample) = r else {
                            return Err(driver("the liveliness subscription closed"));
                        };
                        self.note_gone(&sample);
                    }
                    _ = tokio::time::sleep_until(deadline) => {
                        let left: Vec<String> = agents
                            .iter()
                            .filter(|i| !self.gone.contains(*i))
                            .map(|i| i.to_string())
                            .collect();
                        return Err(driver(format!(
                            "failed agents {} still hold their tokens after {} s",
                            left.join(", "),
                            self.timeout.as_secs_f64()
                        )));
                    }
                    _ = tokio::signal::ctrl_c() => {
                        return Err(driver("interrupted (Ctrl-C): every agent process was stopped"));
                    }
                }
            }
            Ok(())
        })
    }
}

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

pub fn run(a: Args) -> Result<(), String> {
    let rt = runtime::async_runtime()?;
    let mut s = Scenario::load(&a.scenario).map_err(|e| e.to_string())?;
    s.check_memory(crate::gib_bytes(a.memory_limit_gib))?;
    if let Some((k, t)) = a.kill_random {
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
    std::fs::create_dir_all(a.out.join("logs"))
        .map_err(|e| format!("cannot create {}: {e}", a.out.display()))?;
    let cfg = match &a.connect {
        Some(c) => runtime::config(
            Mode::Client,
            &[],
            std::slice::from_ref(c),
            a.zenoh_config.as_deref(),
        )?,
        None => runtime::config(
            Mode::Router,
            std::slice::from_ref(&a.listen),
            &[],
            a.zenoh_config.as_deref(),
        )?,
    };
    let endpoint = a.connect.clone().unwrap_or_else(|| a.listen.clone());
    let timeout = Duration::from_secs_f64(a.timeout);
    let started = Instant::now();
    let mut fleet = Fleet(Vec::new());
    let setup = rt.block_on(async {
        tokio::select! {
            r = start(&a, &s, &text, cfg, &endpoint, &mut fleet) => r,
            _ = tokio::signal::ctrl_c() => Err("interrupted (Ctrl-C): every agent process was stopped".into()),
        }
    });
    let Started {
        session,
        _token,
        alive,
        telemetry,
        serve,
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
        rounds: Vec::new(),
        killed: Vec::new(),
        realtime: (a.clock == ClockMode::Realtime).then_some((a.time_scale, None)),
        late: Vec::new(),
        early: Vec::new(),
    };
    let t_mission = Instant::now();
    let bar = crate::progress::Rounds::new();
    let mut show = |p: Progress| bar.show(p);
    let tolerance = mission_loop::Options::for_scenario(&s).tolerance;
    let flown = mission_loop::run_with(&s, &mut dep, tolerance, &mut show);
    drop(bar);
    // Real time: the mission ends at t_f, not when its last round is in.
    if flown.is_ok() {
        dep.wait_for(s.horizon.t_f);
    }
    let mission_s = t_mission.elapsed().as_secs_f64();
    // Stop the agents whatever happened, give them a moment, then the fleet guard kills
    // the rest.
    rt.block_on(async {
        let _ = session
            .put(keys::control(mission), Control::Stop { mission }.to_json())
            .congestion_control(CongestionControl::Block)
            .await;
        let wait_until = Instant::now() + Duration::from_secs(5);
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
        ..
    } = dep;
    drop(fleet);
    let (results, timings) = flown.map_err(|e| e.to_string())?;
    crate::sim_cmd::write_outputs(&a.out, &results, &timings)?;

    let comparison = if a.compare {
        let (local, _) =
            mission_loop::run(&s, &mission_loop::Options::for_scenario(&s), &mut |_| {})
                .map_err(|e| format!("the in-process run failed: {e}"))?;
        Some(compare(&results, &local))
    } else {
        None
    };
    let n_rounds = rounds.len().max(1) as f64;
    let mean = |f: &dyn Fn(&RoundNet) -> f64| rounds.iter().map(f).sum::<f64>() / n_rounds;
    let run = serde_json::json!({
        "schema": "swarm-decide/run/v2",
        "scenario": s.name,
        "mission_id": format!("{mission:016x}"),
        "endpoint": endpoint,
        "clock": match a.clock {
            ClockMode::Lockstep => serde_json::json!("lockstep"),
            ClockMode::Realtime => serde_json::json!({"realtime": {"time_scale": a.time_scale}}),
        },
        "deadlines_missed": results.events.iter().filter(|e| e.kind == mission_loop::EventKind::DeadlineMissed).count(),
        "agents": s.agents.len(),
        "spawned": a.spawn,
        "startup_s": startup_s,
        "mission_wall_s": mission_s,
        "killed": killed.iter().map(|(t, id)| serde_json::json!({"t": t, "agent": id})).collect::<Vec<_>>(),
        "per_agent_per_round": {
            "frames": mean(&|r| r.frames_per_agent),
            "bytes": mean(&|r| r.bytes_per_agent),
            "compute_ms": mean(&|r| r.compute_ms_per_agent),
            "compute_share": mean(&|r| r.compute_share),
            "dropped": mean(&|r| r.dropped_per_agent),
        },
        "rounds": rounds,
        "in_process": comparison,
    });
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
        println!("same as the in-process simulator: {}", c["same"]);
        let late_plans = results
            .events
            .iter()
            .filter(|e| e.kind == mission_loop::EventKind::LatePlan)
            .count();
        if late_plans > 0 {
            println!(
                "({late_plans} late plans were not flown, so the missions may differ: see the `late_plan` events)"
            );
        } else if c["same"] != serde_json::Value::Bool(true) {
            return Err(format!(
                "the deployment differs from the in-process simulator: {}",
                c["first_difference"]
            ));
        }
    }
    Ok(())
}

/// Partitions, positions and trajectories of a deployment against the in-process run.
fn compare(net: &mission_loop::Results, local: &mission_loop::Results) -> serde_json::Value {
    let mut diff: Option<String> = None;
    let mut note = |what: String| {
        if diff.is_none() {
            diff = Some(what);
        }
    };
    if net.rounds.len() != local.rounds.len() {
        note(format!(
            "{} rounds vs {}",
            net.rounds.len(),
            local.rounds.len()
        ));
    }
    for (a, b) in net.rounds.iter().zip(&local.rounds) {
        if a.members != b.members {
            note(format!("round {}: members differ", a.index));
        }
        if a.assignment != b.assignment {
            note(format!("round {}: partition or positions differ", a.index));
        }
    }
    let mut max_dp: f64 = 0.0;
    for (a, b) in net.agents.iter().zip(&local.agents) {
        if a.samples.len() != b.samples.len() {
            note(format!(
                "agent {}: {} samples vs {}",
                a.id,
                a.samples.len(),
                b.samples.len()
            ));
        }
        for (x, y) in a.samples.iter().zip(&b.samples) {
            max_dp = max_dp.max(agent::geometry::dist(x.p, y.p));
        }
    }
    if max_dp > 0.0 {
        note(format!("trajectories differ by up to {max_dp} m"));
    }
    serde_json::json!({
        "same": diff.is_none(),
        "first_difference": diff,
        "max_position_difference_m": max_dp,
        "j_a": [net.outcome.j_a, local.outcome.j_a],
    })
}

/// Opens the session, serves the mission, spawns the agents (with `--spawn`) and waits for
/// every expected token.
async fn start(
    a: &Args,
    s: &Scenario,
    text: &str,
    cfg: zenoh::Config,
    endpoint: &str,
    fleet: &mut Fleet,
) -> Result<Started, String> {
    let mission = s.mission_id();
    let session = zenoh::open(cfg)
        .await
        .map_err(|e| format!("cannot open the Zenoh session on {endpoint}: {e}"))?;
    tracing::info!(%endpoint, mission = %format!("{mission:016x}"), "orchestrator up");

    // Subscribers and the token first: agents can only join once the mission is served,
    // so none of their tokens is declared before the subscriber that must see it.
    let token = session
        .liveliness()
        .declare_token(keys::orchestrator_alive(mission))
        .await
        .map_err(|e| e.to_string())?;
    let alive = session
        .liveliness()
        .declare_subscriber(keys::all_alive(mission))
        .history(true)
        .await
        .map_err(|e| e.to_string())?;
    let telemetry = session
        .declare_subscriber(keys::all_telemetry(mission))
        .await
        .map_err(|e| e.to_string())?;
    let queryable = session
        .declare_queryable(keys::scenario())
        .await
        .map_err(|e| e.to_string())?;
    let scenario_text = text.to_string();
    let serve = tokio::spawn(async move {
        while let Ok(q) = queryable.recv_async().await {
            let _ = q
                .reply(keys::scenario(), scenario_text.clone().into_bytes())
                .await;
        }
    });
    let expected: Vec<AgentId> = s.agents.iter().map(|a| a.id).collect();
    if a.spawn {
        let bin = match &a.agent_bin {
            Some(b) => b.clone(),
            None => std::env::current_exe()
                .map_err(|e| e.to_string())?
                .with_file_name(format!("agent{}", std::env::consts::EXE_SUFFIX)),
        };
        for &id in &expected {
            let log = std::fs::File::create(a.out.join("logs").join(format!("agent-{id}.log")))
                .map_err(|e| format!("cannot create the log of agent {id}: {e}"))?;
            let child = Command::new(&bin)
                .args(["--id", &id.to_string(), "--connect", endpoint])
                .args(["--timeout", &a.timeout.to_string()])
                .stdin(Stdio::null())
                .stdout(log.try_clone().map_err(|e| e.to_string())?)
                .stderr(log)
                .spawn()
                .map_err(|e| format!("cannot start {}: {e}", bin.display()))?;
            fleet.0.push((id, child));
        }
        tracing::info!("spawned {} agent processes", fleet.0.len());
    }
    let deadline = Instant::now() + Duration::from_secs_f64(a.timeout);
    let mut seen = std::collections::BTreeSet::new();
    while seen.len() < expected.len() {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            let missing: Vec<String> = expected
                .iter()
                .filter(|i| !seen.contains(*i))
                .map(|i| i.to_string())
                .collect();
            return Err(format!(
                "{} of {} agents never showed up within {} s: {}",
                missing.len(),
                expected.len(),
                a.timeout,
                missing.join(", ")
            ));
        }
        if let Ok(Ok(sample)) = tokio::time::timeout(left, alive.recv_async()).await {
            let Some(id) = keys::agent_of_frames_key(sample.key_expr().as_str()) else {
                continue;
            };
            if !expected.contains(&id) {
                tracing::warn!(id, "an agent that is not in the mission joined; ignored");
                continue;
            }
            match sample.kind() {
                SampleKind::Put => {
                    seen.insert(id);
                }
                SampleKind::Delete => {
                    return Err(format!("agent {id} left before the start"));
                }
            }
        }
    }
    Ok(Started {
        session,
        _token: token,
        alive,
        telemetry,
        serve,
    })
}

/// What [`start`] set up.
struct Started {
    session: zenoh::Session,
    _token: zenoh::liveliness::LivelinessToken,
    alive: Sub,
    telemetry: Sub,
    serve: tokio::task::JoinHandle<()>,
}
