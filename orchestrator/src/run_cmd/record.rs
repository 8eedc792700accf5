//! run.json: the deployment's own numbers, typed like results.json, and the comparison of a
//! deployment with the in-process simulator (`--compare`).

use agent::mission_loop::Results;
use protocol::control::Refused;
use protocol::AgentId;
use serde::Serialize;

/// Schema tag of [`RunRecord`].
pub const RUN_SCHEMA: &str = "swarm-decide/run/v2";

/// Everything run.json holds.
#[derive(Debug, Clone, Serialize)]
pub struct RunRecord {
    pub schema: &'static str,
    pub scenario: String,
    pub mission_id: String,
    /// The router's endpoint the agents connected to.
    pub endpoint: String,
    pub clock: Clock,
    /// Rounds whose last report came after their window began (real-time clock).
    pub deadlines_missed: usize,
    /// Agent-rounds whose planning the deadline cut short (real-time clock: events `cut`).
    pub cuts: usize,
    /// Tokens that went and came back within the grace (links that blinked).
    pub links_lost: usize,
    /// Agents lost without a scheduled failure (events `lost`), and agents taken back after
    /// such a loss (events `rejoined`).
    pub lost: usize,
    pub rejoined: usize,
    pub agents: usize,
    /// Whether the orchestrator launched the agent processes itself.
    pub spawned: bool,
    /// Wall time from the start to every agent's token, s.
    pub startup_s: f64,
    pub mission_wall_s: f64,
    /// Agents killed by the orchestrator (scheduled failures and `--kill-random`).
    pub killed: Vec<Killed>,
    /// Means over the rounds of [`RoundNet`]'s per-agent numbers.
    pub per_agent_per_round: PerAgent,
    pub rounds: Vec<RoundNet>,
    /// What the agents refused from the network, summed over them (as of each one's latest
    /// report).
    pub refused: Refused,
    /// The agents' queries for the mission that the orchestrator answered, and those it
    /// did not (beyond its rate limit).
    pub mission_queries: super::limit::QueryCounts,
    /// `--compare`: the deployment against the in-process simulator.
    pub in_process: Option<Comparison>,
    /// Why the mission ended early (then partial.json holds what it had flown); null when
    /// it reached t_f.
    pub error: Option<String>,
}

/// How mission time advanced.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Clock {
    Lockstep,
    Realtime { time_scale: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Killed {
    pub t: f64,
    pub agent: AgentId,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PerAgent {
    pub frames: f64,
    pub bytes: f64,
    pub compute_ms: f64,
    pub compute_share: f64,
    pub dropped: f64,
}

impl PerAgent {
    /// The means of `rounds`.
    pub fn mean(rounds: &[RoundNet]) -> PerAgent {
        let n = rounds.len().max(1) as f64;
        let mean = |f: fn(&RoundNet) -> f64| rounds.iter().map(f).sum::<f64>() / n;
        PerAgent {
            frames: mean(|r| r.frames_per_agent),
            bytes: mean(|r| r.bytes_per_agent),
            compute_ms: mean(|r| r.compute_ms_per_agent),
            compute_share: mean(|r| r.compute_share),
            dropped: mean(|r| r.dropped_per_agent),
        }
    }
}

/// The sum of every agent's counts.
pub fn total_refused<'a>(each: impl Iterator<Item = &'a Refused>) -> Refused {
    each.fold(Refused::default(), |a, r| a.plus(r))
}

/// Measured per round of the deployment.
#[derive(Debug, Clone, Serialize)]
pub struct RoundNet {
    pub index: u32,
    pub epoch: u32,
    pub t: f64,
    pub agents: usize,
    /// Wall time from the round's announcement to the last report, s.
    pub wall_s: f64,
    pub frames_per_agent: f64,
    pub bytes_per_agent: f64,
    /// Mean CPU time of an agent in the round (all stages), ms.
    pub compute_ms_per_agent: f64,
    /// compute_ms_per_agent over the round's wall time: the rest of the round an agent
    /// waited (on the network and on the other processes sharing the CPU).
    pub compute_share: f64,
    pub dropped_per_agent: f64,
}

/// A deployment against the in-process run of the same mission.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// Same rounds, members, partitions, positions and trajectories.
    pub same: bool,
    pub first_difference: Option<String>,
    pub max_position_difference_m: f64,
    /// J_A of the deployment and of the in-process run.
    pub j_a: [f64; 2],
}

/// Partitions, positions and trajectories of a deployment (`net`) against the in-process
/// run (`local`).
pub fn compare(net: &Results, local: &Results) -> Comparison {
    let mut diff: Option<String> = None;
    let mut note = |what: String| {
        if diff.is_none() {
            diff = Some(what);
        }
    };
    if net.rounds.len() != local.rounds.len() {
        note(format!(
            "{} rounds vs {}",
            net.rounds.len(),
            local.rounds.len()
        ));
    }
    for (a, b) in net.rounds.iter().zip(&local.rounds) {
        if a.members != b.members {
            note(format!("round {}: members differ", a.index));
        }
        if a.assignment != b.assignment {
            note(format!("round {}: partition or positions differ", a.index));
        }
    }
    let mut max_dp: f64 = 0.0;
    for (a, b) in net.agents.iter().zip(&local.agents) {
        if a.samples.len() != b.samples.len() {
            note(format!(
                "agent {}: {} samples vs {}",
                a.id,
                a.samples.len(),
                b.samples.len()
            ));
        }
        for (x, y) in a.samples.iter().zip(&b.samples) {
            max_dp = max_dp.max(agent::geometry::dist(x.p, y.p));
        }
    }
    if max_dp > 0.0 {
        note(format!("trajectories differ by up to {max_dp} m"));
    }
    Comparison {
        same: diff.is_none(),
        first_difference: diff,
        max_position_difference_m: max_dp,
        j_a: [net.outcome.j_a, local.outcome.j_a],
    }
}
