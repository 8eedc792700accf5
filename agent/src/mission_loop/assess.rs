//! What the mission loop records while it flies, and the acceptance checks on what was
//! flown (the results' outcome).

use protocol::AgentId;

use super::results::{AgentTrack, FlightCheck, Outcome, Parked, Sample, SeriesPoint};
use super::{Flyer, MissionError};
use crate::geometry::{dist, norm, ObstacleMap, Vec2};
use crate::mission::costs::AgentState;
use crate::mission::Scenario;
use crate::planner::check::{self, Sampled};
use crate::round::Assigned;

/// What the mission loop records while it flies: every agent's samples and the series.
pub(super) struct Recorder {
    pub tracks: Vec<AgentTrack>,
    pub series: Vec<SeriesPoint>,
    centers: Vec<Vec2>,
    req: Vec<f64>,
}

impl Recorder {
    pub fn new(s: &Scenario) -> Recorder {
        Recorder {
            tracks: s
                .agents
                .iter()
                .map(|a| AgentTrack {
                    id: a.id,
                    importance: a.importance(),
                    k_a0: a.k_a,
                    failed_at: None,
                    unrecorded_from: None,
                    samples: Vec::new(),
                })
                .collect(),
            series: Vec::new(),
            centers: crate::mission::costs::centers(s),
            req: s.requirements(),
        }
    }

    /// Records the sample at `t`, step `k` of the window's plans.
    pub fn sample(&mut self, s: &Scenario, map: &ObstacleMap, fl: &[Flyer], t: f64, k: usize) {
        let (centers, req, tracks, series) =
            (&self.centers, &self.req, &mut self.tracks, &mut self.series);
        let mut rsi = vec![0.0; req.len()];
        let live: Vec<usize> = (0..fl.len()).filter(|&i| fl[i].alive).collect();
        for &i in &live {
            let f = &fl[i];
            // An agent out of the rounds works for no task: the swarm cannot count on it.
            let task = if f.out {
                None
            } else {
                f.assigned.as_ref().and_then(|a| a.task)
            };
            let u = f
                .plan
                .as_ref()
                .and_then(|p| p.u.get(k).copied())
                .unwrap_or([0.0, 0.0]);
            if let Some(j) = task {
                let d = dist(f.p, centers[j]);
                rsi[j] += s.model.initial_resource(f.k_a) * s.model.efficiency(d) / req[j];
            }
            tracks[i].samples.push(Sample {
                t,
                p: f.p,
                v: f.v,
                u,
                k_a: f.k_a,
                resource: s.model.initial_resource(f.k_a),
                task,
            });
        }
        let mut nearest: Vec<Option<f64>> = vec![None; fl.len()];
        let mut min_sep = f64::INFINITY;
        for (a, &i) in live.iter().enumerate() {
            for &l in &live[a + 1..] {
                let d = dist(fl[i].p, fl[l].p);
                min_sep = min_sep.min(d);
                for x in [i, l] {
                    nearest[x] = Some(nearest[x].map_or(d, |n: f64| n.min(d)));
                }
            }
        }
        let min_obs = live
            .iter()
            .flat_map(|&i| {
                map.circles()
                    .iter()
                    .map(move |c| dist(fl[i].p, c.center) - c.radius)
            })
            .fold(f64::INFINITY, f64::min);
        series.push(SeriesPoint {
            t,
            rsi,
            min_separation: min_sep,
            min_obstacle_clearance: min_obs,
            nearest,
        });
    }
}

/// Why an agent is not parked at t_f: its position is another's, its goal was out of reach
/// from where the last round found it, or neighbours held it up (those pressing it at the
/// end of that round's planning), or none of these.
pub(super) fn not_parked_reason(
    s: &Scenario,
    map: &ObstacleMap,
    f: &Flyer,
    a: &Assigned,
    distinct: bool,
) -> String {
    if !distinct {
        return "its work position is also another agent's".into();
    }
    let Some((t, p, pressed)) = &f.last_round else {
        return "it never planned".into();
    };
    let left = s.horizon.t_f - t;
    let need = map.path_length(*p, a.goal).unwrap_or(f64::INFINITY);
    if need > s.dynamics.v_max * left {
        format!(
            "its goal was out of reach: {need:.0} m to fly from where the last round (t = {t} s) found it, in {left} s"
        )
    } else if !pressed.is_empty() {
        format!("held up by agents {pressed:?}, which it could not pass in time (the last round, t = {t} s)")
    } else {
        format!("its plan of the last round (t = {t} s) did not reach its goal")
    }
}

