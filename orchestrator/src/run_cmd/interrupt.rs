//! A deliberate stop of the orchestrator (SIGINT, i.e. Ctrl-C, or SIGTERM) at any point of a
//! deployment: the mission stops, every agent is told to stop, and the spawned processes
//! that do not exit at once are killed.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use tokio::sync::Notify;

/// Set once SIGINT or SIGTERM arrives; every wait of the deployment also waits on it.
#[derive(Clone, Default)]
pub struct Interrupt(Arc<(AtomicBool, Notify)>);

/// The error every interrupted wait returns.
pub const INTERRUPTED: &str =
    "interrupted (SIGINT or SIGTERM): the mission was stopped and every agent with it";

impl Interrupt {
    /// Listens for SIGINT and SIGTERM on `rt` from now on.
    pub fn install(rt: &tokio::runtime::Runtime) -> Interrupt {
        let i = Interrupt::default();
        let set = i.clone();
        rt.spawn(async move {
            let term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate());
            let term = async {
                match term {
                    Ok(mut t) => {
                        t.recv().await;
                    }
                    Err(_) => std::future::pending::<()>().await,
                }
            };
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term => {}
            }
            tracing::warn!("stopping: interrupted");
            set.0 .0.store(true, Ordering::SeqCst);
            set.0 .1.notify_waiters();
        });
        i
    }

    pub fn is_set(&self) -> bool {
        self.0 .0.load(Ordering::SeqCst)
    }

    /// Resolves once the orchestrator is interrupted.
    pub async fn wait(&self) {
        loop {
            let woken = self.0 .1.notified();
            tokio::pin!(woken);
            woken.as_mut().enable();
            if self.is_set() {
                return;
            }
            woken.await;
        }
    }
}
