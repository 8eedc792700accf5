//! The whole mission (Algorithm 4) in the in-process driver, and Algorithm 3 as a
//! distributed state machine.
//!
//! What is guaranteed and tested here:
//! - small scenarios of the jamming family fly with every constraint of Eq. 54–57 holding
//!   (between samples too), every task satisfied at t_f and every survivor parked at rest on
//!   a distinct work position; their scheduled failures take effect and are reassigned;
//! - the same scenario gives the same results.json, byte for byte;
//! - the planning state machines under seeded, reordered and delayed delivery (and through
//!   the codec, with garbage frames) reach exactly the sequential reference's trajectories;
//! - crossing flows (groups swapping sides) end with every pair ≥ r_col;
//! - a mission that cannot be flown ends with an error naming the agent.

use std::path::PathBuf;
use std::sync::Arc;

use agent::geometry::{dist, ObstacleMap};
use agent::mission::Scenario;
use agent::mission_loop::{self, MissionError, Options};
use agent::planner::agent::{Member, PlannerAgent};
use agent::planner::check::{check, Sampled};
use agent::planner::grid::Grid;
use agent::planner::swarm::{self, AgentInput};
use agent::sim::{self, Network, Topology};
use protocol::RoundTag;

fn scenario(name: &str) -> Scenario {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name);
    Scenario::load(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn fly(s: &Scenario) -> mission_loop::Results {
    mission_loop::run(s, &Options::for_scenario(s), &mut |_| {})
        .unwrap_or_else(|e| panic!("{}: {e}", s.name))
        .0
}

/// Recomputes the hard check from the samples alone (independent of `outcome.check`).
fn recheck(r: &mission_loop::Results) -> (f64, f64, f64, f64) {
    let mut min_sep = f64::INFINITY;
    let mut min_obs = f64::INFINITY;
    let (mut v_max, mut u_max) = (0.0f64, 0.0f64);
    for (a, ta) in r.agents.iter().enumerate() {
        for w in ta.samples.windows(2) {
            for o in &r.obstacles {
                min_obs = min_obs.min(
                    agent::geometry::point_segment_distance(o.center, w[0].p, w[1].p) - o.radius,
                );
            }
        }
        for s in &ta.samples {
            v_max = v_max.max(agent::geometry::norm(s.v));
            u_max = u_max.max(agent::geometry::norm(s.u));
        }
        for tb in &r.agents[a + 1..] {
            let n = ta.samples.len().min(tb.samples.len());
            for k in 0..n {
                let k1 = (k + 1).min(n - 1);
                let d0 = agent::geometry::sub(ta.samples[k].p, tb.samples[k].p);
                let d1 = agent::geometry::sub(ta.samples[k1].p, tb.samples[k1].p);
                min_sep = min_sep.min(agent::geometry::point_segment_distance([0.0, 0.0], d0, d1));
            }
        }
    }
    (min_sep, min_obs, v_max, u_max)
}

#[test]
fn small_missions_fly_clean_and_survive_their_failures() {
    for name in ["small-4.toml", "small-8.toml", "small-12.toml"] {
        let s = scenario(name);
        let r = fly(&s);
        let o = &r.outcome;
        let tol = o.check.tolerance;
        let (sep, obs, v, u) = recheck(&r);
        assert!(sep >= s.dynamics.r_col - tol, "{name}: separation {sep}");
        assert!(obs >= -tol, "{name}: obstacle clearance {obs}");
        assert!(
            v <= s.dynamics.v_max + tol && u <= s.dynamics.u_max + tol,
            "{name}: {v} {u}"
        );
        assert!(o.check.holds, "{name}: {:?}", o.check);
        assert!(o.every_task_satisfied, "{name}: RSI {:?}", o.rsi);
        assert!(o.all_parked, "{name}: {:?}", o.parked);
        // Parked on distinct positions of the task assigned in the last round, at rest.
        for p in &o.parked {
            assert!(p.distance <= tol && p.speed <= tol, "{name}: {p:?}");
        }
        // Scheduled failures happened and the failed agents stopped sampling.
        let failed: Vec<_> = r.agents.iter().filter(|a| a.failed_at.is_some()).collect();
        if !s.failures.is_empty() {
            assert!(!failed.is_empty(), "{name}: no failure");
        }
        for a in &failed {
            let last = a.samples.last().expect("samples").t;
            assert!(
                last <= a.failed_at.unwrap() + 1e-9,
                "{name}: agent {} flew on",
                a.id
            );
            assert!(o.parked.iter().all(|p| p.agent != a.id));
        }
        // The round after a failure reassigns the survivors only.
        for rd in r.rounds.iter().filter(|rd| rd.epoch > 0) {
            assert!(rd.members.iter().all(|m| failed.iter().all(|a| a.id != *m)));
            assert!(rd.adopted);
        }
        // J_A is the smallest achieved RSI, and the bound is J_A / J*_LHR.
        let j_a = o.rsi.iter().copied().fold(f64::INFINITY, f64::min);
        assert_eq!(j_a, o.j_a);
        assert!((o.bound - o.j_a / o.dummy_lhr_survivors).abs() < 1e-12);
        assert!(
            o.bound <= 1.0 + 1e-9,
            "{name}: the bound {} exceeds 1",
            o.bound
        );
    }
}

#[test]
fn same_seed_same_results_byte_for_byte() {
    let s = scenario("small-8.toml");
    let a = serde_json::to_string(&fly(&s)).unwrap();
    let b = serde_json::to_string(&fly(&s)).unwrap();
    assert_eq!(a, b);
    // A different seed changes the run (tie-breaking, failure choice, delivery).
    let mut t = s.clone();
    t.seed ^= 1;
    let c = serde_json::to_string(&fly(&t)).unwrap();
    assert_ne!(a, c);
}

#[test]
fn unreachable_goal_is_reported_with_the_agent() {
    let mut s = scenario("small-4.toml");
    // 40 s is far too short to reach radars about a kilometre away.
    s.horizon.t_f = 40.0;
    s.horizon.t_h = 20.0;
    s.failures.clear();
    match mission_loop::run(&s, &Options::for_scenario(&s), &mut |_| {}) {
        Err(MissionError::Unflyable { agent, reason, .. }) => {
            assert!(s.agents.iter().any(|a| a.id == agent));
            assert!(reason.contains("t_f"), "{reason}");
        }
        other => panic!("expected an unflyable report, got {:?}", other.map(|_| ())),
    }
}

fn settings() -> swarm::Settings {
    let s = scenario("small-4.toml");
    swarm::Settings::for_scenario(&s)
}

/// Runs one planning round through the state machines with the given network.
fn distributed(
    grid: &Grid,
    map: &ObstacleMap,
    agents: &[AgentInput],
    s: swarm::Settings,
    net: &Network,
) -> Vec<Vec<[f64; 2]>> {
    let members: Vec<Member> = agents
        .iter()
        .enumerate()
        .map(|(i, a)| Member {
            id: i as u32,
            importance: a.importance,
            p0: a.p0,
        })
        .collect();
    let (g, m) = (Arc::new(grid.clone()), Arc::new(map.clone()));
    let mut nodes: Vec<PlannerAgent> = agents
        .iter()
        .enumerate()
        .map(|(i, a)| {
            PlannerAgent::new(
                i as u32,
                RoundTag { round: 3, epoch: 0 },
                net.mission,
                g.clone(),
                m.clone(),
                a.clone(),
                &members,
                s,
                Some(50_000),
            )
        })
        .collect();
    let rep = sim::run(
        &mut nodes,
        &Topology::Complete,
        net,
        600_000_000,
        50_000_000,
    );
    assert!(rep.finished, "planning did not finish: {rep:?}");
    nodes
        .iter()
        .map(|n| n.outcome().expect("done").nominal.clone())
        .collect()
}

/// n agents on a circle, each sent to the opposite point.
fn ring(n: usize, radius: f64) -> Vec<AgentInput> {
    (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            let (c, s) = (a.cos(), a.sin());
            AgentInput {
                importance: (i * 7 % n) as u32,
                p0: [radius * c, radius * s],
                v0: [0.0, 0.0],
                goal: [-radius * c, -radius * s],
                previous: None,
            }
        })
        .collect()
}

