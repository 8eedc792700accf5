//! JSON messages between the orchestrator and the agents, and the agents' telemetry: the
//! documented, human-readable side of the wire (any Zenoh client can read them; the
//! protocol frames between agents are postcard, see the crate root).

use serde::{Deserialize, Serialize};

use crate::{AgentId, MissionId};

/// What the orchestrator tells every agent on [`crate::keys::control`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case")]
pub enum Control {
    /// Decide round `round` (epoch `epoch`) for the window that starts at mission time `t`
    /// (s), among `members` (the live agents, as the mission clock knows them). In lockstep
    /// the clock sends round r + 1 once every member reported round r and the window's
    /// failures were injected; a higher epoch of the same round restarts it with fewer
    /// members (an agent was lost while the round ran): one epoch per lost agent, the rule
    /// every agent also applies by itself when it sees a member's token go mid-round.
    Round {
        mission: MissionId,
        round: u32,
        epoch: u32,
        t: f64,
        members: Vec<AgentId>,
        /// Real-time clock: wall seconds from this order's publication to its window's
        /// start, the round's deadline. An agent whose plan has not settled by then flies
        /// its latest iterate ([`PlanningSummary::cut`]). Absent: no deadline (lockstep, and
        /// round 0, decided before the clock starts).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        deadline_in_s: Option<f64>,
        /// Real-time clock: mission seconds per wall second. With it an agent can run the
        /// mission's schedule on its own clock once the ground station is gone.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        time_scale: Option<f64>,
        /// Agents the clock lost without a scheduled failure that may still be flying: each
        /// with the plan it flies (the safe part of its last plan, then hovering), on this
        /// round's grid. Members plan around them as around neighbours that do not move.
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        out: Vec<OutPlan>,
        /// Agents taken back in this round after they were out, each with the round whose
        /// plan it has flown since (the clock's word: the agent may have decided a later one
        /// that nobody took up).
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        rejoined: Vec<Rejoin>,
    },
    /// The listed agents must exit at once (a failure injected without `--spawn`).
    Fail {
        mission: MissionId,
        agents: Vec<AgentId>,
    },
    /// The mission is over: exit.
    Stop { mission: MissionId },
}

impl Control {
    pub fn mission(&self) -> MissionId {
        match self {
            Control::Round { mission, .. }
            | Control::Fail { mission, .. }
            | Control::Stop { mission } => *mission,
        }
    }

    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// Decodes a control message; anything else is an error value.
    pub fn from_json(bytes: &[u8]) -> Result<Control, String> {
        serde_json::from_slice(bytes).map_err(|e| e.to_string())
    }
}

/// An agent out of a round ([`Control::Round`]'s `out`) and the plan it flies: its states
/// at the round's inner grid times (the planning horizon's fine steps), at rest at the end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutPlan {
    pub agent: AgentId,
    pub p: Vec<[f64; 2]>,
    pub v: Vec<[f64; 2]>,
}

/// An agent taken back into a round ([`Control::Round`]'s `rejoined`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rejoin {
    pub agent: AgentId,
    /// The round whose plan it has flown since it was out; `None`: no round's (it was out
    /// before its first plan was taken up, and braked to rest from its start).
    pub since: Option<u32>,
}

/// A trajectory on a round's time grid: states at `t`, controls of the steps between them
/// (one fewer), SI units. Floats survive JSON exactly (shortest round-trip form).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    pub t: Vec<f64>,
    pub p: Vec<[f64; 2]>,
    pub v: Vec<[f64; 2]>,
    pub u: Vec<[f64; 2]>,
    /// The braking branch that ends the plan's safe part at rest at the horizon's end:
    /// the state index it leaves from, its states after that and its controls (absent
    /// when the plan's horizon reaches t_f).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop: Option<StopBranch>,
    /// The solver reported reduced accuracy for it.
    pub reduced_accuracy: bool,
}

/// The braking branch of a [`Trajectory`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StopBranch {
    pub from: u32,
    pub p: Vec<[f64; 2]>,
    pub v: Vec<[f64; 2]>,
    pub u: Vec<[f64; 2]>,
}

/// How one agent's Algorithm 3 ended in a round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanningSummary {
    /// Last iteration, solves made, and whether the stopping test (not the bound) ended
    /// it.
    pub iters: u32,
    pub solves: u32,
    pub converged: bool,
    /// Solves whose plan was not taken (the agent kept its plan).
    pub rejected: u32,
    /// The last solve's error, if its plan was not taken.
    pub error: Option<String>,
    /// Neighbours (within R_comm) it planned among.
    pub neighbours: u32,
    /// Neighbours pressing it (within a few metres of r_col) in its last iteration.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub pressed_by: Vec<AgentId>,
    /// Its round's deadline came before its plan settled: it stopped there and flies the
    /// latest iterate it had (iteration `iters`; 0: the plan in force).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub cut: bool,
}

/// CPU time of one agent in one round per stage, ms (measured by the driver).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimes {
    /// Its row of abstracted costs (Alg. 4, line 4).
    pub costs_ms: f64,
    pub coalition_ms: f64,
    pub position_ms: f64,
    pub planning_ms: f64,
}

/// The schema of [`FlightRecord`].
pub const FLIGHT_RECORD_SCHEMA: u32 = 2;

