//! Sequential convex programming for one agent among obstacles: Algorithm 3, line 1 ("the
//! solution to Problem 6 without (37)"), which every agent computes before the neighbours'
//! constraints enter.
//!
//! Starting from the shortest obstacle-avoiding path (tangents and arcs, [`crate::geometry`])
//! flown at constant speed, each iteration linearises every obstacle about the current
//! nominal (Eq. 38), solves the convex problem ([`super::convex`]) and takes the solution as
//! the next nominal, until no state moves more than ε_SCP or the iteration bound is hit.
//!
//! **Between samples.** Eq. 38 holds at the samples only; a straight step of length L can cut
//! a disc of radius R whose samples keep R + m only if m ≥ √(R² + (L/2)²) − R. Each
//! half-plane uses that margin with L = V_max·Δt of the adjacent steps, so every straight
//! segment keeps R (checked by [`clearance`]).

use super::convex::{self, HalfPlane, Plan, Problem, SolveError};
use super::grid::Grid;
use crate::geometry::{dist, Circle, ObstacleMap, Vec2};

/// Tunables of the SCP loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    pub max_iters: u32,
    /// ε_SCP: convergence when no state moved more than this between iterations, m.
    pub eps: f64,
    /// ρ of the control regulariser.
    pub rho: f64,
}

/// ρ of the control regulariser that lets SCP settle (NOTES.md: 0.01–0.1 converged in a few
/// iterations at +0.02 % path length).
pub const RHO: f64 = 0.05;

impl Settings {
    /// A scenario's ε_SCP with the default regulariser and at most 30 iterations.
    pub fn for_scenario(s: &crate::mission::Scenario) -> Settings {
        Settings {
            max_iters: 30,
            eps: s.algorithm.eps_scp,
            rho: RHO,
        }
    }
}

/// The outcome of the loop.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub plan: Plan,
    /// Convex solves made.
    pub solves: u32,
    /// Whether the last change was below ε_SCP (else the bound was hit).
    pub converged: bool,
}

