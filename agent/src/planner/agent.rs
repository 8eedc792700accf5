//! Algorithm 3 for one agent as a sans-IO state machine: nominal trajectories in, nominal
//! trajectories out.
//!
//! The agent is built with the round's inputs (its start state and goal, the round's grid
//! and the start positions of the live members, which tell its neighbours within R_comm).
//! It computes its iteration 0 at once and broadcasts it with its rank
//! ([`super::swarm::rank`]); once every neighbour's rank came (in any of its messages) it
//! keeps K_i: the neighbours with a lower precedence key (Assumption 8 with the
//! time-critical agents first, [`super::swarm::Key`]). After that, iteration k runs as soon
//! as every member of K_i has
//! published its iteration k, or stopped at an iteration ≤ k ([`super::swarm`] explains the
//! order and the stopping test). Each iteration's nominal (the horizon's positions) is
//! broadcast as a [`Nominal`] message tagged with the round, so the outcome does not depend
//! on the delivery order and equals the sequential reference [`super::swarm::plan_swarm`].
//!
//! Messages of another round, from agents that are not members, or of the wrong length are
//! counted and dropped; iterations already consumed are ignored. With a retransmission
//! interval the agent re-sends its latest nominal on a timer (for lossy links), and the
//! iteration each less important
//! neighbour needs next when that is an earlier one (it learns their progress from their
//! own messages): a neighbour that missed iteration k cannot use a later one without
//! changing the outcome. Over a reliable transport it sends each once.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use protocol::{AgentId, Body, Nominal, RoundTag};

use super::grid::Grid;
use super::swarm::{self, AgentInput, AgentOutcome, Settings};
use crate::geometry::{ObstacleMap, Vec2};

/// A live member as every agent sees it at the round's start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Member {
    pub id: AgentId,
    pub importance: u32,
    pub p0: Vec2,
}

/// What one neighbour has published in this round.
#[derive(Debug, Default)]
struct Peer {
    /// Its rank ([`swarm::rank`]), once one of its messages came.
    rank: Option<i64>,
    /// Nominals by iteration, not yet consumed.
    iters: BTreeMap<u32, Arc<Nominal>>,
    /// The iteration it stopped at, once known, with that nominal.
    last: Option<Arc<Nominal>>,
}

impl Peer {
    /// The nominal to use for iteration k, if available.
    fn for_iter(&self, k: u32) -> Option<&Arc<Nominal>> {
        match &self.last {
            Some(l) if l.iter <= k => Some(l),
            _ => self.iters.get(&k),
        }
    }
}

/// Counters of one agent's round.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    pub sent: u64,
    pub received: u64,
    /// Messages of another round, from non-members, malformed, or stale.
    pub dropped: u64,
}

pub struct PlannerAgent {
    id: AgentId,
    tag: RoundTag,
    grid: Arc<Grid>,
    map: Arc<ObstacleMap>,
    input: AgentInput,
    settings: Settings,
    mission: protocol::MissionId,
    members: Vec<AgentId>,
    /// Its own precedence in the round.
    key: swarm::Key,
    /// Importance and start position of every member within R_comm.
    near: BTreeMap<AgentId, (u32, Vec2)>,
    /// The neighbours within R_comm until every rank is known, then K_i (the more
    /// important ones).
    higher: BTreeMap<AgentId, Peer>,
    /// Whether `higher` is K_i yet.
    resolved: bool,
    /// Every nominal it published, by iteration (the last one is the latest); with
    /// retransmission, the latest iteration (and whether it was the last) each neighbour
    /// within R_comm published.
    history: Vec<Arc<Nominal>>,
    progress: BTreeMap<AgentId, (u32, bool)>,
    out: AgentOutcome,
    track: swarm::Track,
    done: bool,
    outbox: VecDeque<Body>,
    retransmit_us: Option<u64>,
    next_retransmit: Option<u64>,
    stats: Stats,
}

