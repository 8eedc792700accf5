//! Which liveliness tokens that went count as gone, for [`super::AgentLife`]: with a grace
//! ([`Settings::token_grace_us`], [`Settings::orchestrator_grace_us`]) a token counts only
//! if it is not back within it; while the process's own link to its router is down no grace
//! runs (the tokens went with the link), and when the link is back every grace starts
//! afresh; a link down beyond [`Settings::link_grace_us`] strands the agent.

use std::collections::BTreeMap;

use protocol::AgentId;

use super::Settings;
use crate::node::Micros;

/// Tokens gone and not yet counted, and the link's state.
#[derive(Debug, Default)]
pub(super) struct Tokens {
    /// Agents' tokens gone since.
    missing: BTreeMap<AgentId, Micros>,
    /// The orchestrator's token gone since.
    orchestrator: Option<Micros>,
    /// The link to the router down since.
    link_down: Option<Micros>,
}

/// What the graces gave when they ran out.
#[derive(Debug, Default, PartialEq)]
pub(super) struct Due {
    /// The agent cannot go on: why.
    pub stranded: Option<String>,
    /// Agents now counted as failed.
    pub lost: Vec<AgentId>,
}

impl Tokens {
    /// Agent `id`'s token went: whether it counts as gone at once (no grace).
    pub fn agent_gone(&mut self, s: &Settings, now: Micros, id: AgentId) -> bool {
        if s.token_grace_us.is_none() {
            return true;
        }
        self.missing.entry(id).or_insert(now);
        false
    }

    /// Agent `id`'s token is there: whether it was missing.
    pub fn agent_back(&mut self, id: AgentId) -> bool {
        self.missing.remove(&id).is_some()
    }

    /// The orchestrator's token went: whether it counts as gone at once (no grace).
    pub fn orchestrator_gone(&mut self, s: &Settings, now: Micros) -> bool {
        if s.orchestrator_grace_us.is_none() {
            return true;
        }
        self.orchestrator.get_or_insert(now);
        false
    }

    /// The orchestrator's token is there: whether it was missing.
    pub fn orchestrator_back(&mut self) -> bool {
        self.orchestrator.take().is_some()
    }

    /// The link to the router went down or came back.
    pub fn link(&mut self, now: Micros, up: bool) {
        match (up, self.link_down) {
            (false, None) => {
                tracing::warn!("the link to the router is down");
                self.link_down = Some(now);
            }
            (true, Some(_)) => {
                tracing::info!("the link to the router is back");
                self.link_down = None;
                // Tokens that went with the link get their grace from now.
                for since in self.missing.values_mut().chain(&mut self.orchestrator) {
                    *since = now;
                }
            }
            _ => {}
        }
    }

    /// When the next grace runs out.
    pub fn next(&self, s: &Settings) -> Option<Micros> {
        if let Some(since) = self.link_down {
            return Some(since + s.link_grace_us);
        }
        let agents = s.token_grace_us.unwrap_or(0);
        let agents = self.missing.values().min().map(|&since| since + agents);
        let orchestrator = s.orchestrator_grace_us.unwrap_or(0);
        let orchestrator = self.orchestrator.map(|since| since + orchestrator);
        agents.into_iter().chain(orchestrator).min()
    }

    /// The graces run out by `now`: the tokens they covered count as gone.
    pub fn due(&mut self, s: &Settings, now: Micros) -> Due {
        let mut due = Due::default();
        if let Some(since) = self.link_down {
            if since + s.link_grace_us <= now {
                let secs = s.link_grace_us as f64 * 1e-6;
                due.stranded = Some(format!("no link to the router for {secs} s"));
            }
            return due;
        }
        let grace = s.orchestrator_grace_us.unwrap_or(0);
        if self.orchestrator.is_some_and(|since| since + grace <= now) {
            due.stranded = Some(super::life::ORCHESTRATOR_GONE.into());
            return due;
        }
        let grace = s.token_grace_us.unwrap_or(0);
        self.missing.retain(|&id, &mut since| {
            let gone = since + grace <= now;
            if gone {
                due.lost.push(id);
            }
            !gone
        });
        due
    }
}
