//! One agent's whole decision round (Algorithm 4, lines 3–12) as one sans-IO state
//! machine: its row of abstracted costs (line 4), coalition formation ([`crate::coalition`]:
//! Alg. 1, 2, 5 and the improvement phase), the keep-or-adopt rule and position allocation
//! for its coalition (Sec. 5, [`settle`]), then Algorithm 3 ([`crate::planner::agent`]).
//!
//! Both drivers run this same machine: the in-process mission loop
//! ([`crate::mission_loop`], every agent in one [`crate::sim::run`] per round) and the agent
//! process (one per OS process, frames over Zenoh). Its inputs are the frames of the round,
//! timers and what the agent carries from the round in force ([`Memory`]); its outputs are
//! frames and, when done, its decision ([`RoundAgent::report`]).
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

use std::sync::Arc;

use protocol::control::{PlanningSummary, RoundReport, StageTimes, Trajectory};
use protocol::{AgentId, Body, MissionId, RoundTag};
use serde::Serialize;

use crate::allocate::{self, AllocError};
use crate::coalition::{self, CoalitionAgent};
use crate::geometry::{dist, ObstacleMap, Vec2};
use crate::mission::costs::{abstract_row, centers, AgentState};
use crate::mission::{Instance, Scenario};
use crate::partition::{slot_task, task_slot, Partition, VOID};
use crate::planner::agent::{Member, PlannerAgent};
use crate::planner::grid::Grid;
use crate::planner::plan::{Plan, Stop};
use crate::planner::swarm::{self, AgentInput, AgentOutcome};
use crate::position;
use protocol::control::StopBranch;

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
}

