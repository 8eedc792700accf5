//! The immutable tables of a round (the instance and MinGreedy's orders), and a cache that
//! lets the agents of one process share equal ones.

use std::sync::Arc;

use protocol::AgentId;

use super::game;
use crate::mission::Instance;

/// The immutable tables of a round, derived from the profiles.
#[derive(Debug)]
pub struct Tables {
    pub inst: Instance,
    pub orders: game::Orders,
}

impl Tables {
    pub fn new(inst: Instance) -> Tables {
        let orders = game::Orders::new(&inst);
        Tables { inst, orders }
    }
}

/// A process-wide store of [`Tables`] and member lists, for drivers that run many agents
/// in one process.
#[derive(Debug, Clone, Default)]
pub struct TableCache(Arc<std::sync::Mutex<Interned>>);

#[derive(Debug, Default)]
struct Interned {
    tables: Vec<Arc<Tables>>,
    members: Vec<Arc<[AgentId]>>,
}

impl TableCache {
    /// The stored tables equal to `inst`'s, or new ones (then stored).
    pub fn intern(&self, inst: Instance) -> Arc<Tables> {
        let mut v = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(t) = v.tables.iter().find(|t| t.inst == inst) {
            return t.clone();
        }
        let t = Arc::new(Tables::new(inst));
        v.tables.push(t.clone());
        t
    }

    /// The stored member list equal to `m`, or `m` (then stored). Every delivery looks the
    /// sender up in it: one list in cache instead of one per agent.
    pub fn intern_members(&self, m: Arc<[AgentId]>) -> Arc<[AgentId]> {
        let mut v = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(x) = v.members.iter().find(|x| x[..] == m[..]) {
            return x.clone();
        }
        v.members.push(m.clone());
        m
    }
}

pub(super) fn cache_or(cache: &Option<TableCache>, t: Arc<Tables>) -> Arc<Tables> {
    match cache {
        Some(c) => match Arc::try_unwrap(t) {
            Ok(t) => c.intern(t.inst),
            Err(t) => t,
        },
        None => t,
    }
}
