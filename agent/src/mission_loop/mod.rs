//! Algorithm 4: the integrated loop over a moving horizon, for a whole mission in the
//! in-process driver.
//!
//! **Rounds and pipelining (Sec. 8.2).** Round r decides for the window that starts at
//! t_r = r·Δ_replan: coalition formation and position allocation ([`crate::allocate`]) on the
//! agents' states predicted at t_r, then Algorithm 3 ([`crate::planner::agent`], one state
//! machine per agent, driven by [`crate::sim`]) from those states to t_f. As in the paper
//! the first round is done before t = 0, and round r + 1 is computed while window r is
//! flown, from the states the current plans predict at t_{r+1}. Agents follow their plans
//! exactly (the exact discretisation of Eq. 51), so predicted and flown states agree; in
//! lockstep the computing time does not advance the mission clock.
//!
//! **Drivers.** The loop owns mission time, flight, failures and the results; a
//! [`Decider`] decides each round: [`InProcess`] hands every live agent's
//! [`crate::round::AgentLife`] the round's order and runs them in one [`crate::sim::run`];
//! the orchestrator's deployment publishes the order to the agent processes, which run the
//! same machine and report. Each report's start
//! state is checked against the loop's flight, bit for bit. An agent a driver loses while
//! it decides a round (its process died, froze or was cut off: not a scheduled failure) is
//! **out**: the round restarts without it (epoch + 1 per lost agent), but it stays in the
//! airspace and in every check, flying its plan in force continued at every window's start
//! (its safe part, then hovering), and every later round's order carries that plan so that
//! members keep clear of it ([`crate::planner`], case (j)). (From flight records only, a
//! member whose decision of a round no record holds, though the others decided it with
//! it, leaves the airspace and the checks at that window instead: [`Decisions::vanished`].)
//! When the driver has its process
//! again ([`Decider::back`]) it is a member from the next round on, from where that plan
//! took it (event `rejoined`); still out at t_f, it is listed in the outcome's `out`. With a real-time
//! clock an agent whose plan has not settled when its window begins flies its latest iterate
//! (event `cut`, [`crate::round::life`]): its report's plan is what it flies.
//!
//! **Failures.** At a scheduled failure time the chosen agents stop and leave the network:
//! they are removed from the airspace and from every later check (they are no obstacle).
//! The survivors notice at once (Sec. 8.2: "shortly"); the round in flight for the next
//! window was computed with the failed agents, so it is restarted (epoch + 1) with the
//! survivors, from the same predicted states. Until that window starts the survivors fly the
//! plans they have; those kept r_col from everyone, the failed included.
//!
//! **Resources.** An agent's k^A falls with the distance it flew (the straight segments
//! between its 1 s samples, f_c of Sec. 8.1); each round's abstraction uses the predicted
//! k^A at the window's start.
//!
//! **Keep or adopt.** Every round runs coalition formation, but the max-min game has many
//! near-ties, so on slowly changing states it returns a different, barely better partition
//! each time and agents would be shuffled between tasks and positions all mission long
//! (measured on jamming-50: 26–37 of 50 goals changed every round). The agents therefore
//! adopt the new partition only when the set of live agents changed, the partition in
//! force no longer satisfies every task (min RSI < 1), or the new one raises the minimum
//! RSI by more than ε_CF (relative); otherwise they keep their coalitions and positions.
//! A task whose members did not change keeps its positions, except once its members are
//! near (Assumption 6 fails): then the exact assignment from where they are replaces the
//! kept one when it is better by Eq. 1's true weights (it shortens the remaining paths and
//! untangles approaches into the ring) — but not in the last round, whose horizon reaches
//! t_f: there is no later round to mend a swap of neighbouring positions, and such swaps
//! made pairs cross within metres of their goals. Every agent evaluates the same
//! rule on the same instance, so the choice stays decentralised (the paper allows the
//! allocation modules a longer cycle than path planning, Sec. 7).
//!
//! An adopted partition is untangled first ([`crate::round::rules::untangle_coalitions`]):
//! members of two tasks swap when that shortens their flows and keeps every task's RSI
//! within 0.5 % of the partition's minimum.
//!
//! **Void agents** (the void coalition S_0) hold their position: their goal is where they are
//! at the window's start, at rest. They still plan, and are avoided, like everyone.
//!
//! **Fallbacks**: an agent whose solve fails or breaks its corridor keeps its current plan
//! (Alg. 3, lines 7–12; counted in each round's `planning.rejected` and `errors`), which is
//! safe by construction ([`crate::planner`]); an agent that cannot reach its goal by t_f
//! still flies a safe plan and is reported not parked, with the reason.

