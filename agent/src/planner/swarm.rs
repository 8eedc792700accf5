//! Algorithm 3 (MPC-SCP with linearised inter-agent avoidance) for one replanning round:
//! the per-agent iteration both drivers share, and a sequential reference for a whole swarm.
//!
//! **Order of the iterations (Gauss–Seidel by importance).** Agent i's iteration k (k ≥ 1)
//! re-solves Problem 6 about its own iteration k−1 nominal, with the linearised avoidance
//! (Eq. 37, [`pair_planes`]) of every more important neighbour's *iteration k* nominal
//! (Assumption 8: lower importance value, within R_comm at the round's start) — or that
//! neighbour's last one, once it stopped. An agent's iteration depends only on more
//! important agents, so in a distributed run it waits for their iteration-k messages
//! ([`super::agent`]) and the result does not depend on delivery order; the reference here
//! runs the same iterations in importance order. The paper's text iterates all agents on
//! the previous iteration's nominals (Jacobi); measured on the jamming start, that order
//! never settled, this one does.
//!
//! **Precedence of time-critical agents.** The order is Assumption 8's importances, except
//! that an agent whose slack — time left to t_f minus its iteration-0 path's time at V_max
//! ([`rank`]) — is below [`Settings::urgent_slack`] (20 s by default) and below
//! [`URGENT_FRACTION`] of the time left comes before every agent that is not, the least
//! whole seconds of slack first, then by importance ([`Key`]). Assumption 8 only needs distinct
//! importances fixed for the round, which these keys are. Measured on jamming-50's seed
//! 2019: an agent that had to fly near V_max to reach its goal could not give way to a more
//! important one beside it, ended every round from t = 80 s at the iteration bound and came
//! 1.89 m close; with the precedence the mission is collision-free (15.47 m).
//!
//! **Iteration 0** is the nominal the round starts from: the previous round's plan resampled
//! onto this round's grid when it still ends on the agent's goal (NOTES.md: nominals carried
//! over from the previous, collision-free horizon), else Algorithm 3's line 1 (the agent's
//! plan among obstacles alone, [`super::scp::plan_alone`]).
//!
//! **Stopping.** After iteration k ≥ 1 an agent stops when every more important neighbour
//! has stopped, its own nominal moved less than ε_SCP inside the horizon, and its plan keeps
//! r_col from those neighbours at every sample and on the straight steps between them
//! ([`min_separation`]). At `max_iters` it stops anyway and says so (`settled = false`); the
//! mission loop then checks the plan hard and falls back (see `crate::mission_loop`).
//!
//! **Remedies measured on the jamming start** (50 agents, `orchestrator bench plan`): with
//! Eq. 37's normal everywhere and all pairs constrained, 30 rounds left agents 5.3 m apart;
//! holding the passing side where nominals overlap ([`pair_planes`]) made every pair safe
//! but nominals kept moving 15–35 m per round; a proximal term ½μ‖p − p̄‖² about the own
//! nominal (μ = [`PROXIMAL`], a soft trust region) made it settle in 3 rounds.
//!
//! Inter-agent avoidance constraints carry penalised slacks ([`SLACK_WEIGHT`]; obstacles stay
//! hard), so no problem becomes
//! infeasible from a bad nominal (the remedy of online_dmpc, NOTES.md); results are checked
//! hard. Between samples two agents' relative position moves on a straight segment of
//! length at most 2·V_max·Δt, so samples keep r_col plus [`super::scp::segment_margin`].

use super::convex::{self, HalfPlane, Plan, Problem, SolveError};
use super::grid::Grid;
use super::scp::{self, obstacle_planes, segment_margin};
use crate::geometry::{dist, ObstacleMap, Vec2};

/// Penalty per metre of avoidance violation.
pub const SLACK_WEIGHT: f64 = 1e3;
/// μ of the proximal term about the agent's own nominal.
pub const PROXIMAL: f64 = 1.0;

