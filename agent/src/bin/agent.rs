//! `agent --id I --connect tcp/HOST:PORT`: one swarm-decide agent, one OS process.
//!
//! It connects to the orchestrator's Zenoh router, fetches the mission (the scenario),
//! declares its subscribers and then its liveliness token, waits for the orchestrator's
//! start, and runs the decision round through the same state machines as the in-process
//! simulator: coalition formation (Alg. 1, 2, 5 and the improvement phase) and position
//! allocation for its coalition. It publishes its decision as telemetry, keeps answering
//! until told to stop (or until the orchestrator's token is gone), and exits. Path planning
//! and the moving horizon do not run in this binary yet (issue 4).
//!
//! Logs go to stderr through `tracing` (`RUST_LOG`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::Parser;
use protocol::control::{Control, Decided, Telemetry};
use protocol::{keys, AgentId, RoundTag};
use swarm_agent::allocate::{agent_seed, place_task, Options};
use swarm_agent::coalition::CoalitionAgent;
use swarm_agent::geometry::ObstacleMap;
use swarm_agent::mission::costs::{abstract_row, centers, start_states};
use swarm_agent::mission::Scenario;
use swarm_agent::partition::slot_task;
use swarm_agent::runtime::{self, Clock, Mode, Stop};
use zenoh::sample::SampleKind;

/// One swarm-decide agent process.
#[derive(Parser)]
#[command(name = "agent", version, about, long_about)]
struct Args {
    /// This agent's id in the scenario.
    #[arg(long)]
    id: AgentId,
    /// Zenoh endpoint(s) of the orchestrator's router, e.g. tcp/127.0.0.1:7447.
    #[arg(long, required_unless_present = "config")]
    connect: Vec<String>,
    /// A Zenoh configuration file (JSON5) for anything else; --connect still applies.
    #[arg(long)]
    config: Option<PathBuf>,
    /// How long to wait for the mission and the start, s.
    #[arg(long, default_value_t = 60.0)]
    timeout: f64,
}

