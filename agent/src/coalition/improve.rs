//! The max-min improvement phase after Algorithm 1 (beyond the paper; NOTES.md): an agent
//! proposes a change that involves itself when it raises the sorted RSI vector
//! lexicographically (leximin):
//! - a single move of itself to another coalition;
//! - a swap of itself with an agent of another coalition;
//! - a chain into the poorest task: it joins the task of minimum RSI and an agent of a third
//!   coalition takes its place.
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

/// Whether replacing the values `x` of some coordinates by `y` raises the leximin order
/// (leximin is separable: the unchanged coordinates do not matter), beyond the tolerance.
fn improves(x: &[f64], y: &[f64]) -> bool {
    let mut xs = [f64::INFINITY; 3];
    let mut ys = [f64::INFINITY; 3];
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

/// The best improving candidate involving agent `me`, as the new partition. A candidate
/// changes at most three RSIs, so each is judged in O(1) (separability of leximin); among
/// improving candidates the one whose resulting RSI vector is leximin-best wins (the first
/// found on ties).
pub fn best_move(inst: &Instance, p: &Partition, me: usize) -> Option<Partition> {
    best_move_among(inst, p, me, None)
}

/// [`best_move`] restricted to candidates that touch a coalition flagged in `only` (indexed
/// by slot) besides `me`'s own, or all when `None`.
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
    let jmin = (0..t).min_by(|&x, &y| base[x].total_cmp(&base[y]).then(x.cmp(&y)));
    let min_slot = jmin.map_or(VOID, task_slot);
    // The current RSIs sorted once; a candidate's sorted vector is this with its (at most
    // three) changed entries replaced, merged in O(n_t) without sorting.
    let mut sorted_base: Vec<(f64, usize)> = base
        .iter()
        .copied()
        .enumerate()
        .map(|(j, v)| (v, j))
        .collect();
    sorted_base.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut cand_buf: Vec<f64> = Vec::with_capacity(t);
    let mut best_buf: Vec<f64> = Vec::with_capacity(t);
    // (destination of `me`, partner that takes `me`'s place) of the best candidate, whose
    // sorted vector is in `best_buf`.
    let mut best: Option<(u16, Option<usize>)> = None;
    let mut consider = |b: u16, partner: Option<usize>| {
        // Coordinate changes: (task, delta), at most three.
        let mut ch: [(usize, f64); 3] = [(0, 0.0); 3];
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
        add(a, -gain(me, a));
        add(b, gain(me, b));
        if let Some(k) = partner {
            let c = p[k];
            add(c, -gain(k, c));
            add(a, gain(k, a));
        }
        let mut x = [0.0; 3];
        let mut y = [0.0; 3];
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
            best = Some((b, partner));
        }
    };
    let wanted = |s: u16| only.is_none_or(|o| o[s as usize]);
    // Single moves of `me`.
    for j in 0..t {
        let b = task_slot(j);
        if b != a && wanted(b) {
            consider(b, None);
        }
    }
    for (k, &c) in p.iter().enumerate() {
        if c == a || k == me {
            continue;
        }
        // Swap: `me` takes k's coalition, k takes `me`'s.
        if wanted(c) {
            consider(c, Some(k));
        }
        // Chain: `me` joins the poorest task, k (from a third coalition) takes its place.
        if a != VOID
            && min_slot != VOID
            && min_slot != a
            && c != min_slot
            && (wanted(min_slot) || wanted(c))
        {
            consider(min_slot, Some(k));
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

/// One agent's incremental search for improving candidates. Whether a candidate improves
/// depends only on the RSIs of the coalitions it touches and on the agents' gains, so after
/// a search that found nothing, a new partition that leaves this agent's coalition and the
/// poorest task alone can only have created improving candidates that touch the coalitions
/// that changed: only those are searched. The answer is the same as [`best_move`]'s.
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
            // The poorest task decides the chains; it must be the same one.
            let argmin = |q: &Partition| {
                let r = inst.rsi(q);
                (0..inst.n_tasks).min_by(|&x, &y| r[x].total_cmp(&r[y]).then(x.cmp(&y)))
            };
            if !changed[p[me] as usize] && argmin(old) == argmin(p) {
                only = Some(changed);
            }
        }
        let found = best_move_among(inst, p, me, only.as_deref());
        self.settled = found.is_none().then(|| p.clone());
        found
    }
}
