//! `orchestrator run SCENARIO --spawn`: the real deployment, one agent per OS process over
//! Zenoh. The orchestrator embeds the router (a session in router mode, loopback by
//! default), answers the agents' request for the mission, waits for every expected agent's
//! liveliness token (naming the missing ones on timeout), starts the round, collects every
//! agent's decision, and writes `DIR/run.json`. With `--spawn` it launches the agent
//! processes itself (one log file each in `DIR/logs/`) and kills every one of them on exit,
//! Ctrl-C and error.
//!
//! What runs over the network today: the decision round at t = 0 (coalition formation and
//! position allocation). The mission's moving horizon, path planning, failures by kill and
//! the lockstep clock do not run across processes yet (issue 4).

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use agent::mission::Scenario;
use agent::runtime::{self, Mode};
use protocol::control::{Control, Telemetry};
use protocol::{keys, AgentId};
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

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
    /// Seconds to wait for every agent's token, and then for every decision.
    #[arg(long, default_value_t = 60.0)]
    pub timeout: f64,
    /// Kill K random agents T seconds after the start (SIGKILL with --spawn, else a
    /// failure command they obey by exiting), e.g. 1@0.05.
    #[arg(long, value_parser = parse_kill)]
    pub kill_random: Option<(usize, f64)>,
    /// Output directory: run.json and logs/.
    #[arg(long, default_value = "out/run")]
    pub out: PathBuf,
}

