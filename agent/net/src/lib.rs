//! The Zenoh side of swarm-decide: the process driver of the sans-IO cores (one agent per
//! OS process; the in-process driver is `agent::sim`), the Zenoh configuration every
//! process uses, and the `agent` binary.
//!
//! [`drive`] runs one [`AgentLife`] on a session: it owns the clock (microseconds since the
//! driver started) and the sockets; the machine sees only its inputs and hands back frames
//! to publish and events (a decided round to report, an exit). Every frame goes out with
//! congestion control `Block` (nothing is dropped on a healthy link) on the sender's own
//! key, and every agent subscribes to all agents' frame keys; its own frames are skipped.
//! Anything on those keys that does not decode, or is of another mission or protocol
//! version, is counted and dropped by the cores.
//!
//! Configuration ([`config`]): clients connect to the orchestrator's router; multicast
//! scouting is always off (it would send multicast traffic beyond loopback and find
//! routers nobody named).

use std::path::Path;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use agent::node::{Micros, STAGES};
use agent::round::{self, AgentLife, Event, Input};
use protocol::control::{Control, FlightRecord, HeardFailure, RoundReport, StageTimes, Telemetry};
use protocol::{keys, AgentId, MissionId, RoundTag};
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};

/// Logs through `tracing` to stderr, filtered by `RUST_LOG` (default `info`): what every
/// process of the project sets up first.
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        // Colours only on a terminal: log files stay plain text.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}

/// The async runtime of a process: multi-threaded (a Zenoh session needs it), two workers.
pub fn async_runtime() -> Result<tokio::runtime::Runtime, String> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the async runtime: {e}"))
}

/// Role of a session.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Router,
    Client,
}

/// A Zenoh configuration: from `file` if given (its settings win, except the ones passed
/// here), else the defaults; then `mode`, `listen` and `connect` endpoints, and multicast
/// scouting switched off (also when the file switches it on: nothing the project runs may
/// send traffic beyond the endpoints it is given).
pub fn config(
    mode: Mode,
    listen: &[String],
    connect: &[String],
    file: Option<&Path>,
) -> Result<zenoh::Config, String> {
    let mut c = match file {
        Some(p) => {
            zenoh::Config::from_file(p).map_err(|e| format!("Zenoh config {}: {e}", p.display()))?
        }
        None => zenoh::Config::default(),
    };
    let set = |c: &mut zenoh::Config, key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| format!("Zenoh config {key} = {value}: {e}"))
    };
    let m = match mode {
        Mode::Router => "\"router\"",
        Mode::Client => "\"client\"",
    };
    set(&mut c, "mode", m.into())?;
    let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    if !listen.is_empty() {
        set(&mut c, "listen/endpoints", list(listen))?;
    }
    if !connect.is_empty() {
        set(&mut c, "connect/endpoints", list(connect))?;
    }
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    // A lost router is dialled again after 0.25, 0.5, 1, 1, … s (Zenoh's default waits up
    // to 4 s between tries): a router restarted within a few seconds is back in use at
    // once, well inside the agents' grace for tokens that blink. A file's own setting wins.
    if c.get_json("connect/retry").map_or(true, |v| v == "null") {
        let retry = "{period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2}";
        set(&mut c, "connect/retry", retry.into())?;
    }
    // Nothing larger than the protocol's cap is reassembled (Zenoh's default is 1 GiB).
    set(
        &mut c,
        "transport/link/rx/max_message_size",
        protocol::MAX_MESSAGE_LEN.to_string(),
    )?;
    Ok(c)
}

/// The common name (and file stem) of agent `id`'s certificate in a secure deployment.
pub fn cert_name(id: AgentId) -> String {
    format!("agent-{id}")
}
/// The orchestrator's certificate (also the router's server certificate).
pub const ORCHESTRATOR_CERT: &str = "orchestrator";
/// The read-only observer's certificate.
pub const OBSERVER_CERT: &str = "observer";
/// The certificate of a standalone router (`orchestrator router --secure`).
pub const ROUTER_CERT: &str = "router";

/// `tcp/ADDR` as `quic/ADDR` (other endpoints as they are): the endpoints of a secure
/// deployment. QUIC carries TLS 1.3 with mutual authentication; Zenoh's TLS-over-TCP link
/// was measured to close busy links (concurrent reads and writes on one TLS session), so
/// it is not used.
pub fn tls_endpoint(e: &str) -> String {
    match e.strip_prefix("tcp/") {
        Some(rest) => format!("quic/{rest}"),
        None => e.to_string(),
    }
}