#[test]
fn state_machines_match_the_reference_under_any_delivery() {
    let grid = Grid::new(0.0, 80.0, 30.0, 1.0, 10.0);
    let map = ObstacleMap::new(&[agent::geometry::Circle {
        center: [0.0, 80.0],
        radius: 30.0,
    }]);
    let agents = ring(6, 200.0);
    let nets = (0..4u64).map(|seed| {
        let mut net = Network::ideal(7, seed);
        if seed > 0 {
            // Random delays reorder deliveries; some are lost and retransmitted.
            net.delay_us = (100, 20_000);
            net.loss = 0.1 * (seed - 1) as f64;
            net.codec = seed >= 2;
            net.garbage = if seed == 3 { 0.3 } else { 0.0 };
        }
        net
    });
    assert_matches_reference(&grid, &map, &agents, settings(), nets);
}

/// The state machines over each network give the sequential reference's nominals.
fn assert_matches_reference(
    grid: &Grid,
    map: &ObstacleMap,
    agents: &[AgentInput],
    s: swarm::Settings,
    nets: impl Iterator<Item = Network>,
) {
    let reference = swarm::plan_swarm(grid, map, agents, s);
    let want: Vec<_> = reference.agents.iter().map(|o| o.nominal.clone()).collect();
    for (k, net) in nets.enumerate() {
        let got = distributed(grid, map, agents, s, &net);
        assert_eq!(got, want, "network {k}: the outcome depends on delivery");
    }
}

