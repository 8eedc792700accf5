//! One convexified Problem 6 for one agent, as a second-order cone program solved with
//! Clarabel.
//!
//! Variables: positions p_k and velocities v_k (k = 0..K), controls u_k and path-length
//! epigraph variables τ_k (k = 0..K−1), and one slack σ_h ≥ 0 per avoidance half-plane
//! when the constraints are soft.
//!
//! min Σ τ_k + ½ρ Σ ‖u_k‖² + w Σ σ_h  subject to
//! - x_0 given (52); exact double-integrator steps (51, see [`super::grid`]); x_K = [p*; 0]
//!   (53);
//! - ‖p_{k+1} − p_k‖ ≤ τ_k, so Σ τ_k is the path length of Eq. 39;
//! - ‖u_k‖ ≤ U_max (56), ‖v_k‖ ≤ V_max for k ≥ 1 (57);
//! - each half-plane n·p_k + σ_h ≥ c: the linearised avoidance of Eq. 37 (neighbours) and
//!   Eq. 38 (obstacles), built by the caller from nominal trajectories.
//!
//! The control regulariser ρ is what lets SCP settle: with the pure path-length objective
//! the timing along the path is not unique and nominals drift between iterations
//! (NOTES.md). Slacks, when enabled, keep every problem feasible and turn a conflict into a
//! measured violation ([`Plan::max_violation`]) that later iterations drive to zero; callers
//! must still check the result against the non-convex constraints.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use super::grid::Grid;
use crate::geometry::{norm, Vec2};

/// n · p_step ≥ offset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfPlane {
    pub step: usize,
    /// Unit normal.
    pub normal: Vec2,
    pub offset: f64,
}

impl HalfPlane {
    /// The linearisation of ‖p − c‖ ≥ r about the nominal point `nominal` (Eq. 37, 38):
    /// (p̄ − c)ᵀ(p − c) ≥ r‖p̄ − c‖, i.e. n·p ≥ r + n·c with n = (p̄ − c)/‖p̄ − c‖. `None` when
    /// the nominal point is at the centre (no direction to push).
    pub fn keep_out(step: usize, nominal: Vec2, center: Vec2, radius: f64) -> Option<HalfPlane> {
        let d = [nominal[0] - center[0], nominal[1] - center[1]];
        let len = norm(d);
        (len > 1e-9).then(|| {
            let n = [d[0] / len, d[1] / len];
            HalfPlane {
                step,
                normal: n,
                offset: radius + n[0] * center[0] + n[1] * center[1],
            }
        })
    }

    /// How far `p` violates the half-plane (0 when it holds).
    pub fn violation(&self, p: Vec2) -> f64 {
        (self.offset - self.normal[0] * p[0] - self.normal[1] * p[1]).max(0.0)
    }
}

/// One convexified Problem 6.
#[derive(Debug, Clone)]
pub struct Problem<'a> {
    pub grid: &'a Grid,
    pub p0: Vec2,
    pub v0: Vec2,
    pub goal: Vec2,
    pub v_max: f64,
    pub u_max: f64,
    pub half_planes: &'a [HalfPlane],
    /// ρ of the control regulariser ½ρ Σ‖u_k‖².
    pub rho: f64,
    /// Penalty per metre of violation of the half-planes from index `soft_from` on (the
    /// inter-agent ones; obstacles stay hard); `None`: every half-plane is hard.
    pub slack_weight: Option<f64>,
    pub soft_from: usize,
    /// Proximal term ½μ Σ_k ‖p_k − p̄_k‖² about the nominal positions p̄ (one per state), a
    /// soft trust region that damps the zig-zag of successive linearisations; `None`: off.
    pub proximal: Option<(&'a [Vec2], f64)>,
}

/// A solved plan.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Times of the states.
    pub t: Vec<f64>,
    pub p: Vec<Vec2>,
    pub v: Vec<Vec2>,
    /// Controls of the steps (one fewer than states).
    pub u: Vec<Vec2>,
    /// Σ ‖p_{k+1} − p_k‖ of the solution.
    pub length: f64,
    /// Largest half-plane violation of the solution (of the soft ones: the hard ones hold
    /// up to the solver's accuracy), m.
    pub max_violation: f64,
    /// Interior-point iterations.
    pub iterations: u32,
    /// True when Clarabel reported reduced accuracy (`AlmostSolved`).
    pub reduced_accuracy: bool,
}

/// Why no plan came out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    #[error("the grid has no steps")]
    Empty,
    #[error("a half-plane refers to step {0}, beyond the grid")]
    BadStep(usize),
    #[error("the convexified problem has no solution ({0})")]
    Infeasible(String),
    #[error("the solver failed: {0}")]
    Solver(String),
}

/// Triplets of a sparse matrix, assembled row by row.
#[derive(Default)]
struct Rows {
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
    b: Vec<f64>,
}