/// A process's endpoints: as given, or in a secure deployment with [`tls_endpoint`].
pub fn endpoints(given: &[String], secure: bool) -> Vec<String> {
    given
        .iter()
        .map(|e| if secure { tls_endpoint(e) } else { e.clone() })
        .collect()
}

/// Every link QUIC (TLS 1.3) with mutual authentication, from a directory written by
/// `orchestrator keys`: the mission's authority `ca.pem`, and `name`.pem / `name`.key as
/// this process's certificate (in router mode the server certificate of its listeners and
/// the one it shows to the routers it dials; in client mode the client's own). Links of
/// any other protocol are refused.
pub fn with_tls(
    mut c: zenoh::Config,
    mode: Mode,
    dir: &Path,
    name: &str,
) -> Result<zenoh::Config, String> {
    let file = |f: String| -> Result<String, String> {
        let p = dir.join(&f);
        if !p.is_file() {
            return Err(format!(
                "{} is missing (write the credentials with `orchestrator keys`)",
                p.display()
            ));
        }
        serde_json::to_string(&p.to_string_lossy()).map_err(|e| e.to_string())
    };
    let mut set = |key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| format!("Zenoh config {key} = {value}: {e}"))
    };
    set("transport/link/protocols", "[\"quic\"]".into())?;
    set(
        "transport/link/tls/root_ca_certificate",
        file("ca.pem".into())?,
    )?;
    let sides: &[&str] = match mode {
        Mode::Router => &["listen", "connect"],
        Mode::Client => &["connect"],
    };
    for side in sides {
        for (what, ext) in [("certificate", "pem"), ("private_key", "key")] {
            let key = format!("transport/link/tls/{side}_{what}");
            set(&key, file(format!("{name}.{ext}"))?)?;
        }
    }
    // Both ends: the server asks for the client's certificate, the client sends it.
    set("transport/link/tls/enable_mtls", "true".into())?;
    Ok(c)
}

/// The router's access-control policy (Zenoh's `access_control`, JSON).
pub fn with_acl(mut c: zenoh::Config, policy: &str) -> Result<zenoh::Config, String> {
    c.insert_json5("access_control", policy)
        .map_err(|e| format!("the access-control policy: {e}"))?;
    Ok(c)
}

/// The driver's clock: the `now` the cores see is the time since it started.
#[derive(Debug, Clone, Copy)]
pub struct Clock(Instant);

impl Clock {
    pub fn start() -> Clock {
        Clock(Instant::now())
    }
    pub fn now(&self) -> Micros {
        Micros(self.0.elapsed().as_micros() as u64)
    }
    pub fn at(&self, t: Micros) -> tokio::time::Instant {
        tokio::time::Instant::from_std(self.0 + Duration::from_micros(t.as_us()))
    }
}

/// What the control key and the liveliness subscriptions deliver, in arrival order.
pub enum Incoming {
    Control(Sample),
    Orchestrator(Sample),
    Agent(Sample),
}

impl Incoming {
    /// The machine's input, if the sample is one.
    fn input(&self) -> Option<Input<'static>> {
        match self {
            Incoming::Control(sample) => match Control::from_json(&sample.payload().to_bytes()) {
                Ok(c) => Some(Input::Control(c)),
                Err(e) => {
                    tracing::warn!("ignored a control message: {e}");
                    None
                }
            },
            Incoming::Orchestrator(sample) => Some(match sample.kind() {
                SampleKind::Delete => Input::OrchestratorGone,
                SampleKind::Put => Input::OrchestratorBack,
            }),
            Incoming::Agent(sample) => {
                let id = keys::agent_of_frames_key(sample.key_expr().as_str())?;
                Some(match sample.kind() {
                    SampleKind::Delete => Input::TokenGone(id),
                    SampleKind::Put => Input::TokenBack(id),
                })
            }
        }
    }
}

/// The most frames, and bytes of frames, waiting for the driver.
pub const FRAME_QUEUE: usize = 65_536;
pub const FRAME_QUEUE_BYTES: usize = 512 << 20;

/// Frames from the other agents, queued by the subscription's callback for the driver: a
/// deep queue, so that a process busy in a solve does not stall the router's link to it,
/// bounded in count and in bytes. Beyond either bound a frame is dropped and counted (an
/// honest one is covered by its sender's re-broadcast).
#[derive(Default)]
pub struct FrameQueue {
    inner: std::sync::Mutex<Queued>,
    ready: tokio::sync::Notify,
}