/// One agent's planning input.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentInput {
    /// Importance ρ_i: agents avoid those with a lower value.
    pub importance: u32,
    pub p0: Vec2,
    pub v0: Vec2,
    pub goal: Vec2,
    /// The previous round's plan on this round's grid ([`super::grid::resample`]), if any:
    /// iteration 0's nominal when it ends on `goal`, and the fallback when no safe plan is
    /// found.
    pub previous: Option<Plan>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    pub scp: scp::Settings,
    pub r_col: f64,
    pub r_comm: f64,
    pub v_max: f64,
    pub u_max: f64,
    /// Penalty per metre of avoidance violation.
    pub slack_weight: f64,
    /// μ of the proximal term about the agent's own nominal (see [`convex::Problem`]).
    pub proximal: f64,
    /// Bound on an agent's iterations after all its more important neighbours stopped.
    pub max_iters: u32,
    /// Bound on an agent's iterations in one round.
    pub max_total: u32,
    /// An agent whose slack (see [`rank`]) is below this many seconds (and below
    /// [`URGENT_FRACTION`] of the time left) takes precedence over the agents with more
    /// slack; 0 orders by importance alone.
    pub urgent_slack: f64,
}

impl Settings {
    /// A scenario's limits, ε_SCP and R_comm with this module's constants.
    pub fn for_scenario(s: &crate::mission::Scenario) -> Settings {
        Settings {
            scp: scp::Settings::for_scenario(s),
            r_col: s.dynamics.r_col,
            r_comm: s.algorithm.r_comm.unwrap_or(f64::INFINITY),
            v_max: s.dynamics.v_max,
            u_max: s.dynamics.u_max,
            slack_weight: SLACK_WEIGHT,
            proximal: PROXIMAL,
            max_iters: 30,
            max_total: 120,
            urgent_slack: s.algorithm.urgent_slack.unwrap_or(URGENT_SLACK),
        }
    }
}

/// Default of [`Settings::urgent_slack`], s.
pub const URGENT_SLACK: f64 = 20.0;
/// An agent is time-critical only when its slack is also below this fraction of the time
/// left to t_f (late in the mission every moving agent has less than 20 s of slack).
pub const URGENT_FRACTION: f64 = 0.5;

/// An agent's precedence in a round: (rank, importance ρ_i, id), lower first.
pub type Key = (i64, u32, protocol::AgentId);

/// The rank of agents that are not time-critical.
pub const RELAXED: i64 = i64::MAX;

/// An agent's rank in a round from its iteration-0 nominal: its slack — the time left to
/// t_f minus the time that nominal's path takes at V_max — in whole seconds when below
/// [`Settings::urgent_slack`] and below [`URGENT_FRACTION`] of the time left, else
/// [`RELAXED`].
/// A time-critical agent cannot wait for another to pass (both near V_max, one has to give
/// way and only the one with slack can), so the urgent ones take precedence, the least slack
/// first, over everyone else, who keep the order of Assumption 8's importances.
pub fn rank(grid: &Grid, nominal: &[Vec2], s: &Settings) -> i64 {
    if s.urgent_slack <= 0.0 {
        return RELAXED;
    }
    let times = grid.times();
    let left = times.last().copied().unwrap_or(0.0) - times.first().copied().unwrap_or(0.0);
    let length: f64 = nominal.windows(2).map(|w| dist(w[0], w[1])).sum();
    let slack = left - length / s.v_max;
    if slack < s.urgent_slack.min(URGENT_FRACTION * left) {
        slack.floor().clamp(i64::MIN as f64, (RELAXED - 1) as f64) as i64
    } else {
        RELAXED
    }
}

impl AgentInput {
    /// Its previous plan, when it lies on `grid` (the round's grid).
    pub fn previous_on(&self, grid: &Grid) -> Option<&Plan> {
        self.previous
            .as_ref()
            .filter(|p| p.p.len() == grid.steps() + 1)
    }

    /// Whether `plan` ends on this round's goal.
    pub fn ends_on_goal(&self, plan: &Plan) -> bool {
        plan.p.last().is_some_and(|q| dist(*q, self.goal) < 1e-6)
    }
}

/// Whether agent `l` is a more important neighbour of agent `i` (Assumption 8 with the
/// round's precedence, [`Key`]): a lower key, and within R_comm at the round's start.
pub fn is_higher(i: (Key, Vec2), l: (Key, Vec2), r_comm: f64) -> bool {
    l.0 < i.0 && dist(i.1, l.1) <= r_comm
}

