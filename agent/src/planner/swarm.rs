//! Algorithm 3 for one replanning round: the per-agent iteration both drivers share, its
//! stopping test, and a sequential reference for a whole swarm.
//!
//! **Iterations (Jacobi).** Iteration 0 is the agent's start plan (the plan it flies now,
//! continued: [`super::plan::Plan::continued`]). Iteration k ≥ 1 solves Problem 6 in the
//! linear safe corridor ([`super::corridor`]) of the agent's own iteration k − 1 and of
//! every neighbour's iteration k − 1 (or its last, once it stopped). Every agent of a round
//! can run iteration k at once; the result depends only on the iteration-(k − 1) plans, so a
//! distributed run equals this module's sequential reference whatever the delivery order.
//!
//! **Acceptance.** A solve's plan (re-integrated exactly from its controls) is taken only if
//! it satisfies every half-plane of its corridor to 1e-6 m, the limits of Eq. 56–57 to
//! 1e-6 and rests exactly at both ends; otherwise the agent keeps its current plan (Alg. 3,
//! lines 7–12). The corridor is built so that the current plan always satisfies it, so
//! keeping it is always safe.
//!
//! **Stopping.** After iteration k an agent stops when its plan moved less than ε_SCP and so
//! did every close neighbour's iteration k − 1 (or that neighbour had stopped), or at
//! [`Settings::max_iters`]. It then keeps its plan; its neighbours treat it as fixed and take
//! the whole gap to it. "Moved" is the largest move of a main state inside the horizon; for
//! an agent that no neighbour presses (no relative step of the current plans within
//! [`Settings::band`] of r_col), of a state inside the window flown before the next round
//! ([`Settings::quiet_window`]) only, unless the horizon reaches t_f: the rest of such an
//! agent's plan is the next round's iteration 0, and its iterations refine it from there.
//! Agents in contention, and every agent in the last horizon, judge the whole horizon. In
//! the last horizon an agent whose plan does not end on its goal moves "less" only below
//! [`SHORT_EPS`]·ε_SCP ([`quiet`]): that round decides who arrives, and an agent going round
//! its neighbours to its goal may move less than ε_SCP an iteration and still be metres
//! short when it stops.
//! With [`Settings::stop_unpressed`] (the scenario's `algorithm.stop_unpressed`), an agent
//! that no neighbour presses does not wait for its close neighbours, except in the last
//! horizon, which reaches t_f ([`free`]; when an agent stops never matters to safety: (g) of
//! [`super`]). On `jamming-50` that takes about a third fewer solves, but leaves more agents
//! short at t_f (docs/planner.md, "Stopping without waiting"), so it is off unless asked for.
//!
//! **Right-hand rule** (liveness). Where a neighbour's plane presses the agent (the current
//! relative step within [`Settings::band`] of r_col) and the agent's guidance heads into it,
//! a small linear reward moves that step to the agent's right of the neighbour: both agents
//! of a head-on pair turn the same way round each other instead of stopping face to face.
//! It changes only the objective, never the corridor.

use std::sync::Arc;

use super::convex::{self, Branch, HalfPlane, Linear, Point, Problem, SolveError};
use super::corridor::{self, Margins, Peer};
use super::frame::Frame;
use super::grid::Grid;
use super::plan::Plan;
use crate::geometry::{dist, dot, norm, sub, ObstacleMap, Vec2};
use protocol::AgentId;

/// Tunables of Algorithm 3.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    pub r_col: f64,
    pub r_comm: f64,
    pub v_max: f64,
    pub u_max: f64,
    /// ε_SCP: an iteration that moves no state of the horizon more than this is quiet, m.
    pub eps: f64,
    /// ρ of the control regulariser.
    pub rho: f64,
    /// Cost per metre of distance from the goal at t_f.
    pub goal_weight: f64,
    /// Cost per metre and second of distance from the goal inside the horizon.
    pub progress: f64,
    /// δ of the corridor ([`corridor::Margins`]), m.
    pub delta: f64,
    /// Bound on an agent's iterations in one round.
    pub max_iters: u32,
    /// Weight of the right-hand reward, per metre.
    pub right_hand: f64,
    /// A neighbour presses an agent when their relative step is within this of r_col, m.
    pub band: f64,
    /// An agent no neighbour presses is quiet when its plan's first this many seconds moved
    /// less than ε_SCP (see the module docs): the replanning interval, s.
    pub quiet_window: f64,
    /// An agent no neighbour presses stops when its own move is quiet, without waiting for
    /// its close neighbours (except in the last horizon): [`free`].
    pub stop_unpressed: bool,
    /// The round gates every iteration k ≥ 1 on a [`protocol::Ready`] of iteration k − 1
    /// from every member neighbour (a property of the round, off in a scenario's settings),
    /// so that no member computes an iteration beyond one more than its neighbours hold of
    /// it: what lets them drop it alone ([`super::agent::PlannerAgent::ghost`]). The plans
    /// do not depend on the delivery order; they differ from an ungated round's only in that
    /// planes against a stopped neighbour are not turned towards the guidance (the
    /// neighbour must be able to rebuild them).
    pub gated: bool,
}

