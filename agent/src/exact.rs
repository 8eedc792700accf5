//! Exact reference solvers, for tests and benchmarks only: Problem 2 by brute force (small
//! instances) and, with the `milp` feature, as a MILP (good_lp with HiGHS); MinKP by
//! enumeration.

use crate::minkp::Item;
use crate::mission::Instance;
use crate::partition::{Partition, VOID};

/// Optimum of Problem 2 without constraint (20): the partition maximising the minimum RSI,
/// by enumerating all (n_t + 1)^n_a partitions. Use for n_a ≤ 10 or so.
pub fn brute_force_problem2(inst: &Instance) -> (f64, Partition) {
    let (n, t) = (inst.n_agents, inst.n_tasks);
    let mut best = (f64::NEG_INFINITY, vec![VOID; n]);
    let mut p = vec![VOID; n];
    let mut sums = vec![0.0; t];
    fn rec(
        inst: &Instance,
        i: usize,
        p: &mut Partition,
        sums: &mut Vec<f64>,
        best: &mut (f64, Partition),
    ) {
        if i == inst.n_agents {
            let m = sums
                .iter()
                .zip(&inst.r)
                .map(|(s, r)| s / r)
                .fold(f64::INFINITY, f64::min);
            if m > best.0 {
                *best = (m, p.clone());
            }
            return;
        }
        for s in 0..=inst.n_tasks {
            p[i] = s as u16;
            if s > 0 {
                sums[s - 1] += inst.w(i, s - 1);
            }
            rec(inst, i + 1, p, sums, best);
            if s > 0 {
                sums[s - 1] -= inst.w(i, s - 1);
            }
        }
        p[i] = VOID;
    }
    rec(inst, 0, &mut p, &mut sums, &mut best);
    let _ = t;
    best
}

/// Exact MinKP by enumeration (n ≤ 20): the cheapest subset whose value reaches `req`, or
/// None if no subset does.
pub fn exact_minkp(items: &[Item], req: f64) -> Option<(f64, Vec<usize>)> {
    let n = items.len();
    let mut best: Option<(f64, u32)> = None;
    for mask in 0u32..(1u32 << n) {
        let (mut v, mut c) = (0.0, 0.0);
        for (k, it) in items.iter().enumerate() {
            if mask >> k & 1 == 1 {
                v += it.value;
                c += it.cost;
            }
        }
        if v >= req && best.is_none_or(|(b, _)| c < b) {
            best = Some((c, mask));
        }
    }
    best.map(|(c, m)| (c, (0..n).filter(|k| m >> k & 1 == 1).collect()))
}