/// The acceptance checks on what was flown.
pub(super) fn assess(
    s: &Scenario,
    tol: f64,
    map: &ObstacleMap,
    fl: &[Flyer],
    tracks: &[AgentTrack],
    series: &[SeriesPoint],
) -> Result<Outcome, MissionError> {
    let last = series.last().expect("at least one sample");
    let rsi = last.rsi.clone();
    let j_a = rsi.iter().copied().fold(f64::INFINITY, f64::min);
    let start = crate::mission::costs::start_states(s);
    let survivors: Vec<AgentState> = fl
        .iter()
        .filter(|f| f.alive)
        .map(|f| start[f.idx])
        .collect();
    let path_err = |agent: AgentId, e: crate::geometry::PathError| MissionError::Unflyable {
        agent,
        round: 0,
        t: 0.0,
        reason: e.to_string(),
    };
    let dummy_lhr_survivors =
        crate::mission::costs::dummy_lhr(s, map, &survivors).map_err(|e| path_err(fl[0].id, e))?;
    let dummy_lhr_all =
        crate::mission::costs::dummy_lhr(s, map, &start).map_err(|e| path_err(fl[0].id, e))?;
    let mut parked = Vec::new();
    let mut taken = std::collections::BTreeSet::new();
    let mut all_parked = true;
    for f in fl.iter().filter(|f| f.alive && !f.out) {
        let a = f.assigned.clone().expect("assigned");
        let d = dist(f.p, a.goal);
        let sp = norm(f.v);
        let distinct = match (a.task, a.position_index) {
            (Some(j), Some(m)) => taken.insert((j, m)),
            _ => true,
        };
        let here = d <= tol && sp <= tol && distinct;
        all_parked &= here;
        let reason = (!here).then(|| not_parked_reason(s, map, f, &a, distinct));
        parked.push(Parked {
            agent: f.id,
            task: a.task,
            position_index: a.position_index,
            goal: a.goal,
            distance: d,
            speed: sp,
            reason,
        });
    }
    // The hard check of everything flown, in continuous time: between samples each agent
    // moved on the parabola of its step (a failed agent is gone after its last sample).
    let mut pos: Vec<Vec<Vec2>> = Vec::new();
    let mut vel: Vec<Vec<Vec2>> = Vec::new();
    let mut acc: Vec<Vec<Vec2>> = Vec::new();
    for tr in tracks {
        pos.push(tr.samples.iter().map(|x| x.p).collect());
        vel.push(tr.samples.iter().map(|x| x.v).collect());
        acc.push(tr.samples.iter().map(|x| x.u).collect());
    }
    let flown: Vec<Sampled> = (0..tracks.len())
        .map(|a| Sampled {
            p: &pos[a],
            v: &vel[a],
            u: &acc[a],
        })
        .collect();
    let steps = pos
        .iter()
        .map(Vec::len)
        .max()
        .unwrap_or(1)
        .saturating_sub(1);
    let dt = vec![s.horizon.dt_inner; steps];
    let rep = check::check(&flown, &dt, map.circles(), steps);
    let holds = rep.holds(s.dynamics.r_col, s.dynamics.v_max, s.dynamics.u_max, tol);
    Ok(Outcome {
        t_f: s.horizon.t_f,
        every_task_satisfied: rsi.iter().all(|&r| r >= 1.0),
        rsi,
        j_a,
        bound: j_a / dummy_lhr_survivors,
        dummy_lhr_survivors,
        dummy_lhr_all,
        all_parked,
        parked,
        out: fl
            .iter()
            .filter(|f| f.alive && f.out)
            .map(|f| f.id)
            .collect(),
        check: FlightCheck {
            min_separation: rep.min_separation,
            min_obstacle_clearance: rep.min_obstacle_clearance,
            max_speed: rep.max_speed,
            max_acceleration: rep.max_acceleration,
            tolerance: tol,
            holds,
        },
    })
}
