//! `agent --id I --connect tcp/HOST:PORT`: one swarm-decide agent, one OS process.
//!
//! It connects to the orchestrator's Zenoh router, fetches the mission (the scenario),
//! declares its subscribers and then its liveliness token, and then flies the mission: for
//! every round the orchestrator's clock announces (round, epoch, window start, members) it
//! follows its own plan to the window's start, runs the round through the same state machine
//! as the in-process simulator ([`swarm_agent::round_agent::RoundAgent`]: its cost row,
//! coalition formation, keep-or-adopt and position allocation, Algorithm 3), publishes its
//! report (state, decision, plan, counters, CPU time per stage) as telemetry, and keeps
//! answering its neighbours' frames until the next round. A higher epoch of the same round
//! restarts it with the members the clock names (an agent was lost). It watches every
//! agent's liveliness token too: a member whose token goes while this agent still decides
//! the round has failed, and the agent restarts the round without it at once (epoch + 1
//! per lost member, the rule the clock applies too), so a round never waits for a dead
//! neighbour. When the real-time clock says its last plan came after its window began, it
//! flies the plan it had through that window. It exits on a stop or failure command, or
//! when the orchestrator's token or its own is gone.
//!
//! Logs go to stderr through `tracing` (`RUST_LOG`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Parser;
use protocol::control::{Control, Telemetry};
use protocol::{keys, AgentId, MissionId, RoundTag};
use swarm_agent::allocate::agent_seed;
use swarm_agent::geometry::ObstacleMap;
use swarm_agent::mission::Scenario;
use swarm_agent::planner::grid::Grid;
use swarm_agent::planner::plan::Plan;
use swarm_agent::round_agent::{self, Context, Memory, Own, RoundAgent, Settings, Stashing};
use swarm_agent::runtime::{self, Clock, Mode, Stop};
use zenoh::sample::SampleKind;

/// Frames the subscription queues (and the stash keeps) at most.
const FRAME_QUEUE: usize = 65_536;
/// Re-broadcast period of the latest coalition state and nominal, µs.
const RETRANSMIT_US: u64 = 2_000_000;
/// Why an agent whose own token went exits: the others count it as failed.
const LOST_MYSELF: &str = "my own liveliness token went: the swarm counts me as failed";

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
    /// How long to wait for the mission and for the first round, s.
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

/// A round the clock announced.
#[derive(Debug, Clone, PartialEq)]
struct Order {
    tag: RoundTag,
    t: f64,
    members: Vec<AgentId>,
    /// Agents whose plan of the previous round came late (real-time clock).
    late: Vec<AgentId>,
}

impl Order {
    /// The same round without the members in `gone`: one epoch later per member removed.
    fn without(mut self, gone: &std::collections::BTreeSet<AgentId>) -> Order {
        let before = self.members.len();
        self.members.retain(|i| !gone.contains(i));
        self.tag.epoch += (before - self.members.len()) as u32;
        self
    }
}

/// What the control and liveliness subscriptions deliver.
enum Incoming {
    Control(zenoh::sample::Sample),
    Orchestrator(zenoh::sample::Sample),
    Agent(zenoh::sample::Sample),
}

/// What interrupts waiting or a round.
#[derive(Debug)]
enum Event {
    Exit(String),
    Round(Order),
    /// A member of the round being decided lost its token: it failed.
    Lost(AgentId),
}

/// The agent's own flight: its state at `t`, the plan in force (on the grid from `t`), and
/// what it carries into the next round.
struct Flight {
    t: f64,
    p: [f64; 2],
    v: [f64; 2],
    k_a: f64,
    plan: Option<Plan>,
    memory: Option<Memory>,
    /// The last round it finished, not yet in force: (tag, memory, plan).
    pending: Option<(RoundTag, Memory, Plan)>,
}