fn main() -> ExitCode {
    runtime::init_logging();
    let args = Args::parse();
    let rt = match runtime::async_runtime() {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    match rt.block_on(run(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

async fn fetch_scenario(session: &zenoh::Session, deadline: Instant) -> Result<Scenario, String> {
    loop {
        let replies = session
            .get(keys::scenario())
            .timeout(Duration::from_secs(2))
            .await
            .map_err(|e| format!("asking for the mission: {e}"))?;
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                let text = String::from_utf8(sample.payload().to_bytes().into_owned())
                    .map_err(|_| "the mission is not UTF-8 text".to_string())?;
                let s: Scenario = toml::from_str(&text)
                    .map_err(|e| format!("the mission does not parse: {e}"))?;
                let errors = s.validate();
                if !errors.is_empty() {
                    return Err(format!("the mission is not valid: {}", errors[0]));
                }
                return Ok(s);
            }
        }
        if Instant::now() > deadline {
            return Err(format!(
                "no orchestrator answered on {} in time",
                keys::scenario()
            ));
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

async fn run(args: Args) -> Result<(), String> {
    let deadline = Instant::now() + Duration::from_secs_f64(args.timeout);
    let cfg = runtime::config(Mode::Client, &[], &args.connect, args.config.as_deref())?;
    // The router may not listen yet (agents started together with the orchestrator): retry.
    let session = loop {
        match zenoh::open(cfg.clone()).await {
            Ok(s) => break s,
            Err(e) if Instant::now() < deadline => {
                tracing::debug!("router not reachable yet ({e}); retrying");
                tokio::time::sleep(Duration::from_millis(250)).await;
            }
            Err(e) => return Err(format!("cannot open a Zenoh session: {e}")),
        }
    };
    let s = fetch_scenario(&session, deadline).await?;
    let mission = s.mission_id();
    let me = s
        .agents
        .iter()
        .position(|a| a.id == args.id)
        .ok_or_else(|| format!("agent {} is not in mission {}", args.id, s.name))?;
    tracing::info!(agent = args.id, mission = %format!("{mission:016x}"), "joined {}", s.name);

    // Subscribers first, then the token (NOTES.md: no buffering before matching).
    let frames = session
        .declare_subscriber(keys::all_agent_frames(mission))
        .await
        .map_err(|e| e.to_string())?;
    let control = session
        .declare_subscriber(keys::control(mission))
        .await
        .map_err(|e| e.to_string())?;
    let orchestrator = session
        .liveliness()
        .declare_subscriber(keys::orchestrator_alive(mission))
        .history(true)
        .await
        .map_err(|e| e.to_string())?;
    let alive = session
        .liveliness()
        .declare_subscriber(keys::all_alive(mission))
        .history(true)
        .await
        .map_err(|e| e.to_string())?;
    let _token = session
        .liveliness()
        .declare_token(keys::alive(mission, args.id))
        .await
        .map_err(|e| e.to_string())?;

    let mut expected: Vec<AgentId> = s.agents.iter().map(|a| a.id).collect();
    expected.sort_unstable();
    // Everything that can interrupt a round: the orchestrator's word, its lost token, or
    // a member's lost token (that member's failure).
    let failed = std::cell::RefCell::new(std::collections::BTreeSet::<AgentId>::new());
    let started = std::cell::Cell::new(false);
    let poll = || -> Option<Event> {
        while let Ok(Some(sample)) = control.try_recv() {
            match Control::from_json(&sample.payload().to_bytes()) {
                Ok(c) if c.mission() != mission => {}
                Ok(Control::Start { .. }) => started.set(true),
                Ok(Control::Stop { .. }) => {
                    return Some(Event::Exit("stopped by the orchestrator".into()))
                }
                Ok(Control::Fail { agents, .. }) if agents.contains(&args.id) => {
                    return Some(Event::Exit("failed by the orchestrator".into()))
                }
                Ok(_) => {}
                Err(e) => tracing::warn!("ignored a control message: {e}"),
            }
        }
        while let Ok(Some(sample)) = orchestrator.try_recv() {
            if sample.kind() == SampleKind::Delete {
                return Some(Event::Exit("the orchestrator is gone".into()));
            }
        }
        let mut new = false;
        while let Ok(Some(sample)) = alive.try_recv() {
            if sample.kind() != SampleKind::Delete {
                continue;
            }
            if let Some(id) = keys::agent_of_frames_key(sample.key_expr().as_str()) {
                if id != args.id && expected.contains(&id) && failed.borrow_mut().insert(id) {
                    tracing::warn!(agent = id, "lost a member's token: it failed");
                    new = true;
                }
            }
        }
        new.then_some(Event::Failed)
    };
    while !started.get() {
        match poll() {
            Some(Event::Exit(why)) => {
                tracing::info!("{why} before the start");
                let _ = session.close().await;
                return Ok(());
            }
            Some(Event::Failed) | None => {}
        }
        if Instant::now() > deadline {
            return Err("no start from the orchestrator in time".into());
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }

    let mut opts = Options::for_scenario(&s);
    // Frames of an epoch an agent has not reached yet are stale to it and dropped, so after
    // a failure the first frames of the survivors' new epoch can miss the slower ones:
    // re-broadcast (and re-request missing profiles) while nothing else is sent.
    opts.cfg.retransmit_us = Some(200_000);
    let map = ObstacleMap::new(&s.circles());
    let states = start_states(&s);
    let clock = Clock::start();
    // One epoch per set of live members: a failure restarts the round with the survivors
    // (every agent derives the same epoch and members from the failures it has seen;
    // frames of other epochs are stale to the cores).
    loop {
        let lost = failed.borrow().clone();
        let ids: Vec<AgentId> = expected
            .iter()
            .copied()
            .filter(|i| !lost.contains(i))
            .collect();
        let tag = RoundTag {
            round: 0,
            epoch: lost.len() as u32,
        };
        let t_cpu = Instant::now();
        let row = abstract_row(&s.model, &map, &centers(&s), &states[me])
            .map_err(|e| format!("agent {}: {e}", args.id))?;
        let mut node = CoalitionAgent::new(
            opts.cfg,
            mission,
            tag,
            args.id,
            &ids,
            true,
            row.w,
            row.c,
            s.requirements(),
            None,
            agent_seed(&s, args.id, tag),
        )?;
        let setup_ns = t_cpu.elapsed().as_nanos() as u64;
        let (counters, why) = runtime::drive(
            &session, mission, args.id, &mut node, clock, &frames, poll, true,
        )
        .await?;
        match why {
            Stop::Interrupted(Event::Exit(why)) => {
                tracing::info!("{why} during coalition formation");
                let _ = session.close().await;
                return Ok(());
            }
            Stop::Interrupted(Event::Failed) => continue,
            Stop::Closed => return Err("the frame subscription closed".into()),
            Stop::Done => {}
        }
        let decision = node.decision().cloned().ok_or("no decision")?;
        // Position allocation for this agent's coalition: a pure function of the decision
        // and the members' states (all known at t = 0).
        let k_me = ids.iter().position(|&i| i == args.id).expect("member");
        let my_task = slot_task(decision.partition[k_me]);
        let t_pos = Instant::now();
        let mut position = None;
        if let (Some(j), Some(inst)) = (my_task, node.instance()) {
            let ks: Vec<usize> = (0..ids.len())
                .filter(|&k| slot_task(decision.partition[k]) == Some(j))
                .collect();
            let member_states: Vec<_> = ids
                .iter()
                .map(|i| states[s.agents.iter().position(|a| a.id == *i).expect("agent")])
                .collect();
            let (_, alloc) = place_task(
                &s,
                &map,
                opts.method,
                inst,
                &member_states,
                &ids,
                &ks,
                j,
                f64::INFINITY,
            )
            .map_err(|e| e.to_string())?;
            let q = ks.iter().position(|&k| k == k_me).expect("in coalition");
            position = Some((j, alloc.positions[q]));
        }
        let compute_ms =
            (setup_ns + counters.busy_ns + t_pos.elapsed().as_nanos() as u64) as f64 / 1e6;
        let stats = node.stats();
        let t = Telemetry::Decided(Decided {
            agent: args.id,
            mission,
            round: 0,
            epoch: tag.epoch,
            partition: decision.partition.iter().map(|&x| slot_task(x)).collect(),
            members: ids.clone(),
            iterations: decision.iterations,
            guard: decision.guard,
            position,
            sent: stats.sent,
            bytes: counters.bytes,
            dropped: stats.dropped,
            compute_ms,
        });
        session
            .put(keys::telemetry(mission, args.id), t.to_json())
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .await
            .map_err(|e| e.to_string())?;
        tracing::info!(epoch = tag.epoch, ?my_task, ?position, "decided");
        // Keep serving frames (late members may still need ours) until told to stop, or
        // until a member fails (then decide again with the survivors).
        let (_, why) = runtime::drive(
            &session, mission, args.id, &mut node, clock, &frames, poll, false,
        )
        .await?;
        match why {
            Stop::Interrupted(Event::Failed) => continue,
            other => {
                tracing::info!("exiting: {other:?}");
                let _ = session.close().await;
                return Ok(());
            }
        }
    }
}

/// What interrupts a round.
#[derive(Debug)]
enum Event {
    Exit(String),
    Failed,
}
