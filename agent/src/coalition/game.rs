//! One agent's decision in MinGAP-MR (Algorithm 2, lines 4–18): the expenses of Eq. 33 with
//! MinGreedy eligibility, the best response, and the tabu learning of Eq. 34.
//!
//! MinGreedy scans items by cost/value. Every other agent enters the eligibility test with
//! its true cost c̄_kj, so their order per task is fixed for the whole round: [`Orders`]
//! sorts it once, and each test is a single merge-scan that slots the deciding agent in at
//! the place of its learnt cost (ties by member index) — no sorting or allocation per test.

use crate::minkp::{min_greedy, Item};
use crate::mission::Instance;
use crate::partition::{task_slot, Partition, Slot, VOID};

/// Per task, the members with w̄_kj > 0 sorted by c̄_kj / w̄_kj (ties by index), and each
/// member's rank in that order (`u32::MAX` when w̄_kj ≤ 0).
#[derive(Debug, Clone)]
pub struct Orders {
    per_task: Vec<Vec<u32>>,
    rank: Vec<Vec<u32>>,
}

impl Orders {
    pub fn new(inst: &Instance) -> Orders {
        let per_task = (0..inst.n_tasks)
            .map(|j| {
                let mut o: Vec<u32> = (0..inst.n_agents as u32)
                    .filter(|&k| inst.w(k as usize, j) > 0.0)
                    .collect();
                o.sort_by(|&a, &b| {
                    let (a, b) = (a as usize, b as usize);
                    (inst.c(a, j) * inst.w(b, j))
                        .total_cmp(&(inst.c(b, j) * inst.w(a, j)))
                        .then(a.cmp(&b))
                });
                o
            })
            .collect::<Vec<Vec<u32>>>();
        let rank = per_task
            .iter()
            .map(|o| {
                let mut r = vec![u32::MAX; inst.n_agents];
                for (pos, &k) in o.iter().enumerate() {
                    r[k as usize] = pos as u32;
                }
                r
            })
            .collect();
        Orders { per_task, rank }
    }
}

/// One agent's incremental evaluator of Eq. 33: it keeps every task's members in MinGreedy
/// order and the eligibility results of the last partition it saw, and on a new partition
/// updates only what changed (usually one agent's move, so two tasks).
#[derive(Debug, Clone)]
pub struct Evaluator {
    me: usize,
    /// Per task, its members in MinGreedy order with their values inline (the scan is
    /// memory-bound; this keeps it sequential).
    lists: Vec<Vec<Entry>>,
    partition: Option<Partition>,
    eligible: Vec<Option<bool>>,
    nominal: f64,
    learnt: Vec<f64>,
}

/// A member of a task's coalition as the eligibility scan reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Entry {
    rank: u32,
    k: u32,
    w: f64,
    c: f64,
}

impl Evaluator {
    pub fn new(inst: &Instance, me: usize) -> Evaluator {
        Evaluator {
            me,
            lists: vec![Vec::new(); inst.n_tasks],
            partition: None,
            eligible: vec![None; inst.n_tasks],
            nominal: f64::NAN,
            learnt: vec![f64::NAN; inst.n_tasks],
        }
    }

    fn sync(&mut self, inst: &Instance, orders: &Orders, p: &Partition) {
        let entry = |j: usize, k: usize, rank: u32| Entry {
            rank,
            k: k as u32,
            w: inst.w(k, j),
            c: inst.c(k, j),
        };
        let Some(old) = self.partition.as_mut().filter(|o| o.len() == p.len()) else {
            for (j, o) in orders.per_task.iter().enumerate() {
                let slot = task_slot(j);
                self.lists[j] = o
                    .iter()
                    .enumerate()
                    .filter(|(_, &k)| p[k as usize] == slot)
                    .map(|(r, &k)| entry(j, k as usize, r as u32))
                    .collect();
                self.eligible[j] = None;
            }
            self.partition = Some(p.clone());
            return;
        };
        // Compare in chunks (memcmp) and look closer only where a chunk differs.
        const CHUNK: usize = 32;
        for (c, (oc, pc)) in old.chunks(CHUNK).zip(p.chunks(CHUNK)).enumerate() {
            if oc == pc {
                continue;
            }
            for (d, (&a, &b)) in oc.iter().zip(pc).enumerate() {
                if a == b {
                    continue;
                }
                let k = c * CHUNK + d;
                if a != VOID {
                    let j = a as usize - 1;
                    let r = orders.rank[j][k];
                    if r != u32::MAX {
                        if let Ok(pos) = self.lists[j].binary_search_by_key(&r, |e| e.rank) {
                            self.lists[j].remove(pos);
                        }
                    }
                    self.eligible[j] = None;
                }
                if b != VOID {
                    let j = b as usize - 1;
                    let r = orders.rank[j][k];
                    if r != u32::MAX {
                        if let Err(pos) = self.lists[j].binary_search_by_key(&r, |e| e.rank) {
                            self.lists[j].insert(pos, entry(j, k, r));
                        }
                    }
                    self.eligible[j] = None;
                }
            }
        }
        old.copy_from_slice(p);
    }

