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

/// Where each variable of a problem on a grid of `k` steps sits in x: positions and
/// velocities of the k + 1 states interleaved, then the controls and the τ of the steps,
/// then the slacks.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Layout {
    k: usize,
}

impl Layout {
    fn pos(self, k: usize, d: usize) -> usize {
        4 * k + d
    }
    fn vel(self, k: usize, d: usize) -> usize {
        4 * k + 2 + d
    }
    fn base_u(self) -> usize {
        4 * (self.k + 1)
    }
    fn ctl(self, k: usize, d: usize) -> usize {
        self.base_u() + 2 * k + d
    }
    fn base_t(self) -> usize {
        self.base_u() + 2 * self.k
    }
    fn tau(self, k: usize) -> usize {
        self.base_t() + k
    }
    /// The first slack: the number of variables without slacks.
    fn base_s(self) -> usize {
        self.base_t() + self.k
    }
    fn slack(self, h: usize) -> usize {
        self.base_s() + h
    }
}

/// The rows of Problem 6's constraint matrix that depend on the grid alone — initial
/// state, dynamics and terminal state (the zero cone), then ‖u_k‖ ≤ U_max, the path-length
/// epigraph ‖p_{k+1} − p_k‖ ≤ τ_k and ‖v_k‖ ≤ V_max (second-order cones) — in compressed
/// columns over the variables without slacks. Built once per grid ([`Grid::frame`]) and
/// shared by every solve on it; [`solve`] merges each problem's half-plane rows in between
/// the two blocks column by column, which gives the same matrix as assembling everything
/// from triplets, without sorting them for every solve. The numbers that change (start,
/// goal, limits) are in b, which is built per solve.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Zero-cone rows (rows 0..n_zero).
    pub n_zero: usize,
    /// Second-order-cone rows, numbered from n_zero here (shifted past the half-plane rows
    /// when merged).
    pub n_soc_rows: usize,
    /// Number of second-order cones (three rows each).
    pub socs: usize,
    layout: Layout,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    nzval: Vec<f64>,
}

impl Frame {
    /// The frame of a grid with steps `dt`.
    pub fn new(dt: &[f64]) -> Frame {
        let k_steps = dt.len();
        let var = Layout { k: k_steps };
        let (pos, vel, ctl, tau) = (
            |k, d| var.pos(k, d),
            |k, d| var.vel(k, d),
            |k, d| var.ctl(k, d),
            |k| var.tau(k),
        );
        let mut rows = Rows::default();
        for d in 0..2 {
            rows.push(&[(pos(0, d), 1.0)], 0.0);
            rows.push(&[(vel(0, d), 1.0)], 0.0);
        }
        for (k, &h) in dt.iter().enumerate() {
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
            rows.push(&[(pos(k_steps, d), 1.0)], 0.0);
            rows.push(&[(vel(k_steps, d), 1.0)], 0.0);
        }
        let n_zero = rows.b.len();
        let mut socs = 0;
        for k in 0..k_steps {
            rows.push(&[], 0.0);
            rows.push(&[(ctl(k, 0), -1.0)], 0.0);
            rows.push(&[(ctl(k, 1), -1.0)], 0.0);
            rows.push(&[(tau(k), -1.0)], 0.0);
            rows.push(&[(pos(k + 1, 0), -1.0), (pos(k, 0), 1.0)], 0.0);
            rows.push(&[(pos(k + 1, 1), -1.0), (pos(k, 1), 1.0)], 0.0);
            socs += 2;
        }
        for k in 1..=k_steps {
            rows.push(&[], 0.0);
            rows.push(&[(vel(k, 0), -1.0)], 0.0);
            rows.push(&[(vel(k, 1), -1.0)], 0.0);
            socs += 1;
        }
        let m = rows.b.len();
        let a = CscMatrix::new_from_triplets(m, var.base_s(), rows.i, rows.j, rows.v);
        Frame {
            n_zero,
            n_soc_rows: m - n_zero,
            socs,
            layout: var,
            colptr: a.colptr,
            rowval: a.rowval,
            nzval: a.nzval,
        }
    }
}

