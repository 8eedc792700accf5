//! [`InProcess`]: the in-process driver of the rounds. Every agent lives as the same
//! [`AgentLife`] an agent process runs; this driver plays the clock (it hands every live
//! agent the round's order, as the orchestrator publishes it) and the network (one
//! [`crate::sim::run`] per round delivers their frames).

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

use protocol::control::Control;
use protocol::AgentId;

use super::{Decider, Decisions, MissionError, Options, RoundCall};
use crate::geometry::{ObstacleMap, Vec2};
use crate::mission::Scenario;
use crate::node::Micros;
use crate::round::{self, AgentLife, Event, Input};
use crate::sim;

/// Frames of later rounds an agent keeps; in process no round overtakes another, so this
/// only bounds what a fault could pile up.
const STASH_CAP: usize = 65_536;

/// The in-process driver of the rounds (see the module docs). Each agent's life, and so
/// what it carries from round to round, lasts until it fails.
pub struct InProcess {
    pub opts: Options,
    lives: BTreeMap<AgentId, AgentLife>,
    world: Option<(Arc<Scenario>, Arc<ObstacleMap>)>,
}

impl InProcess {
    pub fn new(opts: Options) -> InProcess {
        InProcess {
            opts,
            lives: BTreeMap::new(),
            world: None,
        }
    }

    fn life(&mut self, s: &Scenario, id: AgentId) -> Result<AgentLife, String> {
        if let Some(l) = self.lives.remove(&id) {
            return Ok(l);
        }
        let (scenario, map) = self
            .world
            .get_or_insert_with(|| {
                (
                    Arc::new(s.clone()),
                    Arc::new(ObstacleMap::new(&s.circles())),
                )
            })
            .clone();
        let mut life = AgentLife::new(scenario, map, self.opts.round.clone(), id, STASH_CAP)?;
        // Every agent's life runs here: one line per agent per lost member would bury the
        // progress.
        life.log_losses = false;
        Ok(life)
    }
}

impl Decider for InProcess {
    fn decide(&mut self, s: &Scenario, call: &RoundCall) -> Result<Decisions, MissionError> {
        let wall = Instant::now();
        let ids: Vec<AgentId> = call.live.iter().map(|a| a.id).collect();
        let n = ids.len();
        let pts: Vec<Vec2> = call.live.iter().map(|a| a.p).collect();
        let topo = self.opts.mission_topology(s, &pts);
        let agent_error = |agent: AgentId, reason: String| MissionError::Agent {
            agent,
            round: call.index,
            t: call.t,
            reason,
        };
        // The clock's order, as the orchestrator publishes it.
        let order = Control::Round {
            mission: self.opts.net.mission,
            round: call.index,
            epoch: call.epoch,
            t: call.t,
            members: ids.clone(),
            deadline_in_s: None,
            time_scale: None,
            out: call.out_plans(s),
            rejoined: call.rejoined.to_vec(),
        };
        // All agents of this process derive equal coalition tables: share them (memory only).
        let cache = crate::coalition::TableCache::default();
        let mut lives = Vec::with_capacity(n);
        let mut costs_ns = Vec::with_capacity(n);
        for (k, &id) in ids.iter().enumerate() {
            let mut life = self.life(s, id).map_err(|e| agent_error(id, e))?;
            life.reaches_all = topo.out_degree(n, k) + 1 == n;
            life.table_cache = Some(cache.clone());
            let t0 = Instant::now();
            life.handle(Micros::ZERO, Input::Control(order.clone()));
            costs_ns.push(t0.elapsed().as_nanos() as u64);
            if let Some(Event::Failed { reason, .. }) = life.poll_event() {
                return Err(agent_error(id, reason));
            }
            lives.push(life);
        }
        let mut net = self.opts.net.clone();
        net.seed ^= u64::from(call.index) << 32 | u64::from(call.epoch);
        let report = sim::run(
            &mut lives,
            &topo,
            &net,
            self.opts.limit_us,
            self.opts.max_events,
        );
        let mut reports = Vec::with_capacity(n);
        for (k, life) in lives.iter_mut().enumerate() {
            let id = life.id();
            match life.poll_event() {
                Some(Event::Decided(_)) => {}
                Some(Event::Failed { reason, .. }) => return Err(agent_error(id, reason)),
                Some(Event::Exit(why) | Event::Stranded(why)) => return Err(agent_error(id, why)),
                // Only without an orchestrator, which the simulator never loses.
                Some(Event::PlanDropped { .. }) => {
                    return Err(agent_error(id, "went on without the clock".into()))
                }
                // The simulator fails agents by their tokens, never by command.
                Some(Event::FailureHeard { .. }) => {
                    return Err(agent_error(id, "heard a failure command".into()))
                }
                None => {
                    let stage = match life.settled() {
                        None => "coalition formation",
                        Some(_) => "path planning",
                    };
                    return Err(agent_error(
                        id,
                        format!("{stage} did not finish within the simulator's limits"),
                    ));
                }
            }
            let times = round::stage_times(costs_ns[k], &report.stage_ns[k]);
            let r = life
                .report(times, 0)
                .ok_or_else(|| agent_error(id, "the round ended without a report".into()))?;
            reports.push(r);
        }
        for life in lives {
            self.lives.insert(life.id(), life);
        }
        Ok(Decisions {
            blinked: Vec::new(),
            epoch: None,
            vanished: Vec::new(),
            reports,
            wall_ms: wall.elapsed().as_secs_f64() * 1e3,
            late_s: None,
            lost: Vec::new(),
        })
    }

    /// The failed agents' lives end; the others see their tokens go.
    fn fail(&mut self, agents: &[AgentId], _t: f64) -> Result<(), MissionError> {
        for id in agents {
            self.lives.remove(id);
        }
        for life in self.lives.values_mut() {
            for &id in agents {
                life.handle(Micros::ZERO, Input::TokenGone(id));
            }
        }
        Ok(())
    }
}
