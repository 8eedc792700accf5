//! Bad input never crashes: the three parsers that read input from a file or the network —
//! the TOML scenario loader (with its validation), the postcard frame decoder and the JSON
//! control and telemetry decoders — fed generated inputs: mutations of valid inputs (the
//! scenarios in `scenarios/`, the frames and reports of a real round) and random bytes. Each
//! input must either succeed or return an error value; none may panic or allocate more than
//! [`PEAK_BOUND`] bytes (a counting allocator watches every allocation of this test binary).
//!
//! `SWARM_FUZZ_CASES` sets the number of generated inputs per test (default 20 000: the
//! whole file in seconds); e.g. `SWARM_FUZZ_CASES=1000000 cargo test --release
//! -p swarm-tests --test generated_inputs` for a long run.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

use agent::mission::Scenario;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

/// Counts the bytes in use and their peak.
struct Counting;

static IN_USE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded to the system allocator with the caller's layout.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = IN_USE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        // SAFETY: `p` came from `alloc` with this layout.
        unsafe { System.dealloc(p, layout) };
        IN_USE.fetch_sub(layout.size(), Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// No input may make the process hold more than this at once (every test of this binary
/// together, since they share the allocator).
const PEAK_BOUND: usize = 1 << 30;

fn cases() -> u32 {
    std::env::var("SWARM_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000)
}

fn runner(seed: u8) -> TestRunner {
    let config = Config {
        cases: cases(),
        failure_persistence: None,
        ..Config::default()
    };
    TestRunner::new_with_rng(
        config,
        proptest::test_runner::TestRng::from_seed(
            proptest::test_runner::RngAlgorithm::ChaCha,
            &[seed; 32],
        ),
    )
}

fn assert_peak() {
    let peak = PEAK.load(Ordering::Relaxed);
    assert!(peak < PEAK_BOUND, "peak allocation {peak} bytes");
}

/// One mutation of a byte string.
#[derive(Debug, Clone)]
enum Mutation {
    /// Overwrite the byte at (position mod length).
    Set(usize, u8),
    /// Insert bytes at a position.
    Insert(usize, Vec<u8>),
    /// Remove a range (start, length).
    Remove(usize, usize),
    /// Replace the number nearest a position by one of [`NUMBERS`].
    Number(usize, usize),
    /// Copy a range of the input over another place (start, length, destination).
    Splice(usize, usize, usize),
    /// Keep only a prefix.
    Truncate(usize),
}

/// Numbers that break assumptions: huge, tiny, negative, non-finite, not numbers at all.
const NUMBERS: &[&str] = &[
    "0",
    "-0.0",
    "-1",
    "1e12",
    "1e300",
    "-1e300",
    "nan",
    "inf",
    "-inf",
    "4294967295",
    "4294967296",
    "18446744073709551615",
    "18446744073709551616",
    "9e99999",
    "1e-320",
    "0.5",
    "65535",
    "2147483648",
    "\"x\"",
    "[]",
    "{}",
    "true",
];

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Set(i, b)),
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(i, b)| Mutation::Insert(i, b)),
        (any::<usize>(), 1usize..64).prop_map(|(i, n)| Mutation::Remove(i, n)),
        (any::<usize>(), 0..NUMBERS.len()).prop_map(|(i, k)| Mutation::Number(i, k)),
        (any::<usize>(), 1usize..256, any::<usize>())
            .prop_map(|(i, n, d)| Mutation::Splice(i, n, d)),
        any::<usize>().prop_map(Mutation::Truncate),
    ]
}

fn apply(input: &[u8], muts: &[Mutation]) -> Vec<u8> {
    let mut b = input.to_vec();
    for m in muts {
        let len = b.len().max(1);
        match m {
            Mutation::Set(i, x) => {
                if !b.is_empty() {
                    b[i % len] = *x;
                }
            }
            Mutation::Insert(i, x) => {
                let at = i % (b.len() + 1);
                b.splice(at..at, x.iter().copied());
            }
            Mutation::Remove(i, n) => {
                let at = i % len;
                let end = (at + n).min(b.len());
                if at < end {
                    b.drain(at..end);
                }
            }
            Mutation::Number(i, k) => {
                let at = i % len;
                let digit = |c: &u8| c.is_ascii_digit() || matches!(c, b'.' | b'-' | b'e' | b'+');
                if let Some(start) = (at..b.len()).find(|&p| b[p].is_ascii_digit()) {
                    let mut s = start;
                    while s > 0 && digit(&b[s - 1]) {
                        s -= 1;
                    }
                    let mut e = start;
                    while e < b.len() && digit(&b[e]) {
                        e += 1;
                    }
                    b.splice(s..e, NUMBERS[*k].bytes());
                }
            }
            Mutation::Splice(i, n, d) => {
                let at = i % len;
                let end = (at + n).min(b.len());
                let piece: Vec<u8> = b.get(at..end).map(<[u8]>::to_vec).unwrap_or_default();
                let to = d % (b.len() + 1);
                b.splice(to..to, piece);
            }
            Mutation::Truncate(i) => b.truncate(i % len),
        }
    }
    b
}

