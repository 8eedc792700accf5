//! The geometry of a step flown with constant acceleration, on which every safety argument of
//! the planner rests.
//!
//! A step of length h from state (p, v) with control u traces the parabola
//! p(τ) = p + vτ + ½uτ², τ ∈ [0, h]: a quadratic Bézier curve with control points
//! P0 = p, P1 = p + (h/2)v and P2 = p + hv + ½uh² (the next state's position). The curve
//! lies in the triangle of its control points (the convex-hull property of Bernstein
//! polynomials), and the difference of two agents' curves over the same step is the Bézier
//! curve of the differences of their control points. So:
//! - a half-plane holding the three control points holds the whole step, in continuous time;
//! - two agents are at least r apart during a step when, for one unit normal n, every
//!   difference of corresponding control points has n·(Pᵢ − Pⱼ) ≥ r.
//!
//! This module computes control points, the point of a triangle nearest to a given point (the
//! normal of the separating half-plane), half-plane redundancy within a bounded box, and the
//! exact closest approach of two flown steps (for the checks).

use crate::geometry::{add, dist, dot, nearest_on_segment, norm, scale, sub, Vec2};

/// The control points of the step from (p, v) with duration h ending at `p_next`.
pub fn control_points(p: Vec2, v: Vec2, h: f64, p_next: Vec2) -> [Vec2; 3] {
    [p, add(p, scale(v, 0.5 * h)), p_next]
}

/// The point of the triangle (or segment, or point) spanned by `pts` nearest to `c`.
pub fn nearest_point(pts: &[Vec2; 3], c: Vec2) -> Vec2 {
    let [a, b, d] = *pts;
    if inside_triangle(a, b, d, c) {
        return c;
    }
    let mut best = a;
    let mut best_d = f64::INFINITY;
    for (p, q) in [(a, b), (b, d), (d, a)] {
        let x = nearest_on_segment(c, p, q);
        let e = dist(x, c);
        if e < best_d {
            best_d = e;
            best = x;
        }
    }
    best
}

fn cross(a: Vec2, b: Vec2) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// Whether `c` lies in the closed triangle a, b, d (false for a degenerate one: its edges
/// then contain every point of it).
fn inside_triangle(a: Vec2, b: Vec2, d: Vec2, c: Vec2) -> bool {
    let area = cross(sub(b, a), sub(d, a));
    if area.abs() < 1e-12 * (1.0 + dot(sub(b, a), sub(b, a)) + dot(sub(d, a), sub(d, a))) {
        return false;
    }
    let s = area.signum();
    s * cross(sub(b, a), sub(c, a)) >= 0.0
        && s * cross(sub(d, b), sub(c, b)) >= 0.0
        && s * cross(sub(a, d), sub(c, d)) >= 0.0
}

/// Distance from the origin to the triangle of `pts` and the unit normal pointing from the
/// origin to its nearest point (`None` when the origin lies in the triangle).
pub fn separation(pts: &[Vec2; 3]) -> Option<(f64, Vec2)> {
    let q = nearest_point(pts, [0.0, 0.0]);
    let d = norm(q);
    (d > 0.0).then(|| (d, scale(q, 1.0 / d)))
}

/// A half-plane n·x ≥ offset on a point x of the plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Side {
    pub normal: Vec2,
    pub offset: f64,
}

/// Which of `sides` bound the region they cut from the square of half-width `half` around
/// `center`: the others are implied by them within the square (and can be dropped when the
/// square holds every value the point can take). A side that only touches the region at a
/// vertex, within rounding, is left out: the others already make that vertex.
pub fn needed(center: Vec2, half: f64, sides: &[Side]) -> Vec<bool> {
    // The region as a convex polygon, each edge tagged with the side that made it (None:
    // the square).
    let mut poly: Vec<(Vec2, Option<usize>)> = vec![
        ([center[0] - half, center[1] - half], None),
        ([center[0] + half, center[1] - half], None),
        ([center[0] + half, center[1] + half], None),
        ([center[0] - half, center[1] + half], None),
    ];
    // Vertex i starts the edge i → i+1, tagged with the side of that edge.
    let tol = 1e-9 * half.max(1.0);
    for (k, s) in sides.iter().enumerate() {
        let val = |p: Vec2| dot(s.normal, p) - s.offset;
        if poly.iter().all(|(p, _)| val(*p) >= -tol) {
            continue; // redundant so far
        }
        let mut out = Vec::with_capacity(poly.len() + 1);
        let m = poly.len();
        for i in 0..m {
            let (a, ta) = poly[i];
            let (b, _) = poly[(i + 1) % m];
            let (va, vb) = (val(a), val(b));
            if va >= -tol {
                out.push((a, ta));
            }
            if (va >= -tol) != (vb >= -tol) {
                let t = va / (va - vb);
                let x = add(a, scale(sub(b, a), t));
                // Entering the kept side: the edge from here on is the side's own when we
                // were outside; leaving: the rest of edge a→b keeps a's tag.
                if va >= -tol {
                    out.push((x, Some(k)));
                } else {
                    out.push((x, ta));
                }
            }
        }
        poly = out;
        if poly.is_empty() {
            break;
        }
    }
    let mut keep = vec![false; sides.len()];
    for (_, tag) in &poly {
        if let Some(k) = tag {
            keep[*k] = true;
        }
    }
    keep
}

