//! A whole allocation round (coalition formation + position allocation) on scenarios.

use std::path::PathBuf;

use agent::allocate::{run_round, run_start, Options};
use agent::geometry::ObstacleMap;
use agent::mission::costs::AgentState;
use agent::mission::Scenario;
use agent::position::{allocate_task, total, Member, Method};
use protocol::RoundTag;

fn load(name: &str) -> Scenario {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name);
    Scenario::load(&p).unwrap()
}

#[test]
fn jamming50_round_meets_every_requirement_on_distinct_positions() {
    let s = load("jamming-50.toml");
    let opts = Options::for_scenario(&s);
    let r = run_start(&s, &opts).unwrap();
    assert!(r.min_rsi >= 1.0, "min RSI {}", r.min_rsi);
    assert!(r.min_rsi <= r.lhr);
    // The dummy problem of Proposition 6 only lowers costs: its LHR value is larger.
    assert!(r.dummy_lhr >= r.lhr);
    let mut used = std::collections::HashSet::new();
    for p in r.placements.iter() {
        let p = p.as_ref().expect("every agent is placed");
        assert!(used.insert((p.task, p.index)), "position used twice");
    }
    // Same seed, same answer.
    let again = run_start(&s, &opts).unwrap();
    assert_eq!(again.decision.partition, r.decision.partition);
    assert_eq!(again.placements, r.placements);
}

#[test]
fn slots_or_not_the_round_agrees_and_is_sound() {
    for f in ["small-4.toml", "small-8.toml", "small-12.toml"] {
        let s = load(f);
        for slot in [0, 1000] {
            let mut opts = Options::for_scenario(&s);
            opts.round.coalition.slot_us = slot;
            let r = run_start(&s, &opts).unwrap_or_else(|e| panic!("{f}: {e}"));
            assert!(r.min_rsi >= 1.0, "{f}");
        }
    }
}

/// Near the task (a replan), Assumption 6 fails: Auto switches to the exact assignment,
/// which is at least as good as the sort on the true weights w_im.
#[test]
fn exact_assignment_when_agents_are_near_their_task() {
    let s = load("jamming-50.toml");
    let map = ObstacleMap::new(&s.circles());
    let j = 0;
    let c = s.tasks[j].center;
    let positions = s.positions(j);
    let members: Vec<Member> = (0..8)
        .map(|k| {
            let a = k as f64 * 0.7;
            Member {
                key: k,
                position: [c[0] + 130.0 * a.cos(), c[1] + 130.0 * a.sin()],
                w_bar: 1e-8 * (1.0 + 0.1 * k as f64),
                w0: 1.1e-8 * (1.0 + 0.1 * k as f64),
                reach: f64::INFINITY,
            }
        })
        .collect();
    let auto = allocate_task(Method::Auto, &s.model, &map, c, &positions, &members).unwrap();
    assert_eq!(auto.method, Method::Exact);
    let sort = allocate_task(Method::Sort, &s.model, &map, c, &positions, &members).unwrap();
    // True weights of both assignments.
    let w: Vec<Vec<f64>> = members
        .iter()
        .map(|m| {
            positions
                .iter()
                .map(|p| {
                    let d = map.path_length(m.position, *p).unwrap();
                    s.model.efficiency(agent::geometry::dist(*p, c)) * (m.w0 - s.model.cost(d))
                })
                .collect()
        })
        .collect();
    assert!(total(&w, &auto.positions) >= total(&w, &sort.positions) - 1e-18);
}

#[test]
fn a_later_round_warm_starts_from_the_previous_partition() {
    let s = load("small-12.toml");
    let opts = Options::for_scenario(&s);
    let first = run_start(&s, &opts).unwrap();
    let members: Vec<usize> = (0..s.agents.len()).collect();
    let states: Vec<AgentState> = s
        .agents
        .iter()
        .map(|a| AgentState {
            position: [a.position[0] + 100.0, a.position[1]],
            k_a: a.k_a - 0.0005,
        })
        .collect();
    let second = run_round(
        &s,
        &members,
        &states,
        RoundTag { round: 1, epoch: 0 },
        Some(first.decision.partition.clone()),
        &opts,
    )
    .unwrap();
    assert!(second.min_rsi >= 1.0);
}

/// Every agent of the paper's mission, alone among the obstacles (Algorithm 3 with no
/// neighbour), plans from rest to its allocated position at rest by t_f, clear of the
/// obstacles in continuous time, within 2 % of its shortest obstacle-avoiding path.
#[test]
fn every_jamming50_agent_can_fly_alone_to_its_position() {
    use agent::planner::check::{check, Sampled};
    use agent::planner::grid::Grid;
    use agent::planner::plan::Plan;
    use agent::planner::reference;
    use agent::planner::swarm::{self, AgentInput};
    let s = load("jamming-50.toml");
    let r = run_start(&s, &Options::for_scenario(&s)).unwrap();
    let map = ObstacleMap::new(&s.circles());
    let grid = Grid::for_scenario(&s, 0.0);
    let settings = swarm::Settings::for_scenario(&s);
    for (k, id) in r.members.iter().enumerate() {
        let a = s.agents.iter().find(|a| a.id == *id).unwrap();
        let goal = r.placements[k].as_ref().unwrap().position;
        let input = AgentInput::new(&grid, &map, *id, Plan::hover(&grid, a.position), goal);
        let out = reference::plan_swarm(&grid, &map, &[input], settings, &mut |_, _| {});
        let o = &out.agents[0];
        assert!(o.converged, "agent {id}: {} iterations", o.iters);
        let p = &o.plan;
        let rep = check(
            &[Sampled {
                p: &p.p,
                v: &p.v,
                u: &p.u,
            }],
            &grid.dt,
            &s.circles(),
            0,
        );
        assert!(
            rep.min_obstacle_clearance >= -1e-6,
            "agent {id} cuts an obstacle: {rep:?}"
        );
        assert!(rep.holds(f64::NEG_INFINITY, s.dynamics.v_max, s.dynamics.u_max, 1e-6));
        assert!(agent::geometry::dist(*p.p.last().unwrap(), goal) < 1e-3);
        let best = map.path_length(a.position, goal).unwrap();
        assert!(
            p.length <= best * 1.02,
            "agent {id}: {} vs {best}",
            p.length
        );
    }
}

