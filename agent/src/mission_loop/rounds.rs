//! A round's record from the agents' reports: the checks that they fit each other and the
//! mission, the events they raise, and the hard check of the round's plans (Eq. 54–57).

use protocol::AgentId;

use super::results::{AgentTimes, Event, EventKind, PlanningRecord, RoundRecord, RoundTimes};
use super::{Decisions, MissionError, RoundCall};
use crate::geometry::{ObstacleMap, Vec2};
use crate::mission::costs::AgentState;
use crate::mission::Scenario;
use crate::planner::check;
use crate::planner::grid::Grid;
use crate::planner::plan::Plan;
use crate::round::{AllocError, Assigned};

/// Builds a round's record from the agents' reports: they must agree on the partition;
/// an agent without a plan ends the mission (its goal cannot be reached by t_f). Returns
/// the record, the timings and every agent's plan (in the record's assignment order).
pub(super) fn assemble(
    s: &Scenario,
    map: &ObstacleMap,
    call: &RoundCall,
    d: &Decisions,
    tolerance: f64,
    events: &mut Vec<Event>,
) -> Result<(RoundRecord, RoundTimes, Vec<Plan>), MissionError> {
    let (index, t) = (call.index, call.t);
    let ids: Vec<AgentId> = call.live.iter().map(|a| a.id).collect();
    let driver = |m: String| MissionError::Driver(format!("round {index} (t = {t} s): {m}"));
    if d.reports.len() != ids.len() || d.reports.iter().zip(&ids).any(|(r, &id)| r.agent != id) {
        return Err(driver(format!(
            "expected reports of agents {ids:?}, got {:?}",
            d.reports.iter().map(|r| r.agent).collect::<Vec<_>>()
        )));
    }
    let pts: Vec<Vec2> = call.live.iter().map(|a| a.p).collect();
    if let Err(AllocError::Disconnected { r_comm }) = crate::allocate::r_comm_graph(s, &pts) {
        events.push(Event {
            t,
            agent: None,
            kind: EventKind::Disconnected,
            detail: format!(
                "R_comm = {r_comm} m does not connect the {} live agents where they are (Assumption 4): the round's messages went as over the deployment's router, to every member",
                pts.len()
            ),
        });
    }
    // The round's members: the live ones, and those no record holds the decision of.
    let mut members = ids.clone();
    members.extend(&d.vanished);
    members.sort_unstable();
    let first = d
        .reports
        .first()
        .ok_or_else(|| driver("no report".into()))?;
    for (r, a) in d.reports.iter().zip(call.live) {
        if r.round != index || r.epoch != call.epoch || r.members != members {
            return Err(driver(format!(
                "agent {} reported round {} epoch {} among {:?}",
                r.agent, r.round, r.epoch, r.members
            )));
        }
        if r.partition != first.partition {
            return Err(MissionError::Alloc {
                round: index,
                t,
                source: AllocError::Disagreement {
                    a: first.agent,
                    b: r.agent,
                },
            });
        }
        let task_ok = |j: &Option<usize>| j.is_none_or(|j| j < s.tasks.len());
        let position_ok = match (r.task, r.position_index) {
            (Some(j), Some(m)) => j < s.tasks.len() && m < s.positions(j).len(),
            (None, None) => true,
            _ => false,
        };
        if r.partition.len() != members.len()
            || !r.partition.iter().all(task_ok)
            || !position_ok
            || r.partition.get(
                members
                    .iter()
                    .position(|&i| i == r.agent)
                    .unwrap_or(usize::MAX),
            ) != Some(&r.task)
            || !r.goal.iter().all(|x| x.is_finite())
        {
            return Err(driver(format!(
                "agent {} reported a decision that does not fit the mission (task {:?}, position {:?}, partition of {} members)",
                r.agent,
                r.task,
                r.position_index,
                r.partition.len()
            )));
        }
        if r.p != a.p || r.v != a.v || r.k_a != a.k_a {
            return Err(driver(format!(
                "agent {} started the round from p {:?} v {:?} k_A {} but flew to p {:?} v {:?} k_A {}",
                r.agent, r.p, r.v, r.k_a, a.p, a.v, a.k_a
            )));
        }
    }
    let states: Vec<AgentState> = call
        .live
        .iter()
        .map(|a| AgentState {
            position: a.p,
            k_a: a.k_a,
        })
        .collect();
    let dummy_lhr =
        crate::mission::costs::dummy_lhr(s, map, &states).map_err(|e| MissionError::Alloc {
            round: index,
            t,
            source: AllocError::Path {
                agent: ids[0],
                source: e,
            },
        })?;
    let grid = Grid::for_scenario(s, t);
    let mut planning = PlanningRecord {
        iterations: 0,
        converged: 0,
        solves: 0,
        rejected: 0,
        errors: Vec::new(),
        min_separation: f64::INFINITY,
        min_obstacle_clearance: f64::INFINITY,
        messages: d.reports.iter().map(|r| r.planning_frames).sum(),
        mean_neighbours: d
            .reports
            .iter()
            .map(|r| f64::from(r.planning.neighbours))
            .sum::<f64>()
            / ids.len() as f64,
    };
    let mut agent_times = Vec::with_capacity(ids.len());
    let mut plans = Vec::with_capacity(ids.len());
    let mut assignment = Vec::with_capacity(ids.len());
    for (r, a) in d.reports.iter().zip(call.live) {
        let id = r.agent;
        let out = &r.planning;
        planning.iterations = planning.iterations.max(out.iters);
        planning.converged += usize::from(out.converged);
        planning.solves += out.solves;
        planning.rejected += out.rejected;
        if out.cut {
            events.push(Event {
                t,
                agent: Some(id),
                kind: EventKind::Cut,
                detail: format!(
                    "the window began before its plan settled: it flies its latest iterate (iteration {}), which is safe beside whatever iterates its neighbours stopped at",
                    out.iters
                ),
            });
        } else if !out.converged {
            events.push(Event {
                t,
                agent: Some(id),
                kind: EventKind::Bound,
                detail: format!(
                    "stopped by the iteration bound ({}) before its plan settled: it flies its last plan, which is safe like every iterate",
                    out.iters
                ),
            });
        }
        if let Some(e) = &out.error {
            planning.errors.push((id, e.clone()));
            events.push(Event {
                t,
                agent: Some(id),
                kind: EventKind::SolveError,
                detail: format!("{e}; it kept its plan (Alg. 3, lines 7-12)"),
            });
        }
        let plan = r.plan.as_ref().and_then(Plan::from_wire);
        let Some(plan) = plan.filter(|p| p.t.len() == grid.times().len()) else {
            return Err(MissionError::Unflyable {
                agent: id,
                round: index,
                t,
                reason: format!(
                    "its report from ({:.1}, {:.1}) holds no plan on the round's grid: {}",
                    a.p[0],
                    a.p[1],
                    out.error.clone().unwrap_or_else(|| "no plan".into())
                ),
            });
        };
        agent_times.push(AgentTimes {
            agent: id,
            costs_ms: r.times.costs_ms,
            coalition_ms: r.times.coalition_ms,
            position_ms: r.times.position_ms,
            planning_ms: r.times.planning_ms,
            solves: out.solves,
        });
        assignment.push(Assigned {
            agent: id,
            task: r.task,
            position_index: r.position_index,
            goal: r.goal,
        });
        plans.push(plan);
    }
    // The round's plans, and those of the agents out of it, which they fly beside them.
    let refs: Vec<&Plan> = plans
        .iter()
        .chain(call.out.iter().map(|o| &o.plan))
        .collect();
    let safe = check::check_safe(&grid, &refs, map.circles());
    planning.min_separation = safe.min_separation;
    planning.min_obstacle_clearance = safe.min_obstacle_clearance;
    if !safe.holds(
        s.dynamics.r_col,
        s.dynamics.v_max,
        s.dynamics.u_max,
        tolerance,
    ) {
        events.push(Event {
            t,
            agent: None,
            kind: EventKind::Conflict,
            detail: format!(
                "the round's plans break a constraint in their safe parts: separation {:.3} m (r_col = {} m), obstacle clearance {:.3} m, speed {:.3}, acceleration {:.3}",
                safe.min_separation, s.dynamics.r_col, safe.min_obstacle_clearance, safe.max_speed, safe.max_acceleration
            ),
        });
    }
    let sum = |f: &dyn Fn(&AgentTimes) -> f64| agent_times.iter().map(f).sum::<f64>();
    let times = RoundTimes {
        index,
        epoch: call.epoch,
        computed_at: call.computed_at,
        swarm_costs_ms: sum(&|a| a.costs_ms),
        swarm_coalition_ms: sum(&|a| a.coalition_ms),
        swarm_position_ms: sum(&|a| a.position_ms),
        swarm_planning_ms: sum(&|a| a.planning_ms),
        agents: agent_times,
        wall_ms: d.wall_ms,
    };
    let min_rsi = first.rsi.iter().copied().fold(f64::INFINITY, f64::min);
    let rec = RoundRecord {
        index,
        epoch: call.epoch,
        computed_at: call.computed_at,
        window_start: t,
        members: ids,
        assignment,
        rsi: first.rsi.clone(),
        min_rsi,
        lhr: first.lhr,
        dummy_lhr,
        alg1_iterations: first.iterations,
        guard: first.guard,
        adopted: first.adopted,
        kept_min_rsi: first.kept_min_rsi,
        coalition_messages: d.reports.iter().map(|r| r.coalition_frames).sum(),
        planning,
    };
    Ok((rec, times, plans))
}
