//! The linear safe corridor of one agent's iteration: the half-planes of Problem 6 (Eq. 37
//! and 38, built so that the agent's current plan satisfies every one of them).
//!
//! **Steps, in continuous time.** Within a step of length h each agent moves on a parabola
//! that leaves the chord between the step's end points by at most U_max·h²/8, and the
//! relative motion of two agents leaves the chord of their relative positions by at most
//! U_max·h²/4 (their accelerations differ by at most 2·U_max). So a half-plane that holds
//! both end points of a step with that much to spare holds the whole step. On the horizon's
//! fine steps (h = Δt: 0.75 m and 0.375 m with the paper's numbers) the planes act on the
//! end points with these margins; on the coarse steps beyond (guidance only, obstacles only)
//! on the three control points of the step's Bézier form ([`super::hull`]), which bound it
//! exactly.
//!
//! **Neighbours** (Eq. 37). For each neighbour j and each step k of the safe part, take the
//! relative positions Δ_m = p^i − p^j at both ends of the step in the current plans. The
//! point of the chord between them nearest to the origin gives the unit normal n (from j
//! towards i) and the distance d, which the invariant keeps ≥ r_col + U_max·h²/4. With
//! r = min(r_col + U_max·h²/4 + δ, d) and the slack g_m = n·Δ_m − r ≥ 0, agent i's new end
//! points must satisfy n·p^i_m ≥ n·p̄^i_m − α_i g_m: it may move towards j by its share α_i
//! of each slack. Agent j builds the same plane (the pair's data in the same order, the
//! normal negated) with its share α_j = 1 − α_i, so any new plans of both keep
//! n·(p^i_m − p^j_m) ≥ r at both ends, and their whole step r − U_max·h²/4 ≥ r_col apart —
//! and each new plan keeps that from the other's current plan too. The shares split the
//! slack by how much each agent heads into the other (towards its goal): a follower takes
//! nearly all of the gap to the agent ahead, a head-on pair half each; an agent takes all of
//! it against a neighbour that has stopped (it will not move).
//!
//! **Obstacles** (Eq. 38). For each step and obstacle, the nearest point of the current
//! step's chord (or control triangle) to the centre gives a half-plane that holds it and
//! keeps R + δ (plus the bow) from the centre, or the current distance if less; its normal
//! is turned towards where the agent's guidance path is at that step, as far as the current
//! step still satisfies it, which lets a plan wrap around an obstacle in few iterations.
//!
//! **Pruning, exactly.** Steps that two agents (or an agent and an obstacle) cannot reach at
//! the same time get no plane (an agent is within V_max·t of its start at time t); and of the
//! planes on one point, those implied by the others within the square that point cannot
//! leave are dropped ([`super::hull::needed`]). Neither changes the feasible set.

use super::convex::{Branch, HalfPlane, Point};
use super::grid::Grid;
use super::hull::{self, Side};
use super::plan::Plan;
use super::swarm::TOLERANCE;
use crate::geometry::{dist, dot, norm, scale, sub, Circle, Vec2};
use protocol::AgentId;

/// A neighbour's current safe part, as it published it.
#[derive(Debug, Clone, Copy)]
pub struct Peer<'a> {
    pub id: AgentId,
    /// Positions and velocities of its safe states 0..=inner.
    pub p: &'a [Vec2],
    pub v: &'a [Vec2],
    /// Its goal in this round.
    pub goal: Vec2,
    /// It has stopped: it keeps this plan.
    pub fixed: bool,
}

/// Geometry of the corridor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Margins {
    pub r_col: f64,
    /// δ: the planes keep r_col + δ (and R + δ from obstacles) where the current plans allow.
    pub delta: f64,
    pub v_max: f64,
    pub u_max: f64,
}

impl Margins {
    /// How far two agents' relative motion leaves its chord within a step of length h.
    pub fn pair_bow(&self, h: f64) -> f64 {
        0.25 * self.u_max * h * h
    }
    /// How far one agent's motion leaves its chord within a step of length h.
    pub fn bow(&self, h: f64) -> f64 {
        0.125 * self.u_max * h * h
    }
}

/// How far a head-on pair's plane is turned counterclockwise (rad): the right-hand rule.
const RIGHT_HAND: f64 = 0.44;
/// A pair is head-on when each heads into the other by more than this (the cosine of the
/// angle between its heading and the line to the other).
const HEAD_ON: f64 = 0.3;