impl Flight {
    /// Makes the finished round in force once a later round is announced (its plan too,
    /// unless the clock says it came late: then the plan before it, on the grid from
    /// `self.t`, if there is one), and flies the plan in force from `self.t` to `t` (the
    /// mission loop's exact arithmetic).
    fn advance(&mut self, s: &Scenario, order: &Order) -> Result<(), String> {
        if let Some((tag, _, _)) = &self.pending {
            if tag.round < order.tag.round {
                let (tag, m, p) = self.pending.take().expect("pending");
                self.memory = Some(m);
                // Plans are taken up all together: when any came late, every agent flies the
                // plan it had through that window.
                let kept = (!order.late.is_empty())
                    .then(|| self.previous(s, &Grid::for_scenario(s, self.t)))
                    .flatten();
                if kept.is_some() {
                    tracing::warn!(
                        round = tag.round,
                        late = order.late.len(),
                        "plans of the round came after its window began: flying the one I had"
                    );
                }
                self.plan = Some(kept.unwrap_or(p));
            }
        }
        let dt = s.horizon.dt_inner;
        let steps = ((order.t - self.t) / dt).round();
        if steps < 0.0 || ((order.t - self.t) - steps * dt).abs() > 1e-6 {
            return Err(format!(
                "round {} starts at t = {} s, not a whole number of steps after t = {} s",
                order.tag.round, order.t, self.t
            ));
        }
        if steps > 0.0 {
            let plan = self
                .plan
                .as_ref()
                .ok_or_else(|| format!("no plan to fly from t = {} s", self.t))?;
            for k in 0..steps as usize {
                round_agent::fly_step(s, &mut self.p, &mut self.v, &mut self.k_a, plan, k);
            }
            self.t = order.t;
        }
        Ok(())
    }

