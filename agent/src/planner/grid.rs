//! The time grid of a plan and the exact discretisation of the double integrator.
//!
//! Sec. 8.2: Δt = 1 s inside the horizon T_H, 10 s beyond it up to t_f, so that every plan
//! reaches its work position at rest at t_f (Eq. 53) while the problem stays small. When
//! t_f − t_0 − T_H is not a multiple of the outer step, the last step is shortened to land on
//! t_f exactly.
//!
//! Dynamics (Eq. 46): ṗ = v, v̇ = u. With u held constant over a step of length h (zero-order
//! hold), the exact discretisation (Eq. 51, A = e^{Ah}, B = ∫e^{Aτ}B dτ) is
//! p' = p + h v + h²/2 u,  v' = v + h u.

use crate::geometry::Vec2;

/// Step durations of a plan from `t0`.
#[derive(Debug, Clone)]
pub struct Grid {
    pub t0: f64,
    /// Duration of each step, s. Fixed once built (the grid's [`Grid::frame`] is built
    /// from it on first use).
    pub dt: Vec<f64>,
    /// Number of steps inside the horizon (the steps where inter-agent avoidance applies).
    pub inner: usize,
    /// The SOCP rows that depend on the grid alone, built on first use.
    frame: std::sync::OnceLock<super::convex::Frame>,
}

impl PartialEq for Grid {
    fn eq(&self, other: &Grid) -> bool {
        self.t0 == other.t0 && self.dt == other.dt && self.inner == other.inner
    }
}

/// Relative tolerance for "lands on t_f".
const EPS: f64 = 1e-9;

impl Grid {
    /// The grid from `t0` to `t_f`: steps of `dt_inner` up to `t0 + t_h` (or `t_f`), then of
    /// `dt_outer`, the last one shortened to end on `t_f`. Empty if `t0 >= t_f`.
    pub fn new(t0: f64, t_f: f64, t_h: f64, dt_inner: f64, dt_outer: f64) -> Grid {
        let mut dt = Vec::new();
        let mut t = t0;
        let h_end = (t0 + t_h).min(t_f);
        while t < h_end - EPS * t_f.abs().max(1.0) {
            let h = dt_inner.min(h_end - t);
            dt.push(h);
            t += h;
        }
        let inner = dt.len();
        while t < t_f - EPS * t_f.abs().max(1.0) {
            let h = dt_outer.min(t_f - t);
            dt.push(h);
            t += h;
        }
        Grid {
            t0,
            dt,
            inner,
            frame: std::sync::OnceLock::new(),
        }
    }

    /// The rows of every Problem 6 on this grid that do not depend on the problem
    /// ([`super::convex::Frame`]), built once.
    pub fn frame(&self) -> &super::convex::Frame {
        self.frame
            .get_or_init(|| super::convex::Frame::new(&self.dt))
    }

    /// The grid of a plan starting at `t0` under a scenario's horizon settings.
    pub fn from_horizon(h: &crate::mission::scenario::Horizon, t0: f64) -> Grid {
        Grid::new(t0, h.t_f, h.t_h, h.dt_inner, h.dt_outer)
    }

    /// Number of steps K (states are indexed 0..=K).
    pub fn steps(&self) -> usize {
        self.dt.len()
    }

    /// Time of state k.
    pub fn time(&self, k: usize) -> f64 {
        self.t0 + self.dt[..k].iter().sum::<f64>()
    }

    /// Times of every state 0..=K.
    pub fn times(&self) -> Vec<f64> {
        let mut t = Vec::with_capacity(self.dt.len() + 1);
        let mut now = self.t0;
        t.push(now);
        for h in &self.dt {
            now += h;
            t.push(now);
        }
        t
    }
}

/// One exact step of the double integrator (Eq. 51).
pub fn step(p: Vec2, v: Vec2, u: Vec2, h: f64) -> (Vec2, Vec2) {
    (
        [
            p[0] + h * v[0] + 0.5 * h * h * u[0],
            p[1] + h * v[1] + 0.5 * h * h * u[1],
        ],
        [v[0] + h * u[0], v[1] + h * u[1]],
    )
}

