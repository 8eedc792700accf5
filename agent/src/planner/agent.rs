//! Algorithm 3 for one agent as a sans-IO state machine: plans in, plans out.
//!
//! The agent is built with the round's inputs (its start plan and goal, the round's grid and
//! the start positions of the live members, which tell its neighbours: those within R_comm).
//! It publishes its iteration 0 (its start plan) at once. Iteration k runs as soon as every
//! neighbour has published its iteration k − 1, or stopped at an earlier one
//! ([`super::swarm`] explains the iteration and the stopping test); each iteration's safe
//! part is broadcast as a [`Nominal`] message tagged with the round. An iteration depends
//! only on the iteration-(k − 1) plans, so the outcome does not depend on the delivery
//! order and equals the sequential reference [`super::reference::plan_swarm`].
//!
//! Agents out of the round that may still be flying ([`protocol::control::OutPlan`]: lost
//! by the clock, not failed) are neighbours that have stopped from the start: their plans
//! come with the round's order, not from their messages, and the agent takes the whole gap
//! of each pair (the planner's case (c)).
//!
//! **Gated rounds** ([`Settings::gated`]: the rounds agents announce to themselves
//! without the ground station). Besides its plans an agent then announces, in a
//! [`protocol::Ready`], the highest iteration it holds of every member neighbour, and it
//! computes iteration k only once every member neighbour announced holding its k − 1. The
//! plans are the same for any delivery order; what a member lost in such a round may be
//! flying is then bounded by what each neighbour holds of it ([`PlannerAgent::ghost`]; the
//! planner's case (k)).
//!
//! Messages of another round, from agents that are not neighbours, of the wrong length or
//! with values that are not finite are counted and dropped; iterations already consumed
//! are ignored. With a retransmission interval the agent re-sends its latest message on a
//! timer (for lossy links), and the iteration each neighbour needs next when that is an
//! earlier one (it learns their progress from their own messages): a neighbour that missed
//! iteration k cannot use a later one without changing the outcome. Over a reliable
//! transport it sends each once.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use protocol::control::OutPlan;
use protocol::{AgentId, Body, Nominal, RoundTag};

use super::convex::HalfPlane;
use super::corridor::{self, Peer};
use super::grid::Grid;
use super::swarm::{self, AgentInput, AgentOutcome, Settings};
use crate::geometry::{dot, ObstacleMap, Vec2};
use crate::node::Micros;

/// A live member as every agent sees it at the round's start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Member {
    pub id: AgentId,
    pub p0: Vec2,
}

/// What one neighbour has published in this round.
#[derive(Debug, Default)]
struct Neighbour {
    /// A member of the round (not an agent out of it, whose plan came with the order).
    member: bool,
    /// The latest iteration it said it holds of each of its member neighbours
    /// ([`protocol::Ready`]; gated rounds).
    ready: Option<u32>,
    /// Its plan of the highest iteration received (its last, once it stopped), kept after
    /// it was consumed: what [`PlannerAgent::ghost`] is built from.
    latest: Option<Arc<Nominal>>,
    /// Its iteration 0 (the plan it flew into the round, continued), once received.
    first: Option<Arc<Nominal>>,
    /// Plans by iteration, not yet consumed.
    iters: BTreeMap<u32, Arc<Nominal>>,
    /// The latest iteration it published (for re-sending what it needs).
    progress: Option<(u32, bool)>,
    /// A digest of every plan taken from it, by (iteration, last): a later one that differs
    /// contradicts it (at most `max_iters` + 2 entries).
    seen: BTreeMap<(u32, bool), u64>,
}

/// A digest of a plan's contents (for telling a retransmission from a contradiction).
fn digest(n: &Nominal) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    (n.iter, n.last, n.quiet).hash(&mut h);
    for x in n
        .goal
        .iter()
        .chain(n.p.iter().flatten())
        .chain(n.v.iter().flatten())
    {
        x.to_bits().hash(&mut h);
    }
    h.finish()
}

impl Neighbour {
    /// Its last plan, once it stopped (the first received: [`Neighbour::latest`] is never
    /// replaced after it).
    fn last(&self) -> Option<&Arc<Nominal>> {
        self.latest.as_ref().filter(|l| l.last)
    }

    /// Its plan to use for iteration k (its iteration k − 1, or its last one if that came
    /// earlier), if known.
    fn for_iter(&self, k: u32) -> Option<&Arc<Nominal>> {
        match self.last() {
            Some(l) if l.iter < k => Some(l),
            _ => self.iters.get(&(k - 1)),
        }
    }
}