    /// The plan in force, continued onto the grid of a round.
    fn previous(&self, s: &Scenario, g: &Grid) -> Option<Plan> {
        self.plan.as_ref().and_then(|p| round_agent::carry(s, p, g))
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
        .find(|a| a.id == args.id)
        .ok_or_else(|| format!("agent {} is not in mission {}", args.id, s.name))?
        .clone();
    tracing::info!(agent = args.id, mission = %format!("{mission:016x}"), "joined {}", s.name);

    // Subscribers first, then the token (Zenoh keeps no publication for a subscriber declared after it).
    // A deep queue: a process busy in a solve must not stall the router's link to it.
    let frames = session
        .declare_subscriber(keys::all_agent_frames(mission))
        .with(zenoh::handlers::FifoChannel::new(FRAME_QUEUE))
        .await
        .map_err(|e| e.to_string())?;
    // The control key and every liveliness token feed one queue, in arrival order (a
    // member's token that went before the clock's reaction is seen first), and wake the
    // driver at once.
    let (tx, incoming) = std::sync::mpsc::channel::<Incoming>();
    let wake = Arc::new(tokio::sync::Notify::new());
    let feed = |kind: fn(zenoh::sample::Sample) -> Incoming| {
        let (tx, wake) = (tx.clone(), wake.clone());
        move |sample: zenoh::sample::Sample| {
            let _ = tx.send(kind(sample));
            wake.notify_one();
        }
    };
    let _control = session
        .declare_subscriber(keys::control(mission))
        .callback(feed(Incoming::Control))
        .await
        .map_err(|e| e.to_string())?;
    let _orchestrator = session
        .liveliness()
        .declare_subscriber(keys::orchestrator_alive(mission))
        .history(true)
        .callback(feed(Incoming::Orchestrator))
        .await
        .map_err(|e| e.to_string())?;
    let _agents_alive = session
        .liveliness()
        .declare_subscriber(keys::all_alive(mission))
        .callback(feed(Incoming::Agent))
        .await
        .map_err(|e| e.to_string())?;
    let _token = session
        .liveliness()
        .declare_token(keys::alive(mission, args.id))
        .await
        .map_err(|e| e.to_string())?;
    tracing::info!("token declared; waiting for the first round");

    // The latest round announced (or restarted here); every older or equal one is ignored.
    let latest = std::cell::RefCell::new(None::<RoundTag>);
    // Agents whose tokens went.
    let gone = std::cell::RefCell::new(std::collections::BTreeSet::<AgentId>::new());
    // The members of the round this agent is deciding, while it decides it: only their
    // lost tokens interrupt it (a round already decided is the clock's to restart).
    let deciding = std::cell::RefCell::new(None::<Vec<AgentId>>);
    // The next event in arrival order, if any.
    let poll = || -> Option<Event> {
        while let Ok(msg) = incoming.try_recv() {
            match msg {
                Incoming::Control(sample) => match Control::from_json(&sample.payload().to_bytes())
                {
                    Ok(c) if c.mission() != mission => {}
                    Ok(Control::Round {
                        round,
                        epoch,
                        t,
                        members,
                        late,
                        ..
                    }) => {
                        let tag = RoundTag { round, epoch };
                        if latest.borrow().is_none_or(|l| tag > l) && members.contains(&args.id) {
                            *latest.borrow_mut() = Some(tag);
                            return Some(Event::Round(Order {
                                tag,
                                t,
                                members,
                                late,
                            }));
                        }
                    }
                    Ok(Control::Stop { .. }) => {
                        return Some(Event::Exit("stopped by the orchestrator".into()))
                    }
                    Ok(Control::Fail { agents, .. }) if agents.contains(&args.id) => {
                        return Some(Event::Exit("failed by the orchestrator".into()))
                    }
                    Ok(_) => {}
                    Err(e) => tracing::warn!("ignored a control message: {e}"),
                },
                Incoming::Orchestrator(sample) if sample.kind() == SampleKind::Delete => {
                    return Some(Event::Exit("the orchestrator is gone".into()));
                }
                Incoming::Agent(sample) if sample.kind() == SampleKind::Delete => {
                    if let Some(id) = keys::agent_of_frames_key(sample.key_expr().as_str()) {
                        if id == args.id {
                            return Some(Event::Exit(LOST_MYSELF.into()));
                        }
                        let member =
                            |m: &Option<Vec<AgentId>>| m.as_ref().is_some_and(|m| m.contains(&id));
                        if gone.borrow_mut().insert(id) && member(&deciding.borrow()) {
                            return Some(Event::Lost(id));
                        }
                    }
                }
                Incoming::Orchestrator(_) | Incoming::Agent(_) => {}
            }
        }
        None
    };

    let mut settings = Settings::for_scenario(&s);
    // Frames of a round this agent has not reached yet wait in the stash for it, so over
    // the reliable transport nothing is lost; a slow re-broadcast (and re-request of missing
    // profiles) only guards against the unforeseen.
    settings.coalition.retransmit_us = Some(RETRANSMIT_US);
    settings.plan_retransmit_us = Some(RETRANSMIT_US);
    let mut stash = round_agent::Stash::new(FRAME_QUEUE);
    let scenario = Arc::new(s.clone());
    let map = Arc::new(ObstacleMap::new(&s.circles()));
    let clock = Clock::start();
    let mut flight = Flight {
        t: 0.0,
        p: me.position,
        v: me.velocity,
        k_a: me.k_a,
        plan: None,
        memory: None,
        pending: None,
    };
    let mut next: Option<Order> = None;
    loop {
        // Wait for the next round (the first within the timeout).
        let order = match next.take() {
            Some(o) => o,
            None => loop {
                match poll() {
                    Some(Event::Round(o)) => break o,
                    Some(Event::Exit(why)) => return exit(&session, &why).await,
                    Some(Event::Lost(_)) | None => {}
                }
                if flight.memory.is_none() && flight.pending.is_none() && Instant::now() > deadline
                {
                    return Err("no round from the orchestrator in time".into());
                }
                let _ = tokio::time::timeout(Duration::from_millis(100), wake.notified()).await;
            },
        };
        // A member already known to have failed: the round restarts without it here (the
        // clock will say the same).
        let order = {
            let o = order.clone().without(&gone.borrow());
            if o.tag != order.tag {
                tracing::warn!(
                    round = o.tag.round,
                    epoch = o.tag.epoch,
                    "members of the round already lost their tokens: restarting it without them"
                );
                *latest.borrow_mut() = Some(o.tag);
            }
            o
        };
        flight.advance(&s, &order)?;
        let grid = Arc::new(Grid::for_scenario(&s, order.t));
        let ctx = Arc::new(Context {
            scenario: scenario.clone(),
            map: map.clone(),
            grid: grid.clone(),
            settings: settings.clone(),
            mission,
            tag: order.tag,
            t: order.t,
        });
        let t_costs = Instant::now();
        let own = Own {
            id: args.id,
            p: flight.p,
            v: flight.v,
            k_a: flight.k_a,
            previous: flight.previous(&s, &grid),
        };
        let mut node = match RoundAgent::new(
            ctx,
            own,
            &order.members,
            flight.memory.clone(),
            true,
            agent_seed(&s, args.id, order.tag),
        ) {
            Ok(n) => n,
            Err(reason) => {
                report_error(&session, mission, args.id, order.tag, &reason).await;
                return Err(reason);
            }
        };
        let costs_ns = t_costs.elapsed().as_nanos() as u64;
        let now = clock.now_us();
        for bytes in stash.take(order.tag) {
            node.handle_bytes(now, &bytes);
        }
        tracing::debug!(
            round = order.tag.round,
            epoch = order.tag.epoch,
            t = order.t,
            "round"
        );
        *deciding.borrow_mut() = Some(order.members.clone());
        let driven = runtime::drive(
            &session,
            mission,
            args.id,
            &mut Stashing {
                node: &mut node,
                stash: &mut stash,
            },
            clock,
            &frames,
            &poll,
            &wake,
            true,
        )
        .await;
        *deciding.borrow_mut() = None;
        let (counters, why) = driven?;
        match why {
            Stop::Interrupted(Event::Exit(why)) => return exit(&session, &why).await,
            Stop::Interrupted(Event::Lost(id)) => {
                // A member failed while this agent decides the round: restart it without
                // the member now (the clock announces the same round when it sees the
                // token go; that announcement is then ignored here).
                let o = order.clone().without(&gone.borrow());
                tracing::warn!(
                    lost = id,
                    round = o.tag.round,
                    epoch = o.tag.epoch,
                    "a member's token went mid-round: restarting the round without it"
                );
                *latest.borrow_mut() = Some(o.tag);
                next = Some(o);
                continue;
            }
            Stop::Interrupted(Event::Round(o)) => {
                tracing::info!(round = o.tag.round, epoch = o.tag.epoch, "round superseded");
                next = Some(o);
                continue;
            }
            Stop::Closed => return Err("the frame subscription closed".into()),
            Stop::Done => {}
        }
        if let Some(reason) = node.error() {
            let reason = reason.to_string();
            report_error(&session, mission, args.id, order.tag, &reason).await;
            return Err(reason);
        }
        let times = round_agent::stage_times(costs_ns, &counters.stage_ns);
        let report = node
            .report(times, counters.bytes)
            .ok_or("the round ended without a report")?;
        let plan = report.plan.as_ref().and_then(round_agent::from_wire);
        tracing::info!(
            round = order.tag.round,
            epoch = order.tag.epoch,
            task = ?report.task,
            position = ?report.position_index,
            iters = report.planning.iters,
            "decided"
        );
        publish(
            &session,
            mission,
            args.id,
            &Telemetry::Round(Box::new(report)),
        )
        .await?;
        match (node.memory(), plan) {
            (Some(m), Some(p)) => flight.pending = Some((order.tag, m, p)),
            _ => {
                // No plan: the clock ends the mission with this agent named (see the
                // report); wait to be stopped.
                tracing::warn!("no plan in this round");
            }
        }
        // Keep serving frames (slower members may still need ours) until the next round
        // or the end. A member lost now is the clock's to handle: this round is decided
        // here, and the clock restarts it only if it had not every report yet.
        let (_, why) = runtime::drive(
            &session,
            mission,
            args.id,
            &mut Stashing {
                node: &mut node,
                stash: &mut stash,
            },
            clock,
            &frames,
            &poll,
            &wake,
            false,
        )
        .await?;
        match why {
            Stop::Interrupted(Event::Round(o)) => next = Some(o),
            Stop::Interrupted(Event::Exit(why)) => return exit(&session, &why).await,
            Stop::Closed => return Err("the frame subscription closed".into()),
            // No lost-token event outside a round being decided.
            Stop::Interrupted(Event::Lost(_)) | Stop::Done => {}
        }
    }
}

async fn publish(
    session: &zenoh::Session,
    mission: MissionId,
    id: AgentId,
    t: &Telemetry,
) -> Result<(), String> {
    session
        .put(keys::telemetry(mission, id), t.to_json())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(|e| e.to_string())
}

async fn report_error(
    session: &zenoh::Session,
    mission: MissionId,
    id: AgentId,
    tag: RoundTag,
    reason: &str,
) {
    let t = Telemetry::Error {
        agent: id,
        mission,
        round: tag.round,
        epoch: tag.epoch,
        reason: reason.to_string(),
    };
    if let Err(e) = publish(session, mission, id, &t).await {
        tracing::warn!("could not report the error: {e}");
    }
}

async fn exit(session: &zenoh::Session, why: &str) -> Result<(), String> {
    tracing::info!("exiting: {why}");
    let _ = session.close().await;
    Ok(())
}