impl Settings {
    pub fn for_scenario(s: &Scenario) -> Settings {
        let a = allocate::Options::for_scenario(s);
        Settings {
            coalition: a.cfg,
            method: a.method,
            plan: swarm::Settings::for_scenario(s),
            plan_retransmit_us: None,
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
}

/// Keep or adopt, and position allocation, as one agent decides them.
#[derive(Debug, Clone, PartialEq)]
pub struct Settled {
    /// The partition in force for this round (members' order).
    pub partition: Partition,
    pub adopted: bool,
    pub kept_min_rsi: Option<f64>,
    pub found_min_rsi: f64,
    pub assigned: Assigned,
    /// Work-position index of every member of the agent's coalition.
    pub positions: Vec<(AgentId, usize)>,
}

/// The partition in force from `memory`, over this round's `ids` (`None` in the first round).
pub fn partition_in_force(memory: Option<&Memory>, ids: &[AgentId]) -> Option<Partition> {
    memory.map(|m| {
        ids.iter()
            .map(|id| m.members.binary_search(id).map_or(VOID, |k| m.partition[k]))
            .collect()
    })
}

/// The keep-or-adopt rule and position allocation (see [`crate::mission_loop`]'s docs) for
/// member `me` of `ids` (sorted) with `states` (aligned), on this round's `instance`, given
/// the partition coalition formation `found`. A pure function: every member of a coalition
/// computes the same positions.
#[allow(clippy::too_many_arguments)]
pub fn settle(
    s: &Scenario,
    map: &ObstacleMap,
    method: position::Method,
    instance: &Instance,
    ids: &[AgentId],
    states: &[AgentState],
    me: usize,
    t: f64,
    memory: Option<&Memory>,
    found: &Partition,
) -> Result<Settled, AllocError> {
    let current = partition_in_force(memory, ids);
    let members_changed = memory.is_some_and(|m| m.members != ids);
    let kept_min_rsi = current.as_ref().map(|p| instance.min_rsi(p));
    let found_min_rsi = instance.min_rsi(found);
    let adopt = match (kept_min_rsi, &current) {
        (Some(kept), Some(_)) if !members_changed => {
            kept < 1.0 || found_min_rsi > kept * (1.0 + s.algorithm.eps_cf)
        }
        _ => true,
    };
    let partition = match (&current, adopt) {
        (Some(c), false) => c.clone(),
        _ => {
            let pos: Vec<Vec2> = states.iter().map(|x| x.position).collect();
            untangle_coalitions(instance, &pos, &centers(s), found)
        }
    };
    let id = ids[me];
    let Some(j) = slot_task(partition[me]) else {
        // Void: hold where it holds, or where it is now.
        let assigned = match memory {
            Some(m) if m.assigned.task.is_none() => m.assigned.clone(),
            _ => Assigned {
                agent: id,
                task: None,
                position_index: None,
                goal: states[me].position,
            },
        };
        return Ok(Settled {
            partition,
            adopted: adopt,
            kept_min_rsi,
            found_min_rsi,
            assigned,
            positions: Vec::new(),
        });
    };
    let ks: Vec<usize> = (0..ids.len())
        .filter(|&q| partition[q] == task_slot(j))
        .collect();
    let before: Vec<usize> = (0..ids.len())
        .filter(|&q| current.as_ref().is_some_and(|c| c[q] == task_slot(j)))
        .collect();
    // Kept positions of the coalition, when it did not change and they are all known.
    let kept: Option<Vec<usize>> = (!members_changed && ks == before)
        .then_some(memory)
        .flatten()
        .and_then(|m| {
            ks.iter()
                .map(|&q| m.positions.iter().find(|(a, _)| *a == ids[q]).map(|x| x.1))
                .collect()
        });
    let (positions, alloc) = allocate::place_task(
        s,
        map,
        method,
        instance,
        states,
        ids,
        &ks,
        j,
        position::reach(s.dynamics.v_max, s.dynamics.u_max, s.horizon.t_f - t),
    )?;
    let fresh = alloc.positions;
    // The last round (its horizon reaches t_f) keeps the positions in force: a changed
    // assignment would be flown by agents converging on their positions with no later
    // round to mend what it tangles (measured: swaps of neighbouring positions there made
    // pairs cross within metres of their goals).
    let final_horizon = t + s.horizon.t_h >= s.horizon.t_f - 1e-9;
    // The fresh assignment comes with its ties untangled (position allocation does it).
    let (mut chosen, is_kept): (Vec<usize>, bool) = match kept {
        None => (fresh, false),
        Some(k) if alloc.method != position::Method::Exact || final_horizon => (k, true),
        Some(k) => {
            // True weights (Eq. 1) of the kept and of the fresh assignment.
            let weight = |q: usize, m: usize| -> Result<f64, AllocError> {
                let d = map
                    .path_length(states[q].position, positions[m])
                    .map_err(|e| AllocError::Path {
                        agent: ids[q],
                        source: e,
                    })?;
                let eta = s.model.efficiency(dist(positions[m], s.tasks[j].center));
                Ok(eta * (s.model.initial_resource(states[q].k_a) - s.model.cost(d)))
            };
            let (mut kept_w, mut fresh_w) = (0.0, 0.0);
            for (r, &q) in ks.iter().enumerate() {
                kept_w += weight(q, k[r])?;
                fresh_w += weight(q, fresh[r])?;
            }
            if fresh_w > kept_w + 1e-9 * kept_w.abs() {
                (fresh, false)
            } else {
                (k, true)
            }
        }
    };
    // A kept assignment keeps its members in the order they fly in too: within each class
    // of positions of equal efficiency they are matched by the least total squared distance
    // from where they are now (Prop. 4's objective does not change). Agents overtake one
    // another on the way; the assignment as it was would then have them cross or swap
    // places in front of their positions, which parked neighbours 20 m apart may leave no
    // room for.
    if is_kept {
        let starts: Vec<Vec2> = ks.iter().map(|&q| states[q].position).collect();
        let eta = position::efficiencies(&s.model, s.tasks[j].center, &positions);
        position::untangle_ties(map, &positions, &eta, &starts, &mut chosen).map_err(|e| {
            AllocError::Path {
                agent: ids[ks[0]],
                source: e,
            }
        })?;
    }
    let r_me = ks.iter().position(|&q| q == me).unwrap_or(0);
    Ok(Settled {
        partition,
        adopted: adopt,
        kept_min_rsi,
        found_min_rsi,
        assigned: Assigned {
            agent: id,
            task: Some(j),
            position_index: Some(chosen[r_me]),
            goal: positions[chosen[r_me]],
        },
        positions: ks.iter().zip(&chosen).map(|(&q, &m)| (ids[q], m)).collect(),
    })
}

/// How far (relative) a swap of [`untangle_coalitions`] may lower a task's RSI below the
/// partition's minimum. On jamming-50 1 % cost 1 % of the minimum RSI after the failures
/// and kept the Prop. 6 bound under 0.97; 0.5 % keeps it above (the paper's draw).
pub const UNTANGLE_SLACK: f64 = 0.005;

/// Swaps pairs of members between two tasks when that shortens their straight-line
/// distances to the task centres by more than a metre and neither task's RSI falls more
/// than [`UNTANGLE_SLACK`] below the partition's minimum (so the minimum RSI, Problem 2's
/// objective, falls by at most that). The game is indifferent among its many near-equal
/// partitions, and a partition drawn without regard to where agents are sends agents
/// across each other to far sides of the swarm: crossing flows that path planning pays
/// for. Greedy by largest gain, at most one pass per member; a pure function, so every
/// agent derives the same partition.
pub fn untangle_coalitions(
    inst: &Instance,
    positions: &[Vec2],
    centers: &[Vec2],
    p: &Partition,
) -> Partition {
    let mut p = p.clone();
    let n = p.len().min(positions.len());
    let mut rsi = inst.rsi(&p);
    let floor = rsi.iter().copied().fold(f64::INFINITY, f64::min) * (1.0 - UNTANGLE_SLACK);
    for _ in 0..n {
        let mut best: Option<(f64, usize, usize)> = None;
        for a in 0..n {
            let Some(ja) = slot_task(p[a]) else { continue };
            for b in a + 1..n {
                let Some(jb) = slot_task(p[b]) else { continue };
                if ja == jb {
                    continue;
                }
                let gain = dist(positions[a], centers[ja]) + dist(positions[b], centers[jb])
                    - dist(positions[a], centers[jb])
                    - dist(positions[b], centers[ja]);
                if gain <= 1.0 || best.is_some_and(|x| gain <= x.0) {
                    continue;
                }
                let ra = rsi[ja] + (inst.w(b, ja) - inst.w(a, ja)) / inst.r[ja];
                let rb = rsi[jb] + (inst.w(a, jb) - inst.w(b, jb)) / inst.r[jb];
                if ra >= floor && rb >= floor {
                    best = Some((gain, a, b));
                }
            }
        }
        let Some((_, a, b)) = best else { break };
        p.swap(a, b);
        rsi = inst.rsi(&p);
    }
    p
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

/// Counters of one agent's round.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    pub coalition_sent: u64,
    pub planning_sent: u64,
    /// Frames that did not decode or belong to another mission or version.
    pub undecodable: u64,
    pub dropped: u64,
}

pub struct RoundAgent {
    ctx: Arc<Context>,
    own: Own,
    memory: Option<Memory>,
    ids: Vec<AgentId>,
    coalition: CoalitionAgent,
    stage: usize,
    settled: Option<Settled>,
    planner: Option<PlannerAgent>,
    early: Vec<(AgentId, Body)>,
    /// A stage change waits for a timer at this time.
    wake: Option<u64>,
    last_now: u64,
    error: Option<String>,
    stats: Stats,
}

impl RoundAgent {
    /// Builds agent `own.id`'s round among `members` (the live agents): computes its cost
    /// row and starts coalition formation. `seed` seeds its random time stamps.
    pub fn new(
        ctx: Arc<Context>,
        own: Own,
        members: &[AgentId],
        memory: Option<Memory>,
        reaches_all: bool,
        seed: u64,
    ) -> Result<RoundAgent, String> {
        let s = &ctx.scenario;
        let mut ids = members.to_vec();
        ids.sort_unstable();
        ids.dedup();
        let state = AgentState {
            position: own.p,
            k_a: own.k_a,
        };
        let row = abstract_row(&s.model, &ctx.map, &centers(s), &state)
            .map_err(|e| format!("agent {}: {e}", own.id))?;
        let initial = partition_in_force(memory.as_ref(), &ids);
        let coalition = CoalitionAgent::new(
            ctx.settings.coalition,
            ctx.mission,
            ctx.tag,
            own.id,
            &ids,
            reaches_all,
            row.w,
            row.c,
            state,
            s.requirements(),
            initial,
            seed,
        )?;
        Ok(RoundAgent {
            ctx,
            own,
            memory,
            ids,
            coalition,
            stage: STAGE_COALITION,
            settled: None,
            planner: None,
            early: Vec::new(),
            wake: None,
            last_now: 0,
            error: None,
            stats: Stats::default(),
        })
    }

    /// Shares coalition tables between agents of one process ([`CoalitionAgent::with_table_cache`]).
    pub fn with_table_cache(mut self, cache: coalition::TableCache) -> Self {
        self.coalition = self.coalition.with_table_cache(cache);
        self
    }

    pub fn id(&self) -> AgentId {
        self.own.id
    }
    pub fn settled(&self) -> Option<&Settled> {
        self.settled.as_ref()
    }
    /// The planning outcome, once path planning stopped.
    pub fn outcome(&self) -> Option<&AgentOutcome> {
        self.planner.as_ref().and_then(|p| p.outcome())
    }
    /// Why the round failed for this agent (position allocation had no answer).
    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }
    pub fn stats(&self) -> Stats {
        let mut st = self.stats;
        let c = self.coalition.stats();
        st.dropped += c.dropped + c.other_round;
        if let Some(p) = &self.planner {
            st.dropped += p.stats().dropped;
        }
        st
    }
    /// |K_i| once the planner exists.
    pub fn neighbours(&self) -> usize {
        self.planner.as_ref().map_or(0, |p| p.neighbours().count())
    }

    /// What the agent carries into the next round, once it is done.
    pub fn memory(&self) -> Option<Memory> {
        let st = self.settled.as_ref()?;
        self.outcome()?;
        Some(Memory {
            members: self.ids.clone(),
            partition: st.partition.clone(),
            positions: st.positions.clone(),
            assigned: st.assigned.clone(),
        })
    }

    /// Moves through the stages as far as the state allows without waiting for a timer.
    fn progress(&mut self, now: u64) {
        self.last_now = self.last_now.max(now);
        if self.stage == STAGE_COALITION && self.coalition.decision().is_some() {
            self.stage = STAGE_POSITION;
            self.wake = Some(self.last_now);
        }
    }

    fn run_stage(&mut self, now: u64) {
        match self.stage {
            STAGE_POSITION if self.settled.is_none() => {
                let ctx = self.ctx.clone();
                let (Some(inst), Some(states), Some(dec)) = (
                    self.coalition.instance(),
                    self.coalition.member_states(),
                    self.coalition.decision(),
                ) else {
                    self.error = Some("coalition formation ended without an instance".into());
                    return;
                };
                let me = self.ids.binary_search(&self.own.id).unwrap_or(0);
                match settle(
                    &ctx.scenario,
                    &ctx.map,
                    ctx.settings.method,
                    inst,
                    &self.ids,
                    &states,
                    me,
                    ctx.t,
                    self.memory.as_ref(),
                    &dec.partition,
                ) {
                    Ok(st) => {
                        self.settled = Some(st);
                        self.stage = STAGE_PLANNING;
                        self.wake = Some(now);
                    }
                    Err(e) => self.error = Some(e.to_string()),
                }
            }
            STAGE_PLANNING if self.planner.is_none() => {
                let (Some(st), Some(states)) = (&self.settled, self.coalition.member_states())
                else {
                    return;
                };
                let members: Vec<Member> = self
                    .ids
                    .iter()
                    .zip(&states)
                    .map(|(&id, x)| Member { id, p0: x.position })
                    .collect();
                let grid = &self.ctx.grid;
                // Iteration 0: the plan it flies now, continued onto this round's grid, or
                // (first round) braking to rest where it is.
                let start = match &self.own.previous {
                    Some(p) => p.clone(),
                    None => match Plan::brake(
                        grid,
                        self.own.p,
                        self.own.v,
                        self.ctx.scenario.dynamics.u_max,
                    ) {
                        Some(p) => p,
                        None => {
                            self.error = Some("the horizon is too short to stop in".to_string());
                            return;
                        }
                    },
                };
                let input =
                    AgentInput::new(grid, &self.ctx.map, self.own.id, start, st.assigned.goal);
                let mut planner = PlannerAgent::new(
                    self.ctx.tag,
                    self.ctx.mission,
                    self.ctx.grid.clone(),
                    self.ctx.map.clone(),
                    input,
                    &members,
                    self.ctx.settings.plan,
                    self.ctx.settings.plan_retransmit_us,
                );
                for (from, body) in std::mem::take(&mut self.early) {
                    planner.handle_message(now, from, &body);
                }
                self.planner = Some(planner);
            }
            _ => {}
        }
    }

    pub fn handle_message(&mut self, now: u64, from: AgentId, body: &Body) {
        match body {
            Body::Nominal(n) => match &mut self.planner {
                Some(p) => p.handle_message(now, from, body),
                None if n.tag == self.ctx.tag && self.ids.binary_search(&from).is_ok() => {
                    self.early.push((from, body.clone()))
                }
                None => self.stats.dropped += 1,
            },
            _ => self.coalition.handle_message(now, from, body),
        }
        self.progress(now);
    }

    pub fn handle_bytes(&mut self, now: u64, bytes: &[u8]) {
        match protocol::decode(bytes, self.ctx.mission) {
            Ok(f) => self.handle_message(now, f.from, &f.body),
            Err(_) => self.stats.undecodable += 1,
        }
    }

    pub fn handle_timeout(&mut self, now: u64) {
        if self.wake.is_some_and(|w| now >= w) {
            self.wake = None;
            self.run_stage(now);
        }
        if self.coalition.poll_timeout().is_some_and(|t| now >= t) {
            self.coalition.handle_timeout(now);
        }
        if let Some(p) = &mut self.planner {
            if p.poll_timeout().is_some_and(|t| now >= t) {
                p.handle_timeout(now);
            }
        }
        self.progress(now);
    }

    pub fn poll_transmit(&mut self, now: u64) -> Option<Body> {
        if let Some(b) = self.coalition.poll_transmit(now) {
            self.stats.coalition_sent += 1;
            self.progress(now);
            return Some(b);
        }
        self.progress(now);
        let b = self.planner.as_mut()?.poll_transmit(now)?;
        self.stats.planning_sent += 1;
        Some(b)
    }

    pub fn poll_timeout(&self) -> Option<u64> {
        [
            self.wake,
            self.coalition.poll_timeout(),
            self.planner.as_ref().and_then(|p| p.poll_timeout()),
        ]
        .into_iter()
        .flatten()
        .min()
    }

    pub fn is_done(&self) -> bool {
        self.error.is_some() || self.outcome().is_some()
    }

    /// The agent's decision as published: `times` and `bytes` are what the driver measured.
    pub fn report(&self, times: StageTimes, bytes: u64) -> Option<RoundReport> {
        let st = self.settled.as_ref()?;
        let out = self.outcome()?;
        let dec = self.coalition.decision()?;
        let inst = self.coalition.instance()?;
        let stats = self.stats();
        Some(RoundReport {
            agent: self.own.id,
            mission: self.ctx.mission,
            round: self.ctx.tag.round,
            epoch: self.ctx.tag.epoch,
            t: self.ctx.t,
            members: self.ids.clone(),
            p: self.own.p,
            v: self.own.v,
            k_a: self.own.k_a,
            partition: st.partition.iter().map(|&x| slot_task(x)).collect(),
            adopted: st.adopted,
            kept_min_rsi: st.kept_min_rsi,
            found_min_rsi: st.found_min_rsi,
            rsi: inst.rsi(&st.partition),
            lhr: inst.lhr(),
            iterations: dec.iterations,
            guard: dec.guard,
            task: st.assigned.task,
            position_index: st.assigned.position_index,
            goal: st.assigned.goal,
            plan: Some(to_wire(&out.plan)),
            planning: PlanningSummary {
                iters: out.iters,
                solves: out.solves,
                converged: out.converged,
                rejected: out.rejected,
                error: out.error.as_ref().map(|e| e.to_string()),
                neighbours: self.neighbours() as u32,
                pressed_by: out.pressed_by.clone(),
            },
            coalition_frames: stats.coalition_sent,
            planning_frames: stats.planning_sent,
            bytes,
            dropped: stats.dropped + stats.undecodable,
            times,
        })
    }
}

/// Frames of rounds an agent process has not reached yet, kept for the round they belong
/// to: over a reliable transport nothing then needs re-sending when agents start a round at
/// different moments. Bounded: beyond `cap` frames the oldest are dropped.
#[derive(Debug, Default)]
pub struct Stash {
    frames: std::collections::VecDeque<(RoundTag, Vec<u8>)>,
    cap: usize,
}

impl Stash {
    pub fn new(cap: usize) -> Stash {
        Stash {
            cap,
            ..Stash::default()
        }
    }

