//! A synchronous reference of Algorithm 3 for a whole swarm in one call: every agent first
//! plans alone among the obstacles (line 1), then, round after round and in importance
//! order, each re-solves Problem 6 with the linearised avoidance (Eq. 37) of every more
//! important neighbour (Assumption 8: lower importance value, within R_comm at the start)
//! about the latest nominal trajectories (those more important agents re-planned in this
//! round already), until no trajectory moves more than ε_SCP and every pair keeps r_col
//! inside the horizon — or the round bound is hit.
//!
//! Avoidance constraints carry penalised slacks, so no problem becomes infeasible from a bad
//! nominal (the remedy of online_dmpc, NOTES.md); the result is then checked hard
//! ([`min_separation`]). Between samples two agents' relative position moves on a straight
//! segment of length at most 2·V_max·Δt, so samples keep r_col plus the margin of
//! [`super::scp::segment_margin`].
//!
//! This is the reference the distributed state machine is checked against, not the state
//! machine itself.

use super::convex::{self, HalfPlane, Plan, Problem, SolveError};
use super::grid::Grid;
use super::scp::{self, obstacle_planes, segment_margin};
use crate::geometry::{dist, ObstacleMap, Vec2};

/// One agent's planning input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentInput {
    /// Importance ρ_i: agents avoid those with a lower value.
    pub importance: u32,
    pub p0: Vec2,
    pub v0: Vec2,
    pub goal: Vec2,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    pub scp: scp::Settings,
    pub r_col: f64,
    pub r_comm: f64,
    pub v_max: f64,
    pub u_max: f64,
    /// Penalty per metre of avoidance violation.
    pub slack_weight: f64,
    pub max_rounds: u32,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub plans: Vec<Plan>,
    pub rounds: u32,
    /// Convex solves per agent.
    pub solves: Vec<u32>,
    pub converged: bool,
    /// Smallest distance between two agents over the horizon's samples and straight steps.
    pub min_separation: f64,
}

/// Smallest distance between any two trajectories over states 0..=`upto`, including the
/// straight steps between samples.
pub fn min_separation(paths: &[&[Vec2]], upto: usize) -> f64 {
    let t: Vec<super::check::Sampled> = paths
        .iter()
        .map(|p| super::check::Sampled { p, v: &[], u: &[] })
        .collect();
    super::check::check(&t, &[], upto).min_separation
}

