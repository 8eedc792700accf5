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
//! - an agent that cannot reach its goal by t_f flies safely and is reported not parked, with
//!   the reason.

use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

use agent::geometry::ObstacleMap;
use agent::mission::Scenario;
use agent::mission_loop::{self, Options};
use agent::planner::agent::{Member, PlannerAgent};
use agent::planner::grid::Grid;
use agent::planner::plan::Plan;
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

/// The paper's mission as it is, flown once for every test that looks at it.
/// The whole mission with its rounds decided by `d`.
fn fly_with(s: &Scenario, d: &mut dyn mission_loop::Decider) -> mission_loop::Results {
    mission_loop::run_with(s, d, mission_loop::TOLERANCE, &mut |_| {})
        .unwrap_or_else(|e| panic!("{e}"))
        .0
}

/// An agent (not among the first three) that the scenario's scheduled failure spares.
fn spared(s: &Scenario) -> u32 {
    fly(s)
        .agents
        .iter()
        .find(|a| a.failed_at.is_none() && a.id > 2)
        .expect("a survivor")
        .id
}

fn jamming_50() -> &'static (Scenario, mission_loop::Results) {
    static FLOWN: OnceLock<(Scenario, mission_loop::Results)> = OnceLock::new();
    FLOWN.get_or_init(|| {
        let s = scenario("jamming-50.toml");
        let r = fly(&s);
        (s, r)
    })
}

