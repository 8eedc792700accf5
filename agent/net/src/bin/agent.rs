//! `agent --id I --connect tcp/HOST:PORT`: one swarm-decide agent, one OS process.
//!
//! It connects to the orchestrator's Zenoh router, fetches the mission (the scenario),
//! declares its subscribers and then its liveliness token, and then lives the mission as
//! the same sans-IO machine the in-process simulator runs
//! ([`agent::round::AgentLife`]: the clock's orders, flight to each window, every
//! round's cost row, coalition formation, keep-or-adopt, position allocation and
//! Algorithm 3, lost members, deadlines), driven by [`swarm_agent_net::drive`]: it
//! publishes its frames and, per round, its report (state, decision, plan, counters, CPU
//! time per stage) as telemetry, and keeps its flight record (`--record`). Left out of the
//! rounds (its own token went, or the clock dropped it), it flies on and waits to be taken
//! back. It exits on a stop or failure command; when the orchestrator's token is gone (and
//! not back within `--token-grace`) on the lockstep clock, or before the real-time clock
//! started (once it runs, the agent flies the mission's schedule itself and exits at t_f);
//! or when its link to a standalone router stays down beyond `--link-grace`.
//!
//! Logs go to stderr through `tracing` (`RUST_LOG`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use agent::geometry::ObstacleMap;
use agent::mission::Scenario;
use agent::round::tokens::Graces;
use agent::round::{AgentLife, Settings};
use clap::Parser;
use protocol::{keys, AgentId};
use swarm_agent_net::{
    self as runtime, FrameQueue, Incoming, Links, Mode, Patience, Recorder, FRAME_QUEUE,
};

/// Control and liveliness messages queued at most.
const CONTROL_QUEUE: usize = 4_096;
/// Re-broadcast period of the latest coalition state and nominal, µs.
const RETRANSMIT_US: u64 = 2_000_000;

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
    /// A secure deployment: QUIC with mutual TLS, this agent's certificate from DIR
    /// (written by `orchestrator keys`); tcp/ endpoints become quic/.
    #[arg(long, value_name = "DIR")]
    secure: Option<PathBuf>,
    /// Take only this mission (its id, 16 hex digits, as `orchestrator check` prints it):
    /// replies to the mission query that hold another are ignored.
    #[arg(long, value_parser = parse_mission)]
    mission: Option<u64>,
    /// How long to wait for the mission and for the first round, s; once a round is
    /// decided, how long beyond the replanning interval to wait for the next one before
    /// leaving with an error (a stalled clock).
    #[arg(long, default_value_t = 60.0)]
    timeout: f64,
    /// A token (another agent's, the orchestrator's) that goes counts as gone only if it is
    /// not back within this many seconds: a client moving to another router, or a router
    /// restarting, takes tokens away for a moment. While this agent's own link to its
    /// router is down, no grace runs.
    #[arg(long, default_value_t = 1.5, value_parser = parse_seconds)]
    token_grace: f64,
    /// How long this agent's link to its router (when that router is not the
    /// orchestrator) may be down before it leaves with an error, s.
    #[arg(long, default_value_t = agent::round::LINK_GRACE_US as f64 * 1e-6, value_parser = parse_seconds)]
    link_grace: f64,
    /// Keep this agent's flight record in `DIR/agent-<id>.json` (every round it decides,
    /// and how it ended), written again after each round: `orchestrator collect DIR`
    /// assembles the mission's results from the records of all agents.
    #[arg(long, value_name = "DIR")]
    record: Option<PathBuf>,
}

/// The grace of the orchestrator's token when the router is inside the orchestrator, s.
const EMBEDDED_ROUTER_GRACE_S: f64 = 0.5;

