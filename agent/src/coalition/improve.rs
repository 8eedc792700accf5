//! The max-min improvement phase after Algorithm 1 (beyond the paper): an agent
//! proposes a change that involves itself when it raises the sorted RSI vector
//! lexicographically (leximin):
//! - a single move of itself to another coalition;
//! - a swap of itself with an agent of another coalition;
//! - a chain into the poorest task: it joins the task of minimum RSI and an agent of a third
//!   coalition takes its place;
//! - with the wide neighbourhood ([`Neighbourhood::Wide`], the default), exchanges of two
//!   for one and one for two with another coalition and three-cycles, where they touch the
//!   poorest task.
//!
//! Proposals are arbitrated by the same distributed mutex as Algorithm 2 (one accepted
//! change per evolution), and the phase ends when every agent is satisfied: no candidate
//! involving it improves. Each accepted change raises the sorted vector by more than a
//! tolerance, so the phase ends; the minimum RSI never falls.

use std::cmp::Ordering;

use crate::mission::Instance;
use crate::partition::{task_slot, Partition, VOID};

/// Absolute tolerance on RSIs (dimensionless, order 1) below which two values are equal.
const TOL: f64 = 1e-9;

/// Leximin order of two RSI vectors (compared sorted ascending), with tolerance.
pub fn leximin_cmp(a: &[f64], b: &[f64]) -> Ordering {
    let mut x = a.to_vec();
    let mut y = b.to_vec();
    x.sort_by(f64::total_cmp);
    y.sort_by(f64::total_cmp);
    sorted_cmp(&x, &y)
}

/// [`leximin_cmp`] of vectors already sorted ascending.
fn sorted_cmp(x: &[f64], y: &[f64]) -> Ordering {
    for (u, v) in x.iter().zip(y) {
        if (u - v).abs() > TOL * u.abs().max(v.abs()).max(1.0) {
            return u.total_cmp(v);
        }
    }
    Ordering::Equal
}

/// Most coalitions one candidate touches.
const TOUCH: usize = 4;

/// Whether replacing the values `x` of some coordinates by `y` raises the leximin order
/// (leximin is separable: the unchanged coordinates do not matter), beyond the tolerance.
fn improves(x: &[f64], y: &[f64]) -> bool {
    let mut xs = [f64::INFINITY; TOUCH];
    let mut ys = [f64::INFINITY; TOUCH];
    xs[..x.len()].copy_from_slice(x);
    ys[..y.len()].copy_from_slice(y);
    xs.sort_by(f64::total_cmp);
    ys.sort_by(f64::total_cmp);
    for (u, v) in ys.iter().zip(&xs).take(x.len().max(y.len())) {
        if (u - v).abs() > TOL * u.abs().max(v.abs()).max(1.0) {
            return u > v;
        }
    }
    false
}

/// Which candidates the improvement phase considers (each involves the proposing agent
/// `me`, of coalition a).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Neighbourhood {
    /// A move of `me` to another task, a swap of `me` with an agent of another coalition,
    /// and a chain into the poorest task (`me` joins it, an agent of a third coalition
    /// takes `me`'s place).
    Basic,
    /// Basic, plus exchanges of two for one and one for two between `me`'s coalition and
    /// another (`me` and a partner of its coalition move together, with or without one
    /// agent coming back; or `me` moves and two agents of the other coalition come back)
    /// and three-cycles (`me` to b, an agent of b to c, an agent of c to a), the wide
    /// ones only where they touch the poorest task.
    Wide,
}

/// The best improving candidate involving agent `me`, as the new partition. A candidate
/// changes at most four RSIs, so each is judged in O(1) (separability of leximin); among
/// improving candidates the one whose resulting RSI vector is leximin-best wins (the first
/// found on ties).
pub fn best_move(inst: &Instance, p: &Partition, me: usize) -> Option<Partition> {
    best_move_among(inst, p, me, Neighbourhood::Wide, None)
}