/// Iteration 0 of one agent (see the module docs): the previous plan when it ends on the
/// goal, else the plan among obstacles alone (Alg. 3, line 1). When planning alone fails
/// the outcome carries the error and keeps the previous plan (or, without one, the straight
/// nominal and no plan): the agent stops at once.
pub fn iteration_zero(
    grid: &Grid,
    map: &ObstacleMap,
    a: &AgentInput,
    s: &Settings,
) -> AgentOutcome {
    let outcome = |nominal, plan, solves, error| AgentOutcome {
        plan,
        nominal,
        iters: 0,
        solves,
        settled: false,
        error,
        fell_back: false,
    };
    let prev = a.previous_on(grid);
    if let Some(prev) = prev.filter(|p| a.ends_on_goal(p)) {
        return outcome(prev.p.clone(), Some(prev.clone()), 0, None);
    }
    // From the previous plan first (it starts with the agent's velocity and clears the
    // obstacles), then from the straight nominal (Remark 3's spirit: another initial
    // profile when the first convexification has no solution).
    let alone = |start| {
        scp::plan_alone(
            grid, map, a.p0, a.v0, a.goal, s.v_max, s.u_max, start, s.scp,
        )
    };
    let res = match prev {
        Some(p) => alone(Some(&p.p)).or_else(|_| alone(None)),
        None => alone(None),
    };
    match res {
        Ok(out) => outcome(out.plan.p.clone(), Some(out.plan), out.solves, None),
        Err(e) => match prev {
            Some(prev) => outcome(prev.p.clone(), Some(prev.clone()), 1, Some(e)),
            None => outcome(
                scp::initial_nominal(grid, map, a.p0, a.goal)
                    .unwrap_or_else(|_| vec![a.p0; grid.steps() + 1]),
                None,
                1,
                Some(e),
            ),
        },
    }
}

/// What an agent ends a round with when the iteration bound stopped it with a plan that
/// does not keep r_col from its more important neighbours: its previous plan when that one
/// does (the safe fallback), else the unsafe plan. Returns true when it fell back.
///
/// When the horizon reaches t_f the previous plan must also end on this round's goal: a
/// goal changed by this round's position allocation may now be another agent's, and the
/// horizon's check would not see the two meet there at t_f from the other's side.
pub fn fall_back(
    grid: &Grid,
    s: &Settings,
    a: &AgentInput,
    out: &mut AgentOutcome,
    higher: &[&[Vec2]],
) -> bool {
    let safe = |p: &[Vec2]| {
        higher
            .iter()
            .all(|o| min_separation(&[p, o], grid.inner) >= s.r_col)
    };
    if safe(&out.nominal) {
        return false;
    }
    let on_goal = |p: &Plan| grid.inner < grid.steps() || a.ends_on_goal(p);
    match a.previous_on(grid) {
        Some(prev) if on_goal(prev) && safe(&prev.p) => {
            out.nominal = prev.p.clone();
            out.plan = Some(prev.clone());
            out.fell_back = true;
            true
        }
        _ => false,
    }
}

/// Largest distance between two nominals over the states inside the horizon.
pub fn change(grid: &Grid, a: &[Vec2], b: &[Vec2]) -> f64 {
    a.iter()
        .zip(b)
        .take(grid.inner + 1)
        .map(|(x, y)| dist(*x, *y))
        .fold(0.0, f64::max)
}

/// Avoidance radius at state k: r_col plus the margin that keeps the straight steps around
/// state k clear.
pub fn radius(grid: &Grid, s: &Settings, k: usize) -> f64 {
    // Only the steps inside the horizon are flown before the next plan.
    let next = if k < grid.inner { grid.dt[k] } else { 0.0 };
    let h = grid.dt[k - 1].max(next);
    s.r_col + segment_margin(s.r_col, 2.0 * s.v_max * h)
}

/// One iteration k ≥ 1 of one agent (see the module docs): Problem 6 about `own` with the
/// obstacles and the avoidance of the `higher` neighbours' nominals.
pub fn iterate(
    grid: &Grid,
    map: &ObstacleMap,
    a: &AgentInput,
    own: &[Vec2],
    higher: &[&[Vec2]],
    s: &Settings,
) -> Result<Plan, SolveError> {
    let solve_about = |reference: &[Vec2]| {
        let mut planes = obstacle_planes(grid, reference, map.circles(), s.v_max);
        let soft_from = planes.len();
        for other in higher {
            planes.extend(pair_planes(own, other, grid.inner, |k| radius(grid, s, k)));
        }
        convex::solve(&Problem {
            grid,
            p0: a.p0,
            v0: a.v0,
            goal: a.goal,
            v_max: s.v_max,
            u_max: s.u_max,
            half_planes: &planes,
            rho: s.scp.rho,
            slack_weight: Some(s.slack_weight),
            soft_from,
            proximal: Some((own, s.proximal)),
        })
    };
    match solve_about(own) {
        // The obstacles' half-planes (Eq. 38) hold the plan on the side of each obstacle
        // its nominal is on at each step; a nominal that is behind in time (a slower
        // restart, a neighbour's detour) can put that side out of reach by t_f. Then the
        // obstacles are linearised about the previous plan, which flew outside them.
        Err(SolveError::Infeasible(_)) if a.previous_on(grid).is_some() => {
            let prev = a.previous_on(grid).expect("checked");
            solve_about(&prev.p)
        }
        r => r,
    }
}

