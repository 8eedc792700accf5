//! One convexified Problem 6 for one agent, as a second-order cone program solved with
//! Clarabel.
//!
//! Variables: the main branch's states x_k = (p_k, v_k), k = 0..K, and controls u_k; the
//! braking branch's states β_1..β_n and controls (from main state b, [`super::plan`]); the
//! path-length epigraph variables τ_k and the goal distance s.
//!
//! min Σ τ_k + W·s + ½ρ Σ‖u‖² (+ ½μ Σ‖p_k − p̄_k‖², + Σ cᵀ·point) subject to
//! - x_0 given (52); exact double-integrator steps (51, [`super::grid`]) on both branches;
//!   the main branch at rest at t_f and the braking branch at rest at its end;
//! - ‖p_{k+1} − p_k‖ ≤ τ_k, so Σ τ_k is the path length of Eq. 39; ‖p_K − p*‖ ≤ s: the goal
//!   of Eq. 53 as a cost of weight W (an exact penalty: it is met whenever the constraints
//!   allow), so the problem never becomes infeasible for want of time; and ‖p_e − p*‖ ≤ e
//!   at the arrival state e ([`Grid::arrival`], a step before t_f) with the same weight, so
//!   that agents plan to be on their goals a little before t_f and have that much to spare
//!   when their neighbours hold them up at the end;
//! - ‖u‖ ≤ U_max (56) and ‖v‖ ≤ V_max (57) at every state of both branches;
//! - half-planes n·point ≥ c on control points ([`Point`]): the linear safe corridor of
//!   Eq. 37 and 38 built by the caller ([`super::corridor`]).
//!
//! The control regulariser ρ is what lets SCP settle: with the pure path-length objective
//! the timing along the path is not unique and plans drift between iterations.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

pub use super::frame::{point_value, Branch, HalfPlane, Linear, Point};
use super::frame::{Frame, Layout};
use super::grid::{self, Grid};
use super::plan::{Plan, Stop};
use crate::geometry::{dist, norm, Vec2};

/// One convexified Problem 6.
#[derive(Debug, Clone)]
pub struct Problem<'a> {
    pub grid: &'a Grid,
    /// The grid's frame ([`Frame::new`] of `grid`).
    pub frame: &'a Frame,
    pub p0: Vec2,
    pub v0: Vec2,
    pub goal: Vec2,
    pub v_max: f64,
    pub u_max: f64,
    pub half_planes: &'a [HalfPlane],
    /// Half-planes that may be broken at `soft_weight` per metre (the guidance beyond the
    /// safe part keeps to the side of each obstacle its guide path takes).
    pub soft: &'a [HalfPlane],
    pub soft_weight: f64,
    pub linear: &'a [Linear],
    /// ρ of the control regulariser ½ρ Σ‖u‖² (both branches).
    pub rho: f64,
    /// W: cost per metre of distance from the goal at t_f.
    pub goal_weight: f64,
    /// Proximal term ½μ Σ_k ‖p_k − p̄_k‖² about main positions p̄ (one per state); `None`:
    /// off.
    pub proximal: Option<(&'a [Vec2], f64)>,
}

/// Why no plan came out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    #[error("the grid has no steps")]
    Empty,
    #[error("a half-plane refers to a state beyond the grid")]
    BadPoint,
    #[error("the convexified problem has no solution ({0})")]
    Infeasible(String),
    #[error("the solver failed: {0}")]
    Solver(String),
}

