//! Start-up of a deployment: the orchestrator's session, the mission served to the agents,
//! the agent processes spawned (`--spawn`) and every expected agent's token awaited; and
//! the guard that kills every spawned process on any exit.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use agent::mission::Scenario;
use protocol::{keys, AgentId};
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::{Sample, SampleKind};

use super::limit::{MissionQueries, Queries};
use super::Args;
use std::sync::Arc;

/// Kills and reaps every spawned agent when dropped (normal exit, error, or panic).
pub struct Fleet(pub Vec<(AgentId, Child)>);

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

pub type Sub = Subscriber<FifoChannelHandler<Sample>>;

/// A router process of this orchestrator's own (real time: it outlives a crashed
/// orchestrator, until the mission's last token went); stopped when dropped (any other
/// exit).
pub struct RouterChild(Child);

impl Drop for RouterChild {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `orchestrator router --listen listen --until-idle idle` (its log in
/// out/logs/router.log), not tied to this process: it ends `idle` seconds after the last
/// token of the mission went. A secure one (`secure`: the credentials' directory and the
/// mission's scenario file) gets `--secure DIR --scenario FILE`: it enforces that
/// mission's policy.
pub fn router(
    listen: &str,
    idle: f64,
    out: &std::path::Path,
    secure: Option<(&std::path::Path, &std::path::Path)>,
) -> Result<RouterChild, String> {
    let bin = std::env::current_exe().map_err(|e| e.to_string())?;
    let log = std::fs::File::create(out.join("logs").join("router.log"))
        .map_err(|e| format!("cannot create the router's log: {e}"))?;
    let mut c = Command::new(&bin);
    c.args(["router", "--listen", listen])
        .args(["--until-idle", &idle.to_string()]);
    if let Some((dir, scenario)) = secure {
        c.arg("--secure").arg(dir).arg("--scenario").arg(scenario);
    }
    let child = c
        .stdin(Stdio::null())
        .stdout(log.try_clone().map_err(|e| e.to_string())?)
        .stderr(log)
        .spawn()
        .map_err(|e| format!("cannot start the router ({}): {e}", bin.display()))?;
    tracing::info!(listen, idle, pid = child.id(), "router started");
    Ok(RouterChild(child))
}

impl RouterChild {
    /// An error if the router has already ended (it could not listen, say).
    pub fn check(&mut self) -> Result<(), String> {
        match self.0.try_wait() {
            Ok(Some(st)) => Err(format!(
                "the router this orchestrator started ended ({st}): see logs/router.log"
            )),
            _ => Ok(()),
        }
    }
}

/// The spawned process gets SIGKILL when this process dies, however it dies (Linux
/// `PR_SET_PDEATHSIG`): no agent of a lockstep mission outlives its orchestrator. (The spawning thread is the
/// main one, whose end is the process's.)
fn die_with_parent(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: between fork and exec the closure calls only async-signal-safe functions
    // (prctl, getppid) and allocates nothing.
    let parent = std::process::id() as libc::pid_t;
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL, 0, 0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The parent may have died before the call: then nobody would send the signal.
            if libc::getppid() != parent {
                return Err(std::io::Error::other("the orchestrator is gone"));
            }
            Ok(())
        });
    }
}

/// Opens the session, serves the mission, spawns the agents (with `--spawn`) and waits for
/// every expected token.
pub async fn start(
    a: &Args,
    s: &Scenario,
    text: &str,
    cfg: zenoh::Config,
    endpoints: &[String],
    fleet: &mut Fleet,
    mut router: Option<&mut RouterChild>,
) -> Result<Started, String> {
    let mission = s.mission_id();
    let endpoint = endpoints.join(", ");
    // A router started just now may not listen yet: retry until the time-out.
    let opening = Instant::now() + Duration::from_secs_f64(a.timeout);
    let session = loop {
        match zenoh::open(cfg.clone()).await {
            Ok(s) => break s,
            Err(e) if Instant::now() < opening && router.is_some() => {
                if let Some(r) = router.as_mut() {
                    r.check()?;
                }
                tracing::debug!("router not reachable yet ({e}); retrying")
            }
            Err(e) => return Err(format!("cannot open the Zenoh session on {endpoint}: {e}")),
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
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
    // The reply names this session: an agent whose router it is knows that the router
    // dies with the orchestrator.
    let zid = session.zid().to_string();
    // Rate-limited: a flood of queries costs a dropped query each, not a reply.
    let queries = Arc::new(Queries::default());
    let counts = queries.clone();
    let mut buckets = MissionQueries::new(s.agents.iter().map(|a| a.id));
    let served_from = Instant::now();
    let serve = tokio::spawn(async move {
        while let Ok(q) = queryable.recv_async().await {
            let asker = q.parameters().get(keys::SCENARIO_ASKER);
            let answer = buckets.take(asker, served_from.elapsed());
            counts.count(answer);
            if answer {
                let _ = q
                    .reply(keys::scenario(), scenario_text.clone().into_bytes())
                    .attachment(zid.clone())
                    .await;
            }
        }
    });
    let expected: Vec<AgentId> = s.agents.iter().map(|a| a.id).collect();
    // An agent waits for the clock this long (plus a replanning interval) before it gives
    // up; on a slow real-time clock a window lasts longer.
    let agent_timeout = match a.clock {
        super::ClockMode::Lockstep => a.timeout,
        super::ClockMode::Realtime => a.timeout + s.horizon.replan_every / a.time_scale,
    };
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
            let mut cmd = Command::new(&bin);
            // A simulation is meaningless without its clock: its agents die with it. In
            // real time they fly on without the ground station, and end at t_f.
            if a.clock == super::ClockMode::Lockstep {
                die_with_parent(&mut cmd);
            }
            cmd.arg("--record").arg(a.out.join("records"));
            if let Some(dir) = &a.secure {
                cmd.arg("--secure").arg(dir);
            }
            for e in endpoints {
                cmd.args(["--connect", e]);
            }
            let child = cmd
                .args(["--id", &id.to_string()])
                .args(["--mission", &format!("{:016x}", s.mission_id())])
                .args(["--token-grace", &a.token_grace.to_string()])
                .args(["--link-grace", &a.link_grace.to_string()])
                .args(["--timeout", &agent_timeout.to_string()])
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
        queries,
    })
}

/// What [`start`] set up.
pub struct Started {
    pub session: zenoh::Session,
    pub _token: zenoh::liveliness::LivelinessToken,
    pub alive: Sub,
    pub telemetry: Sub,
    pub serve: tokio::task::JoinHandle<()>,
    /// The mission queries answered and refused.
    pub queries: Arc<Queries>,
}
