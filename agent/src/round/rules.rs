//! The pure rules of a round that every member applies alike, so that the members of a
//! coalition derive the same partition and the same positions without a word more: the
//! partition in force from an agent's [`Memory`], the keep-or-adopt rule, untangling
//! crossing coalitions, and position allocation of one coalition (Sec. 5).

use protocol::AgentId;

use super::{AllocError, Assigned, Memory};
use crate::geometry::{dist, ObstacleMap, Vec2};
use crate::mission::costs::{centers, AgentState};
use crate::mission::{Instance, Scenario};
use crate::partition::{members_of, slot_task, task_slot, Partition, VOID};
use crate::position::{self, Member, TaskAllocation};

/// What every member of a round knows alike: what the rules read.
#[derive(Debug, Clone, Copy)]
pub struct Facts<'a> {
    pub scenario: &'a Scenario,
    pub map: &'a ObstacleMap,
    pub method: position::Method,
    /// The round's instance of Problem 2 (members' order).
    pub instance: &'a Instance,
    /// The members, sorted, and their states at the window's start (aligned).
    pub ids: &'a [AgentId],
    pub states: &'a [AgentState],
    /// The window's start (mission time, s).
    pub t: f64,
}

/// Keep or adopt, and position allocation, as one agent decides them.
#[derive(Debug, Clone, PartialEq)]
pub struct Settled {
    /// The partition in force for this round (members' order).
    pub partition: Partition,
    pub adopted: bool,
    pub kept_min_rsi: Option<f64>,
    pub found_min_rsi: f64,
    pub assigned: Assigned,
    /// Work-position index of every member of the agent's coalition.
    pub positions: Vec<(AgentId, usize)>,
}

/// The partition in force from `memory`, over this round's `ids` (`None` in the first round).
pub fn partition_in_force(memory: Option<&Memory>, ids: &[AgentId]) -> Option<Partition> {
    memory.map(|m| {
        ids.iter()
            .map(|id| m.members.binary_search(id).map_or(VOID, |k| m.partition[k]))
            .collect()
    })
}

