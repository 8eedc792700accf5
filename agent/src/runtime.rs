//! The Zenoh process runtime: the second thin driver of the sans-IO cores, one agent per
//! OS process (the in-process one is [`crate::sim`]).
//!
//! It owns the clock (microseconds since the driver started) and the sockets; the cores see
//! only `handle_*` calls and hand back frames to publish. Every frame goes out with
//! congestion control `Block` (nothing is dropped on a healthy link) on the sender's own
//! key, and every agent subscribes to all agents' frame keys; its own frames are skipped.
//! Anything on those keys that does not decode, or is of another mission or protocol
//! version, is counted and dropped by the cores.
//!
//! Configuration ([`config`]): clients connect to the orchestrator's router; multicast
//! scouting is always off (it would send multicast traffic beyond loopback and find
//! routers nobody named).

use std::path::Path;
use std::time::{Duration, Instant};

use protocol::{keys, AgentId, MissionId};
use zenoh::qos::CongestionControl;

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
    Ok(c)
}

/// Microseconds since the driver started: the `now` the cores see.
#[derive(Debug, Clone, Copy)]
pub struct Clock(Instant);

impl Clock {
    pub fn start() -> Clock {
        Clock(Instant::now())
    }
    pub fn now_us(&self) -> u64 {
        self.0.elapsed().as_micros() as u64
    }
    pub fn at(&self, us: u64) -> tokio::time::Instant {
        tokio::time::Instant::from_std(self.0 + Duration::from_micros(us))
    }
}

/// Publishes everything `node` has to send as frames of agent `id`; the CPU time of the
/// node's own work is charged to `c`.
pub async fn flush<N: crate::node::Node>(
    session: &zenoh::Session,
    mission: MissionId,
    id: AgentId,
    node: &mut N,
    now: u64,
    c: &mut Counters,
) -> Result<(), String> {
    let key = keys::agent_frames(mission, id);
    loop {
        let st = node.stage();
        let t0 = Instant::now();
        let next = node.poll_transmit(now);
        c.charge(st, t0);
        let Some(body) = next else {
            return Ok(());
        };
        let bytes = protocol::encode(mission, id, &body);
        c.bytes += bytes.len() as u64;
        session
            .put(&key, bytes)
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(|e| format!("publishing a frame: {e}"))?;
        c.frames += 1;
    }
}

/// What [`drive`] measured.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counters {
    /// CPU time spent inside the node, ns, by the stage it was in
    /// ([`crate::node::Node::stage`]).
    pub stage_ns: [u64; crate::node::STAGES],
    /// Frames and encoded bytes published.
    pub frames: u64,
    pub bytes: u64,
}

impl Counters {
    fn charge(&mut self, stage: usize, since: Instant) {
        let ns = since.elapsed().as_nanos() as u64;
        self.stage_ns[stage.min(crate::node::STAGES - 1)] += ns;
    }
}

/// Why [`drive`] returned.
#[derive(Debug, Clone, PartialEq)]
pub enum Stop<T> {
    /// The node reported done.
    Done,
    /// The interrupt fired with this value.
    Interrupted(T),
    /// The frame subscription closed.
    Closed,
}

/// Runs `node` on the session until it is done or `interrupt` resolves: frames from other
/// agents into `handle_bytes`, its timer into `handle_timeout`, its output published.
/// `interrupt` is polled after every input and whenever `wake` is notified (e.g. by the
/// callbacks of the subscriptions it reads), at the latest every 100 ms.
/// Returns what it measured and why it stopped.
#[allow(clippy::too_many_arguments)]
pub async fn drive<N: crate::node::Node, T>(
    session: &zenoh::Session,
    mission: MissionId,
    id: AgentId,
    node: &mut N,
    clock: Clock,
    frames: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    mut interrupt: impl FnMut() -> Option<T>,
    wake: &tokio::sync::Notify,
    until_done: bool,
) -> Result<(Counters, Stop<T>), String> {
    let own = keys::agent_frames(mission, id);
    let mut c = Counters::default();
    loop {
        let now = clock.now_us();
        flush(session, mission, id, node, now, &mut c).await?;
        if until_done && node.is_done() {
            return Ok((c, Stop::Done));
        }
        if let Some(why) = interrupt() {
            return Ok((c, Stop::Interrupted(why)));
        }
        let latest = tokio::time::Instant::now() + Duration::from_millis(100);
        let timer = node.poll_timeout().map(|t| clock.at(t));
        let at = timer.map_or(latest, |t| t.min(latest));
        tokio::select! {
            s = frames.recv_async() => {
                let Ok(sample) = s else {
                    return Ok((c, Stop::Closed));
                };
                if sample.key_expr().as_str() == own {
                    continue;
                }
                let bytes = sample.payload().to_bytes();
                let st = node.stage();
                let t0 = Instant::now();
                node.handle_bytes(clock.now_us(), &bytes);
                c.charge(st, t0);
            }
            _ = wake.notified() => {}
            _ = tokio::time::sleep_until(at) => {
                if timer.is_some_and(|t| t <= tokio::time::Instant::now()) {
                    let st = node.stage();
                    let t0 = Instant::now();
                    node.handle_timeout(clock.now_us());
                    c.charge(st, t0);
                }
            }
        }
    }
}
