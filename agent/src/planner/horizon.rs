//! The moving horizon of Algorithm 4 with fixed goals and no allocation: every
//! `replan_every` seconds the swarm runs Algorithm 3 ([`super::reference::plan_swarm`]) from
//! where its plans took it, then flies the window. For the planner's own tests and
//! benchmarks (crossings, swaps); the mission loop runs the same planner with allocation.

use super::check::{self, Sampled};
use super::grid::Grid;
use super::plan::Plan;
use super::reference;
use super::swarm::{AgentInput, Settings};
use crate::geometry::{dist, norm, Circle, ObstacleMap, Vec2};

/// Time settings of a flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Times {
    pub t_f: f64,
    pub t_h: f64,
    pub replan_every: f64,
    pub dt_inner: f64,
    pub dt_outer: f64,
}

/// A flown mission.
#[derive(Debug, Clone, PartialEq)]
pub struct Flight {
    /// Every agent's flown states, one per dt_inner from t = 0 to t_f.
    pub p: Vec<Vec<Vec2>>,
    pub v: Vec<Vec<Vec2>>,
    /// Controls of the flown steps.
    pub u: Vec<Vec<Vec2>>,
    /// When each agent reached its goal (within 1e-3 m, at rest) for good, if it did.
    pub arrival: Vec<Option<f64>>,
    /// SCP iterations and solves per round (largest iteration, total solves).
    pub rounds: Vec<(u32, u32)>,
    /// The check of the flown trajectories (continuous time).
    pub check: check::Report,
}

/// What [`fly`] shows of every iteration: (round, its grid, iteration, every agent's plan).
pub type Observer<'a> = dyn FnMut(usize, &Grid, u32, &[Plan]) + 'a;

