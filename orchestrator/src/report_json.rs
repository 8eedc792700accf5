//! The allocation JSON (schema `swarm-decide/allocation/v1`, documented in docs/formats.md).

use agent::allocate::{Options, Round};
use agent::mission::Scenario;
use agent::partition::slot_task;
use serde_json::{json, Value};

pub fn allocation(
    s: &Scenario,
    r: &Round,
    opts: &Options,
    exact: Option<&(f64, agent::partition::Partition)>,
) -> Value {
    let n = r.members.len();
    let t = r.instance.n_tasks;
    let rows = |f: &dyn Fn(usize, usize) -> f64| -> Vec<Vec<f64>> {
        (0..n).map(|i| (0..t).map(|j| f(i, j)).collect()).collect()
    };
    let compute_ns = r.sim.compute_ns();
    let agents: Vec<Value> = (0..n)
        .map(|k| {
            let id = r.members[k];
            let p = &r.placements[k];
            json!({
                "id": id,
                "task": slot_task(r.decision.partition[k]),
                "position_index": p.as_ref().map(|p| p.index),
                "position": p.as_ref().map(|p| p.position),
                "eta": p.as_ref().map(|p| p.eta),
                "weight": p.as_ref().map(|p| p.weight),
                "evolutions": r.stats[k].evolutions,
                "sent": r.stats[k].sent,
                "compute_ns": compute_ns[k] + r.costs_ns[k],
                "position_ns": r.position_ns[k],
            })
        })
        .collect();
    json!({
        "schema": "swarm-decide/allocation/v1",
        "scenario": s.name,
        "mission_id": format!("{:016x}", s.mission_id()),
        "seed": s.seed,
        "members": r.members,
        "tasks": s.tasks.iter().map(|t| t.name.clone()).collect::<Vec<_>>(),
        "instance": {
            "d_bar": r.d,
            "w_bar": rows(&|i, j| r.instance.w(i, j)),
            "c_bar": rows(&|i, j| r.instance.c(i, j)),
            "requirements": r.instance.r,
        },
        "partition": (0..n).map(|k| slot_task(r.decision.partition[k])).collect::<Vec<_>>(),
        "rsi": r.rsi,
        "min_rsi": r.min_rsi,
        "lhr_bound": r.lhr,
        "dummy_lhr_bound": r.dummy_lhr,
        "exact_optimum": exact.map(|e| e.0),
        "exact_partition": exact.map(|e| e.1.iter().map(|&x| slot_task(x)).collect::<Vec<_>>()),
        "algorithm1": {
            "iterations": r.decision.iterations,
            "guard_fired": r.decision.guard,
            "final_r": r.decision.r,
            "improvement_phase": opts.round.coalition.improve,
            "remark2": opts.round.coalition.remark2,
            "eps_cf": opts.round.coalition.eps_cf,
            "lambda": opts.round.coalition.lambda,
        },
        "position_allocation": r.allocations.iter().map(|a| a.as_ref().map(|a| a.method)).collect::<Vec<_>>(),
        "agents": agents,
        "network": {
            "delay_us": [opts.net.delay_us.0, opts.net.delay_us.1],
            "loss": opts.net.loss,
            "seed": opts.net.seed,
            "broadcasts": r.sim.broadcasts,
            "deliveries": r.sim.deliveries,
            "lost": r.sim.lost,
            "simulated_us": r.sim.end_us,
        },
    })
}