/// Solves one convexified Problem 6. The plan returned is re-integrated exactly from the
/// solver's controls (the dynamics hold to the last bit, the rests exactly: [`integrate`]);
/// the caller checks it against the half-planes and limits.
pub fn solve(pb: &Problem) -> Result<Plan, SolveError> {
    let (grid, frame) = (pb.grid, pb.frame);
    let var = frame.layout;
    if var != Layout::of(grid) {
        return Err(SolveError::BadPoint);
    }
    if var.k == 0 {
        return Err(SolveError::Empty);
    }
    let fits = |pt: &Point| {
        pt.state < var.states(pt.branch) && (!pt.mid || pt.state + 1 < var.states(pt.branch))
    };
    if !pb.half_planes.iter().chain(pb.soft).all(|h| fits(&h.point))
        || !pb.linear.iter().all(|l| fits(&l.point))
    {
        return Err(SolveError::BadPoint);
    }
    let n_soft = pb.soft.len();
    let n = var.len() + n_soft;
    let n_zero = frame.n_zero;
    let all: Vec<HalfPlane> = pb.half_planes.iter().chain(pb.soft).copied().collect();
    let n_hp = all.len();
    let m = n_zero + n_hp + n_soft + frame.n_soc_rows;
    let mut b = Vec::with_capacity(m);
    for d in 0..2 {
        b.push(pb.p0[d]);
        b.push(pb.v0[d]);
    }
    b.resize(n_zero, 0.0);
    b.extend(all.iter().map(|hp| -hp.offset));
    b.resize(b.len() + n_soft, 0.0);
    for _ in 0..var.k + var.n {
        b.extend_from_slice(&[pb.u_max, 0.0, 0.0]);
    }
    for _ in 0..var.k {
        b.extend_from_slice(&[0.0, 0.0, 0.0]);
    }
    for _ in 0..var.k + var.n {
        b.extend_from_slice(&[pb.v_max, 0.0, 0.0]);
    }
    b.extend_from_slice(&[0.0, -pb.goal[0], -pb.goal[1]]);
    b.extend_from_slice(&[0.0, -pb.goal[0], -pb.goal[1]]);
    debug_assert_eq!(b.len(), m);
    let a = frame.merge(grid, &all, n_soft);
    let mut q = vec![0.0; n];
    for k in 0..var.k {
        q[var.tau(k)] = 1.0;
    }
    q[var.goal()] = pb.goal_weight;
    for x in q.iter_mut().skip(var.len()) {
        *x = pb.soft_weight;
    }
    q[var.early()] = pb.goal_weight;
    for l in pb.linear {
        for d in 0..2 {
            for (c, x) in frame.point_entries(grid, l.point, d) {
                q[c] += l.coef[d] * x;
            }
        }
    }
    // ½ρ∫‖u‖²: each step's control weighted by its duration.
    let mut diag: Vec<usize> = (var.base_u()..var.base_t()).collect();
    // The braking branch is only a contingency: its controls weigh next to nothing (they
    // must not hold the main branch back from speed), enough to make them unique.
    let mut weights: Vec<f64> = (0..var.k)
        .map(|k| pb.rho * grid.dt[k])
        .chain((var.b..var.b + var.n).map(|k| 1e-3 * pb.rho * grid.dt[k]))
        .flat_map(|w| [w; 2])
        .collect();
    if let Some((nominal, mu)) = pb.proximal {
        for (k, pk) in nominal.iter().enumerate().take(var.k + 1).skip(1) {
            for d in 0..2 {
                diag.push(var.pos(k, d));
                weights.push(mu);
                q[var.pos(k, d)] -= mu * pk[d];
            }
        }
    }
    let p_mat = CscMatrix::new_from_triplets(n, n, diag.clone(), diag, weights);
    let mut cones = vec![SupportedConeT::ZeroConeT(n_zero)];
    if n_hp + n_soft > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(n_hp + n_soft));
    }
    cones.extend(std::iter::repeat_n(
        SupportedConeT::SecondOrderConeT(3),
        frame.socs(),
    ));
    // Clarabel's defaults. Without equilibration and with a looser iterative refinement a
    // solve is faster, but the agents' liveness moved with it (docs/planner.md, Speed).
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .build()
        .map_err(|e| SolveError::Solver(e.to_string()))?;
    let mut solver = DefaultSolver::new(&p_mat, &q, &a, &b, &cones, settings)
        .map_err(|e| SolveError::Solver(format!("{e:?}")))?;
    solver.solve();
    let status = solver.solution.status;
    let reduced_accuracy = match status {
        SolverStatus::Solved => false,
        SolverStatus::AlmostSolved => true,
        SolverStatus::PrimalInfeasible
        | SolverStatus::AlmostPrimalInfeasible
        | SolverStatus::InsufficientProgress => {
            return Err(SolveError::Infeasible(format!("{status:?}")))
        }
        other => return Err(SolveError::Solver(format!("{other:?}"))),
    };
    let x = &solver.solution.x;
    let u: Vec<Vec2> = (0..var.k)
        .map(|k| [x[var.ctl(k, 0)], x[var.ctl(k, 1)]])
        .collect();
    let bu: Vec<Vec2> = (0..var.n)
        .map(|j| [x[var.bctl(j, 0)], x[var.bctl(j, 1)]])
        .collect();
    let mut plan = integrate(grid, pb.p0, pb.v0, u, bu, false);
    plan.iterations = solver.solution.iterations;
    plan.reduced_accuracy = reduced_accuracy;
    Ok(plan)
}

