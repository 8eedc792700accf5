//! A plan and its safe part.
//!
//! A [`Plan`] has two branches that share their beginning:
//! - the **main** trajectory on the round's whole grid, from the window's start to t_f at rest
//!   (Δt inside the horizon, the coarser step beyond): what the agent flies, and beyond the
//!   horizon only guidance towards its goal;
//! - its **safe part** on the horizon's fine steps: the main trajectory up to the stop point
//!   b, then a braking continuation ([`Stop`]) that is at rest at the horizon's end, and
//!   hovering there for ever after. When the horizon reaches t_f the main trajectory is its own
//!   safe part (it ends at rest at t_f).
//!
//! The safe part is what the planner proves collision-free against every other agent's
//! safe part; the window flown before the next plan lies before b, where both branches are
//! one. The safe part is also what an agent flies when no later plan is taken up
//! ([`Plan::continued`]), and the start every round's iterations grow from.

use protocol::control::{StopBranch, Trajectory};

use super::grid::{self, Grid};
use crate::geometry::{dist, Vec2};
use crate::mission::Scenario;

/// The braking branch of a plan: the states after the stop point and the controls from it.
#[derive(Debug, Clone, PartialEq)]
pub struct Stop {
    /// Index b of the main state it leaves from.
    pub from: usize,
    /// States b + 1 ..= b + n (the last at rest).
    pub p: Vec<Vec2>,
    pub v: Vec<Vec2>,
    /// Controls of steps b .. b + n.
    pub u: Vec<Vec2>,
}

/// A planned trajectory: the main branch and, unless the main branch is its own safe part,
/// the braking branch.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Times of the main branch's states.
    pub t: Vec<f64>,
    pub p: Vec<Vec2>,
    pub v: Vec<Vec2>,
    /// Controls of the main branch's steps (one fewer than states).
    pub u: Vec<Vec2>,
    pub stop: Option<Stop>,
    /// Σ ‖p_{k+1} − p_k‖ of the main branch.
    pub length: f64,
    /// Interior-point iterations of the solve that made it (0 for plans not solved).
    pub iterations: u32,
    /// True when Clarabel reported reduced accuracy (`AlmostSolved`).
    pub reduced_accuracy: bool,
}

impl Plan {
    /// Number of states of the safe part (the fine steps of the horizon, plus one).
    pub fn safe_len(&self, grid: &Grid) -> usize {
        grid.inner + 1
    }

    /// Position of safe state k (0 ≤ k ≤ inner).
    pub fn safe_p(&self, k: usize) -> Vec2 {
        match &self.stop {
            Some(s) if k > s.from => s.p[k - s.from - 1],
            _ => self.p[k],
        }
    }

    pub fn safe_v(&self, k: usize) -> Vec2 {
        match &self.stop {
            Some(s) if k > s.from => s.v[k - s.from - 1],
            _ => self.v[k],
        }
    }

    /// Control of safe step k (from state k to k + 1).
    pub fn safe_u(&self, k: usize) -> Vec2 {
        match &self.stop {
            Some(s) if k >= s.from => s.u[k - s.from],
            _ => self.u[k],
        }
    }

    /// The safe part's positions and velocities, states 0 ..= inner.
    pub fn safe_states(&self, grid: &Grid) -> (Vec<Vec2>, Vec<Vec2>) {
        (0..=grid.inner)
            .map(|k| (self.safe_p(k), self.safe_v(k)))
            .unzip()
    }

    /// The hovering plan at `p` on `grid` (at rest all along).
    pub fn hover(grid: &Grid, p: Vec2) -> Plan {
        let n = grid.steps();
        Plan {
            t: grid.times(),
            p: vec![p; n + 1],
            v: vec![[0.0, 0.0]; n + 1],
            u: vec![[0.0, 0.0]; n],
            stop: grid.stop_from().map(|b| Stop {
                from: b,
                p: vec![p; grid.inner - b],
                v: vec![[0.0, 0.0]; grid.inner - b],
                u: vec![[0.0, 0.0]; grid.inner - b],
            }),
            length: 0.0,
            iterations: 0,
            reduced_accuracy: false,
        }
    }

    /// The plan flown from (p, v) when nothing else is known: brake along the velocity at
    /// constant deceleration over the fewest steps U_max allows, then hover. `None` when
    /// the horizon is too short to stop in.
    pub fn brake(grid: &Grid, p: Vec2, v: Vec2, u_max: f64) -> Option<Plan> {
        let speed = crate::geometry::norm(v);
        if speed == 0.0 {
            return Some(Plan::hover(grid, p));
        }
        let mut t_need = speed / u_max;
        let mut steps = 0;
        let mut acc = 0.0;
        while acc < t_need * (1.0 - 1e-12) {
            let h = *grid.dt.get(steps)?;
            acc += h;
            steps += 1;
        }
        if steps > grid.inner {
            return None;
        }
        t_need = acc;
        let u = [-v[0] / t_need, -v[1] / t_need];
        let mut p_all = vec![p];
        let mut v_all = vec![v];
        let mut u_all = Vec::with_capacity(grid.steps());
        let (mut q, mut w) = (p, v);
        for (k, &h) in grid.dt.iter().enumerate() {
            let uk = if k < steps { u } else { [0.0, 0.0] };
            (q, w) = grid::step(q, w, uk, h);
            if k + 1 == steps {
                w = [0.0, 0.0];
            }
            p_all.push(q);
            v_all.push(w);
            u_all.push(uk);
        }
        Some(Plan::from_main(grid, p_all, v_all, u_all))
    }

