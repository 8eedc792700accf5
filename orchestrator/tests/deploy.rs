//! The real deployment on loopback: the orchestrator embeds the router and spawns one agent
//! process per agent. Every test picks a free port, bounds its run time, and checks that no
//! agent process of its own is left behind (also when it fails: the orchestrator is killed
//! by a guard, and the orchestrator's own guard kills its agents).

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{RwLock, RwLockReadGuard, RwLockWriteGuard};
use std::time::{Duration, Instant};

/// The machine's cores, shared by the deployments of the tests that run at the same time
/// (each holds it for reading) and taken whole by the load test (for writing): its 100
/// processes keep both cores busy, so that a deployment beside it would only run slower
/// and longer, and the two together take longer than one after the other. A test holds
/// one deployment at a time: a second read while the load test waits to write would wait
/// for ever.
static MACHINE: RwLock<()> = RwLock::new(());

/// A deployment's hold on [`MACHINE`] (a test that failed while holding it does not matter).
enum Share {
    Shared(#[allow(dead_code)] RwLockReadGuard<'static, ()>),
    Alone(#[allow(dead_code)] RwLockWriteGuard<'static, ()>),
}

impl Share {
    fn shared() -> Share {
        Share::Shared(MACHINE.read().unwrap_or_else(|e| e.into_inner()))
    }

    fn alone() -> Share {
        Share::Alone(MACHINE.write().unwrap_or_else(|e| e.into_inner()))
    }
}

fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
}

/// The agent binary next to the orchestrator's, built (once per test run) with the same
/// profile so that it is never stale.
fn agent_bin() -> PathBuf {
    static BUILT: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    BUILT
        .get_or_init(|| {
            let bin = PathBuf::from(env!("CARGO_BIN_EXE_orchestrator"))
                .with_file_name(format!("agent{}", std::env::consts::EXE_SUFFIX));
            let release = bin.to_string_lossy().contains("/release/");
            let mut c = Command::new(env!("CARGO"));
            // The whole workspace's targets, as `cargo test --workspace` selects them: the
            // dependencies then resolve to the same features and are not built again (the
            // agent's package alone took 2 min 49 s to build a second copy of Zenoh's).
            c.args(["build", "--workspace", "--all-targets"]);
            // Without the variables cargo set for this test (the package's name and the
            // like): build scripts that watch them would otherwise rebuild every time.
            for (k, _) in std::env::vars() {
                let keep = ["CARGO_HOME", "CARGO_TARGET_DIR", "CARGO_BUILD_JOBS"];
                if k.starts_with("CARGO_") && !keep.contains(&k.as_str()) {
                    c.env_remove(k);
                }
            }
            // The profile the tests were built with, so the dependencies are shared.
            if release {
                c.arg("--release");
            } else {
                c.args(["--profile", "test"]);
            }
            let st = c.status().expect("cargo runs");
            assert!(st.success(), "could not build the agent binary");
            bin
        })
        .clone()
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The events of `kind` in a results.json.
fn events_of<'a>(results: &'a serde_json::Value, kind: &str) -> Vec<&'a serde_json::Value> {
    results["events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["kind"] == kind)
        .collect()
}

/// The flown track of agent `id` in results.json.
fn track_of(results: &serde_json::Value, id: u64) -> &serde_json::Value {
    results["agents"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["id"].as_u64() == Some(id))
        .unwrap_or_else(|| panic!("no track of agent {id}"))
}

/// A results.json in which `agent`, and no other, was lost once and taken back once.
fn lost_and_taken_back_once(results: &serde_json::Value, agent: u64) {
    let events = &results["events"];
    let (lost, rejoined) = (events_of(results, "lost"), events_of(results, "rejoined"));
    assert_eq!(lost.len(), 1, "{events}");
    assert_eq!(lost[0]["agent"], agent);
    assert_eq!(rejoined.len(), 1, "{events}");
    assert_eq!(rejoined[0]["agent"], agent);
}

/// Kills the orchestrator if the test ends early.
struct Guard(Option<Child>);
impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Live processes whose command line connects to this port over any link (read from /proc,
/// Linux).
fn agents_on(port: u16) -> Vec<String> {
    agent_pids(port).into_iter().map(|(_, c)| c).collect()
}

/// The same with their process ids.
fn agent_pids(port: u16) -> Vec<(u32, String)> {
    // A zombie has an empty command line; only live agent processes count.
    processes_on(port, |cmd| {
        cmd.first().is_some_and(|c| c.ends_with("/agent"))
    })
}

/// Live processes whose command line `is` says and that name this port (read from /proc,
/// Linux), with their ids.
fn processes_on(port: u16, is: impl Fn(&[String]) -> bool) -> Vec<(u32, String)> {
    let needle = format!("127.0.0.1:{port}");
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc")
        .expect("/proc is readable")
        .flatten()
    {
        let Ok(raw) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let cmd: Vec<String> = raw
            .split(|&b| b == 0)
            .map(|x| String::from_utf8_lossy(x).into_owned())
            .collect();
        if is(&cmd) && cmd.iter().any(|a| a.ends_with(&needle)) {
            if let Some(pid) = e.file_name().to_str().and_then(|p| p.parse().ok()) {
                out.push((pid, cmd.join(" ")));
            }
        }
    }
    out
}

fn scratch(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `orchestrator run SCENARIO --spawn` on a free port, into its own directory.
struct Deployment {
    guard: Guard,
    port: u16,
    dir: PathBuf,
    /// Released after the guard has ended the processes (fields drop in this order).
    _share: Share,
}

fn deploy(scenario: &str, name: &str, extra: &[&str]) -> Deployment {
    on_loopback(scenario, name, extra, Share::shared())
}

/// [`deploy`], with no other test's deployment running meanwhile.
fn deploy_alone(scenario: &str, name: &str, extra: &[&str]) -> Deployment {
    on_loopback(scenario, name, extra, Share::alone())
}

/// The embedded router on a free loopback port.
fn on_loopback(scenario: &str, name: &str, extra: &[&str], share: Share) -> Deployment {
    let port = free_port();
    let listen = format!("tcp/127.0.0.1:{port}");
    spawn_run(scenario, name, port, &["--listen", &listen], extra, share)
}

/// [`deploy`] with the given network arguments; `port` is the one its agents name first.
fn deploy_net(scenario: &str, name: &str, port: u16, net: &[&str], extra: &[&str]) -> Deployment {
    spawn_run(scenario, name, port, net, extra, Share::shared())
}

fn spawn_run(
    scenario: &str,
    name: &str,
    port: u16,
    net: &[&str],
    extra: &[&str],
    share: Share,
) -> Deployment {
    let agent = agent_bin();
    let dir = scratch(name);
    let child = Command::new(env!("CARGO_BIN_EXE_orchestrator"))
        .args(["run", repo(scenario).to_str().unwrap(), "--spawn"])
        .args(net)
        .args(["--agent-bin", agent.to_str().unwrap()])
        .args(extra)
        .args(["--timeout", "60", "--out", dir.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    Deployment {
        guard: Guard(Some(child)),
        port,
        dir,
        _share: share,
    }
}

/// What [`Deployment::finish_with`] checks of the mission's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Check {
    /// Tasks satisfied, survivors parked, no collision.
    All,
    /// Only that the deployment succeeded.
    Nothing,
}

/// SIGKILLs a process when dropped (one the test stopped, which would not exit by itself).
struct KillOnDrop(u32);
impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-9", &self.0.to_string()])
            .status();
    }
}

/// Agent `id`'s log in a deployment's directory so far (empty before it exists).
fn agent_log(dir: &std::path::Path, id: u64) -> String {
    std::fs::read_to_string(dir.join("logs").join(format!("agent-{id}.log"))).unwrap_or_default()
}

/// Waits (at most `limit`) until agent `id`'s log in `dir` contains `text`.
fn wait_for_log(dir: &std::path::Path, id: u64, text: &str, limit: Duration) {
    wait_for_text(
        &dir.join("logs").join(format!("agent-{id}.log")),
        text,
        limit,
    );
}

/// Waits (at most `limit`) until the file at `path` contains `text`.
fn wait_for_text(path: &std::path::Path, text: &str, limit: Duration) {
    let t0 = Instant::now();
    while !std::fs::read_to_string(path)
        .unwrap_or_default()
        .contains(text)
    {
        assert!(
            t0.elapsed() < limit,
            "{} never said `{text}`",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Waits until `child` exits, at most until `limit` after `since`; `what` names it in the
/// failure.
fn wait_exit(
    child: &mut Child,
    since: Instant,
    limit: Duration,
    what: &str,
) -> std::process::ExitStatus {
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st;
        }
        assert!(since.elapsed() < limit, "{what} did not exit in {limit:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The process id of agent `id` connected to `port`.
fn agent_pid(port: u16, id: u64) -> u32 {
    let flag = format!("--id {id} ");
    agent_pids(port)
        .into_iter()
        .find(|(_, c)| c.contains(&flag))
        .map(|(pid, _)| pid)
        .unwrap_or_else(|| panic!("agent {id} runs"))
}

/// Sends `signal` (e.g. "-9", "-STOP") to process `pid`.
fn signal(pid: u32, signal: &str) {
    let st = Command::new("kill")
        .args([signal, &pid.to_string()])
        .status()
        .unwrap();
    assert!(st.success());
}

/// What a finished deployment wrote.
struct Finished {
    run: serde_json::Value,
    results: serde_json::Value,
    dir: PathBuf,
}

impl Deployment {
    /// Waits (at most 150 s) for the orchestrator to succeed and returns what it wrote,
    /// after checking what every deployment must give: every task satisfied at t_f, every
    /// survivor parked on a distinct position, no collision, and no agent process left.
    fn finish(self) -> Finished {
        self.finish_with(Check::All)
    }

    /// [`Self::finish`], with only the checks asked for (no agent process may be left in
    /// any case).
    fn finish_with(self, check: Check) -> Finished {
        self.finish_within(check, Duration::from_secs(150))
    }

    /// [`Self::finish_with`], the deployment given `limit` to end.
    fn finish_within(mut self, check: Check, limit: Duration) -> Finished {
        let status = wait_exit(
            self.guard.0.as_mut().unwrap(),
            Instant::now(),
            limit,
            "the deployment",
        );
        let out = self.guard.0.take().unwrap().wait_with_output().unwrap();
        assert!(status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let read = |f: &str| -> serde_json::Value {
            serde_json::from_str(&std::fs::read_to_string(self.dir.join(f)).unwrap()).unwrap()
        };
        let (run, results) = (read("run.json"), read("results.json"));
        let o = &results["outcome"];
        if check == Check::All {
            assert_eq!(o["every_task_satisfied"], true, "{}", o["rsi"]);
            assert_eq!(o["all_parked"], true);
            assert_eq!(o["check"]["holds"], true, "{}", o["check"]);
        }
        let left = agents_on(self.port);
        assert!(left.is_empty(), "agent processes left behind: {left:?}");
        Finished {
            run,
            results,
            dir: self.dir.clone(),
        }
    }
}

/// Every agent of a scheduled failure left as told, closing its session (a SIGKILL would
/// leave its token, over QUIC, until the lease ran out): its log says so.
fn failed_as_told(f: &Finished) {
    let killed = f.run["killed"].as_array().unwrap();
    assert!(!killed.is_empty(), "no scheduled failure: {}", f.run);
    for k in killed {
        let id = k["agent"].as_u64().unwrap();
        let log = agent_log(&f.dir, id);
        assert!(
            log.contains("exiting: failed by the orchestrator"),
            "agent {id} did not leave as told:\n{log}"
        );
    }
}

/// The lockstep deployment gives the in-process simulator's partitions, positions and
/// trajectories (the orchestrator's `--compare`), through the scenario's failures.
#[test]
fn twelve_agent_processes_fly_the_mission_like_the_simulator() {
    let f = deploy("scenarios/small-12.toml", "deploy-12", &["--compare"]).finish();
    assert_eq!(f.run["agents"], 12);
    assert_eq!(f.run["clock"], "lockstep");
    let cmp = &f.run["in_process"];
    assert_eq!(cmp["same"], true, "{cmp}");
    assert_eq!(cmp["max_position_difference_m"], 0.0);
    // An honest mission refuses nothing.
    let refused = &f.run["refused"];
    for (kind, count) in refused.as_object().unwrap() {
        assert_eq!(count, 0, "{kind} in an honest mission: {refused}");
    }
    // Every round was decided by the processes, and the scheduled failure happened.
    assert_eq!(
        f.run["rounds"].as_array().unwrap().len(),
        f.results["rounds"].as_array().unwrap().len()
    );
    assert_eq!(f.run["killed"].as_array().unwrap().len(), 2);
    failed_as_told(&f);
    // The figures and the summary are there, and one log per agent process.
    for name in [
        "results.json",
        "timings.json",
        "summary.md",
        "separation.svg",
    ] {
        assert!(f.dir.join(name).exists(), "{name} missing");
    }
    for i in 0..12 {
        assert!(f.dir.join("logs").join(format!("agent-{i}.log")).exists());
    }
}

#[test]
fn missing_agents_are_named_on_timeout() {
    // Without --spawn nobody comes: the orchestrator names every missing agent.
    let port = free_port();
    let dir = scratch("deploy-missing");
    let out = Command::new(env!("CARGO_BIN_EXE_orchestrator"))
        .args(["run", repo("scenarios/small-4.toml").to_str().unwrap()])
        .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
        .args(["--timeout", "1", "--out", dir.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("4 of 4 agents never showed up"), "{err}");
    assert!(err.contains("0, 1, 2, 3"), "{err}");
}

/// Peak resident memory (VmHWM) of a process, bytes (0 once it is gone).
fn vm_hwm(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

/// The most an agent process of `small-8` may hold at its peak while a rogue floods it.
const FLOOD_PEAK_BYTES: u64 = 400 << 20;

/// A rogue process without credentials, on a deployment without `--secure`: it floods the
/// frame keys with garbage, frames of another mission, oversized frames, frames whose header
/// names another sender than their key, copies of the agents' real plans with NaN in them
/// or with a position moved (contradicting the real one), real coalition states as their
/// own agent but with an evolution counter that would win every merge (r = u32::MAX), and
/// the control key with round orders that do not fit the mission. Every kind is refused and counted by the agents
/// (run.json's `refused`), the outcome is the simulator's, and no agent's peak memory passes
/// [`FLOOD_PEAK_BYTES`].
#[test]
fn forged_and_garbage_input_is_refused_counted_and_changes_nothing() {
    use protocol::{Body, RoundTag};
    let scenario = repo("scenarios/small-8.toml");
    let s = agent::mission::Scenario::load(&scenario).unwrap();
    let mission = s.mission_id();
    let n = s.agents.len() as u32;
    let d = deploy("scenarios/small-8.toml", "deploy-rogue", &["--compare"]);
    let port = d.port;
    let rt = agent_net::async_runtime().unwrap();
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop = done.clone();
    let rogue = std::thread::spawn(move || {
        rt.block_on(async {
            let cfg = agent_net::config(
                agent_net::Mode::Client,
                &[],
                &[format!("tcp/127.0.0.1:{port}")],
                None,
            )
            .unwrap();
            let t0 = Instant::now();
            let session = loop {
                match zenoh::open(cfg.clone()).await {
                    Ok(s) => break s,
                    Err(_) if t0.elapsed() < Duration::from_secs(30) => {
                        tokio::time::sleep(Duration::from_millis(100)).await
                    }
                    Err(e) => panic!("cannot reach the router: {e}"),
                }
            };
            // The agents' real plans and coalition states, as they go by.
            let (tx, plans) = std::sync::mpsc::channel::<(u32, protocol::Nominal)>();
            let (tx_state, states) = std::sync::mpsc::channel::<(u32, protocol::Coalition)>();
            let _watch = session
                .declare_subscriber(protocol::keys::all_agent_frames(mission))
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    let (Some(k), Ok(f)) = (
                        protocol::keys::agent_of_frames_key(key),
                        protocol::decode(&sample.payload().to_bytes(), mission),
                    ) else {
                        return;
                    };
                    match (f.from == k, f.body) {
                        (true, Body::Nominal(nom)) => {
                            let _ = tx.send((k, (*nom).clone()));
                        }
                        (true, Body::Coalition(c)) => {
                            let _ = tx_state.send((k, (*c).clone()));
                        }
                        _ => {}
                    }
                })
                .await
                .unwrap();
            let put = |key: String, bytes: Vec<u8>| {
                let session = session.clone();
                async move { session.put(key, bytes).await.is_ok() }
            };
            let mut rounds = 0u32;
            let mut replayed = 0u32;
            let mut big = 0u32;
            while !stop.load(std::sync::atomic::Ordering::Relaxed)
                && t0.elapsed() < Duration::from_secs(120)
            {
                let body = Body::ProfileRequest(protocol::ProfileRequest {
                    tag: RoundTag {
                        round: rounds % 10,
                        epoch: 0,
                    },
                    missing: vec![u64::MAX],
                });
                let key = |k: u32| protocol::keys::agent_frames(mission, k);
                // Garbage, another mission's frame, a stranger's frame on an agent's key.
                put(key(3), vec![0xde, 0xad, 0xbe, 0xef, 1, 2, 3]).await;
                put(key(999), protocol::encode(mission ^ 1, 0, &body)).await;
                put(key(5), protocol::encode(mission, 999, &body)).await;
                // Oversized frames, once the agents are listening (they have planned).
                if replayed > 0 && big < 3 {
                    let mut frame = protocol::encode(mission, 3, &body);
                    frame.resize(protocol::MAX_FRAME_LEN + 1000, 0);
                    put(key(3), frame).await;
                    big += 1;
                }
                // Queries for the mission far beyond its rate limit: anonymous from the
                // start, and in agent 3's name once the agents have theirs.
                let mission_query = protocol::keys::scenario();
                let named = format!("{mission_query}?{}", protocol::keys::scenario_asker(3));
                for _ in 0..10 {
                    let _ = session.get(&mission_query).await;
                    if replayed > 0 {
                        let _ = session.get(&named).await;
                    }
                }
                // Round orders that do not fit the mission.
                let order = |round, t: f64, members: Vec<u32>| {
                    protocol::control::Control::Round {
                        mission,
                        round,
                        epoch: 0,
                        t,
                        members,
                        deadline_in_s: None,
                        time_scale: None,
                        out: Vec::new(),
                        rejoined: Vec::new(),
                    }
                    .to_json()
                };
                let control = protocol::keys::control(mission);
                put(control.clone(), order(1, 1e300, (0..n).collect())).await;
                put(control.clone(), order(u32::MAX, 0.0, (0..n).collect())).await;
                put(control, order(0, 0.0, vec![0, 999_999])).await;
                // The real plans again: on another agent's key, with NaN, contradicting.
                while let Ok((k, nom)) = plans.try_recv() {
                    replayed += 1;
                    if replayed % 3 != 0 {
                        continue;
                    }
                    let real = Body::Nominal(std::sync::Arc::new(nom.clone()));
                    put(key((k + 1) % n), protocol::encode(mission, k, &real)).await;
                    let mut nan = nom.clone();
                    nan.goal[0] = f64::NAN;
                    let nan = Body::Nominal(std::sync::Arc::new(nan));
                    put(key(k), protocol::encode(mission, k, &nan)).await;
                    let mut moved = nom;
                    if let Some(p) = moved.p.get_mut(1) {
                        p[0] += 5.0;
                    }
                    let moved = Body::Nominal(std::sync::Arc::new(moved));
                    put(key(k), protocol::encode(mission, k, &moved)).await;
                }
                // A real coalition state, as its own agent, with an evolution counter that
                // would win every D-MUTEX merge (every tenth, to keep the flood bounded).
                let mut seen = 0u32;
                while let Ok((k, mut c)) = states.try_recv() {
                    seen += 1;
                    if seen % 10 == 0 {
                        c.r = u32::MAX;
                        let state = Body::Coalition(std::sync::Arc::new(c));
                        put(key(k), protocol::encode(mission, k, &state)).await;
                    }
                }
                rounds += 1;
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
            (rounds, replayed)
        })
    });
    // The agents' peak memory while the rogue is at it.
    let (peak_done, peak_stop) = (done.clone(), done.clone());
    let peaks = std::thread::spawn(move || {
        let mut peak = 0u64;
        let t0 = Instant::now();
        while !peak_stop.load(std::sync::atomic::Ordering::Relaxed)
            && t0.elapsed() < Duration::from_secs(150)
        {
            for (pid, _) in agent_pids(port) {
                peak = peak.max(vm_hwm(pid));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        peak
    });
    let f = d.finish();
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = peak_done;
    let (rounds, replayed) = rogue.join().unwrap();
    let peak = peaks.join().unwrap();
    assert!(rounds > 50, "the rogue sent only {rounds} rounds of input");
    assert!(replayed > 10, "the rogue saw only {replayed} real plans");
    let refused = &f.run["refused"];
    for kind in [
        "undecodable",
        "forged_sender",
        "non_finite",
        "conflicting",
        "invalid_control",
        "invalid_state",
    ] {
        assert!(
            refused[kind].as_u64().unwrap() > 0,
            "no {kind} input was counted: {refused}"
        );
    }
    assert_eq!(f.run["in_process"]["same"], true, "{}", f.run["in_process"]);
    let queries = &f.run["mission_queries"];
    assert!(
        queries["answered"].as_u64().unwrap() >= n as u64
            && queries["refused"].as_u64().unwrap() > 0,
        "mission queries: {queries}"
    );
    assert!(peak > 0, "no agent's memory was read");
    assert!(
        peak < FLOOD_PEAK_BYTES,
        "an agent peaked at {} MiB",
        peak >> 20
    );
    eprintln!(
        "refused: {refused}; mission queries {queries}; agents' peak memory {} MiB",
        peak >> 20
    );
}

/// The smoke test of the issue: an agent SIGKILLed mid-mission is noticed, the survivors
/// reallocate in the next round, and the mission ends well.
#[test]
fn an_agent_killed_mid_mission_is_replaced_by_the_survivors() {
    let f = deploy(
        "scenarios/small-12.toml",
        "deploy-kill",
        &["--kill-random", "1@50"],
    )
    .finish();
    let killed: Vec<u64> = f.run["killed"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|k| k["t"] == 50.0)
        .map(|k| k["agent"].as_u64().unwrap())
        .collect();
    assert_eq!(killed.len(), 1, "{}", f.run["killed"]);
    let dead = killed[0];
    // The round after the kill (window from 60 s) is among the survivors only, and they
    // re-formed their coalitions (the member set changed: the new partition is adopted).
    let rounds = f.results["rounds"].as_array().unwrap();
    let after = rounds.iter().find(|r| r["window_start"] == 60.0).unwrap();
    let members: Vec<u64> = after["members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_u64().unwrap())
        .collect();
    assert!(!members.contains(&dead));
    assert_eq!(after["adopted"], true);
    assert_eq!(track_of(&f.results, dead)["failed_at"], 50.0);
}

/// An agent process killed from outside (not by the orchestrator) during the mission: the
/// clock sees its token go, restarts the round without it, keeps it out (it cannot tell a
/// dead process from one cut off), and the mission ends well and collision-free.
#[test]
fn an_agent_killed_from_outside_is_dropped_and_the_round_restarted() {
    let d = deploy("scenarios/small-12.toml", "deploy-outside", &[]);
    // Wait until agent 7 reached round 1, then SIGKILL its process.
    wait_for_log(&d.dir, 7, "round=1", Duration::from_secs(90));
    signal(agent_pid(d.port, 7), "-9");
    // Which round the kill lands in depends on timing, and so does the rest of the mission;
    // whatever it is, the others keep clear of where the lost agent may still be.
    let f = d.finish();
    let lost = events_of(&f.results, "lost");
    assert_eq!(lost.len(), 1, "{}", f.results["events"]);
    assert_eq!(lost[0]["agent"], 7);
    // Not a failure: it may be flying on (a dead process is taken as one that might be).
    let track = &f.results["agents"].as_array().unwrap()[7];
    assert!(track["failed_at"].is_null());
    assert_eq!(f.results["outcome"]["out"], serde_json::json!([7]));
    // Later rounds are among the others only.
    let last = f.results["rounds"].as_array().unwrap().last().unwrap();
    assert!(last["members"].as_array().unwrap().iter().all(|m| m != 7));
}

/// An agent process frozen (SIGSTOP) before the first round: its neighbours wait for it
/// until its token goes (the Zenoh lease), the clock restarts the round without it and
/// records it as lost; it stays in the airspace (braking to rest where it started: it never
/// came back), the others keep clear of it, and the mission ends well among them.
#[test]
fn the_clock_restarts_a_round_without_a_member_whose_token_went() {
    let d = deploy("scenarios/small-12.toml", "deploy-frozen", &[]);
    wait_for_log(&d.dir, 7, "token declared", Duration::from_secs(60));
    let pid = agent_pid(d.port, 7);
    let _stopped = KillOnDrop(pid);
    signal(pid, "-STOP");
    let f = d.finish();
    let lost = events_of(&f.results, "lost");
    assert_eq!(lost.len(), 1, "{}", f.results["events"]);
    assert_eq!(lost[0]["agent"], 7);
    assert_eq!(lost[0]["t"], 0.0);
    let first = &f.results["rounds"].as_array().unwrap()[0];
    assert_eq!(first["epoch"], 1);
    assert!(first["members"].as_array().unwrap().iter().all(|m| m != 7));
    assert_eq!(f.results["outcome"]["out"], serde_json::json!([7]));
    let track = &f.results["agents"].as_array().unwrap()[7];
    assert_eq!(track["id"], 7);
    assert!(
        track["failed_at"].is_null(),
        "it is no failure: {}",
        track["failed_at"]
    );
}

/// A dropped agent rejoins: an agent process frozen (SIGSTOP) for longer than Zenoh's lease
/// is lost — the clock restarts the round without it, and it counts as flying on with its
/// plan in force, which the others keep clear of — and, resumed, it reconnects, its token
/// comes back and the next round takes it back from where that plan took it (its own
/// report's start state must match the clock's, bit for bit). The mission completes with
/// it parked and every check holding.
#[test]
fn an_agent_frozen_beyond_the_lease_is_lost_then_rejoins() {
    let d = deploy("scenarios/small-12.toml", "deploy-rejoin", &[]);
    wait_for_log(&d.dir, 5, "decided round=1", Duration::from_secs(90));
    let pid = agent_pid(d.port, 5);
    let _stopped = KillOnDrop(pid);
    signal(pid, "-STOP");
    // Resumed once another agent has seen its token go for good.
    wait_for_log(
        &d.dir,
        6,
        "restart the round without it agent=5",
        Duration::from_secs(60),
    );
    signal(pid, "-CONT");
    let dir = d.dir.clone();
    let f = d.finish();
    lost_and_taken_back_once(&f.results, 5);
    assert!(
        events_of(&f.results, "conflict").is_empty(),
        "{}",
        f.results["events"]
    );
    let rounds = f.results["rounds"].as_array().unwrap();
    let has5 = |r: &serde_json::Value| r["members"].as_array().unwrap().iter().any(|m| m == 5);
    assert!(rounds.iter().any(|r| !has5(r)), "it was never out");
    assert!(has5(rounds.last().unwrap()), "it was not taken back");
    assert!(f.results["outcome"].get("out").is_none());
    assert_eq!(f.run["rejoined"], 1, "{}", f.run);
    assert!(agent_log(&dir, 5).contains("taken back into the rounds"));
}

/// The realtime clock paces the mission (t_f = 170 s at ×20 takes at least 8.5 s), counts the
/// plans its deadlines cut, stays collision-free either way, and, when none was cut, flies
/// the simulator's trajectories.
#[test]
fn the_realtime_clock_paces_the_mission_and_reports_deadlines() {
    let f = deploy(
        "scenarios/small-8.toml",
        "deploy-realtime",
        &["--clock", "realtime", "--time-scale", "20", "--compare"],
    )
    // Cut plans (a slow or busy machine) change the mission: arrival is checked below only
    // when none was cut.
    .finish_with(Check::Nothing);
    assert_eq!(f.run["clock"]["realtime"]["time_scale"], 20.0);
    let t_f = f.results["t_f"].as_f64().unwrap();
    assert!(f.run["mission_wall_s"].as_f64().unwrap() >= t_f / 20.0 - 0.05);
    let late = events_of(&f.results, "deadline_missed").len();
    assert_eq!(f.run["deadlines_missed"].as_u64().unwrap() as usize, late);
    let cuts = events_of(&f.results, "cut").len();
    assert_eq!(f.run["cuts"].as_u64().unwrap() as usize, cuts);
    // Safe whatever the deadlines cut.
    let o = &f.results["outcome"];
    assert_eq!(o["check"]["holds"], true, "{}", o["check"]);
    if cuts == 0 {
        assert_eq!(f.run["in_process"]["same"], true, "{}", f.run["in_process"]);
        assert_eq!(o["all_parked"], true);
    }
}

/// At ×400 (a 20 s window in 50 ms) deadlines cut planning short: each agent, by its own
/// clock and with no word from anyone, flies the latest iterate it has when its window
/// begins, and the mission stays collision-free in continuous time whatever mix of
/// iterates that makes; the clock flies each report's plan (and checks the start states
/// reported next bit for bit), and the events name every agent cut.
#[test]
fn deadlines_cut_planning_short_and_whatever_they_cut_is_safe() {
    let d = deploy(
        "scenarios/small-8.toml",
        "deploy-late",
        &["--clock", "realtime", "--time-scale", "400"],
    );
    let dir = d.dir.clone();
    let f = d.finish_with(Check::Nothing);
    let cut = events_of(&f.results, "cut");
    assert!(
        !cut.is_empty(),
        "no plan was cut at ×400: {}",
        f.results["events"]
    );
    assert_eq!(f.run["cuts"].as_u64().unwrap() as usize, cut.len());
    let o = &f.results["outcome"];
    assert_eq!(o["check"]["holds"], true, "{}", o["check"]);
    for r in f.results["rounds"].as_array().unwrap() {
        let p = &r["planning"];
        assert!(
            p["min_separation"].as_f64().unwrap() >= 15.0,
            "round at t = {}: {p}",
            r["window_start"]
        );
    }
    // Every agent named knew it by itself: it says so in its log.
    for e in &cut {
        let log = agent_log(&dir, e["agent"].as_u64().unwrap());
        assert!(
            log.contains("before my plan settled: flying my latest iterate"),
            "{log}"
        );
    }
}

/// Processes `orchestrator router` on this port.
fn routers_on(port: u16) -> Vec<u32> {
    processes_on(port, |cmd| cmd.get(1).is_some_and(|c| c == "router"))
        .into_iter()
        .map(|(pid, _)| pid)
        .collect()
}

/// Real time: the ground station dies mid-mission (SIGKILL once round 3, for the window
/// from t = 60 s, is decided; ×4 clock) and the agents fly the rest of the mission's
/// schedule alone: every survivor parks at t_f and exits as the mission is over (its
/// flight record says so), none is left after t_f plus 5 s nor the router 10 s after the
/// last, and `orchestrator collect`
/// assembles from their records a results.json that passes the same checks as a mission
/// the orchestrator saw to the end.
#[test]
fn the_agents_finish_a_realtime_mission_without_their_ground_station() {
    the_ground_station_dies(false);
}

/// The same in a secure deployment: `run --spawn` starts a secure router of its own
/// (`orchestrator router --secure`), which outlives it. Safe, but not always on time: the
/// agents go on alone only once the router's lease for the dead orchestrator runs out.
#[test]
fn the_agents_finish_a_secure_realtime_mission_without_their_ground_station() {
    the_ground_station_dies(true);
}

fn the_ground_station_dies(secure: bool) {
    let scenario = "scenarios/small-8.toml";
    let creds = secure.then(|| keys(scenario, "keys-8-alone"));
    let mut args = vec!["--clock", "realtime", "--time-scale", "4"];
    if let Some(dir) = &creds {
        args.extend(["--secure", dir.to_str().unwrap()]);
    }
    let name = if secure {
        "deploy-alone-secure"
    } else {
        "deploy-alone"
    };
    let mut d = deploy(scenario, name, &args);
    let routers = kill_the_ground_station_after_round_3(&mut d);
    // At most (170 − 40) / 4 = 32.5 s of the mission were left.
    let took = wait_no_agents(d.port, Duration::from_secs(38));
    // The router ends 5 s after the last token went.
    let t0 = Instant::now();
    while !routers_on(d.port).is_empty() {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "the router outlived the mission"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    drop(routers);
    let records = d.dir.join("records");
    let mut alone = 0;
    for id in 0..8 {
        let r = flight_record(&records, id).expect("a flight record");
        // Every process ended its record, the failed ones too (they leave as told).
        let end = r["end"]
            .as_str()
            .unwrap_or_else(|| panic!("agent {id}'s record has no end"));
        if end.contains("failed by the orchestrator") || r["reports"].as_array().unwrap().len() < 4
        {
            continue;
        }
        assert!(end.contains("the mission is over"), "agent {id}: {end}");
        // Killed once round 3 (the window from t = 60 s) was decided, before t = 60 s: the
        // agents went on alone within the lease and the grace (over QUIC 3 s + 1.5 s, 18 s
        // of mission time at ×4), before the window from t = 80 s.
        let alone_from = r["on_its_own_from"].as_f64();
        assert!(
            alone_from.is_some_and(|t| t < 80.0),
            "agent {id} went on alone from t = {alone_from:?}"
        );
        // The scheduled failure at t = 35 s came before the ground station died.
        let heard = r["failures"].as_array().unwrap();
        assert_eq!(heard.len(), 1, "agent {id}: {}", r["failures"]);
        alone += 1;
    }
    assert!(alone >= 6, "only {alone} agents flew on alone");
    let results = collected(&d);
    let o = &results["outcome"];
    assert_eq!(o["check"]["holds"], true, "{}", o["check"]);
    // Over QUIC the router notices the dead orchestrator only when the lease it announced
    // (3 s) runs out: at ×4 the window until then is flown on the plans in force.
    assert_eq!(o["every_task_satisfied"], true, "{}", o["rsi"]);
    assert_eq!(o["all_parked"], true, "{o}");
    assert!(d.dir.join("collected").join("summary.md").exists());
    eprintln!("{alone} agents finished alone; the last left {took:?} after the orchestrator died");
}

/// Waits (at most 90 s) until an agent of `d` decided round 3, then SIGKILLs the
/// orchestrator; returns the router it started, which outlives it while the agents fly
/// (killed on drop if it stays).
fn kill_the_ground_station_after_round_3(d: &mut Deployment) -> Vec<KillOnDrop> {
    let t0 = Instant::now();
    while !(0..8).any(|id| agent_log(&d.dir, id).contains("decided round=3")) {
        assert!(
            t0.elapsed() < Duration::from_secs(90),
            "round 3 never decided"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut child = d.guard.0.take().unwrap();
    signal(child.id(), "-KILL");
    let _ = child.wait();
    let routers: Vec<KillOnDrop> = routers_on(d.port).into_iter().map(KillOnDrop).collect();
    assert_eq!(routers.len(), 1, "the router it started is not running");
    routers
}

/// Agent `id`'s flight record in `records`, once it is there (and whole).
fn flight_record(records: &std::path::Path, id: u64) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(records.join(format!("agent-{id}.json"))).ok()?;
    serde_json::from_str(&text).ok()
}

/// `orchestrator collect` of `d`'s flight records into DIR/collected: its results.json.
fn collected(d: &Deployment) -> serde_json::Value {
    orchestrator_ok(&[
        "collect",
        d.dir.join("records").to_str().unwrap(),
        "--out",
        d.dir.join("collected").to_str().unwrap(),
    ]);
    serde_json::from_str(
        &std::fs::read_to_string(d.dir.join("collected").join("results.json")).unwrap(),
    )
    .unwrap()
}

/// The ground station dies, then, once the first agent decided round 5 on its own, an
/// agent process that had not is killed (mid-planning): the others decide round 5 with it,
/// drop it from the rounds they announce themselves (an epoch of their own, without it),
/// keep clear of what it may be flying, and finish the mission; `collect` gives a
/// results.json that passes the checks, the killed agent leaving it at round 5's window
/// (no record holds what it flew from there). Had every agent decided, the first is
/// killed: out of the rounds from round 6 on (flying, in the record, the plan it last
/// decided).
#[test]
fn the_agents_drop_a_member_lost_after_their_ground_station_died() {
    a_member_is_lost_alone(false);
}

/// The same with the agent frozen (SIGSTOP) for 13 s, beyond Zenoh's lease and the token
/// grace, then let go: the others drop it as if dead; it flies on what it had — rounds
/// that nobody else is in cannot be decided — and ends at t_f; the collected results,
/// with its own record of the rounds it decided, pass the checks.
#[test]
fn the_agents_drop_a_member_frozen_after_their_ground_station_died() {
    a_member_is_lost_alone(true);
}

fn a_member_is_lost_alone(freeze: bool) {
    let name = if freeze {
        "deploy-alone-freeze"
    } else {
        "deploy-alone-drop"
    };
    let mut d = deploy(
        "scenarios/small-8.toml",
        name,
        &["--clock", "realtime", "--time-scale", "4"],
    );
    let routers = kill_the_ground_station_after_round_3(&mut d);
    let records = d.dir.join("records");
    let decided = |id: u64, round: u64| {
        flight_record(&records, id).is_some_and(|r| {
            r["reports"]
                .as_array()
                .is_some_and(|a| a.iter().any(|x| x["round"] == round))
        })
    };
    // Once the first agent's record holds round 5 (decided alone), that agent is frozen;
    // killed is one whose record does not hold it yet (if any): the others decide the round
    // with it, and no record holds its decision.
    let t0 = Instant::now();
    let first = loop {
        if let Some(id) = (0..8).find(|&id| decided(id, 5)) {
            break id;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(40),
            "no agent decided round 5"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    let live = |id: u64| {
        flight_record(&records, id).is_some_and(|r| {
            r["end"].is_null() && r["reports"].as_array().is_some_and(|a| !a.is_empty())
        })
    };
    let victim = match freeze {
        true => first,
        // The others decide over a second or more: one has not yet. It is stopped before it
        // is looked at again (its record is replaced whole, never seen half written), so
        // that it cannot decide before the kill.
        false => (0..8)
            .filter(|&id| live(id) && !decided(id, 5))
            .find(|&id| {
                let pid = agent_pid(d.port, id);
                signal(pid, "-STOP");
                let undecided = !decided(id, 5);
                if !undecided {
                    signal(pid, "-CONT");
                }
                undecided
            })
            .expect("an agent that has not decided round 5 when the first did"),
    };
    let pid = agent_pid(d.port, victim);
    if freeze {
        signal(pid, "-STOP");
        std::thread::sleep(Duration::from_secs(13));
        signal(pid, "-CONT");
    } else {
        signal(pid, "-KILL");
    }
    // At most (170 − 80) / 4 = 22.5 s of the mission were left.
    wait_no_agents(d.port, Duration::from_secs(30));
    drop(routers);
    let mut survivors = 0;
    for id in (0..8).filter(|&id| id != victim) {
        let r = flight_record(&records, id).expect("a flight record");
        let end = r["end"]
            .as_str()
            .unwrap_or_else(|| panic!("agent {id}'s record has no end"));
        if end.contains("failed by the orchestrator") {
            continue;
        }
        assert!(end.contains("the mission is over"), "agent {id}: {end}");
        assert!(
            agent_log(&d.dir, id).contains("dropping members that are gone")
                || agent_log(&d.dir, id).contains("without members that are gone"),
            "agent {id} never dropped agent {victim}"
        );
        // Its last round: among the others only, in an epoch of their own.
        let last = r["reports"].as_array().unwrap().last().unwrap().clone();
        let members: Vec<u64> = last["members"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| m.as_u64().unwrap())
            .collect();
        assert!(!members.contains(&victim), "agent {id}: {members:?}");
        assert_ne!(last["epoch"], 0, "agent {id}");
        assert!(last["round"].as_u64().unwrap() >= 7, "agent {id}: {last}");
        survivors += 1;
    }
    assert!(survivors >= 5, "only {survivors} agents finished");
    let results = collected(&d);
    let o = &results["outcome"];
    assert_eq!(o["check"]["holds"], true, "{}", o["check"]);
    let lost = events_of(&results, "lost");
    assert!(
        lost.iter().any(|e| e["agent"] == victim),
        "no event says agent {victim} was lost: {lost:?}"
    );
    let track = results["agents"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["id"] == victim)
        .unwrap();
    if !freeze {
        assert!(!decided(victim, 5), "killed before it decided round 5");
        // Its record ends before round 5, which the others had begun planning with it and
        // decided with it: it leaves the results at that window's start.
        assert_eq!(
            track["unrecorded_from"], 100.0,
            "{}",
            track["unrecorded_from"]
        );
        assert!(results["rounds"][5]["members"]
            .as_array()
            .unwrap()
            .iter()
            .all(|m| m != victim));
    } else {
        assert!(track.get("unrecorded_from").is_none());
    }
    if freeze {
        // Let go, it flew to t_f and ended its record.
        let r = flight_record(&records, victim).expect("a flight record");
        let end = r["end"].as_str().unwrap_or_default();
        assert!(end.contains("the mission is over"), "agent {victim}: {end}");
    }
    eprintln!(
        "agent {victim} lost (its record {} round 5); {survivors} finished without it",
        if decided(victim, 5) {
            "holds"
        } else {
            "does not hold"
        }
    );
}

/// Network namespaces and a veth pair of the test's own, removed on drop (the processes in
/// them are the test's to kill first).
struct Netns {
    names: [String; 2],
    /// The veth ends, one in each namespace.
    links: [String; 2],
}

impl Netns {
    /// Creates `<tag>a` and `<tag>b` joined by a veth pair with `10.<x>.0.1` and
    /// `10.<x>.0.2`; `Err` says why when the machine denies it.
    fn create(tag: &str, x: u8) -> Result<Netns, String> {
        let names = [format!("{tag}a"), format!("{tag}b")];
        let ip = |args: &[&str]| -> Result<(), String> {
            let out = Command::new("ip")
                .args(args)
                .output()
                .map_err(|e| format!("cannot run `ip`: {e}"))?;
            if out.status.success() {
                Ok(())
            } else {
                Err(format!(
                    "`ip {}` failed: {}",
                    args.join(" "),
                    String::from_utf8_lossy(&out.stderr).trim()
                ))
            }
        };
        let _ = ip(&["netns", "del", &names[0]]);
        let _ = ip(&["netns", "del", &names[1]]);
        ip(&["netns", "add", &names[0]])?;
        let (va, vb) = (format!("{tag}va"), format!("{tag}vb"));
        let ns = Netns {
            names: names.clone(),
            links: [va.clone(), vb.clone()],
        };
        ip(&["netns", "add", &names[1]])?;
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])?;
        ip(&["link", "set", &va, "netns", &names[0]])?;
        ip(&["link", "set", &vb, "netns", &names[1]])?;
        for (n, v, a) in [(&names[0], &va, 1), (&names[1], &vb, 2)] {
            ip(&[
                "-n",
                n,
                "addr",
                "add",
                &format!("10.{x}.0.{a}/24"),
                "dev",
                v,
            ])?;
            ip(&["-n", n, "link", "set", v, "up"])?;
            ip(&["-n", n, "link", "set", "lo", "up"])?;
        }
        Ok(ns)
    }

    /// Sets namespace `k`'s end of the veth pair down or up: its link is cut or restored
    /// (TCP connections stay; packets are lost meanwhile).
    fn set_link(&self, k: usize, up: bool) {
        let st = Command::new("ip")
            .args(["-n", &self.names[k], "link", "set", &self.links[k]])
            .arg(if up { "up" } else { "down" })
            .status()
            .unwrap();
        assert!(st.success());
    }

    /// Once `log` says round 1 is decided, cuts namespace 1's link for `secs` seconds,
    /// then waits (at most 150 s) for the mission's `orchestrator` to exit.
    fn cut_after_round_1(
        &self,
        log: &std::path::Path,
        secs: u64,
        orchestrator: &mut Child,
    ) -> std::process::ExitStatus {
        wait_for_text(log, "decided round=1", Duration::from_secs(90));
        self.set_link(1, false);
        std::thread::sleep(Duration::from_secs(secs));
        self.set_link(1, true);
        wait_exit(
            orchestrator,
            Instant::now(),
            Duration::from_secs(150),
            "the mission",
        )
    }

    fn exec(&self, k: usize, program: &std::path::Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.names[k]]).arg(program);
        c
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        // Deleting a namespace removes its end of the veth pair, and so the pair.
        for n in &self.names {
            let _ = Command::new("ip").args(["netns", "del", n]).status();
        }
    }
}

/// A dropped agent rejoins across a real link: a standalone router, the orchestrator and
/// agents 1–7 in one network namespace, agent 0 alone in another. Agent 0's link is cut
/// for 13 s — beyond Zenoh's lease (10 s) and the token grace, within the agent's link
/// grace (15 s, counted from when it notices) — so it is lost and the round restarts
/// without it while it counts as flying on; restored, it reconnects, its token comes back
/// and the next round takes it back. The mission (real-time clock, paced ×4) completes
/// with every check holding. The link comes back about 1.4 s (wall) before round 4 is
/// ordered (rounds come every 5 s) and about 1.2 s after the clock counted the agent lost;
/// the agent reconnects within its 1 s retry period and is taken back at round 4, or at
/// round 5 when it reconnects up to about 6 s late. Runs have been seen in which the token
/// came back about 5 s late (cause unknown): with a 14 s cut, and the clock taking in
/// returned tokens only up to the previous round's decision, that made it round 6, and
/// agent 1, held up by it, ended 40 m short. The round that takes it back re-forms every
/// coalition and sends no agent to a task it cannot reach by t_f
/// (`agent::mission::costs::round_row`); before that rule, a run on CI took agent 0 back
/// at round 5 and sent agent 1 some 850 m across, to end 156 m short.
#[test]
fn an_agent_cut_off_beyond_the_lease_rejoins() {
    let tag = format!("sr{}", std::process::id() % 100_000);
    let x = 100 + (std::process::id() % 100) as u8 + 1;
    let ns = match Netns::create(&tag, x) {
        Ok(ns) => ns,
        Err(why) => {
            eprintln!("SKIPPED an_agent_cut_off_beyond_the_lease_rejoins: {why}");
            return;
        }
    };
    let orchestrator_bin = std::path::Path::new(env!("CARGO_BIN_EXE_orchestrator"));
    let dir = scratch("deploy-cut-rejoin");
    std::fs::create_dir_all(&dir).unwrap();
    let port = free_port();
    let (local, across) = (
        format!("tcp/127.0.0.1:{port}"),
        format!("tcp/10.{x}.0.1:{port}"),
    );
    let mut procs = Procs(Vec::new());
    let log = |name: &str| std::fs::File::create(dir.join(name)).unwrap();
    procs.0.push(
        ns.exec(0, orchestrator_bin)
            .args(["router", "--listen", &local, "--listen", &across])
            .stdout(Stdio::null())
            .stderr(log("router.log"))
            .spawn()
            .unwrap(),
    );
    // Once it listens (seen from inside its namespace).
    let listening = ns
        .exec(0, std::path::Path::new("timeout"))
        .args(["10", "bash", "-c"])
        .arg(format!(
            "until (exec 3<>/dev/tcp/127.0.0.1/{port}) 2>/dev/null; do sleep 0.05; done"
        ))
        .status()
        .unwrap();
    assert!(listening.success(), "the router never listened");
    let scenario = repo("scenarios/small-8.toml");
    procs.0.push(
        ns.exec(0, orchestrator_bin)
            .args(["run", scenario.to_str().unwrap(), "--connect", &local])
            // Paced (t_f = 170 s in 42.5 s), so that the mission is still on when the link
            // is back.
            .args(["--clock", "realtime", "--time-scale", "4"])
            .args(["--timeout", "60", "--out", dir.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(log("orchestrator.log"))
            .spawn()
            .unwrap(),
    );
    for i in 0..8 {
        let (k, endpoint) = if i == 0 { (1, &across) } else { (0, &local) };
        procs.0.push(
            ns.exec(k, &agent_bin())
                .args(["--id", &i.to_string(), "--connect", endpoint])
                .args(["--timeout", "60"])
                .stdout(Stdio::null())
                .stderr(log(&format!("agent-{i}.log")))
                .spawn()
                .unwrap(),
        );
    }
    let read = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap_or_default();
    let status = ns.cut_after_round_1(&dir.join("agent-0.log"), 13, &mut procs.0[1]);
    assert!(status.success(), "{}", read("orchestrator.log"));
    let results: serde_json::Value = serde_json::from_str(&read("results.json")).unwrap();
    let o = &results["outcome"];
    assert_eq!(o["check"]["holds"], true, "{}", o["check"]);
    assert_eq!(o["every_task_satisfied"], true);
    assert!(o.get("out").is_none(), "{}", o["out"]);
    lost_and_taken_back_once(&results, 0);
    // Everyone else parks; agent 0, out for about a minute of mission time, parks or, if
    // its position was too far for what was left, flew at V_max (10 m/s) from 10 s after it
    // was taken back until it had to brake.
    let back_at = events_of(&results, "rejoined")[0]["t"].as_f64().unwrap();
    assert!(
        back_at <= 100.0,
        "taken back at t = {back_at} s, after round 5"
    );
    for p in o["parked"].as_array().unwrap() {
        if p["agent"] == 0 && !p["reason"].is_null() {
            let slowest = track_of(&results, 0)["samples"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|x| (back_at + 10.0..=160.0).contains(&x["t"].as_f64().unwrap()))
                .map(|x| {
                    let v = &x["v"];
                    v[0].as_f64().unwrap().hypot(v[1].as_f64().unwrap())
                })
                .fold(f64::INFINITY, f64::min);
            assert!(
                slowest > 9.5,
                "{p}: as slow as {slowest} m/s after t = {back_at} s"
            );
        } else {
            assert!(p["reason"].is_null(), "{p}");
        }
    }
    assert!(read("agent-0.log").contains("taken back into the rounds"));
}

/// Kills every process it holds when dropped.
struct Procs(Vec<Child>);
impl Drop for Procs {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
        }
        for c in &mut self.0 {
            let _ = c.wait();
        }
    }
}

/// The LAN path for real: the orchestrator in one network namespace, the agents in another,
/// reaching the router across a veth pair (not loopback); failures by the `fail` command;
/// the agents' link cut for 3 s mid-mission loses nobody.
#[test]
fn agents_in_another_network_namespace_fly_the_mission() {
    let tag = format!("sw{}", std::process::id() % 100_000);
    let x = 100 + (std::process::id() % 100) as u8;
    let ns = match Netns::create(&tag, x) {
        Ok(ns) => ns,
        Err(why) => {
            eprintln!("SKIPPED agents_in_another_network_namespace_fly_the_mission: {why}");
            return;
        }
    };
    let agent = agent_bin();
    let dir = scratch("deploy-netns");
    std::fs::create_dir_all(&dir).unwrap();
    let endpoint = format!("tcp/10.{x}.0.1:{}", free_port());
    let scenario = repo("scenarios/small-8.toml");
    let mut procs = Procs(Vec::new());
    let orchestrator = ns
        .exec(0, std::path::Path::new(env!("CARGO_BIN_EXE_orchestrator")))
        .args(["run", scenario.to_str().unwrap(), "--listen", &endpoint])
        .args(["--timeout", "60", "--out", dir.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.join("orchestrator.log")).unwrap())
        .spawn()
        .unwrap();
    procs.0.push(orchestrator);
    for i in 0..8 {
        let log = std::fs::File::create(dir.join(format!("agent-{i}.log"))).unwrap();
        let c = ns
            .exec(1, &agent)
            .args([
                "--id",
                &i.to_string(),
                "--connect",
                &endpoint,
                "--timeout",
                "60",
            ])
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap();
        procs.0.push(c);
    }
    // Mid-mission, the agents' namespace loses its link for 3 s (less than Zenoh's
    // 10 s lease): nobody is lost, and the mission goes on when the link is back.
    let status = ns.cut_after_round_1(&dir.join("agent-0.log"), 3, &mut procs.0[0]);
    assert!(
        status.success(),
        "{}",
        std::fs::read_to_string(dir.join("orchestrator.log")).unwrap_or_default()
    );
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("results.json")).unwrap()).unwrap();
    let o = &results["outcome"];
    assert_eq!(o["every_task_satisfied"], true);
    assert_eq!(o["all_parked"], true);
    assert_eq!(o["check"]["holds"], true);
    let events = results["events"].as_array().unwrap();
    assert!(
        events.iter().all(|e| e["kind"] != "lost"),
        "an agent was lost to a 3 s cut: {events:?}"
    );
    // The scheduled failure was injected by command: the failed agents exited by themselves.
    let failed: Vec<usize> = results["agents"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| !a["failed_at"].is_null())
        .map(|a| a["id"].as_u64().unwrap() as usize)
        .collect();
    assert!(!failed.is_empty());
    for &i in &failed {
        let log = std::fs::read_to_string(dir.join(format!("agent-{i}.log"))).unwrap();
        assert!(
            log.contains("failed by the orchestrator"),
            "agent {i}: {log}"
        );
    }
    // Every agent exits once the orchestrator stops the mission.
    let t1 = Instant::now();
    for c in &mut procs.0[1..] {
        wait_exit(c, t1, Duration::from_secs(20), "an agent, after the stop,");
    }
}

/// A rogue client that publishes one control message on the mission's key once the
/// mission's first round is decided (agent 0 logged it), then closes.
fn control_once(
    port: u16,
    mission: u64,
    control: protocol::control::Control,
    dir: &std::path::Path,
) {
    wait_for_log(dir, 0, "decided", Duration::from_secs(60));
    let rt = agent_net::async_runtime().unwrap();
    rt.block_on(async {
        let cfg = agent_net::config(
            agent_net::Mode::Client,
            &[],
            &[format!("tcp/127.0.0.1:{port}")],
            None,
        )
        .unwrap();
        let session = zenoh::open(cfg).await.expect("the router is up");
        session
            .put(protocol::keys::control(mission), control.to_json())
            .await
            .unwrap();
        let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
    });
}

/// Waits (at most `limit`) until no agent process connected to `port` is left.
fn wait_no_agents(port: u16, limit: Duration) -> Duration {
    let t0 = Instant::now();
    loop {
        let left = agents_on(port);
        if left.is_empty() {
            return t0.elapsed();
        }
        assert!(
            t0.elapsed() < limit,
            "agent processes still there after {limit:?}: {left:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Every agent lost mid-mission (a failure command naming them all): the orchestrator ends
/// with a clear error, no panic, and no agent process is left.
#[test]
fn losing_every_agent_ends_with_a_clear_error() {
    let s = agent::mission::Scenario::load(&repo("scenarios/small-4.toml")).unwrap();
    let mut d = deploy("scenarios/small-4.toml", "deploy-all-lost", &[]);
    let all = s.agents.iter().map(|a| a.id).collect();
    let fail = protocol::control::Control::Fail {
        mission: s.mission_id(),
        agents: all,
    };
    control_once(d.port, s.mission_id(), fail, &d.dir);
    let child = d.guard.0.take().unwrap();
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("every agent was lost"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    wait_no_agents(d.port, Duration::from_secs(2));
    // Whatever results exist are written: what was flown, and the deployment's numbers.
    let partial = read_partial(&d.dir);
    assert!(partial["error"]
        .as_str()
        .unwrap()
        .contains("every agent was lost"));
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.dir.join("run.json")).unwrap()).unwrap();
    assert!(run["error"]
        .as_str()
        .unwrap()
        .contains("every agent was lost"));
}

/// partial.json of a mission that ended early, checked for what it must hold: the error,
/// a track per agent whose samples end no later than the mission time reached.
fn read_partial(dir: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("partial.json")).expect("partial.json written");
    let p: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(p["schema"], "swarm-decide/partial/v1");
    let t = p["t"].as_f64().unwrap();
    for a in p["agents"].as_array().unwrap() {
        if let Some(last) = a["samples"].as_array().unwrap().last() {
            assert!(
                last["t"].as_f64().unwrap() <= t + 1e-9,
                "{last} after t = {t}"
            );
        }
    }
    p
}

/// However the orchestrator stops — SIGINT or SIGTERM at start-up, mid-round or (real time)
/// while it waits for the next window, or SIGKILL in lockstep — no agent process it spawned
/// is left 2 s later, nor the router it started in real time; interrupted, it says so.
/// (A SIGKILL in real time is what the agents fly through:
/// `the_agents_finish_a_realtime_mission_without_their_ground_station`.)
#[test]
fn no_agent_outlives_its_orchestrator() {
    for (signal_name, when) in [
        ("-INT", "start-up"),
        ("-TERM", "start-up"),
        ("-INT", "mid-round"),
        ("-TERM", "mid-round"),
        ("-KILL", "mid-round"),
        // Real time (×2): between rounds it sleeps until the next window; its agents and
        // the router it started must go too.
        ("-INT", "real-time"),
        ("-TERM", "real-time"),
    ] {
        let name = format!("deploy-stop{signal_name}-{when}");
        let realtime = ["--clock", "realtime", "--time-scale", "2"];
        let extra: &[&str] = if when == "real-time" { &realtime } else { &[] };
        let mut d = deploy("scenarios/small-12.toml", &name, extra);
        if when == "start-up" {
            // Some agents are up, not all have their tokens yet (or just so).
            let t0 = Instant::now();
            while agents_on(d.port).len() < 3 {
                assert!(t0.elapsed() < Duration::from_secs(30), "no agents started");
                std::thread::sleep(Duration::from_millis(5));
            }
        } else {
            wait_for_log(&d.dir, 0, "decided round=1", Duration::from_secs(90));
        }
        let mut child = d.guard.0.take().unwrap();
        signal(child.id(), signal_name);
        let status = child.wait().unwrap();
        let took = wait_no_agents(d.port, Duration::from_secs(2));
        let routers = routers_on(d.port);
        for &pid in &routers {
            let _ = KillOnDrop(pid);
        }
        assert!(
            routers.is_empty(),
            "{signal_name} at {when}: its router is left"
        );
        let mut err = String::new();
        if let Some(mut e) = child.stderr.take() {
            let _ = std::io::Read::read_to_string(&mut e, &mut err);
        }
        assert!(!status.success(), "{signal_name} at {when}: {err}");
        if signal_name != "-KILL" {
            assert!(
                err.contains("interrupted"),
                "{signal_name} at {when}: {err}"
            );
        }
        assert!(!err.contains("panicked"), "{signal_name} at {when}: {err}");
        if signal_name != "-KILL" && when == "mid-round" {
            // A deliberate stop writes what was flown: at least round 0.
            let partial = read_partial(&d.dir);
            assert!(partial["error"].as_str().unwrap().contains("interrupted"));
            assert!(!partial["rounds"].as_array().unwrap().is_empty());
        }
        eprintln!("{signal_name} at {when}: no agent left after {took:?}");
    }
}

/// A frozen orchestrator (SIGSTOP: its router and clock stop, its token stays until the
/// link's lease runs out) is a lost ground station in lockstep: every agent leaves with an
/// error within the lease plus 2 s.
#[test]
fn agents_leave_with_an_error_when_the_orchestrator_freezes() {
    let d = deploy("scenarios/small-4.toml", "deploy-freeze", &[]);
    wait_for_log(&d.dir, 0, "decided", Duration::from_secs(60));
    let pid = d.guard.0.as_ref().unwrap().id();
    // The guard SIGKILLs it at the end (a stopped process too).
    signal(pid, "-STOP");
    // Zenoh's default lease is 10 s.
    let took = wait_no_agents(d.port, Duration::from_secs(12));
    for id in 0..4 {
        let log = agent_log(&d.dir, id);
        assert!(
            log.contains("error: "),
            "agent {id} did not leave with an error:\n{log}"
        );
    }
    eprintln!("agents left {took:?} after the orchestrator froze");
    drop(d);
}

/// Runs `orchestrator ARGS…` to its end, which must be a success (else its stderr is the
/// failure's message).
fn orchestrator_ok(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_orchestrator"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "orchestrator {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Writes a mission's credentials with `orchestrator keys` into a scratch directory.
fn keys(scenario: &str, name: &str) -> PathBuf {
    let dir = scratch(name);
    let path = repo(scenario);
    orchestrator_ok(&[
        "keys",
        path.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    dir
}

/// A secure deployment (`--secure`): a client without a certificate of the mission's
/// authority cannot connect; the observer's certificate can watch the telemetry, but its
/// stop command and frames are denied by the router; agent 0's certificate cannot publish
/// on agent 1's key or on the control key (denied), and a frame on its own key that claims
/// to come from agent 1 is refused by the receivers. The mission equals the simulator's.
#[test]
fn a_secure_mission_admits_only_its_credentials_and_each_speaks_for_itself() {
    secure_mission_under_attack(false);
}

/// The same with the policy enforced by a standalone router (`orchestrator router
/// --secure`) of which the orchestrator is a client like the agents.
#[test]
fn a_secure_standalone_router_admits_only_its_credentials_and_each_speaks_for_itself() {
    secure_mission_under_attack(true);
}

/// `orchestrator router --secure` on `port` for `scenario`, once it is up (it says so on
/// stdout; a QUIC port cannot be probed with a TCP connect).
fn secure_router(port: u16, creds: &std::path::Path, scenario: &str, link: Option<u16>) -> Guard {
    let mut c = Command::new(env!("CARGO_BIN_EXE_orchestrator"));
    c.args(["router", "--listen", &format!("tcp/127.0.0.1:{port}")]);
    if let Some(l) = link {
        c.args(["--connect", &format!("tcp/127.0.0.1:{l}")]);
    }
    let mut child = c
        .args(["--secure", creds.to_str().unwrap()])
        .args(["--scenario", repo(scenario).to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    let out = child.stdout.take().unwrap();
    let g = Guard(Some(child));
    std::io::BufRead::read_line(&mut std::io::BufReader::new(out), &mut line).unwrap();
    assert!(
        line.contains("listening"),
        "the router did not start: {line}"
    );
    g
}

fn secure_mission_under_attack(standalone: bool) {
    use protocol::control::Control;
    let scenario = "scenarios/small-8.toml";
    let s = agent::mission::Scenario::load(&repo(scenario)).unwrap();
    let mission = s.mission_id();
    let tag = if standalone { "-router" } else { "" };
    let creds = keys(scenario, &format!("keys-8{tag}"));
    let stranger = keys(scenario, &format!("keys-8-other{tag}"));
    let dir = creds.to_str().unwrap().to_string();
    let secure = ["--secure", dir.as_str(), "--compare"];
    let (_router, d) = if standalone {
        let port = free_port();
        let r = secure_router(port, &creds, scenario, None);
        let at = format!("tcp/127.0.0.1:{port}");
        let net = ["--connect", at.as_str()];
        (
            Some(r),
            deploy_net(scenario, "deploy-secure-router", port, &net, &secure),
        )
    } else {
        (None, deploy(scenario, "deploy-secure", &secure))
    };
    let (port, run_dir) = (d.port, d.dir.clone());
    let rogue = std::thread::spawn(move || {
        wait_for_log(&run_dir, 0, "decided", Duration::from_secs(60));
        let rt = agent_net::async_runtime().unwrap();
        rt.block_on(async {
            let endpoint = vec![agent_net::tls_endpoint(&format!("tcp/127.0.0.1:{port}"))];
            let open = |certs: Option<(PathBuf, String)>| {
                let endpoint = endpoint.clone();
                async move {
                    let mut cfg =
                        agent_net::config(agent_net::Mode::Client, &[], &endpoint, None).unwrap();
                    if let Some((dir, name)) = certs {
                        cfg =
                            agent_net::with_tls(cfg, agent_net::Mode::Client, &dir, &name).unwrap();
                    }
                    zenoh::open(cfg).await
                }
            };
            // No certificate at all, and one of another authority.
            let bare = open(None).await.is_err();
            let foreign = open(Some((stranger.clone(), "observer".into())))
                .await
                .is_err();
            // The observer: it hears the telemetry; its puts are denied.
            let observer = open(Some((creds.clone(), "observer".into())))
                .await
                .unwrap();
            let (tx, heard) = std::sync::mpsc::channel();
            let _sub = observer
                .declare_subscriber(protocol::keys::all_telemetry(mission))
                .callback(move |_| {
                    let _ = tx.send(());
                })
                .await
                .unwrap();
            let stop = Control::Stop { mission }.to_json();
            let garbage = vec![0xde, 0xad, 0xbe, 0xef, 1, 2, 3];
            // Agent 0's credentials in a second session.
            let zero = open(Some((creds.clone(), agent_net::cert_name(0))))
                .await
                .unwrap();
            let body = protocol::Body::ProfileRequest(protocol::ProfileRequest {
                tag: protocol::RoundTag { round: 1, epoch: 0 },
                missing: vec![u64::MAX],
            });
            let as_one = protocol::encode(mission, 1, &body);
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_secs(4) {
                let _ = observer
                    .put(protocol::keys::control(mission), stop.clone())
                    .await;
                let _ = observer
                    .put(protocol::keys::agent_frames(mission, 3), garbage.clone())
                    .await;
                let _ = zero
                    .put(protocol::keys::control(mission), stop.clone())
                    .await;
                let _ = zero
                    .put(protocol::keys::agent_frames(mission, 1), garbage.clone())
                    .await;
                let _ = zero
                    .put(protocol::keys::agent_frames(mission, 0), as_one.clone())
                    .await;
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            let heard = heard.try_iter().count();
            let _ = tokio::time::timeout(Duration::from_secs(2), observer.close()).await;
            let _ = tokio::time::timeout(Duration::from_secs(2), zero.close()).await;
            (bare, foreign, heard)
        })
    });
    let f = d.finish();
    let (bare, foreign, heard) = rogue.join().unwrap();
    assert!(bare, "a client without a certificate connected");
    assert!(foreign, "a certificate of another authority was accepted");
    assert!(heard > 0, "the observer heard no telemetry");
    assert_eq!(f.run["in_process"]["same"], true, "{}", f.run["in_process"]);
    let refused = &f.run["refused"];
    assert_eq!(
        refused["undecodable"], 0,
        "a denied frame got through: {refused}"
    );
    assert!(
        refused["forged_sender"].as_u64().unwrap() > 0,
        "the forged sender on agent 0's own key was not refused: {refused}"
    );
    failed_as_told(&f);
}

/// `orchestrator router` on `port` (linked to the router on `link`, if any), once it
/// listens.
fn router(port: u16, link: Option<u16>) -> Guard {
    let mut c = Command::new(env!("CARGO_BIN_EXE_orchestrator"));
    c.args(["router", "--listen", &format!("tcp/127.0.0.1:{port}")]);
    if let Some(l) = link {
        c.args(["--connect", &format!("tcp/127.0.0.1:{l}")]);
    }
    let g = Guard(Some(
        c.stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    ));
    let t0 = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "the router never listened"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    g
}

/// What a mission whose routers failed under it must still be: the simulator's (lockstep,
/// nobody lost), every agent having seen the blink: its link down and back, or tokens gone
/// and back within the grace (a move to another router can be quicker than a look at the
/// link).
fn survived_the_routers(f: &Finished, agents: u64) {
    let cmp = &f.run["in_process"];
    assert_eq!(cmp["same"], true, "{cmp}");
    let events = f.results["events"].as_array().unwrap();
    assert!(
        events.iter().all(|e| e["kind"] != "lost"),
        "nobody may be lost: {events:?}"
    );
    // The blinks are told: the tokens went with the router and came back.
    let blinks = events_of(&f.results, "link_lost").len();
    assert!(blinks > 0, "no link_lost event: {events:?}");
    assert_eq!(f.run["links_lost"], blinks as u64);
    for id in 0..agents {
        let log = agent_log(&f.dir, id);
        assert!(
            log.contains("the link to the router is back")
                || log.contains("came back within the grace"),
            "agent {id} never saw its link blink:\n{log}"
        );
    }
}

/// The only router, SIGKILLed mid-mission and restarted a second later on the same port:
/// every process reconnects, tokens that came back are no failures, whatever was said while
/// the link was down is said again, and the mission is the simulator's.
#[test]
fn a_mission_goes_on_when_its_router_restarts() {
    let port = free_port();
    let mut r = router(port, None);
    let at = format!("tcp/127.0.0.1:{port}");
    let d = deploy_net(
        "scenarios/small-12.toml",
        "deploy-router-restart",
        port,
        &["--connect", &at],
        &["--compare"],
    );
    wait_for_log(&d.dir, 0, "decided round=1", Duration::from_secs(90));
    let mut old = r.0.take().unwrap();
    signal(old.id(), "-9");
    let _ = old.wait();
    std::thread::sleep(Duration::from_secs(1));
    let _r = router(port, None);
    let f = d.finish();
    survived_the_routers(&f, 12);
}

/// Two routers linked to each other; the one every process is on is SIGKILLed mid-mission:
/// they all move to the other, and the mission is the simulator's.
#[test]
fn a_mission_goes_on_when_one_of_two_routers_dies() {
    let (pa, pb) = (free_port(), free_port());
    let a = router(pa, None);
    let b = router(pb, Some(pa));
    one_of_two_routers_dies(
        "scenarios/small-12.toml",
        "deploy-two-routers",
        [a, b],
        [pa, pb],
        &[],
    );
}

/// The same with two secure routers (`router --secure`): each admits the other by its
/// `router` certificate and routes the mission between them.
#[test]
fn a_secure_mission_goes_on_when_one_of_two_secure_routers_dies() {
    let scenario = "scenarios/small-8.toml";
    let creds = keys(scenario, "keys-8-two-routers");
    let (pa, pb) = (free_port(), free_port());
    let a = secure_router(pa, &creds, scenario, None);
    let b = secure_router(pb, &creds, scenario, Some(pa));
    let secure = ["--secure", creds.to_str().unwrap()];
    one_of_two_routers_dies(
        scenario,
        "deploy-two-secure-routers",
        [a, b],
        [pa, pb],
        &secure,
    );
}

/// Flies `scenario` with every process connected to the first of two linked routers (then
/// the second), SIGKILLs the first mid-round, and checks that the mission survived.
fn one_of_two_routers_dies(
    scenario: &str,
    name: &str,
    [mut first, _second]: [Guard; 2],
    [pa, pb]: [u16; 2],
    extra: &[&str],
) {
    let (ea, eb) = (format!("tcp/127.0.0.1:{pa}"), format!("tcp/127.0.0.1:{pb}"));
    let extra: Vec<&str> = extra.iter().copied().chain(["--compare"]).collect();
    let d = deploy_net(
        scenario,
        name,
        pa,
        &["--connect", &ea, "--connect", &eb],
        &extra,
    );
    wait_for_log(&d.dir, 0, "decided round=1", Duration::from_secs(90));
    let mut killed = first.0.take().unwrap();
    signal(killed.id(), "-9");
    let _ = killed.wait();
    let f = d.finish();
    let agents = agent::mission::Scenario::load(&repo(scenario))
        .unwrap()
        .agents
        .len();
    survived_the_routers(&f, agents as u64);
}

/// A clock that announces round 0 and then nothing more, its token and router staying up:
/// the agents decide the round, wait `--timeout` plus a replanning interval for the next
/// one, and then leave with an error that says the clock is stalled (the round watchdog).
#[test]
fn agents_leave_with_an_error_when_the_clock_stalls() {
    use protocol::control::{Control, Telemetry};
    let scenario = repo("scenarios/small-4.toml");
    let s = agent::mission::Scenario::load(&scenario).unwrap();
    let (mission, text) = (s.mission_id(), s.to_toml());
    let ids: Vec<u32> = s.agents.iter().map(|a| a.id).collect();
    let port = free_port();
    let dir = scratch("deploy-stalled-clock");
    std::fs::create_dir_all(&dir).unwrap();
    let timeout = 3.0;
    let rt = agent_net::async_runtime().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let session = rt.block_on(async {
        let cfg = agent_net::config(
            agent_net::Mode::Router,
            std::slice::from_ref(&endpoint),
            &[],
            None,
        )
        .unwrap();
        zenoh::open(cfg).await.unwrap()
    });
    let (_token, _serve, reports) = rt.block_on(async {
        let token = session
            .liveliness()
            .declare_token(protocol::keys::orchestrator_alive(mission))
            .await
            .unwrap();
        let zid = session.zid().to_string();
        let serve = session
            .declare_queryable(protocol::keys::scenario())
            .callback(move |q| {
                let _ = zenoh::Wait::wait(
                    q.reply(protocol::keys::scenario(), text.clone().into_bytes())
                        .attachment(zid.clone()),
                );
            })
            .await
            .unwrap();
        let reports = session
            .declare_subscriber(protocol::keys::all_telemetry(mission))
            .await
            .unwrap();
        (token, serve, reports)
    });
    let mut procs = Procs(Vec::new());
    for &id in &ids {
        let log = std::fs::File::create(dir.join(format!("agent-{id}.log"))).unwrap();
        let child = Command::new(agent_bin())
            .args(["--id", &id.to_string(), "--connect", &endpoint])
            .args(["--timeout", &timeout.to_string()])
            .stdin(Stdio::null())
            .stdout(log.try_clone().unwrap())
            .stderr(log)
            .spawn()
            .unwrap();
        procs.0.push(child);
    }
    let logs = |id: u32| std::fs::read_to_string(dir.join(format!("agent-{id}.log"))).unwrap();
    let t0 = Instant::now();
    while !ids.iter().all(|&i| logs(i).contains("token declared")) {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the agents never joined"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let round = Control::Round {
        mission,
        round: 0,
        epoch: 0,
        t: 0.0,
        members: ids.clone(),
        deadline_in_s: None,
        time_scale: None,
        out: Vec::new(),
        rejoined: Vec::new(),
    };
    rt.block_on(async {
        session
            .put(protocol::keys::control(mission), round.to_json())
            .await
            .unwrap();
        let mut decided = std::collections::BTreeSet::new();
        while decided.len() < ids.len() {
            let sample = tokio::time::timeout(Duration::from_secs(60), reports.recv_async())
                .await
                .expect("every agent reports round 0")
                .unwrap();
            if let Ok(Telemetry::Round(r)) = Telemetry::from_json(&sample.payload().to_bytes()) {
                decided.insert(r.agent);
            }
        }
    });
    let decided_at = Instant::now();
    let patience = Duration::from_secs_f64(timeout + s.horizon.replan_every);
    for (k, c) in procs.0.iter_mut().enumerate() {
        let status = wait_exit(
            c,
            decided_at,
            patience + Duration::from_secs(10),
            &format!("agent {k}, waiting for the stalled clock,"),
        );
        assert!(!status.success(), "agent {k} left without an error");
        assert!(logs(ids[k]).contains("stalled"), "{}", logs(ids[k]));
    }
    let took = decided_at.elapsed();
    assert!(
        took + Duration::from_secs(1) >= patience,
        "the agents left after {took:?}, before the watchdog's {patience:?}"
    );
    eprintln!("agents left {took:?} after the last round (watchdog {patience:?})");
    rt.block_on(async {
        let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
    });
}

/// Load: 100 agent processes on this machine (the generated 100-agent mission, 3 tasks,
/// the paper's failure rule), every round run by processes that share the cores with 99
/// others: no agent is lost that the scenario did not fail, every task is satisfied and
/// the flight is collision-free. (The 200-agent mission as 200 processes is measured in
/// docs/deployment.md; it does not fit CI's time.)
#[test]
fn a_hundred_agent_processes_lose_nobody_the_scenario_did_not_fail() {
    let dir = scratch("deploy-load-100");
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("gen100.toml");
    let generated = Command::new(env!("CARGO_BIN_EXE_orchestrator"))
        .args(["generate", "--agents", "100", "--tasks", "3", "--seed", "1"])
        .args(["--r-comm", "615", "--failure", "--out"])
        .arg(&scenario)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(generated.success());
    let d = deploy_alone(scenario.to_str().unwrap(), "deploy-load-100/run", &[]);
    let f = d.finish_within(Check::Nothing, Duration::from_secs(600));
    assert_eq!(f.run["lost"], 0, "{}", f.run);
    let o = &f.results["outcome"];
    assert_eq!(o["every_task_satisfied"], true, "{}", o["rsi"]);
    assert_eq!(o["check"]["holds"], true, "{}", o["check"]);
    assert!(o.get("out").is_none(), "{}", o["out"]);
    let events = f.results["events"].as_array().unwrap();
    assert!(events.iter().all(|e| e["kind"] != "lost"), "{events:?}");
    eprintln!(
        "100 agent processes: {} s wall, rounds {:?}",
        f.run["mission_wall_s"],
        f.run["rounds"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["wall_s"].as_f64().unwrap().round())
            .collect::<Vec<_>>()
    );
}

/// A slow agent is not a dead one: an agent process frozen (SIGSTOP) for 4 s in the middle
/// of a round — less than Zenoh's lease (10 s) and the router's wait on a blocked link
/// (5 s) — and then resumed is not lost: the round waits for it, nobody restarts, and the
/// mission is the simulator's.
#[test]
fn an_agent_frozen_for_less_than_the_lease_is_not_lost() {
    let d = deploy(
        "scenarios/small-12.toml",
        "deploy-brief-freeze",
        &["--compare"],
    );
    wait_for_log(&d.dir, 5, "decided round=1", Duration::from_secs(90));
    let pid = agent_pid(d.port, 5);
    let _stopped = KillOnDrop(pid);
    signal(pid, "-STOP");
    std::thread::sleep(Duration::from_secs(4));
    signal(pid, "-CONT");
    let f = d.finish();
    let events = f.results["events"].as_array().unwrap();
    assert!(
        events.iter().all(|e| e["kind"] != "lost"),
        "a frozen agent was lost: {events:?}"
    );
    assert_eq!(f.run["in_process"]["same"], true, "{}", f.run["in_process"]);
}