    /// Keeps `bytes` if it is a frame of `mission` for a round after `current`; returns
    /// whether it did.
    pub fn keep_if_early(&mut self, mission: MissionId, current: RoundTag, bytes: &[u8]) -> bool {
        let Ok(f) = protocol::decode(bytes, mission) else {
            return false;
        };
        let tag = f.body.tag();
        if tag <= current {
            return false;
        }
        if self.frames.len() >= self.cap.max(1) {
            self.frames.pop_front();
        }
        self.frames.push_back((tag, bytes.to_vec()));
        true
    }

    /// Takes the frames of round `tag` and forgets those of earlier rounds.
    pub fn take(&mut self, tag: RoundTag) -> Vec<Vec<u8>> {
        let (now, later): (Vec<_>, Vec<_>) = std::mem::take(&mut self.frames)
            .into_iter()
            .filter(|(t, _)| *t >= tag)
            .partition(|(t, _)| *t == tag);
        self.frames = later.into();
        now.into_iter().map(|(_, b)| b).collect()
    }
}

/// A [`RoundAgent`] whose frames of later rounds go to a [`Stash`] (the agent process's
/// driver; the simulator has no later rounds in flight).
pub struct Stashing<'a> {
    pub node: &'a mut RoundAgent,
    pub stash: &'a mut Stash,
}