/// The same with time-critical agents, whose precedence (`swarm::rank`) differs from the
/// importance order: six agents cross the centre of a ring towards goals at different
/// distances beyond it, with 50 s to go, so their slacks range from about 6 to 30 s. With
/// 10–20 % loss this deadlocked while an agent re-sent only its latest nominal: a less
/// important neighbour waited for a lost earlier iteration (see `PlannerAgent`).
#[test]
fn state_machines_match_the_reference_with_time_critical_agents() {
    let grid = Grid::new(0.0, 50.0, 30.0, 1.0, 10.0);
    let map = ObstacleMap::new(&[]);
    let beyond = [0.0, 120.0, 150.0, 180.0, 210.0, 240.0];
    let agents: Vec<AgentInput> = ring(6, 200.0)
        .into_iter()
        .zip(beyond)
        .map(|(mut a, r)| {
            let d = agent::geometry::norm(a.goal);
            a.goal = [a.goal[0] * r / d, a.goal[1] * r / d];
            a
        })
        .collect();
    let s = settings();
    let ranks: Vec<i64> = agents
        .iter()
        .map(|a| {
            swarm::rank(
                &grid,
                &swarm::iteration_zero(&grid, &map, a, &s).nominal,
                &s,
            )
        })
        .collect();
    let by_rank =
        |i: usize, j: usize| (ranks[i], agents[i].importance) < (ranks[j], agents[j].importance);
    let swapped = (0..6)
        .any(|i| (0..6).any(|j| by_rank(i, j) && agents[j].importance < agents[i].importance));
    assert!(swapped, "ranks {ranks:?} keep the importance order");
    assert!(ranks.contains(&swarm::RELAXED), "{ranks:?}");
    let nets = (0..3u64).map(|seed| {
        let mut net = Network::ideal(11, seed);
        if seed > 0 {
            net.delay_us = (100, 20_000);
            net.loss = 0.1 * seed as f64;
        }
        net
    });
    assert_matches_reference(&grid, &map, &agents, s, nets);
}

fn assert_clean(grid: &Grid, out: &swarm::Outcome, r_col: f64) {
    let plans: Vec<_> = out
        .agents
        .iter()
        .map(|o| o.plan.as_ref().expect("a plan"))
        .collect();
    let t: Vec<Sampled> = plans
        .iter()
        .map(|p| Sampled {
            p: &p.p,
            v: &p.v,
            u: &p.u,
        })
        .collect();
    let rep = check(&t, &[], grid.inner);
    assert!(rep.holds(r_col, 10.0, 3.0, 1e-4), "{rep:?}");
}

