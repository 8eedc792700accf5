//! The vocabulary of Problem 6 on a time grid, and the part of its SOCP that depends on the
//! grid alone: control points of a plan ([`Point`]) and the half-planes and linear costs on
//! them, where each variable sits in the solver's x, and the [`Frame`] — the rows of the
//! initial state, the dynamics, the rests and the cones, built once per grid and shared by
//! every solve on it ([`super::convex`] adds each problem's half-planes).

use clarabel::algebra::CscMatrix;

use super::grid::Grid;
use super::plan::Plan;
use crate::geometry::{dot, Vec2};

/// Which branch a control point belongs to: the main branch, or the safe part (main states
/// up to b, braking states after).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Branch {
    Main,
    Safe,
}

/// A control point of a plan: the position of state `state`, or (`mid`) the middle control
/// point p_k + (h_k/2)·v_k of the step from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Point {
    pub branch: Branch,
    pub state: usize,
    pub mid: bool,
}

/// n · point ≥ offset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfPlane {
    pub point: Point,
    /// Unit normal.
    pub normal: Vec2,
    pub offset: f64,
    /// How far below `offset` a solution may be and still be taken (m): the solver's
    /// rounding, never more than the plane's own margin over what safety needs
    /// ([`super::corridor`]).
    pub tolerance: f64,
}

impl HalfPlane {
    /// Whether `plan` keeps this plane, to its tolerance.
    pub fn holds(&self, grid: &Grid, plan: &Plan) -> bool {
        dot(self.normal, point_value(grid, plan, self.point)) >= self.offset - self.tolerance
    }
}

/// A linear cost coef · point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linear {
    pub point: Point,
    pub coef: Vec2,
}

/// Triplets of a sparse matrix, assembled row by row.
#[derive(Default)]
struct Rows {
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
    n: usize,
}

impl Rows {
    /// Appends the row Σ coef·x[col] (the row of A in A x + s = b).
    fn push(&mut self, entries: &[(usize, f64)]) {
        for &(c, x) in entries {
            if x != 0.0 {
                self.i.push(self.n);
                self.j.push(c);
                self.v.push(x);
            }
        }
        self.n += 1;
    }
}

/// Where each variable of a problem on a grid sits in x.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Layout {
    /// Main steps K.
    pub(super) k: usize,
    /// The stop point b and the braking steps n (0 without a braking branch).
    pub(super) b: usize,
    pub(super) n: usize,
    pub(super) inner: usize,
}

impl Layout {
    pub(super) fn of(grid: &Grid) -> Layout {
        let (b, n) = match grid.stop_from() {
            Some(b) => (b, grid.inner - b),
            None => (grid.inner, 0),
        };
        Layout {
            k: grid.steps(),
            b,
            n,
            inner: grid.inner,
        }
    }
    pub(super) fn pos(self, k: usize, d: usize) -> usize {
        4 * k + d
    }
    pub(super) fn vel(self, k: usize, d: usize) -> usize {
        4 * k + 2 + d
    }
    pub(super) fn base_branch(self) -> usize {
        4 * (self.k + 1)
    }
    /// Braking state j (1..=n).
    pub(super) fn bpos(self, j: usize, d: usize) -> usize {
        self.base_branch() + 4 * (j - 1) + d
    }
    pub(super) fn bvel(self, j: usize, d: usize) -> usize {
        self.base_branch() + 4 * (j - 1) + 2 + d
    }
    pub(super) fn base_u(self) -> usize {
        self.base_branch() + 4 * self.n
    }
    pub(super) fn ctl(self, k: usize, d: usize) -> usize {
        self.base_u() + 2 * k + d
    }
    /// Braking control j (0..n).
    pub(super) fn bctl(self, j: usize, d: usize) -> usize {
        self.base_u() + 2 * self.k + 2 * j + d
    }
    pub(super) fn base_t(self) -> usize {
        self.base_u() + 2 * (self.k + self.n)
    }
    pub(super) fn tau(self, k: usize) -> usize {
        self.base_t() + k
    }
    pub(super) fn goal(self) -> usize {
        self.base_t() + self.k
    }
    /// The goal-distance epigraph of the early arrival state.
    pub(super) fn early(self) -> usize {
        self.goal() + 1
    }
    pub(super) fn len(self) -> usize {
        self.goal() + 2
    }
    /// Position and velocity variables of a state of a branch.
    pub(super) fn state(self, branch: Branch, k: usize) -> ([usize; 2], [usize; 2]) {
        match branch {
            Branch::Safe if self.n > 0 && k > self.b => {
                let j = k - self.b;
                (
                    [self.bpos(j, 0), self.bpos(j, 1)],
                    [self.bvel(j, 0), self.bvel(j, 1)],
                )
            }
            _ => (
                [self.pos(k, 0), self.pos(k, 1)],
                [self.vel(k, 0), self.vel(k, 1)],
            ),
        }
    }
    /// Number of states of a branch (its last index + 1).
    pub(super) fn states(self, branch: Branch) -> usize {
        match branch {
            Branch::Main => self.k + 1,
            Branch::Safe => self.inner + 1,
        }
    }
}