    /// Lines 5–9 of Algorithm 2 on partition `p`: the preferred coalition j* (void when no
    /// task is eligible). Ties keep the current coalition, then the lower task index.
    pub fn best_response(
        &mut self,
        inst: &Instance,
        orders: &Orders,
        p: &Partition,
        learnt: &[f64],
        nominal: f64,
    ) -> Slot {
        self.sync(inst, orders, p);
        if nominal != self.nominal {
            self.nominal = nominal;
            self.eligible.iter_mut().for_each(|e| *e = None);
        }
        let me = self.me;
        let mut e = vec![f64::INFINITY; inst.n_tasks];
        for (j, &lj) in learnt.iter().enumerate().take(inst.n_tasks) {
            if lj != self.learnt[j] {
                self.learnt[j] = lj;
                self.eligible[j] = None;
            }
            let ok = match self.eligible[j] {
                Some(ok) => ok,
                None => {
                    let vm = inst.w(me, j);
                    let ok =
                        vm > 0.0 && eligible_in(&self.lists[j], me, vm, lj, nominal * inst.r[j]);
                    self.eligible[j] = Some(ok);
                    ok
                }
            };
            if ok {
                e[j] = lj;
            }
        }
        prefer(&e, p[me])
    }
}

/// MinGreedy eligibility of `me` over `list` (the members of S_j in MinGreedy order, maybe
/// including `me`, who is skipped and slotted in at its learnt cost). One pass: the scan
/// does not depend on whether the items can cover the requirement, so the total is summed
/// along and checked at the end.
fn eligible_in(list: &[Entry], me: usize, vm: f64, cm: f64, req: f64) -> bool {
    if req <= 0.0 {
        return false;
    }
    let (mut sum_v, mut sum_c, mut total) = (0.0, 0.0, vm);
    let mut me_added = false;
    let mut best: Option<(f64, bool)> = None;
    let mut step = |v: f64, c: f64, is_me: bool| {
        if sum_v + v >= req {
            let cand = sum_c + c;
            if best.is_none_or(|(b, _)| cand < b) {
                best = Some((cand, me_added || is_me));
            }
        } else {
            sum_v += v;
            sum_c += c;
            me_added |= is_me;
        }
    };
    let mut placed = false;
    for e in list {
        if e.k as usize == me {
            continue;
        }
        total += e.w;
        if !placed {
            let before = match (cm * e.w).total_cmp(&(e.c * vm)) {
                std::cmp::Ordering::Less => true,
                std::cmp::Ordering::Equal => me < e.k as usize,
                std::cmp::Ordering::Greater => false,
            };
            if before {
                step(vm, cm, true);
                placed = true;
            }
        }
        step(e.w, e.c, false);
    }
    if !placed {
        step(vm, cm, true);
    }
    // Items that cannot cover the requirement are all needed (Remark 1).
    total < req || best.is_some_and(|(_, has)| has)
}