/// ρ of the control regulariser: with the pure path-length objective the timing along the
/// path is not unique and SCP does not settle; 0.01–0.1 settles at a negligible cost in path
/// length.
pub const RHO: f64 = 0.05;
/// Weight of the goal: above the path length's 1 per metre, so that an agent that can reach
/// its goal by t_f does (an exact penalty).
pub const GOAL_WEIGHT: f64 = 10.0;
/// Weight of the distance from the goal inside the horizon, per metre and second: small
/// beside the path length, it only sets the pace (as fast as the limits allow).
pub const PROGRESS: f64 = 0.0;
/// δ: the corridor keeps this much above r_col (and the obstacles' radii) where it can, so
/// that the solver's rounding never takes a plan below them.
pub const DELTA: f64 = 0.01;
/// Cost per metre by which the guidance beyond the safe part cuts into an obstacle on the
/// side its guide path does not take.
pub const SOFT_WEIGHT: f64 = 100.0;
/// Weight of the right-hand reward, per metre of the held-up step's move to the agent's
/// right. At 0.5 the antipodal ring of 32 stays face to face at the centre; at 3 it passes
/// sooner, but more of `jamming-50`'s draws ended with agents short of their positions
/// (measured in docs/planner.md).
pub const RIGHT_HAND: f64 = 1.0;
/// Acceptance tolerance of the half-planes and limits.
pub const TOLERANCE: f64 = 1e-6;
/// How far inside its half-planes the solver is asked to stay (never past the current plan).
const TIGHTEN: f64 = 1e-5;

impl Settings {
    /// A scenario's limits, ε_SCP and R_comm with this module's constants.
    pub fn for_scenario(s: &crate::mission::Scenario) -> Settings {
        Settings {
            r_col: s.dynamics.r_col,
            r_comm: s.algorithm.r_comm.unwrap_or(f64::INFINITY),
            v_max: s.dynamics.v_max,
            u_max: s.dynamics.u_max,
            eps: s.algorithm.eps_scp,
            rho: RHO,
            goal_weight: GOAL_WEIGHT,
            progress: s.algorithm.progress.unwrap_or(PROGRESS),
            delta: DELTA,
            max_iters: 60,
            right_hand: RIGHT_HAND,
            band: 5.0,
            quiet_window: s.horizon.replan_every,
            stop_unpressed: s.algorithm.stop_unpressed.unwrap_or(false),
            gated: false,
        }
    }

    /// The corridor's geometry of these settings.
    pub fn margins(&self) -> Margins {
        Margins {
            r_col: self.r_col,
            delta: self.delta,
            v_max: self.v_max,
            u_max: self.u_max,
        }
    }
}

/// One agent's planning input for a round.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentInput {
    pub id: AgentId,
    pub p0: Vec2,
    pub v0: Vec2,
    pub goal: Vec2,
    /// Iteration 0: the plan the agent flies now, on this round's grid.
    pub start: Plan,
    /// Guidance: where the shortest obstacle-free path to the goal, flown evenly to t_f, is
    /// at each main state (turns the obstacle planes; may be empty).
    pub guide: Vec<Vec2>,
    /// The shortest path to the goal round the obstacles and the neighbours parked in the
    /// way ([`AgentInput::go_around`]), and those neighbours as discs: the plan heads for
    /// the farthest point of it in sight ([`AgentInput::target`]).
    pub route: Vec<Vec2>,
    pub blockers: Vec<crate::geometry::Circle>,
    /// Half-planes on the safe part that every plan of the round keeps, besides its
    /// corridor: this agent's side of the bounds of agents it dropped from the rounds while
    /// they may still be flying (`crate::round::life`). Its start plan keeps them.
    pub walls: Vec<HalfPlane>,
    /// The SOCP rows of the round's grid that every solve of this agent shares.
    pub frame: Arc<Frame>,
}