/// What a member that left a gated round may be flying, as one of its neighbours knows it
/// ([`PlannerAgent::ghost`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Ghost {
    /// Exactly this plan: its safe states on the round's grid.
    Plan { p: Vec<Vec2>, v: Vec<Vec2> },
    /// A plan beyond one of these sets of half-planes (the pair's planes of (b) against the
    /// neighbour's iteration, or those of (c) against its last plan: either may be what
    /// the lost agent was computed in): every plan of the neighbour that keeps both (within
    /// their tolerances) keeps the invariant's item 2 with it, on every step they are on
    /// (on the other steps the two cannot meet). The neighbour's own plan keeps both.
    Planes {
        pair: Vec<HalfPlane>,
        fixed: Vec<HalfPlane>,
    },
}

/// Counters of one agent's round.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    pub sent: u64,
    pub received: u64,
    /// Messages of another round, from non-neighbours, malformed, or stale.
    pub dropped: u64,
    /// Nominals that contradict one already received from the same neighbour for the same
    /// iteration (a forgery or a fault): the first is kept.
    pub conflicts: u64,
}

pub struct PlannerAgent {
    id: AgentId,
    tag: RoundTag,
    grid: Arc<Grid>,
    map: Arc<ObstacleMap>,
    input: AgentInput,
    settings: Settings,
    mission: protocol::MissionId,
    /// Neighbours within R_comm at the round's start.
    near: BTreeMap<AgentId, Neighbour>,
    /// Every message it published, by iteration.
    history: Vec<Arc<Nominal>>,
    out: AgentOutcome,
    done: bool,
    outbox: VecDeque<Body>,
    retransmit_us: Option<u64>,
    next_retransmit: Option<Micros>,
    stats: Stats,
    /// The highest iteration it announced holding of every member neighbour (gated rounds).
    ready_sent: Option<u32>,
}

/// What every member's planner shares in a round.
#[derive(Debug, Clone)]
pub struct PlanningRound {
    pub tag: RoundTag,
    pub mission: protocol::MissionId,
    pub grid: Arc<Grid>,
    pub map: Arc<ObstacleMap>,
    pub settings: Settings,
    /// Re-send the latest nominal on this period (lossy or late-joining links).
    pub retransmit_us: Option<u64>,
}

impl PlannerAgent {
    /// Builds the agent and publishes its iteration 0. `members` holds every live member
    /// (including this one); `out` the agents out of the round that may still be flying,
    /// with the plans they fly (safe states on this round's grid; plans of the wrong length
    /// are not the round's and are ignored).
    pub fn new(
        round: PlanningRound,
        input: AgentInput,
        members: &[Member],
        out: &[OutPlan],
    ) -> PlannerAgent {
        let mut a = Self::build(round, input, members, out);
        a.publish(false);
        a.advance();
        a.announce_ready();
        a
    }

    /// The agent of [`PlannerAgent::new`] built after its round's deadline: it publishes its
    /// iteration 0 as its last and iterates no more ([`PlannerAgent::cut`]).
    pub fn stopped(
        round: PlanningRound,
        input: AgentInput,
        members: &[Member],
        out: &[OutPlan],
    ) -> PlannerAgent {
        let mut a = Self::build(round, input, members, out);
        if a.done {
            // Parked: its plan is its last anyway.
            a.publish(false);
        } else {
            a.cut();
        }
        a.announce_ready();
        a
    }

    fn build(
        round: PlanningRound,
        input: AgentInput,
        members: &[Member],
        out: &[OutPlan],
    ) -> PlannerAgent {
        let PlanningRound {
            tag,
            mission,
            grid,
            map,
            settings,
            retransmit_us,
        } = round;
        let id = input.id;
        let mut near: BTreeMap<AgentId, Neighbour> = members
            .iter()
            .filter(|m| m.id != id && swarm::neighbours(m.p0, input.p0, settings.r_comm))
            .map(|m| {
                (
                    m.id,
                    Neighbour {
                        member: true,
                        ..Neighbour::default()
                    },
                )
            })
            .collect();
        let states = grid.inner + 1;
        for o in out {
            let fits = o.p.len() == states && o.v.len() == states;
            if !fits || o.agent == id || near.contains_key(&o.agent) {
                continue;
            }
            if !swarm::neighbours(o.p[0], input.p0, settings.r_comm) {
                continue;
            }
            let plan = Arc::new(Nominal {
                tag,
                iter: 0,
                last: true,
                quiet: true,
                goal: o.p[states - 1],
                p: o.p.clone(),
                v: o.v.clone(),
            });
            near.insert(
                o.agent,
                Neighbour {
                    latest: Some(plan),
                    progress: Some((0, true)),
                    ..Neighbour::default()
                },
            );
        }
        let mut out = AgentOutcome::start(&input);
        let parked = input.parked();
        out.converged = parked;
        PlannerAgent {
            id,
            tag,
            grid,
            map,
            input,
            settings,
            mission,
            near,
            history: Vec::new(),
            out,
            done: parked,
            outbox: VecDeque::new(),
            retransmit_us,
            next_retransmit: None,
            stats: Stats::default(),
            ready_sent: None,
        }
    }