    /// A plan whose safe part is its main branch (the braking branch equal to it).
    pub fn from_main(grid: &Grid, p: Vec<Vec2>, v: Vec<Vec2>, u: Vec<Vec2>) -> Plan {
        let stop = grid.stop_from().map(|b| Stop {
            from: b,
            p: p[b + 1..=grid.inner].to_vec(),
            v: v[b + 1..=grid.inner].to_vec(),
            u: u[b..grid.inner].to_vec(),
        });
        Plan::new(grid.times(), p, v, u, stop, false)
    }

    /// A plan of these states and controls (its length measured along `p`), not yet
    /// iterated on.
    pub fn new(
        t: Vec<f64>,
        p: Vec<Vec2>,
        v: Vec<Vec2>,
        u: Vec<Vec2>,
        stop: Option<Stop>,
        reduced_accuracy: bool,
    ) -> Plan {
        let length = p.windows(2).map(|w| dist(w[0], w[1])).sum();
        Plan {
            t,
            p,
            v,
            u,
            stop,
            length,
            iterations: 0,
            reduced_accuracy,
        }
    }

    /// Whether the safe part is at rest from the horizon's end (within `tol`, m/s).
    pub fn ends_at_rest(&self, grid: &Grid, tol: f64) -> bool {
        crate::geometry::norm(self.safe_v(grid.inner)) <= tol
            && crate::geometry::norm(*self.v.last().unwrap_or(&[0.0, 0.0])) <= tol
    }

    /// What this plan (made on `old`) flies on `new`, a later grid on the same Δt lattice,
    /// when no later plan is taken up: its safe part, then hovering where that ends, as a
    /// plan whose main branch is its own safe part. Exact: the same positions, velocities
    /// and controls at every instant. `None` when `new` starts before `old` or its steps
    /// straddle a state of the safe part.
    pub fn continued(&self, old: &Grid, new: &Grid) -> Option<Plan> {
        let tol = 1e-6;
        let t_old = old.times();
        let t0 = *t_old.first()?;
        let t_end = t_old[old.inner];
        let times = new.times();
        if times[0] < t0 - tol {
            return None;
        }
        // The safe state index at or before t (or None beyond the safe part's end).
        let safe_times = &t_old[..=old.inner];
        let state_at = |t: f64| -> (Vec2, Vec2) {
            if t >= t_end - tol {
                return (self.safe_p(old.inner), [0.0, 0.0]);
            }
            let m = safe_times
                .partition_point(|&x| x <= t + tol)
                .saturating_sub(1);
            grid::step(
                self.safe_p(m),
                self.safe_v(m),
                self.safe_u(m),
                t - safe_times[m],
            )
        };
        let mut p = Vec::with_capacity(times.len());
        let mut v = Vec::with_capacity(times.len());
        let mut u = Vec::with_capacity(times.len() - 1);
        for (k, &t) in times.iter().enumerate() {
            let (pk, vk) = state_at(t);
            p.push(pk);
            v.push(vk);
            if k + 1 < times.len() {
                let end = times[k + 1];
                if t >= t_end - tol {
                    u.push([0.0, 0.0]);
                    continue;
                }
                let m = safe_times
                    .partition_point(|&x| x <= t + tol)
                    .saturating_sub(1);
                if safe_times[m + 1] < end - tol {
                    return None;
                }
                u.push(self.safe_u(m));
            }
        }
        // The last state of the safe part is at rest: exactly.
        for (pk, vk) in p
            .iter_mut()
            .zip(v.iter_mut())
            .zip(&times)
            .filter_map(|(x, &t)| (t >= t_end - tol).then_some(x))
        {
            *pk = self.safe_p(old.inner);
            *vk = [0.0, 0.0];
        }
        Some(Plan::from_main(new, p, v, u))
    }
}

impl Plan {
    /// The plan as it travels in a round report.
    pub fn to_wire(&self) -> Trajectory {
        let p = self;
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

    /// A plan from a round report; `None` when its vectors do not fit each other or hold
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
        Some(Plan::new(
            w.t.clone(),
            w.p.clone(),
            w.v.clone(),
            w.u.clone(),
            stop,
            w.reduced_accuracy,
        ))
    }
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