impl AgentInput {
    /// The input of an agent at (p0, v0) bound for `goal`, starting from `start` (its plan
    /// continued onto `grid`), with the guidance of the shortest path among `map`'s
    /// obstacles.
    pub fn new(grid: &Grid, map: &ObstacleMap, id: AgentId, start: Plan, goal: Vec2) -> AgentInput {
        let (p0, v0) = (start.p[0], start.v[0]);
        let guide = super::guide::guide(grid, map, p0, goal).unwrap_or_default();
        AgentInput {
            id,
            p0,
            v0,
            goal,
            start,
            guide,
            route: Vec::new(),
            blockers: Vec::new(),
            walls: Vec::new(),
            frame: Arc::new(Frame::new(grid)),
        }
    }
}

impl AgentInput {
    /// Whether the agent starts the round at rest on its goal, hovering there all along:
    /// it keeps that plan (it stops at iteration 0; its neighbours go round it).
    pub fn parked(&self) -> bool {
        let p = &self.start;
        dist(self.p0, self.goal) < 1e-6
            && p.p.iter().all(|&q| q == self.p0)
            && p.v.iter().all(|&v| v == [0.0, 0.0])
            && p.stop.as_ref().is_none_or(|s| {
                s.p.iter().all(|&q| q == self.p0) && s.v.iter().all(|&v| v == [0.0, 0.0])
            })
    }

    /// Takes in the neighbours among `peers` that hover for the whole round (stopped, at
    /// rest) as discs r_col plus the step's bow wide: the guidance and the route then go
    /// round those parked in the agent's way. Nothing changes when there are none, or no
    /// path round them.
    pub fn go_around(&mut self, grid: &Grid, map: &ObstacleMap, peers: &[Peer], s: &Settings) {
        let m = s.margins();
        let radius = s.r_col + m.pair_bow(grid.dt.first().copied().unwrap_or(0.0));
        let mut blockers = Vec::new();
        for p in peers.iter().filter(|p| p.fixed) {
            let c = p.p[0];
            let still = p.p.iter().all(|&q| q == c) && p.v.iter().all(|&v| v == [0.0, 0.0]);
            if still && dist(c, self.p0) > radius + s.delta && dist(c, self.goal) > radius + s.delta
            {
                blockers.push(crate::geometry::Circle { center: c, radius });
            }
        }
        if blockers.is_empty() {
            return;
        }
        let mut circles = map.circles().to_vec();
        circles.extend(blockers.iter().map(|c| crate::geometry::Circle {
            center: c.center,
            radius: c.radius + s.delta,
        }));
        let all = ObstacleMap::new(&circles);
        let (Ok(guide), Ok((_, route))) = (
            super::guide::guide(grid, &all, self.p0, self.goal),
            all.shortest_path(self.p0, self.goal),
        ) else {
            return;
        };
        self.guide = guide;
        self.route = route;
        self.blockers = blockers;
    }

    /// Where the plan heads for (its end at t_f is drawn to it): the goal, or, with parked
    /// neighbours in the way, the farthest point of the route round them in sight from the
    /// end of `own`'s safe part (the guidance beyond the horizon does not see them).
    pub fn target(&self, grid: &Grid, own: &Plan) -> Vec2 {
        if self.blockers.is_empty() || self.route.len() < 2 {
            return self.goal;
        }
        let from = own.safe_p(grid.inner);
        let clear = |x: Vec2| {
            self.blockers
                .iter()
                .all(|c| crate::geometry::point_segment_distance(c.center, from, x) >= c.radius)
        };
        for w in self.route.windows(2).rev() {
            let (a, b) = (w[0], w[1]);
            let n = (dist(a, b) / 5.0).ceil().max(1.0) as usize;
            for i in (0..=n).rev() {
                let x = [
                    a[0] + (b[0] - a[0]) * i as f64 / n as f64,
                    a[1] + (b[1] - a[1]) * i as f64 / n as f64,
                ];
                if clear(x) {
                    return x;
                }
            }
        }
        self.goal
    }
}

