//! One agent's whole decision round (Algorithm 4, lines 3–12) as one sans-IO state
//! machine: its row of abstracted costs (line 4), coalition formation ([`crate::coalition`]:
//! Alg. 1, 2, 5 and the improvement phase), the keep-or-adopt rule and position allocation
//! for its coalition (Sec. 5, [`rules::settle`]), then Algorithm 3 ([`crate::planner::agent`]).
//!
//! | module | job |
//! |---|---|
//! | [`agent`] | [`RoundAgent`]: one round of one agent as a state machine |
//! | [`rules`] | the pure rules every member applies alike: keep or adopt, untangling, position allocation of a coalition |
//! | [`life`] | [`AgentLife`]: the agent's life from round to round (orders of the clock, flight to each window, deadlines, restarts, frames of later rounds), one input enum |
//!
//! Both drivers run the same machines: the in-process mission loop
//! ([`crate::mission_loop`], every agent's [`AgentLife`] in one [`crate::sim::run`] per
//! round) and the agent process (one [`AgentLife`] per OS process, frames over Zenoh). A
//! round's inputs are its frames, timers and what the agent carries from the round in force
//! ([`Memory`]); its outputs are frames and, when done, its decision
//! ([`RoundAgent::report`]).
//!
//! **Stages** (reported through [`crate::node::Node::stage`] so that drivers can time each):
//! 0 coalition formation; 1 position allocation, run from a timer that fires at once after
//! the decision; 2 path planning, whose iteration 0 runs from the next such timer. Nominal
//! trajectories that arrive before the planner exists are kept and handed to it.
//!
//! **What every member knows.** Profiles carry each member's state (position, k^A) at the
//! window's start besides its cost row, so that every member of a coalition computes the
//! same position allocation (a pure function of the instance and the states) and every agent
//! derives K_i from the same start positions. The partition in force and the positions of
//! the agent's own coalition come from its [`Memory`] of the previous round.

pub mod agent;
pub mod life;
mod orders;
pub mod rules;
mod stash;
pub mod tokens;

use std::sync::Arc;

use protocol::control::{OutPlan, StageTimes};
use protocol::{AgentId, MissionId, RoundTag};
use serde::Serialize;

use crate::coalition;
use crate::geometry::{ObstacleMap, PathError, Vec2};
use crate::mission::Scenario;
use crate::partition::Partition;
use crate::planner::grid::Grid;
use crate::planner::plan::Plan;
use crate::planner::swarm;
use crate::position;

pub use agent::{RoundAgent, Stats};
pub use life::{AgentLife, Event, Input};
pub use orders::{valid_out, valid_round, Order};
pub use rules::{Facts, Settled};

/// The back-off slot of coalition formation, µs ([`coalition::Config::slot_us`]): about one
/// message delay on a loopback or LAN link (and the simulator's ideal network). The
/// outcome does not depend on it; only how many states agents evaluate does.
pub const BACKOFF_SLOT_US: u64 = 1_000;

/// How long a process's link to its router may be down before the agent gives up, µs: a
/// router restarted within a few seconds, and the clients' reconnection, fit well within.
pub const LINK_GRACE_US: u64 = 15_000_000;

/// Where an agent is sent in a round.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Assigned {
    pub agent: AgentId,
    pub task: Option<usize>,
    pub position_index: Option<usize>,
    /// Where the agent plans to be at rest at t_f.
    pub goal: Vec2,
}

/// What an agent carries from the round in force into the next one.
#[derive(Debug, Clone, PartialEq)]
pub struct Memory {
    /// Members of that round (sorted) and the partition in force over them.
    pub members: Vec<AgentId>,
    pub partition: Partition,
    /// Work-position index of every member of the agent's own coalition (empty when void).
    pub positions: Vec<(AgentId, usize)>,
    pub assigned: Assigned,
}

/// The agent's own state at the window's start.
#[derive(Debug, Clone, PartialEq)]
pub struct Own {
    pub id: AgentId,
    pub p: Vec2,
    pub v: Vec2,
    pub k_a: f64,
    /// The plan it flies now, continued onto this round's grid
    /// ([`crate::planner::plan::Plan::continued`]); `None` before the first round.
    pub previous: Option<Plan>,
}