#[derive(Default)]
struct Queued {
    /// The agent whose key each frame came on, and the frame.
    frames: std::collections::VecDeque<(Option<AgentId>, Vec<u8>)>,
    bytes: usize,
    dropped: u64,
}

impl FrameQueue {
    /// Queues a frame from the subscription (not this agent's own, on key `own`).
    pub fn push(&self, sample: &Sample, own: &str) {
        let key = sample.key_expr().as_str();
        if key == own {
            return;
        }
        let bytes = sample.payload().to_bytes().into_owned();
        let mut q = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        if q.frames.len() >= FRAME_QUEUE || q.bytes + bytes.len() > FRAME_QUEUE_BYTES {
            q.dropped += 1;
            return;
        }
        q.bytes += bytes.len();
        q.frames.push_back((keys::agent_of_frames_key(key), bytes));
        drop(q);
        self.ready.notify_one();
    }

    fn pop(&self) -> Option<(Option<AgentId>, Vec<u8>)> {
        let mut q = self.inner.lock().unwrap_or_else(|e| e.into_inner());
        let f = q.frames.pop_front()?;
        q.bytes -= f.1.len();
        Some(f)
    }

    /// Frames dropped because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.inner.lock().unwrap_or_else(|e| e.into_inner()).dropped
    }
}

/// The subscriptions an agent process reads: every agent's frames through a
/// [`FrameQueue`], and the control key and liveliness tokens through one bounded channel
/// whose callbacks also `wake` the driver.
pub struct Links {
    pub frames: std::sync::Arc<FrameQueue>,
    pub incoming: mpsc::Receiver<Incoming>,
    pub wake: std::sync::Arc<tokio::sync::Notify>,
    /// Whether the router is another process than the orchestrator: then the driver
    /// watches the link to it ([`Input::Link`]). A router inside the orchestrator dies
    /// with it, and its token going says so.
    pub watch_link: bool,
}

/// How often the driver looks at its link to the router.
const LINK_CHECK: Duration = Duration::from_millis(200);

/// Whether the session has a router now.
pub async fn has_router(session: &zenoh::Session) -> bool {
    session.info().routers_zid().await.next().is_some()
}

/// What the driver measured of the round in progress.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Counters {
    /// CPU time of the call that started the round (its cost row and set-up), ns.
    costs_ns: u64,
    /// CPU time inside the machine, ns, by the stage it was in ([`AgentLife::stage`]).
    stage_ns: [u64; STAGES],
    /// Encoded bytes published.
    bytes: u64,
}

impl Counters {
    fn times(&self) -> StageTimes {
        round::stage_times(self.costs_ns, &self.stage_ns)
    }

    /// Runs `f` on `life`, charging its CPU time: to the round's set-up when it started a
    /// round (the counters start afresh), else to the stage the round was in.
    fn timed<T>(&mut self, life: &mut AgentLife, f: impl FnOnce(&mut AgentLife) -> T) -> T {
        let (round, stage) = (life.round(), life.stage());
        let t0 = Instant::now();
        let out = f(life);
        let ns = t0.elapsed().as_nanos() as u64;
        if life.round() != round {
            *self = Counters {
                costs_ns: ns,
                ..Counters::default()
            };
        } else if let Some(st) = stage {
            self.stage_ns[st.min(STAGES - 1)] += ns;
        }
        out
    }
}

/// Publishes a telemetry message on the agent's key.
pub async fn publish(session: &zenoh::Session, t: &Telemetry) -> Result<(), String> {
    let (mission, agent) = match t {
        Telemetry::Round(r) => (r.mission, r.agent),
        Telemetry::Error { mission, agent, .. } => (*mission, *agent),
    };
    session
        .put(keys::telemetry(mission, agent), t.to_json())
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(|e| e.to_string())
}

/// The agent's flight record on disk (`agent --record DIR`), written whole after every
/// change (to a temporary file first, then renamed over the old one: a reader never sees
/// half of it).
pub struct Recorder {
    path: std::path::PathBuf,
    rec: FlightRecord,
}