/// What one iteration of one agent produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Update {
    /// The new plan, when a solve gave one that passed the acceptance test.
    pub plan: Option<Plan>,
    /// Largest move of a state the stopping test looks at (0 when the plan was kept): the
    /// horizon's, or the quiet window's when no neighbour presses the agent.
    pub change: f64,
    /// Whether the iteration was [`quiet()`] (always, when the plan was kept).
    pub quiet: bool,
    pub error: Option<SolveError>,
    /// Neighbours pressing the agent at the end (the relative step within the band).
    pub pressed_by: Vec<AgentId>,
    /// Neighbours within [`CLOSE`] of r_col at some step of the current plans.
    pub close: Vec<AgentId>,
    /// Half-planes of the last solve (after pruning).
    pub planes: usize,
    /// Solves made (a solution breaking a lazy plane is solved again).
    pub solves: u32,
}

/// Largest distance between the main states of two plans up to `window` seconds after the
/// round's start (at most the horizon).
pub fn change(grid: &Grid, a: &Plan, b: &Plan, window: f64) -> f64 {
    let mut t = 0.0;
    let mut last = 0;
    while last < grid.inner && t + grid.dt[last] <= window + 1e-9 {
        t += grid.dt[last];
        last += 1;
    }
    (0..=last).map(|k| dist(a.p[k], b.p[k])).fold(0.0, f64::max)
}

/// Whether `plan` satisfies `planes` and the limits (see the module docs).
pub fn acceptable(grid: &Grid, plan: &Plan, planes: &[HalfPlane], s: &Settings) -> bool {
    let finite = |v: &[Vec2]| v.iter().flatten().all(|x| x.is_finite());
    if !finite(&plan.p) || !finite(&plan.v) || !finite(&plan.u) {
        return false;
    }
    let lim = |v: Vec2, m: f64| norm(v) <= m + TOLERANCE;
    let main_ok =
        plan.v.iter().skip(1).all(|&v| lim(v, s.v_max)) && plan.u.iter().all(|&u| lim(u, s.u_max));
    let safe_ok = (1..=grid.inner).all(|k| lim(plan.safe_v(k), s.v_max))
        && (0..grid.inner).all(|k| lim(plan.safe_u(k), s.u_max));
    main_ok && safe_ok && plan.ends_at_rest(grid, 0.0) && planes.iter().all(|h| h.holds(grid, plan))
}

/// Planes that leave the current plan's point more than this free (m) are left out of the
/// first solve; a solution that breaks one of them is solved again with it.
const LAZY: f64 = 40.0;
/// A neighbour within this of r_col at some step of the current plans is close: only close
/// neighbours' moves keep an agent iterating (m).
pub const CLOSE: f64 = 25.0;

