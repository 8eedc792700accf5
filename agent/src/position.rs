//! Position allocation (Sec. 5, Problem 3): which member of a coalition stands on which work
//! position of its task.
//!
//! - [`by_sorting`]: Proposition 4. Under Assumptions 6–7, w̃_im ≈ η_m·w̄_ij (Eq. 35), and
//!   giving higher-resource agents higher-efficiency positions is optimal.
//! - [`exact`]: the linear assignment problem itself (Kuhn–Munkres through `pathfinding`),
//!   for when Assumption 6 fails — e.g. after a replan, when agents are already near their
//!   task and the distance to each position matters. Then the weights are the true
//!   w_im = η_m (w_i0 − f_c(d_im)) of Eq. 1 with d_im the shortest path to the position.
//!
//! [`allocate_task`] picks between them ([`Method::Auto`]): sorting when every member is at
//! least [`ASSUMPTION6_RATIO`] times farther from the radar than the farthest position,
//! the exact assignment otherwise. Every member of a coalition computes the same pure
//! function, so they agree without messages.

use pathfinding::prelude::{kuhn_munkres, Matrix};
use serde::{Deserialize, Serialize};

use crate::geometry::{dist, ObstacleMap, PathError, Vec2};
use crate::mission::JammingModel;

/// Assumption 6 is taken to hold when d̄_ij ≥ this × r_pj for every member.
pub const ASSUMPTION6_RATIO: f64 = 10.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    Sort,
    Exact,
    Auto,
}

/// Proposition 4: `agents` are (key, w̄_ij) pairs, `eta` the efficiencies of the positions.
/// Returns, per agent in input order, the index of its position. Ties: lower key first,
/// lower position index first. Needs `eta.len() >= agents.len()`.
pub fn by_sorting(agents: &[(usize, f64)], eta: &[f64]) -> Vec<usize> {
    let mut a: Vec<usize> = (0..agents.len()).collect();
    a.sort_by(|&x, &y| {
        agents[y]
            .1
            .total_cmp(&agents[x].1)
            .then(agents[x].0.cmp(&agents[y].0))
    });
    let mut p: Vec<usize> = (0..eta.len()).collect();
    p.sort_by(|&x, &y| eta[y].total_cmp(&eta[x]).then(x.cmp(&y)));
    let mut out = vec![usize::MAX; agents.len()];
    for (rank, &ai) in a.iter().enumerate() {
        out[ai] = p[rank];
    }
    out
}

/// Maximum-weight assignment of rows (agents) to distinct columns (positions).
/// `weights[i][m]`; needs every row as long as the number of columns ≥ rows.
pub fn exact(weights: &[Vec<f64>]) -> Vec<usize> {
    if weights.is_empty() {
        return Vec::new();
    }
    let scale = weights
        .iter()
        .flatten()
        .map(|x| x.abs())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    // Kuhn–Munkres needs an ordered weight type: scale to integers with 1e-12 relative
    // resolution (sums of up to 1e6 rows stay far below i64::MAX).
    let rows: Vec<Vec<i64>> = weights
        .iter()
        .map(|r| {
            r.iter()
                .map(|x| (x / scale * 1e12).round() as i64)
                .collect()
        })
        .collect();
    let m = Matrix::from_rows(rows).expect("rows of equal length");
    kuhn_munkres(&m).1
}

/// Total of `weights[i][assignment[i]]`.
pub fn total(weights: &[Vec<f64>], assignment: &[usize]) -> f64 {
    assignment
        .iter()
        .enumerate()
        .map(|(i, &m)| weights[i][m])
        .sum()
}

/// A member of a coalition, as position allocation sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Member {
    /// Caller's key (member index).
    pub key: usize,
    pub position: Vec2,
    /// w̄_ij for the task.
    pub w_bar: f64,
    /// w_i0 (current initial resource).
    pub w0: f64,
    /// Longest path the member can still fly and stop by t_f (m; infinite when not
    /// limited): the exact assignment gives farther positions the lowest weight.
    pub reach: f64,
}

/// Path length an agent flying at up to `v_max` can cover and still stop by t_f, from
/// `time_left` seconds: a full acceleration and a full braking phase, and 10 % of the time
/// for turning from its current heading (measured on jamming-50: without that share, two
/// agents were sent to positions their planners then found out of reach).
pub fn reach(v_max: f64, u_max: f64, time_left: f64) -> f64 {
    (0.9 * v_max * time_left - v_max * v_max / u_max).max(0.0)
}

/// The longest path any agent can fly and still stop by t_f, from `time_left` seconds: already
/// at `v_max` along it, it cruises and then brakes at `u_max`. Farther is out of reach
/// whatever its state ([`reach`] is what one can count on; this is what none exceeds).
pub fn farthest(v_max: f64, u_max: f64, time_left: f64) -> f64 {
    (v_max * time_left - 0.5 * v_max * v_max / u_max).max(0.0)
}