impl Recorder {
    /// Starts agent `agent`'s record of the mission `scenario` (its TOML) in `dir`.
    pub fn new(
        dir: &std::path::Path,
        agent: AgentId,
        mission: MissionId,
        scenario: String,
    ) -> Result<Recorder, String> {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        let path = dir.join(format!("agent-{agent}.json"));
        let mut rec = FlightRecord {
            schema: protocol::control::FLIGHT_RECORD_SCHEMA,
            agent,
            mission: format!("{mission:016x}"),
            scenario,
            reports: Vec::new(),
            on_its_own_from: None,
            end: None,
            failures: Vec::new(),
        };
        // A process started again under this id goes on with its predecessor's record of
        // the same mission, if that one did not end (its rounds are the mission's too); a
        // record of a life that ended is an earlier mission's, and is replaced.
        let before = std::fs::read_to_string(&path)
            .ok()
            .and_then(|t| serde_json::from_str::<FlightRecord>(&t).ok())
            .filter(|b| {
                b.agent == agent
                    && b.mission == rec.mission
                    && b.scenario == rec.scenario
                    && b.end.is_none()
            });
        if let Some(b) = before {
            tracing::info!(
                rounds = b.reports.len(),
                "going on with this agent's record"
            );
            rec.reports = b.reports;
            rec.failures = b.failures;
        }
        let r = Recorder { path, rec };
        r.save()?;
        Ok(r)
    }

    /// Saves, or says why it could not (the agent flies on).
    fn save_or_warn(&self) {
        if let Err(e) = self.save() {
            tracing::warn!("{e}");
        }
    }

    fn save(&self) -> Result<(), String> {
        let text = serde_json::to_string(&self.rec).map_err(|e| e.to_string())?;
        // Its own temporary file: two processes started under one id do not share one.
        let tmp = self
            .path
            .with_extension(format!("json.{}.tmp", std::process::id()));
        std::fs::write(&tmp, text)
            .and_then(|()| std::fs::rename(&tmp, &self.path))
            .map_err(|e| format!("cannot write {}: {e}", self.path.display()))
    }

    /// A failure command for others heard.
    fn failure(&mut self, f: HeardFailure) {
        self.rec.failures.push(f);
        self.save_or_warn();
    }

    /// A round decided.
    fn round(&mut self, r: &RoundReport, on_its_own_from: Option<f64>) {
        self.rec.reports.push(r.clone());
        self.rec.on_its_own_from = on_its_own_from;
        self.save_or_warn();
    }

    /// Round `tag`'s plan was not flown but `plan` ([`agent::round::Event::PlanDropped`]).
    fn plan_dropped(&mut self, tag: RoundTag, plan: protocol::control::Trajectory) {
        if let Some(r) = self
            .rec
            .reports
            .iter_mut()
            .rfind(|r| r.round == tag.round && r.epoch == tag.epoch)
        {
            r.plan = Some(plan);
            r.planning.cut = true;
            r.planning.converged = false;
            r.planning.iters = 0;
        }
        self.save_or_warn();
    }

    /// The life ended, as `why` says.
    pub fn end(&mut self, why: &str, on_its_own_from: Option<f64>) {
        self.rec.end = Some(why.to_string());
        self.rec.on_its_own_from = on_its_own_from;
        self.save_or_warn();
    }
}

/// How long an agent process waits for the mission's clock.
#[derive(Debug, Clone, Copy)]
pub struct Patience {
    /// For the first round.
    pub first_round_by: Instant,
    /// For the next round once it decided one: beyond this the clock is stalled and the
    /// agent gives up (the round watchdog).
    pub next_round_within: Duration,
}