/// One iteration of one agent: Problem 6 in the corridor of its plan `own` and its
/// neighbours' plans `peers` (see the module docs).
pub fn iterate(
    grid: &Grid,
    map: &ObstacleMap,
    a: &AgentInput,
    own: &Plan,
    peers: &[Peer],
    s: &Settings,
) -> Update {
    let m = s.margins();
    let (own_p, _) = own.safe_states(grid);
    // In gated rounds the planes against a stopped neighbour are not turned: the neighbour
    // must be able to rebuild them (`super::agent::PlannerAgent::ghost`).
    let guide: &[Vec2] = if s.gated { &[] } else { &a.guide };
    let (mut planes, contacts) =
        corridor::neighbour_planes(grid, a.id, a.goal, guide, &own_p, peers, &m);
    let (hard, soft) = corridor::obstacle_planes(grid, own, map.circles(), &a.guide, &m);
    planes.extend(hard);
    planes.extend(a.walls.iter().copied());
    // The solver gets the planes that bound the feasible set; a solution is taken only if
    // it keeps all of them, each to its own tolerance (the dropped ones are implied
    // exactly, but not to the same rounding).
    let all = planes;
    let planes = corridor::reduce(grid, a.p0, s.v_max, &all);
    let now: Vec<f64> = planes
        .iter()
        .map(|h| dot(h.normal, convex::point_value(grid, own, h.point)))
        .collect();
    let mut pressed_by = Vec::new();
    let mut close = Vec::new();
    for c in &contacts {
        let id = peers[c.peer].id;
        if c.distance < s.r_col + s.band && !pressed_by.contains(&id) {
            pressed_by.push(id);
        }
        if c.distance < s.r_col + CLOSE && !close.contains(&id) {
            close.push(id);
        }
    }
    pressed_by.sort_unstable();
    close.sort_unstable();
    let window = if pressed_by.is_empty() && grid.stop_from().is_some() {
        s.quiet_window
    } else {
        f64::INFINITY
    };
    let linear = objective_terms(grid, a, own, peers, &contacts, s);
    let target = a.target(grid, own);
    // Lazy planes: the far ones join only when a solution breaks them.
    let mut active: Vec<bool> = now
        .iter()
        .zip(&planes)
        .map(|(v, h)| v - h.offset < LAZY)
        .collect();
    let reject = |e: SolveError, pressed_by: Vec<AgentId>, close: Vec<AgentId>, n: usize| Update {
        plan: None,
        change: 0.0,
        quiet: true,
        error: Some(e),
        pressed_by,
        close,
        planes: n,
        solves: 1,
    };
    let mut solves = 0;
    loop {
        solves += 1;
        // The solver is asked to keep a little inside each plane, never past the current
        // plan (which must stay feasible).
        let tight: Vec<HalfPlane> = planes
            .iter()
            .zip(&now)
            .zip(&active)
            .filter(|(_, &on)| on)
            .map(|((h, &v), _)| HalfPlane {
                offset: (h.offset + TIGHTEN).min(v),
                ..*h
            })
            .collect();
        let res = convex::solve(&Problem {
            grid,
            frame: &a.frame,
            p0: a.p0,
            v0: a.v0,
            goal: target,
            v_max: s.v_max,
            u_max: s.u_max,
            half_planes: &tight,
            soft: &soft,
            soft_weight: SOFT_WEIGHT,
            linear: &linear,
            rho: s.rho,
            goal_weight: s.goal_weight,
            proximal: None,
        });
        let n_active = tight.len();
        let plan = match res {
            Ok(plan) => plan,
            Err(e) => {
                let mut u = reject(e, pressed_by, close, n_active);
                u.solves = solves;
                return u;
            }
        };
        let broken: Vec<usize> = planes
            .iter()
            .enumerate()
            .filter(|(_, h)| !h.holds(grid, &plan))
            .map(|(i, _)| i)
            .collect();
        let lazy_broken: Vec<usize> = broken.iter().copied().filter(|&i| !active[i]).collect();
        if broken.is_empty() && acceptable(grid, &plan, &all, s) {
            // An agent that arrives keeps exactly still from its arrival on (up to the
            // solver's rounding it does already), when that keeps the corridor: it is then
            // parked, and keeps still from the next round on.
            let held = convex::integrate(
                grid,
                a.p0,
                a.v0,
                plan.u.clone(),
                plan.stop.as_ref().map(|s| s.u.clone()).unwrap_or_default(),
                true,
            );
            let plan = if acceptable(grid, &held, &all, s) {
                Plan {
                    iterations: plan.iterations,
                    reduced_accuracy: plan.reduced_accuracy,
                    ..held
                }
            } else {
                plan
            };
            let change = change(grid, &plan, own, window);
            return Update {
                change,
                quiet: quiet(grid, &plan, a.goal, change, s),
                plan: Some(plan),
                error: None,
                pressed_by,
                close,
                planes: n_active,
                solves,
            };
        }
        if lazy_broken.is_empty() || solves >= 4 {
            let mut u = reject(
                SolveError::Solver(
                    "the solution left its corridor or limits beyond the tolerance".into(),
                ),
                pressed_by,
                close,
                n_active,
            );
            u.solves = solves;
            return u;
        }
        for i in lazy_broken {
            active[i] = true;
        }
    }
}