/// Plans every agent (see the module docs).
pub fn plan_swarm(
    grid: &Grid,
    map: &ObstacleMap,
    agents: &[AgentInput],
    s: Settings,
) -> Result<Outcome, (usize, SolveError)> {
    let n = agents.len();
    let mut plans = Vec::with_capacity(n);
    let mut solves = vec![0u32; n];
    for (i, a) in agents.iter().enumerate() {
        let out = scp::plan_alone(grid, map, a.p0, a.v0, a.goal, s.v_max, s.u_max, &[], s.scp)
            .map_err(|e| (i, e))?;
        solves[i] += out.solves;
        plans.push(out.plan);
    }
    let inner = grid.inner;
    let margin = |k: usize| {
        let h = grid.dt[k - 1].max(grid.dt.get(k).copied().unwrap_or(0.0));
        segment_margin(s.r_col, 2.0 * s.v_max * h)
    };
    let mut rounds = 0;
    let mut converged = false;
    while rounds < s.max_rounds {
        rounds += 1;
        // Gauss–Seidel in importance order: an agent sees the trajectories its more
        // important neighbours planned in this very round.
        let mut nominal: Vec<Vec<Vec2>> = plans.iter().map(|p| p.p.clone()).collect();
        let mut max_change: f64 = 0.0;
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by_key(|&i| agents[i].importance);
        for &i in &order {
            let a = &agents[i];
            let mut planes = obstacle_planes(grid, &nominal[i], map.circles(), s.v_max);
            for (l, b) in agents.iter().enumerate() {
                if l == i || b.importance >= a.importance || dist(a.p0, b.p0) > s.r_comm {
                    continue;
                }
                let pairs = nominal[i]
                    .iter()
                    .zip(&nominal[l])
                    .enumerate()
                    .take(inner + 1)
                    .skip(1);
                for (k, (&own, &other)) in pairs {
                    planes.extend(HalfPlane::keep_out(k, own, other, s.r_col + margin(k)));
                }
            }
            let plan = convex::solve(&Problem {
                grid,
                p0: a.p0,
                v0: a.v0,
                goal: a.goal,
                v_max: s.v_max,
                u_max: s.u_max,
                half_planes: &planes,
                rho: s.scp.rho,
                slack_weight: Some(s.slack_weight),
            })
            .map_err(|e| (i, e))?;
            solves[i] += 1;
            max_change = max_change.max(
                plan.p
                    .iter()
                    .zip(&nominal[i])
                    .map(|(x, y)| dist(*x, *y))
                    .fold(0.0, f64::max),
            );
            nominal[i] = plan.p.clone();
            plans[i] = plan;
        }
        let paths: Vec<&[Vec2]> = plans.iter().map(|p| p.p.as_slice()).collect();
        if max_change < s.scp.eps && min_separation(&paths, inner) >= s.r_col {
            converged = true;
            break;
        }
    }
    let paths: Vec<&[Vec2]> = plans.iter().map(|p| p.p.as_slice()).collect();
    let min_sep = min_separation(&paths, inner);
    Ok(Outcome {
        plans,
        rounds,
        solves,
        converged,
        min_separation: min_sep,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_agents_swap_sides_head_on() {
        let g = Grid::new(0.0, 60.0, 60.0, 1.0, 10.0);
        let map = ObstacleMap::new(&[]);
        let agents = [
            AgentInput {
                importance: 0,
                p0: [0.0, 0.0],
                v0: [0.0, 0.0],
                goal: [400.0, 0.0],
            },
            AgentInput {
                importance: 1,
                p0: [400.0, 2.0],
                v0: [0.0, 0.0],
                goal: [0.0, 2.0],
            },
        ];
        let out = plan_swarm(&g, &map, &agents, super::tests_settings()).unwrap();
        assert!(
            out.converged,
            "{} rounds, separation {}",
            out.rounds, out.min_separation
        );
        assert!(out.min_separation >= 15.0, "{}", out.min_separation);
        for (a, p) in agents.iter().zip(&out.plans) {
            assert!(dist(*p.p.last().unwrap(), a.goal) < 1e-4);
        }
    }
}

#[cfg(test)]
mod crossing {
    use super::*;

    /// n agents on a circle of radius 200 m, each sent to the opposite point: every straight
    /// path crosses the centre at the same time.
    pub fn ring(n: usize) -> Vec<AgentInput> {
        (0..n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                let (c, s) = (a.cos(), a.sin());
                AgentInput {
                    importance: i as u32,
                    p0: [200.0 * c, 200.0 * s],
                    v0: [0.0, 0.0],
                    goal: [-200.0 * c, -200.0 * s],
                }
            })
            .collect()
    }

    /// Up to 8 agents whose straight paths all cross at one point at one time end
    /// separated.
    #[test]
    fn crossings_through_one_point() {
        let g = Grid::new(0.0, 60.0, 60.0, 1.0, 10.0);
        let map = ObstacleMap::new(&[]);
        for n in [3, 4, 6, 8] {
            let out = plan_swarm(&g, &map, &ring(n), super::tests_settings()).unwrap();
            assert!(
                out.converged,
                "{n} agents: {} rounds, separation {}",
                out.rounds, out.min_separation
            );
            assert!(out.min_separation >= 15.0);
            // The hard check of Eq. 54–57 (between samples too) on the whole plans.
            let t: Vec<super::super::check::Sampled> = out
                .plans
                .iter()
                .map(|p| super::super::check::Sampled {
                    p: &p.p,
                    v: &p.v,
                    u: &p.u,
                })
                .collect();
            let report = super::super::check::check(&t, &[], g.inner);
            assert!(
                report.holds(15.0, 10.0, 3.0, 1e-5),
                "{n} agents: {report:?}"
            );
        }
    }
}

#[cfg(test)]
fn tests_settings() -> Settings {
    Settings {
        scp: scp::Settings {
            max_iters: 20,
            eps: 2.5,
            rho: scp::RHO,
        },
        r_col: 15.0,
        r_comm: 615.0,
        v_max: 10.0,
        u_max: 3.0,
        slack_weight: 1e3,
        max_rounds: 30,
    }
}
