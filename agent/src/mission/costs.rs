//! Abstracted costs and resources (Sec. 3.1, Eq. 17), the LHR bound (Eq. 32, Proposition 1)
//! and the dummy-problem bound of Proposition 6.

use serde::{Deserialize, Serialize};

use super::jamming::JammingModel;
use super::scenario::Scenario;
use crate::geometry::{dist, ObstacleMap, PathError, Vec2};
use crate::partition::{Partition, VOID};

/// An instance of Problem 2: abstracted resources w̄_ij, costs c̄_ij, requirements R_j.
/// Rows are agents (in the caller's member order), columns tasks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Instance {
    pub n_agents: usize,
    pub n_tasks: usize,
    /// w̄_ij, row-major.
    pub w: Vec<f64>,
    /// c̄_ij, row-major.
    pub c: Vec<f64>,
    /// R_j.
    pub r: Vec<f64>,
}

impl Instance {
    pub fn w(&self, i: usize, j: usize) -> f64 {
        self.w[i * self.n_tasks + j]
    }
    pub fn c(&self, i: usize, j: usize) -> f64 {
        self.c[i * self.n_tasks + j]
    }

    /// ᾱ_j of every task for a partition (Eq. 19).
    pub fn rsi(&self, p: &Partition) -> Vec<f64> {
        let mut sum = vec![0.0; self.n_tasks];
        for (i, &a) in p.iter().enumerate() {
            if a != VOID {
                let j = a as usize - 1;
                sum[j] += self.w(i, j);
            }
        }
        sum.iter().zip(&self.r).map(|(s, r)| s / r).collect()
    }

    /// ᾱ_min of a partition (the objective of Problem 2).
    pub fn min_rsi(&self, p: &Partition) -> f64 {
        self.rsi(p).into_iter().fold(f64::INFINITY, f64::min)
    }

    /// J_LHR of Eq. 32: Σ_i max_j w̄_ij / Σ_j R_j, an upper bound on Problem 2's optimum.
    pub fn lhr(&self) -> f64 {
        let num: f64 = (0..self.n_agents)
            .map(|i| {
                (0..self.n_tasks)
                    .map(|j| self.w(i, j))
                    .fold(f64::NEG_INFINITY, f64::max)
                    .max(0.0)
            })
            .sum();
        num / self.r.iter().sum::<f64>()
    }

    /// True when agent `i` can bring a positive resource to some task.
    pub fn useful(&self, i: usize) -> bool {
        (0..self.n_tasks).any(|j| self.w(i, j) > 0.0)
    }

    /// Builds an instance from per-agent rows.
    pub fn from_rows(rows: &[(Vec<f64>, Vec<f64>)], r: Vec<f64>) -> Instance {
        let n_tasks = r.len();
        let mut w = Vec::with_capacity(rows.len() * n_tasks);
        let mut c = Vec::with_capacity(rows.len() * n_tasks);
        for (rw, rc) in rows {
            w.extend_from_slice(rw);
            c.extend_from_slice(rc);
        }
        Instance {
            n_agents: rows.len(),
            n_tasks,
            w,
            c,
            r,
        }
    }
}

/// The state of an agent that the abstraction needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AgentState {
    pub position: Vec2,
    /// Current jamming coefficient k^A (falls as the agent flies).
    pub k_a: f64,
}

/// One agent's row of the abstraction: d̄_ij (shortest path to the radar around the
/// obstacles), c̄_ij = f_c(d̄_ij), w̄_ij = w_i0 − c̄_ij (Eq. 17).
pub fn abstract_row(
    model: &JammingModel,
    map: &ObstacleMap,
    centers: &[Vec2],
    s: &AgentState,
) -> Result<Row, PathError> {
    let w0 = model.initial_resource(s.k_a);
    let mut row = Row::default();
    for &p in centers {
        let d = map.path_length(s.position, p)?;
        let c = model.cost(d);
        row.d.push(d);
        row.c.push(c);
        row.w.push(w0 - c);
    }
    Ok(row)
}

