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
    for (u, v) in x.iter().zip(&y) {
        if (u - v).abs() > TOL * u.abs().max(v.abs()).max(1.0) {
            return u.total_cmp(v);
        }
    }
    Ordering::Equal
}

/// The best improving move or swap involving agent `me`, as the new partition.
pub fn best_move(inst: &Instance, p: &Partition, me: usize) -> Option<Partition> {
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
    // (new RSI vector, destination of `me`, swap partner)
    let mut best: Option<(Vec<f64>, u16, Option<usize>)> = None;
    let mut rsi = base.clone();
    let mut try_candidate = |b: u16, partner: Option<usize>| {
        rsi.copy_from_slice(&base);
        if a != VOID {
            rsi[a as usize - 1] -= gain(me, a);
        }
        if b != VOID {
            rsi[b as usize - 1] += gain(me, b);
        }
        if let Some(k) = partner {
            if b != VOID {
                rsi[b as usize - 1] -= gain(k, b);
            }
            if a != VOID {
                rsi[a as usize - 1] += gain(k, a);
            }
        }
        if leximin_cmp(&rsi, &base) == Ordering::Greater
            && best
                .as_ref()
                .is_none_or(|(r, _, _)| leximin_cmp(&rsi, r) == Ordering::Greater)
        {
            best = Some((rsi.clone(), b, partner));
        }
    };
    // Single moves of `me`.
    for j in 0..t {
        let b = task_slot(j);
        if b != a {
            try_candidate(b, None);
        }
    }
    // Swaps of `me` with an agent of another coalition.
    for (k, &b) in p.iter().enumerate() {
        if b != a && k != me {
            try_candidate(b, Some(k));
        }
    }
    best.map(|(_, b, partner)| {
        let mut cand = p.clone();
        cand[me] = b;
        if let Some(k) = partner {
            cand[k] = a;
        }
        cand
    })
}