/// The plan flown with controls `u` (main) and `bu` (braking branch) from (p0, v0), by the
/// exact steps of Eq. 51. Where a branch comes to rest for good up to the solver's rounding
/// (from some state on, every speed below 1e-6 m/s and every position within 1e-6 m of the
/// last), the control into that state is corrected to stop exactly and the rest is hovering:
/// branches end exactly at rest, and an agent that has arrived keeps exactly still.
/// With `hold` false only the last control of each branch is corrected (to end exactly at
/// rest, within 1e-4 m/s).
pub fn integrate(
    grid: &Grid,
    p0: Vec2,
    v0: Vec2,
    mut u: Vec<Vec2>,
    mut bu: Vec<Vec2>,
    hold: bool,
) -> Plan {
    let run = |p0: Vec2, v0: Vec2, u: &[Vec2], dt: &[f64]| {
        let mut p = vec![p0];
        let mut v = vec![v0];
        let (mut q, mut w) = (p0, v0);
        for (k, uk) in u.iter().enumerate() {
            (q, w) = grid::step(q, w, *uk, dt[k]);
            p.push(q);
            v.push(w);
        }
        (p, v)
    };
    let settle = |p0: Vec2, v0: Vec2, u: &mut Vec<Vec2>, dt: &[f64]| {
        let (p, v) = run(p0, v0, u, dt);
        let last = p.len() - 1;
        let mut from = last;
        while hold && from > 0 && norm(v[from - 1]) < 1e-6 && dist(p[from - 1], p[last]) < 1e-6 {
            from -= 1;
        }
        if from > 0 && (from < last || norm(v[last]) < 1e-4) {
            // Stop exactly at state `from`, then hover.
            let h = dt[from - 1];
            u[from - 1] = [-v[from - 1][0] / h, -v[from - 1][1] / h];
            for x in u.iter_mut().skip(from) {
                *x = [0.0, 0.0];
            }
        }
        let (p, mut v) = run(p0, v0, u, dt);
        for x in v.iter_mut().skip(from.max(1)) {
            if norm(*x) < 1e-9 {
                *x = [0.0, 0.0];
            }
        }
        (p, v)
    };
    let (p, v) = settle(p0, v0, &mut u, &grid.dt);
    let stop = grid.stop_from().map(|b| {
        let (bp, bv) = settle(p[b], v[b], &mut bu, &grid.dt[b..grid.inner]);
        Stop {
            from: b,
            p: bp[1..].to_vec(),
            v: bv[1..].to_vec(),
            u: bu.clone(),
        }
    });
    Plan::new(grid.times(), p, v, u, stop, false)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem<'a>(grid: &'a Grid, goal: Vec2, hp: &'a [HalfPlane]) -> Problem<'a> {
        Problem {
            grid,
            // Tests only: one small frame per problem, kept for the test's life.
            frame: Box::leak(Box::new(Frame::new(grid))),
            p0: [0.0, 0.0],
            v0: [0.0, 0.0],
            goal,
            v_max: 10.0,
            u_max: 3.0,
            half_planes: hp,
            soft: &[],
            soft_weight: 0.0,
            linear: &[],
            rho: 0.05,
            goal_weight: 10.0,
            proximal: None,
        }
    }

    fn check_limits(grid: &Grid, plan: &Plan) {
        for k in 0..plan.v.len() {
            assert!(norm(plan.v[k]) <= 10.0 + 1e-5, "speed {}", norm(plan.v[k]));
        }
        for k in 0..plan.u.len() {
            assert!(
                norm(plan.u[k]) <= 3.0 + 1e-5,
                "acceleration {}",
                norm(plan.u[k])
            );
        }
        for k in 0..=grid.inner {
            assert!(norm(plan.safe_v(k)) <= 10.0 + 1e-5);
        }
        for k in 0..grid.inner {
            assert!(norm(plan.safe_u(k)) <= 3.0 + 1e-5);
        }
        assert!(plan.ends_at_rest(grid, 0.0));
    }

    #[test]
    fn straight_flight_reaches_the_goal_at_rest_and_can_stop() {
        let g = Grid::new(0.0, 180.0, 30.0, 1.0, 10.0).with_stop(4);
        let plan = solve(&problem(&g, [1200.0, 300.0], &[])).unwrap();
        let end = *plan.p.last().unwrap();
        assert!(dist(end, [1200.0, 300.0]) < 1e-3, "{end:?}");
        check_limits(&g, &plan);
        let straight = dist([0.0, 0.0], [1200.0, 300.0]);
        assert!(
            plan.length >= straight - 1e-3 && plan.length <= straight * 1.001,
            "{}",
            plan.length
        );
        // The braking branch leaves the main branch at b = 26 and is at rest at 30 s.
        let stop = plan.stop.as_ref().expect("a braking branch");
        assert_eq!(stop.from, 26);
        assert_eq!(stop.p.len(), 4);
        assert_eq!(plan.safe_p(26), plan.p[26]);
    }

    #[test]
    fn a_half_plane_forces_a_detour() {
        let g = Grid::new(0.0, 100.0, 30.0, 1.0, 10.0).with_stop(4);
        // y ≥ 20 at main state 40 s (coarse) and at the middle point of safe step 10.
        let hp = [
            HalfPlane {
                point: Point {
                    branch: Branch::Main,
                    state: 31,
                    mid: false,
                },
                normal: [0.0, 1.0],
                offset: 20.0,
                tolerance: 0.0,
            },
            HalfPlane {
                point: Point {
                    branch: Branch::Safe,
                    state: 10,
                    mid: true,
                },
                normal: [0.0, 1.0],
                offset: 5.0,
                tolerance: 0.0,
            },
        ];
        let plan = solve(&problem(&g, [600.0, 0.0], &hp)).unwrap();
        check_limits(&g, &plan);
        for h in &hp {
            let x = point_value(&g, &plan, h.point);
            assert!(h.normal[1] * x[1] >= h.offset - 1e-5, "{x:?}");
        }
        assert!(dist(*plan.p.last().unwrap(), [600.0, 0.0]) < 1e-3);
    }

    #[test]
    fn an_unreachable_goal_is_approached_not_infeasible() {
        let g = Grid::new(0.0, 60.0, 30.0, 1.0, 10.0).with_stop(4);
        let plan = solve(&problem(&g, [5000.0, 0.0], &[])).unwrap();
        check_limits(&g, &plan);
        let end = plan.p.last().unwrap()[0];
        assert!(end > 400.0 && end < 600.0, "{end}");
    }

    #[test]
    fn the_last_horizon_has_no_braking_branch() {
        let g = Grid::new(150.0, 180.0, 30.0, 1.0, 10.0).with_stop(4);
        assert_eq!(g.stop_from(), None);
        let plan = solve(&problem(&g, [100.0, 50.0], &[])).unwrap();
        assert!(plan.stop.is_none());
        check_limits(&g, &plan);
        assert!(dist(*plan.p.last().unwrap(), [100.0, 50.0]) < 1e-3);
    }
}