/// One agent's row for a round whose window starts at mission time `t`: [`abstract_row`],
/// except that a task the agent cannot reach by t_f brings nothing, w̄_ij = 0 (c̄_ij as
/// Eq. 17 has it). Out of reach means that the shortest path to the radar, less the task's
/// position radius r_pj, is longer than [`crate::position::farthest`] of the time left:
/// every position of the task is then farther than any agent can fly and stop by t_f. A best
/// response of the game never picks a task where the agent brings nothing (MinKP
/// eligibility asks for w̄_ij > 0), so a round late in the mission does not send an agent
/// across to a task it cannot reach: a coalition re-formed at t = 100 s of a 170 s mission
/// once sent one 850 m away, and it ended 156 m short. Tasks nearly out of reach are left
/// to position allocation, which gives positions beyond [`crate::position::reach`] the
/// lowest weight. An agent that can reach no task brings nothing anywhere and is left void:
/// counted on at its full resource (measured: an agent taken back at t = 100 s, hovering
/// 900 m from every radar), the game relied on it and its task ended unsatisfied.
pub fn round_row(
    s: &Scenario,
    map: &ObstacleMap,
    st: &AgentState,
    t: f64,
) -> Result<Row, PathError> {
    let mut row = abstract_row(&s.model, map, &centers(s), st)?;
    let farthest = crate::position::farthest(s.dynamics.v_max, s.dynamics.u_max, s.horizon.t_f - t);
    for j in 0..row.w.len() {
        if row.d[j] - position_radius(s, j) > farthest {
            row.w[j] = row.w[j].min(0.0);
        }
    }
    Ok(row)
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct Row {
    pub d: Vec<f64>,
    pub c: Vec<f64>,
    pub w: Vec<f64>,
}

/// Task centres of a scenario.
pub fn centers(s: &Scenario) -> Vec<Vec2> {
    s.tasks.iter().map(|t| t.center).collect()
}

/// Agent states at t = 0.
pub fn start_states(s: &Scenario) -> Vec<AgentState> {
    s.agents
        .iter()
        .map(|a| AgentState {
            position: a.position,
            k_a: a.k_a,
        })
        .collect()
}

/// The abstract instance of a scenario for given agent states (in scenario order).
pub fn abstract_instance(s: &Scenario, states: &[AgentState]) -> Result<Instance, PathError> {
    let map = ObstacleMap::new(&s.circles());
    let cs = centers(s);
    let mut rows = Vec::with_capacity(states.len());
    for st in states {
        let r = abstract_row(&s.model, &map, &cs, st)?;
        rows.push((r.w, r.c));
    }
    Ok(Instance::from_rows(&rows, s.requirements()))
}

pub fn abstract_instance_at_start(s: &Scenario) -> Result<Instance, PathError> {
    abstract_instance(s, &start_states(s))
}

/// r_pj of Proposition 6: the largest distance from the radar to one of its positions.
pub fn position_radius(s: &Scenario, j: usize) -> f64 {
    s.positions(j)
        .iter()
        .map(|p| dist(*p, s.tasks[j].center))
        .fold(0.0, f64::max)
}

/// J*_LHR of Proposition 6: the LHR value of the dummy problem, where
/// c̄_ij = f_c(d̄_ij − r_pj) and η = 1. J_A / J*_LHR lower-bounds the suboptimality of any
/// outcome J_A of the framework. `map` holds the scenario's obstacles.
pub fn dummy_lhr(s: &Scenario, map: &ObstacleMap, states: &[AgentState]) -> Result<f64, PathError> {
    let cs = centers(s);
    let rp: Vec<f64> = (0..s.tasks.len()).map(|j| position_radius(s, j)).collect();
    let mut num = 0.0;
    for st in states {
        let w0 = s.model.initial_resource(st.k_a);
        let mut best: f64 = 0.0;
        for (j, &p) in cs.iter().enumerate() {
            let d = map.path_length(st.position, p)?;
            best = best.max(w0 - s.model.cost((d - rp[j]).max(0.0)));
        }
        num += best;
    }
    Ok(num / s.requirements().iter().sum::<f64>())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A task the agent can reach by t_f weighs as Eq. 17 has it; the same task late in the
    /// mission, when its near side is beyond reach, weighs nothing, and its cost stays.
    #[test]
    fn a_task_out_of_reach_brings_nothing() {
        let text = include_str!("../../../scenarios/small-8.toml");
        let s = Scenario::from_toml(text, "small-8.toml").expect("small-8");
        let map = ObstacleMap::new(&s.circles());
        let st = start_states(&s)[0];
        let early = round_row(&s, &map, &st, 0.0).unwrap();
        assert_eq!(
            early,
            abstract_row(&s.model, &map, &centers(&s), &st).unwrap()
        );
        assert!(early.w.iter().all(|&w| w > 0.0), "{early:?}");
        // About 1.1 km from every radar; 90 s before t_f none flies farther than 883 m.
        let late = round_row(&s, &map, &st, s.horizon.t_f - 90.0).unwrap();
        for j in 0..s.tasks.len() {
            let near = late.d[j] - position_radius(&s, j);
            let reach = crate::position::farthest(s.dynamics.v_max, s.dynamics.u_max, 90.0);
            assert_eq!(late.c[j], early.c[j]);
            if near > reach {
                assert_eq!(late.w[j], 0.0);
            } else {
                assert_eq!(late.w[j], early.w[j]);
            }
        }
        assert!(late.w.contains(&0.0), "{late:?}");
        // 40 s before t_f every radar is out of reach.
        let none = round_row(&s, &map, &st, s.horizon.t_f - 40.0).unwrap();
        assert!(none.w.iter().all(|&w| w == 0.0), "{none:?}");
        assert_eq!(none.c, early.c);
    }
}
