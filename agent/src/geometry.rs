//! Plane geometry: the exact shortest path around circular obstacles (Assumption 2).
//!
//! The shortest path between two points that avoids a set of open discs is made of straight
//! tangent segments and arcs of the obstacle circles. [`ObstacleMap`] builds that
//! tangent-and-arc visibility graph (point-to-circle tangents, the four bitangents of every
//! pair of circles, arcs between consecutive tangent points of a circle) and runs Dijkstra
//! on it. This gives d̄_ij of Sec. 3.1 ("the shortest travelling distance ... without
//! consideration of the inter-agent collision avoidance constraints").

use std::collections::BinaryHeap;

/// A point or vector in the plane, metres.
pub type Vec2 = [f64; 2];

pub fn sub(a: Vec2, b: Vec2) -> Vec2 {
    [a[0] - b[0], a[1] - b[1]]
}
pub fn add(a: Vec2, b: Vec2) -> Vec2 {
    [a[0] + b[0], a[1] + b[1]]
}
pub fn scale(a: Vec2, k: f64) -> Vec2 {
    [a[0] * k, a[1] * k]
}
pub fn dot(a: Vec2, b: Vec2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}
pub fn norm(a: Vec2) -> f64 {
    a[0].hypot(a[1])
}
pub fn dist(a: Vec2, b: Vec2) -> f64 {
    norm(sub(a, b))
}

/// The point of the segment `p`–`q` nearest to `c`.
pub fn nearest_on_segment(c: Vec2, p: Vec2, q: Vec2) -> Vec2 {
    let d = sub(q, p);
    let len2 = dot(d, d);
    if len2 == 0.0 {
        return p;
    }
    let t = (dot(sub(c, p), d) / len2).clamp(0.0, 1.0);
    add(p, scale(d, t))
}

/// Distance from `c` to the segment `p`–`q`.
pub fn point_segment_distance(c: Vec2, p: Vec2, q: Vec2) -> f64 {
    dist(c, nearest_on_segment(c, p, q))
}

/// The closed disc segment {y : n·y ≤ h} ∩ disc(c, r) (`n` a unit normal): where an
/// agent may be that is on one side of a line and within its reach of a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscSegment {
    pub normal: Vec2,
    pub h: f64,
    pub center: Vec2,
    pub radius: f64,
}

impl DiscSegment {
    /// The point of the segment nearest to `x`, or `None` if the segment is empty.
    pub fn nearest(&self, x: Vec2) -> Option<Vec2> {
        let (n, c, r) = (self.normal, self.center, self.radius);
        // How far the centre is beyond the line (negative: on the segment's side); beyond r
        // the disc misses the half-plane.
        let off = dot(n, c) - self.h;
        if off > r || r < 0.0 {
            return None;
        }
        let inside_h = |y: Vec2| dot(n, y) <= self.h + 1e-12 * (1.0 + self.h.abs());
        let inside_d = |y: Vec2| dist(y, c) <= r * (1.0 + 1e-12) + 1e-12;
        if inside_h(x) && inside_d(x) {
            return Some(x);
        }
        // The nearest point of the disc, if it is on the line's side; else of the half-plane,
        // if it is in the disc; else one of the two corners.
        let to_disc = {
            let d = dist(x, c);
            if d <= r {
                x
            } else {
                add(c, scale(sub(x, c), r / d))
            }
        };
        if inside_h(to_disc) {
            return Some(to_disc);
        }
        let excess = (dot(n, x) - self.h).max(0.0);
        let to_half = sub(x, scale(n, excess));
        if inside_d(to_half) {
            return Some(to_half);
        }
        let foot = sub(c, scale(n, off));
        let half_chord = (r * r - off * off).max(0.0).sqrt();
        let along = [-n[1], n[0]];
        let corners = [
            add(foot, scale(along, half_chord)),
            add(foot, scale(along, -half_chord)),
        ];
        let nearest = if dist(x, corners[0]) <= dist(x, corners[1]) {
            corners[0]
        } else {
            corners[1]
        };
        Some(nearest)
    }
}

