//! [`RoundAgent`]: one agent's round (Algorithm 4, lines 3–12) as one sans-IO state machine
//! (see [`super`] for its stages).

use std::sync::Arc;

use protocol::control::{OutPlan, PlanningSummary, Refused, RoundReport, StageTimes};
use protocol::{AgentId, Body};

use super::rules::{self, Facts, Settled};
use super::{Context, Memory, Own, STAGE_COALITION, STAGE_PLANNING, STAGE_POSITION};
use crate::coalition::{self, CoalitionAgent};
use crate::geometry::{Circle, ObstacleMap, Vec2};
use crate::mission::costs::{round_row, AgentState};
use crate::node::Micros;
use crate::partition::slot_task;
use crate::planner::agent::{Member, PlannerAgent, PlanningRound};
use crate::planner::plan::Plan;
use crate::planner::swarm::{self, AgentInput, AgentOutcome};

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
    wake: Option<Micros>,
    last_now: Micros,
    error: Option<String>,
    stats: Stats,
    /// The round's deadline came ([`RoundAgent::cut`]).
    cut: bool,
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
        let row =
            round_row(s, &ctx.map, &state, ctx.t).map_err(|e| format!("agent {}: {e}", own.id))?;
        let initial = if ctx.fresh {
            None
        } else {
            rules::partition_in_force(memory.as_ref(), &ids)
        };
        let coalition = CoalitionAgent::new(
            coalition::RoundSetup {
                cfg: ctx.settings.coalition,
                mission: ctx.mission,
                tag: ctx.tag,
                members: &ids,
                requirements: s.requirements(),
                initial,
            },
            coalition::Joining {
                me: own.id,
                reaches_all,
                w: row.w,
                c: row.c,
                state,
                seed,
            },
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
            last_now: Micros::ZERO,
            error: None,
            stats: Stats::default(),
            cut: false,
        })
    }

    /// The round's deadline has come (real-time clock): planning stops at the latest
    /// iterate ([`PlannerAgent::cut`]). Before planning, coalition formation and position
    /// allocation still finish (the decision is the same whenever it comes), and planning
    /// then stops at once, on the plan in force ([`PlannerAgent::stopped`]).
    pub fn cut(&mut self) {
        self.cut = true;
        if let Some(p) = &mut self.planner {
            p.cut();
        }
    }

    /// Shares coalition tables between agents of one process ([`CoalitionAgent::with_table_cache`]).
    pub fn with_table_cache(mut self, cache: coalition::TableCache) -> Self {
        self.coalition = self.coalition.with_table_cache(cache);
        self
    }

    pub fn id(&self) -> AgentId {
        self.own.id
    }
    /// The stage it is in (see [`super`]).
    pub fn stage(&self) -> usize {
        self.stage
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
    /// What this round refused for its contents: plans contradicting one already received
    /// (see the planner's stats) and coalition states that do not fit the round.
    pub fn refused(&self) -> Refused {
        Refused {
            conflicting: self.planner.as_ref().map_or(0, |p| p.stats().conflicts),
            invalid_state: self.coalition.stats().invalid_states,
            ..Refused::default()
        }
    }
    /// What member `id` may be flying if it is lost now, as this agent knows it (gated rounds,
    /// once planning began: [`PlannerAgent::ghost`]).
    pub fn ghost(&self, id: AgentId) -> Option<crate::planner::agent::Ghost> {
        self.planner.as_ref()?.ghost(id)
    }

    /// Member `id`'s last plan of this round, once received
    /// ([`crate::planner::agent::PlannerAgent::final_plan`]).
    pub fn final_plan(&self, id: AgentId) -> Option<(Vec<Vec2>, Vec<Vec2>)> {
        self.planner.as_ref()?.final_plan(id)
    }

    /// Member `id`'s iteration 0 of this round's planning, once received
    /// ([`PlannerAgent::start_plan`]).
    pub fn start_plan(&self, id: AgentId) -> Option<(Vec<Vec2>, Vec<Vec2>)> {
        self.planner.as_ref()?.start_plan(id)
    }

    /// Whether it broadcast a coalition state in this round: before that no member can have
    /// decided the round (its bit is set in no state), so none has planned it.
    pub fn took_part(&self) -> bool {
        self.coalition.stats().states > 0
    }

    /// Where member `id` was at the round's start, once coalition formation knows.
    pub fn start_of(&self, id: AgentId) -> Option<Vec2> {
        let k = self.ids.binary_search(&id).ok()?;
        Some(self.coalition.member_states()?.get(k)?.position)
    }

    /// Whether member `id` neighbours this agent in planning (once planning began).
    pub fn neighbours_with(&self, id: AgentId) -> Option<bool> {
        Some(self.planner.as_ref()?.neighbours().any(|n| n == id))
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
    fn progress(&mut self, now: Micros) {
        self.last_now = self.last_now.max(now);
        if self.stage == STAGE_COALITION && self.coalition.decision().is_some() {
            let s = self.coalition.stats();
            tracing::debug!(
                round = self.ctx.tag.round,
                epoch = self.ctx.tag.epoch,
                sent = s.sent,
                claims = s.claims,
                "coalition formation done"
            );
            self.stage = STAGE_POSITION;
            self.wake = Some(self.last_now);
        }
    }

    fn run_stage(&mut self, now: Micros) {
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
                let facts = Facts {
                    scenario: &ctx.scenario,
                    map: &ctx.map,
                    method: ctx.settings.method,
                    instance: inst,
                    ids: &self.ids,
                    states: &states,
                    t: ctx.t,
                };
                match rules::settle(&facts, me, self.memory.as_ref(), &dec.partition) {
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
                let (map, moving) = planning_map(&self.ctx);
                let mut input = AgentInput::new(grid, &map, self.own.id, start, st.assigned.goal);
                input.walls = self.ctx.walls.to_vec();
                let round = PlanningRound {
                    tag: self.ctx.tag,
                    mission: self.ctx.mission,
                    grid: self.ctx.grid.clone(),
                    map,
                    settings: swarm::Settings {
                        gated: self.ctx.gated,
                        ..self.ctx.settings.plan
                    },
                    retransmit_us: self.ctx.settings.plan_retransmit_us,
                };
                // Past the deadline it plans nothing: iteration 0 is its plan.
                let mut planner = if self.cut {
                    PlannerAgent::stopped(round, input, &members, &moving)
                } else {
                    PlannerAgent::new(round, input, &members, &moving)
                };
                for (from, body) in std::mem::take(&mut self.early) {
                    planner.handle_message(now, from, &body);
                }
                self.planner = Some(planner);
            }
            _ => {}
        }
    }

    pub fn handle_message(&mut self, now: Micros, from: AgentId, body: &Body) {
        match body {
            Body::Nominal(_) | Body::Ready(_) => match &mut self.planner {
                Some(p) => p.handle_message(now, from, body),
                None if body.tag() == self.ctx.tag && self.ids.binary_search(&from).is_ok() => {
                    self.early.push((from, body.clone()))
                }
                None => self.stats.dropped += 1,
            },
            _ => self.coalition.handle_message(now, from, body),
        }
        self.progress(now);
    }

    pub fn handle_bytes(&mut self, now: Micros, bytes: &[u8]) {
        match protocol::decode(bytes, self.ctx.mission) {
            Ok(f) => self.handle_message(now, f.from, &f.body),
            Err(_) => self.stats.undecodable += 1,
        }
    }

    pub fn handle_timeout(&mut self, now: Micros) {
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

    pub fn poll_transmit(&mut self, now: Micros) -> Option<Body> {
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

    pub fn poll_timeout(&self) -> Option<Micros> {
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
            plan: Some(out.plan.to_wire()),
            planning: PlanningSummary {
                iters: out.iters,
                solves: out.solves,
                converged: out.converged,
                rejected: out.rejected,
                error: out.error.as_ref().map(|e| e.to_string()),
                neighbours: self.neighbours() as u32,
                pressed_by: out.pressed_by.clone(),
                cut: out.cut,
            },
            coalition_frames: stats.coalition_sent,
            planning_frames: stats.planning_sent,
            bytes,
            dropped: stats.dropped + stats.undecodable,
            refused: self.refused(),
            times,
        })
    }
}

