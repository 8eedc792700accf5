//! The real deployment on loopback: the orchestrator embeds the router and spawns one agent
//! process per agent. Every test picks a free port, bounds its run time, and checks that no
//! agent process of its own is left behind (also when it fails: the orchestrator is killed
//! by a guard, and the orchestrator's own guard kills its agents).

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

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
            c.args(["build", "-p", "swarm-agent", "--bin", "agent"]);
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

/// Live processes whose command line connects to this port (read from /proc, Linux).
fn agents_on(port: u16) -> Vec<String> {
    let needle = format!("tcp/127.0.0.1:{port}");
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
        // A zombie has an empty command line; only live agent processes count.
        let is_agent = cmd.first().is_some_and(|c| c.ends_with("/agent"));
        if is_agent && cmd.iter().any(|a| a == &needle) {
            out.push(cmd.join(" "));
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
}

fn deploy(scenario: &str, name: &str, extra: &[&str]) -> Deployment {
    let agent = agent_bin();
    let port = free_port();
    let dir = scratch(name);
    let child = Command::new(env!("CARGO_BIN_EXE_orchestrator"))
        .args(["run", repo(scenario).to_str().unwrap(), "--spawn"])
        .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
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
    }
}

impl Deployment {
    /// Waits (at most 120 s) for the orchestrator to succeed and returns its run.json, after
    /// checking what every deployment must give: the live agents agree, every task is
    /// satisfied, and no agent process is left.
    fn finish(mut self) -> serde_json::Value {
        let t0 = Instant::now();
        let status = loop {
            if let Some(st) = self.guard.0.as_mut().unwrap().try_wait().unwrap() {
                break st;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(120),
                "the deployment did not finish in 120 s"
            );
            std::thread::sleep(Duration::from_millis(50));
        };
        let out = self.guard.0.take().unwrap().wait_with_output().unwrap();
        assert!(status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let r: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(self.dir.join("run.json")).unwrap())
                .unwrap();
        assert_eq!(r["agree"], true);
        for x in r["rsi"].as_array().unwrap() {
            assert!(x.as_f64().unwrap() >= 1.0, "{}", r["rsi"]);
        }
        let left = agents_on(self.port);
        assert!(left.is_empty(), "agent processes left behind: {left:?}");
        r
    }
}

#[test]
fn twelve_agent_processes_decide_together() {
    let d = deploy("scenarios/small-12.toml", "deploy-12", &[]);
    let dir = d.dir.clone();
    let r = d.finish();
    assert_eq!(r["agents"], 12);
    assert_eq!(r["decisions"].as_array().unwrap().len(), 12);
    // One log per agent process.
    for i in 0..12 {
        assert!(dir.join("logs").join(format!("agent-{i}.log")).exists());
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

#[test]
fn garbage_on_the_mission_keys_does_not_change_the_outcome() {
    let scenario = repo("scenarios/small-8.toml");
    let s = agent::mission::Scenario::load(&scenario).unwrap();
    let mission = s.mission_id();
    let d = deploy("scenarios/small-8.toml", "deploy-garbage", &[]);
    let port = d.port;
    // A foreign process floods the mission's frame keys: random bytes, a frame of another
    // mission, and a well-formed frame from an agent that is not in the mission.
    let rt = agent::runtime::async_runtime().unwrap();
    let flood = rt.block_on(async {
        let cfg = agent::runtime::config(
            agent::runtime::Mode::Client,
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
        let body = protocol::Body::ProfileRequest(protocol::ProfileRequest {
            tag: protocol::RoundTag { round: 0, epoch: 0 },
            missing: vec![u64::MAX],
        });
        let frames = [
            vec![0xde, 0xad, 0xbe, 0xef, 1, 2, 3],
            protocol::encode(mission ^ 1, 0, &body),
            protocol::encode(mission, 999, &body),
        ];
        let mut sent = 0u32;
        while t0.elapsed() < Duration::from_secs(8) {
            for (k, f) in frames.iter().enumerate() {
                let key = protocol::keys::agent_frames(mission, [3, 999, 5][k]);
                session.put(key, f.clone()).await.unwrap();
                sent += 1;
            }
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
        sent
    });
    assert!(flood > 100, "the flood sent only {flood} frames");
    let r = d.finish();
    // The garbage reached the agents during the round and was counted and dropped.
    let dropped: u64 = r["decisions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["dropped"].as_u64().unwrap())
        .sum();
    assert!(
        dropped > 0,
        "no garbage frame reached an agent during the round"
    );
}

#[test]
fn a_killed_agent_is_noticed_and_the_survivors_reallocate() {
    let r = deploy(
        "scenarios/small-12.toml",
        "deploy-kill",
        &["--kill-random", "1@0.05"],
    )
    .finish();
    // The SIGKILLed agent was noticed through its lost token, and only it.
    assert_eq!(r["killed"].as_array().unwrap().len(), 1);
    assert_eq!(r["failed"], r["killed"]);
    let dead = r["killed"][0].as_u64().unwrap();
    // The survivors decided again among themselves, and agree.
    assert_eq!(r["live"].as_array().unwrap().len(), 11);
    assert!(r["epoch"].as_u64().unwrap() >= 1);
    assert_eq!(r["agree"], true);
    for d in r["decisions"].as_array().unwrap() {
        assert!(d["members"]
            .as_array()
            .unwrap()
            .iter()
            .all(|m| m.as_u64() != Some(dead)));
    }
}