/// A circular obstacle: the open disc of `radius` around `center` may not be entered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    pub center: Vec2,
    pub radius: f64,
}

/// Relative tolerance for "touching" a circle (tangent segments touch at one point).
const TOUCH: f64 = 1e-9;

impl Circle {
    fn slack(&self) -> f64 {
        TOUCH * self.radius.max(1.0)
    }
    /// True when `p` is strictly inside the disc (beyond the touch tolerance).
    pub fn contains(&self, p: Vec2) -> bool {
        dist(p, self.center) < self.radius - self.slack()
    }
    /// True when the segment enters the open disc.
    pub fn blocks(&self, p: Vec2, q: Vec2) -> bool {
        point_segment_distance(self.center, p, q) < self.radius - self.slack()
    }
    fn point_at(&self, angle: f64) -> Vec2 {
        [
            self.center[0] + self.radius * angle.cos(),
            self.center[1] + self.radius * angle.sin(),
        ]
    }
    fn angle_of(&self, p: Vec2) -> f64 {
        (p[1] - self.center[1]).atan2(p[0] - self.center[0])
    }
}

/// Why no path exists.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PathError {
    #[error("point ({0:.1}, {1:.1}) lies inside obstacle {2}")]
    InsideObstacle(f64, f64, usize),
    #[error("no obstacle-free path exists")]
    Unreachable,
}

/// A node of the visibility graph: a free point, or a point on circle `circle`.
#[derive(Debug, Clone, Copy)]
struct Node {
    p: Vec2,
    circle: Option<usize>,
}

/// The static part of the visibility graph: circles and their bitangent segments.
#[derive(Debug, Clone)]
pub struct ObstacleMap {
    circles: Vec<Circle>,
    /// Bitangent endpoints (nodes on circles) and the segments between them.
    static_nodes: Vec<Node>,
    static_edges: Vec<(usize, usize, f64)>,
}

impl ObstacleMap {
    pub fn new(circles: &[Circle]) -> Self {
        let mut map = ObstacleMap {
            circles: circles.to_vec(),
            static_nodes: Vec::new(),
            static_edges: Vec::new(),
        };
        for a in 0..circles.len() {
            for b in a + 1..circles.len() {
                for (pa, pb) in bitangents(&circles[a], &circles[b]) {
                    if map.segment_clear(pa, pb) {
                        let ia = map.static_nodes.len();
                        map.static_nodes.push(Node {
                            p: pa,
                            circle: Some(a),
                        });
                        map.static_nodes.push(Node {
                            p: pb,
                            circle: Some(b),
                        });
                        map.static_edges.push((ia, ia + 1, dist(pa, pb)));
                    }
                }
            }
        }
        map
    }

    pub fn circles(&self) -> &[Circle] {
        &self.circles
    }

    fn segment_clear(&self, p: Vec2, q: Vec2) -> bool {
        self.circles.iter().all(|c| !c.blocks(p, q))
    }

    /// Index of an obstacle containing `p`, if any.
    pub fn inside(&self, p: Vec2) -> Option<usize> {
        self.circles.iter().position(|c| c.contains(p))
    }

    /// Length of the shortest obstacle-avoiding path from `a` to `b`.
    pub fn path_length(&self, a: Vec2, b: Vec2) -> Result<f64, PathError> {
        self.shortest_path(a, b).map(|(len, _)| len)
    }