#[test]
fn crossing_flows_end_separated() {
    let s = settings();
    let grid = Grid::new(0.0, 90.0, 30.0, 1.0, 10.0);
    let map = ObstacleMap::new(&[]);
    // Two groups of four in columns 300 m apart swap sides: every path crosses the other
    // group's.
    let mut agents = Vec::new();
    for k in 0..4 {
        let y = 30.0 * k as f64;
        agents.push(AgentInput {
            importance: 2 * k,
            p0: [0.0, y],
            v0: [0.0, 0.0],
            goal: [300.0, y + 15.0],
            previous: None,
        });
        agents.push(AgentInput {
            importance: 2 * k + 1,
            p0: [300.0, y + 15.0],
            v0: [0.0, 0.0],
            goal: [0.0, y],
            previous: None,
        });
    }
    let out = swarm::plan_swarm(&grid, &map, &agents, s);
    assert_clean(&grid, &out, s.r_col);
    for (a, o) in agents.iter().zip(&out.agents) {
        assert!(dist(*o.plan.as_ref().unwrap().p.last().unwrap(), a.goal) < 1e-4);
    }
    // Eight agents through one point.
    let out = swarm::plan_swarm(&grid, &map, &ring(8, 200.0), s);
    assert_clean(&grid, &out, s.r_col);
}

/// Every acceptance goal of issue 3 on a flown mission: no collision (samples and segments,
/// recomputed from the samples), limits, every task satisfied, every survivor parked, the
/// Prop. 6 bound at least `bound`.
fn assert_acceptance(s: &Scenario, r: &mission_loop::Results, bound: f64) {
    let o = &r.outcome;
    let tol = o.check.tolerance;
    let (sep, obs, v, u) = recheck(r);
    assert!(sep >= s.dynamics.r_col - tol, "separation {sep}");
    assert!(o.check.holds, "{:?}", o.check);
    assert!(obs >= -tol, "obstacle clearance {obs}");
    assert!(
        v <= s.dynamics.v_max + tol && u <= s.dynamics.u_max + tol,
        "{v} {u}"
    );
    assert!(o.every_task_satisfied, "RSI {:?}", o.rsi);
    assert!(o.all_parked, "{:?}", o.parked);
    assert!(o.bound >= bound, "Prop. 6 bound {}", o.bound);
}

/// The paper's mission (Sec. 8), every acceptance goal of issue 3: no collision, limits,
/// obstacles, every task satisfied, every survivor parked, the Prop. 6 bound ≥ 0.97
/// (measured 0.9716, min separation 17.40 m), and the failures.
#[test]
fn jamming_50_acceptance() {
    let s = scenario("jamming-50.toml");
    let r = fly(&s);
    assert_acceptance(&s, &r, 0.97);
    // Half of task 1's agents (rounded) failed at 35 s.
    let first = &r.rounds[1];
    let on_task_1 = first
        .assignment
        .iter()
        .filter(|a| a.task == Some(0))
        .count();
    let failed: Vec<_> = r.agents.iter().filter(|a| a.failed_at.is_some()).collect();
    assert_eq!(failed.len(), (on_task_1 as f64 * 0.5).round() as usize);
    assert!(failed.iter().all(|a| a.failed_at == Some(35.0)));
}

/// The paper's mission with seed 2 instead of 2019 (the same agents, tasks and failure
/// rule; other random draws), where every acceptance goal holds too (measured: min
/// separation 16.25 m, bound 0.9753): a second guard of the planner and the allocation
/// against regressions. Not every seed meets every goal (README, "Known gaps": 11 of 20).
#[test]
fn jamming_50_seed_2_meets_every_acceptance_goal() {
    let mut s = scenario("jamming-50.toml");
    s.seed = 2;
    let r = fly(&s);
    assert_acceptance(&s, &r, 0.97);
}