mod assess;
mod in_process;
pub mod results;
mod rounds;

use std::time::Instant;

use protocol::control::{OutPlan, Rejoin, RoundReport};
use protocol::AgentId;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub use self::in_process::InProcess;
pub use self::results::*;
use crate::geometry::{ObstacleMap, Vec2};
use crate::mission::Scenario;
use crate::planner::grid::Grid;
use crate::planner::plan::{carry, fly_step, Plan};
pub use crate::round::Assigned;
use crate::round::{AllocError, Own};

/// How to run a mission in process: as a round ([`crate::allocate::Options`]).
pub use crate::allocate::Options;

/// Tolerance of the acceptance checks (m, m/s, m/s²).
pub const TOLERANCE: f64 = 1e-3;

/// Why a mission stopped before t_f.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MissionError {
    #[error("round {round} (t = {t} s): {source}")]
    Alloc {
        round: u32,
        t: f64,
        source: AllocError,
    },
    #[error("agent {agent} cannot be flown (round {round}, t = {t} s): {reason}")]
    Unflyable {
        agent: AgentId,
        round: u32,
        t: f64,
        reason: String,
    },
    #[error("round {round} (t = {t} s), agent {agent}: {reason}")]
    Agent {
        agent: AgentId,
        round: u32,
        t: f64,
        reason: String,
    },
    #[error("horizon.replan_every = {0} s is not a whole number of dt_inner steps")]
    Grid(f64),
    #[error(
        "every agent was lost by round {round} (t = {t} s): nobody is left to fly the mission"
    )]
    AllLost { round: u32, t: f64 },
    /// The driver of the rounds failed (processes, network).
    #[error("{0}")]
    Driver(String),
}

/// A live agent as the mission clock knows it at a window's start: the state its
/// [`crate::round::RoundAgent`] starts from.
pub type LiveAgent = Own;

/// One round to decide: live agents sorted by id.
#[derive(Debug, Clone, Copy)]
pub struct RoundCall<'a> {
    pub index: u32,
    pub epoch: u32,
    /// Window start, and the mission time at which the round is computed.
    pub t: f64,
    pub computed_at: f64,
    pub live: &'a [LiveAgent],
    /// Agents out of the round that may still be flying (lost by the driver, not failed),
    /// with the plans they fly on this round's grid.
    pub out: &'a [OutAgent],
    /// Agents taken back in this round, with the round whose plan each flew since.
    pub rejoined: &'a [Rejoin],
}

/// An agent out of the rounds (lost by the driver, not failed) and the plan it flies: its
/// last plan in force, continued at every window's start (its safe part, then hovering).
#[derive(Debug, Clone, PartialEq)]
pub struct OutAgent {
    pub id: AgentId,
    pub plan: Plan,
}

impl RoundCall<'_> {
    /// The order's `out`: the out agents' plans as safe states on the round's grid.
    pub fn out_plans(&self, s: &Scenario) -> Vec<OutPlan> {
        let g = Grid::for_scenario(s, self.t);
        self.out
            .iter()
            .map(|o| {
                let (p, v) = o.plan.safe_states(&g);
                OutPlan { agent: o.id, p, v }
            })
            .collect()
    }
}

/// What a driver returns for a round: every live agent's report (sorted by id).
#[derive(Debug, Clone, PartialEq)]
pub struct Decisions {
    pub reports: Vec<RoundReport>,
    /// Wall time of the round in the driver, ms.
    pub wall_ms: f64,
    /// With a real-time clock: how many mission seconds after the window's start the last
    /// report came (the plan missed its deadline, Assumption 9).
    pub late_s: Option<f64>,
    /// Members the driver lost during the round without a scheduled failure (their
    /// processes died): the round is restarted without them and `reports` is ignored.
    pub lost: Vec<AgentId>,
    /// Agents whose tokens went and came back within the grace since the last decision
    /// (a link that blinked: not a failure), with how long each was away, s.
    pub blinked: Vec<(AgentId, f64)>,
    /// The epoch the reports were decided in, when it is not the call's: rounds the agents
    /// announced to themselves, the ground station gone, after dropping members themselves
    /// (an epoch of their own, `crate::round::life`).
    pub epoch: Option<u32>,
    /// Members whose report of the round nobody holds though the others decided it with
    /// them (flight records only: a process killed after the ground station died, before
    /// its record held the round; the others dropped it from the next round on). What they
    /// flew from the window's start is in no record: they leave the airspace and the checks
    /// there (event `lost`; their tracks' `unrecorded_from`). `reports` holds the others'.
    pub vanished: Vec<AgentId>,
}

