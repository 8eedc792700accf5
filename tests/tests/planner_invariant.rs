//! The planner's invariant, checked after every update: over random scenarios of the
//! generator, every plan any agent holds at any moment — at each round's start and after
//! each iteration, and its previous iteration beside every neighbour's new one (the state a
//! distributed run passes through) — is flyable as is (limits, rest at its end, starting
//! from the agent's state), clear of every obstacle and at least r_col from every other
//! agent's, in continuous time (the exact closest approach of the flown parabolas); and
//! the invariant the planner's proof carries holds itself: every safe step's chord keeps
//! r_col plus the step's bow from every other agent's, and the obstacles' radii plus the
//! bow from their centres.

use agent::allocate::{run_start, Options};
use agent::mission::generate::{family, FamilyParams};
use agent::planner::check::check_safe;
use agent::planner::corridor::{obstacle_margin, pair_margin};
use agent::planner::grid::Grid;
use agent::planner::horizon::{fly, Times};
use agent::planner::plan::Plan;
use agent::planner::swarm;
use rayon::prelude::*;

/// Seeds of the suite: several tens of small scenarios (6–12 agents, 2–3 tasks, 1–2
/// obstacles), each flown to t_f.
const SEEDS: u64 = 30;
/// Further seeds flown with `algorithm.stop_unpressed` (stopping without waiting for close
/// neighbours).
const UNPRESSED_SEEDS: u64 = 10;

#[test]
fn every_update_keeps_every_plan_flyable_and_every_pair_safe() {
    // The seeds on every core: each one's checks are its own.
    let updates: u64 = (0..SEEDS + UNPRESSED_SEEDS)
        .into_par_iter()
        .map(one_seed)
        .sum();
    assert!(updates > 10_000, "only {updates} plans checked");
}

/// Flies one scenario of the suite, checking after every update; the plans checked.
fn one_seed(seed: u64) -> u64 {
    let mut updates = 0u64;
    let s = family(FamilyParams {
        agents: 6 + (seed % 7) as usize,
        tasks: 2 + (seed % 2) as usize,
        obstacles: 1 + (seed % 2) as usize,
        seed,
        r_comm: Some(615.0),
        failure: false,
    });
    let r = run_start(&s, &Options::for_scenario(&s)).expect("allocation");
    let starts: Vec<_> = r
        .members
        .iter()
        .map(|id| s.agents.iter().find(|a| a.id == *id).unwrap().position)
        .collect();
    let goals: Vec<_> = r
        .placements
        .iter()
        .zip(&starts)
        .map(|(p, &st)| p.as_ref().map_or(st, |p| p.position))
        .collect();
    let h = s.horizon;
    let times = Times {
        t_f: h.t_f,
        t_h: h.t_h,
        replan_every: h.replan_every,
        dt_inner: h.dt_inner,
        dt_outer: h.dt_outer,
    };
    let mut set = swarm::Settings::for_scenario(&s);
    set.stop_unpressed = seed >= SEEDS;
    let d = s.dynamics;
    let obstacles = s.circles();
    let m = s.margins();
    // Rounding of the solver's arithmetic only.
    const ROUNDING: f64 = 1e-9;
    let mut prev: Option<(usize, Vec<Plan>)> = None;
    let mut starts_of_round: Vec<[f64; 2]> = Vec::new();
    let flight = fly(
        &starts,
        &goals,
        &obstacles,
        times,
        set,
        &mut |round, grid: &Grid, k, plans| {
            updates += plans.len() as u64;
            let refs: Vec<&Plan> = plans.iter().collect();
            let rep = check_safe(grid, &refs, &obstacles);
            assert!(
                rep.holds(d.r_col, d.v_max, d.u_max, 1e-6) && rep.min_separation >= d.r_col,
                "seed {seed}, round {round}, iteration {k}: {rep:?}"
            );
            for (i, a) in plans.iter().enumerate() {
                let x = obstacle_margin(grid, a, &obstacles, &m);
                assert!(x >= -ROUNDING, "seed {seed}, round {round}, iteration {k}: agent {i} {x} m inside an obstacle's margin");
                for (j, b) in plans.iter().enumerate().skip(i + 1) {
                    let x = pair_margin(grid, a, b, &m);
                    assert!(x >= -ROUNDING, "seed {seed}, round {round}, iteration {k}: agents {i} and {j} {x} m inside the invariant");
                }
            }
            if k == 0 {
                starts_of_round = plans.iter().map(|p| p.p[0]).collect();
            }
            for (i, p) in plans.iter().enumerate() {
                assert!(
                    p.ends_at_rest(grid, 0.0),
                    "seed {seed}, round {round}, iteration {k}, agent {i}: not at rest"
                );
                assert_eq!(
                    p.p[0], starts_of_round[i],
                    "seed {seed}: a plan left its agent's state"
                );
                assert_eq!(p.t, grid.times());
            }
            // A neighbour's new plan beside this agent's previous one (and the reverse):
            // what a distributed run holds between two messages.
            if let Some((r0, before)) = &prev {
                if *r0 == round {
                    for (i, a) in plans.iter().enumerate() {
                        for (j, b) in before.iter().enumerate() {
                            if i != j {
                                let x = pair_margin(grid, a, b, &m);
                                assert!(x >= -ROUNDING, "seed {seed}, round {round}, iteration {k}: agent {i}'s new plan and {j}'s previous {x} m inside the invariant");
                                let rep = check_safe(grid, &[a, b], &[]);
                                assert!(
                                rep.min_separation >= d.r_col,
                                "seed {seed}, round {round}, iteration {k}: agent {i}'s new plan and {j}'s previous come {} m close",
                                rep.min_separation
                            );
                            }
                        }
                    }
                }
            }
            prev = Some((round, plans.to_vec()));
        },
    );
    assert!(
        flight.check.holds(d.r_col, d.v_max, d.u_max, 1e-6),
        "seed {seed}: the flown mission {:?}",
        flight.check
    );
    updates
}