/// Smallest distance between two steps flown over the same interval of length h, from
/// positions, velocities and controls at their start (the exact motion p + vτ + ½uτ²).
pub fn closest_approach(a: (Vec2, Vec2, Vec2), b: (Vec2, Vec2, Vec2), h: f64) -> f64 {
    let p = sub(a.0, b.0);
    let v = sub(a.1, b.1);
    let u = sub(a.2, b.2);
    distance_to_parabola([0.0, 0.0], p, v, u, h)
}

/// Smallest distance from `c` to the parabola p + vτ + ½uτ², τ ∈ [0, h]: branch and bound on
/// its Bézier form (the control triangle's distance is a lower bound, sampled points give
/// upper bounds), to 1e-9 m.
pub fn distance_to_parabola(c: Vec2, p: Vec2, v: Vec2, u: Vec2, h: f64) -> f64 {
    let p2 = add(add(p, scale(v, h)), scale(u, 0.5 * h * h));
    let pts = control_points(p, v, h, p2);
    let mut best = dist(pts[0], c).min(dist(pts[2], c));
    let mut stack = vec![pts];
    let mut guard = 0;
    while let Some(q) = stack.pop() {
        guard += 1;
        let lower = dist(nearest_point(&q, c), c);
        if lower >= best - 1e-9 || guard > 100_000 {
            continue;
        }
        // Split at the middle (de Casteljau).
        let m01 = scale(add(q[0], q[1]), 0.5);
        let m12 = scale(add(q[1], q[2]), 0.5);
        let mid = scale(add(m01, m12), 0.5);
        best = best.min(dist(mid, c));
        stack.push([q[0], m01, mid]);
        stack.push([mid, m12, q[2]]);
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_point_of_a_triangle() {
        let t = [[1.0, 1.0], [3.0, 1.0], [1.0, 3.0]];
        assert_eq!(nearest_point(&t, [0.0, 0.0]), [1.0, 1.0]);
        assert_eq!(nearest_point(&t, [1.5, 1.5]), [1.5, 1.5]);
        let q = nearest_point(&t, [3.0, 3.0]);
        assert!(dist(q, [2.0, 2.0]) < 1e-12);
        // Degenerate: a segment.
        let s = [[-1.0, 2.0], [0.0, 2.0], [1.0, 2.0]];
        assert!(dist(nearest_point(&s, [0.0, 0.0]), [0.0, 2.0]) < 1e-12);
        let (d, n) = separation(&s).unwrap();
        assert!((d - 2.0).abs() < 1e-12 && dist(n, [0.0, 1.0]) < 1e-12);
        assert!(separation(&[[-1.0, -1.0], [1.0, -1.0], [0.0, 1.0]]).is_none());
    }

    #[test]
    fn the_curve_lies_in_its_control_triangle() {
        let (p, v, u, h) = ([3.0, -2.0], [8.0, 1.0], [-2.0, 2.5], 10.0);
        let p2 = add(add(p, scale(v, h)), scale(u, 0.5 * h * h));
        let tri = control_points(p, v, h, p2);
        for i in 0..=100 {
            let t = h * i as f64 / 100.0;
            let x = add(add(p, scale(v, t)), scale(u, 0.5 * t * t));
            assert!(dist(nearest_point(&tri, x), x) < 1e-9, "τ = {t}");
        }
    }

    #[test]
    fn closest_approach_is_exact_between_samples() {
        // Two agents meeting mid-step: at τ = 0 and τ = h they are 20 m apart, at τ = h/2
        // they touch (head-on, constant velocity).
        let a = ([-10.0, 0.0], [10.0, 0.0], [0.0, 0.0]);
        let b = ([10.0, 0.0], [-10.0, 0.0], [0.0, 0.0]);
        assert!(closest_approach(a, b, 2.0) < 1e-8);
        // A bowed step: the chord passes 5 m from the point, the parabola does not.
        let (p, v, u, h) = ([0.0, 0.0], [0.0, 10.0], [3.0, -2.0], 10.0);
        let brute = (0..=100_000)
            .map(|i| {
                let t = h * i as f64 / 100_000.0;
                dist(
                    add(add(p, scale(v, t)), scale(u, 0.5 * t * t)),
                    [60.0, 30.0],
                )
            })
            .fold(f64::INFINITY, f64::min);
        let exact = distance_to_parabola([60.0, 30.0], p, v, u, h);
        assert!(
            exact <= brute + 1e-9 && exact >= brute - 1e-6,
            "{exact} {brute}"
        );
    }

    #[test]
    fn redundant_sides_are_found() {
        // x ≥ 1 makes x ≥ 0 redundant; y ≥ −50 does not cut the square; y ≤ 3 does.
        let sides = [
            Side {
                normal: [1.0, 0.0],
                offset: 0.0,
            },
            Side {
                normal: [1.0, 0.0],
                offset: 1.0,
            },
            Side {
                normal: [0.0, 1.0],
                offset: -50.0,
            },
            Side {
                normal: [0.0, -1.0],
                offset: -3.0,
            },
        ];
        let keep = needed([0.0, 0.0], 10.0, &sides);
        assert_eq!(keep, vec![false, true, false, true]);
    }
}