/// Runs the rounds of a mission: the in-process simulator ([`InProcess`]) or agent
/// processes (the orchestrator's lockstep clock). The mission loop owns time, flight,
/// failures and the results; the driver only decides rounds.
pub trait Decider {
    /// Decides one round; every agent of `call.live` must report.
    fn decide(&mut self, s: &Scenario, call: &RoundCall) -> Result<Decisions, MissionError>;
    /// The scheduled failure of `agents` at mission time `t`: they stop and leave.
    fn fail(&mut self, _agents: &[AgentId], _t: f64) -> Result<(), MissionError> {
        Ok(())
    }
    /// Which of the agents `out` of the rounds (lost, not failed) can be taken back into
    /// the round for the window from `t`, computed at mission time `at` (their processes
    /// are there again; a driver on the real-time clock takes in what it hears until then).
    fn back(&mut self, _out: &[AgentId], _t: f64, _at: f64) -> Vec<AgentId> {
        Vec::new()
    }
}

struct Flyer {
    idx: usize,
    id: AgentId,
    alive: bool,
    /// Lost by the driver (not failed): it flies its plan in force and is no member until
    /// it is taken back.
    out: bool,
    /// The round whose decision its plan in force is.
    flown_round: Option<u32>,
    p: Vec2,
    v: Vec2,
    k_a: f64,
    plan: Option<Plan>,
    assigned: Option<Assigned>,
    /// The last round it planned in: its start (t, p) and the neighbours pressing it at the
    /// end of its planning.
    last_round: Option<(f64, Vec2, Vec<AgentId>)>,
}

const EPS_T: f64 = 1e-6;

/// Runs the whole mission in process (see the module docs).
pub fn run(
    s: &Scenario,
    opts: &Options,
    progress: &mut dyn FnMut(Progress),
) -> Result<(Results, Timings), MissionError> {
    run_with(s, &mut InProcess::new(opts.clone()), TOLERANCE, progress)
}

/// Runs the whole mission with the rounds decided by `decider` (see the module docs).
pub fn run_with(
    s: &Scenario,
    decider: &mut dyn Decider,
    tolerance: f64,
    progress: &mut dyn FnMut(Progress),
) -> Result<(Results, Timings), MissionError> {
    run_recorded(s, decider, tolerance, progress).map_err(|stopped| stopped.error)
}