impl crate::node::Node for Stashing<'_> {
    fn id(&self) -> AgentId {
        self.node.id()
    }
    fn handle_message(&mut self, now: u64, from: AgentId, msg: &Body) {
        self.node.handle_message(now, from, msg)
    }
    fn handle_bytes(&mut self, now: u64, bytes: &[u8]) {
        let (mission, tag) = (self.node.ctx.mission, self.node.ctx.tag);
        if !self.stash.keep_if_early(mission, tag, bytes) {
            self.node.handle_bytes(now, bytes)
        }
    }
    fn handle_timeout(&mut self, now: u64) {
        self.node.handle_timeout(now)
    }
    fn poll_transmit(&mut self, now: u64) -> Option<Body> {
        self.node.poll_transmit(now)
    }
    fn poll_timeout(&self) -> Option<u64> {
        self.node.poll_timeout()
    }
    fn is_done(&self) -> bool {
        self.node.is_done()
    }
    fn stage(&self) -> usize {
        self.node.stage
    }
}

impl crate::node::Node for RoundAgent {
    fn id(&self) -> AgentId {
        self.own.id
    }
    fn handle_message(&mut self, now: u64, from: AgentId, msg: &Body) {
        RoundAgent::handle_message(self, now, from, msg)
    }
    fn handle_bytes(&mut self, now: u64, bytes: &[u8]) {
        RoundAgent::handle_bytes(self, now, bytes)
    }
    fn handle_timeout(&mut self, now: u64) {
        RoundAgent::handle_timeout(self, now)
    }
    fn poll_transmit(&mut self, now: u64) -> Option<Body> {
        RoundAgent::poll_transmit(self, now)
    }
    fn poll_timeout(&self) -> Option<u64> {
        RoundAgent::poll_timeout(self)
    }
    fn is_done(&self) -> bool {
        RoundAgent::is_done(self)
    }
    fn stage(&self) -> usize {
        self.stage
    }
}