impl Frame {
    /// The whole constraint matrix A of a problem: the frame's zero-cone rows, then one row
    /// per half-plane (−n·p_step, and −σ for the soft ones from `soft_from` on when there
    /// are `n_h` slacks), one row −σ_h per slack, then the frame's cone rows; slack columns
    /// after the frame's columns.
    fn merge(&self, half_planes: &[HalfPlane], soft_from: usize, n_h: usize) -> CscMatrix<f64> {
        let var = self.layout;
        let base_s = var.base_s();
        let n_hp = half_planes.len();
        let n_nonneg = n_hp + n_h;
        let (m, n) = (self.n_zero + n_nonneg + self.n_soc_rows, base_s + n_h);
        // The half-planes' entries by column (positions only), in row order.
        let entry = |hp: &HalfPlane, d: usize| (var.pos(hp.step, d), -hp.normal[d]);
        let mut count = vec![0usize; base_s + 1];
        for hp in half_planes {
            for d in 0..2 {
                let (c, x) = entry(hp, d);
                if x != 0.0 {
                    count[c + 1] += 1;
                }
            }
        }
        for c in 0..base_s {
            count[c + 1] += count[c];
        }
        let mut hp_rows = vec![0usize; count[base_s]];
        let mut hp_vals = vec![0.0; count[base_s]];
        let mut fill = count.clone();
        for (h, hp) in half_planes.iter().enumerate() {
            for d in 0..2 {
                let (c, x) = entry(hp, d);
                if x != 0.0 {
                    hp_rows[fill[c]] = self.n_zero + h;
                    hp_vals[fill[c]] = x;
                    fill[c] += 1;
                }
            }
        }
        let nnz = self.rowval.len() + hp_rows.len() + 2 * n_h;
        let (mut colptr, mut rowval, mut nzval) = (
            Vec::with_capacity(n + 1),
            Vec::with_capacity(nnz),
            Vec::with_capacity(nnz),
        );
        colptr.push(0);
        for c in 0..base_s {
            let (start, end) = (self.colptr[c], self.colptr[c + 1]);
            let split = start + self.rowval[start..end].partition_point(|&r| r < self.n_zero);
            rowval.extend_from_slice(&self.rowval[start..split]);
            nzval.extend_from_slice(&self.nzval[start..split]);
            rowval.extend_from_slice(&hp_rows[count[c]..count[c + 1]]);
            nzval.extend_from_slice(&hp_vals[count[c]..count[c + 1]]);
            rowval.extend(self.rowval[split..end].iter().map(|r| r + n_nonneg));
            nzval.extend_from_slice(&self.nzval[split..end]);
            colptr.push(rowval.len());
        }
        for h in 0..n_h {
            rowval.extend_from_slice(&[self.n_zero + soft_from + h, self.n_zero + n_hp + h]);
            nzval.extend_from_slice(&[-1.0, -1.0]);
            colptr.push(rowval.len());
        }
        CscMatrix::new(m, n, colptr, rowval, nzval)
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
    let var = Layout { k: k_steps };
    let n = var.base_s() + n_h;

    // A: the grid's rows built once ([`Frame`]) with this problem's half-plane rows merged
    // in between its zero-cone and second-order-cone rows; b alongside, row for row.
    let frame = pb.grid.frame();
    let n_hp = pb.half_planes.len();
    let n_zero = frame.n_zero;
    let n_nonneg = n_hp + n_h;
    let m = n_zero + n_nonneg + frame.n_soc_rows;
    let mut b = Vec::with_capacity(m);
    // Zero cone: initial state, dynamics, terminal state (Frame::new's row order).
    for d in 0..2 {
        b.push(pb.p0[d]);
        b.push(pb.v0[d]);
    }
    b.resize(b.len() + 4 * k_steps, 0.0);
    for d in 0..2 {
        b.push(pb.goal[d]);
        b.push(0.0);
    }
    debug_assert_eq!(b.len(), n_zero);
    // Nonnegative cone: half-planes (s = n·p + σ − c ≥ 0) and σ ≥ 0.
    b.extend(pb.half_planes.iter().map(|hp| -hp.offset));
    b.resize(b.len() + n_h, 0.0);
    // Second-order cones, three rows each: (t, y) = b − A x.
    for _ in 0..k_steps {
        b.extend_from_slice(&[pb.u_max, 0.0, 0.0, 0.0, 0.0, 0.0]);
    }
    for _ in 1..=k_steps {
        b.extend_from_slice(&[pb.v_max, 0.0, 0.0]);
    }
    let socs = frame.socs;
    let a = frame.merge(pb.half_planes, soft_from, n_h);
    let mut q = vec![0.0; n];
    for k in 0..k_steps {
        q[var.tau(k)] = 1.0;
    }
    if let Some(w) = pb.slack_weight {
        for h in 0..n_h {
            q[var.slack(h)] = w;
        }
    }
    let mut diag: Vec<usize> = (var.base_u()..var.base_t()).collect();
    let mut weights = vec![pb.rho; var.base_t() - var.base_u()];
    if let Some((nominal, mu)) = pb.proximal {
        for (k, pk) in nominal.iter().enumerate().take(k_steps + 1).skip(1) {
            for d in 0..2 {
                diag.push(var.pos(k, d));
                weights.push(mu);
                q[var.pos(k, d)] -= mu * pk[d];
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
    let p: Vec<Vec2> = (0..=k_steps)
        .map(|k| [x[var.pos(k, 0)], x[var.pos(k, 1)]])
        .collect();
    let v: Vec<Vec2> = (0..=k_steps)
        .map(|k| [x[var.vel(k, 0)], x[var.vel(k, 1)]])
        .collect();
    let u: Vec<Vec2> = (0..k_steps)
        .map(|k| [x[var.ctl(k, 0)], x[var.ctl(k, 1)]])
        .collect();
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

#[cfg(test)]
mod frame {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// y = A x for a compressed-column A.
    fn product(a: &CscMatrix<f64>, x: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; a.m];
        for (c, xc) in x.iter().enumerate().take(a.n) {
            for k in a.colptr[c]..a.colptr[c + 1] {
                y[a.rowval[k]] += a.nzval[k] * xc;
            }
        }
        y
    }

    /// The merged matrix is the frame's rows with the half-plane and slack rows between
    /// its two blocks, entry for entry (checked through products with random vectors), and
    /// its columns are sorted by row with no explicit zeros.
    #[test]
    fn merged_rows_are_the_frame_and_the_half_planes() {
        let g = Grid::new(0.0, 60.0, 30.0, 1.0, 10.0);
        let frame = g.frame();
        let base_s = frame.layout.base_s();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut hps: Vec<HalfPlane> = (0..25)
            .map(|_| {
                let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                HalfPlane {
                    step: rng.random_range(1..=g.steps()),
                    normal: [a.cos(), a.sin()],
                    offset: rng.random_range(-50.0..50.0),
                }
            })
            .collect();
        // Axis-aligned normals: one component is exactly zero and gets no entry.
        hps.push(HalfPlane {
            step: 3,
            normal: [1.0, 0.0],
            offset: 1.0,
        });
        hps.push(HalfPlane {
            step: 3,
            normal: [0.0, -1.0],
            offset: 1.0,
        });
        for (soft_from, n_h) in [(0, 0), (10, hps.len() - 10), (0, hps.len())] {
            let a = frame.merge(&hps, soft_from, n_h);
            let alone = frame.merge(&[], 0, 0);
            assert_eq!((a.m, a.n), (alone.m + hps.len() + n_h, base_s + n_h));
            for c in 0..a.n {
                let rows = &a.rowval[a.colptr[c]..a.colptr[c + 1]];
                assert!(rows.windows(2).all(|w| w[0] < w[1]), "column {c}");
            }
            assert!(a.nzval.iter().all(|&v| v != 0.0));
            let x: Vec<f64> = (0..a.n).map(|_| rng.random_range(-1.0..1.0)).collect();
            let y = product(&a, &x);
            let y0 = product(&alone, &x[..base_s]);
            let (nz, nhp) = (frame.n_zero, hps.len());
            assert_eq!(&y[..nz], &y0[..nz]);
            for (h, hp) in hps.iter().enumerate() {
                let p = [
                    x[frame.layout.pos(hp.step, 0)],
                    x[frame.layout.pos(hp.step, 1)],
                ];
                let sigma = if n_h > 0 && h >= soft_from {
                    x[base_s + h - soft_from]
                } else {
                    0.0
                };
                let want = -hp.normal[0] * p[0] - hp.normal[1] * p[1] - sigma;
                assert!((y[nz + h] - want).abs() < 1e-12, "half-plane {h}");
            }
            for s in 0..n_h {
                assert_eq!(y[nz + nhp + s], -x[base_s + s]);
            }
            assert_eq!(&y[nz + nhp + n_h..], &y0[nz..]);
        }
    }
}