/// The keep-or-adopt rule and position allocation (see [`crate::mission_loop`]'s docs) for
/// member `me` of the round's members `f.ids`, given the partition coalition formation
/// `found`. A pure function: every member of a coalition
/// computes the same positions.
pub fn settle(
    f: &Facts,
    me: usize,
    memory: Option<&Memory>,
    found: &Partition,
) -> Result<Settled, AllocError> {
    let Facts {
        scenario: s,
        map,
        instance,
        ids,
        states,
        t,
        ..
    } = *f;
    let current = partition_in_force(memory, ids);
    let members_changed = memory.is_some_and(|m| m.members != ids);
    let kept_min_rsi = current.as_ref().map(|p| instance.min_rsi(p));
    let found_min_rsi = instance.min_rsi(found);
    let untangled = || {
        let pos: Vec<Vec2> = states.iter().map(|x| x.position).collect();
        untangle_coalitions(instance, &pos, &centers(s), found)
    };
    let (partition, adopt) = if s.algorithm.balance_positions == Some(true) {
        // Balanced partitions are compared as they are balanced, on positions: on the
        // abstracted costs the game's next answer would almost always look better than the
        // balanced partition in force, and be adopted every round.
        let values = PositionValues::new(f)?;
        let low = |p: &Partition| values.rsi(p).into_iter().fold(f64::INFINITY, f64::min);
        let candidate = untangled();
        let adopt = match &current {
            Some(c) if !members_changed => {
                let kept = low(c);
                kept < 1.0 || low(&candidate) > kept * (1.0 + s.algorithm.eps_cf)
            }
            _ => true,
        };
        match (&current, adopt) {
            (Some(c), false) => (c.clone(), false),
            _ => (balance_on_positions(&values, &candidate), true),
        }
    } else {
        let adopt = match (kept_min_rsi, &current) {
            (Some(kept), Some(_)) if !members_changed => {
                kept < 1.0 || found_min_rsi > kept * (1.0 + s.algorithm.eps_cf)
            }
            _ => true,
        };
        match (&current, adopt) {
            (Some(c), false) => (c.clone(), false),
            _ => (untangled(), true),
        }
    };
    let id = ids[me];
    let Some(j) = slot_task(partition[me]) else {
        // Void: hold where it holds, or where it is now.
        let assigned = match memory {
            Some(m) if m.assigned.task.is_none() => m.assigned.clone(),
            _ => Assigned {
                agent: id,
                task: None,
                position_index: None,
                goal: states[me].position,
            },
        };
        return Ok(Settled {
            partition,
            adopted: adopt,
            kept_min_rsi,
            found_min_rsi,
            assigned,
            positions: Vec::new(),
        });
    };
    let ks = members_of(&partition, j);
    let before = current.as_ref().map_or_else(Vec::new, |c| members_of(c, j));
    // Kept positions of the coalition, when it did not change and they are all known.
    let kept: Option<Vec<usize>> = (!members_changed && ks == before)
        .then_some(memory)
        .flatten()
        .and_then(|m| {
            ks.iter()
                .map(|&q| m.positions.iter().find(|(a, _)| *a == ids[q]).map(|x| x.1))
                .collect()
        });
    let reach = position::reach(s.dynamics.v_max, s.dynamics.u_max, s.horizon.t_f - t);
    let (positions, alloc) = place_task(f, &ks, j, reach)?;
    let fresh = alloc.positions;
    // The last round (its horizon reaches t_f) keeps the positions in force: a changed
    // assignment would be flown by agents converging on their positions with no later
    // round to mend what it tangles (measured: swaps of neighbouring positions there made
    // pairs cross within metres of their goals).
    let final_horizon = t + s.horizon.t_h >= s.horizon.t_f - 1e-9;
    // The fresh assignment comes with its ties untangled (position allocation does it).
    let (mut chosen, is_kept): (Vec<usize>, bool) = match kept {
        None => (fresh, false),
        Some(k) if alloc.method != position::Method::Exact || final_horizon => (k, true),
        Some(k) => {
            // True weights (Eq. 1) of the kept and of the fresh assignment.
            let eta = position::efficiencies(&s.model, s.tasks[j].center, &positions);
            let weight = |q: usize, m: usize| -> Result<f64, AllocError> {
                let row = position::exact_weights(
                    &s.model,
                    map,
                    &positions[m..=m],
                    &eta[m..=m],
                    states[q].position,
                    s.model.initial_resource(states[q].k_a),
                    f64::INFINITY,
                )
                .map_err(|e| AllocError::Path {
                    agent: ids[q],
                    source: e,
                })?;
                Ok(row[0])
            };
            let (mut kept_w, mut fresh_w) = (0.0, 0.0);
            for (r, &q) in ks.iter().enumerate() {
                kept_w += weight(q, k[r])?;
                fresh_w += weight(q, fresh[r])?;
            }
            if fresh_w > kept_w + 1e-9 * kept_w.abs() {
                (fresh, false)
            } else {
                (k, true)
            }
        }
    };
    // A kept assignment keeps its members in the order they fly in too: within each class
    // of positions of equal efficiency they are matched by the least total squared distance
    // from where they are now (Prop. 4's objective does not change). Agents overtake one
    // another on the way; the assignment as it was would then have them cross or swap
    // places in front of their positions, which parked neighbours 20 m apart may leave no
    // room for.
    if is_kept {
        let starts: Vec<Vec2> = ks.iter().map(|&q| states[q].position).collect();
        let eta = position::efficiencies(&s.model, s.tasks[j].center, &positions);
        position::untangle_ties(map, &positions, &eta, &starts, &mut chosen).map_err(|e| {
            AllocError::Path {
                agent: ids[ks[0]],
                source: e,
            }
        })?;
    }
    let r_me = ks.iter().position(|&q| q == me).unwrap_or(0);
    Ok(Settled {
        partition,
        adopted: adopt,
        kept_min_rsi,
        found_min_rsi,
        assigned: Assigned {
            agent: id,
            task: Some(j),
            position_index: Some(chosen[r_me]),
            goal: positions[chosen[r_me]],
        },
        positions: ks.iter().zip(&chosen).map(|(&q, &m)| (ids[q], m)).collect(),
    })
}

/// How far (relative) a swap of [`untangle_coalitions`] may lower a task's RSI below the
/// partition's minimum. On jamming-50 1 % cost 1 % of the minimum RSI after the failures
/// and kept the Prop. 6 bound under 0.97; 0.5 % keeps it above (the paper's draw).
pub const UNTANGLE_SLACK: f64 = 0.005;