/// Untangling coalitions (`round::rules::untangle_coalitions`) keeps every task's RSI within
/// the slack of the partition's minimum and shortens the members' distances to their tasks.
#[test]
fn untangling_coalitions_keeps_the_objective_and_shortens_the_flows() {
    use agent::geometry::dist;
    use agent::partition::slot_task;
    use agent::round::rules::{untangle_coalitions, UNTANGLE_SLACK};
    let s = load("jamming-50.toml");
    let r = run_start(&s, &Options::for_scenario(&s)).unwrap();
    let pos: Vec<[f64; 2]> = r
        .members
        .iter()
        .map(|id| s.agents.iter().find(|a| a.id == *id).unwrap().position)
        .collect();
    let centers = agent::mission::costs::centers(&s);
    let before = &r.decision.partition;
    let after = untangle_coalitions(&r.instance, &pos, &centers, before);
    let flow = |p: &Vec<u16>| -> f64 {
        p.iter()
            .enumerate()
            .filter_map(|(k, &x)| slot_task(x).map(|j| dist(pos[k], centers[j])))
            .sum()
    };
    assert_ne!(&after, before, "nothing was swapped");
    assert!(flow(&after) < flow(before) - 1.0);
    let floor = r.instance.min_rsi(before) * (1.0 - UNTANGLE_SLACK);
    assert!(r.instance.min_rsi(&after) >= floor - 1e-12);
    // Swaps only: every task keeps its number of members, nobody joins or leaves the void.
    for j in 0..s.tasks.len() {
        let count = |p: &Vec<u16>| p.iter().filter(|&&x| slot_task(x) == Some(j)).count();
        assert_eq!(count(&after), count(before));
    }
}

/// Balancing on positions (`round::rules::balance_on_positions`) raises the smallest task
/// RSI valued on the positions the members would take, keeps every task above the old
/// smallest, ends where no single move or swap into the weakest task raises it (a second
/// call changes nothing), and leaves every coalition within its task's positions.
#[test]
fn balancing_on_positions_raises_the_weakest_task() {
    use agent::round::rules::{balance_on_positions, untangle_coalitions, Facts, PositionValues};
    let s = load("jamming-50.toml");
    let r = run_start(&s, &Options::for_scenario(&s)).unwrap();
    let states = agent::mission::costs::start_states(&s);
    let by_id: Vec<AgentState> = r
        .members
        .iter()
        .map(|id| states[s.agents.iter().position(|a| a.id == *id).unwrap()])
        .collect();
    let map = ObstacleMap::new(&s.circles());
    let f = Facts {
        scenario: &s,
        map: &map,
        method: Method::Auto,
        instance: &r.instance,
        ids: &r.members,
        states: &by_id,
        t: 0.0,
    };
    let pos: Vec<[f64; 2]> = by_id.iter().map(|x| x.position).collect();
    let centers = agent::mission::costs::centers(&s);
    let before = untangle_coalitions(&r.instance, &pos, &centers, &r.decision.partition);
    let values = PositionValues::new(&f).unwrap();
    let after = balance_on_positions(&values, &before);
    let low = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let (v0, v1) = (values.rsi(&before), values.rsi(&after));
    assert!(
        low(&v1) > low(&v0) * 1.001,
        "the weakest task {:.4} -> {:.4}",
        low(&v0),
        low(&v1)
    );
    assert!(v1.iter().all(|&v| v > low(&v0)));
    assert_eq!(balance_on_positions(&values, &after), after);
    // Each value is the best assignment of the coalition: at least what position allocation
    // (Sec. 5, exact) reaches, which then re-matches rings by squared distance at a cost of a
    // few metres of flight.
    let reach = agent::position::reach(s.dynamics.v_max, s.dynamics.u_max, s.horizon.t_f);
    for (j, &v) in v1.iter().enumerate() {
        let members: Vec<Member> = (0..after.len())
            .filter(|&q| agent::partition::slot_task(after[q]) == Some(j))
            .map(|q| Member {
                key: q,
                position: by_id[q].position,
                w_bar: r.instance.w(q, j),
                w0: s.model.initial_resource(by_id[q].k_a),
                reach,
            })
            .collect();
        let a = allocate_task(
            Method::Exact,
            &s.model,
            &map,
            s.tasks[j].center,
            &s.positions(j),
            &members,
        )
        .unwrap();
        let sum: f64 = a.weights.iter().sum();
        let x = sum / r.instance.r[j];
        assert!(
            x <= v * (1.0 + 1e-12) && x >= v * (1.0 - 1e-3),
            "task {j}: {x} vs {v}"
        );
    }
}