fn parse_kill(v: &str) -> Result<(usize, f64), String> {
    let (k, t) = v
        .split_once('@')
        .ok_or_else(|| format!("`{v}`: expected K@T, e.g. 1@0.05"))?;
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

pub fn run(a: Args) -> Result<(), String> {
    let rt = runtime::async_runtime()?;
    rt.block_on(async move {
        tokio::select! {
            r = deploy(a) => r,
            _ = tokio::signal::ctrl_c() => Err("interrupted (Ctrl-C): every agent process was stopped".into()),
        }
    })
}

async fn deploy(a: Args) -> Result<(), String> {
    let s = Scenario::load(&a.scenario).map_err(|e| e.to_string())?;
    let text = std::fs::read_to_string(&a.scenario)
        .map_err(|e| format!("cannot read {}: {e}", a.scenario.display()))?;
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
    let session = zenoh::open(cfg)
        .await
        .map_err(|e| format!("cannot open the Zenoh session on {}: {e}", a.listen))?;
    let endpoint = a.connect.clone().unwrap_or_else(|| a.listen.clone());
    tracing::info!(%endpoint, mission = %format!("{mission:016x}"), "orchestrator up");

    // Subscribers and the token first: agents can only join once the mission is served,
    // so none of their tokens is declared before the subscriber that must see it.
    let _token = session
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

    // The mission, for every agent that asks.
    let queryable = session
        .declare_queryable(keys::scenario())
        .await
        .map_err(|e| e.to_string())?;
    let scenario_text = text.clone();
    let serve = tokio::spawn(async move {
        while let Ok(q) = queryable.recv_async().await {
            let _ = q
                .reply(keys::scenario(), scenario_text.clone().into_bytes())
                .await;
        }
    });
    let expected: Vec<AgentId> = s.agents.iter().map(|a| a.id).collect();
    let started = Instant::now();
    let mut fleet = Fleet(Vec::new());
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
                .args(["--id", &id.to_string(), "--connect", &endpoint])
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

    // Wait for every expected token.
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
    let startup_s = started.elapsed().as_secs_f64();
    tracing::info!(startup_s, "every agent is live; starting");
    session
        .put(keys::control(mission), Control::Start { mission }.to_json())
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(|e| e.to_string())?;

    // Collect every decision of the live agents on the live set (a failure restarts the
    // round with the survivors: decisions of older epochs are superseded).
    let t_round = Instant::now();
    let deadline = Instant::now() + Duration::from_secs_f64(a.timeout);
    let mut decided: std::collections::BTreeMap<AgentId, protocol::control::Decided> =
        std::collections::BTreeMap::new();
    let mut failed = std::collections::BTreeSet::new();
    let mut kill_at = a
        .kill_random
        .map(|(k, t)| (k, tokio::time::Instant::now() + Duration::from_secs_f64(t)));
    let mut killed: Vec<AgentId> = Vec::new();
    loop {
        let live: Vec<AgentId> = expected
            .iter()
            .copied()
            .filter(|i| !failed.contains(i))
            .collect();
        let complete = live
            .iter()
            .all(|i| decided.get(i).is_some_and(|d| d.members == live));
        if complete && kill_at.is_none() {
            break;
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            let missing: Vec<String> = live
                .iter()
                .filter(|i| decided.get(*i).is_none_or(|d| d.members != live))
                .map(|i| i.to_string())
                .collect();
            return Err(format!(
                "no decision on the {} live agents within {} s from agents {}",
                live.len(),
                a.timeout,
                missing.join(", ")
            ));
        }
        let kill_sleep = async {
            match kill_at {
                Some((_, at)) => tokio::time::sleep_until(at).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            r = tokio::time::timeout(left, telemetry.recv_async()) => {
                if let Ok(Ok(sample)) = r {
                    match Telemetry::from_json(&sample.payload().to_bytes()) {
                        Ok(Telemetry::Decided(d)) if d.mission == mission => {
                            let newer = decided.get(&d.agent).is_none_or(|o| d.epoch >= o.epoch);
                            if newer {
                                decided.insert(d.agent, d);
                            }
                        }
                        Ok(_) => {}
                        Err(e) => tracing::warn!("ignored telemetry: {e}"),
                    }
                }
            }
            r = alive.recv_async() => {
                if let Ok(sample) = r {
                    if sample.kind() == SampleKind::Delete {
                        if let Some(id) = keys::agent_of_frames_key(sample.key_expr().as_str()) {
                            if expected.contains(&id) && failed.insert(id) {
                                tracing::warn!(agent = id, "an agent's token is gone: it failed");
                            }
                        }
                    }
                }
            }
            _ = kill_sleep => {
                let (k, _) = kill_at.take().expect("armed");
                let mut pool: Vec<usize> = (0..fleet.0.len()).collect();
                let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(s.seed ^ 0x6b11);
                rand::seq::SliceRandom::shuffle(pool.as_mut_slice(), &mut rng);
                for &q in pool.iter().take(k) {
                    let (id, child) = &mut fleet.0[q];
                    let _ = child.kill();
                    killed.push(*id);
                }
                if fleet.0.is_empty() && k > 0 {
                    // Agents started by hand: ask k of them to exit at once.
                    let mut ids = expected.clone();
                    rand::seq::SliceRandom::shuffle(ids.as_mut_slice(), &mut rng);
                    ids.truncate(k);
                    killed.extend(ids.iter().copied());
                    let _ = session
                        .put(keys::control(mission), Control::Fail { mission, agents: ids }.to_json())
                        .congestion_control(CongestionControl::Block)
                        .await;
                }
                tracing::warn!(?killed, "failures injected");
            }
        }
    }
    let round_s = t_round.elapsed().as_secs_f64();
    let live: Vec<AgentId> = expected
        .iter()
        .copied()
        .filter(|i| !failed.contains(i))
        .collect();
    let decided: std::collections::BTreeMap<AgentId, protocol::control::Decided> = decided
        .into_iter()
        .filter(|(i, _)| live.contains(i))
        .collect();
    let first = decided.values().next().ok_or("no live agent decided")?;
    let agree = decided.values().all(|d| d.partition == first.partition);
    // The same round in the in-process simulator on the same live set, for comparison.
    let members: Vec<usize> = live
        .iter()
        .map(|i| s.agents.iter().position(|x| x.id == *i).expect("agent"))
        .collect();
    let starts = agent::mission::costs::start_states(&s);
    let states: Vec<agent::mission::costs::AgentState> =
        members.iter().map(|&k| starts[k]).collect();
    let local = agent::allocate::run_round(
        &s,
        &members,
        &states,
        protocol::RoundTag {
            round: 0,
            epoch: first.epoch,
        },
        None,
        &agent::allocate::Options::for_scenario(&s),
    )
    .map_err(|e| e.to_string())?;
    let local_partition: Vec<Option<usize>> = local
        .decision
        .partition
        .iter()
        .map(|&x| agent::partition::slot_task(x))
        .collect();
    let inst = &local.instance;
    let net_partition: Vec<u16> = first
        .partition
        .iter()
        .map(|t| t.map_or(agent::partition::VOID, agent::partition::task_slot))
        .collect();
    let net_rsi = inst.rsi(&net_partition);
    let report = serde_json::json!({
        "schema": "swarm-decide/run/v1",
        "scenario": s.name,
        "mission_id": format!("{mission:016x}"),
        "endpoint": endpoint,
        "agents": expected.len(),
        "startup_s": startup_s,
        "round_s": round_s,
        "agree": agree,
        "failed": failed.iter().collect::<Vec<_>>(),
        "killed": killed,
        "live": live,
        "epoch": first.epoch,
        "partition": first.partition,
        "rsi": net_rsi,
        "min_rsi": net_rsi.iter().copied().fold(f64::INFINITY, f64::min),
        "in_process": {
            "partition": local_partition,
            "rsi": local.rsi,
            "min_rsi": local.min_rsi,
            "same_partition": local_partition == first.partition,
        },
        "per_agent": {
            "frames_mean": decided.values().map(|d| d.sent as f64).sum::<f64>() / decided.len() as f64,
            "bytes_mean": decided.values().map(|d| d.bytes as f64).sum::<f64>() / decided.len() as f64,
            "compute_ms_mean": decided.values().map(|d| d.compute_ms).sum::<f64>() / decided.len() as f64,
            // Share of the round an agent spent computing; the rest it waited on the network
            // (and on the other processes sharing the CPU).
            "compute_share": decided.values().map(|d| d.compute_ms).sum::<f64>() / decided.len() as f64 / (round_s * 1e3),
        },
        "decisions": decided.values().collect::<Vec<_>>(),
    });
    session
        .put(
            keys::results(mission),
            serde_json::to_vec(&report).unwrap_or_default(),
        )
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(|e| e.to_string())?;
    crate::sim_cmd::write_json(&a.out.join("run.json"), &report)?;
    // Stop the agents, give them a moment to exit, then the fleet guard kills the rest.
    let _ = session
        .put(keys::control(mission), Control::Stop { mission }.to_json())
        .congestion_control(CongestionControl::Block)
        .await;
    let wait_until = Instant::now() + Duration::from_secs(5);
    for (_, c) in &mut fleet.0 {
        while Instant::now() < wait_until {
            if let Ok(Some(_)) = c.try_wait() {
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    drop(fleet);
    serve.abort();
    let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
    println!(
        "{}: {} of {} agent processes live ({} failed), decided in {:.2} s (start-up {:.2} s); agree: {}; min RSI {:.4} (in process: {:.4}, same partition: {}). Wrote {}",
        s.name,
        live.len(),
        expected.len(),
        failed.len(),
        round_s,
        startup_s,
        agree,
        report["min_rsi"].as_f64().unwrap_or(f64::NAN),
        local.min_rsi,
        local_partition == first.partition,
        a.out.join("run.json").display()
    );
    if !agree {
        return Err("the agents did not agree on the partition".into());
    }
    Ok(())
}
