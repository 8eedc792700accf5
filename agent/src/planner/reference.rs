//! The sequential reference of Algorithm 3 for a whole swarm: every agent's iterations in
//! one loop, Jacobi (every agent's iteration k from everyone's plans of iteration k − 1).
//! The distributed run ([`super::agent`]) equals it whatever the delivery order; tests and
//! the hard cases ([`super::horizon`]) use it.

use super::corridor::Peer;
use super::grid::Grid;
use super::plan::Plan;
use super::swarm::{iterate, neighbours, stopping, AgentInput, AgentOutcome, Settings};
use crate::geometry::{ObstacleMap, Vec2};

/// The sequential reference's result.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub agents: Vec<AgentOutcome>,
    /// Largest iteration of any agent.
    pub rounds: u32,
    /// Every agent stopped by the test.
    pub converged: bool,
}

/// The sequential reference: every agent's iterations, Jacobi (see the module docs of
/// [`super::swarm`]).
/// `observe(k, plans)` sees every agent's plan after each iteration k ≥ 0.
pub fn plan_swarm(
    grid: &Grid,
    map: &ObstacleMap,
    agents: &[AgentInput],
    s: Settings,
    observe: &mut dyn FnMut(u32, &[Plan]),
) -> Outcome {
    let n = agents.len();
    let near: Vec<Vec<usize>> = (0..n)
        .map(|i| {
            (0..n)
                .filter(|&j| j != i && neighbours(agents[i].p0, agents[j].p0, s.r_comm))
                .collect()
        })
        .collect();
    let mut agents: Vec<AgentInput> = agents.to_vec();
    let mut out: Vec<AgentOutcome> = agents.iter().map(AgentOutcome::start).collect();
    let mut done: Vec<bool> = agents.iter().map(AgentInput::parked).collect();
    for (o, &d) in out.iter_mut().zip(&done) {
        o.converged = d;
    }
    // Whether each agent's previous iteration was quiet (iteration 0 is not).
    let mut quiet = vec![false; n];
    {
        let plans: Vec<Plan> = out.iter().map(|o| o.plan.clone()).collect();
        observe(0, &plans);
    }
    let mut k = 0;
    while done.iter().any(|d| !d) {
        k += 1;
        let safes: Vec<(Vec<Vec2>, Vec<Vec2>)> =
            out.iter().map(|o| o.plan.safe_states(grid)).collect();
        let mut updates = Vec::with_capacity(n);
        for i in 0..n {
            if done[i] {
                updates.push(None);
                continue;
            }
            let peers: Vec<Peer> = near[i]
                .iter()
                .map(|&j| Peer {
                    id: agents[j].id,
                    p: &safes[j].0,
                    v: &safes[j].1,
                    goal: agents[j].goal,
                    fixed: done[j],
                })
                .collect();
            if k == 1 {
                agents[i].go_around(grid, map, &peers, &s);
            }
            let u = iterate(grid, map, &agents[i], &out[i].plan, &peers, &s);
            let all_quiet = near[i]
                .iter()
                .filter(|&&j| u.close.contains(&agents[j].id))
                .all(|&j| done[j] || quiet[j]);
            updates.push(Some((u, all_quiet)));
        }
        let mut stop_now = vec![false; n];
        for (i, u) in updates.into_iter().enumerate() {
            let Some((u, all_quiet)) = u else { continue };
            let stop = stopping(grid, k, &u, all_quiet, &s);
            quiet[i] = u.quiet;
            out[i].apply(k, u);
            if let Some(converged) = stop {
                stop_now[i] = true;
                out[i].converged = converged;
            }
        }
        for i in 0..n {
            done[i] |= stop_now[i];
        }
        let plans: Vec<Plan> = out.iter().map(|o| o.plan.clone()).collect();
        observe(k, &plans);
    }
    Outcome {
        converged: out.iter().all(|o| o.converged),
        rounds: k,
        agents: out,
    }
}