/// Settings of a round, shared by every agent of a process.
#[derive(Debug, Clone)]
pub struct Settings {
    pub coalition: coalition::Config,
    pub method: position::Method,
    pub plan: swarm::Settings,
    /// Re-send the latest nominal on this period (lossy or late-joining links).
    pub plan_retransmit_us: Option<u64>,
    /// How long tokens that go and the link to the router may be away ([`tokens::Graces`]);
    /// none for tokens in the simulator.
    pub graces: tokens::Graces,
    /// Whether its link to the other agents outlives the orchestrator (its router is
    /// another process): only then can it fly the schedule on alone when the orchestrator
    /// dies in real time ([`life`]). Off in the simulator.
    pub outlives_orchestrator: bool,
}

impl Settings {
    /// The paper's settings for a scenario: its ε_CF and λ, back-off slots of
    /// [`BACKOFF_SLOT_US`], the position method chosen by size.
    pub fn for_scenario(s: &Scenario) -> Settings {
        let mut coalition = coalition::Config::paper(s.algorithm.eps_cf, s.algorithm.lambda);
        coalition.slot_us = BACKOFF_SLOT_US;
        Settings {
            coalition,
            method: position::Method::Auto,
            plan: swarm::Settings::for_scenario(s),
            plan_retransmit_us: None,
            graces: tokens::Graces {
                agents: None,
                orchestrator: None,
                link: LINK_GRACE_US,
            },
            outlives_orchestrator: false,
        }
    }
}

/// The round's fixed context.
#[derive(Debug, Clone)]
pub struct Context {
    pub scenario: Arc<Scenario>,
    pub map: Arc<ObstacleMap>,
    /// The planning grid from the window's start to t_f.
    pub grid: Arc<Grid>,
    pub settings: Settings,
    pub mission: MissionId,
    pub tag: RoundTag,
    /// The window's start (mission time, s).
    pub t: f64,
    /// Agents out of the round that may still be flying, with the plans they fly on this
    /// round's grid: the planner keeps clear of them as of neighbours that do not move.
    pub out: Arc<[OutPlan]>,
    /// Whether the round takes back agents that were out: then every member starts
    /// coalition formation from no partition (the one in force is not common knowledge: a
    /// rejoining agent may hold an older one) and adopts what it finds.
    pub fresh: bool,
    /// The round gates its planning iterations ([`crate::planner::swarm::Settings::gated`]):
    /// the rounds agents announce to themselves without the ground station, so that they
    /// can drop a member lost in them.
    pub gated: bool,
    /// This agent's side of the bounds of agents it dropped from the rounds itself while
    /// they may still be flying, on this round's grid: half-planes its plans keep, and discs
    /// its planner keeps out of (`life`).
    pub walls: Arc<[crate::planner::convex::HalfPlane]>,
    pub far: Arc<[crate::geometry::Circle]>,
}

/// Why a round could not produce an allocation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AllocError {
    #[error("agent {agent}: {source}")]
    Path { agent: AgentId, source: PathError },
    #[error(
        "the communication graph by R_comm = {r_comm} m is not strongly connected (Assumption 4)"
    )]
    Disconnected { r_comm: f64 },
    #[error("coalition formation did not finish: {done} of {n} agents decided within the limits")]
    Unfinished { done: usize, n: usize },
    #[error("agents disagree on the partition (agent {a} vs agent {b})")]
    Disagreement { a: AgentId, b: AgentId },
    #[error("task {task}: {agents} agents for {positions} positions")]
    TooFewPositions {
        task: usize,
        agents: usize,
        positions: usize,
    },
    #[error("{0}")]
    Setup(String),
}

/// The seed of agent `id`'s random time stamps in round `tag` (every driver uses this).
pub fn agent_seed(s: &Scenario, id: AgentId, tag: RoundTag) -> u64 {
    crate::coalition::mutex::mix(
        s.seed ^ (u64::from(id) << 20) ^ u64::from(tag.round) << 40 ^ u64::from(tag.epoch),
    )
}

/// Stage indices (see the module docs).
pub const STAGE_COALITION: usize = 0;
pub const STAGE_POSITION: usize = 1;
pub const STAGE_PLANNING: usize = 2;

/// A round's CPU time per stage, ms, from what a driver measured: `costs_ns` around the
/// machine's construction (its cost row), `stage_ns` by [`crate::node::Node::stage`].
pub fn stage_times(costs_ns: u64, stage_ns: &[u64; crate::node::STAGES]) -> StageTimes {
    let ms = |ns: u64| ns as f64 / 1e6;
    StageTimes {
        costs_ms: ms(costs_ns),
        coalition_ms: ms(stage_ns[STAGE_COALITION]),
        position_ms: ms(stage_ns[STAGE_POSITION]),
        planning_ms: ms(stage_ns[STAGE_PLANNING]),
    }
}