impl Rows {
    /// Appends the row Σ coef·x[col] with right-hand side `b` (the row of A x + s = b).
    fn push(&mut self, entries: &[(usize, f64)], b: f64) {
        let r = self.b.len();
        for &(c, x) in entries {
            if x != 0.0 {
                self.i.push(r);
                self.j.push(c);
                self.v.push(x);
            }
        }
        self.b.push(b);
    }
}

/// Solves one convexified Problem 6.
pub fn solve(pb: &Problem) -> Result<Plan, SolveError> {
    let k_steps = pb.grid.steps();
    if k_steps == 0 {
        return Err(SolveError::Empty);
    }
    if let Some(h) = pb.half_planes.iter().find(|h| h.step > k_steps) {
        return Err(SolveError::BadStep(h.step));
    }
    let soft_from = pb.soft_from.min(pb.half_planes.len());
    let n_h = if pb.slack_weight.is_some() {
        pb.half_planes.len() - soft_from
    } else {
        0
    };
    // Variable layout.
    let pos = |k: usize, d: usize| 4 * k + d;
    let vel = |k: usize, d: usize| 4 * k + 2 + d;
    let base_u = 4 * (k_steps + 1);
    let ctl = |k: usize, d: usize| base_u + 2 * k + d;
    let base_t = base_u + 2 * k_steps;
    let tau = |k: usize| base_t + k;
    let base_s = base_t + k_steps;
    let slack = |h: usize| base_s + h;
    let n = base_s + n_h;

    let mut rows = Rows::default();
    // Zero cone: initial state, dynamics, terminal state.
    for d in 0..2 {
        rows.push(&[(pos(0, d), 1.0)], pb.p0[d]);
        rows.push(&[(vel(0, d), 1.0)], pb.v0[d]);
    }
    for (k, &h) in pb.grid.dt.iter().enumerate() {
        for d in 0..2 {
            rows.push(
                &[
                    (pos(k + 1, d), 1.0),
                    (pos(k, d), -1.0),
                    (vel(k, d), -h),
                    (ctl(k, d), -0.5 * h * h),
                ],
                0.0,
            );
            rows.push(
                &[(vel(k + 1, d), 1.0), (vel(k, d), -1.0), (ctl(k, d), -h)],
                0.0,
            );
        }
    }
    for d in 0..2 {
        rows.push(&[(pos(k_steps, d), 1.0)], pb.goal[d]);
        rows.push(&[(vel(k_steps, d), 1.0)], 0.0);
    }
    let n_zero = rows.b.len();
    // Nonnegative cone: half-planes (s = n·p + σ − c ≥ 0) and σ ≥ 0.
    for (h, hp) in pb.half_planes.iter().enumerate() {
        let mut e = vec![
            (pos(hp.step, 0), -hp.normal[0]),
            (pos(hp.step, 1), -hp.normal[1]),
        ];
        if n_h > 0 && h >= soft_from {
            e.push((slack(h - soft_from), -1.0));
        }
        rows.push(&e, -hp.offset);
    }
    for h in 0..n_h {
        rows.push(&[(slack(h), -1.0)], 0.0);
    }
    let n_nonneg = rows.b.len() - n_zero;
    // Second-order cones, three rows each: (t, y) = b − A x.
    let mut socs = 0;
    for k in 0..k_steps {
        rows.push(&[], pb.u_max);
        rows.push(&[(ctl(k, 0), -1.0)], 0.0);
        rows.push(&[(ctl(k, 1), -1.0)], 0.0);
        rows.push(&[(tau(k), -1.0)], 0.0);
        rows.push(&[(pos(k + 1, 0), -1.0), (pos(k, 0), 1.0)], 0.0);
        rows.push(&[(pos(k + 1, 1), -1.0), (pos(k, 1), 1.0)], 0.0);
        socs += 2;
    }
    for k in 1..=k_steps {
        rows.push(&[], pb.v_max);
        rows.push(&[(vel(k, 0), -1.0)], 0.0);
        rows.push(&[(vel(k, 1), -1.0)], 0.0);
        socs += 1;
    }
    let m = rows.b.len();
    let a = CscMatrix::new_from_triplets(m, n, rows.i, rows.j, rows.v);
    let mut q = vec![0.0; n];
    for k in 0..k_steps {
        q[tau(k)] = 1.0;
    }
    if let Some(w) = pb.slack_weight {
        for h in 0..n_h {
            q[slack(h)] = w;
        }
    }
    let mut diag: Vec<usize> = (base_u..base_t).collect();
    let mut weights = vec![pb.rho; base_t - base_u];
    if let Some((nominal, mu)) = pb.proximal {
        for (k, pk) in nominal.iter().enumerate().take(k_steps + 1).skip(1) {
            for d in 0..2 {
                diag.push(pos(k, d));
                weights.push(mu);
                q[pos(k, d)] -= mu * pk[d];
            }
        }
    }
    let p_mat = CscMatrix::new_from_triplets(n, n, diag.clone(), diag, weights);
    let mut cones = vec![SupportedConeT::ZeroConeT(n_zero)];
    if n_nonneg > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(n_nonneg));
    }
    cones.extend(std::iter::repeat_n(
        SupportedConeT::SecondOrderConeT(3),
        socs,
    ));
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .build()
        .map_err(|e| SolveError::Solver(e.to_string()))?;
    let mut solver = DefaultSolver::new(&p_mat, &q, &a, &rows.b, &cones, settings)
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
    let p: Vec<Vec2> = (0..=k_steps)
        .map(|k| [x[pos(k, 0)], x[pos(k, 1)]])
        .collect();
    let v: Vec<Vec2> = (0..=k_steps)
        .map(|k| [x[vel(k, 0)], x[vel(k, 1)]])
        .collect();
    let u: Vec<Vec2> = (0..k_steps).map(|k| [x[ctl(k, 0)], x[ctl(k, 1)]]).collect();
    let length = p
        .windows(2)
        .map(|w| crate::geometry::dist(w[0], w[1]))
        .sum();
    let max_violation = pb
        .half_planes
        .iter()
        .map(|h| h.violation(p[h.step]))
        .fold(0.0, f64::max);
    Ok(Plan {
        t: pb.grid.times(),
        p,
        v,
        u,
        length,
        max_violation,
        iterations: solver.solution.iterations,
        reduced_accuracy,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::dist;

    fn problem<'a>(
        grid: &'a Grid,
        goal: Vec2,
        hp: &'a [HalfPlane],
        slack: Option<f64>,
    ) -> Problem<'a> {
        Problem {
            grid,
            p0: [0.0, 0.0],
            v0: [0.0, 0.0],
            goal,
            v_max: 10.0,
            u_max: 3.0,
            half_planes: hp,
            rho: super::super::scp::RHO,
            slack_weight: slack,
            soft_from: 0,
            proximal: None,
        }
    }

    fn check_limits(plan: &Plan) {
        for v in &plan.v {
            assert!(norm(*v) <= 10.0 + 1e-5, "speed {}", norm(*v));
        }
        for u in &plan.u {
            assert!(norm(*u) <= 3.0 + 1e-5, "acceleration {}", norm(*u));
        }
    }

    #[test]
    fn straight_flight_reaches_the_goal_at_rest() {
        let g = Grid::new(0.0, 180.0, 30.0, 1.0, 10.0);
        let plan = solve(&problem(&g, [1200.0, 300.0], &[], None)).unwrap();
        let end = *plan.p.last().unwrap();
        assert!(dist(end, [1200.0, 300.0]) < 1e-4);
        assert!(norm(*plan.v.last().unwrap()) < 1e-5);
        check_limits(&plan);
        let straight = dist([0.0, 0.0], [1200.0, 300.0]);
        assert!(
            plan.length >= straight - 1e-6 && plan.length <= straight * 1.001,
            "{}",
            plan.length
        );
    }

    #[test]
    fn a_half_plane_forces_a_detour() {
        let g = Grid::new(0.0, 180.0, 30.0, 1.0, 10.0);
        // Keep out of a disc of 60 m around (150, 0), linearised about a nominal above it.
        let hp: Vec<HalfPlane> = (10..=20)
            .filter_map(|k| HalfPlane::keep_out(k, [150.0, 40.0], [150.0, 0.0], 60.0))
            .collect();
        let plan = solve(&problem(&g, [600.0, 0.0], &hp, None)).unwrap();
        assert!(plan.max_violation < 1e-5);
        for h in &hp {
            assert!(h.normal[1] * plan.p[h.step][1] >= 60.0 - 1e-5);
        }
        check_limits(&plan);
        assert!(plan.length > 600.0);
    }

    #[test]
    fn unreachable_goal_is_infeasible() {
        let g = Grid::new(0.0, 180.0, 30.0, 1.0, 10.0);
        let e = solve(&problem(&g, [5000.0, 0.0], &[], None)).unwrap_err();
        assert!(matches!(e, SolveError::Infeasible(_)), "{e:?}");
    }

    #[test]
    fn slack_turns_a_conflict_into_a_measured_violation() {
        let g = Grid::new(0.0, 60.0, 30.0, 1.0, 10.0);
        // At step 15 both y ≥ 20 and y ≤ −20: impossible.
        let hp = [
            HalfPlane {
                step: 15,
                normal: [0.0, 1.0],
                offset: 20.0,
            },
            HalfPlane {
                step: 15,
                normal: [0.0, -1.0],
                offset: 20.0,
            },
        ];
        assert!(matches!(
            solve(&problem(&g, [100.0, 0.0], &hp, None)),
            Err(SolveError::Infeasible(_))
        ));
        let plan = solve(&problem(&g, [100.0, 0.0], &hp, Some(1e3))).unwrap();
        assert!(
            (plan.max_violation - 20.0).abs() < 1e-3,
            "{}",
            plan.max_violation
        );
    }
}