/// The linear terms of an iteration's objective: the progress reward along the guidance,
/// and the right-hand rule where a neighbour holds the agent up (see the module docs).
fn objective_terms(
    grid: &Grid,
    a: &AgentInput,
    own: &Plan,
    peers: &[Peer],
    contacts: &[corridor::Contact],
    s: &Settings,
) -> Vec<Linear> {
    let mut linear = Vec::new();
    // Progress: every second spent a metre further along the guidance is worth `progress`.
    if s.progress > 0.0 {
        for k in 1..=grid.inner {
            let here = a.guide.get(k).copied().unwrap_or(a.goal);
            let next = a.guide.get(k + 1).copied().unwrap_or(a.goal);
            let d = sub(next, here);
            let len = norm(d);
            if len < 1e-9 {
                continue;
            }
            let w = s.progress * grid.dt[k - 1] / len;
            linear.push(Linear {
                point: Point {
                    branch: Branch::Main,
                    state: k,
                    mid: false,
                },
                coef: [-w * d[0], -w * d[1]],
            });
        }
    }
    if s.right_hand <= 0.0 {
        return linear;
    }
    let mut rewarded = vec![false; grid.inner + 1];
    for c in contacts {
        let k = c.step + 1;
        if c.distance >= s.r_col + s.band || rewarded[k] {
            continue;
        }
        let here = own.safe_p(k);
        // Held up: slow, not at its goal, and the neighbour ahead.
        if norm(own.safe_v(k)) > 0.5 * s.v_max || dist(here, a.goal) < s.r_col {
            continue;
        }
        let ahead = a.guide.get(k).copied().unwrap_or(a.goal);
        let heading = sub(ahead, here);
        let len = norm(heading);
        if len < 1e-6 {
            continue;
        }
        let heading = [heading[0] / len, heading[1] / len];
        // Head-on: the neighbour, still planning, heads into the agent too (a parked or
        // stopped one is gone round whichever way is shorter).
        let peer = &peers[c.peer];
        let theirs = sub(peer.goal, peer.p[k]);
        if -dot(heading, c.normal) <= 0.0 || peer.fixed || dot(theirs, c.normal) <= 0.0 {
            continue;
        }
        // Keep right of the heading (clockwise from it): held-up agents circle each other
        // the same way round.
        let right = [heading[1], -heading[0]];
        rewarded[k] = true;
        linear.push(Linear {
            point: Point {
                branch: Branch::Safe,
                state: k,
                mid: false,
            },
            coef: [-s.right_hand * right[0], -s.right_hand * right[1]],
        });
    }
    linear
}

/// In the last horizon, an agent whose plan does not end on its goal is quiet only when its
/// move is under this share of ε_SCP: the last round decides arrival, and ε_SCP (2.5 m in
/// the paper's mission) would stop an agent that still closes on its goal, or goes round its
/// neighbours towards it, by two metres an iteration.
pub const SHORT_EPS: f64 = 0.1;

/// Whether an iteration whose largest move was `change` and that left the agent with `plan`
/// is quiet (see the module docs): its move is under ε_SCP — in the last horizon, when
/// `plan` does not end on `goal`, under [`SHORT_EPS`]·ε_SCP.
pub fn quiet(grid: &Grid, plan: &Plan, goal: Vec2, change: f64, s: &Settings) -> bool {
    let short =
        grid.stop_from().is_none() && plan.p.last().is_some_and(|&end| dist(end, goal) > ARRIVED);
    change < if short { SHORT_EPS * s.eps } else { s.eps }
}

/// How near its goal a plan's end at t_f counts as on it, for [`quiet`], m.
const ARRIVED: f64 = 1e-3;

/// Whether an agent stops after its iteration `k`, whose update is `u` (see the module
/// docs): `None` to go on, `Some(converged)` to stop — converged when it settled (its own
/// iteration was [`Update::quiet`], and `neighbours_quiet`: so was every close neighbour's
/// previous iteration, or it had stopped; or it is [`free`]), not when the iteration bound
/// stopped it.
pub fn stopping(
    grid: &Grid,
    k: u32,
    u: &Update,
    neighbours_quiet: bool,
    s: &Settings,
) -> Option<bool> {
    let settled = u.quiet && (neighbours_quiet || free(grid, u, s));
    (settled || k >= s.max_iters).then_some(settled)
}

/// Whether an agent's stopping need not wait for its close neighbours: with
/// [`Settings::stop_unpressed`], when no neighbour presses it (`u`'s [`Update::pressed_by`]
/// is empty) and its horizon does not reach t_f.
pub fn free(grid: &Grid, u: &Update, s: &Settings) -> bool {
    s.stop_unpressed && u.pressed_by.is_empty() && grid.stop_from().is_some()
}