    pub fn id(&self) -> AgentId {
        self.id
    }

    /// The round's deadline has come (real-time clock: its window begins): the agent stops
    /// where it is and flies its latest iterate, which it publishes as its last (its
    /// neighbours then treat it as stopped). Safe beside whatever its neighbours fly: see
    /// the module docs of [`super`], (h).
    pub fn cut(&mut self) {
        if self.done {
            return;
        }
        self.done = true;
        self.out.converged = false;
        self.out.cut = true;
        self.publish(false);
    }

    /// What the member neighbour `lost` may be flying, if it is lost now, in a gated round:
    /// `None` when the round is not gated, `lost` is not a member neighbour, or this agent
    /// holds none of its plans of this round (then it flies its plan of the round before).
    ///
    /// Why it is bounded: the lost agent L flies its latest iterate (the planner's case (h)).
    /// Let m be the highest iteration of L this agent A holds. L computed m; it computed
    /// m + 1 only if A announced holding m and published its own iteration m (or its last at
    /// or before m), and never m + 2, for that needs A to hold m + 1. So L flies L_m or
    /// L_{m+1}: L_m exactly when A never announced m or has no plan L could have used; else
    /// either, and both keep L's side of the pair's planes built from L_m and the plan of A
    /// that L used: A's side of those planes is returned (both constructions when L may have
    /// used A's iteration m or its last: L_m satisfies each, having built it, and L_{m+1}
    /// the one it was computed in). A's own plan keeps them: A's iteration m and its last
    /// built them, and A's iteration m + 1, if any, was computed in them.
    pub fn ghost(&self, lost: AgentId) -> Option<Ghost> {
        if !self.settings.gated {
            return None;
        }
        let n = self.near.get(&lost).filter(|n| n.member)?;
        let l = n.latest.as_ref()?;
        let exactly = || {
            Some(Ghost::Plan {
                p: l.p.clone(),
                v: l.v.clone(),
            })
        };
        if l.last {
            return exactly();
        }
        let m = l.iter;
        if self.ready_sent.is_none_or(|r| r < m) {
            return exactly();
        }
        let pair = self.history.iter().find(|h| !h.last && h.iter == m);
        let fixed = self.history.iter().find(|h| h.last && h.iter <= m);
        if pair.is_none() && fixed.is_none() {
            return exactly();
        }
        let margins = self.settings.margins();
        let theirs = Peer {
            id: lost,
            p: &l.p,
            v: &l.v,
            goal: l.goal,
            fixed: false,
        };
        let (mut planes, mut stopped) = (Vec::new(), Vec::new());
        if let Some(mine) = pair {
            let (hs, _) = corridor::neighbour_planes(
                &self.grid,
                self.id,
                self.input.goal,
                &[],
                &mine.p,
                &[theirs],
                &margins,
            );
            planes.extend(hs);
        }
        if let Some(mine) = fixed {
            // L's planes against this agent's stopped plan (not turned in gated rounds), and
            // this agent's side of each: through its own point, with what L left of the gap.
            let me = Peer {
                id: self.id,
                p: &mine.p,
                v: &mine.v,
                goal: self.input.goal,
                fixed: true,
            };
            let (hs, _) =
                corridor::neighbour_planes(&self.grid, lost, l.goal, &[], &l.p, &[me], &margins);
            for h in hs {
                let q = mine.p[h.point.state];
                let normal = [-h.normal[0], -h.normal[1]];
                let bow = margins.pair_bow(self.grid.dt[h.point.state - 1]);
                let spare = h.offset - dot(h.normal, q) - margins.r_col - bow - h.tolerance;
                stopped.push(HalfPlane {
                    point: h.point,
                    normal,
                    offset: dot(normal, q),
                    tolerance: swarm::TOLERANCE.min(spare).max(0.0),
                });
            }
        }
        Some(Ghost::Planes {
            pair: planes,
            fixed: stopped,
        })
    }

    /// Member neighbour `of`'s last plan (the one it stopped with), once received: its
    /// positions and velocities at the safe states.
    pub fn final_plan(&self, of: AgentId) -> Option<(Vec<Vec2>, Vec<Vec2>)> {
        let l = self.near.get(&of).filter(|n| n.member)?.latest.as_ref()?;
        l.last.then(|| (l.p.clone(), l.v.clone()))
    }