/// Steps whose bow is at most this use their end points (with the bow as margin); longer
/// ones their control triangle (m).
const CHORD_BOW: f64 = 1.0;

/// One neighbour's plane at one step, as the agent's iteration sees it (for diagnostics and
/// the right-hand rule).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    pub peer: usize,
    pub step: usize,
    /// Unit normal from the neighbour towards the agent.
    pub normal: Vec2,
    /// Distance of the current relative chord from the origin, less the step's bow: the
    /// separation the step is sure to keep.
    pub distance: f64,
}

/// The invariant on one pair of safe parts ([`super`]): on every safe step, the chord of
/// the pair's relative positions keeps at least r_col plus the step's pair bow from the
/// origin (so the relative motion keeps r_col in continuous time). Returns the least excess
/// over the steps: negative when the invariant fails.
pub fn pair_margin(grid: &Grid, a: &Plan, b: &Plan, m: &Margins) -> f64 {
    (0..grid.inner)
        .map(|k| {
            let (x, y) = (safe_chord(a, k), safe_chord(b, k));
            let rel = [sub(x[0], y[0]), sub(x[1], y[1])];
            let q = hull::nearest_point(&[rel[0], rel[1], rel[1]], [0.0, 0.0]);
            norm(q) - m.r_col - m.pair_bow(grid.dt[k])
        })
        .fold(f64::INFINITY, f64::min)
}

/// The invariant on one safe part and the obstacles: every safe step's chord keeps at least
/// R plus the step's bow from each centre. Returns the least excess (negative: it fails).
pub fn obstacle_margin(grid: &Grid, a: &Plan, obstacles: &[Circle], m: &Margins) -> f64 {
    let mut least = f64::INFINITY;
    for k in 0..grid.inner {
        let x = safe_chord(a, k);
        for o in obstacles {
            let q = hull::nearest_point(&[x[0], x[1], x[1]], o.center);
            least = least.min(dist(q, o.center) - o.radius - m.bow(grid.dt[k]));
        }
    }
    least
}

/// The end points of safe step k of a plan.
pub fn safe_chord(plan: &Plan, k: usize) -> [Vec2; 2] {
    [plan.safe_p(k), plan.safe_p(k + 1)]
}

/// The control points of main step k of a plan.
pub fn main_step(grid: &Grid, plan: &Plan, k: usize) -> [Vec2; 3] {
    hull::control_points(plan.p[k], plan.v[k], grid.dt[k], plan.p[k + 1])
}

fn point(branch: Branch, state: usize, mid: bool) -> Point {
    Point { branch, state, mid }
}

/// Time from the grid's start to the end of step k.
fn reach_time(grid: &Grid, k: usize) -> f64 {
    grid.dt[..=k].iter().sum()
}