/// [`run_with`], and when the mission ends early, what it had flown until then.
pub fn run_recorded(
    s: &Scenario,
    decider: &mut dyn Decider,
    tolerance: f64,
    progress: &mut dyn FnMut(Progress),
) -> Result<(Results, Timings), Stopped> {
    let wall = Instant::now();
    let h = s.horizon;
    let dt = h.dt_inner;
    let per_window = (h.replan_every / dt).round();
    if (per_window * dt - h.replan_every).abs() > 1e-9 || per_window < 1.0 {
        let nothing = Flown {
            tracks: &[],
            rounds: &[],
            series: &[],
            events: &[],
        };
        return Err(Stopped::new(
            s,
            MissionError::Grid(h.replan_every),
            0.0,
            dt,
            nothing,
        ));
    }
    let map = ObstacleMap::new(&s.circles());
    let req = s.requirements();
    let n_rounds = (h.t_f / h.replan_every - EPS_T).ceil().max(1.0) as u32;

    let mut fl = flyers(s);
    let mut rec = assess::Recorder::new(s);
    let mut rounds = Vec::new();
    let mut round_times = Vec::new();
    let mut events = Vec::new();
    let mut failures: Vec<(f64, usize)> = s
        .failures
        .iter()
        .enumerate()
        .map(|(k, f)| (f.at, k))
        .collect();
    failures.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut next_failure = 0;

    let mut t = 0.0;
    let mut index = 0u32;
    // An error ends the mission with what it had flown.
    macro_rules! ended {
        ($error:expr) => {{
            let flown = Flown {
                tracks: &rec.tracks,
                rounds: &rounds,
                series: &rec.series,
                events: &events,
            };
            return Err(Stopped::new(s, $error, t, dt, flown));
        }};
    }
    macro_rules! attempt {
        ($e:expr) => {
            match $e {
                Ok(v) => v,
                Err(e) => ended!(e),
            }
        };
    }
    // Round 0 is computed before t = 0; round r + 1 while window r is flown, or again at
    // the failure that restarted it.
    let (mut epoch, mut computed_at) = (0, 0.0);
    loop {
        // The round for the window from t, from the previous plans on its grid.
        let g = Grid::for_scenario(s, t);
        for f in fl.iter_mut().filter(|f| f.alive) {
            f.plan = f.plan.as_ref().and_then(|p| carry(s, p, &g));
        }
        // Agents out of the rounds whose processes are there again are taken back, from
        // where their flight took them.
        let out_ids: Vec<AgentId> = fl
            .iter()
            .filter(|f| f.alive && f.out)
            .map(|f| f.id)
            .collect();
        let mut rejoined = Vec::new();
        if !out_ids.is_empty() {
            for id in decider.back(&out_ids, t, computed_at) {
                let Some(f) = fl.iter_mut().find(|f| f.alive && f.out && f.id == id) else {
                    continue;
                };
                f.out = false;
                let since = f.flown_round;
                rejoined.push(Rejoin { agent: id, since });
                let flown = match since {
                    Some(r) => format!("round {r}'s plan"),
                    None => "braking from its start".into(),
                };
                events.push(Event {
                    t,
                    agent: Some(id),
                    kind: EventKind::Rejoined,
                    detail: format!(
                        "agent {id} was taken back into round {index}, from where {flown} took it"
                    ),
                });
            }
            rejoined.sort_by_key(|r| r.agent);
        }
        // Decide the round; an agent the driver lost meanwhile (not scheduled) is out: it
        // flies on with the plan it had, the others keep clear of it, and the round restarts
        // (epoch + 1) without it.
        let (live, out, decisions) = loop {
            let live = live_agents(&fl);
            if live.is_empty() {
                ended!(MissionError::AllLost { round: index, t });
            }
            let out = out_agents(&fl);
            rejoined.retain(|r| live.iter().any(|a| a.id == r.agent));
            let call = RoundCall {
                index,
                epoch,
                t,
                computed_at,
                live: &live,
                out: &out,
                rejoined: &rejoined,
            };
            let d = attempt!(decider.decide(s, &call));
            for &(agent, away_s) in &d.blinked {
                events.push(Event {
                    t,
                    agent: Some(agent),
                    kind: EventKind::LinkLost,
                    detail: format!(
                        "agent {agent}'s token went for {away_s:.2} s while round {index} was decided and came back within the grace: a link that blinked, not a failure"
                    ),
                });
            }
            if d.lost.is_empty() {
                break (live, out, d);
            }
            for id in &d.lost {
                if let Some(i) = fl.iter().position(|f| f.alive && !f.out && f.id == *id) {
                    fl[i].out = true;
                    // Lost before its first plan: it brakes to rest where it is (the start
                    // plan every member planned its first round against).
                    if fl[i].plan.is_none() {
                        let f = &fl[i];
                        fl[i].plan = Plan::brake(&g, f.p, f.v, s.dynamics.u_max);
                    }
                    events.push(Event {
                        t,
                        agent: Some(*id),
                        kind: EventKind::Lost,
                        detail: format!(
                            "agent {id} was lost while round {index} was decided (not a scheduled failure): the round restarted without it; it flies on with the plan it had (the others keep clear of it) until it is taken back"
                        ),
                    });
                }
            }
            // One epoch per lost agent.
            epoch += d.lost.len() as u32;
        };
        // Members whose decision of the round is in no record (flight records only) leave
        // at the window's start, after its first sample.
        let mut vanishing = Vec::new();
        for id in &decisions.vanished {
            if let Some(i) = fl.iter().position(|f| f.alive && !f.out && f.id == *id) {
                vanishing.push(i);
                events.push(Event {
                    t,
                    agent: Some(*id),
                    kind: EventKind::Lost,
                    detail: format!(
                        "agent {id} was lost while round {index} was decided: the others decided the round with it, but no record holds its decision (its process died before it wrote it), so what it flew from t = {t} s is in no record: it leaves the airspace and the checks there (the others planned the round against its iterates and dropped it from the next round on)"
                    ),
                });
            }
        }
        let live: Vec<LiveAgent> = live
            .into_iter()
            .filter(|a| !decisions.vanished.contains(&a.id))
            .collect();
        if live.is_empty() {
            ended!(MissionError::AllLost { round: index, t });
        }
        let call = RoundCall {
            index,
            epoch: decisions.epoch.unwrap_or(epoch),
            t,
            computed_at,
            live: &live,
            out: &out,
            rejoined: &rejoined,
        };
        if let Some(late) = decisions.late_s {
            events.push(Event {
                t,
                agent: None,
                kind: EventKind::DeadlineMissed,
                detail: format!(
                    "the round for the window from t = {t} s was decided {late:.2} s of mission time after the window began (Assumption 9)"
                ),
            });
        }
        let (record, times, plans) = attempt!(rounds::assemble(
            s,
            &map,
            &call,
            &decisions,
            tolerance,
            &mut events
        ));
        // Each report's plan is what its agent flies (a cut one its latest iterate).
        for ((a, plan), r) in record.assignment.iter().zip(plans).zip(&decisions.reports) {
            if let Some(f) = fl.iter_mut().find(|f| f.id == a.agent) {
                f.assigned = Some(a.clone());
                f.last_round = Some((t, f.p, r.planning.pressed_by.clone()));
                f.plan = Some(plan);
                f.flown_round = Some(index);
            }
        }
        progress(Progress {
            round: index,
            rounds: n_rounds,
            t,
            live: record.members.len(),
            min_rsi: record.min_rsi,
        });
        rounds.push(record);
        round_times.push(times);

        let t_next = (t + h.replan_every).min(h.t_f);
        let last_window = t_next >= h.t_f - EPS_T;
        // Fly the window sample by sample.
        let mut failed_in_window: Option<f64> = None;
        let mut k = 0usize;
        loop {
            let now = t + k as f64 * dt;
            let at_end = now >= t_next - EPS_T;
            // Record the sample at `now` (the window's end belongs to the next window,
            // except at t_f).
            if !at_end || last_window {
                rec.sample(s, &map, &fl, now, k);
            }
            for i in vanishing.drain(..) {
                fl[i].alive = false;
                rec.tracks[i].unrecorded_from = Some(now);
            }
            // Failures at or before `now` take effect after its sample.
            while next_failure < failures.len() && failures[next_failure].0 <= now + EPS_T {
                let spec = &s.failures[failures[next_failure].1];
                let chosen = choose_failed(s, spec, &fl, failures[next_failure].1);
                for &i in &chosen {
                    fl[i].alive = false;
                    rec.tracks[i].failed_at = Some(spec.at);
                    events.push(Event {
                        t: spec.at,
                        agent: Some(fl[i].id),
                        kind: EventKind::Failure,
                        detail: format!(
                            "agent {} stopped and left the network (scheduled failure {})",
                            fl[i].id, failures[next_failure].1
                        ),
                    });
                }
                if !chosen.is_empty() {
                    let ids: Vec<AgentId> = chosen.iter().map(|&i| fl[i].id).collect();
                    attempt!(decider.fail(&ids, spec.at));
                    failed_in_window = Some(spec.at);
                }
                next_failure += 1;
            }
            if at_end {
                break;
            }
            // Advance every live agent one step along its plan.
            for f in fl.iter_mut().filter(|f| f.alive) {
                let plan = f.plan.as_ref().expect("live agents have plans");
                fly_step(s, &mut f.p, &mut f.v, &mut f.k_a, plan, k);
            }
            k += 1;
        }
        if last_window {
            break;
        }
        (epoch, computed_at) = match failed_in_window {
            Some(at) => (1, at),
            None => (0, t),
        };
        index += 1;
        t = t_next;
    }

    let outcome = attempt!(assess::assess(
        s,
        tolerance,
        &map,
        &fl,
        &rec.tracks,
        &rec.series
    ));
    let results = Results {
        schema: RESULTS_SCHEMA,
        scenario: s.name.clone(),
        mission_id: format!("{:016x}", s.mission_id()),
        seed: s.seed,
        t_f: h.t_f,
        dt_sample: dt,
        replan_every: h.replan_every,
        r_col: s.dynamics.r_col,
        v_max: s.dynamics.v_max,
        u_max: s.dynamics.u_max,
        tasks: s
            .tasks
            .iter()
            .enumerate()
            .map(|(j, t)| TaskInfo {
                name: t.name.clone(),
                center: t.center,
                requirement: req[j],
                d_min: s.model.d_min,
                positions: s.positions(j),
            })
            .collect(),
        obstacles: s
            .circles()
            .iter()
            .map(|c| ObstacleInfo {
                center: c.center,
                radius: c.radius,
            })
            .collect(),
        agents: rec.tracks,
        rounds,
        series: rec.series,
        events,
        outcome,
    };
    let timings = Timings {
        schema: TIMINGS_SCHEMA,
        scenario: s.name.clone(),
        rounds: round_times,
        mission_wall_ms: wall.elapsed().as_secs_f64() * 1e3,
    };
    Ok((results, timings))
}