    /// Member neighbour `of`'s iteration 0 — the plan it flew into the round, continued onto
    /// its grid — once received: its positions and velocities at the safe states.
    pub fn start_plan(&self, of: AgentId) -> Option<(Vec<Vec2>, Vec<Vec2>)> {
        let f = self.near.get(&of).filter(|n| n.member)?.first.as_ref()?;
        Some((f.p.clone(), f.v.clone()))
    }

    /// The highest iteration of neighbour `of` this agent holds (its last counts as its
    /// iteration), if any.
    pub fn held(&self, of: AgentId) -> Option<u32> {
        self.near.get(&of)?.latest.as_ref().map(|l| l.iter)
    }

    /// The agent's result, once it stopped.
    pub fn outcome(&self) -> Option<&AgentOutcome> {
        self.done.then_some(&self.out)
    }

    pub fn stats(&self) -> Stats {
        self.stats
    }

    /// Its neighbours.
    pub fn neighbours(&self) -> impl Iterator<Item = AgentId> + '_ {
        self.near.keys().copied()
    }

    fn publish(&mut self, quiet: bool) {
        let (p, v) = self.out.plan.safe_states(&self.grid);
        let msg = Arc::new(Nominal {
            tag: self.tag,
            iter: self.out.iters,
            last: self.done,
            quiet,
            goal: self.input.goal,
            p,
            v,
        });
        self.history.push(msg.clone());
        self.outbox.push_back(Body::Nominal(msg));
    }

    /// Runs every iteration whose inputs are there.
    fn advance(&mut self) {
        while !self.done {
            let k = self.out.iters + 1;
            if !self.near.values().all(|n| n.for_iter(k).is_some()) {
                return;
            }
            // Gated: every member neighbour holds this agent's iteration k − 1.
            if self.settings.gated
                && !self
                    .near
                    .values()
                    .all(|n| !n.member || n.ready.is_some_and(|r| r + 1 >= k))
            {
                return;
            }
            let theirs: Vec<(AgentId, Arc<Nominal>)> = self
                .near
                .iter()
                .map(|(&id, n)| (id, n.for_iter(k).expect("ready").clone()))
                .collect();
            let peers: Vec<Peer> = theirs
                .iter()
                .map(|(id, m)| Peer {
                    id: *id,
                    p: &m.p,
                    v: &m.v,
                    goal: m.goal,
                    fixed: m.last,
                })
                .collect();
            if k == 1 {
                self.input
                    .go_around(&self.grid, &self.map, &peers, &self.settings);
            }
            let u = swarm::iterate(
                &self.grid,
                &self.map,
                &self.input,
                &self.out.plan,
                &peers,
                &self.settings,
            );
            let quiet = u.quiet;
            let all_quiet = theirs
                .iter()
                .filter(|(id, _)| u.close.contains(id))
                .all(|(_, m)| m.last || m.quiet);
            let stop = swarm::stopping(&self.grid, k, &u, all_quiet, &self.settings);
            self.out.apply(k, u);
            if let Some(converged) = stop {
                self.done = true;
                self.out.converged = converged;
            }
            // Inputs of iteration k are consumed.
            for n in self.near.values_mut() {
                n.iters.retain(|&i, _| i >= k);
            }
            self.publish(quiet);
        }
    }

    /// Handles a message received from `from`.
    pub fn handle_message(&mut self, _now: Micros, from: AgentId, body: &Body) {
        let n = match body {
            Body::Nominal(n) => n,
            Body::Ready(r) => {
                match self.near.get_mut(&from) {
                    Some(peer)
                        if self.settings.gated
                            && peer.member
                            && r.tag == self.tag
                            && r.iter <= self.settings.max_iters =>
                    {
                        self.stats.received += 1;
                        if peer.ready.is_none_or(|x| r.iter > x) {
                            peer.ready = Some(r.iter);
                            self.advance();
                            self.announce_ready();
                        }
                    }
                    _ => self.stats.dropped += 1,
                }
                return;
            }
            _ => {
                self.stats.dropped += 1;
                return;
            }
        };
        let states = self.grid.inner + 1;
        let finite = |v: &[Vec2]| v.iter().flatten().all(|x| x.is_finite());
        let Some(peer) = self.near.get_mut(&from) else {
            self.stats.dropped += 1;
            return;
        };
        if n.tag != self.tag
            || n.iter > self.settings.max_iters
            || n.p.len() != states
            || n.v.len() != states
            || !finite(&n.p)
            || !finite(&n.v)
            || !n.goal.iter().all(|x| x.is_finite())
        {
            self.stats.dropped += 1;
            return;
        }
        self.stats.received += 1;
        // One plan per neighbour and iteration: a different one for the same is refused.
        let d = digest(n);
        if *peer.seen.entry((n.iter, n.last)).or_insert(d) != d {
            self.stats.conflicts += 1;
            return;
        }
        let p = peer.progress.get_or_insert((n.iter, n.last));
        if (n.iter, n.last) > *p {
            *p = (n.iter, n.last);
        }
        if peer
            .latest
            .as_ref()
            .is_none_or(|l| !l.last && (n.last || n.iter > l.iter))
        {
            peer.latest = Some(n.clone());
        }
        if n.iter == 0 && peer.first.is_none() {
            peer.first = Some(n.clone());
        }
        if n.last {
            // Kept as its latest (above), the first last received.
        } else if n.iter >= self.out.iters && !self.done {
            peer.iters.insert(n.iter, n.clone());
        } else {
            // Already consumed (a retransmission), or this agent has stopped: it may hold
            // more of it now.
            self.announce_ready();
            return;
        }
        self.advance();
        self.announce_ready();
    }

    /// Gated rounds: announces the highest iteration it holds of every member neighbour (a
    /// neighbour's last plan counts for every iteration), once it is higher than before.
    fn announce_ready(&mut self) {
        if !self.settings.gated {
            return;
        }
        let held = self
            .near
            .values()
            .filter(|n| n.member)
            .map(|n| match &n.latest {
                Some(l) if l.last => Some(u32::MAX),
                Some(l) => Some(l.iter),
                None => None,
            })
            .min()
            .unwrap_or(Some(u32::MAX));
        // Every neighbour stopped (or none): nobody waits for it.
        let Some(h) = held.filter(|&h| h != u32::MAX) else {
            return;
        };
        if self.ready_sent.is_none_or(|r| h > r) {
            self.ready_sent = Some(h);
            self.outbox.push_back(Body::Ready(protocol::Ready {
                tag: self.tag,
                iter: h,
            }));
        }
    }

    /// Decodes and handles a frame; anything that is not one of ours is counted and dropped.
    pub fn handle_bytes(&mut self, now: Micros, bytes: &[u8]) {
        match protocol::decode(bytes, self.mission) {
            Ok(f) => self.handle_message(now, f.from, &f.body),
            Err(_) => self.stats.dropped += 1,
        }
    }

    pub fn handle_timeout(&mut self, now: Micros) {
        if let (Some(at), Some(every)) = (self.next_retransmit, self.retransmit_us) {
            if now >= at {
                if let Some(m) = self.history.last() {
                    self.outbox.push_back(Body::Nominal(m.clone()));
                }
                if let Some(iter) = self.ready_sent {
                    self.outbox.push_back(Body::Ready(protocol::Ready {
                        tag: self.tag,
                        iter,
                    }));
                }
                // A neighbour whose latest plan is iteration j needs this agent's iteration j
                // next, which may have been lost while this one went on: re-send those too
                // (the outcome must not depend on what the link dropped).
                let mut needed: Vec<usize> = self
                    .near
                    .values()
                    .filter_map(|n| match n.progress {
                        Some((_, true)) => None,
                        Some((j, false)) => Some(j as usize),
                        None => Some(0),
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

    pub fn poll_transmit(&mut self, now: Micros) -> Option<Body> {
        let m = self.outbox.pop_front()?;
        self.stats.sent += 1;
        if let Some(every) = self.retransmit_us {
            self.next_retransmit = Some(now + every);
        }
        Some(m)
    }

    pub fn poll_timeout(&self) -> Option<Micros> {
        self.next_retransmit
    }
}

impl crate::node::Node for PlannerAgent {
    fn id(&self) -> AgentId {
        self.id
    }
    fn handle_message(&mut self, now: Micros, from: AgentId, msg: &Body) {
        PlannerAgent::handle_message(self, now, from, msg)
    }
    fn handle_bytes(&mut self, now: Micros, bytes: &[u8]) {
        PlannerAgent::handle_bytes(self, now, bytes)
    }
    fn handle_timeout(&mut self, now: Micros) {
        PlannerAgent::handle_timeout(self, now)
    }
    fn poll_transmit(&mut self, now: Micros) -> Option<Body> {
        PlannerAgent::poll_transmit(self, now)
    }
    fn poll_timeout(&self) -> Option<Micros> {
        PlannerAgent::poll_timeout(self)
    }
    fn is_done(&self) -> bool {
        self.done
    }
}
