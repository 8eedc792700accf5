//! Which liveliness tokens that went count as gone: with a grace a token counts only if it
//! is not back within it; while the process's own link to its router is down no grace runs
//! (the tokens went with the link), and when the link is back every grace starts afresh; a
//! link down beyond its grace is the end. [`super::AgentLife`] keeps one for the agent
//! (the graces of its [`super::Settings`]), the orchestrator's deployment one for the clock.

use std::collections::BTreeMap;

use protocol::AgentId;

use crate::node::{secs_us, Micros};

/// How long tokens and the link may be away, µs (`None`: a token that goes is gone at once).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Graces {
    /// Agents' tokens (links that blink: a router restarting, a client moving to another
    /// router).
    pub agents: Option<u64>,
    /// The orchestrator's token (`None` where the process's router is the orchestrator
    /// itself: nothing else can take its token away).
    pub orchestrator: Option<u64>,
    /// How long the process's link to its router may be down before it gives up.
    pub link: u64,
}

impl Graces {
    /// From seconds, as the command lines give them (`--token-grace`, `--link-grace`).
    pub fn from_secs(agents: Option<f64>, orchestrator: Option<f64>, link: f64) -> Graces {
        Graces {
            agents: agents.map(secs_us),
            orchestrator: orchestrator.map(secs_us),
            link: secs_us(link),
        }
    }
}

/// Tokens gone and not yet counted, and the link's state.
#[derive(Debug, Default)]
pub struct Tokens {
    /// Agents' tokens gone since.
    missing: BTreeMap<AgentId, Micros>,
    /// The orchestrator's token gone since.
    orchestrator: Option<Micros>,
    /// The link to the router down since.
    link_down: Option<Micros>,
}

/// What the graces gave when they ran out.
#[derive(Debug, Default, PartialEq)]
pub struct Due {
    /// The process cannot go on: why.
    pub stranded: Option<String>,
    /// The orchestrator's token stayed away beyond its grace (it is counted gone once).
    pub orchestrator_gone: bool,
    /// Agents now counted as failed.
    pub lost: Vec<AgentId>,
}

impl Tokens {
    /// Agent `id`'s token went: whether it counts as gone at once (no grace).
    pub fn agent_gone(&mut self, g: &Graces, now: Micros, id: AgentId) -> bool {
        if g.agents.is_none() {
            return true;
        }
        self.missing.entry(id).or_insert(now);
        false
    }

    /// Agent `id`'s token is there at `now`: how long it was missing (µs, counted from when
    /// the link came back if it was down meanwhile), if it was.
    pub fn agent_back(&mut self, now: Micros, id: AgentId) -> Option<u64> {
        let since = self.missing.remove(&id)?;
        Some(now.as_us().saturating_sub(since.as_us()))
    }

    /// The orchestrator's token went: whether it counts as gone at once (no grace).
    pub fn orchestrator_gone(&mut self, g: &Graces, now: Micros) -> bool {
        if g.orchestrator.is_none() {
            return true;
        }
        self.orchestrator.get_or_insert(now);
        false
    }

    /// The orchestrator's token is there: whether it was missing.
    pub fn orchestrator_back(&mut self) -> bool {
        self.orchestrator.take().is_some()
    }

    /// The link to the router is down or up at `now`: whether it just came back.
    pub fn link(&mut self, now: Micros, up: bool) -> bool {
        match (up, self.link_down) {
            (false, None) => {
                tracing::warn!("the link to the router is down");
                self.link_down = Some(now);
                false
            }
            (true, Some(_)) => {
                tracing::info!("the link to the router is back");
                self.link_down = None;
                // Tokens that went with the link get their grace from now.
                for since in self.missing.values_mut().chain(&mut self.orchestrator) {
                    *since = now;
                }
                true
            }
            _ => false,
        }
    }

    /// When the next grace runs out.
    pub fn next(&self, g: &Graces) -> Option<Micros> {
        if let Some(since) = self.link_down {
            return Some(since + g.link);
        }
        let agents = g.agents.unwrap_or(0);
        let agents = self.missing.values().min().map(|&since| since + agents);
        let orchestrator = g.orchestrator.unwrap_or(0);
        let orchestrator = self.orchestrator.map(|since| since + orchestrator);
        agents.into_iter().chain(orchestrator).min()
    }

    /// The graces run out by `now`: the tokens they covered count as gone.
    pub fn due(&mut self, g: &Graces, now: Micros) -> Due {
        let mut due = Due::default();
        if let Some(since) = self.link_down {
            if since + g.link <= now {
                let secs = g.link as f64 * 1e-6;
                due.stranded = Some(format!("no link to the router for {secs} s"));
            }
            return due;
        }
        let grace = g.orchestrator.unwrap_or(0);
        if self.orchestrator.is_some_and(|since| since + grace <= now) {
            self.orchestrator = None;
            due.orchestrator_gone = true;
        }
        let grace = g.agents.unwrap_or(0);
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