/// [`best_move`] in a given neighbourhood.
pub fn best_move_in(
    inst: &Instance,
    p: &Partition,
    me: usize,
    hood: Neighbourhood,
) -> Option<Partition> {
    best_move_among(inst, p, me, hood, None)
}

/// At most three agents and their destinations.
type Moves = [(usize, u16); 3];

/// [`best_move`] restricted to candidates that touch a coalition flagged in `only` (indexed
/// by slot) besides `me`'s own, or all when `None`.
fn best_move_among(
    inst: &Instance,
    p: &Partition,
    me: usize,
    hood: Neighbourhood,
    only: Option<&[bool]>,
) -> Option<Partition> {
    let t = inst.n_tasks;
    let base = inst.rsi(p);
    let gain = |i: usize, s: u16| -> f64 {
        if s == VOID {
            0.0
        } else {
            let j = s as usize - 1;
            inst.w(i, j) / inst.r[j]
        }
    };
    let a = p[me];
    let jmin = (0..t).min_by(|&x, &y| base[x].total_cmp(&base[y]).then(x.cmp(&y)));
    let min_slot = jmin.map_or(VOID, task_slot);
    // The current RSIs sorted once; a candidate's sorted vector is this with its (at most
    // four) changed entries replaced, merged in O(n_t) without sorting.
    let mut sorted_base: Vec<(f64, usize)> = base
        .iter()
        .copied()
        .enumerate()
        .map(|(j, v)| (v, j))
        .collect();
    sorted_base.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut cand_buf: Vec<f64> = Vec::with_capacity(t);
    let mut best_buf: Vec<f64> = Vec::with_capacity(t);
    // The moves of the best candidate, whose sorted vector is in `best_buf`.
    let mut best: Option<(Moves, usize)> = None;
    let mut consider = |mv: &[(usize, u16)]| {
        // No move puts an agent into a task it brings nothing to (one out of its reach).
        if mv
            .iter()
            .any(|&(k, dest)| dest != VOID && gain(k, dest) <= 0.0)
        {
            return;
        }
        // Coordinate changes: (task, delta), at most four.
        let mut ch: [(usize, f64); TOUCH] = [(0, 0.0); TOUCH];
        let mut m = 0;
        let mut add = |slot: u16, d: f64| {
            if slot == VOID {
                return;
            }
            let j = slot as usize - 1;
            if let Some(e) = ch[..m].iter_mut().find(|e| e.0 == j) {
                e.1 += d;
            } else {
                ch[m] = (j, d);
                m += 1;
            }
        };
        for &(k, dest) in mv {
            add(p[k], -gain(k, p[k]));
            add(dest, gain(k, dest));
        }
        let mut x = [0.0; TOUCH];
        let mut y = [0.0; TOUCH];
        for (q, &(j, d)) in ch[..m].iter().enumerate() {
            x[q] = base[j];
            y[q] = base[j] + d;
        }
        if !improves(&x[..m], &y[..m]) {
            return;
        }
        // Among improving candidates, the leximin-best resulting RSI vector wins.
        let mut ins = y;
        ins[..m].sort_by(f64::total_cmp);
        cand_buf.clear();
        let mut q = 0;
        for &(v, j) in &sorted_base {
            if ch[..m].iter().any(|e| e.0 == j) {
                continue;
            }
            while q < m && ins[q] <= v {
                cand_buf.push(ins[q]);
                q += 1;
            }
            cand_buf.push(v);
        }
        cand_buf.extend_from_slice(&ins[q..m]);
        if best.is_none() || sorted_cmp(&cand_buf, &best_buf) == Ordering::Greater {
            std::mem::swap(&mut cand_buf, &mut best_buf);
            let mut moves: Moves = [(0, VOID); 3];
            moves[..mv.len()].copy_from_slice(mv);
            best = Some((moves, mv.len()));
        }
    };
    let wanted = |s: u16| only.is_none_or(|o| o[s as usize]);
    // Single moves of `me`.
    for j in 0..t {
        let b = task_slot(j);
        if b != a && wanted(b) {
            consider(&[(me, b)]);
        }
    }
    for (k, &c) in p.iter().enumerate() {
        if c == a || k == me {
            continue;
        }
        // Swap: `me` takes k's coalition, k takes `me`'s.
        if wanted(c) {
            consider(&[(me, c), (k, a)]);
        }
        // Chain: `me` joins the poorest task, k (from a third coalition) takes its place.
        if a != VOID
            && min_slot != VOID
            && min_slot != a
            && c != min_slot
            && (wanted(min_slot) || wanted(c))
        {
            consider(&[(me, min_slot), (k, a)]);
        }
    }
    if hood == Neighbourhood::Wide && a != VOID && min_slot != VOID {
        // No touched RSI may fall below the poorest task's (every wide candidate touches
        // it), so partial sums prune the nested loops (gains are w̄ ≥ 0 in the mission
        // model; with negative ones the pruning only skips candidates).
        let floor = base[jmin.unwrap_or(0)];
        let floor = floor - TOL * floor.abs().max(1.0);
        let rsi = |s: u16| base[s as usize - 1];
        // Every task's members, by their gain there, ascending.
        let mut by_task: Vec<Vec<usize>> = vec![Vec::new(); t];
        for (k, &c) in p.iter().enumerate() {
            if c != VOID {
                by_task[c as usize - 1].push(k);
            }
        }
        for (j, v) in by_task.iter_mut().enumerate() {
            let s = task_slot(j);
            v.sort_by(|&x, &y| gain(x, s).total_cmp(&gain(y, s)).then(x.cmp(&y)));
        }
        let members = |s: u16| &by_task[s as usize - 1];
        let mates: Vec<usize> = members(a).iter().copied().filter(|&k| k != me).collect();
        let left_a = rsi(a) - gain(me, a);
        for j in 0..t {
            let b = task_slot(j);
            if b == a {
                continue;
            }
            let others = members(b);
            let into_b = rsi(b) + gain(me, b);
            // Exchanges between a and b touch the poorest task only if one of them is it.
            if wanted(b) && (a == min_slot || b == min_slot) {
                let best_back = others.iter().map(|&l| gain(l, a)).fold(0.0, f64::max);
                let least_out = others.first().map_or(0.0, |&l| gain(l, b));
                for &k in &mates {
                    let (new_a, new_b) = (left_a - gain(k, a), into_b + gain(k, b));
                    // Two for none, then two for one.
                    consider(&[(me, b), (k, b)]);
                    if new_a + best_back < floor || new_b - least_out < floor {
                        continue;
                    }
                    for &l in others {
                        if new_b - gain(l, b) < floor {
                            break;
                        }
                        if new_a + gain(l, a) >= floor {
                            consider(&[(me, b), (k, b), (l, a)]);
                        }
                    }
                }
                // One for two: b keeps at least the floor, and the gains at b only grow
                // along `others`.
                for (x, &k) in others.iter().enumerate() {
                    if into_b - 2.0 * gain(k, b) < floor {
                        break;
                    }
                    for &l in &others[x + 1..] {
                        if into_b - gain(k, b) - gain(l, b) < floor {
                            break;
                        }
                        consider(&[(me, b), (k, a), (l, a)]);
                    }
                }
            }
            // Three-cycles a -> b -> c -> a through the poorest task.
            for jc in 0..t {
                let c = task_slot(jc);
                if c == a
                    || c == b
                    || !(wanted(b) || wanted(c))
                    || !(a == min_slot || b == min_slot || c == min_slot)
                {
                    continue;
                }
                let third = members(c);
                for &k in others {
                    if into_b - gain(k, b) < floor {
                        break;
                    }
                    let into_c = rsi(c) + gain(k, c);
                    for &l in third {
                        if into_c - gain(l, c) >= floor && left_a + gain(l, a) >= floor {
                            consider(&[(me, b), (k, c), (l, a)]);
                        }
                    }
                }
            }
        }
    }
    best.map(|(moves, n)| {
        let mut cand = p.clone();
        for &(k, dest) in &moves[..n] {
            cand[k] = dest;
        }
        cand
    })
}