impl PlannerAgent {
    /// Builds the agent and runs its iteration 0 (and every iteration that needs no
    /// message). `members` holds every live member (including this one). When iteration 0
    /// has no plan (the goal is out of reach) the agent stops at once with the error in its
    /// outcome.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        id: AgentId,
        tag: RoundTag,
        mission: protocol::MissionId,
        grid: Arc<Grid>,
        map: Arc<ObstacleMap>,
        input: AgentInput,
        members: &[Member],
        settings: Settings,
        retransmit_us: Option<u64>,
    ) -> PlannerAgent {
        // K_i needs every neighbour's rank: until their first messages came, every member
        // within R_comm is a candidate.
        let near: Vec<&Member> = members
            .iter()
            .filter(|m| m.id != id && crate::geometry::dist(m.p0, input.p0) <= settings.r_comm)
            .collect();
        let higher = near.iter().map(|m| (m.id, Peer::default())).collect();
        let near = near.iter().map(|m| (m.id, (m.importance, m.p0))).collect();
        let out = swarm::iteration_zero(&grid, &map, &input, &settings);
        let key = (
            swarm::rank(&grid, &out.nominal, &settings),
            input.importance,
            id,
        );
        let done = out.error.is_some();
        let mut a = PlannerAgent {
            id,
            tag,
            grid,
            map,
            input,
            settings,
            mission,
            members: members.iter().map(|m| m.id).collect(),
            key,
            near,
            higher,
            resolved: false,
            history: Vec::new(),
            progress: BTreeMap::new(),
            out,
            track: swarm::Track::default(),
            done,
            outbox: VecDeque::new(),
            retransmit_us,
            next_retransmit: None,
            stats: Stats::default(),
        };
        // Iteration 0 tells the neighbours its rank (iteration k uses the neighbours'
        // iteration k); without a plan of its own it is the nominal it keeps, as its last.
        a.publish();
        a.advance();
        a
    }

    pub fn id(&self) -> AgentId {
        self.id
    }

    /// The agent's result, once it stopped.
    pub fn outcome(&self) -> Option<&AgentOutcome> {
        self.done.then_some(&self.out)
    }

    pub fn stats(&self) -> Stats {
        self.stats
    }

    /// The more important neighbours it avoids (K_i).
    /// Empty until every neighbour's rank is known.
    pub fn neighbours(&self) -> impl Iterator<Item = AgentId> + '_ {
        self.higher.keys().copied().filter(|_| self.resolved)
    }

    fn publish(&mut self) {
        let inner = self.grid.inner;
        let msg = Arc::new(Nominal {
            tag: self.tag,
            iter: self.out.iters,
            last: self.done,
            rank: self.key.0,
            positions: self.out.nominal[..=inner].to_vec(),
        });
        self.history.push(msg.clone());
        self.outbox.push_back(Body::Nominal(msg));
    }

    /// Once every neighbour's rank is known, keeps only the more important ones (K_i).
    fn resolve(&mut self) -> bool {
        if !self.resolved && self.higher.values().all(|p| p.rank.is_some()) {
            let (me, near, r_comm) = ((self.key, self.input.p0), &self.near, self.settings.r_comm);
            self.higher.retain(|id, p| {
                let (importance, p0) = near[id];
                let theirs = (p.rank.expect("known"), importance, *id);
                swarm::is_higher(me, (theirs, p0), r_comm)
            });
            self.resolved = true;
        }
        self.resolved
    }

    /// Runs every iteration whose inputs are there.
    fn advance(&mut self) {
        while !self.done && self.resolve() {
            let k = self.out.iters + 1;
            let ready = self.higher.values().all(|p| p.for_iter(k).is_some());
            if !ready {
                return;
            }
            let others: Vec<Arc<Nominal>> = self
                .higher
                .values()
                .map(|p| p.for_iter(k).expect("ready").clone())
                .collect();
            let views: Vec<&[Vec2]> = others.iter().map(|n| n.positions.as_slice()).collect();
            let all_last = others.iter().all(|n| n.last);
            self.done = swarm::step(
                &self.grid,
                &self.map,
                &self.input,
                &self.settings,
                k,
                &views,
                all_last,
                &mut self.out,
                &mut self.track,
            );
            // Inputs of iteration k are consumed.
            for p in self.higher.values_mut() {
                p.iters.retain(|&i, _| i > k);
            }
            self.publish();
        }
    }

    /// Handles a message received from `from`.
    pub fn handle_message(&mut self, _now: u64, from: AgentId, body: &Body) {
        let Body::Nominal(n) = body else {
            self.stats.dropped += 1;
            return;
        };
        if n.tag != self.tag || !self.members.contains(&from) {
            self.stats.dropped += 1;
            return;
        }
        if n.positions.len() != self.grid.inner + 1 {
            self.stats.dropped += 1;
            return;
        }
        self.stats.received += 1;
        if self.retransmit_us.is_some() && self.near.contains_key(&from) {
            let p = self.progress.entry(from).or_insert((n.iter, n.last));
            if (n.iter, n.last) > *p {
                *p = (n.iter, n.last);
            }
        }
        let Some(peer) = self.higher.get_mut(&from) else {
            // Out of reach or less important: not needed (Assumption 8).
            return;
        };
        peer.rank.get_or_insert(n.rank);
        if n.last {
            if peer.last.is_none() {
                peer.last = Some(n.clone());
            }
        } else if n.iter > self.out.iters {
            peer.iters.insert(n.iter, n.clone());
        } else if self.resolved {
            // Already consumed (a retransmission), or iteration 0 once the ranks are known.
            return;
        }
        self.advance();
    }

    /// Decodes and handles a frame; anything that is not one of ours is counted and dropped.
    pub fn handle_bytes(&mut self, now: u64, bytes: &[u8]) {
        match protocol::decode(bytes, self.mission) {
            Ok(f) => self.handle_message(now, f.from, &f.body),
            Err(_) => self.stats.dropped += 1,
        }
    }

    pub fn handle_timeout(&mut self, now: u64) {
        if let (Some(at), Some(every)) = (self.next_retransmit, self.retransmit_us) {
            if now >= at {
                if let Some(m) = self.history.last() {
                    self.outbox.push_back(Body::Nominal(m.clone()));
                }
                // A less important neighbour at iteration j needs this agent's iteration
                // j + 1 next, which may have been lost while this one went on: re-send
                // those too (the outcome must not depend on what the link dropped).
                let mut needed: Vec<usize> = self
                    .near
                    .keys()
                    .filter(|id| !(self.resolved && self.higher.contains_key(id)))
                    .filter_map(|id| match self.progress.get(id) {
                        Some(&(_, true)) => None,
                        Some(&(j, false)) => Some(j as usize + 1),
                        None => Some(1),
                    })
                    .filter(|&j| j + 1 < self.history.len())
                    .collect();
                needed.sort_unstable();
                needed.dedup();
                for j in needed {
                    self.outbox
                        .push_back(Body::Nominal(self.history[j].clone()));
                }
                self.next_retransmit = Some(now + every);
            }
        }
    }

    pub fn poll_transmit(&mut self, now: u64) -> Option<Body> {
        let m = self.outbox.pop_front()?;
        self.stats.sent += 1;
        if let Some(every) = self.retransmit_us {
            self.next_retransmit = Some(now + every);
        }
        Some(m)
    }

    pub fn poll_timeout(&self) -> Option<u64> {
        self.next_retransmit
    }
}

impl crate::sim::Node for PlannerAgent {
    fn id(&self) -> AgentId {
        self.id
    }
    fn handle_message(&mut self, now: u64, from: AgentId, msg: &Body) {
        PlannerAgent::handle_message(self, now, from, msg)
    }
    fn handle_bytes(&mut self, now: u64, bytes: &[u8]) {
        PlannerAgent::handle_bytes(self, now, bytes)
    }
    fn handle_timeout(&mut self, now: u64) {
        PlannerAgent::handle_timeout(self, now)
    }
    fn poll_transmit(&mut self, now: u64) -> Option<Body> {
        PlannerAgent::poll_transmit(self, now)
    }
    fn poll_timeout(&self) -> Option<u64> {
        PlannerAgent::poll_timeout(self)
    }
    fn is_done(&self) -> bool {
        self.done
    }
}