/// The agents out of the rounds, sorted by id, with the plans they fly (on the round's
/// grid).
fn out_agents(fl: &[Flyer]) -> Vec<OutAgent> {
    let mut out: Vec<OutAgent> = fl
        .iter()
        .filter(|f| f.alive && f.out)
        .filter_map(|f| {
            Some(OutAgent {
                id: f.id,
                plan: f.plan.clone()?,
            })
        })
        .collect();
    out.sort_by_key(|o| o.id);
    out
}

/// The live agents, sorted by id, as a round sees them.
fn live_agents(fl: &[Flyer]) -> Vec<LiveAgent> {
    let mut live: Vec<&Flyer> = fl.iter().filter(|f| f.alive && !f.out).collect();
    live.sort_by_key(|f| f.id);
    live.iter()
        .map(|f| LiveAgent {
            id: f.id,
            p: f.p,
            v: f.v,
            k_a: f.k_a,
            previous: f.plan.clone(),
        })
        .collect()
}

fn flyers(s: &Scenario) -> Vec<Flyer> {
    s.agents
        .iter()
        .enumerate()
        .map(|(idx, a)| Flyer {
            idx,
            id: a.id,
            alive: true,
            out: false,
            flown_round: None,
            p: a.position,
            v: a.velocity,
            k_a: a.k_a,
            plan: None,
            assigned: None,
            last_round: None,
        })
        .collect()
}