fn parse_seconds(v: &str) -> Result<f64, String> {
    let x: f64 = v
        .parse()
        .map_err(|_| format!("`{v}` is not a number of seconds"))?;
    if !(x.is_finite() && (0.0..=86_400.0).contains(&x)) {
        return Err(format!("{v}: expected seconds between 0 and 86400"));
    }
    Ok(x)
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
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// A reply to the mission query, if it is a valid scenario (and the pinned one, if any).
fn mission_of(bytes: Vec<u8>, pinned: Option<u64>) -> Result<Scenario, String> {
    let text = String::from_utf8(bytes).map_err(|_| "not UTF-8 text".to_string())?;
    let s: Scenario = toml::from_str(&text).map_err(|e| format!("does not parse: {e}"))?;
    let errors = s.validate();
    if let Some(e) = errors.first() {
        return Err(format!("not a valid mission: {e}"));
    }
    match pinned {
        Some(id) if s.mission_id() != id => Err(format!(
            "mission {:016x}, not the pinned {id:016x}",
            s.mission_id()
        )),
        _ => Ok(s),
    }
}

/// Asks for the mission until a reply is one (anything else is logged and skipped: a
/// stranger answering the query must not end the agent). Returns it with the Zenoh id of
/// the session that served it (the reply's attachment), if given.
async fn fetch_scenario(
    session: &zenoh::Session,
    id: AgentId,
    deadline: Instant,
    pinned: Option<u64>,
) -> Result<(Scenario, Option<String>), String> {
    // The query names the agent: the orchestrator rate-limits per asker.
    let selector = format!("{}?{}", keys::scenario(), keys::scenario_asker(id));
    loop {
        let replies = session
            .get(&selector)
            .timeout(Duration::from_secs(2))
            .await
            .map_err(|e| format!("asking for the mission: {e}"))?;
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                match mission_of(sample.payload().to_bytes().into_owned(), pinned) {
                    Ok(s) => {
                        let server = sample
                            .attachment()
                            .map(|a| String::from_utf8_lossy(&a.to_bytes()).into_owned());
                        return Ok((s, server));
                    }
                    Err(e) => tracing::warn!("ignored a reply to the mission query: {e}"),
                }
            }
        }
        if Instant::now() > deadline {
            return Err(format!(
                "no orchestrator answered on {} with the mission in time",
                keys::scenario()
            ));
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

fn parse_mission(v: &str) -> Result<u64, String> {
    u64::from_str_radix(v.trim_start_matches("0x"), 16).map_err(|_| {
        format!("`{v}` is not a mission id (16 hex digits, as `orchestrator check` prints)")
    })
}

async fn run(args: Args) -> Result<String, String> {
    let deadline = Instant::now() + Duration::from_secs_f64(args.timeout);
    let cfg = match &args.secure {
        Some(dir) => {
            let connect = runtime::endpoints(&args.connect, true);
            let cfg = runtime::config(Mode::Client, &[], &connect, args.config.as_deref())?;
            runtime::with_tls(cfg, Mode::Client, dir, &runtime::cert_name(args.id))?
        }
        None => runtime::config(Mode::Client, &[], &args.connect, args.config.as_deref())?,
    };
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
    let (s, server) = fetch_scenario(&session, args.id, deadline, args.mission).await?;
    // Is the router the orchestrator itself (its embedded router)?
    let routers: Vec<String> = session
        .info()
        .routers_zid()
        .await
        .map(|z| z.to_string())
        .collect();
    let watch_link = !server.is_some_and(|o| routers.contains(&o));
    let mission = s.mission_id();
    if !s.agents.iter().any(|a| a.id == args.id) {
        return Err(format!("agent {} is not in mission {}", args.id, s.name));
    }
    tracing::info!(agent = args.id, mission = %format!("{mission:016x}"), "joined {}", s.name);

    // Subscribers first, then the token (Zenoh keeps no publication for a subscriber declared after it).
    let frames = Arc::new(FrameQueue::default());
    let own = keys::agent_frames(mission, args.id);
    let queue = frames.clone();
    let _frames = session
        .declare_subscriber(keys::all_agent_frames(mission))
        .callback(move |sample| queue.push(&sample, &own))
        .await
        .map_err(|e| e.to_string())?;
    // The control key and every liveliness token feed one bounded queue, in arrival order
    // (a member's token that went before the clock's reaction is seen first), and wake the
    // driver at once. A flood beyond the bound is dropped, not buffered.
    let (tx, incoming) = std::sync::mpsc::sync_channel::<Incoming>(CONTROL_QUEUE);
    let wake = Arc::new(tokio::sync::Notify::new());
    let feed = |kind: fn(zenoh::sample::Sample) -> Incoming| {
        let (tx, wake) = (tx.clone(), wake.clone());
        move |sample: zenoh::sample::Sample| {
            if tx.try_send(kind(sample)).is_err() {
                tracing::warn!(
                    "the control queue is full: a control or liveliness message was dropped"
                );
            }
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

    let mut settings = Settings::for_scenario(&s);
    // Frames of a round this agent has not reached yet wait for it in its life's stash, so
    // over the reliable transport nothing is lost; a slow re-broadcast (and re-request of
    // missing profiles) only guards against the unforeseen.
    settings.coalition.retransmit_us = Some(RETRANSMIT_US);
    settings.plan_retransmit_us = Some(RETRANSMIT_US);
    // The orchestrator's token gets a grace also when its router is inside it: that link
    // also goes when this agent was frozen beyond the lease, and it reconnects at once
    // when it runs again (and is taken back). A short one there, so that a dead or frozen
    // orchestrator is still left within the lease plus 2 s.
    let orchestrator_grace = if watch_link {
        args.token_grace
    } else {
        args.token_grace.min(EMBEDDED_ROUTER_GRACE_S)
    };
    settings.outlives_orchestrator = watch_link;
    settings.graces = Graces::from_secs(
        Some(args.token_grace),
        Some(orchestrator_grace),
        args.link_grace,
    );
    let mut recorder = match &args.record {
        Some(dir) => Some(Recorder::new(dir, args.id, mission, s.to_toml())?),
        None => None,
    };
    let map = Arc::new(ObstacleMap::new(&s.circles()));
    let replan_every = s.horizon.replan_every;
    let mut life = AgentLife::new(Arc::new(s), map, settings, args.id, FRAME_QUEUE)?;
    let links = Links {
        frames,
        incoming,
        wake,
        watch_link,
    };
    let patience = Patience {
        first_round_by: deadline,
        next_round_within: Duration::from_secs_f64(args.timeout + replan_every),
    };
    let ended = swarm_agent_net::drive(
        &session,
        mission,
        &mut life,
        &links,
        patience,
        recorder.as_mut(),
    )
    .await;
    if let Some(r) = &mut recorder {
        let why = match &ended {
            Ok(why) => why.clone(),
            Err(e) => format!("error: {e}"),
        };
        r.end(&why, life.on_its_own_from());
    }
    ended
}