/// Seeds (valid inputs) and random bytes, each with 0–8 mutations.
fn inputs(seeds: Arc<Vec<Vec<u8>>>) -> impl Strategy<Value = Vec<u8>> {
    let n = seeds.len();
    prop_oneof![
        4 => (0..n, prop::collection::vec(mutation(), 0..8))
            .prop_map(move |(k, m)| apply(&seeds[k], &m)),
        1 => prop::collection::vec(any::<u8>(), 0..512),
    ]
}

fn repo(path: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(path)
}

fn scenario_texts() -> Vec<Vec<u8>> {
    ["jamming-50", "small-4", "small-8", "small-12"]
        .iter()
        .map(|n| std::fs::read(repo(&format!("scenarios/{n}.toml"))).expect("scenario file"))
        .collect()
}

#[test]
fn the_scenario_loader_never_panics() {
    let seeds = Arc::new(scenario_texts());
    for s in seeds.iter() {
        let text = std::str::from_utf8(s).expect("utf-8");
        assert!(Scenario::from_toml(text, "seed").is_ok());
    }
    let ok = std::cell::Cell::new(0u32);
    let tried = std::cell::Cell::new(0u32);
    runner(1)
        .run(&inputs(seeds), |bytes| {
            let text = String::from_utf8_lossy(&bytes);
            tried.set(tried.get() + 1);
            match Scenario::from_toml(&text, "generated") {
                Ok(s) => {
                    ok.set(ok.get() + 1);
                    // What `check`, `sim` and `run` do next with a valid scenario.
                    let _ = s.memory_estimate();
                    let _ = s.check_memory(agent::mission::limits::DEFAULT_MEMORY_LIMIT);
                }
                Err(e) => {
                    let _ = e.to_string();
                }
            }
            Ok(())
        })
        .expect("no generated scenario crashes the loader");
    assert_peak();
    eprintln!(
        "scenario loader: {} generated inputs, {} of them valid scenarios",
        tried.get(),
        ok.get()
    );
    assert!(
        ok.get() > 0,
        "no mutation kept a scenario valid: the mutations are too coarse"
    );
}

/// Encoded frames, and JSON messages.
type Corpus = (Vec<Vec<u8>>, Vec<Vec<u8>>);