/// The half-planes of agent `me` (bound for `goal`) against its neighbours (see the module
/// docs), and the contacts they come from. `own` holds the positions of the agent's current
/// safe states 0..=inner. Planes against a neighbour that has stopped are turned towards
/// `guide` (the guidance position of every state; empty: not turned).
pub fn neighbour_planes(
    grid: &Grid,
    me: AgentId,
    goal: Vec2,
    guide: &[Vec2],
    own: &[Vec2],
    peers: &[Peer],
    m: &Margins,
) -> (Vec<HalfPlane>, Vec<Contact>) {
    let mut out = Vec::new();
    let mut contacts = Vec::new();
    let p0 = own[0];
    for (q, peer) in peers.iter().enumerate() {
        let gap0 = dist(p0, peer.p[0]);
        for k in 0..grid.inner {
            let bow = m.pair_bow(grid.dt[k]);
            let r_target = m.r_col + bow + m.delta;
            // Both within V_max·t of their starts: too far apart to meet by step k's end.
            if gap0 > 2.0 * m.v_max * reach_time(grid, k) + r_target {
                continue;
            }
            let mine = [own[k], own[k + 1]];
            let theirs = [peer.p[k], peer.p[k + 1]];
            if peer.fixed {
                // It will not move: the plane is this agent's alone, turned towards its
                // guidance like an obstacle's.
                let rel = [sub(mine[0], theirs[0]), sub(mine[1], theirs[1])];
                let towards = guide.get(k + 1).map(|g| sub(*g, theirs[1]));
                let Some((n, off)) = turned_plane(&rel, [0.0, 0.0], r_target, towards) else {
                    continue;
                };
                let d = hull::nearest_point(&[rel[0], rel[1], rel[1]], [0.0, 0.0]);
                contacts.push(Contact {
                    peer: q,
                    step: k,
                    normal: n,
                    distance: norm(d) - bow,
                });
                // The agent alone keeps the gap: it may fall short of its plane by no more
                // than the plane's margin over r_col + bow.
                let tolerance = TOLERANCE.min(off - m.r_col - bow).max(0.0);
                for (e, there) in theirs.iter().enumerate() {
                    if k + e == 0 {
                        continue;
                    }
                    out.push(HalfPlane {
                        point: point(Branch::Safe, k + e, false),
                        normal: n,
                        offset: off + dot(n, *there),
                        tolerance,
                    });
                }
                continue;
            }
            // The pair's relative step in one order for both agents (the lower id first).
            let (lo, hi, sign) = if me < peer.id {
                (&mine, &theirs, 1.0)
            } else {
                (&theirs, &mine, -1.0)
            };
            let rel = [sub(lo[0], hi[0]), sub(lo[1], hi[1])];
            let Some((d, n_lo)) = hull::separation(&[rel[0], rel[1], rel[1]]) else {
                // The current plans touch: no plane keeps both; the invariant rules it out.
                continue;
            };
            let heads = if me < peer.id {
                rel_heads(lo[1], goal, hi[1], peer.goal)
            } else {
                rel_heads(lo[1], peer.goal, hi[1], goal)
            };
            // Right-hand rule: a pair heading into each other gets its plane turned
            // counterclockwise (for both, each from its own side), as far as their current
            // chord allows: moving on towards each other then means stepping to the right,
            // and they pass each other that way round instead of stopping face to face.
            let n_lo = if -dot(n_lo, heads[0]) > HEAD_ON && dot(n_lo, heads[1]) > HEAD_ON {
                let base = n_lo[1].atan2(n_lo[0]);
                let (_, hi_a) = arc(&rel, [0.0, 0.0], r_target.min(d), base);
                let turn = RIGHT_HAND.min(hi_a.max(0.0)) * (1.0 - 1e-9);
                [(base + turn).cos(), (base + turn).sin()]
            } else {
                n_lo
            };
            let d = dot(n_lo, rel[0]).min(dot(n_lo, rel[1]));
            let n = scale(n_lo, sign);
            contacts.push(Contact {
                peer: q,
                step: k,
                normal: n,
                distance: d - bow,
            });
            let r = r_target.min(d);
            let share = if me < peer.id {
                share(n_lo, &heads)
            } else {
                1.0 - share(n_lo, &heads)
            };
            // Both agents may each fall short by this: together by no more than the plane's
            // margin over r_col + bow (both compute the same r, bit for bit).
            let tolerance = TOLERANCE.min(0.5 * (r - m.r_col - bow)).max(0.0);
            for e in 0..2 {
                let state = k + e;
                if state == 0 {
                    continue; // the start state is given
                }
                // n·Δ in the pair's own order: both agents compute the same slack, bit for
                // bit.
                let slack = (dot(n_lo, rel[e]) - r).max(0.0);
                out.push(HalfPlane {
                    point: point(Branch::Safe, state, false),
                    normal: n,
                    offset: dot(n, mine[e]) - share * slack,
                    tolerance,
                });
            }
        }
    }
    (out, contacts)
}

/// The unit headings of a pair from the ends of their current steps to their goals, the
/// lower id's first.
fn rel_heads(lo: Vec2, lo_goal: Vec2, hi: Vec2, hi_goal: Vec2) -> [Vec2; 2] {
    let unit = |a: Vec2, b: Vec2| {
        let d = sub(b, a);
        let n = norm(d);
        if n > 1e-6 {
            scale(d, 1.0 / n)
        } else {
            [0.0, 0.0]
        }
    };
    [unit(lo, lo_goal), unit(hi, hi_goal)]
}

