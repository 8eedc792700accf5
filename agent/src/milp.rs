//! Problem 2 as a MILP through HiGHS (feature `milp`): the exact reference of the quality
//! benchmark for 30–60 agents.
//!
//! max z  s.t.  Σ_i (w̄_ij / R_j) x_ij ≥ z  ∀j,   Σ_j x_ij ≤ 1  ∀i,   x_ij ∈ {0, 1}.

use highs::{ColProblem, HighsModelStatus, Sense};

use crate::mission::Instance;
use crate::partition::{task_slot, Partition, VOID};

/// Answer of the MILP.
#[derive(Debug, Clone, PartialEq)]
pub struct MilpAnswer {
    /// Best partition found and its minimum RSI.
    pub partition: Partition,
    pub value: f64,
    /// Proven upper bound on the optimum (equals `value` up to the gap when optimal).
    pub bound: f64,
    /// True when HiGHS proved optimality within `mip_rel_gap`.
    pub optimal: bool,
}

/// Solves Problem 2 (without constraint 20) with a time limit in seconds.
pub fn solve_problem2(inst: &Instance, time_limit_s: f64) -> Option<MilpAnswer> {
    let (n, t) = (inst.n_agents, inst.n_tasks);
    let mut pb = ColProblem::default();
    let agent_rows: Vec<_> = (0..n).map(|_| pb.add_row(..=1.0)).collect();
    let task_rows: Vec<_> = (0..t).map(|_| pb.add_row(0.0..)).collect();
    let ub = inst.lhr().max(0.0) * 1.000001 + 1e-9;
    pb.add_column(1.0, 0.0..=ub, task_rows.iter().map(|&r| (r, -1.0)));
    let mut cols = Vec::with_capacity(n * t);
    for (i, &ar) in agent_rows.iter().enumerate() {
        for (j, &tr) in task_rows.iter().enumerate() {
            let a = inst.w(i, j) / inst.r[j];
            let factors = if a > 0.0 {
                vec![(ar, 1.0), (tr, a)]
            } else {
                vec![(ar, 1.0)]
            };
            cols.push((i, j));
            pb.add_integer_column(0.0, 0.0..=1.0, factors);
        }
    }
    let mut model = pb.optimise(Sense::Maximise);
    model.make_quiet();
    model.set_option("time_limit", time_limit_s);
    model.set_option("mip_rel_gap", 1e-6);
    model.set_option("threads", 1);
    let solved = model.try_solve().ok()?;
    let status = solved.status();
    let sol = solved.get_solution();
    let x = sol.columns();
    if x.len() != 1 + n * t {
        return None;
    }
    let mut p = vec![VOID; n];
    for (k, &(i, j)) in cols.iter().enumerate() {
        if x[1 + k] > 0.5 {
            p[i] = task_slot(j);
        }
    }
    let value = inst.min_rsi(&p);
    let bound = solved
        .double_info_value(c"mip_dual_bound")
        .ok()
        .filter(|b| b.is_finite())
        .unwrap_or(ub)
        .min(ub);
    Some(MilpAnswer {
        partition: p,
        value,
        bound: bound.max(value),
        optimal: status == HighsModelStatus::Optimal,
    })
}
