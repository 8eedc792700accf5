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
    // (resulting RSI vector, destination of `me`, swap partner)
    let mut best: Option<(Vec<f64>, u16, Option<usize>)> = None;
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
        let (x, y) = (&x[..m], &y[..m]);
        if !improves(x, y) {
            return;
        }
        // Among improving candidates, the leximin-best resulting RSI vector wins (built
        // only for the few that improve).
        let mut full = base.clone();
        let mut m = 0;
        if let Some(ja) = ta {
            full[ja] = y[m];
            m += 1;
        }
        if let Some(jb) = tb {
            full[jb] = y[m];
        }
        if best
            .as_ref()
            .is_none_or(|(v, _, _)| leximin_cmp(&full, v) == Ordering::Greater)
        {
            best = Some((full, b, partner));
        }
    };
    // Single moves of `me`.
    for j in 0..t {
        let b = task_slot(j);
        if b != a {
            consider(b, None);
        }
    }
    // Swaps of `me` with an agent of another coalition.
    for (k, &b) in p.iter().enumerate() {
        if b != a && k != me {
            consider(b, Some(k));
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