/// The lower id's share of a pair's slack: the agent that heads into the other (a follower,
/// say) needs the gap, the one that heads away does not; a head-on pair shares it evenly.
/// Both agents compute it from the same data in the same order (`n_lo` points from the
/// higher id towards the lower).
fn share(n_lo: Vec2, heads: &[Vec2; 2]) -> f64 {
    const EVEN: f64 = 0.05;
    let want_lo = (-dot(n_lo, heads[0])).max(0.0);
    let want_hi = dot(n_lo, heads[1]).max(0.0);
    (want_lo + EVEN) / (want_lo + want_hi + 2.0 * EVEN)
}

/// The half-plane keeping the step with current points `pts` (its chord's ends, or its
/// control triangle) `r` from the centre of `o`, turned towards `towards` (where the agent's
/// guidance is at that step) as far as `pts` still satisfy it. `None` when the current step
/// is not clear of the centre.
fn obstacle_plane(pts: &[Vec2], o: &Circle, r: f64, towards: Option<Vec2>) -> Option<(Vec2, f64)> {
    turned_plane(pts, o.center, r, towards)
}

/// `a` wrapped into (−π, π].
fn wrap(a: f64) -> f64 {
    let mut x = a;
    while x > std::f64::consts::PI {
        x -= std::f64::consts::TAU;
    }
    while x <= -std::f64::consts::PI {
        x += std::f64::consts::TAU;
    }
    x
}

/// The turns (angles from the direction `base`) of the unit normals n with
/// n·(x − center) ≥ r for every point x of `pts`: each point admits the normals within
/// acos(r/|x − center|) of its own direction; the interval of their intersection.
fn arc(pts: &[Vec2], center: Vec2, r: f64, base: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (-std::f64::consts::PI, std::f64::consts::PI);
    for x in pts {
        let e = sub(*x, center);
        let len = norm(e);
        let half = (r / len).clamp(-1.0, 1.0).acos();
        let c = wrap(e[1].atan2(e[0]) - base);
        lo = lo.max(c - half);
        hi = hi.min(c + half);
    }
    (lo, hi)
}

/// The half-plane keeping the points `pts` (a chord's ends or a control triangle) `r` from
/// `center` (or as far as they are, if less), its normal turned from the nearest point's
/// direction towards `towards` as far as `pts` still satisfy it: n·x ≥ offset.
fn turned_plane(pts: &[Vec2], center: Vec2, r: f64, towards: Option<Vec2>) -> Option<(Vec2, f64)> {
    let o = Circle { center, radius: r };
    let tri = [pts[0], pts[1], *pts.last()?];
    let q = hull::nearest_point(&tri, o.center);
    let d = dist(q, o.center);
    if d <= 0.0 {
        return None;
    }
    let r = r.min(d);
    let n_star = scale(sub(q, o.center), 1.0 / d);
    let base = n_star[1].atan2(n_star[0]);
    let (lo, hi) = arc(pts, center, r, base);
    // Turned only when the nearest point's plane shuts out where the guidance is (the way
    // lies round the centre): otherwise that plane leaves the most room.
    let turn = match towards {
        Some(t) if dist(t, o.center) > 0.0 && lo <= hi && dot(n_star, sub(t, o.center)) < r => {
            let e = sub(t, o.center);
            wrap(e[1].atan2(e[0]) - base).clamp(lo.min(0.0), hi.max(0.0))
        }
        _ => 0.0,
    };
    // Keep a hair inside the admissible arc: rounding must not make the current step
    // violate its own plane.
    let a = base + turn * (1.0 - 1e-9);
    let n = [a.cos(), a.sin()];
    // Offset: the smaller of r and what the current step allows along the turned normal.
    let allowed = pts
        .iter()
        .map(|x| dot(n, sub(*x, o.center)))
        .fold(f64::INFINITY, f64::min);
    Some((n, dot(n, o.center) + r.min(allowed)))
}