/// One agent's own record of the mission it flies (`agent --record DIR` writes it as
/// `agent-<id>.json`, again after every round it decides and when it ends): what
/// `orchestrator collect` assembles a mission's results from when the ground station did not
/// see it to the end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlightRecord {
    pub schema: u32,
    pub agent: AgentId,
    /// The mission's id, 16 hex digits.
    pub mission: String,
    /// The mission as served (TOML).
    pub scenario: String,
    /// Every round it decided, in order (restarted epochs included).
    pub reports: Vec<RoundReport>,
    /// The mission time from which it ran the schedule itself, the ground station gone.
    #[serde(default)]
    pub on_its_own_from: Option<f64>,
    /// How its life ended (absent while it flies).
    #[serde(default)]
    pub end: Option<String>,
    /// The failure commands it heard for other agents, in order: which scheduled failures
    /// the ground station injected before it died.
    #[serde(default)]
    pub failures: Vec<HeardFailure>,
}

/// A failure command an agent heard ([`Control::Fail`] naming others).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeardFailure {
    /// Mission time when it came, by the real-time clock (`None` in lockstep).
    pub t: Option<f64>,
    pub agents: Vec<AgentId>,
}

/// One agent's whole decision of one round, published on [`crate::keys::telemetry`] when
/// it is done (the orchestrator's lockstep clock waits for these).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundReport {
    pub agent: AgentId,
    pub mission: MissionId,
    pub round: u32,
    pub epoch: u32,
    /// Start of the window decided for (mission time, s).
    pub t: f64,
    /// The members of the round (sorted).
    pub members: Vec<AgentId>,
    /// This agent's state at `t`: position, velocity, k^A.
    pub p: [f64; 2],
    pub v: [f64; 2],
    pub k_a: f64,
    /// Task of every member (members' order), `None`: void, for the partition in force.
    pub partition: Vec<Option<usize>>,
    /// Whether coalition formation's new partition was adopted (else the one in force was
    /// kept), the kept one's minimum RSI on this round's instance, and the new one's.
    pub adopted: bool,
    pub kept_min_rsi: Option<f64>,
    pub found_min_rsi: f64,
    /// Abstracted RSI of every task for the partition in force, and the LHR value J_LHR.
    pub rsi: Vec<f64>,
    pub lhr: f64,
    /// Iterations of Algorithm 1 and whether its guard fired.
    pub iterations: u32,
    pub guard: bool,
    /// This agent's task and work position (index into the task's positions), and its goal
    /// (where it will be at rest at t_f; a void agent's hold point).
    pub task: Option<usize>,
    pub position_index: Option<usize>,
    pub goal: [f64; 2],
    /// The plan from `t` to t_f it flies (none: no plan; `planning.error` says why).
    pub plan: Option<Trajectory>,
    pub planning: PlanningSummary,
    /// Frames this agent sent in coalition formation and in path planning, the bytes it
    /// published, and the frames it dropped (undecodable, foreign, stale).
    pub coalition_frames: u64,
    pub planning_frames: u64,
    pub bytes: u64,
    pub dropped: u64,
    /// What this agent refused from the network so far (over its whole life).
    #[serde(default)]
    pub refused: Refused,
    pub times: StageTimes,
}

/// Inputs an agent refused, by reason (counted over its life).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Refused {
    /// Frames that did not decode: garbage, another mission or protocol version, too large.
    pub undecodable: u64,
    /// Frames carrying a number that is not finite.
    pub non_finite: u64,
    /// Frames whose header names another sender than the key they came on.
    pub forged_sender: u64,
    /// Plans that contradict one already received from the same neighbour for the same
    /// iteration.
    pub conflicting: u64,
    /// Control messages that do not fit the mission (times off the grid, unknown members,
    /// absurd rounds or epochs).
    pub invalid_control: u64,
    /// Frames of later rounds dropped because the stash was full (count or bytes).
    pub stash_overflow: u64,
    /// Frames dropped on arrival because the process's queue was full (count or bytes).
    pub queue_overflow: u64,
    /// Coalition states that do not fit the round (counters beyond any honest round's,
    /// partitions of the wrong size or naming no task, numbers that are not finite): a
    /// state that would win the D-MUTEX merge on an absurd evolution counter is one.
    #[serde(default)]
    pub invalid_state: u64,
}

impl Refused {
    /// Both counts added.
    pub fn plus(&self, o: &Refused) -> Refused {
        Refused {
            undecodable: self.undecodable + o.undecodable,
            non_finite: self.non_finite + o.non_finite,
            forged_sender: self.forged_sender + o.forged_sender,
            conflicting: self.conflicting + o.conflicting,
            invalid_control: self.invalid_control + o.invalid_control,
            stash_overflow: self.stash_overflow + o.stash_overflow,
            queue_overflow: self.queue_overflow + o.queue_overflow,
            invalid_state: self.invalid_state + o.invalid_state,
        }
    }

    pub fn total(&self) -> u64 {
        self.undecodable
            + self.non_finite
            + self.forged_sender
            + self.conflicting
            + self.invalid_control
            + self.stash_overflow
            + self.queue_overflow
            + self.invalid_state
    }
}

/// Telemetry of one agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Telemetry {
    /// The agent finished a round.
    Round(Box<RoundReport>),
    /// The agent could not take part in a round (it stops; the reason says why).
    Error {
        agent: AgentId,
        mission: MissionId,
        round: u32,
        epoch: u32,
        reason: String,
    },
}

impl Telemetry {
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    pub fn from_json(bytes: &[u8]) -> Result<Telemetry, String> {
        serde_json::from_slice(bytes).map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_round_trips_and_rejects_garbage() {
        let c = Control::Fail {
            mission: 7,
            agents: vec![1, 2],
        };
        assert_eq!(Control::from_json(&c.to_json()).unwrap(), c);
        assert!(std::str::from_utf8(&c.to_json())
            .unwrap()
            .contains("\"cmd\":\"fail\""));
        assert!(Control::from_json(b"\xff\x00garbage").is_err());
        assert!(Control::from_json(br#"{"cmd":"launch"}"#).is_err());
    }
}