/// Only the first round (before t = 0): allocation and path planning from the start state,
/// for benchmarks.
pub fn first_round(
    s: &Scenario,
    opts: &Options,
) -> Result<(RoundRecord, RoundTimes), MissionError> {
    let map = ObstacleMap::new(&s.circles());
    let live = live_agents(&flyers(s));
    let call = RoundCall {
        index: 0,
        epoch: 0,
        t: 0.0,
        computed_at: 0.0,
        live: &live,
        out: &[],
        rejoined: &[],
    };
    let d = InProcess::new(opts.clone()).decide(s, &call)?;
    let (rec, times, _) = rounds::assemble(s, &map, &call, &d, TOLERANCE, &mut Vec::new())?;
    Ok((rec, times))
}

/// The agents a scheduled failure stops: the listed ones, or `fraction` (rounded, at least
/// one) of the live agents assigned to the named task, chosen with the scenario seed. Agents
/// out of the rounds are not among them: the clock cannot reach them (a cut-off agent would
/// not hear the command), so it keeps them in the airspace and out.
fn choose_failed(
    s: &Scenario,
    spec: &crate::mission::scenario::FailureSpec,
    fl: &[Flyer],
    k: usize,
) -> Vec<usize> {
    let mut out: Vec<usize> = fl
        .iter()
        .enumerate()
        .filter(|(_, f)| f.alive && !f.out && spec.agents.contains(&f.id))
        .map(|(i, _)| i)
        .collect();
    if let (Some(name), Some(frac)) = (&spec.task, spec.fraction) {
        if let Some(j) = s.tasks.iter().position(|t| &t.name == name) {
            let mut pool: Vec<usize> = fl
                .iter()
                .enumerate()
                .filter(|(_, f)| {
                    f.alive && !f.out && f.assigned.as_ref().and_then(|a| a.task) == Some(j)
                })
                .map(|(i, _)| i)
                .collect();
            let count = ((frac * pool.len() as f64).round() as usize)
                .max(usize::from(frac > 0.0))
                .min(pool.len());
            let mut rng = ChaCha8Rng::seed_from_u64(s.seed ^ 0xfa11_0000 ^ k as u64);
            pool.shuffle(&mut rng);
            out.extend(pool.into_iter().take(count));
        }
    }
    out.sort_unstable();
    out.dedup();
    out
}