/// Swaps pairs of members between two tasks when that shortens their straight-line
/// distances to the task centres by more than a metre and neither task's RSI falls more
/// than [`UNTANGLE_SLACK`] below the partition's minimum (so the minimum RSI, Problem 2's
/// objective, falls by at most that). The game is indifferent among its many near-equal
/// partitions, and a partition drawn without regard to where agents are sends agents
/// across each other to far sides of the swarm: crossing flows that path planning pays
/// for. Greedy by largest gain, at most one pass per member; a pure function, so every
/// agent derives the same partition.
pub fn untangle_coalitions(
    inst: &Instance,
    positions: &[Vec2],
    centers: &[Vec2],
    p: &Partition,
) -> Partition {
    let mut p = p.clone();
    let n = p.len().min(positions.len());
    let mut rsi = inst.rsi(&p);
    let floor = rsi.iter().copied().fold(f64::INFINITY, f64::min) * (1.0 - UNTANGLE_SLACK);
    for _ in 0..n {
        let mut best: Option<(f64, usize, usize)> = None;
        for a in 0..n {
            let Some(ja) = slot_task(p[a]) else { continue };
            for b in a + 1..n {
                let Some(jb) = slot_task(p[b]) else { continue };
                if ja == jb {
                    continue;
                }
                let gain = dist(positions[a], centers[ja]) + dist(positions[b], centers[jb])
                    - dist(positions[a], centers[jb])
                    - dist(positions[b], centers[ja]);
                if gain <= 1.0 || best.is_some_and(|x| gain <= x.0) {
                    continue;
                }
                let ra = rsi[ja] + (inst.w(b, ja) - inst.w(a, ja)) / inst.r[ja];
                let rb = rsi[jb] + (inst.w(a, jb) - inst.w(b, jb)) / inst.r[jb];
                // Nor is a member swapped into a task it brings nothing to (one out of its reach).
                let useful = inst.w(a, jb) > 0.0 && inst.w(b, ja) > 0.0;
                if useful && ra >= floor && rb >= floor {
                    best = Some((gain, a, b));
                }
            }
        }
        let Some((_, a, b)) = best else { break };
        p.swap(a, b);
        rsi = inst.rsi(&p);
    }
    p
}

/// Each task's RSI valued on the positions its coalition would take: the best assignment
/// of the coalition onto the task's positions (Sec. 5's exact method), w_im = η_m (w_i0 −
/// f_c(d_im)) with d_im the shortest path from where the member is to the position, a
/// position out of reach by t_f worth less than nothing (as in position allocation).
#[derive(Debug, Clone)]
pub struct PositionValues {
    /// w_im per task, per member (the round's members' order), per position.
    weights: Vec<Vec<Vec<f64>>>,
    r: Vec<f64>,
}

impl PositionValues {
    pub fn new(f: &Facts) -> Result<PositionValues, AllocError> {
        let s = f.scenario;
        let reach = position::reach(s.dynamics.v_max, s.dynamics.u_max, s.horizon.t_f - f.t);
        let mut weights = Vec::with_capacity(s.tasks.len());
        for (j, task) in s.tasks.iter().enumerate() {
            let positions = s.positions(j);
            let eta = position::efficiencies(&s.model, task.center, &positions);
            let mut wj = Vec::with_capacity(f.states.len());
            for (q, st) in f.states.iter().enumerate() {
                let w0 = s.model.initial_resource(st.k_a);
                let row = position::exact_weights(
                    &s.model,
                    f.map,
                    &positions,
                    &eta,
                    st.position,
                    w0,
                    reach,
                )
                .map_err(|e| AllocError::Path {
                    agent: f.ids[q],
                    source: e,
                })?;
                wj.push(row);
            }
            weights.push(wj);
        }
        Ok(PositionValues {
            weights,
            r: f.instance.r.clone(),
        })
    }

    /// Task `j`'s RSI with coalition `members` on its positions; `None` when they outnumber
    /// the positions. With k members an optimal assignment uses only columns among each
    /// member's k best (were a member on another, one of its k best would be free), so the
    /// assignment is solved on their union.
    pub fn value(&self, j: usize, members: &[usize]) -> Option<f64> {
        let wj = &self.weights[j];
        let cols = wj.first().map_or(0, |r| r.len());
        let k = members.len();
        if k > cols {
            return None;
        }
        let mut keep = vec![false; cols];
        for &q in members {
            let row = &wj[q];
            let mut order: Vec<usize> = (0..cols).collect();
            order.select_nth_unstable_by(k.saturating_sub(1).min(cols - 1), |&a, &b| {
                row[b].total_cmp(&row[a]).then(a.cmp(&b))
            });
            for &c in &order[..k] {
                keep[c] = true;
            }
        }
        let used: Vec<usize> = (0..cols).filter(|&c| keep[c]).collect();
        let w: Vec<Vec<f64>> = members
            .iter()
            .map(|&q| used.iter().map(|&c| wj[q][c]).collect())
            .collect();
        let a = position::exact(&w);
        Some(position::total(&w, &a) / self.r[j])
    }

    /// An upper bound on what member `q` adds to task `j`'s value when it joins: its best
    /// position's weight (drop it from the optimum with it: the rest is an assignment of the
    /// coalition without it).
    fn best(&self, j: usize, q: usize) -> f64 {
        self.weights[j][q]
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
            / self.r[j]
    }

    /// Every task's value for partition `p` (−∞ where a coalition outnumbers its positions).
    pub fn rsi(&self, p: &Partition) -> Vec<f64> {
        (0..self.weights.len())
            .map(|j| {
                self.value(j, &members_of(p, j))
                    .unwrap_or(f64::NEG_INFINITY)
            })
            .collect()
    }
}