/// Recomputes the hard check from the samples alone (independent of `outcome.check`), in
/// continuous time: between samples each agent flies p + v·τ + ½u·τ² (u held over the step),
/// here sub-sampled 100 times per step: at 20 m/s of closing speed a pair moves 0.2 m
/// relative to each other in a sub-step of 0.01 s, so the true closest approach is at most
/// 0.1 m below the smallest sub-sampled distance.
fn recheck(r: &mission_loop::Results) -> (f64, f64, f64, f64) {
    const SUB: usize = 100;
    let at = |s: &mission_loop::Sample, tau: f64| {
        [
            s.p[0] + s.v[0] * tau + 0.5 * s.u[0] * tau * tau,
            s.p[1] + s.v[1] * tau + 0.5 * s.u[1] * tau * tau,
        ]
    };
    // Every agent's sub-sampled positions, step by step.
    let paths: Vec<Vec<agent::geometry::Vec2>> = r
        .agents
        .iter()
        .map(|ta| {
            let mut out = Vec::new();
            for w in ta.samples.windows(2) {
                let h = w[1].t - w[0].t;
                out.extend((0..SUB).map(|j| at(&w[0], h * j as f64 / SUB as f64)));
            }
            out.extend(ta.samples.last().map(|s| s.p));
            out
        })
        .collect();
    let mut min_sep = f64::INFINITY;
    let mut min_obs = f64::INFINITY;
    let (mut v_max, mut u_max) = (0.0f64, 0.0f64);
    for (a, ta) in r.agents.iter().enumerate() {
        for p in &paths[a] {
            for o in &r.obstacles {
                min_obs = min_obs.min(agent::geometry::dist(o.center, *p) - o.radius);
            }
        }
        for s in &ta.samples {
            v_max = v_max.max(agent::geometry::norm(s.v));
            u_max = u_max.max(agent::geometry::norm(s.u));
        }
        for b in a + 1..r.agents.len() {
            for (pa, pb) in paths[a].iter().zip(&paths[b]) {
                min_sep = min_sep.min(agent::geometry::dist(*pa, *pb));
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
        assert_flown_safely(name, &s, &r);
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

/// The simulator runs the agents that have work at one instant on rayon's threads: the
/// mission is the same, byte for byte, on one thread and on three, with synchronous
/// delivery (its planning instants run on the threads), the same with garbage frames
/// among them, and with jittery, lossy delivery (retransmission repairs it) and garbage
/// frames, whose draws the threads must not reorder.
#[test]
fn the_simulator_gives_the_same_mission_on_any_number_of_threads() {
    let s = scenario("small-8.toml");
    let ideal = Options::for_scenario(&s);
    let mut junk = ideal.clone();
    junk.net.garbage = 0.05;
    let mut rough = junk.clone();
    rough.net.delay_us = (200, 5000);
    rough.net.loss = 0.1;
    rough.round.coalition.retransmit_us = Some(20_000);
    rough.round.plan_retransmit_us = Some(20_000);
    for opts in [ideal, junk, rough] {
        let on = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let r = pool.install(|| mission_loop::run(&s, &opts, &mut |_| {}));
            serde_json::to_string(&r.unwrap_or_else(|e| panic!("{e}")).0).unwrap()
        };
        let one = on(1);
        assert_eq!(one, on(3), "{:?}", opts.net);
    }
}

/// A goal that cannot be reached by t_f does not stop the mission: the agent flies as far
/// as it can, safely, and the outcome says it is not parked and why. With t_f = 110 s the
/// radars, about 1.1 km away, are within what no agent can exceed (so the rounds send the
/// agents there) but beyond what they can count on; with t_f = 40 s they are beyond what any
/// agent can fly, and no agent is sent anywhere: each holds where it is.
#[test]
fn an_unreachable_goal_is_reported_not_parked_with_the_reason() {
    for t_f in [110.0, 40.0] {
        let mut s = scenario("small-4.toml");
        s.horizon.t_f = t_f;
        s.horizon.t_h = 30.0;
        s.horizon.replan_every = 20.0;
        s.failures.clear();
        let r = fly(&s);
        let o = &r.outcome;
        assert!(o.check.holds, "t_f = {t_f}: {:?}", o.check);
        if t_f > 100.0 {
            assert!(!o.all_parked);
            for p in &o.parked {
                let why = p
                    .reason
                    .as_deref()
                    .expect("a reason for every agent not parked");
                assert!(why.contains("out of reach"), "agent {}: {why}", p.agent);
            }
        } else {
            assert!(r
                .rounds
                .iter()
                .all(|rd| rd.assignment.iter().all(|a| a.task.is_none())));
            assert!(!o.every_task_satisfied);
            for a in &r.agents {
                let (first, last) = (&a.samples[0], a.samples.last().unwrap());
                assert_eq!(first.p, last.p, "agent {} moved", a.id);
            }
        }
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
) -> Vec<Plan> {
    let members: Vec<Member> = agents
        .iter()
        .map(|a| Member { id: a.id, p0: a.p0 })
        .collect();
    let (g, m) = (Arc::new(grid.clone()), Arc::new(map.clone()));
    let mut nodes: Vec<PlannerAgent> = agents
        .iter()
        .map(|a| {
            let round = agent::planner::agent::PlanningRound {
                tag: RoundTag { round: 3, epoch: 0 },
                mission: net.mission,
                grid: g.clone(),
                map: m.clone(),
                settings: s,
                retransmit_us: Some(50_000),
            };
            PlannerAgent::new(round, a.clone(), &members, &[])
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
        .map(|n| n.outcome().expect("done").plan.clone())
        .collect()
}

/// n agents on a circle, each sent to the opposite point, from rest.
fn ring(grid: &Grid, map: &ObstacleMap, n: usize, radius: f64) -> Vec<AgentInput> {
    (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            let (c, s) = (a.cos(), a.sin());
            let p0 = [radius * c, radius * s];
            AgentInput::new(
                grid,
                map,
                (i * 7 % n) as u32,
                Plan::hover(grid, p0),
                [-p0[0], -p0[1]],
            )
        })
        .collect()
}

/// Algorithm 3's state machines, over seeded networks that delay, reorder, lose, encode and
/// garble their messages, end with exactly the sequential reference's plans: six agents
/// crossing a ring's centre past an obstacle, one of them parked on its goal (it keeps still
/// from iteration 0 and the others go round it).
#[test]
fn state_machines_match_the_reference_under_any_delivery() {
    let grid = Grid::new(0.0, 45.0, 30.0, 1.0, 10.0).with_stop(4);
    let map = ObstacleMap::new(&[agent::geometry::Circle {
        center: [0.0, 60.0],
        radius: 20.0,
    }]);
    let mut agents = ring(&grid, &map, 6, 120.0);
    agents.push(AgentInput::new(
        &grid,
        &map,
        6,
        Plan::hover(&grid, [-20.0, 0.0]),
        [-20.0, 0.0],
    ));
    assert!(agents[6].parked());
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
    let nets: Vec<Network> = nets.collect();
    // The default stopping, and the one that does not wait for close neighbours.
    for unpressed in [false, true] {
        let s = swarm::Settings {
            stop_unpressed: unpressed,
            ..settings()
        };
        let reference =
            agent::planner::reference::plan_swarm(&grid, &map, &agents, s, &mut |_, _| {});
        let want: Vec<Plan> = reference.agents.iter().map(|o| o.plan.clone()).collect();
        assert!(reference.rounds > 2, "{} iterations", reference.rounds);
        assert_eq!(want[6], agents[6].start, "the parked agent moved");
        let refs: Vec<&Plan> = want.iter().collect();
        let rep = agent::planner::check::check_safe(&grid, &refs, map.circles());
        assert!(rep.holds(s.r_col, s.v_max, s.u_max, 0.0), "{rep:?}");
        for (k, net) in nets.iter().enumerate() {
            let got = distributed(&grid, &map, &agents, s, net);
            assert_eq!(
                got, want,
                "network {k}, stop_unpressed {unpressed}: the outcome depends on delivery"
            );
        }
    }
}

/// A flown mission (`what`) kept r_col and the obstacles in continuous time (recomputed
/// from the samples, and by its own check) and the limits, and satisfied every task.
fn assert_flown_safely(what: &str, s: &Scenario, r: &mission_loop::Results) {
    let o = &r.outcome;
    let tol = o.check.tolerance;
    let (sep, obs, v, u) = recheck(r);
    assert!(sep >= s.dynamics.r_col - tol, "{what}: separation {sep}");
    assert!(obs >= -tol, "{what}: obstacle clearance {obs}");
    assert!(
        v <= s.dynamics.v_max + tol && u <= s.dynamics.u_max + tol,
        "{what}: {v} {u}"
    );
    assert!(o.check.holds, "{what}: {:?}", o.check);
    assert!(o.every_task_satisfied, "{what}: RSI {:?}", o.rsi);
}

/// Every acceptance goal of the planner on a flown mission: no collision (in continuous
/// time, recomputed from the samples), limits, every task satisfied, every survivor parked, the
/// Prop. 6 bound at least `bound`.
fn assert_acceptance(s: &Scenario, r: &mission_loop::Results, bound: f64) {
    let o = &r.outcome;
    assert_flown_safely(&s.name, s, r);
    assert!(o.all_parked, "{:?}", o.parked);
    assert!(o.bound >= bound, "Prop. 6 bound {}", o.bound);
}

/// The paper's mission (Sec. 8), every acceptance goal of the planner: no collision, limits,
/// obstacles, every task satisfied, every survivor parked, the Prop. 6 bound ≥ 0.97
/// (measured 0.9750, min separation 15.76 m), and the failures.
#[test]
fn jamming_50_acceptance() {
    let (s, r) = jamming_50();
    assert_acceptance(s, r, 0.97);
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
/// separation 15.71 m, bound 0.9725): a second guard of the planner and the allocation
/// against regressions. Over seeds 0–99 every mission is collision-free, but not every one
/// parks every agent or reaches 0.97 (docs/planner.md).
#[test]
fn jamming_50_seed_2_meets_every_acceptance_goal() {
    let mut s = scenario("jamming-50.toml");
    s.seed = 2;
    let r = fly(&s);
    assert_acceptance(&s, &r, 0.97);
}

/// The paper's mission with the coalitions balanced on positions
/// (`algorithm.balance_positions`): every acceptance goal holds, and the Prop. 6 bound is
/// higher than without (measured: 0.9802 against 0.9750, min separation 15.72 m).
#[test]
fn jamming_50_balanced_on_positions_meets_every_goal_with_a_higher_bound() {
    let mut s = scenario("jamming-50.toml");
    s.algorithm.balance_positions = Some(true);
    let r = fly(&s);
    assert_acceptance(&s, &r, 0.977);
}

/// Planning's stopping that does not wait for close neighbours (`algorithm.stop_unpressed`):
/// the paper's mission still meets every goal with fewer solves (measured: bound 0.9753,
/// min separation 15.78 m, 2 056 solves against 2 991), and `small-8` stays safe (there it
/// takes more: 291 against 250).
#[test]
fn stopping_without_waiting_for_unpressed_neighbours_is_safe_and_takes_fewer_solves() {
    let solves =
        |r: &mission_loop::Results| -> u32 { r.rounds.iter().map(|rd| rd.planning.solves).sum() };
    let (s, waiting) = jamming_50();
    let mut s = s.clone();
    s.algorithm.stop_unpressed = Some(true);
    let r = fly(&s);
    assert_acceptance(&s, &r, 0.97);
    assert!(
        solves(&r) < solves(waiting),
        "{} solves against {} waiting",
        solves(&r),
        solves(waiting)
    );
    let mut s = scenario("small-8.toml");
    s.algorithm.stop_unpressed = Some(true);
    let r = fly(&s);
    assert_flown_safely("small-8, stop_unpressed", &s, &r);
}

/// A plan that contradicts the one already received from the same neighbour for the same
/// iteration is refused and counted (the first stays), and one claiming an iteration beyond
/// the bound is dropped, before and after the first is consumed.
#[test]
fn a_contradicting_or_absurd_plan_is_refused() {
    use agent::node::Micros;
    use protocol::Body;
    let grid = Grid::new(0.0, 60.0, 30.0, 1.0, 10.0).with_stop(4);
    let map = ObstacleMap::new(&[]);
    let agents = ring(&grid, &map, 2, 60.0);
    let members: Vec<Member> = agents
        .iter()
        .map(|a| Member { id: a.id, p0: a.p0 })
        .collect();
    let s = settings();
    let make = |a: &AgentInput| {
        let round = agent::planner::agent::PlanningRound {
            tag: RoundTag { round: 0, epoch: 0 },
            mission: 1,
            grid: Arc::new(grid.clone()),
            map: Arc::new(map.clone()),
            settings: s,
            retransmit_us: None,
        };
        PlannerAgent::new(round, a.clone(), &members, &[])
    };
    let (mut a, mut b) = (make(&agents[0]), make(&agents[1]));
    let Some(Body::Nominal(n)) = b.poll_transmit(Micros::ZERO) else {
        panic!("a first nominal")
    };
    let from = agents[1].id;
    a.handle_message(Micros::ZERO, from, &Body::Nominal(n.clone()));
    let received = a.stats().received;
    let mut other = (*n).clone();
    other.p[1][0] += 5.0;
    a.handle_message(Micros::ZERO, from, &Body::Nominal(Arc::new(other)));
    assert_eq!(a.stats().conflicts, 1);
    // The same plan again (a retransmission) is no conflict.
    a.handle_message(Micros::ZERO, from, &Body::Nominal(n.clone()));
    assert_eq!(a.stats().conflicts, 1);
    let dropped = a.stats().dropped;
    let mut far = (*n).clone();
    far.iter = s.max_iters + 1;
    a.handle_message(Micros::ZERO, from, &Body::Nominal(Arc::new(far)));
    assert_eq!(a.stats().dropped, dropped + 1);
    assert!(a.stats().received >= received);
}

/// An agent out of the round (lost by the clock, still flying) is a neighbour that does not
/// move on: a member whose straight path runs through where it brakes to keeps r_col from it
/// in continuous time — and, planned without it, would not.
#[test]
fn members_keep_clear_of_an_agent_out_of_the_round() {
    let s = scenario("small-4.toml");
    let map = ObstacleMap::new(&[]);
    // The last horizon, which reaches t_f: the member must arrive within it.
    let grid = Grid::for_scenario(&s, s.horizon.t_f - s.horizon.t_h);
    let settings = swarm::Settings::for_scenario(&s);
    // It brakes towards the member's path and stops on it (hovering ones are discs in the
    // planner's map: `round::agent`).
    let hover = Plan::brake(&grid, [10.0, 2.0], [-6.0, 0.0], s.dynamics.u_max).expect("brakes");
    let (p, v) = hover.safe_states(&grid);
    let out = protocol::control::OutPlan { agent: 9, p, v };
    let plan_with = |out: &[protocol::control::OutPlan]| {
        let me = AgentInput::new(
            &grid,
            &map,
            1,
            Plan::hover(&grid, [-60.0, 0.0]),
            [60.0, 0.0],
        );
        let members = [Member { id: 1, p0: me.p0 }];
        let round = agent::planner::agent::PlanningRound {
            tag: RoundTag { round: 0, epoch: 0 },
            mission: 7,
            grid: Arc::new(grid.clone()),
            map: Arc::new(map.clone()),
            settings,
            retransmit_us: None,
        };
        let mut nodes = vec![PlannerAgent::new(round, me, &members, out)];
        let rep = sim::run(
            &mut nodes,
            &Topology::Complete,
            &Network::ideal(7, 1),
            600_000_000,
            50_000_000,
        );
        assert!(rep.finished, "planning did not finish: {rep:?}");
        nodes[0].outcome().expect("done").plan.clone()
    };
    let r_col = s.dynamics.r_col;
    let around = plan_with(std::slice::from_ref(&out));
    let safe = agent::planner::check::check_safe(&grid, &[&around, &hover], &[]);

    assert!(
        safe.holds(r_col, s.dynamics.v_max, s.dynamics.u_max, 1e-6),
        "{safe:?}"
    );
    let through = plan_with(&[]);
    let blind = agent::planner::check::check_safe(&grid, &[&through, &hover], &[]);
    assert!(blind.min_separation < r_col, "{blind:?}");
}

/// The driver of [`a_lost_agent_flies_on_is_kept_clear_of_and_rejoins`]: the in-process
/// rounds, with agent `agent` lost (as a process cut off) while round `lost_in` is decided
/// — after it decided it — and its process there again from window `back_at` on.
struct CutOff {
    inner: mission_loop::InProcess,
    agent: u32,
    lost_in: u32,
    back_at: Option<f64>,
    lost: bool,
}

impl mission_loop::Decider for CutOff {
    fn decide(
        &mut self,
        s: &Scenario,
        call: &mission_loop::RoundCall,
    ) -> Result<mission_loop::Decisions, mission_loop::MissionError> {
        let d = self.inner.decide(s, call)?;
        if call.index == self.lost_in && !self.lost {
            self.lost = true;
            return Ok(mission_loop::Decisions {
                reports: Vec::new(),
                lost: vec![self.agent],
                ..d
            });
        }
        Ok(d)
    }
    fn fail(&mut self, agents: &[u32], t: f64) -> Result<(), mission_loop::MissionError> {
        self.inner.fail(agents, t)
    }
    fn back(&mut self, out: &[u32], t: f64, _at: f64) -> Vec<u32> {
        match self.back_at {
            Some(at) if t >= at && out.contains(&self.agent) => vec![self.agent],
            _ => Vec::new(),
        }
    }
}

/// An agent lost without a scheduled failure keeps flying its plan in force (its safe part,
/// then hovering); the survivors plan around it; it is taken back two rounds later from where
/// its flight took it (its own life continues its plan window by window, bit for bit as the
/// clock does, else its report's start state would not match) and the mission completes:
/// collision-free in continuous time with its track included, every task satisfied. Kept
/// out to the end, it is reported out, not parked.
#[test]
fn a_lost_agent_flies_on_is_kept_clear_of_and_rejoins() {
    let s = scenario("small-12.toml");
    let x = spared(&s);
    let run = |back_at: Option<f64>| {
        let mut d = CutOff {
            inner: mission_loop::InProcess::new(Options::for_scenario(&s)),
            agent: x,
            lost_in: 2,
            back_at,
            lost: false,
        };
        fly_with(&s, &mut d)
    };
    for back_at in [Some(80.0), None] {
        let r = run(back_at);
        let o = &r.outcome;
        assert!(o.check.holds, "{:?}", o.check);
        let (sep, clear, _, _) = recheck(&r);
        assert!(sep >= s.dynamics.r_col - 0.1, "separation {sep}");
        assert!(clear >= -0.1, "obstacle clearance {clear}");
        assert!(o.every_task_satisfied, "{:?}", o.rsi);
        let kinds = |k: mission_loop::EventKind| r.events.iter().filter(|e| e.kind == k).count();
        assert_eq!(kinds(mission_loop::EventKind::Lost), 1, "{:?}", r.events);
        assert_eq!(
            kinds(mission_loop::EventKind::Conflict),
            0,
            "{:?}",
            r.events
        );
        // Its track goes on while it is out.
        let track = r.agents.iter().find(|a| a.id == x).expect("its track");
        assert_eq!(track.failed_at, None);
        assert_eq!(track.samples.len(), r.agents[0].samples.len());
        let member = |i: usize| r.rounds[i].members.contains(&x);
        assert!(member(1) && !member(2) && !member(3));
        match back_at {
            Some(_) => {
                assert_eq!(
                    kinds(mission_loop::EventKind::Rejoined),
                    1,
                    "{:?}",
                    r.events
                );
                assert!(member(4) && member(r.rounds.len() - 1));
                assert!(o.out.is_empty());
                assert!(o.parked.iter().any(|p| p.agent == x));
                assert!(o.all_parked, "{:?}", o.parked);
            }
            None => {
                assert_eq!(kinds(mission_loop::EventKind::Rejoined), 0);
                assert_eq!(o.out, vec![x]);
                assert!(o.parked.iter().all(|p| p.agent != x));
            }
        }
    }
}

/// Decides like the simulator but, in round `lost_in`, holds no report of `agent`: the
/// flight records of an agent killed after its ground station died, before its record held
/// the round the others decided with it (`orchestrator collect`).
struct Unrecorded {
    inner: mission_loop::InProcess,
    agent: u32,
    lost_in: u32,
}

impl mission_loop::Decider for Unrecorded {
    fn decide(
        &mut self,
        s: &Scenario,
        call: &mission_loop::RoundCall,
    ) -> Result<mission_loop::Decisions, mission_loop::MissionError> {
        let mut d = self.inner.decide(s, call)?;
        if call.index == self.lost_in {
            d.reports.retain(|r| r.agent != self.agent);
            d.vanished = vec![self.agent];
        }
        Ok(d)
    }
    fn fail(&mut self, agents: &[u32], t: f64) -> Result<(), mission_loop::MissionError> {
        self.inner.fail(agents, t)
    }
}

/// A member whose decision of a round is in no record leaves the results at that window's
/// start: its track ends there (`unrecorded_from`), an event says why, and the mission is
/// assembled from the others' reports (which name it among the round's members) and checked
/// without it from then on.
#[test]
fn a_member_whose_decision_no_record_holds_leaves_the_results_at_its_window() {
    let s = scenario("small-12.toml");
    let x = spared(&s);
    let mut d = Unrecorded {
        inner: mission_loop::InProcess::new(Options::for_scenario(&s)),
        agent: x,
        lost_in: 3,
    };
    let r = fly_with(&s, &mut d);
    let t3 = 3.0 * s.horizon.replan_every;
    let track = r.agents.iter().find(|a| a.id == x).expect("its track");
    assert_eq!(track.unrecorded_from, Some(t3));
    assert_eq!(track.failed_at, None);
    assert_eq!(track.samples.last().map(|p| p.t), Some(t3));
    let lost: Vec<_> = r
        .events
        .iter()
        .filter(|e| e.kind == mission_loop::EventKind::Lost)
        .collect();
    assert_eq!(lost.len(), 1, "{:?}", r.events);
    assert_eq!((lost[0].agent, lost[0].t), (Some(x), t3));
    assert!(r.rounds[2].members.contains(&x));
    assert!(r.rounds[3..].iter().all(|rd| !rd.members.contains(&x)));
    assert!(r.outcome.check.holds, "{:?}", r.outcome.check);
    assert!(r.outcome.parked.iter().all(|p| p.agent != x));
}

/// A round late in the mission sends no agent to a task it cannot reach by t_f. In
/// `small-8` an agent cut off in some round is taken back at t = 100, 120 or 140 s; the
/// round that takes it back re-forms every coalition, and balancing the three radars again
/// would move agents between them, some 430–850 m apart. Before the rule of
/// [`agent::mission::costs::round_row`], over every agent cut off in round 1, 2 or 3 and
/// taken back at 60–140 s (120 missions), rounds sent agents beyond their reach 173 times
/// and 128 agents other than the one taken back ended short; each of the four cases here
/// had such a round (with the rule: once in the 120, a kept assignment whose agent had
/// fallen 7 m behind, and 5 agents short). Here every agent assigned a task in any round
/// could still reach its task's rings (the shortest path less the ring's radius within
/// [`agent::position::farthest`] of the time left; one that can reach no task is left
/// void), every task is satisfied, and every survivor parks but the one taken back, which
/// hovered where its last plan left it and may have nothing in reach.
#[test]
fn a_late_round_sends_no_agent_beyond_its_reach() {
    let s = scenario("small-8.toml");
    let map = ObstacleMap::new(&s.circles());
    for (x, lost_in, back_at) in [(4, 1, 120.0), (0, 1, 120.0), (2, 2, 100.0), (7, 3, 140.0)] {
        let mut d = CutOff {
            inner: mission_loop::InProcess::new(Options::for_scenario(&s)),
            agent: x,
            lost_in,
            back_at: Some(back_at),
            lost: false,
        };
        let r = fly_with(&s, &mut d);
        let o = &r.outcome;
        assert!(o.check.holds, "back at {back_at}: {:?}", o.check);
        assert!(o.every_task_satisfied, "back at {back_at}: {:?}", o.rsi);
        assert_eq!(
            r.events
                .iter()
                .filter(|e| e.kind == mission_loop::EventKind::Rejoined)
                .count(),
            1,
            "back at {back_at}: {:?}",
            r.events
        );
        let at = |id: u32, t: f64| {
            let track = r.agents.iter().find(|a| a.id == id).expect("a track");
            track
                .samples
                .iter()
                .find(|x| (x.t - t).abs() < 1e-6)
                .map(|x| x.p)
                .expect("a sample at the window's start")
        };
        for rd in &r.rounds {
            let reach = agent::position::farthest(
                s.dynamics.v_max,
                s.dynamics.u_max,
                s.horizon.t_f - rd.window_start,
            );
            for a in &rd.assignment {
                let Some(j) = a.task else { continue };
                let d = map
                    .path_length(at(a.agent, rd.window_start), s.tasks[j].center)
                    .unwrap()
                    - agent::mission::costs::position_radius(&s, j);
                assert!(
                    d <= reach,
                    "back at {back_at}: round {} (t = {} s) sends agent {} to task {j}, \
                     {d:.0} m beyond its ring's near side, {reach:.0} m in reach",
                    rd.index,
                    rd.window_start,
                    a.agent
                );
            }
        }
        // Every survivor parks but the one taken back.
        for p in &o.parked {
            if p.agent == x {
                let why = p.reason.as_deref().unwrap_or("");
                assert!(
                    p.reason.is_none() || p.distance < 5.0 || why.contains("out of reach"),
                    "back at {back_at}: {p:?}"
                );
            } else {
                assert!(p.reason.is_none(), "back at {back_at}: {p:?}");
            }
        }
    }
}

/// A mission whose agents, flying to tasks far apart, leave the communication graph by
/// R_comm split (Assumption 4 no longer holds): `small-4` with R_comm = 615 m and its second
/// radar 247 m farther south, 780 m from the first, so that the two coalitions, parked on
/// rings of 60 m, hear nobody of the other. The rounds go on as over the deployment's router
/// (every member hears every other), the loop records them (event `disconnected`), and the
/// mission ends collision-free with every task satisfied and every agent parked. (Before,
/// the whole mission ended with an error at that round.)
#[test]
fn a_mission_whose_agents_split_the_radio_graph_goes_on() {
    let mut s = scenario("small-4.toml");
    s.algorithm.r_comm = Some(615.0);
    s.tasks[1].center[1] -= 247.0;
    let r = fly(&s);
    let split: Vec<f64> = r
        .events
        .iter()
        .filter(|e| e.kind == mission_loop::EventKind::Disconnected)
        .map(|e| e.t)
        .collect();
    assert!(
        !split.is_empty(),
        "the graph never split: the test lost its case"
    );
    assert_flown_safely(&s.name, &s, &r);
    assert!(r.outcome.all_parked, "{:?}", r.outcome.parked);
}