/// The rows of Problem 6's constraint matrix that depend on the grid alone — initial
/// state, dynamics and rest at the ends (the zero cone), then the second-order cones of ‖u‖,
/// the path length, ‖v‖ and the goal distance — in compressed columns. Built once per grid
/// and agent (its [`super::swarm::AgentInput`]) and shared by every solve on it;
/// [`super::convex::solve`] merges each problem's
/// half-plane rows in between the two blocks column by column. The numbers that change
/// (start, goal, limits) are in b, built per solve.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Zero-cone rows (rows 0..n_zero).
    pub n_zero: usize,
    /// Second-order-cone rows (three per cone), numbered from n_zero here.
    pub n_soc_rows: usize,
    pub(super) layout: Layout,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    nzval: Vec<f64>,
}

impl Frame {
    /// The frame of `grid`.
    pub fn new(grid: &Grid) -> Frame {
        let var = Layout::of(grid);
        let dt = &grid.dt;
        let mut rows = Rows::default();
        for d in 0..2 {
            rows.push(&[(var.pos(0, d), 1.0)]);
            rows.push(&[(var.vel(0, d), 1.0)]);
        }
        let dynamics = |rows: &mut Rows,
                        from: ([usize; 2], [usize; 2]),
                        to: ([usize; 2], [usize; 2]),
                        u: [usize; 2],
                        h: f64| {
            for (d, &ud) in u.iter().enumerate() {
                rows.push(&[
                    (to.0[d], 1.0),
                    (from.0[d], -1.0),
                    (from.1[d], -h),
                    (ud, -0.5 * h * h),
                ]);
                rows.push(&[(to.1[d], 1.0), (from.1[d], -1.0), (ud, -h)]);
            }
        };
        for (k, &h) in dt.iter().enumerate() {
            dynamics(
                &mut rows,
                var.state(Branch::Main, k),
                var.state(Branch::Main, k + 1),
                [var.ctl(k, 0), var.ctl(k, 1)],
                h,
            );
        }
        for j in 0..var.n {
            let k = var.b + j;
            dynamics(
                &mut rows,
                var.state(Branch::Safe, k),
                var.state(Branch::Safe, k + 1),
                [var.bctl(j, 0), var.bctl(j, 1)],
                dt[k],
            );
        }
        for d in 0..2 {
            rows.push(&[(var.vel(var.k, d), 1.0)]);
        }
        if var.n > 0 {
            for d in 0..2 {
                rows.push(&[(var.bvel(var.n, d), 1.0)]);
            }
        }
        let n_zero = rows.n;
        let cone = |rows: &mut Rows, t: Option<usize>, y: [&[(usize, f64)]; 2]| {
            match t {
                Some(t) => rows.push(&[(t, -1.0)]),
                None => rows.push(&[]),
            }
            rows.push(y[0]);
            rows.push(y[1]);
        };
        for k in 0..var.k {
            cone(
                &mut rows,
                None,
                [&[(var.ctl(k, 0), -1.0)], &[(var.ctl(k, 1), -1.0)]],
            );
        }
        for j in 0..var.n {
            cone(
                &mut rows,
                None,
                [&[(var.bctl(j, 0), -1.0)], &[(var.bctl(j, 1), -1.0)]],
            );
        }
        for k in 0..var.k {
            cone(
                &mut rows,
                Some(var.tau(k)),
                [
                    &[(var.pos(k + 1, 0), -1.0), (var.pos(k, 0), 1.0)],
                    &[(var.pos(k + 1, 1), -1.0), (var.pos(k, 1), 1.0)],
                ],
            );
        }
        for k in 1..=var.k {
            cone(
                &mut rows,
                None,
                [&[(var.vel(k, 0), -1.0)], &[(var.vel(k, 1), -1.0)]],
            );
        }
        for j in 1..=var.n {
            cone(
                &mut rows,
                None,
                [&[(var.bvel(j, 0), -1.0)], &[(var.bvel(j, 1), -1.0)]],
            );
        }
        cone(
            &mut rows,
            Some(var.goal()),
            [&[(var.pos(var.k, 0), -1.0)], &[(var.pos(var.k, 1), -1.0)]],
        );
        let e = grid.arrival();
        cone(
            &mut rows,
            Some(var.early()),
            [&[(var.pos(e, 0), -1.0)], &[(var.pos(e, 1), -1.0)]],
        );
        let m = rows.n;
        let a = CscMatrix::new_from_triplets(m, var.len(), rows.i, rows.j, rows.v);
        Frame {
            n_zero,
            n_soc_rows: m - n_zero,
            layout: var,
            colptr: a.colptr,
            rowval: a.rowval,
            nzval: a.nzval,
        }
    }

