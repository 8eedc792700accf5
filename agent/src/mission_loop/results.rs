//! The records of a mission as results.json and timings.json hold them
//! ([`Results`], [`Timings`]), what partial.json holds of a mission that ended early
//! ([`Partial`], [`Stopped`]), and the progress a driver reports.

use protocol::AgentId;
use serde::Serialize;

use super::MissionError;
use crate::geometry::Vec2;
use crate::mission::Scenario;
use crate::round::Assigned;

/// Schema tag of [`Results`].
pub const RESULTS_SCHEMA: &str = "swarm-decide/results/v1";
/// Schema tag of [`Timings`].
pub const TIMINGS_SCHEMA: &str = "swarm-decide/timings/v1";
/// Schema name of partial.json.
pub const PARTIAL_SCHEMA: &str = "swarm-decide/partial/v1";

/// What a mission that ended early had flown (partial.json): why it ended, the mission
/// time it reached, and the records of results.json so far (no outcome: the mission did not
/// reach t_f).
#[derive(Debug, Clone, Serialize)]
pub struct Partial {
    pub schema: &'static str,
    pub scenario: String,
    pub mission_id: String,
    pub error: String,
    /// Mission time reached (the start of the window in progress), s.
    pub t: f64,
    pub dt_sample: f64,
    pub agents: Vec<AgentTrack>,
    pub rounds: Vec<RoundRecord>,
    pub series: Vec<SeriesPoint>,
    pub events: Vec<Event>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TaskInfo {
    pub name: String,
    pub center: Vec2,
    /// R_j (Eq. 45).
    pub requirement: f64,
    pub d_min: f64,
    pub positions: Vec<Vec2>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObstacleInfo {
    pub center: Vec2,
    pub radius: f64,
}

/// One agent's state at one sample time.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Sample {
    pub t: f64,
    pub p: Vec2,
    pub v: Vec2,
    /// Control applied over the next step (zero at the end).
    pub u: Vec2,
    /// Current k^A.
    pub k_a: f64,
    /// Current work resource w_i0 (Eq. 43) for the current k^A.
    pub resource: f64,
    pub task: Option<usize>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AgentTrack {
    pub id: AgentId,
    pub importance: u32,
    pub k_a0: f64,
    /// Failure time, if the agent failed.
    pub failed_at: Option<f64>,
    /// From this time on the agent's flight is in no record, and its samples end here
    /// (`collect` only: its process died after the ground station had, before its flight
    /// record held the round the others decided with it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unrecorded_from: Option<f64>,
    /// Samples every dt_inner from t = 0 until t_f, the failure or `unrecorded_from`.
    pub samples: Vec<Sample>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanningRecord {
    /// Largest iteration of any agent.
    pub iterations: u32,
    /// Agents stopped by the test (the others by the bound).
    pub converged: usize,
    pub solves: u32,
    /// Solves whose plan was not taken (the agent kept its plan).
    pub rejected: u32,
    /// Agents whose last solve's plan was not taken, with the reason.
    pub errors: Vec<(AgentId, String)>,
    /// Smallest distance between the safe parts of two plans of the round, in continuous
    /// time, hovering after them included (m).
    pub min_separation: f64,
    /// Smallest distance of a plan's safe part to an obstacle's edge (m).
    pub min_obstacle_clearance: f64,
    pub messages: u64,
    /// Mean number of neighbours (within R_comm) each agent planned among.
    pub mean_neighbours: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RoundRecord {
    pub index: u32,
    pub epoch: u32,
    /// Mission time at which the round was computed (window start minus Δ_replan, or the
    /// failure that restarted it; 0 for the first round).
    pub computed_at: f64,
    pub window_start: f64,
    pub members: Vec<AgentId>,
    pub assignment: Vec<Assigned>,
    /// Abstracted RSI of every task (Eq. 17 costs) for the partition.
    pub rsi: Vec<f64>,
    pub min_rsi: f64,
    /// J_LHR (Eq. 32) and the dummy problem's J*_LHR (Prop. 6) for the round's states.
    pub lhr: f64,
    pub dummy_lhr: f64,
    pub alg1_iterations: u32,
    pub guard: bool,
    /// Whether this round's partition replaced the one in force (else the agents kept their
    /// coalitions and positions; see the module docs).
    pub adopted: bool,
    /// Minimum RSI of the partition in force, on this round's instance (none in round 0).
    pub kept_min_rsi: Option<f64>,
    pub coalition_messages: u64,
    pub planning: PlanningRecord,
}

/// Values of the swarm at one sample time.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeriesPoint {
    pub t: f64,
    /// Each task's achieved J/S over its burn-through value: Σ k^A·G/d² of its live members
    /// at their current positions over R_j (Eq. 40, 42, 45).
    pub rsi: Vec<f64>,
    /// Smallest distance between two live agents at this sample (m).
    pub min_separation: f64,
    /// Smallest distance of a live agent to an obstacle's edge at this sample (m).
    pub min_obstacle_clearance: f64,
    /// Each agent's distance to its nearest live neighbour (aligned with `agents`; `None`
    /// once failed).
    pub nearest: Vec<Option<f64>>,
}

/// Something the mission loop records besides the samples.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Event {
    pub t: f64,
    pub agent: Option<AgentId>,
    pub kind: EventKind,
    /// What happened, in words.
    pub detail: String,
}

/// The kinds of [`Event`] (in results.json as snake_case strings).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// A scheduled failure stopped the agent.
    Failure,
    /// The driver lost the agent while a round was decided (not scheduled).
    Lost,
    /// The round's last report came after its window began (real-time clock, Assumption 9).
    DeadlineMissed,
    /// The round's deadline came before the agent's plan settled (real-time clock): it
    /// flies its latest iterate.
    Cut,
    /// Path planning stopped at the iteration bound before its plan settled.
    Bound,
    /// A solve failed; the agent kept its plan (Alg. 3, lines 7–12).
    SolveError,
    /// The round's plans break a constraint in their safe parts.
    Conflict,
    /// The agent's token went and came back within the grace (deployment): its link
    /// blinked; it stayed a member.
    LinkLost,
    /// An agent that was lost (not failed) is a member again: its process came back.
    Rejoined,
    /// R_comm did not connect the live agents at the round's start (Assumption 4): the
    /// round's messages went as over the deployment's router, to every member.
    Disconnected,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Parked {
    pub agent: AgentId,
    pub task: Option<usize>,
    pub position_index: Option<usize>,
    pub goal: Vec2,
    /// Distance from the goal at t_f (m) and speed at t_f (m/s).
    pub distance: f64,
    pub speed: f64,
    /// Why it is not parked on its goal at t_f (absent when it is).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// The hard check of the flown trajectories (Eq. 54–57), at the samples and on the straight
/// segments between them, over live agents only.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FlightCheck {
    pub min_separation: f64,
    pub min_obstacle_clearance: f64,
    pub max_speed: f64,
    pub max_acceleration: f64,
    pub tolerance: f64,
    pub holds: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Outcome {
    pub t_f: f64,
    /// Achieved RSI of every task at t_f (see [`SeriesPoint::rsi`]).
    pub rsi: Vec<f64>,
    /// J_A: the smallest of them (the objective of Problem 1).
    pub j_a: f64,
    /// J*_LHR of the dummy problem (Prop. 6) for the survivors' start states, and the
    /// bound J_A / J*_LHR it gives.
    pub dummy_lhr_survivors: f64,
    pub bound: f64,
    /// J*_LHR for every agent's start state (failures ignored).
    pub dummy_lhr_all: f64,
    pub every_task_satisfied: bool,
    /// Survivors on distinct work positions of their task (or held, if void), at rest.
    pub all_parked: bool,
    pub parked: Vec<Parked>,
    /// Agents out of the rounds at t_f (lost by the driver, not failed, and not taken
    /// back): they flew their last plan and hover where it ended; not in `parked`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub out: Vec<AgentId>,
    pub check: FlightCheck,
}

/// `DIR/results.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Results {
    pub schema: &'static str,
    pub scenario: String,
    pub mission_id: String,
    pub seed: u64,
    pub t_f: f64,
    pub dt_sample: f64,
    pub replan_every: f64,
    pub r_col: f64,
    pub v_max: f64,
    pub u_max: f64,
    pub tasks: Vec<TaskInfo>,
    pub obstacles: Vec<ObstacleInfo>,
    pub agents: Vec<AgentTrack>,
    pub rounds: Vec<RoundRecord>,
    pub series: Vec<SeriesPoint>,
    pub events: Vec<Event>,
    pub outcome: Outcome,
}

/// CPU time of one agent in one round, ms.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AgentTimes {
    pub agent: AgentId,
    pub costs_ms: f64,
    pub coalition_ms: f64,
    pub position_ms: f64,
    pub planning_ms: f64,
    pub solves: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RoundTimes {
    pub index: u32,
    pub epoch: u32,
    pub computed_at: f64,
    pub agents: Vec<AgentTimes>,
    /// Sums over the agents (the swarm's CPU time per stage), ms.
    pub swarm_costs_ms: f64,
    pub swarm_coalition_ms: f64,
    pub swarm_position_ms: f64,
    pub swarm_planning_ms: f64,
    /// Wall time of the whole round in this process (all agents), ms.
    pub wall_ms: f64,
}

/// `DIR/timings.json`: measured, so it differs between runs (results.json does not).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Timings {
    pub schema: &'static str,
    pub scenario: String,
    pub rounds: Vec<RoundTimes>,
    pub mission_wall_ms: f64,
}

/// What the mission loop reports after each round (for a progress display).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub round: u32,
    pub rounds: u32,
    pub t: f64,
    pub live: usize,
    pub min_rsi: f64,
}

/// A mission that ended early: why, and what it had flown.
#[derive(Debug)]
pub struct Stopped {
    pub error: MissionError,
    pub partial: Box<Partial>,
}

/// What a mission had flown when it ended.
pub(super) struct Flown<'a> {
    pub tracks: &'a [AgentTrack],
    pub rounds: &'a [RoundRecord],
    pub series: &'a [SeriesPoint],
    pub events: &'a [Event],
}

impl Stopped {
    pub(super) fn new(s: &Scenario, error: MissionError, t: f64, dt: f64, flown: Flown) -> Stopped {
        let partial = Partial {
            schema: PARTIAL_SCHEMA,
            scenario: s.name.clone(),
            mission_id: format!("{:016x}", s.mission_id()),
            error: error.to_string(),
            t,
            dt_sample: dt,
            agents: flown.tracks.to_vec(),
            rounds: flown.rounds.to_vec(),
            series: flown.series.to_vec(),
            events: flown.events.to_vec(),
        };
        Stopped {
            error,
            partial: Box::new(partial),
        }
    }
}

impl std::fmt::Display for Stopped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.error.fmt(f)
    }
}