    /// Shortest obstacle-avoiding path from `a` to `b`: its length and a polyline along it.
    /// Arcs are replaced by circumscribed polygons (≤ 10° per side), so the polyline never
    /// enters an obstacle and is at most 0.26 % longer than the path.
    pub fn shortest_path(&self, a: Vec2, b: Vec2) -> Result<(f64, Vec<Vec2>), PathError> {
        for p in [a, b] {
            if let Some(k) = self.inside(p) {
                return Err(PathError::InsideObstacle(p[0], p[1], k));
            }
        }
        if self.segment_clear(a, b) {
            return Ok((dist(a, b), vec![a, b]));
        }
        let mut nodes = self.static_nodes.clone();
        let mut edges = self.static_edges.clone();
        let ia = nodes.len();
        nodes.push(Node { p: a, circle: None });
        let ib = nodes.len();
        nodes.push(Node { p: b, circle: None });
        for (from, p) in [(ia, a), (ib, b)] {
            for (k, c) in self.circles.iter().enumerate() {
                for t in point_tangents(c, p) {
                    if self.segment_clear(p, t) {
                        let it = nodes.len();
                        nodes.push(Node {
                            p: t,
                            circle: Some(k),
                        });
                        edges.push((from, it, dist(p, t)));
                    }
                }
            }
        }
        // Arcs between angularly consecutive nodes of each circle.
        for (k, c) in self.circles.iter().enumerate() {
            let mut on: Vec<(f64, usize)> = nodes
                .iter()
                .enumerate()
                .filter(|(_, n)| n.circle == Some(k))
                .map(|(i, n)| (c.angle_of(n.p), i))
                .collect();
            if on.len() < 2 {
                continue;
            }
            on.sort_by(|x, y| x.0.total_cmp(&y.0));
            for w in 0..on.len() {
                let (t0, i0) = on[w];
                let (mut t1, i1) = on[(w + 1) % on.len()];
                if t1 <= t0 {
                    t1 += std::f64::consts::TAU;
                }
                if self.arc_clear(k, t0, t1) {
                    edges.push((i0, i1, c.radius * (t1 - t0)));
                }
            }
        }
        let (len, path) = dijkstra(nodes.len(), &edges, ia, ib).ok_or(PathError::Unreachable)?;
        // Expand into a polyline, sampling arcs.
        let mut poly = vec![nodes[path[0]].p];
        for w in path.windows(2) {
            let (n0, n1) = (nodes[w[0]], nodes[w[1]]);
            if let (Some(k0), Some(k1)) = (n0.circle, n1.circle) {
                if k0 == k1 {
                    let c = &self.circles[k0];
                    let (t0, mut t1) = (c.angle_of(n0.p), c.angle_of(n1.p));
                    // Walk the arc the graph used (the shorter consistent with its length).
                    let seg_len = edges
                        .iter()
                        .filter(|e| (e.0 == w[0] && e.1 == w[1]) || (e.0 == w[1] && e.1 == w[0]))
                        .map(|e| e.2)
                        .fold(f64::INFINITY, f64::min);
                    let sweep = seg_len / c.radius;
                    let ccw = {
                        let mut d = t1 - t0;
                        while d < 0.0 {
                            d += std::f64::consts::TAU;
                        }
                        (d - sweep).abs() < 1e-6
                    };
                    t1 = if ccw { t0 + sweep } else { t0 - sweep };
                    let steps = ((sweep / 10f64.to_radians()).ceil() as usize).max(1);
                    let h = (t1 - t0) / steps as f64;
                    let outer = Circle {
                        center: c.center,
                        radius: c.radius / (h / 2.0).cos(),
                    };
                    for s in 0..steps {
                        poly.push(outer.point_at(t0 + h * (s as f64 + 0.5)));
                    }
                }
            }
            poly.push(n1.p);
        }
        Ok((len, poly))
    }

    fn arc_clear(&self, k: usize, t0: f64, t1: f64) -> bool {
        let c = &self.circles[k];
        let steps = 16;
        (0..=steps).all(|s| {
            let p = c.point_at(t0 + (t1 - t0) * s as f64 / steps as f64);
            self.circles
                .iter()
                .enumerate()
                .all(|(q, o)| q == k || !o.contains(p))
        })
    }
}