    pub(super) fn socs(&self) -> usize {
        self.n_soc_rows / 3
    }

    /// The entries of a control point's coordinate d: (column, coefficient).
    pub(super) fn point_entries(&self, grid: &Grid, pt: Point, d: usize) -> [(usize, f64); 2] {
        let (p, v) = self.layout.state(pt.branch, pt.state);
        if pt.mid {
            [(p[d], 1.0), (v[d], 0.5 * grid.dt[pt.state])]
        } else {
            [(p[d], 1.0), (v[d], 0.0)]
        }
    }

    /// The whole constraint matrix A: the frame's zero-cone rows, one row per half-plane
    /// (−n·point, and −σ for the last `n_soft`, which have a slack each), one row −σ per
    /// slack, then the frame's cone rows; the slacks' columns after the frame's.
    pub(super) fn merge(
        &self,
        grid: &Grid,
        half_planes: &[HalfPlane],
        n_soft: usize,
    ) -> CscMatrix<f64> {
        let cols = self.layout.len();
        let n_hp = half_planes.len();
        let n_nonneg = n_hp + n_soft;
        let m = self.n_zero + n_nonneg + self.n_soc_rows;
        // The half-planes' entries by column, in row order.
        let mut count = vec![0usize; cols + 1];
        let entries = |hp: &HalfPlane| {
            let mut e = [(0usize, 0.0f64); 4];
            for d in 0..2 {
                let [a, b] = self.point_entries(grid, hp.point, d);
                e[2 * d] = (a.0, -hp.normal[d] * a.1);
                e[2 * d + 1] = (b.0, -hp.normal[d] * b.1);
            }
            e
        };
        for hp in half_planes {
            for (c, x) in entries(hp) {
                if x != 0.0 {
                    count[c + 1] += 1;
                }
            }
        }
        for c in 0..cols {
            count[c + 1] += count[c];
        }
        let mut hp_rows = vec![0usize; count[cols]];
        let mut hp_vals = vec![0.0; count[cols]];
        let mut fill = count.clone();
        for (h, hp) in half_planes.iter().enumerate() {
            for (c, x) in entries(hp) {
                if x != 0.0 {
                    hp_rows[fill[c]] = self.n_zero + h;
                    hp_vals[fill[c]] = x;
                    fill[c] += 1;
                }
            }
        }
        let nnz = self.rowval.len() + hp_rows.len();
        let (mut colptr, mut rowval, mut nzval) = (
            Vec::with_capacity(cols + 1),
            Vec::with_capacity(nnz),
            Vec::with_capacity(nnz),
        );
        colptr.push(0);
        for c in 0..cols {
            let (start, end) = (self.colptr[c], self.colptr[c + 1]);
            let split = start + self.rowval[start..end].partition_point(|&r| r < self.n_zero);
            rowval.extend_from_slice(&self.rowval[start..split]);
            nzval.extend_from_slice(&self.nzval[start..split]);
            // Rows of one column from several half-planes are in row order already (h
            // ascending); a half-plane never has two entries in one column.
            rowval.extend_from_slice(&hp_rows[count[c]..count[c + 1]]);
            nzval.extend_from_slice(&hp_vals[count[c]..count[c + 1]]);
            rowval.extend(self.rowval[split..end].iter().map(|r| r + n_nonneg));
            nzval.extend_from_slice(&self.nzval[split..end]);
            colptr.push(rowval.len());
        }
        for s in 0..n_soft {
            let row = self.n_zero + n_hp - n_soft + s;
            rowval.extend_from_slice(&[row, self.n_zero + n_hp + s]);
            nzval.extend_from_slice(&[-1.0, -1.0]);
            colptr.push(rowval.len());
        }
        CscMatrix::new(m, cols + n_soft, colptr, rowval, nzval)
    }
}

/// The value of a control point of `plan`.
pub fn point_value(grid: &Grid, plan: &Plan, pt: Point) -> Vec2 {
    let (p, v) = match pt.branch {
        Branch::Main => (plan.p[pt.state], plan.v[pt.state]),
        Branch::Safe => (plan.safe_p(pt.state), plan.safe_v(pt.state)),
    };
    if pt.mid {
        let h = 0.5 * grid.dt[pt.state];
        [p[0] + h * v[0], p[1] + h * v[1]]
    } else {
        p
    }
}