/// Positions along the shortest obstacle-avoiding path from `p0` to `goal`, at constant
/// speed over the grid's times.
pub fn initial_nominal(
    grid: &Grid,
    map: &ObstacleMap,
    p0: Vec2,
    goal: Vec2,
) -> Result<Vec<Vec2>, crate::geometry::PathError> {
    let (_, poly) = map.shortest_path(p0, goal)?;
    let cum: Vec<f64> = std::iter::once(0.0)
        .chain(poly.windows(2).scan(0.0, |s, w| {
            *s += dist(w[0], w[1]);
            Some(*s)
        }))
        .collect();
    let total = *cum.last().unwrap_or(&0.0);
    let times = grid.times();
    let (t0, t1) = (times[0], *times.last().unwrap_or(&times[0]));
    Ok(times
        .iter()
        .map(|&t| {
            let s = if t1 > t0 {
                total * (t - t0) / (t1 - t0)
            } else {
                total
            };
            let seg = cum
                .partition_point(|&c| c < s)
                .clamp(1, poly.len().max(2) - 1);
            let (a, b) = (poly[seg - 1], poly[seg.min(poly.len() - 1)]);
            let len = cum[seg] - cum[seg - 1];
            let f = if len > 0.0 {
                ((s - cum[seg - 1]) / len).clamp(0.0, 1.0)
            } else {
                0.0
            };
            [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
        })
        .collect())
}

/// Margin that keeps straight steps of length up to `l` outside radius `r` when the samples
/// keep r + margin.
pub fn segment_margin(r: f64, l: f64) -> f64 {
    (r * r + 0.25 * l * l).sqrt() - r
}

/// Half-planes of every obstacle near the nominal (Eq. 38), with the between-samples margin.
pub fn obstacle_planes(
    grid: &Grid,
    nominal: &[Vec2],
    obstacles: &[Circle],
    v_max: f64,
) -> Vec<HalfPlane> {
    let mut out = Vec::new();
    for (k, &pk) in nominal.iter().enumerate().skip(1) {
        let h_prev = grid.dt[k - 1];
        let h_next = grid.dt.get(k).copied().unwrap_or(h_prev);
        let l = v_max * h_prev.max(h_next);
        for o in obstacles {
            let r = o.radius + segment_margin(o.radius, l);
            // Only obstacles the step could reach; farther ones cannot be active.
            if dist(pk, o.center) < r + 2.0 * l {
                out.extend(HalfPlane::keep_out(k, pk, o.center, r));
            }
        }
    }
    out
}

/// Smallest distance of the plan's samples and straight segments to each obstacle's edge
/// (negative: inside).
pub fn clearance(p: &[Vec2], obstacles: &[Circle]) -> f64 {
    let t = super::check::Sampled { p, v: &[], u: &[] };
    super::check::check(&[t], obstacles, 0).min_obstacle_clearance
}

/// Algorithm 3, line 1 for one agent: SCP on Problem 6 with obstacles only, from the
/// nominal `start` (one position per state; e.g. the previous round's plan, which the agent
/// can follow from its current velocity) or, without one, from the shortest path flown at
/// constant speed.
#[allow(clippy::too_many_arguments)]
pub fn plan_alone(
    grid: &Grid,
    map: &ObstacleMap,
    p0: Vec2,
    v0: Vec2,
    goal: Vec2,
    v_max: f64,
    u_max: f64,
    start: Option<&[Vec2]>,
    s: Settings,
) -> Result<Outcome, SolveError> {
    let mut nominal = match start {
        Some(p) if p.len() == grid.steps() + 1 => p.to_vec(),
        _ => initial_nominal(grid, map, p0, goal)
            .map_err(|e| SolveError::Infeasible(e.to_string()))?,
    };
    let mut last: Option<Plan> = None;
    for it in 0..s.max_iters.max(1) {
        let planes = obstacle_planes(grid, &nominal, map.circles(), v_max);
        let plan = convex::solve(&Problem {
            grid,
            p0,
            v0,
            goal,
            v_max,
            u_max,
            half_planes: &planes,
            rho: s.rho,
            slack_weight: None,
            soft_from: 0,
            proximal: None,
        })?;
        let change = plan
            .p
            .iter()
            .zip(&nominal)
            .map(|(a, b)| dist(*a, *b))
            .fold(0.0, f64::max);
        nominal = plan.p.clone();
        let done = change < s.eps;
        last = Some(plan);
        if done {
            return Ok(Outcome {
                plan: last.take().expect("a plan"),
                solves: it + 1,
                converged: true,
            });
        }
    }
    Ok(Outcome {
        plan: last.expect("at least one solve"),
        solves: s.max_iters.max(1),
        converged: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::norm;

    const S: Settings = Settings {
        max_iters: 20,
        eps: 2.5,
        rho: RHO,
    };

    #[test]
    fn flies_around_an_obstacle_at_rest_on_the_goal() {
        let obstacles = [Circle {
            center: [300.0, 10.0],
            radius: 60.0,
        }];
        let map = ObstacleMap::new(&obstacles);
        let g = Grid::new(0.0, 180.0, 30.0, 1.0, 10.0);
        let out = plan_alone(
            &g,
            &map,
            [0.0, 0.0],
            [0.0, 0.0],
            [700.0, 0.0],
            10.0,
            3.0,
            None,
            S,
        )
        .unwrap();
        assert!(out.converged, "{} solves", out.solves);
        let p = &out.plan.p;
        assert!(
            clearance(p, &obstacles) >= -1e-6,
            "clearance {}",
            clearance(p, &obstacles)
        );
        assert!(dist(*p.last().unwrap(), [700.0, 0.0]) < 1e-4);
        assert!(norm(*out.plan.v.last().unwrap()) < 1e-5);
        for v in &out.plan.v {
            assert!(norm(*v) <= 10.0 + 1e-5);
        }
        for u in &out.plan.u {
            assert!(norm(*u) <= 3.0 + 1e-5);
        }
        // Close to the shortest obstacle-avoiding path.
        let best = map.path_length([0.0, 0.0], [700.0, 0.0]).unwrap();
        assert!(
            out.plan.length <= best * 1.02,
            "{} vs {best}",
            out.plan.length
        );
    }

    #[test]
    fn margins_keep_long_segments_outside() {
        // A chord of length l whose ends are r + m from the centre stays at least r away.
        for (r, l) in [(60.0, 100.0), (60.0, 10.0), (15.0, 30.0)] {
            let m = segment_margin(r, l);
            let half = l / 2.0;
            assert!(((r + m).powi(2) - half * half).sqrt() >= r - 1e-9);
        }
    }
}
