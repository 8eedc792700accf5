//! `orchestrator router`: a standalone Zenoh router, so that the swarm's connectivity does
//! not live inside the one process that can die. Agents and the orchestrator connect to it
//! (`agent --connect`, `orchestrator run --connect`); two routers linked to each other
//! (`--connect` to the other) keep the swarm connected when one is killed, and clients of
//! the dead one move to the other by themselves. Multicast scouting is off like everywhere
//! else: routers find each other only through the endpoints they are given. It runs until
//! SIGINT or SIGTERM.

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
}

pub fn run(a: Args) -> Result<(), String> {
    let rt = runtime::async_runtime()?;
    let interrupt = Interrupt::install(&rt);
    let cfg = runtime::config(
        Mode::Router,
        &a.listen,
        &a.connect,
        a.zenoh_config.as_deref(),
    )?;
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
        interrupt.wait().await;
        tracing::info!("router stopping");
        let _ = session.close().await;
        Ok(())
    })
}