/// e_ij of Eq. 33 for every task: the learnt cost c̄_ij+ if agent `me` is eligible for
/// S_j (selected by MinGreedy over S_j ∪ {me} with requirement `nominal`·R_j, where the
/// others count with c̄_kj and `me` with its learnt cost), infinity otherwise. Built
/// directly on [`min_greedy`], items in member order (its ties then go by member index,
/// as in [`Evaluator`]): the reference the incremental evaluator is checked against.
pub fn expenses(
    inst: &Instance,
    p: &Partition,
    me: usize,
    learnt: &[f64],
    nominal: f64,
) -> Vec<f64> {
    (0..inst.n_tasks)
        .map(|j| {
            if inst.w(me, j) <= 0.0 {
                return f64::INFINITY;
            }
            let mut items = Vec::new();
            let mut probe = 0;
            for (k, &s) in p.iter().enumerate() {
                if k == me {
                    probe = items.len();
                    items.push(Item {
                        value: inst.w(me, j),
                        cost: learnt[j],
                    });
                } else if s == task_slot(j) {
                    items.push(Item {
                        value: inst.w(k, j),
                        cost: inst.c(k, j),
                    });
                }
            }
            if min_greedy(&items, nominal * inst.r[j])
                .items
                .contains(&probe)
            {
                learnt[j]
            } else {
                f64::INFINITY
            }
        })
        .collect()
}

/// Lines 5–9: the preferred coalition j* (the void one when no task is eligible). Ties keep
/// the current coalition, then the lower task index. The direct, non-incremental form of
/// [`Evaluator::best_response`] (which the state machine uses); kept as its reference.
pub fn best_response(
    inst: &Instance,
    p: &Partition,
    me: usize,
    learnt: &[f64],
    nominal: f64,
) -> Slot {
    prefer(&expenses(inst, p, me, learnt, nominal), p[me])
}

/// j* of Algorithm 2, line 6, from the expenses e_ij: the cheapest finite one, the void
/// coalition when none is finite (line 8). Ties keep the current coalition `cur`, then the
/// lower task index.
fn prefer(e: &[f64], cur: Slot) -> Slot {
    let mut best: Option<(f64, Slot)> = None;
    for (j, &x) in e.iter().enumerate() {
        if !x.is_finite() {
            continue;
        }
        let s = task_slot(j);
        let better = match best {
            None => true,
            Some((b, bs)) => x < b || (x == b && s == cur && bs != cur),
        };
        if better {
            best = Some((x, s));
        }
    }
    best.map_or(VOID, |(_, s)| s)
}

/// Eq. 34 for the coalition the agent left (Sec. 4.2's text is followed, not line 12 of Alg. 2):
/// c̄_ij+ ← c̄_ij+ + λ·c̄_ij. Leaving the void coalition costs nothing. An agent with a zero
/// cost (standing on the task) is penalised by λ·10⁻³·w̄_ij instead, so that the learnt cost
/// still grows and the tabu argument for termination holds.
pub fn penalise(inst: &Instance, learnt: &mut [f64], me: usize, left: Slot, lambda: f64) {
    if left != VOID {
        let j = left as usize - 1;
        let c = inst.c(me, j);
        let base = if c > 0.0 {
            c
        } else {
            1e-3 * inst.w(me, j).abs()
        };
        learnt[j] += lambda * base;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The incremental evaluator agrees with the direct MinGreedy reference, fresh and after
    /// moving from another partition.
    #[test]
    fn evaluator_matches_the_reference() {
        let mut x: u64 = 12345;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x % 10_000) as f64 / 10_000.0
        };
        for _case in 0..300 {
            let (n, t) = (9, 3);
            let mut w = Vec::new();
            let mut c = Vec::new();
            for _ in 0..n * t {
                w.push(rnd() * 2.0 - 0.2);
                c.push(rnd());
            }
            let inst = Instance {
                n_agents: n,
                n_tasks: t,
                w,
                c,
                r: vec![1.0, 1.5, 0.7],
            };
            let orders = Orders::new(&inst);
            let p: Partition = (0..n).map(|_| (rnd() * 4.0) as u16).collect();
            let nominal = rnd() * 2.0;
            for me in 0..n {
                let learnt: Vec<f64> = (0..t).map(|j| inst.c(me, j) * (1.0 + rnd())).collect();
                let mut ev = Evaluator::new(&inst, me);
                let other: Partition = (0..n).map(|_| (rnd() * 4.0) as u16).collect();
                ev.best_response(&inst, &orders, &other, &learnt, nominal);
                assert_eq!(
                    ev.best_response(&inst, &orders, &p, &learnt, nominal),
                    best_response(&inst, &p, me, &learnt, nominal)
                );
            }
        }
    }
}