/// The half-planes keeping every step of the safe part out of the obstacles (hard, see the
/// module docs), and those keeping the main branch's guidance beyond the stop point on the
/// side of each obstacle that `guide` (the guidance position of every main state) takes:
/// soft, for the guidance only has to point the way (built from the guide, not from the
/// current plan, so that a plan whose guidance went round the other side is not held to
/// it).
pub fn obstacle_planes(
    grid: &Grid,
    own: &Plan,
    obstacles: &[Circle],
    guide: &[Vec2],
    m: &Margins,
) -> (Vec<HalfPlane>, Vec<HalfPlane>) {
    let mut hard = Vec::new();
    let p0 = own.safe_p(0);
    for k in 0..grid.inner {
        let t = reach_time(grid, k);
        let bow = m.bow(grid.dt[k]);
        let pts = safe_chord(own, k);
        for o in obstacles {
            if dist(p0, o.center) - o.radius > m.v_max * t + bow + m.delta {
                continue;
            }
            let towards = guide.get(k + 1).copied();
            if let Some((n, offset)) = obstacle_plane(&pts, o, o.radius + bow + m.delta, towards) {
                let tolerance = TOLERANCE
                    .min(offset - dot(n, o.center) - o.radius - bow)
                    .max(0.0);
                for state in [k, k + 1].into_iter().filter(|&s| s > 0) {
                    hard.push(HalfPlane {
                        point: point(Branch::Safe, state, false),
                        normal: n,
                        offset,
                        tolerance,
                    });
                }
            }
        }
    }
    let mut soft = Vec::new();
    let tail_from = grid.stop_from().unwrap_or(grid.steps());
    for k in tail_from..grid.steps() {
        let (Some(&g0), Some(&g1)) = (guide.get(k), guide.get(k + 1)) else {
            break;
        };
        let h = grid.dt[k];
        let chord = m.bow(h) <= CHORD_BOW;
        let vars: &[Point] = if chord {
            &[
                point(Branch::Main, k, false),
                point(Branch::Main, k + 1, false),
            ]
        } else {
            &[
                point(Branch::Main, k, false),
                point(Branch::Main, k, true),
                point(Branch::Main, k + 1, false),
            ]
        };
        let margin = if chord { m.bow(h) } else { 0.0 };
        for o in obstacles {
            // The guide's step, nearest to the centre, gives the side.
            let q = hull::nearest_point(&[g0, g1, g1], o.center);
            let d = dist(q, o.center);
            if d <= 0.0 || d > o.radius + m.v_max * h + 50.0 {
                continue;
            }
            let n = scale(sub(q, o.center), 1.0 / d);
            let offset = dot(n, o.center) + o.radius + margin + m.delta;
            for pt in vars.iter().filter(|pt| pt.state > 0) {
                soft.push(HalfPlane {
                    point: *pt,
                    normal: n,
                    offset,
                    tolerance: 0.0,
                });
            }
        }
    }
    (hard, soft)
}

/// Drops the half-planes implied by the others on the same control point within the square
/// that point cannot leave (V_max·t around the start, plus half a step for a middle point):
/// the feasible set is unchanged.
pub fn reduce(grid: &Grid, p0: Vec2, v_max: f64, planes: &[HalfPlane]) -> Vec<HalfPlane> {
    let times = grid.times();
    let mut by_point: std::collections::BTreeMap<(Branch, usize, bool), Vec<usize>> =
        std::collections::BTreeMap::new();
    for (i, h) in planes.iter().enumerate() {
        // Safe and main states before the stop point are the same variables.
        let branch = match (h.point.branch, grid.stop_from()) {
            (Branch::Safe, Some(b)) if h.point.state <= b => Branch::Main,
            (Branch::Safe, None) => Branch::Main,
            (br, _) => br,
        };
        by_point
            .entry((branch, h.point.state, h.point.mid))
            .or_default()
            .push(i);
    }
    let mut keep = vec![false; planes.len()];
    for ((_, state, mid), idx) in by_point {
        if idx.len() <= 2 {
            for i in idx {
                keep[i] = true;
            }
            continue;
        }
        let t = times[state] - times[0];
        let extra = if mid { 0.5 * grid.dt[state] } else { 0.0 };
        let half = v_max * (t + extra) + 1.0;
        let sides: Vec<Side> = idx
            .iter()
            .map(|&i| Side {
                normal: planes[i].normal,
                offset: planes[i].offset,
            })
            .collect();
        for (s, need) in idx.iter().zip(hull::needed(p0, half, &sides)) {
            if need {
                keep[*s] = true;
            }
        }
    }
    planes
        .iter()
        .zip(keep)
        .filter_map(|(h, k)| k.then_some(*h))
        .collect()
}