/// One agent's result of a round.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentOutcome {
    /// The plan it ends the round with.
    pub plan: Plan,
    /// The last iteration made.
    pub iters: u32,
    pub solves: u32,
    /// Solves whose plan was not taken (error or outside the corridor).
    pub rejected: u32,
    /// Stopped by the test, not by the bound.
    pub converged: bool,
    /// The last solve's error, if its plan was not taken.
    pub error: Option<SolveError>,
    /// Neighbours pressing it in its last iteration.
    pub pressed_by: Vec<AgentId>,
    /// Its round's deadline stopped it ([`super::agent::PlannerAgent::cut`]).
    pub cut: bool,
}

impl AgentOutcome {
    /// An agent's outcome before any iteration.
    pub fn start(a: &AgentInput) -> AgentOutcome {
        AgentOutcome {
            plan: a.start.clone(),
            iters: 0,
            solves: 0,
            rejected: 0,
            converged: false,
            error: None,
            pressed_by: Vec::new(),
            cut: false,
        }
    }

    /// Takes in an iteration's update.
    pub fn apply(&mut self, k: u32, u: Update) {
        self.iters = k;
        self.solves += u.solves;
        if let Some(p) = u.plan {
            self.plan = p;
        } else {
            self.rejected += 1;
        }
        self.error = u.error;
        self.pressed_by = u.pressed_by;
    }
}

/// Whether two agents are neighbours in a round (within R_comm at its start).
pub fn neighbours(a: Vec2, b: Vec2, r_comm: f64) -> bool {
    dist(a, b) <= r_comm
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::convex::integrate;

    #[test]
    fn in_the_last_horizon_an_agent_short_of_its_goal_is_quiet_only_when_nearly_still() {
        let s = crate::planner::horizon::tests::settings(0.0);
        // A plan at rest at the origin all along.
        let at_rest = |g: &Grid| {
            let braking = g.stop_from().map_or(0, |b| g.inner - b);
            let u = vec![[0.0, 0.0]; g.steps()];
            integrate(
                g,
                [0.0, 0.0],
                [0.0, 0.0],
                u,
                vec![[0.0, 0.0]; braking],
                false,
            )
        };
        let last = Grid::new(160.0, 180.0, 30.0, 1.0, 10.0).with_stop(4);
        assert_eq!(last.stop_from(), None);
        let plan = at_rest(&last);
        // On its goal: ε_SCP.
        assert!(quiet(&last, &plan, [0.0, 0.0], 2.0, &s));
        assert!(!quiet(&last, &plan, [0.0, 0.0], 2.6, &s));
        // A metre short: a tenth of it (0.25 m).
        assert!(!quiet(&last, &plan, [1.0, 0.0], 2.0, &s));
        assert!(!quiet(&last, &plan, [1.0, 0.0], 0.3, &s));
        assert!(quiet(&last, &plan, [1.0, 0.0], 0.2, &s));
        // Before the last horizon, short or not: ε_SCP.
        let early = Grid::new(0.0, 120.0, 30.0, 1.0, 10.0).with_stop(4);
        let plan = at_rest(&early);
        assert!(quiet(&early, &plan, [1.0, 0.0], 2.0, &s));
        assert!(!quiet(&early, &plan, [1.0, 0.0], 2.6, &s));
    }

    #[test]
    fn the_change_looks_only_as_far_as_its_window() {
        let g = Grid::new(0.0, 120.0, 30.0, 1.0, 10.0).with_stop(4);
        let braking = vec![[0.0, 0.0]; g.inner - g.stop_from().unwrap()];
        let still = integrate(
            &g,
            [0.0, 0.0],
            [0.0, 0.0],
            vec![[0.0, 0.0]; g.steps()],
            braking.clone(),
            false,
        );
        // The same, but pushed during the step from 20 s to 21 s (and stopped again).
        let mut u = vec![[0.0, 0.0]; g.steps()];
        u[20] = [1.0, 0.0];
        u[21] = [-1.0, 0.0];
        let pushed = integrate(&g, [0.0, 0.0], [0.0, 0.0], u, braking, false);
        assert_eq!(change(&g, &still, &pushed, 20.0), 0.0);
        assert!((change(&g, &still, &pushed, 21.0) - 0.5).abs() < 1e-12);
        assert!(change(&g, &still, &pushed, f64::INFINITY) > 0.5);
    }
}