/// Within each class of positions of equal efficiency, Proposition 4 is indifferent to who
/// stands where; this re-assigns the members of each class to the class's positions by the
/// minimum total of squared shortest-path distances (Kuhn–Munkres). The sorted objective
/// Σ η_m w̄_ij is unchanged, and the flows into the ring keep their order: such a matching
/// has no crossing straight segments, and of agents in file the one ahead takes the farther
/// position (Turpin et al.'s assignment; with the plain sum of distances, agents in file tie
/// and the one behind may get the far position, behind the other's). Planning then has no
/// needless crossing or overtaking to resolve where positions are packed 20 m apart and
/// parked agents cannot be passed.
pub fn untangle_ties(
    map: &ObstacleMap,
    positions: &[Vec2],
    eta: &[f64],
    starts: &[Vec2],
    pos: &mut [usize],
) -> Result<(), PathError> {
    let same = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs());
    let mut done = vec![false; pos.len()];
    for i in 0..pos.len() {
        if done[i] {
            continue;
        }
        let class: Vec<usize> = (0..pos.len())
            .filter(|&q| !done[q] && same(eta[pos[q]], eta[pos[i]]))
            .collect();
        for &q in &class {
            done[q] = true;
        }
        if class.len() < 2 {
            continue;
        }
        let cols: Vec<usize> = class.iter().map(|&q| pos[q]).collect();
        let mut w = Vec::with_capacity(class.len());
        for &q in &class {
            let mut row = Vec::with_capacity(cols.len());
            for &c in &cols {
                let d = map.path_length(starts[q], positions[c])?;
                row.push(-d * d);
            }
            w.push(row);
        }
        let assign = exact(&w);
        for (r, &q) in class.iter().enumerate() {
            pos[q] = cols[assign[r]];
        }
    }
    Ok(())
}

/// η_m of every position of a task: the jamming model's efficiency at its distance from the
/// radar.
pub fn efficiencies(model: &JammingModel, center: Vec2, positions: &[Vec2]) -> Vec<f64> {
    positions
        .iter()
        .map(|p| model.efficiency(dist(*p, center)))
        .collect()
}

/// One member's exact weights w_im = η_m (w_i0 − f_c(d_im)) on every position, d_im the
/// shortest path from `from`; a position farther than `reach` weighs less than any
/// reachable one.
pub fn exact_weights(
    model: &JammingModel,
    map: &ObstacleMap,
    positions: &[Vec2],
    eta: &[f64],
    from: Vec2,
    w0: f64,
    reach: f64,
) -> Result<Vec<f64>, PathError> {
    positions
        .iter()
        .zip(eta)
        .map(|(p, &e)| {
            let d = map.path_length(from, *p)?;
            Ok(if d <= reach {
                e * (w0 - model.cost(d))
            } else {
                -w0.abs() * (1.0 + d)
            })
        })
        .collect()
}

/// The allocation of one coalition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskAllocation {
    /// Method actually used.
    pub method: Method,
    /// Position index per member, in the order given.
    pub positions: Vec<usize>,
    /// The weight the method maximised, per member (η_m w̄_ij for sorting; w_im for exact).
    pub weights: Vec<f64>,
}

/// Allocates the members of one task's coalition to its positions.
pub fn allocate_task(
    method: Method,
    model: &JammingModel,
    map: &ObstacleMap,
    center: Vec2,
    positions: &[Vec2],
    members: &[Member],
) -> Result<TaskAllocation, PathError> {
    let eta = efficiencies(model, center, positions);
    let starts: Vec<Vec2> = members.iter().map(|m| m.position).collect();
    let r_p = positions
        .iter()
        .map(|p| dist(*p, center))
        .fold(0.0, f64::max);
    let method = match method {
        Method::Auto => {
            let far = members
                .iter()
                .all(|m| dist(m.position, center) >= ASSUMPTION6_RATIO * r_p);
            if far {
                Method::Sort
            } else {
                Method::Exact
            }
        }
        m => m,
    };
    match method {
        Method::Sort | Method::Auto => {
            let keyed: Vec<(usize, f64)> = members.iter().map(|m| (m.key, m.w_bar)).collect();
            let mut pos = by_sorting(&keyed, &eta);
            untangle_ties(map, positions, &eta, &starts, &mut pos)?;
            let weights = members
                .iter()
                .zip(&pos)
                .map(|(m, &p)| eta[p] * m.w_bar)
                .collect();
            Ok(TaskAllocation {
                method: Method::Sort,
                positions: pos,
                weights,
            })
        }
        Method::Exact => {
            let mut w = Vec::with_capacity(members.len());
            for m in members {
                w.push(exact_weights(
                    model, map, positions, &eta, m.position, m.w0, m.reach,
                )?);
            }
            let mut pos = exact(&w);
            // Within a class of equal efficiency the exact weights differ by the travel cost
            // alone: the order-keeping matching of the class costs at most a few metres of
            // flight and spares crossing and overtaking (see `untangle_ties`).
            untangle_ties(map, positions, &eta, &starts, &mut pos)?;
            let weights = pos.iter().enumerate().map(|(i, &p)| w[i][p]).collect();
            Ok(TaskAllocation {
                method: Method::Exact,
                positions: pos,
                weights,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sorting_pairs_largest_with_most_efficient() {
        let agents = [(0, 1.0), (1, 3.0), (2, 2.0)];
        let eta = [0.5, 0.9, 0.7, 0.1];
        // a1 (3.0) gets position 1 (0.9), a2 (2.0) position 2 (0.7), a0 (1.0) position 0 (0.5).
        assert_eq!(by_sorting(&agents, &eta), vec![0, 1, 2]);
    }

    #[test]
    fn exact_beats_or_ties_any_assignment() {
        let w = vec![vec![3.0, 1.0, 0.0], vec![2.0, 2.5, 1.0]];
        let a = exact(&w);
        assert!((total(&w, &a) - 5.5).abs() < 1e-9);
    }
}