/// Moves and swaps members between coalitions while that raises the smallest task RSI
/// valued on the positions the members would take ([`PositionValues`]). Coalition formation
/// balances the abstracted costs of Eq. 17, each member's cost to the task's centre, and
/// the positions then taken are worth up to a few per cent more or less than that, so the
/// weakest task at t_f is weaker than predicted. Greedy: each pass takes the move of one
/// agent into the weakest task, or its swap with one of that task's members, that raises
/// the smallest value most, until none does. A pure function, so every agent derives the
/// same partition. Used when `algorithm.balance_positions` is on.
pub fn balance_on_positions(values: &PositionValues, p: &Partition) -> Partition {
    let n = p.len();
    let n_t = values.weights.len();
    let mut p = p.clone();
    let mut rho = values.rsi(&p);
    for _ in 0..n {
        let Some((jmin, &low)) = rho.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)) else {
            break;
        };
        let weak = members_of(&p, jmin);
        // The weakest task's value without each of its members (for the bound of a swap).
        let without: Vec<f64> = weak
            .iter()
            .map(|&r| {
                let rest: Vec<usize> = weak.iter().copied().filter(|&x| x != r).collect();
                values.value(jmin, &rest).unwrap_or(f64::NEG_INFINITY)
            })
            .collect();
        let mut best: Option<(f64, Partition, Option<usize>, f64, f64)> = None;
        for q in 0..n {
            if p[q] == task_slot(jmin) {
                continue;
            }
            let from = slot_task(p[q]);
            let gain = values.best(jmin, q);
            // A move of q into the weakest task, and swaps of q with each of its members.
            let tries = std::iter::once(None).chain(weak.iter().map(|&r| Some(r)));
            for (t, r) in tries.enumerate() {
                // Skip what cannot beat the best so far (or the present low): the weakest
                // task's value after it is at most its value without r plus q's best.
                let bound = if t == 0 { low } else { without[t - 1] } + gain;
                let bar = best.as_ref().map_or(low, |b| b.0);
                if bound < bar - 1e-9 * bar.abs() {
                    continue;
                }
                let mut c = p.clone();
                c[q] = task_slot(jmin);
                if let Some(r) = r {
                    c[r] = p[q];
                }
                let Some(v_weak) = values.value(jmin, &members_of(&c, jmin)) else {
                    continue;
                };
                if v_weak < bar - 1e-9 * bar.abs() {
                    continue;
                }
                let v_from = match from {
                    Some(a) => match values.value(a, &members_of(&c, a)) {
                        Some(v) => v,
                        None => continue,
                    },
                    None => f64::INFINITY,
                };
                let new_low = (0..n_t)
                    .map(|j| match j {
                        _ if j == jmin => v_weak,
                        _ if Some(j) == from => v_from,
                        _ => rho[j],
                    })
                    .fold(f64::INFINITY, f64::min);
                if new_low > low + 1e-9 * low.abs() && best.as_ref().is_none_or(|b| new_low > b.0) {
                    best = Some((new_low, c, from, v_weak, v_from));
                }
            }
        }
        let Some((_, c, from, v_weak, v_from)) = best else {
            break;
        };
        p = c;
        rho[jmin] = v_weak;
        if let Some(a) = from {
            rho[a] = v_from;
        }
    }
    p
}

/// Position allocation (Sec. 5) for task `j`'s coalition `ks` (indices into `f.states`,
/// `f.ids` and the rows of `f.instance`) onto the task's work positions, each member able
/// to fly at most `reach` metres (see [`Member::reach`]). Every member computes this same
/// pure function. Returns the positions and the allocation.
pub fn place_task(
    f: &Facts,
    ks: &[usize],
    j: usize,
    reach: f64,
) -> Result<(Vec<[f64; 2]>, TaskAllocation), AllocError> {
    let s = f.scenario;
    let positions = s.positions(j);
    if positions.len() < ks.len() {
        return Err(AllocError::TooFewPositions {
            task: j,
            agents: ks.len(),
            positions: positions.len(),
        });
    }
    let members: Vec<Member> = ks
        .iter()
        .map(|&k| Member {
            key: k,
            position: f.states[k].position,
            w_bar: f.instance.w(k, j),
            w0: s.model.initial_resource(f.states[k].k_a),
            reach,
        })
        .collect();
    let alloc = position::allocate_task(
        f.method,
        &s.model,
        f.map,
        s.tasks[j].center,
        &positions,
        &members,
    )
    .map_err(|e| AllocError::Path {
        agent: f.ids[ks[0]],
        source: e,
    })?;
    Ok((positions, alloc))
}
