//! Algorithm 1: the binary search on the nominal minimum RSI ᾱ_maxmin around Algorithm 2,
//! with Table 2's update rule, and a termination guard (as written, Alg. 1 need not end).
//!
//! Conditions (Sec. 4.1): C1 — every agent joins a task; C2 — every ᾱ_j ≥ the nominal value.
//! We read C1 over *useful* agents only (those with w̄_ij > 0 for some task): an agent that
//! would lower every task's RSI cannot usefully join any coalition, and the expense of
//! Eq. 33 never admits it.
//!
//! **Guard.** Proposition 2 assumes some nominal value meets C1 and C2 together; on about
//! one instance in ten the game's outcome flips between "C1 holds, C2 fails" and "C2 holds,
//! C1 fails" for every value, and Algorithm 1 as written never ends. When β has fallen
//! [`GUARD_HALVINGS`] halvings below ε_CF, we stop and take the best partition seen that met
//! C2 (highest minimum RSI) and assign its void agents, one at a time, to the task where
//! the resulting minimum RSI is largest. Adding a positive resource only raises RSIs, so C2
//! still holds and C1 then holds too.

use protocol::{BestSeen, SearchState};

use crate::mission::Instance;
use crate::partition::{task_slot, Partition, VOID};

/// How many halvings of β below ε_CF before the guard fires.
pub const GUARD_HALVINGS: u32 = 6;

/// Relative tolerance of Condition 2 (ᾱ_j ≥ nominal·(1 − tol)).
const C2_TOL: f64 = 1e-12;

/// Algorithm 1, lines 1–2 and the first halving of line 4.
pub fn start(j_lhr: f64) -> SearchState {
    SearchState {
        nominal: j_lhr,
        beta: j_lhr / 2.0,
        best: None,
    }
}

/// Conditions 1 and 2 on a partition, and its minimum RSI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conditions {
    pub c1: bool,
    pub c2: bool,
    pub min_rsi: f64,
}

pub fn conditions(inst: &Instance, p: &Partition, nominal: f64) -> Conditions {
    let c1 = (0..inst.n_agents).all(|i| p[i] != VOID || !inst.useful(i));
    let rsi = inst.rsi(p);
    let c2 = rsi.iter().all(|&a| a >= nominal * (1.0 - C2_TOL));
    Conditions {
        c1,
        c2,
        min_rsi: rsi.into_iter().fold(f64::INFINITY, f64::min),
    }
}

/// What Algorithm 1 does after one run of Algorithm 2.
#[derive(Debug, Clone, PartialEq)]
pub enum Next {
    /// Run Algorithm 2 again with this state (warm-started from the current partition).
    Iterate(SearchState),
    /// Algorithm 1 returns this partition; `guard` tells whether the guard produced it.
    Done { partition: Partition, guard: bool },
}

/// Lines 6–7 and Table 2. `c1_notice` is Remark 2's early notification that some agent
/// prefers the void coalition (Condition 1 failed).
pub fn conclude(
    inst: &Instance,
    s: &SearchState,
    p: &Partition,
    c1_notice: bool,
    eps_cf: f64,
) -> Next {
    let mut cond = conditions(inst, p, s.nominal);
    if c1_notice {
        cond.c1 = false;
    }
    let mut best = s.best.clone();
    if cond.c2 && best.as_ref().is_none_or(|b| cond.min_rsi > b.min_rsi) {
        best = Some(BestSeen {
            min_rsi: cond.min_rsi,
            partition: std::sync::Arc::new(p.clone()),
        });
    }
    if cond.c1 && cond.c2 && s.beta <= eps_cf {
        return Next::Done {
            partition: p.clone(),
            guard: false,
        };
    }
    // Table 2: increase when C2 holds, decrease when it fails.
    let nominal = if cond.c2 {
        s.nominal + s.beta
    } else {
        s.nominal - s.beta
    };
    let beta = s.beta / 2.0;
    if beta < eps_cf / f64::from(1u32 << GUARD_HALVINGS) {
        let base = best.map_or_else(|| p.clone(), |b| b.partition.to_vec());
        return Next::Done {
            partition: fill_void(inst, &base),
            guard: true,
        };
    }
    Next::Iterate(SearchState {
        nominal,
        beta,
        best,
    })
}

/// Assigns every useful void agent, in index order, to the task where the resulting
/// minimum RSI is largest (ties: the task it adds most RSI to, then the lower index).
pub fn fill_void(inst: &Instance, p: &Partition) -> Partition {
    let mut p = p.clone();
    let mut rsi = inst.rsi(&p);
    for i in (0..inst.n_agents).filter(|&i| inst.useful(i)) {
        if p[i] != VOID {
            continue;
        }
        let mut best: Option<(f64, f64, usize)> = None;
        for j in 0..inst.n_tasks {
            let gain = inst.w(i, j) / inst.r[j];
            if gain <= 0.0 {
                continue;
            }
            let m = rsi
                .iter()
                .enumerate()
                .map(|(k, &a)| if k == j { a + gain } else { a })
                .fold(f64::INFINITY, f64::min);
            if best.is_none_or(|(bm, bg, _)| m > bm || (m == bm && gain > bg)) {
                best = Some((m, gain, j));
            }
        }
        if let Some((_, gain, j)) = best {
            p[i] = task_slot(j);
            rsi[j] += gain;
        }
    }
    p
}
