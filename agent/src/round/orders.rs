//! Round orders of the clock: what one says ([`Order`]), the restart rule every party
//! applies alike ([`Order::without`]), and which orders fit the mission ([`valid_round`]).

use std::collections::BTreeSet;

use protocol::{AgentId, RoundTag};

use crate::mission::Scenario;

/// A round the clock announced.
#[derive(Debug, Clone, PartialEq)]
pub struct Order {
    pub tag: RoundTag,
    /// The window's start (mission time, s).
    pub t: f64,
    pub members: Vec<AgentId>,
    /// Agents whose plan of the previous round came late (real-time clock).
    pub late: Vec<AgentId>,
}

impl Order {
    /// The same round without the members in `gone`: one epoch later per member removed.
    pub fn without(mut self, gone: &BTreeSet<AgentId>) -> Order {
        let before = self.members.len();
        self.members.retain(|i| !gone.contains(i));
        self.tag.epoch += (before - self.members.len()) as u32;
        self
    }
}

/// Whether a round order fits the mission: its window starts on the replanning grid
/// before t_f, its round and epoch are within what the mission can reach (an epoch grows by
/// one per restart, and every restart removes a member or follows a scheduled failure),
/// and its members are distinct agents of the scenario.
pub fn valid_round(
    s: &Scenario,
    round: u32,
    epoch: u32,
    t: f64,
    members: &[AgentId],
) -> Result<(), String> {
    let h = &s.horizon;
    let rounds = (h.t_f / h.replan_every).ceil();
    if f64::from(round) >= rounds.max(1.0) {
        return Err(format!("round {round} of a mission of {rounds} rounds"));
    }
    let start = f64::from(round) * h.replan_every;
    if !t.is_finite() || (t - start).abs() > 1e-6 * h.t_f.max(1.0) {
        return Err(format!("round {round} starts at t = {start} s, not {t} s"));
    }
    if epoch as usize > s.agents.len() + s.failures.len() {
        return Err(format!(
            "epoch {epoch} beyond what {} agents can reach",
            s.agents.len()
        ));
    }
    if members.is_empty() || members.len() > s.agents.len() {
        return Err(format!("{} members", members.len()));
    }
    let known: BTreeSet<AgentId> = s.agents.iter().map(|a| a.id).collect();
    let mut seen = BTreeSet::new();
    for &m in members {
        if !known.contains(&m) || !seen.insert(m) {
            return Err(format!("member {m} is unknown or named twice"));
        }
    }
    Ok(())
}
