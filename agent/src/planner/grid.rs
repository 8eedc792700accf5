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
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    pub t0: f64,
    /// Duration of each step, s.
    pub dt: Vec<f64>,
    /// Number of steps inside the horizon (the steps where inter-agent avoidance applies).
    pub inner: usize,
    /// Steps of the braking branch that ends the safe part at rest at the horizon's end
    /// ([`super::plan`]); 0 until [`Grid::with_stop`].
    pub stop: usize,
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
            stop: 0,
        }
    }

    /// The same grid with a braking branch of `steps` fine steps (at least one).
    pub fn with_stop(mut self, steps: usize) -> Grid {
        self.stop = steps.max(1);
        self
    }

    /// The index b of the main state the braking branch leaves from; `None` when the
    /// horizon reaches t_f (the main branch then ends at rest at t_f: it is its own safe
    /// part).
    pub fn stop_from(&self) -> Option<usize> {
        (self.inner < self.steps()).then(|| self.inner.saturating_sub(self.stop.max(1)))
    }

    /// The state at which a plan is to be on its goal already: the last one at least a
    /// coarse step (or, in the last horizon, ten fine steps) before t_f, or state 0.
    pub fn arrival(&self) -> usize {
        let k = self.steps();
        let coarse = self.dt.get(self.inner).copied();
        let before = coarse.unwrap_or(10.0 * self.dt.first().copied().unwrap_or(1.0));
        let times = self.times();
        let t_end = times[k];
        (0..=k)
            .rev()
            .find(|&i| times[i] <= t_end - before + 1e-9)
            .unwrap_or(0)
    }

    /// The grid of a round from `t0` under a scenario: its horizon, and the braking branch
    /// U_max needs to stop from V_max ([`braking_steps`]).
    pub fn for_scenario(s: &crate::mission::Scenario, t0: f64) -> Grid {
        Grid::from_horizon(&s.horizon, t0).with_stop(braking_steps(
            s.dynamics.v_max,
            s.dynamics.u_max,
            s.horizon.dt_inner,
        ))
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

/// The farthest an agent can get from where it is within `t` when it must be at rest at the
/// end: its speed is at most min(V_max, U_max·(t − τ)) at time τ, so the distance is at most
/// ∫₀ᵗ min(V_max, U_max·(t − τ)) dτ = V_max·t − V_max²/(2·U_max) (or U_max·t²/2 when t is
/// shorter than V_max/U_max). Every point of a plan's safe part lies within this of the
/// agent's start, for ever (it hovers after the horizon): the reach argument of the proof
/// in [`super`].
pub fn reach_at_rest(v_max: f64, u_max: f64, t: f64) -> f64 {
    let brake = v_max / u_max;
    if t >= brake {
        v_max * t - v_max * brake / 2.0
    } else {
        u_max * t * t / 2.0
    }
}

/// The fewest steps of `dt` in which an acceleration of `u_max` brings `v_max` to rest.
pub fn braking_steps(v_max: f64, u_max: f64, dt: f64) -> usize {
    ((v_max / (u_max * dt)) * (1.0 - 1e-12)).ceil().max(1.0) as usize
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

#[cfg(test)]
mod tests {
    use super::*;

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