/// Tangent points on `c` seen from `p` (two; one if `p` is on the circle; none inside).
fn point_tangents(c: &Circle, p: Vec2) -> Vec<Vec2> {
    let d = dist(p, c.center);
    if d <= c.radius + c.slack() {
        return if d >= c.radius - c.slack() {
            vec![p]
        } else {
            vec![]
        };
    }
    let base = c.angle_of(p);
    let alpha = (c.radius / d).acos();
    vec![c.point_at(base + alpha), c.point_at(base - alpha)]
}

/// The (up to) four common tangents of two circles, as endpoint pairs.
fn bitangents(a: &Circle, b: &Circle) -> Vec<(Vec2, Vec2)> {
    let v = sub(b.center, a.center);
    let d = norm(v);
    let mut out = Vec::new();
    if d == 0.0 {
        return out;
    }
    let u = scale(v, 1.0 / d);
    let perp = [-u[1], u[0]];
    // Outer tangents: normal n with n·u = (ra - rb)/d, points a + ra n, b + rb n.
    // Inner tangents: n·u = (ra + rb)/d, points a + ra n, b - rb n.
    for (sign_b, cos_phi) in [
        (1.0, (a.radius - b.radius) / d),
        (-1.0, (a.radius + b.radius) / d),
    ] {
        if cos_phi.abs() > 1.0 {
            continue;
        }
        let sin_phi = (1.0 - cos_phi * cos_phi).max(0.0).sqrt();
        for s in [1.0, -1.0] {
            let n = add(scale(u, cos_phi), scale(perp, s * sin_phi));
            let pa = add(a.center, scale(n, a.radius));
            let pb = add(b.center, scale(n, sign_b * b.radius));
            out.push((pa, pb));
        }
    }
    out
}