/// The stopping test after an iteration (see the module docs).
pub fn settles(grid: &Grid, s: &Settings, change: f64, own: &[Vec2], higher: &[&[Vec2]]) -> bool {
    change < s.scp.eps
        && higher
            .iter()
            .all(|o| min_separation(&[own, o], grid.inner) >= s.r_col)
}

/// Restarts of a stuck agent per round (see [`step`]).
pub const MAX_RESTARTS: u32 = 2;
/// Time scale of the slower nominal inside the horizon.
pub const SLOWER: f64 = 0.5;

/// Bookkeeping of one agent's iterations in a round.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Track {
    /// The iteration at which every more important neighbour had stopped (or the last
    /// restart).
    pub higher_done_at: Option<u32>,
    pub restarts: u32,
}

/// `nominal` flown slower: the state at time t takes the position the nominal had at
/// τ(t) = t0 + SLOWER·(t − t0) up to the horizon's end (or the middle of the plan when the
/// horizon reaches t_f), then catches up linearly so that it still ends on the goal at t_f.
/// Remark 3's "slower initial velocity profile": it lets more important agents pass first.
pub fn slower(grid: &Grid, nominal: &[Vec2]) -> Vec<Vec2> {
    let times = grid.times();
    let (t0, t_end) = (times[0], *times.last().expect("states"));
    let knee = if grid.inner < grid.steps() {
        times[grid.inner]
    } else {
        t0 + 0.5 * (t_end - t0)
    };
    let tk = t0 + SLOWER * (knee - t0);
    let warp = |t: f64| {
        if t <= knee {
            t0 + SLOWER * (t - t0)
        } else {
            tk + (t - knee) * (t_end - tk) / (t_end - knee)
        }
    };
    let at = |tau: f64| {
        let m = times
            .partition_point(|&x| x <= tau)
            .clamp(1, times.len() - 1);
        let (ta, tb) = (times[m - 1], times[m]);
        let f = if tb > ta {
            ((tau - ta) / (tb - ta)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (a, b) = (nominal[m - 1], nominal[m]);
        [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
    };
    times.iter().map(|&t| at(warp(t))).collect()
}

/// Iteration k ≥ 1 of one agent and what follows it, shared by both drivers: solve, then
/// stop (settled, or at a bound, with [`fall_back`]), restart from a [`slower`] nominal when
/// stuck (every more important neighbour stopped, the nominal no longer moves, yet it does
/// not keep r_col from them), or go on. Returns true when the agent stopped.
#[allow(clippy::too_many_arguments)]
pub fn step(
    grid: &Grid,
    map: &ObstacleMap,
    a: &AgentInput,
    s: &Settings,
    k: u32,
    higher: &[&[Vec2]],
    all_last: bool,
    out: &mut AgentOutcome,
    track: &mut Track,
) -> bool {
    let res = iterate(grid, map, a, &out.nominal, higher, s);
    out.iters = k;
    out.solves += 1;
    let delta = match res {
        Ok(plan) => {
            let d = change(grid, &plan.p, &out.nominal);
            out.nominal = plan.p.clone();
            out.plan = Some(plan);
            out.error = None;
            d
        }
        Err(e) => {
            out.error = Some(e);
            0.0
        }
    };
    if all_last && track.higher_done_at.is_none() {
        track.higher_done_at = Some(k);
    }
    let settled = all_last && out.plan.is_some() && settles(grid, s, delta, &out.nominal, higher);
    if settled {
        out.settled = true;
        return true;
    }
    let stuck = all_last && delta < s.scp.eps;
    if stuck && track.restarts < MAX_RESTARTS {
        track.restarts += 1;
        track.higher_done_at = Some(k);
        out.nominal = slower(grid, &out.nominal);
        return false;
    }
    let bound = k >= s.max_total || track.higher_done_at.is_some_and(|h| k - h >= s.max_iters);
    if bound {
        if tracing::enabled!(tracing::Level::DEBUG) {
            let (worst, at) = higher
                .iter()
                .enumerate()
                .map(|(q, o)| (min_separation(&[&out.nominal, o], grid.inner), q))
                .fold((f64::INFINITY, 0), |b, x| if x.0 < b.0 { x } else { b });
            tracing::debug!(
                k,
                delta,
                worst,
                neighbour = at,
                restarts = track.restarts,
                violation = out.plan.as_ref().map(|p| p.max_violation),
                "planning stopped by the bound"
            );
        }
        out.settled = false;
        fall_back(grid, s, a, out, higher);
        return true;
    }
    false
}

/// One agent's result of a round.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentOutcome {
    /// The last solved plan; `None` when no solve succeeded (see `error`).
    pub plan: Option<Plan>,
    /// The nominal the agent ended with (its neighbours avoided this one).
    pub nominal: Vec<Vec2>,
    /// The last iteration made (0: none after the start).
    pub iters: u32,
    pub solves: u32,
    /// Stopped by the test, not by the bound.
    pub settled: bool,
    /// The last solve error, if any (the agent kept its previous nominal, Alg. 3 lines 7–12).
    pub error: Option<SolveError>,
    /// Stopped by the bound without a safe plan and took its previous plan ([`fall_back`]).
    pub fell_back: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub agents: Vec<AgentOutcome>,
    /// Largest iteration of any agent.
    pub rounds: u32,
    /// Every agent settled.
    pub converged: bool,
    /// Smallest distance between two final nominals over the horizon's samples and steps.
    pub min_separation: f64,
}

/// Smallest distance between any two trajectories over states 0..=`upto`, including the
/// straight steps between samples.
pub fn min_separation(paths: &[&[Vec2]], upto: usize) -> f64 {
    let t: Vec<super::check::Sampled> = paths
        .iter()
        .map(|p| super::check::Sampled { p, v: &[], u: &[] })
        .collect();
    super::check::check(&t, &[], upto).min_separation
}

/// Linearised avoidance (Eq. 37) of one neighbour's nominal `other` by an agent whose
/// nominal is `own`, at states 1..=`upto`: n_k·(p_k − p̄ˡ_k) ≥ r(k).
///
/// Any unit normal n_k gives a convex restriction of ‖p_k − p̄ˡ_k‖ ≥ r(k), so the choice only
/// affects feasibility, not safety. Eq. 37 takes n_k along p̄ⁱ_k − p̄ˡ_k; where the two
/// nominals come closer than r(k) that direction is unreliable (it flips sign across a
/// crossing, NOTES.md) and the normal of the previous state is held instead: the passing side
/// the pair had where it was still apart. State 0 is the measured start, where agents are
/// apart (measured on jamming-50: Eq. 37's normal at every state, even only as a restart
/// variant, left more conflicts). Steps where the nominals are farther than `r(k) + PRUNE`
/// apart are left out.
pub fn pair_planes(
    own: &[Vec2],
    other: &[Vec2],
    upto: usize,
    r: impl Fn(usize) -> f64,
) -> Vec<HalfPlane> {
    let mut out = Vec::new();
    let dir = |a: Vec2, b: Vec2| {
        let d = [a[0] - b[0], a[1] - b[1]];
        let len = crate::geometry::norm(d);
        (len, [d[0] / len.max(1e-12), d[1] / len.max(1e-12)])
    };
    let (Some(&a0), Some(&b0)) = (own.first(), other.first()) else {
        return out;
    };
    let (len0, mut normal) = dir(a0, b0);
    if len0 < 1e-9 {
        return out;
    }
    for (k, (&a, &c)) in own.iter().zip(other).enumerate().take(upto + 1).skip(1) {
        let (len, n) = dir(a, c);
        let rk = r(k);
        if len >= rk {
            normal = n;
        }
        if len > rk + PRUNE {
            continue;
        }
        out.push(HalfPlane {
            step: k,
            normal,
            offset: rk + normal[0] * c[0] + normal[1] * c[1],
        });
    }
    out
}

/// Pairs farther apart than the avoidance radius plus this (m) at a nominal state get no
/// constraint at that state.
pub const PRUNE: f64 = 60.0;

/// The sequential reference: every agent's iterations in importance order (see the module
/// docs).
pub fn plan_swarm(grid: &Grid, map: &ObstacleMap, agents: &[AgentInput], s: Settings) -> Outcome {
    let n = agents.len();
    let mut out: Vec<AgentOutcome> = Vec::with_capacity(n);
    let mut done = vec![false; n];
    for (i, a) in agents.iter().enumerate() {
        let z = iteration_zero(grid, map, a, &s);
        done[i] = z.error.is_some();
        out.push(z);
    }
    let keys: Vec<Key> = (0..n)
        .map(|i| {
            (
                rank(grid, &out[i].nominal, &s),
                agents[i].importance,
                i as u32,
            )
        })
        .collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| keys[i]);
    let higher: Vec<Vec<usize>> = (0..n)
        .map(|i| {
            (0..n)
                .filter(|&l| is_higher((keys[i], agents[i].p0), (keys[l], agents[l].p0), s.r_comm))
                .collect()
        })
        .collect();
    let mut tracks = vec![Track::default(); n];
    let mut k = 0;
    while done.iter().any(|d| !d) {
        k += 1;
        for &i in &order {
            if done[i] {
                continue;
            }
            let others: Vec<&[Vec2]> = higher[i]
                .iter()
                .map(|&l| out[l].nominal.as_slice())
                .collect();
            let all_last = higher[i].iter().all(|&l| done[l]);
            let others: Vec<Vec<Vec2>> = others.iter().map(|o| o.to_vec()).collect();
            let views: Vec<&[Vec2]> = others.iter().map(Vec::as_slice).collect();
            done[i] = step(
                grid,
                map,
                &agents[i],
                &s,
                k,
                &views,
                all_last,
                &mut out[i],
                &mut tracks[i],
            );
        }
    }
    let paths: Vec<&[Vec2]> = out.iter().map(|o| o.nominal.as_slice()).collect();
    let min_sep = min_separation(&paths, grid.inner);
    Outcome {
        converged: out.iter().all(|o| o.settled),
        rounds: k,
        agents: out,
        min_separation: min_sep,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_agents_swap_sides_head_on() {
        let g = Grid::new(0.0, 60.0, 60.0, 1.0, 10.0);
        let map = ObstacleMap::new(&[]);
        let agents = [
            AgentInput {
                importance: 0,
                p0: [0.0, 0.0],
                v0: [0.0, 0.0],
                goal: [400.0, 0.0],
                previous: None,
            },
            AgentInput {
                importance: 1,
                p0: [400.0, 2.0],
                v0: [0.0, 0.0],
                goal: [0.0, 2.0],
                previous: None,
            },
        ];
        let out = plan_swarm(&g, &map, &agents, super::tests_settings());
        assert!(
            out.converged,
            "{} rounds, separation {}",
            out.rounds, out.min_separation
        );
        assert!(out.min_separation >= 15.0, "{}", out.min_separation);
        for (a, o) in agents.iter().zip(&out.agents) {
            let p = o.plan.as_ref().expect("a plan");
            assert!(dist(*p.p.last().unwrap(), a.goal) < 1e-4);
        }
    }
}

#[cfg(test)]
mod behind {
    use super::*;
    use crate::geometry::Circle;

    /// An agent that must pass an obstacle at nearly full speed, with a nominal that lags
    /// behind its previous plan (a slower restart): the obstacle's half-planes about the
    /// lagging nominal put the obstacle's far side out of reach in time, so that problem is
    /// infeasible; linearised about the previous plan instead, the iteration succeeds.
    #[test]
    fn a_lagging_nominal_falls_back_to_the_previous_plan_for_obstacles() {
        let g = Grid::new(0.0, 40.0, 40.0, 1.0, 10.0);
        let map = ObstacleMap::new(&[Circle {
            center: [150.0, 0.0],
            radius: 40.0,
        }]);
        let s = super::tests_settings();
        let (p0, goal) = ([0.0, 0.0], [330.0, 0.0]);
        let prev = scp::plan_alone(&g, &map, p0, [0.0, 0.0], goal, 10.0, 3.0, None, s.scp)
            .expect("a plan around the obstacle")
            .plan;
        let a = AgentInput {
            importance: 0,
            p0,
            v0: [0.0, 0.0],
            goal,
            previous: Some(prev.clone()),
        };
        let lagging = slower(&g, &prev.p);
        let planes = obstacle_planes(&g, &lagging, map.circles(), s.v_max);
        let direct = convex::solve(&Problem {
            grid: &g,
            p0,
            v0: [0.0, 0.0],
            goal,
            v_max: s.v_max,
            u_max: s.u_max,
            half_planes: &planes,
            rho: s.scp.rho,
            slack_weight: Some(s.slack_weight),
            soft_from: planes.len(),
            proximal: Some((&lagging, s.proximal)),
        });
        assert!(
            matches!(direct, Err(SolveError::Infeasible(_))),
            "{:?}",
            direct.map(|p| p.length)
        );
        let plan = iterate(&g, &map, &a, &lagging, &[], &s).expect("the fallback solves");
        assert!(scp::clearance(&plan.p, map.circles()) >= -1e-6);
        assert!(dist(*plan.p.last().unwrap(), goal) < 1e-4);
    }
}

#[cfg(test)]
mod crossing {
    use super::*;

    /// n agents on a circle of radius 200 m, each sent to the opposite point: every straight
    /// path crosses the centre at the same time.
    pub fn ring(n: usize) -> Vec<AgentInput> {
        (0..n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                let (c, s) = (a.cos(), a.sin());
                AgentInput {
                    importance: i as u32,
                    p0: [200.0 * c, 200.0 * s],
                    v0: [0.0, 0.0],
                    goal: [-200.0 * c, -200.0 * s],
                    previous: None,
                }
            })
            .collect()
    }

    /// Up to 8 agents whose straight paths all cross at one point at one time end
    /// separated.
    #[test]
    fn crossings_through_one_point() {
        let g = Grid::new(0.0, 60.0, 60.0, 1.0, 10.0);
        let map = ObstacleMap::new(&[]);
        for n in [3, 4, 6, 8] {
            let out = plan_swarm(&g, &map, &ring(n), super::tests_settings());
            assert!(
                out.converged,
                "{n} agents: {} rounds, separation {}",
                out.rounds, out.min_separation
            );
            assert!(out.min_separation >= 15.0);
            // The hard check of Eq. 54–57 (between samples too) on the whole plans.
            let t: Vec<super::super::check::Sampled> = out
                .agents
                .iter()
                .map(|o| o.plan.as_ref().expect("a plan"))
                .map(|p| super::super::check::Sampled {
                    p: &p.p,
                    v: &p.v,
                    u: &p.u,
                })
                .collect();
            let report = super::super::check::check(&t, &[], g.inner);
            assert!(
                report.holds(15.0, 10.0, 3.0, 1e-5),
                "{n} agents: {report:?}"
            );
        }
    }
}

/// States along the polyline through `via`, evenly spaced by index.
#[cfg(test)]
fn polyline(g: &Grid, via: &[Vec2]) -> Vec<Vec2> {
    let n = g.steps();
    let legs = (via.len() - 1) as f64;
    (0..=n)
        .map(|k| {
            let x = k as f64 / n as f64 * legs;
            let m = (x.floor() as usize).min(via.len() - 2);
            let f = x - m as f64;
            let (a, b) = (via[m], via[m + 1]);
            [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
        })
        .collect()
}

#[cfg(test)]
fn tests_settings() -> Settings {
    Settings {
        scp: scp::Settings {
            max_iters: 20,
            eps: 2.5,
            rho: scp::RHO,
        },
        r_col: 15.0,
        r_comm: 615.0,
        v_max: 10.0,
        u_max: 3.0,
        slack_weight: SLACK_WEIGHT,
        proximal: PROXIMAL,
        max_iters: 30,
        max_total: 120,
        urgent_slack: 0.0,
    }
}

#[cfg(test)]
mod precedence {
    use super::*;

    /// Agent 1 must cover 360 m in 40 s (slack 4 s); agent 0, more important, crosses its
    /// path at leisure (150 m, slack 25 s), at the same place and time.
    fn pair() -> [AgentInput; 2] {
        [
            AgentInput {
                importance: 0,
                p0: [180.0, -75.0],
                v0: [0.0, 0.0],
                goal: [180.0, 75.0],
                previous: None,
            },
            AgentInput {
                importance: 1,
                p0: [0.0, 0.0],
                v0: [0.0, 0.0],
                goal: [360.0, 0.0],
                previous: None,
            },
        ]
    }

    #[test]
    fn the_rank_is_the_slack_in_seconds_below_the_threshold() {
        let g = Grid::new(0.0, 40.0, 40.0, 1.0, 10.0);
        let mut s = super::tests_settings();
        s.urgent_slack = 20.0;
        let line = |g: &Grid, a: Vec2, b: Vec2| polyline(g, &[a, b]);
        let short = line(&g, [0.0, 0.0], [150.0, 0.0]);
        assert_eq!(rank(&g, &line(&g, [0.0, 0.0], [360.0, 0.0]), &s), 4);
        assert_eq!(rank(&g, &line(&g, [0.0, 0.0], [410.0, 0.0]), &s), -1);
        assert_eq!(rank(&g, &short, &s), RELAXED);
        // With 20 s left the bar is half of that: 10 s.
        let g = Grid::new(0.0, 20.0, 20.0, 1.0, 10.0);
        assert_eq!(rank(&g, &line(&g, [0.0, 0.0], [150.0, 0.0]), &s), 5);
        assert_eq!(rank(&g, &line(&g, [0.0, 0.0], [100.0, 0.0]), &s), RELAXED);
        s.urgent_slack = 0.0;
        assert_eq!(rank(&g, &line(&g, [0.0, 0.0], [410.0, 0.0]), &s), RELAXED);
    }

    /// With the precedence the time-critical agent flies its plan among obstacles alone and
    /// the relaxed one gives way; ordered by importance alone, the time-critical one has to.
    #[test]
    fn a_time_critical_agent_takes_precedence() {
        let g = Grid::new(0.0, 40.0, 40.0, 1.0, 10.0);
        let map = ObstacleMap::new(&[]);
        let agents = pair();
        let mut s = super::tests_settings();
        let alone: Vec<Vec<Vec2>> = agents
            .iter()
            .map(|a| iteration_zero(&g, &map, a, &s).nominal)
            .collect();
        // The straight plans meet: someone has to give way.
        assert!(min_separation(&[&alone[0], &alone[1]], g.inner) < s.r_col);
        for (urgent, yields) in [(20.0, 0), (0.0, 1)] {
            s.urgent_slack = urgent;
            let out = plan_swarm(&g, &map, &agents, s);
            assert!(out.converged, "urgent_slack {urgent}");
            assert!(out.min_separation >= s.r_col, "urgent_slack {urgent}");
            let keeps = 1 - yields;
            assert!(
                change(&g, &out.agents[keeps].nominal, &alone[keeps]) < 0.5,
                "urgent_slack {urgent}: agent {keeps} should fly its plan alone"
            );
            assert!(
                change(&g, &out.agents[yields].nominal, &alone[yields]) > 10.0,
                "urgent_slack {urgent}: agent {yields} should give way"
            );
        }
    }
}

#[cfg(test)]
mod fallback {
    use super::*;

    fn plan(p: Vec<Vec2>) -> Plan {
        let n = p.len();
        Plan {
            t: Vec::new(),
            p,
            v: vec![[0.0, 0.0]; n],
            u: vec![[0.0, 0.0]; n - 1],
            length: 0.0,
            max_violation: 0.0,
            iterations: 0,
            reduced_accuracy: false,
        }
    }

    /// The last plan runs into a more important neighbour hovering at (20, 5); the previous
    /// plan keeps clear of it. It is taken when the horizon ends before t_f, or when it ends
    /// on the round's goal; not when the horizon reaches t_f and it ends elsewhere (maybe
    /// another agent's goal now).
    #[test]
    fn the_previous_plan_is_a_fallback_only_if_it_ends_on_the_goal_at_t_f() {
        let s = super::tests_settings();
        let goal = [100.0, 0.0];
        for (t_h, prev_end, falls_back) in [
            (20.0, goal, true),
            (20.0, [100.0, -40.0], true),
            (40.0, goal, true),
            (40.0, [100.0, -40.0], false),
        ] {
            let g = Grid::new(0.0, 40.0, t_h, 1.0, 10.0);
            let higher = vec![[20.0, 5.0]; g.steps() + 1];
            let last = polyline(&g, &[[0.0, 0.0], goal]);
            let prev = polyline(&g, &[[0.0, 0.0], [40.0, -40.0], prev_end]);
            assert!(min_separation(&[&last, &higher], g.inner) < s.r_col);
            assert!(min_separation(&[&prev, &higher], g.inner) >= s.r_col);
            let a = AgentInput {
                importance: 1,
                p0: [0.0, 0.0],
                v0: [0.0, 0.0],
                goal,
                previous: Some(plan(prev)),
            };
            let mut out = AgentOutcome {
                plan: Some(plan(last.clone())),
                nominal: last,
                iters: 30,
                solves: 30,
                settled: false,
                error: None,
                fell_back: false,
            };
            let got = fall_back(&g, &s, &a, &mut out, &[&higher]);
            assert_eq!(got, falls_back, "t_h {t_h}, previous ends at {prev_end:?}");
            assert_eq!(out.fell_back, falls_back);
        }
    }
}