/// Flies agents from `starts` (at rest) to `goals` among `obstacles`. `observe(round, grid,
/// iteration, plans)` sees every agent's plan after every iteration of every round.
pub fn fly(
    starts: &[Vec2],
    goals: &[Vec2],
    obstacles: &[Circle],
    times: Times,
    s: Settings,
    observe: &mut Observer,
) -> Flight {
    let n = starts.len();
    let map = ObstacleMap::new(obstacles);
    let stop = super::grid::braking_steps(s.v_max, s.u_max, times.dt_inner);
    let grid_at =
        |t: f64| Grid::new(t, times.t_f, times.t_h, times.dt_inner, times.dt_outer).with_stop(stop);
    let mut t = 0.0;
    let mut grid = grid_at(t);
    let mut plans: Vec<Plan> = starts.iter().map(|&p| Plan::hover(&grid, p)).collect();
    let mut fl = Flight {
        p: starts.iter().map(|&p| vec![p]).collect(),
        v: vec![vec![[0.0, 0.0]]; n],
        u: vec![Vec::new(); n],
        arrival: vec![None; n],
        rounds: Vec::new(),
        check: check::Report {
            min_separation: f64::INFINITY,
            min_obstacle_clearance: f64::INFINITY,
            max_speed: 0.0,
            max_acceleration: 0.0,
        },
    };
    let mut round = 0;
    while t < times.t_f - 1e-9 {
        let inputs: Vec<AgentInput> = (0..n)
            .map(|i| AgentInput::new(&grid, &map, i as u32, plans[i].clone(), goals[i]))
            .collect();
        let out = reference::plan_swarm(&grid, &map, &inputs, s, &mut |k, p| {
            observe(round, &grid, k, p)
        });
        fl.rounds
            .push((out.rounds, out.agents.iter().map(|a| a.solves).sum()));
        plans = out.agents.into_iter().map(|a| a.plan).collect();
        let t_next = (t + times.replan_every).min(times.t_f);
        let steps = ((t_next - t) / times.dt_inner).round() as usize;
        for (i, plan) in plans.iter().enumerate() {
            for k in 0..steps {
                fl.u[i].push(plan.u[k]);
                fl.p[i].push(plan.p[k + 1]);
                fl.v[i].push(plan.v[k + 1]);
            }
        }
        if t_next >= times.t_f - 1e-9 {
            break;
        }
        let next = grid_at(t_next);
        plans = plans
            .iter()
            .map(|p| p.continued(&grid, &next).expect("grids on one lattice"))
            .collect();
        grid = next;
        t = t_next;
        round += 1;
    }
    for (i, goal) in goals.iter().enumerate() {
        let at_goal = |k: usize| dist(fl.p[i][k], *goal) <= 1e-3 && norm(fl.v[i][k]) <= 1e-3;
        let len = fl.p[i].len();
        if at_goal(len - 1) {
            let mut k = len - 1;
            while k > 0 && at_goal(k - 1) {
                k -= 1;
            }
            fl.arrival[i] = Some(k as f64 * times.dt_inner);
        }
    }
    let t: Vec<Sampled> = (0..n)
        .map(|i| Sampled {
            p: &fl.p[i],
            v: &fl.v[i],
            u: &fl.u[i],
        })
        .collect();
    let dt = vec![times.dt_inner; fl.u.first().map_or(0, Vec::len)];
    fl.check = check::check(&t, &dt, obstacles, dt.len());
    fl
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::planner::swarm;

    /// The paper's numbers, with a pace: 0 (arrive together just before t_f, the paper's)
    /// or [`ASAP`].
    pub fn settings(progress: f64) -> Settings {
        Settings {
            r_col: 15.0,
            r_comm: f64::INFINITY,
            v_max: 10.0,
            u_max: 3.0,
            eps: 2.5,
            rho: swarm::RHO,
            goal_weight: swarm::GOAL_WEIGHT,
            progress,
            delta: swarm::DELTA,
            max_iters: 60,
            right_hand: swarm::RIGHT_HAND,
            band: 5.0,
            quiet_window: TIMES.replan_every,
            stop_unpressed: false,
            gated: false,
        }
    }

    /// The pace "as soon as the limits allow".
    pub const ASAP: f64 = 0.01;

    pub const TIMES: Times = Times {
        t_f: 120.0,
        t_h: 30.0,
        replan_every: 20.0,
        dt_inner: 1.0,
        dt_outer: 10.0,
    };

    /// n agents on a circle of radius `r`, each sent to the opposite point.
    pub fn ring(n: usize, r: f64) -> (Vec<Vec2>, Vec<Vec2>) {
        (0..n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                let (c, s) = (a.cos(), a.sin());
                ([r * c, r * s], [-r * c, -r * s])
            })
            .unzip()
    }

    /// Flies the swap and asserts it safe in continuous time (and within the limits) with
    /// every agent on its goal at t_f; returns the latest arrival.
    fn swaps(name: &str, starts: &[Vec2], goals: &[Vec2], progress: f64) -> f64 {
        let s = settings(progress);
        let f = fly(starts, goals, &[], TIMES, s, &mut |_, _, _, _| {});
        assert!(
            f.check.holds(s.r_col, s.v_max, s.u_max, 1e-6),
            "{name}, pace {progress}: {:?}",
            f.check
        );
        let late: Vec<usize> = (0..starts.len())
            .filter(|&i| f.arrival[i].is_none())
            .collect();
        assert!(
            late.is_empty(),
            "{name}, pace {progress}: agents {late:?} did not arrive"
        );
        let last = f.arrival.iter().flatten().copied().fold(0.0, f64::max);
        eprintln!(
            "{name}, pace {progress}: all arrived by {last} s, closest approach {:.3} m",
            f.check.min_separation
        );
        last
    }

    /// Two agents exactly head-on pass each other (right-hand rule) at either pace.
    #[test]
    fn a_head_on_pair_swaps() {
        for pace in [0.0, ASAP] {
            swaps(
                "head-on",
                &[[-200.0, 0.0], [200.0, 0.0]],
                &[[200.0, 0.0], [-200.0, 0.0]],
                pace,
            );
        }
    }

    /// 4 and 8 agents whose straight paths cross at one point at one time.
    #[test]
    fn four_and_eight_cross_at_one_point() {
        for n in [4, 8] {
            let (a, b) = ring(n, 200.0);
            for pace in [0.0, ASAP] {
                swaps(&format!("{n} through one point"), &a, &b, pace);
            }
        }
    }

    /// The antipodal swap of 16 and 32 agents on a circle of 200 m (39 m apart for 32).
    #[test]
    fn antipodal_swaps_of_16_and_32() {
        let (a, b) = ring(16, 200.0);
        swaps("antipodal 16", &a, &b, 0.0);
        for n in [16, 32] {
            let (a, b) = ring(n, 200.0);
            swaps(&format!("antipodal {n}"), &a, &b, ASAP);
        }
    }

    use super::super::check::check_safe;

    /// The round grid from `t0` of these tests.
    fn grid_at(t0: f64) -> Grid {
        Grid::new(t0, TIMES.t_f, TIMES.t_h, TIMES.dt_inner, TIMES.dt_outer).with_stop(4)
    }

    /// One round of `n` agents of a ring (crossing at the centre) from `starts`, planned
    /// by the sequential reference on the grid from `t0`.
    fn round(
        t0: f64,
        starts: Vec<Plan>,
        goals: &[Vec2],
        s: &Settings,
    ) -> (Grid, Vec<Plan>, reference::Outcome) {
        let grid = grid_at(t0);
        let map = ObstacleMap::new(&[]);
        let inputs: Vec<AgentInput> = starts
            .into_iter()
            .zip(goals)
            .enumerate()
            .map(|(i, (st, &g))| AgentInput::new(&grid, &map, i as u32, st, g))
            .collect();
        let out = reference::plan_swarm(&grid, &map, &inputs, *s, &mut |_, _| {});
        let plans = out.agents.iter().map(|a| a.plan.clone()).collect();
        (grid, plans, out)
    }

    /// The first round, every agent hovering at its start until then.
    fn first_round(
        starts: &[Vec2],
        goals: &[Vec2],
        s: &Settings,
    ) -> (Grid, Vec<Plan>, reference::Outcome) {
        let g0 = grid_at(0.0);
        round(
            0.0,
            starts.iter().map(|&p| Plan::hover(&g0, p)).collect(),
            goals,
            s,
        )
    }

    fn assert_safe(what: &str, grid: &Grid, plans: &[Plan], s: &Settings) {
        let refs: Vec<&Plan> = plans.iter().collect();
        let rep = check_safe(grid, &refs, &[]);
        assert!(
            rep.holds(s.r_col, s.v_max, s.u_max, 1e-6) && rep.min_separation >= s.r_col,
            "{what}: {rep:?}"
        );
        for p in plans {
            assert!(
                p.ends_at_rest(grid, 0.0),
                "{what}: a plan does not end at rest"
            );
        }
    }

    /// Hand-over to the next round: a plan continued onto the next grid is the same motion
    /// (its safe part, then hovering), and the continued plans of a round are as safe as
    /// the round's plans were.
    #[test]
    fn continuing_plans_onto_the_next_round_keeps_them_exact_and_safe() {
        let s = settings(ASAP);
        let (a, b) = ring(6, 120.0);
        let (g0, plans, _) = first_round(&a, &b, &s);
        assert_safe("round 0", &g0, &plans, &s);
        let g1 = grid_at(20.0);
        let next: Vec<Plan> = plans
            .iter()
            .map(|p| p.continued(&g0, &g1).expect("aligned"))
            .collect();
        assert_safe("continued", &g1, &next, &s);
        for (p, c) in plans.iter().zip(&next) {
            for k in 0..=g1.inner {
                let old = 20 + k;
                let want = if old <= g0.inner {
                    p.safe_p(old)
                } else {
                    p.safe_p(g0.inner)
                };
                assert_eq!(c.safe_p(k), want, "state {k}");
            }
            // Replaying its controls from its first state gives its states, exactly.
            let (mut q, mut w) = (c.p[0], c.v[0]);
            for k in 0..g1.steps() {
                (q, w) = super::super::grid::step(q, w, c.u[k], g1.dt[k]);
                assert!(dist(q, c.p[k + 1]) < 1e-9 && dist(w, c.v[k + 1]) < 1e-9);
            }
        }
        let (g1, again, _) = round(20.0, next, &b, &s);
        assert_safe("round 1", &g1, &again, &s);
    }

    /// A failure in the middle of a window: the survivors fly on to the window's start and
    /// the round restarts without the failed agents, from the same plans.
    #[test]
    fn a_round_restarted_after_failures_keeps_the_survivors_safe() {
        let s = settings(ASAP);
        let (a, b) = ring(8, 120.0);
        let (g0, plans, _) = first_round(&a, &b, &s);
        let g1 = grid_at(20.0);
        let survivors = [0usize, 2, 3, 5, 6];
        let starts: Vec<Plan> = survivors
            .iter()
            .map(|&i| plans[i].continued(&g0, &g1).expect("aligned"))
            .collect();
        let goals: Vec<Vec2> = survivors.iter().map(|&i| b[i]).collect();
        assert_safe("survivors' plans", &g1, &starts, &s);
        let (g1, again, _) = round(20.0, starts, &goals, &s);
        assert_safe("the restarted round", &g1, &again, &s);
    }

    /// A round whose deadline came before any agent planned (real-time clock): every agent
    /// keeps flying its previous plan through the next window and beyond, which brakes and
    /// hovers within its safe part; the round after plans from there, safely. (Cuts at
    /// other moments: `agents_cut_at_random_moments_hold_plans_that_are_safe_together`.)
    #[test]
    fn a_round_cut_before_anyone_planned_keeps_every_previous_plan_safe() {
        let s = settings(ASAP);
        let (a, b) = ring(8, 150.0);
        let (g0, plans, _) = first_round(&a, &b, &s);
        // Round 1 was cut before it planned: at t = 40 everyone is where its plan of round 0
        // (continued, braking, hovering) put it.
        let g1 = grid_at(20.0);
        let kept: Vec<Plan> = plans
            .iter()
            .map(|p| p.continued(&g0, &g1).expect("aligned"))
            .collect();
        assert_safe("kept through the cut window", &g1, &kept, &s);
        let g2 = grid_at(40.0);
        let at_40: Vec<Plan> = kept
            .iter()
            .map(|p| p.continued(&g1, &g2).expect("aligned"))
            .collect();
        for p in &at_40 {
            assert!(
                p.v.iter().all(|&v| v == [0.0, 0.0]),
                "not hovering by t = 40 s"
            );
        }
        assert_safe("hovering after the safe parts", &g2, &at_40, &s);
        let (g2, again, _) = round(40.0, at_40, &b, &s);
        assert_safe("the round after", &g2, &again, &s);
    }

    /// Agents stopped by the iteration bound before their plans settle hold safe plans.
    #[test]
    fn agents_stopped_by_the_iteration_bound_hold_safe_plans() {
        for bound in [1, 2, 3] {
            let mut s = settings(ASAP);
            s.max_iters = bound;
            let (a, b) = ring(8, 100.0);
            let (g0, plans, out) = first_round(&a, &b, &s);
            assert_eq!(out.rounds, bound);
            assert!(!out.converged, "bound {bound}: converged anyway");
            assert_safe(&format!("bound {bound}"), &g0, &plans, &s);
        }
    }

    use crate::node::{Micros, Node};
    use crate::planner::agent::PlannerAgent;
    use crate::planner::swarm::AgentOutcome;
    use protocol::Body;
    use std::sync::Arc;

    /// A planner agent cut at a given simulated time ([`PlannerAgent::cut`]), as its
    /// round's deadline does.
    struct Cutting {
        inner: PlannerAgent,
        at: u64,
    }

    impl Cutting {
        fn due(&mut self, now: Micros) {
            if now.as_us() >= self.at {
                self.inner.cut();
            }
        }
    }

    impl Node for Cutting {
        fn id(&self) -> protocol::AgentId {
            self.inner.id()
        }
        fn handle_message(&mut self, now: Micros, from: protocol::AgentId, msg: &Body) {
            self.due(now);
            self.inner.handle_message(now, from, msg)
        }
        fn handle_bytes(&mut self, now: Micros, bytes: &[u8]) {
            self.due(now);
            self.inner.handle_bytes(now, bytes)
        }
        fn handle_timeout(&mut self, now: Micros) {
            self.due(now);
            self.inner.handle_timeout(now)
        }
        fn poll_transmit(&mut self, now: Micros) -> Option<Body> {
            self.inner.poll_transmit(now)
        }
        fn poll_timeout(&self) -> Option<Micros> {
            let cut = (self.inner.outcome().is_none()).then_some(Micros::ZERO + self.at);
            self.inner.poll_timeout().into_iter().chain(cut).min()
        }
        fn is_done(&self) -> bool {
            self.inner.outcome().is_some()
        }
    }

    /// The planner agents of eight agents of a ring of radius 120 m, crossing at its centre
    /// from rest, in one round from t = 0 (gated or not), and the round's grid.
    fn crossing_ring(s: &Settings, gated: bool) -> (Arc<Grid>, Vec<PlannerAgent>) {
        use crate::planner::agent::{Member, PlanningRound};
        let (a, b) = ring(8, 120.0);
        let grid = Arc::new(grid_at(0.0));
        let map = Arc::new(ObstacleMap::new(&[]));
        let starts: Vec<Plan> = a.iter().map(|&p| Plan::hover(&grid, p)).collect();
        let members: Vec<Member> = starts
            .iter()
            .enumerate()
            .map(|(i, p)| Member {
                id: i as u32,
                p0: p.p[0],
            })
            .collect();
        let agents = starts
            .iter()
            .zip(&b)
            .enumerate()
            .map(|(i, (st, &g))| {
                PlannerAgent::new(
                    PlanningRound {
                        tag: protocol::RoundTag { round: 0, epoch: 0 },
                        mission: 7,
                        grid: grid.clone(),
                        map: map.clone(),
                        settings: Settings { gated, ..*s },
                        retransmit_us: None,
                    },
                    AgentInput::new(&grid, &map, i as u32, st.clone(), g),
                    &members,
                    &[],
                )
            })
            .collect();
        (grid, agents)
    }

    /// The network of the tests of cuts: every delivery delayed by 0.2–5 ms at random.
    fn jittery(seed: u64) -> crate::sim::Network {
        crate::sim::Network {
            delay_us: (200, 5000),
            ..crate::sim::Network::ideal(7, seed)
        }
    }

    /// Eight agents of a ring crossing at its centre, planned by distributed agents over
    /// a network with random delays, each stopped at a random moment by its own deadline:
    /// whatever iterates they stop at (none, some, all the way) are safe together in
    /// continuous time and keep the invariant. (Flying the plan in force instead of the
    /// latest iterate when cut breaks this.)
    #[test]
    fn agents_cut_at_random_moments_hold_plans_that_are_safe_together() {
        use crate::planner::corridor::{pair_margin, Margins};
        use crate::sim::{self, Topology};
        use rand::{Rng, SeedableRng};
        let s = settings(ASAP);
        // The grid of `crossing_ring`'s round.
        let grid = grid_at(0.0);
        let agents = |cuts: &[u64]| -> Vec<Cutting> {
            let (_, planners) = crossing_ring(&s, false);
            planners
                .into_iter()
                .zip(cuts)
                .map(|(inner, &at)| Cutting { inner, at })
                .collect()
        };
        let net = jittery;
        let mut whole = agents(&[u64::MAX; 8]);
        let end = sim::run(
            &mut whole,
            &Topology::Complete,
            &net(0),
            10_000_000_000,
            10_000_000,
        )
        .end_us;
        let full: Vec<u32> = whole
            .iter()
            .map(|c| c.inner.outcome().unwrap().iters)
            .collect();
        assert!(full.iter().all(|&k| k >= 3), "too easy a round: {full:?}");
        let m = Margins {
            delta: 0.0,
            ..s.margins()
        };
        let mut spread = 0;
        for seed in 1..=24u64 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let cuts: Vec<u64> = (0..8).map(|_| rng.random_range(0..end + end / 4)).collect();
            let mut run = agents(&cuts);
            sim::run(
                &mut run,
                &Topology::Complete,
                &net(seed),
                10_000_000_000,
                10_000_000,
            );
            let outs: Vec<&AgentOutcome> = run
                .iter()
                .map(|c| c.inner.outcome().expect("stopped"))
                .collect();
            let iters: Vec<u32> = outs.iter().map(|o| o.iters).collect();
            if iters.iter().max() > iters.iter().min() {
                spread += 1;
            }
            let refs: Vec<&Plan> = outs.iter().map(|o| &o.plan).collect();
            let rep = check_safe(&grid, &refs, &[]);
            assert!(
                rep.holds(s.r_col, s.v_max, s.u_max, 1e-6),
                "seed {seed}, iterations {iters:?}: {rep:?}"
            );
            for (i, x) in refs.iter().enumerate() {
                for y in &refs[i + 1..] {
                    assert!(
                        pair_margin(&grid, x, y, &m) >= -1e-9,
                        "seed {seed}, iterations {iters:?}"
                    );
                }
            }
        }
        assert!(spread >= 12, "the cuts hardly differed: {spread} of 24");
    }

    /// A planner agent whose link goes at a given simulated time: from then on nothing it
    /// sends arrives (what it sent before still does), and with `deaf` nothing reaches it
    /// either. It goes on computing with whatever it hears.
    struct Severed {
        inner: PlannerAgent,
        at: u64,
        deaf: bool,
        /// When it had its outcome (µs), once it has.
        done_at: Option<u64>,
    }

    impl Severed {
        fn note_done(&mut self, now: Micros) {
            if self.done_at.is_none() && self.inner.outcome().is_some() {
                self.done_at = Some(now.as_us());
            }
        }
    }

    impl Node for Severed {
        fn id(&self) -> protocol::AgentId {
            self.inner.id()
        }
        fn handle_message(&mut self, now: Micros, from: protocol::AgentId, msg: &Body) {
            if !(self.deaf && now.as_us() >= self.at) {
                self.inner.handle_message(now, from, msg)
            }
            self.note_done(now);
        }
        fn handle_bytes(&mut self, now: Micros, bytes: &[u8]) {
            if !(self.deaf && now.as_us() >= self.at) {
                self.inner.handle_bytes(now, bytes)
            }
            self.note_done(now);
        }
        fn handle_timeout(&mut self, now: Micros) {
            self.inner.handle_timeout(now);
            self.note_done(now);
        }
        fn poll_transmit(&mut self, now: Micros) -> Option<Body> {
            loop {
                let b = self.inner.poll_transmit(now)?;
                if now.as_us() < self.at {
                    return Some(b);
                }
            }
        }
        fn poll_timeout(&self) -> Option<Micros> {
            self.inner.poll_timeout()
        }
        fn is_done(&self) -> bool {
            self.inner.outcome().is_some()
        }
    }

    /// Eight agents of a ring crossing at its centre in a gated round, over a network with
    /// random delays; one of them loses its link at a random moment (only what it sends, or
    /// both ways) and goes on with what it hears, the others stall waiting for it, then every
    /// deadline comes. In a third of the draws a second agent loses its link before it: a
    /// neighbour may then hold the later one's plan without ever announcing it, and that
    /// plan is then exactly what the later one flies (it cannot plan on without the
    /// announcement); a link that goes after its agent's last plan went out loses nothing,
    /// and such exact cases are counted apart. For every neighbour, what it may be flying
    /// ([`PlannerAgent::ghost`]) bounds what the lost agent flies: the very plan, or
    /// half-planes that the neighbour's own plan keeps and that keep any plan keeping them
    /// r_col + the step's pair bow from the lost agent's plan on every step. Without the
    /// gating the lost agent runs two iterations ahead of what some neighbour holds, and
    /// that neighbour's planes no longer bound it. Gated, the plans still do not depend on
    /// the delivery order.
    #[test]
    fn what_a_member_lost_in_a_gated_round_flies_is_bounded_by_what_its_neighbours_hold() {
        use crate::planner::agent::Ghost;
        use crate::sim::{self, Topology};
        use rand::{Rng, SeedableRng};
        let s = settings(ASAP);
        // The grid of `crossing_ring`'s round.
        let grid = grid_at(0.0);
        // `cuts`: (agent, when its link goes).
        let agents = |gated: bool, cuts: &[(usize, u64)], deaf: bool| -> Vec<Severed> {
            let (_, planners) = crossing_ring(&s, gated);
            planners
                .into_iter()
                .enumerate()
                .map(|(i, inner)| Severed {
                    inner,
                    at: cuts.iter().find(|c| c.0 == i).map_or(u64::MAX, |c| c.1),
                    deaf,
                    done_at: None,
                })
                .collect()
        };
        let run = |nodes: &mut Vec<Severed>, seed| {
            sim::run(
                nodes,
                &Topology::Complete,
                &jittery(seed),
                10_000_000_000,
                10_000_000,
            )
        };
        // Gated, the plans do not depend on the delivery order either.
        let mut whole = agents(true, &[], false);
        let end = run(&mut whole, 0).end_us;
        let mut other = agents(true, &[], false);
        run(&mut other, 99);
        for (x, y) in whole.iter().zip(&other) {
            let (x, y) = (x.inner.outcome().unwrap(), y.inner.outcome().unwrap());
            assert_eq!((x.iters, &x.plan), (y.iters, &y.plan));
        }
        let m = s.margins();
        let (mut exact, mut bounded, mut ahead) = (0, 0, 0);
        // Exact cases in which the cut mattered: the lost agent had no outcome when the
        // first link went (a link cut after it loses nothing; in this ring one lost agent
        // alone never leaves a neighbour in such a case: it always announces in the end).
        let mut exact_cut = 0;
        // Seeds 1–24: one agent loses its link; 25–36: a second one loses it first, so
        // that a neighbour may hold the later one's plan without ever having announced it.
        for seed in 1..=36u64 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let lost = rng.random_range(0..8usize);
            let at = rng.random_range(0..end);
            let deaf = seed % 3 == 0;
            let mut cuts = vec![(lost, at)];
            if seed > 24 {
                let first = (lost + rng.random_range(1..8usize)) % 8;
                cuts.push((first, rng.random_range(0..at)));
            }
            let first_cut = cuts.iter().map(|c| c.1).min().unwrap_or(at);
            let mut nodes = agents(true, &cuts, deaf);
            run(&mut nodes, seed);
            for n in &mut nodes {
                n.inner.cut();
            }
            for &(lost, at) in &cuts {
                let flown = &nodes[lost].inner.outcome().unwrap().plan;
                let (fp, _) = flown.safe_states(&grid);
                let their = nodes[lost].inner.outcome().unwrap().iters;
                let mattered = nodes[lost].done_at.is_none_or(|d| d >= first_cut);
                let others = nodes
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| cuts.iter().all(|c| c.0 != *j));
                for (j, n) in others {
                    let id = lost as u32;
                    let own = &n.inner.outcome().unwrap().plan;
                    let what = format!("seed {seed}: agent {j} about {lost} (lost at {at} µs)");
                    match n.inner.ghost(id) {
                        None => assert_eq!(their, 0, "{what}: no bound, but it planned"),
                        Some(Ghost::Plan { p, .. }) => {
                            exact += 1;
                            exact_cut += usize::from(mattered);
                            assert_eq!(p, fp, "{what}: not the plan it flies");
                        }
                        Some(Ghost::Planes { pair, fixed }) => {
                            bounded += 1;
                            if Some(their) > n.inner.held(id) {
                                ahead += 1;
                            }
                            // Its own plan keeps every plane; the lost agent's plan is beyond
                            // every plane of one of the two sets (the one it was computed in).
                            for h in pair.iter().chain(&fixed) {
                                assert!(h.holds(&grid, own), "{what}: its own plan breaks {h:?}");
                            }
                            let beyond = |hs: &[crate::planner::convex::HalfPlane]| {
                                !hs.is_empty()
                                    && hs.iter().all(|h| {
                                        let k = h.point.state;
                                        let gap = h.offset
                                            - h.tolerance
                                            - crate::geometry::dot(h.normal, flown.safe_p(k));
                                        gap >= m.r_col + m.pair_bow(grid.dt[k - 1]) - 1e-9
                                    })
                            };
                            assert!(
                                beyond(&pair) || beyond(&fixed),
                                "{what}: the plan it flies is beyond neither set"
                            );
                        }
                    }
                }
            }
        }
        assert!(
            exact >= 20 && exact_cut >= 10 && bounded >= 20 && ahead >= 3,
            "too few cases: {exact} exact ({exact_cut} of them with a cut that mattered), \
             {bounded} bounded, {ahead} ahead of their bound"
        );
    }
}