impl crate::node::Node for RoundAgent {
    fn id(&self) -> AgentId {
        self.own.id
    }
    fn handle_message(&mut self, now: Micros, from: AgentId, msg: &Body) {
        RoundAgent::handle_message(self, now, from, msg)
    }
    fn handle_bytes(&mut self, now: Micros, bytes: &[u8]) {
        RoundAgent::handle_bytes(self, now, bytes)
    }
    fn handle_timeout(&mut self, now: Micros) {
        RoundAgent::handle_timeout(self, now)
    }
    fn poll_transmit(&mut self, now: Micros) -> Option<Body> {
        RoundAgent::poll_transmit(self, now)
    }
    fn poll_timeout(&self) -> Option<Micros> {
        RoundAgent::poll_timeout(self)
    }
    fn is_done(&self) -> bool {
        RoundAgent::is_done(self)
    }
    fn stage(&self) -> usize {
        self.stage
    }
}

/// The map path planning uses, and the agents out of the round it plans around as
/// neighbours. An out agent that hovers through the whole horizon is a disc of radius
/// R = r_col + U_max·h²/8 in the map, an obstacle like the others: its plane at each step
/// keeps the step's chord R + U_max·h²/8 = r_col + U_max·h²/4 from it — the pair margin of
/// the invariant (item 2), which must hold when the agent is taken back and both move — and
/// the guidance and the obstacles' turning rule lead members round it, which the pair
/// planes of a neighbour that never moves do not. The members' current plans keep that
/// pair margin from it (the invariant), so they satisfy the disc's. An out agent still
/// moving is a neighbour that does not move on. (Coalition formation and position
/// allocation keep the scenario's map.)
fn planning_map(ctx: &Context) -> (Arc<ObstacleMap>, Vec<OutPlan>) {
    let still = |o: &OutPlan| {
        o.p.first()
            .is_some_and(|&c| o.p.iter().all(|&q| q == c) && o.v.iter().all(|&v| v == [0.0, 0.0]))
    };
    let (hovering, moving): (Vec<&OutPlan>, Vec<&OutPlan>) = ctx.out.iter().partition(|o| still(o));
    if hovering.is_empty() && ctx.far.is_empty() {
        return (ctx.map.clone(), moving.into_iter().cloned().collect());
    }
    let d = &ctx.scenario.dynamics;
    let h = ctx.grid.dt.first().copied().unwrap_or(0.0);
    let radius = d.r_col + 0.125 * d.u_max * h * h;
    let mut circles = ctx.map.circles().to_vec();
    circles.extend(hovering.iter().map(|o| Circle {
        center: o.p[0],
        radius,
    }));
    circles.extend(ctx.far.iter().copied());
    (
        Arc::new(ObstacleMap::new(&circles)),
        moving.into_iter().cloned().collect(),
    )
}