/// Runs `life` on the session until it exits (`Ok`) or fails (`Err`, after publishing
/// why): control and liveliness inputs first, in arrival order, then frames from the other
/// agents and its timer; its frames are published as they come, a decided round's report
/// as telemetry. It gives up when the clock keeps it waiting beyond `patience`.
pub async fn drive(
    session: &zenoh::Session,
    mission: MissionId,
    life: &mut AgentLife,
    links: &Links,
    patience: Patience,
    mut record: Option<&mut Recorder>,
) -> Result<String, String> {
    let id = life.id();
    let own = keys::agent_frames(mission, id);
    let clock = Clock::start();
    let mut c = Counters::default();
    // When it decided the round it is in (the watchdog's start).
    let mut decided: Option<(RoundTag, Instant)> = None;
    let (mut link_up, mut link_checked) = (true, Instant::now());
    loop {
        if links.watch_link && link_checked.elapsed() >= LINK_CHECK {
            link_checked = Instant::now();
            let up = has_router(session).await;
            if up != link_up {
                link_up = up;
                c.timed(life, |l| l.handle(clock.now(), Input::Link { up }));
            }
        }
        while let Ok(msg) = links.incoming.try_recv() {
            if let Some(input) = msg.input() {
                c.timed(life, |l| l.handle(clock.now(), input));
            }
        }
        while let Some(body) = c.timed(life, |l| l.poll_transmit(clock.now())) {
            let bytes = protocol::encode(mission, id, &body);
            c.bytes += bytes.len() as u64;
            session
                .put(&own, bytes)
                .congestion_control(CongestionControl::Block)
                .await
                .map_err(|e| format!("publishing a frame: {e}"))?;
        }
        while let Some(event) = life.poll_event() {
            match event {
                Event::Decided(tag) => {
                    decided = Some((tag, Instant::now()));
                    let mut report = life
                        .report(c.times(), c.bytes)
                        .ok_or("the round ended without a report")?;
                    report.refused.queue_overflow = links.frames.dropped();
                    tracing::info!(
                        round = tag.round,
                        epoch = tag.epoch,
                        task = ?report.task,
                        position = ?report.position_index,
                        iters = report.planning.iters,
                        "decided"
                    );
                    if let Some(r) = record.as_deref_mut() {
                        r.round(&report, life.on_its_own_from());
                    }
                    publish(session, &Telemetry::Round(Box::new(report))).await?;
                }
                Event::Failed { tag, reason } => {
                    report_error(session, mission, id, tag, &reason).await;
                    return Err(reason);
                }
                Event::Exit(why) => {
                    tracing::info!("exiting: {why}");
                    leave(session).await;
                    return Ok(why);
                }
                Event::Stranded(why) => {
                    tracing::error!("exiting: {why}");
                    leave(session).await;
                    return Err(why);
                }
                Event::PlanDropped { tag, plan } => {
                    if let Some(r) = record.as_deref_mut() {
                        r.plan_dropped(tag, plan);
                    }
                }
                Event::FailureHeard { t, agents } => {
                    if let Some(r) = record.as_deref_mut() {
                        r.failure(HeardFailure { t, agents });
                    }
                }
            }
        }
        if life.round().is_none()
            && !life.has_decided()
            && !life.heard_from_clock()
            && Instant::now() > patience.first_round_by
        {
            return Err("no round from the orchestrator in time".into());
        }
        if let Some((tag, at)) = decided {
            if life.round() != Some(tag) {
                decided = None;
            } else if at.elapsed() > patience.next_round_within {
                let why = format!(
                    "round {} was decided {:.0} s ago and the clock announced nothing since: it is stalled",
                    tag.round,
                    at.elapsed().as_secs_f64()
                );
                tracing::error!("exiting: {why}");
                leave(session).await;
                return Err(why);
            }
        }
        let timer = life.poll_timeout().map(|t| clock.at(t));
        let due = || timer.is_some_and(|t| t <= tokio::time::Instant::now());
        // One queued frame per pass, so that control, output and the timer keep their turn.
        if !due() {
            if let Some((sender, bytes)) = links.frames.pop() {
                // A frame on a key of no agent is refused as forged (no agent has that id).
                let input = Input::Frame {
                    sender: Some(sender.unwrap_or(AgentId::MAX)),
                    bytes: &bytes,
                };
                c.timed(life, |l| l.handle(clock.now(), input));
                continue;
            }
        }
        let latest = tokio::time::Instant::now() + Duration::from_millis(100);
        let at = timer.map_or(latest, |t| t.min(latest));
        tokio::select! {
            _ = links.frames.ready.notified() => {}
            _ = links.wake.notified() => {}
            _ = tokio::time::sleep_until(at) => {
                if timer.is_some_and(|t| t <= tokio::time::Instant::now()) {
                    c.timed(life, |l| l.handle(clock.now(), Input::Timeout));
                }
            }
        }
    }
}

/// Closes the session, giving up after a second: a router that froze may never answer,
/// and an agent that leaves must not hang on it. Then it lingers a moment before the
/// process ends: over QUIC the connection's close is sent by the endpoint's own task, and
/// a router that never gets it keeps the agent's token and subscriptions until the lease
/// runs out (holding back the traffic routed to it meanwhile).
async fn leave(session: &zenoh::Session) {
    let _ = tokio::time::timeout(Duration::from_secs(1), session.close()).await;
    tokio::time::sleep(LINGER).await;
}

/// How long a leaving process lingers after closing its session.
const LINGER: Duration = Duration::from_millis(200);

async fn report_error(
    session: &zenoh::Session,
    mission: MissionId,
    agent: AgentId,
    tag: RoundTag,
    reason: &str,
) {
    let t = Telemetry::Error {
        agent,
        mission,
        round: tag.round,
        epoch: tag.epoch,
        reason: reason.to_string(),
    };
    if let Err(e) = publish(session, &t).await {
        tracing::warn!("could not report the error: {e}");
    }
}