/// A plan as it travels in a [`RoundReport`].
pub fn to_wire(p: &Plan) -> Trajectory {
    Trajectory {
        t: p.t.clone(),
        p: p.p.clone(),
        v: p.v.clone(),
        u: p.u.clone(),
        stop: p.stop.as_ref().map(|s| StopBranch {
            from: s.from as u32,
            p: s.p.clone(),
            v: s.v.clone(),
            u: s.u.clone(),
        }),
        reduced_accuracy: p.reduced_accuracy,
    }
}

/// A plan from a [`RoundReport`]; `None` when its vectors do not fit each other or hold
/// values that are not finite.
pub fn from_wire(w: &Trajectory) -> Option<Plan> {
    let n = w.t.len();
    let finite = |v: &[[f64; 2]]| v.iter().flatten().all(|x| x.is_finite());
    if n == 0
        || w.p.len() != n
        || w.v.len() != n
        || w.u.len() + 1 != n
        || !w.t.iter().all(|x| x.is_finite())
        || !finite(&w.p)
        || !finite(&w.v)
        || !finite(&w.u)
    {
        return None;
    }
    let stop = match &w.stop {
        None => None,
        Some(s) => {
            let from = s.from as usize;
            let m = s.u.len();
            if from + m >= n
                || s.p.len() != m
                || s.v.len() != m
                || m == 0
                || !finite(&s.p)
                || !finite(&s.v)
                || !finite(&s.u)
            {
                return None;
            }
            Some(Stop {
                from,
                p: s.p.clone(),
                v: s.v.clone(),
                u: s.u.clone(),
            })
        }
    };
    Some(Plan {
        t: w.t.clone(),
        p: w.p.clone(),
        v: w.v.clone(),
        u: w.u.clone(),
        stop,
        length: w.p.windows(2).map(|x| dist(x[0], x[1])).sum(),
        iterations: 0,
        reduced_accuracy: w.reduced_accuracy,
    })
}

/// What `plan` (made on the grid of its own first time) flies on the round grid `g` when no
/// later plan is taken up: its safe part, then hovering ([`Plan::continued`]).
pub fn carry(s: &Scenario, plan: &Plan, g: &Grid) -> Option<Plan> {
    let t0 = *plan.t.first()?;
    plan.continued(&Grid::for_scenario(s, t0), g)
}

/// Advances an agent one step along its plan (state k to k + 1): the exact discretisation
/// the plan was computed with, and k^A falling with the distance flown (f_c, Sec. 8.1).
/// Past the plan's end it stays where it is.
pub fn fly_step(s: &Scenario, p: &mut Vec2, v: &mut Vec2, k_a: &mut f64, plan: &Plan, k: usize) {
    if let (Some(&np), Some(&nv)) = (plan.p.get(k + 1), plan.v.get(k + 1)) {
        *k_a = s.model.k_a_after(*k_a, dist(*p, np));
        *p = np;
        *v = nv;
    }
}