fn dijkstra(
    n: usize,
    edges: &[(usize, usize, f64)],
    from: usize,
    to: usize,
) -> Option<(f64, Vec<usize>)> {
    let mut adj = vec![Vec::new(); n];
    for &(a, b, w) in edges {
        adj[a].push((b, w));
        adj[b].push((a, w));
    }
    #[derive(PartialEq)]
    struct Item(f64, usize);
    impl Eq for Item {}
    impl PartialOrd for Item {
        fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
            Some(self.cmp(o))
        }
    }
    impl Ord for Item {
        fn cmp(&self, o: &Self) -> std::cmp::Ordering {
            o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
        }
    }
    let mut best = vec![f64::INFINITY; n];
    let mut prev = vec![usize::MAX; n];
    let mut heap = BinaryHeap::new();
    best[from] = 0.0;
    heap.push(Item(0.0, from));
    while let Some(Item(d, u)) = heap.pop() {
        if d > best[u] {
            continue;
        }
        if u == to {
            break;
        }
        for &(v, w) in &adj[u] {
            let nd = d + w;
            if nd < best[v] {
                best[v] = nd;
                prev[v] = u;
                heap.push(Item(nd, v));
            }
        }
    }
    if !best[to].is_finite() {
        return None;
    }
    let mut path = vec![to];
    while *path.last()? != from {
        path.push(prev[*path.last()?]);
    }
    path.reverse();
    Some((best[to], path))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// The nearest point of a disc segment, against a brute-force search over a fine
    /// grid of its points, for points all round it.
    #[test]
    fn the_nearest_point_of_a_disc_segment() {
        let seg = DiscSegment {
            normal: [0.6, 0.8],
            h: 20.0,
            center: [10.0, -5.0],
            radius: 50.0,
        };
        let mut pts = Vec::new();
        for i in -200..=200 {
            for j in -200..=200 {
                let y = [10.0 + i as f64 * 0.25, -5.0 + j as f64 * 0.25];
                if dot(seg.normal, y) <= seg.h && dist(y, seg.center) <= seg.radius {
                    pts.push(y);
                }
            }
        }
        for k in 0..72 {
            let a = k as f64 * 5.0 * PI / 180.0;
            for rho in [10.0, 40.0, 80.0, 200.0] {
                let x = [10.0 + rho * a.cos(), -5.0 + rho * a.sin()];
                let q = seg.nearest(x).unwrap();
                assert!(dot(seg.normal, q) <= seg.h + 1e-9, "{x:?}: {q:?}");
                assert!(dist(q, seg.center) <= seg.radius + 1e-9, "{x:?}: {q:?}");
                let best = pts
                    .iter()
                    .map(|&y| dist(x, y))
                    .fold(f64::INFINITY, f64::min);
                assert!(dist(x, q) <= best + 1e-9, "{x:?}: {q:?}");
                assert!(dist(x, q) >= best - 0.36, "{x:?}: {q:?} ({best})");
                // Every point of the segment is on the far side of the plane through q.
                if dist(x, q) > 1e-9 {
                    let n = scale(sub(x, q), 1.0 / dist(x, q));
                    assert!(pts.iter().all(|&y| dot(n, sub(y, q)) <= 1e-9), "{x:?}");
                }
            }
        }
        // Beyond the disc's far side from the line: empty.
        let empty = DiscSegment { h: -50.0, ..seg };
        assert_eq!(empty.nearest([0.0, 0.0]), None);
    }

    fn polyline_len(p: &[Vec2]) -> f64 {
        p.windows(2).map(|w| dist(w[0], w[1])).sum()
    }

    #[test]
    fn free_space_is_straight() {
        let m = ObstacleMap::new(&[]);
        assert_eq!(m.path_length([0.0, 0.0], [3.0, 4.0]).unwrap(), 5.0);
    }

    #[test]
    fn around_one_circle_matches_closed_form() {
        let (d, r) = (200.0, 60.0);
        let m = ObstacleMap::new(&[Circle {
            center: [0.0, 0.0],
            radius: r,
        }]);
        let got = m.path_length([-d, 0.0], [d, 0.0]).unwrap();
        let alpha = (r / d).acos();
        let want = 2.0 * (d * d - r * r).sqrt() + r * (PI - 2.0 * alpha);
        assert!((got - want).abs() < 1e-9, "{got} vs {want}");
    }

    #[test]
    fn polyline_stays_outside_and_is_not_longer() {
        let circles = [
            Circle {
                center: [500.0, 100.0],
                radius: 60.0,
            },
            Circle {
                center: [600.0, -50.0],
                radius: 60.0,
            },
            Circle {
                center: [560.0, 30.0],
                radius: 30.0,
            },
        ];
        let m = ObstacleMap::new(&circles);
        for k in 0..40 {
            let a = [0.0, -200.0 + 10.0 * k as f64];
            let b = [1100.0, 150.0 - 8.0 * k as f64];
            let (len, poly) = m.shortest_path(a, b).unwrap();
            assert!(len >= dist(a, b) - 1e-9);
            let pl = polyline_len(&poly);
            assert!(pl >= len - 1e-6, "polyline {pl} shorter than path {len}");
            assert!(
                pl <= len * 1.0026,
                "polyline {pl} much longer than path {len}"
            );
            for w in poly.windows(2) {
                for c in &circles {
                    assert!(point_segment_distance(c.center, w[0], w[1]) >= c.radius - 1e-6);
                }
            }
        }
    }

    #[test]
    fn inside_is_an_error() {
        let m = ObstacleMap::new(&[Circle {
            center: [0.0, 0.0],
            radius: 10.0,
        }]);
        assert!(matches!(
            m.path_length([1.0, 1.0], [50.0, 0.0]),
            Err(PathError::InsideObstacle(..))
        ));
    }

    #[test]
    fn start_on_circle_boundary() {
        let m = ObstacleMap::new(&[Circle {
            center: [0.0, 0.0],
            radius: 10.0,
        }]);
        let got = m.path_length([-10.0, 0.0], [10.0, 0.0]).unwrap();
        assert!((got - 10.0 * PI).abs() < 1e-6, "{got}");
    }
}
