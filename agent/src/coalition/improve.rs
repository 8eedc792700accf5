//! The max-min improvement phase after Algorithm 1 (beyond the paper; NOTES.md): an agent
//! proposes a single move of itself to another coalition, or a swap of itself with an agent
//! of another coalition, when it raises the sorted RSI vector lexicographically (leximin).
//! Proposals are arbitrated by the same distributed mutex as Algorithm 2 (one accepted move
//! per evolution), and the phase ends when every agent is satisfied: no move or swap
//! involving it improves. Each accepted move raises the sorted vector by more than a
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

/// Whether replacing the values `x` of some coordinates by `y` raises the leximin order
/// (leximin is separable: the unchanged coordinates do not matter), beyond the tolerance.
fn improves(x: &[f64], y: &[f64]) -> bool {
    let sorted = |v: &[f64]| -> [f64; 2] {
        match v {
            [a, b] if b < a => [*b, *a],
            [a, b] => [*a, *b],
            [a] => [*a, f64::INFINITY],
            _ => [f64::INFINITY; 2],
        }
    };
    let (xs, ys) = (sorted(x), sorted(y));
    for (u, v) in ys.iter().zip(&xs).take(x.len().max(y.len())) {
        if (u - v).abs() > TOL * u.abs().max(v.abs()).max(1.0) {
            return u > v;
        }
    }
    false
}

/// The best improving move or swap involving agent `me`, as the new partition. A move or
/// swap changes at most two RSIs, so each candidate is judged in O(1) (separability of
/// leximin); among improving candidates the one whose resulting RSI vector is leximin-best
/// wins (the first found on ties).
pub fn best_move(inst: &Instance, p: &Partition, me: usize) -> Option<Partition> {
    best_move_among(inst, p, me, None)
}

/// [`best_move`] restricted to candidates whose destination coalition is flagged in
/// `only` (indexed by slot), or all when `None`.
fn best_move_among(
    inst: &Instance,
    p: &Partition,
    me: usize,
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
    let ta = (a != VOID).then(|| a as usize - 1);
    // The current RSIs sorted once; a candidate's sorted vector is this with its (at most
    // two) changed entries replaced, merged in O(n_t) without sorting.
    let mut sorted_base: Vec<(f64, usize)> = base
        .iter()
        .copied()
        .enumerate()
        .map(|(j, v)| (v, j))
        .collect();
    sorted_base.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut cand_buf: Vec<f64> = Vec::with_capacity(t);
    let mut best_buf: Vec<f64> = Vec::with_capacity(t);
    // (destination of `me`, swap partner) of the best candidate, whose sorted vector is
    // in `best_buf`.
    let mut best: Option<(u16, Option<usize>)> = None;
    let mut consider = |b: u16, partner: Option<usize>| {
        let tb = (b != VOID).then(|| b as usize - 1);
        let (mut x, mut y, mut m) = ([0.0; 2], [0.0; 2], 0);
        if let Some(ja) = ta {
            let back = partner.map_or(0.0, |k| gain(k, a));
            x[m] = base[ja];
            y[m] = base[ja] - gain(me, a) + back;
            m += 1;
        }
        if let Some(jb) = tb {
            let out = partner.map_or(0.0, |k| gain(k, b));
            x[m] = base[jb];
            y[m] = base[jb] + gain(me, b) - out;
            m += 1;
        }
        if !improves(&x[..m], &y[..m]) {
            return;
        }
        // Among improving candidates, the leximin-best resulting RSI vector wins.
        let mut ins = y;
        if m == 2 && ins[1] < ins[0] {
            ins.swap(0, 1);
        }
        cand_buf.clear();
        let mut q = 0;
        for &(v, j) in &sorted_base {
            if Some(j) == ta || Some(j) == tb {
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
            best = Some((b, partner));
        }
    };
    let wanted = |b: u16| only.is_none_or(|o| o[b as usize]);
    // Single moves of `me`.
    for j in 0..t {
        let b = task_slot(j);
        if b != a && wanted(b) {
            consider(b, None);
        }
    }
    // Swaps of `me` with an agent of another coalition.
    for (k, &b) in p.iter().enumerate() {
        if b != a && k != me && wanted(b) {
            consider(b, Some(k));
        }
    }
    best.map(|(b, partner)| {
        let mut cand = p.clone();
        cand[me] = b;
        if let Some(k) = partner {
            cand[k] = a;
        }
        cand
    })
}

/// One agent's incremental search for improving moves. Whether a candidate improves depends
/// only on the RSIs of the (at most two) coalitions it touches and on the agents' gains, so
/// after a search that found nothing, a new partition that leaves this agent's coalition
/// alone can only have created improving candidates into the coalitions that changed: only
/// those are searched. The answer is the same as [`best_move`]'s.
#[derive(Debug, Clone, Default)]
pub struct Improver {
    /// The last partition searched, when the search found no improving candidate.
    settled: Option<Partition>,
}

impl Improver {
    pub fn best_move(&mut self, inst: &Instance, p: &Partition, me: usize) -> Option<Partition> {
        let mut only: Option<Vec<bool>> = None;
        if let Some(old) = self.settled.as_ref().filter(|o| o.len() == p.len()) {
            let mut changed = vec![false; inst.n_tasks + 1];
            for (&x, &y) in old.iter().zip(p) {
                if x != y {
                    changed[x as usize] = true;
                    changed[y as usize] = true;
                }
            }
            // This agent's own coalition changed: every candidate may have changed.
            if !changed[p[me] as usize] {
                only = Some(changed);
            }
        }
        let found = best_move_among(inst, p, me, only.as_deref());
        self.settled = found.is_none().then(|| p.clone());
        found
    }
}