/// One agent's incremental search for improving candidates. Whether a candidate improves
/// depends only on the RSIs of the coalitions it touches and on the agents' gains, so after
/// a search that found nothing, a new partition that leaves this agent's coalition and the
/// poorest task alone can only have created improving candidates that touch the coalitions
/// that changed: only those are searched. The answer is the same as [`best_move`]'s.
#[derive(Debug, Clone, Default)]
pub struct Improver {
    /// The last partition searched and its neighbourhood, when the search found no
    /// improving candidate.
    settled: Option<(Partition, Neighbourhood)>,
}

impl Improver {
    pub fn best_move(
        &mut self,
        inst: &Instance,
        p: &Partition,
        me: usize,
        hood: Neighbourhood,
    ) -> Option<Partition> {
        let mut only: Option<Vec<bool>> = None;
        if let Some((old, _)) = self
            .settled
            .as_ref()
            .filter(|(o, h)| o.len() == p.len() && *h == hood)
        {
            let mut changed = vec![false; inst.n_tasks + 1];
            for (&x, &y) in old.iter().zip(p) {
                if x != y {
                    changed[x as usize] = true;
                    changed[y as usize] = true;
                }
            }
            // The poorest task decides the chains; it must be the same one.
            let argmin = |q: &Partition| {
                let r = inst.rsi(q);
                (0..inst.n_tasks).min_by(|&x, &y| r[x].total_cmp(&r[y]).then(x.cmp(&y)))
            };
            if !changed[p[me] as usize] && argmin(old) == argmin(p) {
                only = Some(changed);
            }
        }
        let found = best_move_among(inst, p, me, hood, only.as_deref());
        self.settled = found.is_none().then(|| (p.clone(), hood));
        found
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two tasks of requirement 1; agent 0 (worth 2 anywhere) works task A alone, agents 1
    /// and 2 (worth 1 at B, 1.1 at A) work B: RSIs (2, 2). No move or swap of one agent
    /// helps, but one for two (0 to B, 1 and 2 to A) gives (2.2, 2): leximin-better.
    fn one_for_two() -> (Instance, Partition) {
        let rows = vec![
            (vec![2.0, 2.0], vec![0.0, 0.0]),
            (vec![1.1, 1.0], vec![0.0, 0.0]),
            (vec![1.1, 1.0], vec![0.0, 0.0]),
        ];
        (Instance::from_rows(&rows, vec![1.0, 1.0]), vec![1, 2, 2])
    }

    #[test]
    fn the_wide_neighbourhood_finds_what_the_basic_one_cannot() {
        let (inst, p) = one_for_two();
        for me in 0..3 {
            assert_eq!(best_move_in(&inst, &p, me, Neighbourhood::Basic), None);
        }
        // Agent 0 proposes one for two; agents 1 and 2 propose the same exchange as two
        // for one.
        for me in 0..3 {
            assert_eq!(
                best_move_in(&inst, &p, me, Neighbourhood::Wide),
                Some(vec![2, 1, 1]),
                "agent {me}"
            );
        }
        let mut imp = Improver::default();
        assert_eq!(
            imp.best_move(&inst, &p, 0, Neighbourhood::Wide),
            Some(vec![2, 1, 1])
        );
    }

    /// A three-cycle: each agent is worth more at the next task than at its own.
    #[test]
    fn three_cycles_are_found() {
        let rows = vec![
            (vec![1.0, 1.5, 0.0], vec![0.0; 3]),
            (vec![0.0, 1.0, 1.5], vec![0.0; 3]),
            (vec![1.5, 0.0, 1.0], vec![0.0; 3]),
        ];
        let inst = Instance::from_rows(&rows, vec![1.0; 3]);
        let p = vec![1, 2, 3];
        assert_eq!(best_move_in(&inst, &p, 0, Neighbourhood::Basic), None);
        assert_eq!(
            best_move_in(&inst, &p, 0, Neighbourhood::Wide),
            Some(vec![2, 3, 1])
        );
    }
}