/// Frames, telemetry and control messages of a real round: `small-12`'s first round, every
/// agent's state machine in the simulator, every broadcast recorded as it goes on the wire.
fn real_round() -> &'static Corpus {
    static ROUND: OnceLock<Corpus> = OnceLock::new();
    ROUND.get_or_init(|| {
        use agent::geometry::ObstacleMap;
        use agent::node::Node;
        use agent::planner::grid::Grid;
        use agent::round::{Context, Own, RoundAgent};
        use agent::sim::{self, Topology};
        use protocol::control::{Control, Telemetry};
        use protocol::{Body, RoundTag};

        struct Recording {
            inner: RoundAgent,
            mission: u64,
            sent: Vec<Vec<u8>>,
        }
        impl Node for Recording {
            fn id(&self) -> protocol::AgentId {
                self.inner.id()
            }
            fn handle_message(
                &mut self,
                now: agent::node::Micros,
                from: protocol::AgentId,
                msg: &Body,
            ) {
                self.inner.handle_message(now, from, msg)
            }
            fn handle_bytes(&mut self, now: agent::node::Micros, bytes: &[u8]) {
                self.inner.handle_bytes(now, bytes)
            }
            fn handle_timeout(&mut self, now: agent::node::Micros) {
                self.inner.handle_timeout(now)
            }
            fn poll_transmit(&mut self, now: agent::node::Micros) -> Option<Body> {
                let b = self.inner.poll_transmit(now)?;
                self.sent
                    .push(protocol::encode(self.mission, self.inner.id(), &b));
                Some(b)
            }
            fn poll_timeout(&self) -> Option<agent::node::Micros> {
                self.inner.poll_timeout()
            }
            fn is_done(&self) -> bool {
                self.inner.is_done()
            }
            fn stage(&self) -> usize {
                self.inner.stage()
            }
        }

        let s = Scenario::load(&repo("scenarios/small-12.toml")).expect("small-12");
        let opts = agent::mission_loop::Options::for_scenario(&s);
        let tag = RoundTag { round: 0, epoch: 0 };
        let ctx = Arc::new(Context {
            scenario: Arc::new(s.clone()),
            map: Arc::new(ObstacleMap::new(&s.circles())),
            grid: Arc::new(Grid::for_scenario(&s, 0.0)),
            settings: opts.round.clone(),
            mission: opts.net.mission,
            tag,
            t: 0.0,
            out: Arc::new([]),
            fresh: false,
            gated: false,
            walls: Arc::new([]),
            far: Arc::new([]),
        });
        let ids: Vec<_> = s.agents.iter().map(|a| a.id).collect();
        let mut nodes: Vec<Recording> = s
            .agents
            .iter()
            .map(|a| Recording {
                inner: RoundAgent::new(
                    ctx.clone(),
                    Own {
                        id: a.id,
                        p: a.position,
                        v: a.velocity,
                        k_a: a.k_a,
                        previous: None,
                    },
                    &ids,
                    None,
                    true,
                    agent::allocate::agent_seed(&s, a.id, tag),
                )
                .expect("a round agent"),
                mission: opts.net.mission,
                sent: Vec::new(),
            })
            .collect();
        sim::run(
            &mut nodes,
            &Topology::Complete,
            &opts.net,
            opts.limit_us,
            opts.max_events,
        );
        let mut frames: Vec<Vec<u8>> = nodes.iter().flat_map(|n| n.sent.clone()).collect();
        // Every kind of frame, a few of each (the corpus stays small).
        frames.sort_by_key(|f| f.len());
        let step = (frames.len() / 64).max(1);
        let frames: Vec<Vec<u8>> = frames.into_iter().step_by(step).collect();
        let mut json: Vec<Vec<u8>> = nodes
            .iter()
            .take(2)
            .filter_map(|n| n.inner.report(protocol::control::StageTimes::default(), 0))
            .map(|r| Telemetry::Round(Box::new(r)).to_json())
            .collect();
        assert!(!json.is_empty(), "the round finished");
        json.push(
            Control::Round {
                mission: opts.net.mission,
                round: 3,
                epoch: 1,
                t: 60.0,
                members: ids.clone(),
                deadline_in_s: Some(2.5),
                time_scale: Some(4.0),
                out: Vec::new(),
                rejoined: Vec::new(),
            }
            .to_json(),
        );
        json.push(
            Control::Fail {
                mission: opts.net.mission,
                agents: ids[..3].to_vec(),
            }
            .to_json(),
        );
        json.push(
            Control::Stop {
                mission: opts.net.mission,
            }
            .to_json(),
        );
        (frames, json)
    })
}

#[test]
fn the_frame_decoder_never_panics() {
    let (frames, _) = real_round();
    assert!(frames.len() >= 10, "{} frames", frames.len());
    for f in frames {
        assert!(protocol::decode_any_mission(f).is_ok());
    }
    let tried = std::cell::Cell::new(0u32);
    runner(2)
        .run(&inputs(Arc::new(frames.clone())), |bytes| {
            tried.set(tried.get() + 1);
            if let Ok(frame) = protocol::decode_any_mission(&bytes) {
                // A decoded frame goes on to its mission's check.
                let _ = protocol::decode(&bytes, frame.mission);
            }
            Ok(())
        })
        .expect("no generated frame crashes the decoder");
    assert_peak();
    eprintln!("frame decoder: {} generated inputs", tried.get());
}

#[test]
fn the_control_and_telemetry_decoders_never_panic() {
    use protocol::control::{Control, Telemetry};
    let (_, json) = real_round();
    for j in json {
        assert!(Control::from_json(j).is_ok() || Telemetry::from_json(j).is_ok());
    }
    let tried = std::cell::Cell::new(0u32);
    runner(3)
        .run(&inputs(Arc::new(json.clone())), |bytes| {
            tried.set(tried.get() + 1);
            let _ = Control::from_json(&bytes);
            let _ = Telemetry::from_json(&bytes);
            Ok(())
        })
        .expect("no generated message crashes the decoders");
    assert_peak();
    eprintln!(
        "control and telemetry decoders: {} generated inputs",
        tried.get()
    );
}
