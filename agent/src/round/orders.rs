//! Round orders of the clock: what one says ([`Order`]) and which orders fit the mission
//! ([`valid_round`], [`valid_out`]).

use std::collections::BTreeSet;
use std::sync::Arc;

use protocol::control::{OutPlan, Rejoin};
use protocol::{AgentId, RoundTag};

use crate::mission::Scenario;
use crate::planner::grid::Grid;

/// A round the clock announced.
#[derive(Debug, Clone, PartialEq)]
pub struct Order {
    pub tag: RoundTag,
    /// The window's start (mission time, s).
    pub t: f64,
    pub members: Vec<AgentId>,
    /// Real-time clock: the round's deadline, wall seconds after the order came (its
    /// window's start; see [`protocol::control::Control::Round`]).
    pub deadline_in_s: Option<f64>,
    /// Agents out of the round that may still be flying, with their plans.
    pub out: Arc<[OutPlan]>,
    /// Agents taken back in this round, with the round whose plan each has flown since.
    pub rejoined: Vec<Rejoin>,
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

/// Whether a round order's agents out and agents taken back fit it: agents of the scenario,
/// each named once, the out ones not members and the rejoined ones members; every out plan
/// has one state per time of the round's planning horizon, finite, at most V_max fast, at
/// rest at its end; a rejoined agent's round is earlier than this one.
pub fn valid_out(
    s: &Scenario,
    round: u32,
    t: f64,
    members: &[AgentId],
    out: &[OutPlan],
    rejoined: &[Rejoin],
) -> Result<(), String> {
    let known: BTreeSet<AgentId> = s.agents.iter().map(|a| a.id).collect();
    let states = Grid::for_scenario(s, t).inner + 1;
    let v_max = s.dynamics.v_max * (1.0 + 1e-6) + 1e-9;
    let mut seen = BTreeSet::new();
    for o in out {
        let a = o.agent;
        if !known.contains(&a) || members.contains(&a) || !seen.insert(a) {
            return Err(format!("out agent {a} is unknown, a member or named twice"));
        }
        if o.p.len() != states || o.v.len() != states {
            return Err(format!(
                "out agent {a}'s plan has {} states, not {states}",
                o.p.len()
            ));
        }
        let finite = o.p.iter().chain(&o.v).flatten().all(|x| x.is_finite());
        let speeds = o.v.iter().all(|v| v[0].hypot(v[1]) <= v_max);
        let end = o.v[states - 1];
        if !finite || !speeds || end[0].hypot(end[1]) > 1e-6 {
            return Err(format!(
                "out agent {a}'s plan is not finite, too fast or not at rest at its end"
            ));
        }
    }
    let mut seen = BTreeSet::new();
    for r in rejoined {
        if !members.contains(&r.agent) || !seen.insert(r.agent) || r.since >= Some(round) {
            return Err(format!(
                "rejoined agent {} is not a member, named twice, or its round {:?} is not before {round}",
                r.agent, r.since
            ));
        }
    }
    Ok(())
}