/// The same trajectory as `plan` on `grid`, exactly (same positions, velocities and
/// controls at every instant), when every step of `grid` lies within one step of the plan
/// and the plan covers the grid's span; `None` otherwise. This is how a round's plan becomes
/// the next round's start nominal and fallback: with the paper's settings the next grid's
/// states all fall on the old plan's 1 s and 10 s lattice.
pub fn resample(plan: &super::convex::Plan, grid: &Grid) -> Option<super::convex::Plan> {
    let times = grid.times();
    let tol = 1e-6;
    let (first, last) = (*plan.t.first()?, *plan.t.last()?);
    if times[0] < first - tol || *times.last()? > last + tol || plan.u.len() + 1 != plan.t.len() {
        return None;
    }
    // Index of the old step containing time t (the last one starting at or before it).
    let step_of = |t: f64| {
        plan.t[..plan.t.len() - 1]
            .partition_point(|&x| x <= t + tol)
            .saturating_sub(1)
    };
    let mut p = Vec::with_capacity(times.len());
    let mut v = Vec::with_capacity(times.len());
    let mut u = Vec::with_capacity(times.len() - 1);
    for (k, &t) in times.iter().enumerate() {
        let m = step_of(t);
        let (pk, vk) = step(plan.p[m], plan.v[m], plan.u[m], t - plan.t[m]);
        p.push(pk);
        v.push(vk);
        if k + 1 < times.len() {
            // The new step must not straddle an old state.
            let end = times[k + 1];
            if plan.t.get(m + 1).is_some_and(|&tm| tm < end - tol) {
                return None;
            }
            u.push(plan.u[m]);
        }
    }
    let length = p
        .windows(2)
        .map(|w| crate::geometry::dist(w[0], w[1]))
        .sum();
    Some(super::convex::Plan {
        t: times,
        p,
        v,
        u,
        length,
        max_violation: 0.0,
        iterations: 0,
        reduced_accuracy: plan.reduced_accuracy,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_onto_the_next_round_is_exact() {
        // A plan on the paper's grid from 0 s, continued by the grid of the replan at 20 s.
        let g0 = Grid::new(0.0, 180.0, 30.0, 1.0, 10.0);
        let (mut p, mut v) = ([0.0, 0.0], [0.0, 0.0]);
        let mut plan = super::super::convex::Plan {
            t: g0.times(),
            p: vec![p],
            v: vec![v],
            u: vec![],
            length: 0.0,
            max_violation: 0.0,
            iterations: 0,
            reduced_accuracy: false,
        };
        for (k, &h) in g0.dt.iter().enumerate() {
            let u = [((k as f64) * 0.3).sin(), ((k as f64) * 0.7).cos()];
            (p, v) = step(p, v, u, h);
            plan.p.push(p);
            plan.v.push(v);
            plan.u.push(u);
        }
        let g1 = Grid::new(20.0, 180.0, 30.0, 1.0, 10.0);
        let r = resample(&plan, &g1).expect("aligned grids");
        assert_eq!(r.p.len(), g1.steps() + 1);
        assert_eq!(r.p[0], plan.p[20]);
        assert_eq!(*r.p.last().unwrap(), *plan.p.last().unwrap());
        // Replaying the resampled controls reproduces the resampled states.
        let (mut q, mut w) = (r.p[0], r.v[0]);
        for (k, &h) in g1.dt.iter().enumerate() {
            (q, w) = step(q, w, r.u[k], h);
            assert!(crate::geometry::dist(q, r.p[k + 1]) < 1e-9);
            assert!(crate::geometry::dist(w, r.v[k + 1]) < 1e-9);
        }
        // A grid whose steps straddle the old states is refused.
        assert!(resample(&plan, &Grid::new(25.0, 180.0, 10.0, 1.0, 7.0)).is_none());
    }

    #[test]
    fn papers_grid() {
        let g = Grid::new(0.0, 180.0, 30.0, 1.0, 10.0);
        assert_eq!(g.inner, 30);
        assert_eq!(g.steps(), 30 + 15);
        assert!((g.time(g.steps()) - 180.0).abs() < 1e-9);
        // A replan at 40 s: 30 inner steps, then 11 outer steps to 180 s.
        let g = Grid::new(40.0, 180.0, 30.0, 1.0, 10.0);
        assert_eq!((g.inner, g.steps()), (30, 41));
        // Near the end: the horizon is clipped to t_f, the last step shortened.
        let g = Grid::new(165.5, 180.0, 30.0, 1.0, 10.0);
        assert_eq!(g.steps(), 15);
        assert!((g.dt[14] - 0.5).abs() < 1e-9);
        assert!(Grid::new(180.0, 180.0, 30.0, 1.0, 10.0).dt.is_empty());
    }

    #[test]
    fn exact_step_matches_closed_form() {
        // Constant acceleration from rest: p = a t²/2 regardless of how the time is split.
        let (mut p, mut v) = ([0.0, 0.0], [0.0, 0.0]);
        for _ in 0..10 {
            (p, v) = step(p, v, [2.0, -1.0], 0.5);
        }
        assert!((p[0] - 25.0).abs() < 1e-12 && (p[1] + 12.5).abs() < 1e-12);
        assert!((v[0] - 10.0).abs() < 1e-12);
    }
}
