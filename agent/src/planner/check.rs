//! The hard check of trajectories against the non-convex constraints (Eq. 54–57), which
//! every accepted plan must pass: the convexified problems only approximate them.
//!
//! Positions between samples are taken on straight segments (what a follower flying the
//! samples does); relative motion of two agents within a step is then linear, so their
//! closest approach within the step is a point-to-segment distance.

use crate::geometry::{norm, point_segment_distance, Circle, Vec2};

/// One agent's sampled trajectory: positions and velocities at the states, controls of the
/// steps.
#[derive(Debug, Clone, Copy)]
pub struct Sampled<'a> {
    pub p: &'a [Vec2],
    pub v: &'a [Vec2],
    pub u: &'a [Vec2],
}

/// What the check found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Report {
    /// Smallest distance between two agents over states 0..=`upto` and the steps between (m).
    pub min_separation: f64,
    /// Smallest distance of an agent's samples or steps to an obstacle's edge (m; negative:
    /// inside).
    pub min_obstacle_clearance: f64,
    pub max_speed: f64,
    pub max_acceleration: f64,
}

impl Report {
    /// True when every constraint holds within `tol` (m, m/s, m/s²).
    pub fn holds(&self, r_col: f64, v_max: f64, u_max: f64, tol: f64) -> bool {
        self.min_separation >= r_col - tol
            && self.min_obstacle_clearance >= -tol
            && self.max_speed <= v_max + tol
            && self.max_acceleration <= u_max + tol
    }
}

/// Checks trajectories sharing one time grid; pairs are checked over states 0..=`upto`
/// (the horizon), obstacles and limits over the whole plan.
pub fn check(trajs: &[Sampled], obstacles: &[Circle], upto: usize) -> Report {
    let mut r = Report {
        min_separation: f64::INFINITY,
        min_obstacle_clearance: f64::INFINITY,
        max_speed: 0.0,
        max_acceleration: 0.0,
    };
    for (a, ta) in trajs.iter().enumerate() {
        r.max_speed = ta.v.iter().map(|v| norm(*v)).fold(r.max_speed, f64::max);
        r.max_acceleration =
            ta.u.iter()
                .map(|u| norm(*u))
                .fold(r.max_acceleration, f64::max);
        for o in obstacles {
            for w in ta.p.windows(2) {
                r.min_obstacle_clearance = r
                    .min_obstacle_clearance
                    .min(point_segment_distance(o.center, w[0], w[1]) - o.radius);
            }
            if let [q] = ta.p {
                r.min_obstacle_clearance = r
                    .min_obstacle_clearance
                    .min(crate::geometry::dist(*q, o.center) - o.radius);
            }
        }
        for tb in &trajs[a + 1..] {
            let end = upto.min(ta.p.len() - 1).min(tb.p.len() - 1);
            for k in 0..end.max(1) {
                let k1 = (k + 1).min(end);
                let d0 = [ta.p[k][0] - tb.p[k][0], ta.p[k][1] - tb.p[k][1]];
                let d1 = [ta.p[k1][0] - tb.p[k1][0], ta.p[k1][1] - tb.p[k1][1]];
                r.min_separation = r
                    .min_separation
                    .min(point_segment_distance([0.0, 0.0], d0, d1));
            }
        }
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crossing_between_samples_is_caught() {
        // Two agents swap x within one step: at the samples they are 20 m apart, but they
        // pass through each other in between.
        let pa = [[-10.0, 0.0], [10.0, 0.0]];
        let pb = [[10.0, 0.0], [-10.0, 0.0]];
        let z = [[0.0, 0.0]; 2];
        let t = [
            Sampled {
                p: &pa,
                v: &z,
                u: &z[..1],
            },
            Sampled {
                p: &pb,
                v: &z,
                u: &z[..1],
            },
        ];
        let r = check(&t, &[], 1);
        assert!(r.min_separation < 1e-9);
        assert!(!r.holds(15.0, 10.0, 3.0, 1e-6));
    }

    #[test]
    fn obstacle_cut_between_samples_is_caught() {
        let p = [[-100.0, 0.0], [100.0, 0.0]];
        let z = [[0.0, 0.0]; 2];
        let o = [Circle {
            center: [0.0, 30.0],
            radius: 60.0,
        }];
        let r = check(
            &[Sampled {
                p: &p,
                v: &z,
                u: &z[..1],
            }],
            &o,
            1,
        );
        assert!((r.min_obstacle_clearance + 30.0).abs() < 1e-9);
    }
}
