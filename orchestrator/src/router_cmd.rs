//! `orchestrator router`: a standalone Zenoh router, so that the swarm's connectivity does
//! not live inside the one process that can die. Agents and the orchestrator connect to it
//! (`agent --connect`, `orchestrator run --connect`); two routers linked to each other
//! (`--connect` to the other) keep the swarm connected when one is killed, and clients of
//! the dead one move to the other by themselves. Multicast scouting is off like everywhere
//! else: routers find each other only through the endpoints they are given. With
//! `--secure DIR --scenario S` every link is QUIC with mutual TLS (the `router` certificate
//! of `orchestrator keys`) and the router enforces the mission's access-control policy,
//! the same as the orchestrator's embedded router. It runs until SIGINT or SIGTERM (or,
//! with `--until-idle S`, until no mission's token has been there for S seconds after one
//! was).

use std::path::PathBuf;

use agent_net::{self as runtime, Mode};

use crate::run_cmd::Interrupt;

#[derive(clap::Args)]
pub struct Args {
    /// Endpoint to listen on (repeat for several). On a LAN give the host's own address,
    /// e.g. tcp/192.168.1.10:7447.
    #[arg(long, default_value = "tcp/127.0.0.1:7447")]
    pub listen: Vec<String>,
    /// Another router to link to (repeat for several); it is dialled again whenever the
    /// link goes.
    #[arg(long)]
    pub connect: Vec<String>,
    /// A Zenoh configuration file (JSON5) for anything else.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// A secure router with the credentials in DIR (`orchestrator keys`): QUIC with mutual
    /// TLS on every link (tcp/ endpoints become quic/), and the access-control policy of
    /// the mission given with --scenario.
    #[arg(long, value_name = "DIR", requires = "scenario")]
    pub secure: Option<PathBuf>,
    /// The mission whose policy a secure router enforces (its scenario file).
    #[arg(long, value_name = "SCENARIO")]
    pub scenario: Option<PathBuf>,
    /// Stop by itself once no mission's liveliness token (an agent's or an orchestrator's)
    /// has been there for S seconds, after one was, or when none came within 5 minutes
    /// (`run --clock realtime --spawn` starts its router so: it outlives a crashed
    /// orchestrator while the agents fly on, and ends after the last of them).
    #[arg(long, value_name = "S")]
    pub until_idle: Option<f64>,
}

/// How long a router with `--until-idle` waits for a first token.
const NO_MISSION: std::time::Duration = std::time::Duration::from_secs(300);

/// Returns once no liveliness token under the project's root has been there for `idle`,
/// after one was (or none came within [`NO_MISSION`]).
async fn until_idle(session: &zenoh::Session, idle: std::time::Duration) -> Result<(), String> {
    use zenoh::sample::SampleKind;
    let tokens = session
        .liveliness()
        .declare_subscriber(protocol::keys::every_token())
        .history(true)
        .await
        .map_err(|e| e.to_string())?;
    let mut live = std::collections::BTreeSet::new();
    let mut seen = false;
    loop {
        let wait = if !seen {
            // A mission that never comes (its orchestrator died before it began).
            NO_MISSION.max(idle)
        } else if live.is_empty() {
            idle
        } else {
            std::time::Duration::from_secs(86_400)
        };
        match tokio::time::timeout(wait, tokens.recv_async()).await {
            Err(_) => return Ok(()),
            Ok(Err(_)) => return Err("the liveliness subscription closed".into()),
            Ok(Ok(sample)) => {
                let key = sample.key_expr().to_string();
                match sample.kind() {
                    SampleKind::Put => {
                        seen = true;
                        live.insert(key);
                    }
                    SampleKind::Delete => {
                        live.remove(&key);
                    }
                }
            }
        }
    }
}

pub fn run(a: Args) -> Result<(), String> {
    if let Some(s) = a.until_idle {
        if !(s.is_finite() && (0.0..=1e7).contains(&s)) {
            return Err(format!(
                "--until-idle {s}: expected seconds between 0 and 10000000"
            ));
        }
    }
    let rt = runtime::async_runtime()?;
    let interrupt = Interrupt::install(&rt);
    let secure = a.secure.is_some();
    let listen = runtime::endpoints(&a.listen, secure);
    let connect = runtime::endpoints(&a.connect, secure);
    let mut cfg = runtime::config(Mode::Router, &listen, &connect, a.zenoh_config.as_deref())?;
    if let (Some(dir), Some(scenario)) = (&a.secure, &a.scenario) {
        let s = agent::mission::Scenario::load(scenario).map_err(|e| e.to_string())?;
        let ids: Vec<protocol::AgentId> = s.agents.iter().map(|a| a.id).collect();
        cfg = runtime::with_tls(cfg, Mode::Router, dir, runtime::ROUTER_CERT)?;
        let policy = crate::run_cmd::acl_policy(s.mission_id(), &ids);
        cfg = runtime::with_acl(cfg, &policy.to_string())?;
    }
    let a = Args {
        listen,
        connect,
        ..a
    };
    rt.block_on(async {
        let session = zenoh::open(cfg)
            .await
            .map_err(|e| format!("cannot start the router on {}: {e}", a.listen.join(", ")))?;
        tracing::info!(
            zid = %session.zid(),
            listen = ?a.listen,
            connect = ?a.connect,
            "router up"
        );
        println!(
            "router {} listening on {} (stop with Ctrl-C)",
            session.zid(),
            a.listen.join(", ")
        );
        match a.until_idle {
            Some(s) => {
                let idle = std::time::Duration::from_secs_f64(s.clamp(0.0, 1e7));
                tokio::select! {
                    _ = interrupt.wait() => {}
                    r = until_idle(&session, idle) => match r {
                        Ok(()) => tracing::info!("no token left for {s} s: stopping"),
                        Err(e) => return Err(e),
                    },
                }
            }
            None => interrupt.wait().await,
        }
        tracing::info!("router stopping");
        let _ = tokio::time::timeout(std::time::Duration::from_secs(2), session.close()).await;
        Ok(())
    })
}
