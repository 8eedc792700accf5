//! [`AgentLife`]: one agent's life from round to round (Algorithm 4 over the moving horizon,
//! as one agent lives it) as one sans-IO machine with one input enum.
//!
//! Both drivers run it: the agent process feeds it what its subscriptions deliver (the
//! mission's control key, liveliness tokens, every agent's frames) and publishes what it
//! hands back; the in-process mission loop feeds every agent's machine the clock's orders and
//! delivers their frames through [`crate::sim`]. The rules live here once:
//! - **Orders.** A round the clock announces ([`Control::Round`]) that names this agent and
//!   is later than any it has seen starts it; anything older or equal is ignored. A higher
//!   epoch of the same round restarts it with the members the clock names.
//! - **Lost members are the clock's to drop** while it runs. An agent whose liveliness token
//!   went may have failed, or its link may be cut while it flies on. The clock restarts the
//!   round without it (epoch + 1 per lost member) and names it in the order's `out` with the
//!   plan it flies: the members plan around it as around a neighbour that does not move. An
//!   agent does not restart a clock's round by itself: only the clock's order says which
//!   plans members must keep clear of, so that every member plans against the same set.
//!   Without the clock (the ground station died) each agent drops lost members from the
//!   rounds it announces itself, with a bound on what each may be flying
//!   (`AgentLife::run_schedule`).
//! - **Out, then back.** An agent that an order leaves out is out: it stops deciding (its
//!   own token going only marks it so; the clock's order decides), keeps flying the plan in force — its safe part, then
//!   hovering, continued at every window's start as the clock does — and waits. An order
//!   that names it again, with the round whose plan the clock says it flew since
//!   (`rejoined`), takes it back: a decided plan of a later round, which nobody took up, is
//!   dropped, and it flies to the window's start on that round's plan. Such a round starts
//!   coalition formation afresh for every member.
//! - **Flight.** Before a round it flies the plan in force from where it last was to the
//!   window's start (the exact discretisation the plan was computed with,
//!   [`fly_step`]). A decided round's plan and memory come into force only when a later round
//!   is announced.
//! - **Deadlines** (real-time clock). An order may carry its round's deadline, the moment
//!   its window begins. If the round has not settled by then, the agent stops planning where
//!   it is ([`RoundAgent::cut`]) and its latest iterate is its plan (before planning: the
//!   plan in force, once coalition formation and position allocation are done). Every agent
//!   does so by its own clock, with no agreement needed: whatever iterates the members stop
//!   at are safe together (the planner's docs, (h)).
//! - **Frames of later rounds** wait in a bounded stash for the round they belong to: over a
//!   reliable transport nothing then needs re-sending when agents start a round at different
//!   moments. Every frame is decoded once.
//! - **Leaving.** A stop or failure command ends the life as asked ([`Event::Exit`]); a
//!   round it cannot decide as an error ([`Event::Failed`]). The orchestrator's token gone
//!   ends it as an error ([`Event::Stranded`]: the mission clock is gone) in lockstep and
//!   before the real-time clock runs; once it runs (an order carried a deadline and the
//!   time scale), the agent runs the mission's schedule itself
//!   (`AgentLife::run_schedule`) and ends at t_f ([`Event::Exit`]). Its own token gone
//!   does not end it: it is out (above).
//! - **Blips are not failures.** With a grace ([`Settings::graces`]: the process driver's;
//!   kept in `round::tokens`),
//!   a token that goes counts as gone only if it has not come back
//!   ([`Input::TokenBack`], [`Input::OrchestratorBack`]) within the grace: a router that
//!   restarts, or a client moving to another router, takes every token away for a moment.
//!   When the orchestrator's token comes back after a round was decided, the decision is
//!   announced again ([`Event::Decided`] once more): a report published while the link was
//!   down reached nobody. Without a grace (the simulator) a token that goes is gone at once.
//!   While the process's own link to its router is down ([`Input::Link`]), tokens that go
//!   are its link's loss, not the others' failures: no grace runs until the link is back
//!   (then every grace starts afresh); a link down for longer than
//!   its grace strands the agent.
//!
//! Call order: [`AgentLife::handle`] for every input as it arrives, then
//! [`AgentLife::poll_transmit`] until `None` (frames to publish on the agent's key), then
//! [`AgentLife::poll_event`] until `None`, then [`AgentLife::poll_timeout`] for the next
//! wake-up. The driver measures CPU time: [`AgentLife::stage`] names the stage of the round
//! being decided, and a call that starts a round ([`AgentLife::round`] changes) is the
//! round's set-up (its cost row).

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::Arc;

use protocol::control::{Control, OutPlan, Refused, RoundReport, StageTimes, Trajectory};
use protocol::{AgentId, Body, DecodeError, MissionId, RoundTag};

use super::orders::{valid_out, valid_round, Order};
use super::stash::Stash;
pub use super::stash::STASH_BYTES;
use super::tokens::Tokens;
use super::{agent_seed, Context, Memory, Own, RoundAgent, Settings, Settled};
use crate::coalition::TableCache;
use crate::geometry::{dist, dot, Circle, DiscSegment, ObstacleMap, Vec2};
use crate::mission::Scenario;
use crate::node::{secs_us, Micros};
use crate::planner::agent::Ghost;
use crate::planner::convex::{Branch, HalfPlane, Point};
use crate::planner::grid::{self, Grid};
use crate::planner::plan::{carry, fly_step, Plan};

/// What an agent notes when a member's token went and stayed away.
const TOKEN_WENT: &str = "a token went: the clock will restart the round without it";
/// What an agent whose own token went does: the clock will drop it from the rounds.
pub const LOST_MYSELF: &str =
    "my own liveliness token went: flying my plan until the clock takes me back";
/// Why an agent whose orchestrator's token went leaves: the mission's clock is gone.
pub const ORCHESTRATOR_GONE: &str = "the orchestrator is gone";

/// What a driver feeds an [`AgentLife`].
#[derive(Debug, Clone)]
pub enum Input<'a> {
    /// A message on the mission's control key.
    Control(Control),
    /// An agent's liveliness token went: it failed or left (or its link blinked).
    TokenGone(AgentId),
    /// An agent's liveliness token is there (again).
    TokenBack(AgentId),
    /// The orchestrator's liveliness token went.
    OrchestratorGone,
    /// The orchestrator's liveliness token is there (again).
    OrchestratorBack,
    /// The process's link to its router (a router other than the orchestrator) went down
    /// (`up: false`) or is back.
    Link { up: bool },
    /// A frame on the agents' frame keys, as it came off the wire, with the agent whose key
    /// it came on (`None` where frames have no keys, as in the simulator): a frame whose
    /// header names another sender is refused.
    Frame {
        sender: Option<AgentId>,
        bytes: &'a [u8],
    },
    /// The time [`AgentLife::poll_timeout`] named has come.
    Timeout,
}

/// What an [`AgentLife`] tells its driver, besides frames.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// Round `tag` is decided: publish [`AgentLife::report`] (the agent keeps answering its
    /// neighbours until the next round). It comes again for the same round when the
    /// orchestrator's token comes back (the report may have been lost with the link).
    Decided(RoundTag),
    /// The agent cannot go on in round `tag`: publish the reason and exit with an error.
    Failed { tag: RoundTag, reason: String },
    /// The agent leaves as told (stopped, or failed by the orchestrator).
    Exit(String),
    /// The agent cannot go on: the orchestrator (the mission's clock) is gone, or its link
    /// to its router stayed down beyond the grace. It leaves with an error.
    Stranded(String),
    /// Going on alone, it does not fly the plan of round `tag` (decided, taken up by no
    /// order) but `plan`, its plan in force on that round's grid; the decision itself holds.
    /// Its record of that round must say so.
    PlanDropped { tag: RoundTag, plan: Trajectory },
    /// A failure command named `agents` (others), at mission time `t` by the real-time
    /// clock: its record must say so (`orchestrator collect` learns from it which scheduled
    /// failures were injected before the ground station died).
    FailureHeard {
        t: Option<f64>,
        agents: Vec<AgentId>,
    },
}

/// The agent's own flight: its state at `t`, the plan in force (on the grid from `t`), and
/// what it carries into the next round.
#[derive(Debug, Clone)]
struct Flight {
    t: f64,
    p: Vec2,
    v: Vec2,
    k_a: f64,
    plan: Option<Plan>,
    /// The round whose decision the plan in force is.
    in_force: Option<u32>,
    memory: Option<Memory>,
    /// The last round it decided, not yet in force: (tag, memory, plan).
    pending: Option<(RoundTag, Memory, Plan)>,
}

impl Flight {
    /// Makes the decided round (its plan and memory) in force once a later round is
    /// announced, and flies the plan in force from `self.t` to the order's window start.
    fn advance(&mut self, s: &Scenario, order: &Order) -> Result<(), String> {
        if self
            .pending
            .as_ref()
            .is_some_and(|(tag, _, _)| tag.round < order.tag.round)
        {
            let Some((tag, m, p)) = self.pending.take() else {
                return Ok(());
            };
            self.memory = Some(m);
            self.in_force = Some(tag.round);
            self.plan = Some(p);
        }
        let dt = s.horizon.dt_inner;
        let steps = ((order.t - self.t) / dt).round();
        if steps < 0.0 || ((order.t - self.t) - steps * dt).abs() > 1e-6 {
            return Err(format!(
                "round {} starts at t = {} s, not a whole number of steps after t = {} s",
                order.tag.round, order.t, self.t
            ));
        }
        // Window by window (several after a time out of the rounds): at a window's start a
        // plan that began before it is continued from its safe part, as the clock does.
        let h = &s.horizon;
        while order.t - self.t > 1e-6 {
            let plan = self
                .plan
                .as_ref()
                .ok_or_else(|| format!("no plan to fly from t = {} s", self.t))?;
            if plan.t.first().is_some_and(|&t0| t0 < self.t - 1e-6) {
                let g = Grid::for_scenario(s, self.t);
                let c = carry(s, plan, &g).ok_or_else(|| {
                    format!(
                        "the plan in force cannot be continued from t = {} s",
                        self.t
                    )
                })?;
                self.plan = Some(c);
            }
            let plan = self.plan.as_ref().expect("a plan");
            let t_next = (self.t + h.replan_every).min(h.t_f).min(order.t);
            let n = ((t_next - self.t) / dt).round() as usize;
            for k in 0..n {
                fly_step(s, &mut self.p, &mut self.v, &mut self.k_a, plan, k);
            }
            self.t = t_next;
        }
        self.t = order.t;
        Ok(())
    }

    /// Taken back into the rounds: the clock says it flew round `since`'s plan since it was
    /// out. A decided plan of a later round was taken up by nobody and is dropped; one of
    /// round `since` comes into force. The memory of the rounds before goes (the round starts afresh).
    fn rejoin(&mut self, s: &Scenario, since: Option<u32>) -> Result<(), String> {
        match self.pending.take() {
            Some((tag, _, p)) if Some(tag.round) == since => {
                self.plan = Some(p);
                self.in_force = since;
            }
            Some((tag, _, _)) if Some(tag.round) < since => {
                return Err(format!(
                    "taken back as having flown round {since:?}'s plan, but round {} is the last I decided",
                    tag.round
                ))
            }
            _ => {}
        }
        self.memory = None;
        if self.in_force != since {
            return Err(format!(
                "taken back as having flown round {since:?}'s plan, but the plan in force is round {:?}'s",
                self.in_force
            ));
        }
        // Out before its first plan was taken up: it braked to rest from where it was.
        if self.plan.is_none() {
            let g = Grid::for_scenario(s, self.t);
            self.plan = Plan::brake(&g, self.p, self.v, s.dynamics.u_max);
        }
        Ok(())
    }

    /// The plan in force, continued onto the grid of a round.
    fn previous(&self, s: &Scenario, g: &Grid) -> Option<Plan> {
        self.plan.as_ref().and_then(|p| carry(s, p, g))
    }
}

/// What an agent that this agent dropped from the rounds itself (the ground station gone)
/// may be flying, as this agent knows it: kept for the rest of the mission
/// ([`AgentLife::run_schedule`]).
#[derive(Debug, Clone, PartialEq)]
enum Bound {
    /// Exactly this plan (safe states on the grid of the round from `t0`): it is carried
    /// as an out agent's plan, which the planner keeps clear of.
    Exact { t0: f64, plan: OutPlan },
    /// Beyond this agent's side of these half-planes (on the safe states of the grid from
    /// `t0`, whose last is `last`); after that grid's horizon at rest within its reach of
    /// its start (`far` is that disc grown by r_col) and beyond those at state `last`, if
    /// any.
    Planes {
        t0: f64,
        planes: Vec<HalfPlane>,
        last: usize,
        far: Circle,
    },
    /// Inside this disc (it was no neighbour of this agent).
    Far(Circle),
}

impl Bound {
    /// What kind of bound it is, for the logs.
    fn kind(&self) -> &'static str {
        match self {
            Bound::Exact { .. } => "its plan",
            Bound::Planes { .. } => "half-planes",
            Bound::Far(_) => "its reach",
        }
    }
}

/// A point of the segment `a`–`b` nearest to the disc segment `seg` (the distance to a
/// convex set is convex along a segment: a golden-section search), `None` if it is empty.
fn nearest_on_segment_to(seg: &DiscSegment, a: Vec2, b: Vec2) -> Option<Vec2> {
    let at = |t: f64| [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
    let gap = |t: f64| seg.nearest(at(t)).map(|q| dist(at(t), q));
    gap(0.0)?;
    let r = (5f64.sqrt() - 1.0) / 2.0;
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..60 {
        let (x, y) = (hi - r * (hi - lo), lo + r * (hi - lo));
        if gap(x)? <= gap(y)? {
            hi = y;
        } else {
            lo = x;
        }
    }
    Some(at(0.5 * (lo + hi)))
}

/// The round being decided (or decided and still answering its neighbours).
struct Current {
    order: Order,
    node: RoundAgent,
    decided: bool,
    /// The round's deadline (real-time clock), until it has come.
    deadline: Option<Micros>,
}

/// One agent's life from round to round (see the module docs).
pub struct AgentLife {
    scenario: Arc<Scenario>,
    map: Arc<ObstacleMap>,
    settings: Settings,
    mission: MissionId,
    me: AgentId,
    flight: Flight,
    /// The latest round announced (or restarted here).
    latest: Option<RoundTag>,
    /// Whether the clock left it out of the latest round (or its own token went).
    out: bool,
    /// Tokens gone and not yet counted, and the link to the router.
    tokens: Tokens,
    current: Option<Current>,
    stash: Stash,
    events: VecDeque<Event>,
    ended: bool,
    /// What it refused from the network so far (the current round's conflicting plans are
    /// added when it ends).
    refused: Refused,
    /// Whether this agent's broadcasts reach every member directly (a complete graph, as
    /// over a router): coalition formation then needs no relaying.
    pub reaches_all: bool,
    /// Coalition tables shared with the other agents of the same process (memory only).
    pub table_cache: Option<TableCache>,
    /// Whether a member's token going is logged at info (else at debug): on in an agent's
    /// own process; the simulator, which runs every agent's life, turns it off (one line per
    /// agent per lost member would bury its progress lines).
    pub log_losses: bool,
    /// The latest round order (naming it or not) and, with the real-time clock, when its
    /// window begins on this agent's clock and the time scale.
    last: Option<(Order, Option<(Micros, f64)>)>,
    /// The ground station is gone and it runs the mission's schedule itself, since the
    /// mission time given.
    autonomous: Option<f64>,
    /// Going on alone: the round of the clock's last order, whose plan it does not fly.
    unordered: Option<u32>,
    /// The members' last plans (exact bounds) of the latest epoch this agent left of each
    /// of the last two rounds the clock ordered, by round: what each member flies into the
    /// next round, and so, if the clock dies then, through that round's window (its
    /// iteration 0 there) — the bound on a member lost in that window whose iteration 0
    /// this agent does not hold.
    finals: BTreeMap<u32, (u32, BTreeMap<AgentId, Bound>)>,
    /// Members whose tokens went and stayed away.
    gone: BTreeSet<AgentId>,
    /// Running the schedule alone: the members of the clock's last order, of which it must
    /// still see a strict majority to drop anyone.
    quorum_of: Vec<AgentId>,
    /// A member's token went since the last input was handled.
    fresh_loss: bool,
    /// Running the schedule alone: the agents it dropped from the rounds itself, and what
    /// each may be flying.
    dropped: Vec<(AgentId, Bound)>,
    /// Running the schedule alone: what each member may be flying if it is lost now, from
    /// the latest round that planned (kept round to round).
    basis: BTreeMap<AgentId, Bound>,
}

impl AgentLife {
    /// Agent `me` of `scenario`, at its start state, before any round; frames of rounds it
    /// has not reached are kept up to `stash_cap`.
    pub fn new(
        scenario: Arc<Scenario>,
        map: Arc<ObstacleMap>,
        settings: Settings,
        me: AgentId,
        stash_cap: usize,
    ) -> Result<AgentLife, String> {
        let a = scenario
            .agents
            .iter()
            .find(|a| a.id == me)
            .ok_or_else(|| format!("agent {me} is not in mission {}", scenario.name))?;
        let flight = Flight {
            t: 0.0,
            p: a.position,
            v: a.velocity,
            k_a: a.k_a,
            plan: None,
            in_force: None,
            memory: None,
            pending: None,
        };
        Ok(AgentLife {
            mission: scenario.mission_id(),
            scenario,
            map,
            settings,
            me,
            flight,
            latest: None,
            out: false,
            tokens: Tokens::default(),
            current: None,
            stash: Stash::new(stash_cap),
            events: VecDeque::new(),
            ended: false,
            refused: Refused::default(),
            reaches_all: true,
            table_cache: None,
            log_losses: true,
            last: None,
            autonomous: None,
            unordered: None,
            finals: BTreeMap::new(),
            gone: BTreeSet::new(),
            quorum_of: Vec::new(),
            fresh_loss: false,
            dropped: Vec::new(),
            basis: BTreeMap::new(),
        })
    }

    pub fn id(&self) -> AgentId {
        self.me
    }

    /// The mission time from which it runs the schedule itself (the ground station gone).
    pub fn on_its_own_from(&self) -> Option<f64> {
        self.autonomous
    }

    /// Whether any order of the clock fit for this mission came (naming it or not).
    pub fn heard_from_clock(&self) -> bool {
        self.latest.is_some()
    }

    /// The round it is in (deciding, or decided and answering), if any.
    pub fn round(&self) -> Option<RoundTag> {
        self.current.as_ref().map(|c| c.order.tag)
    }

    /// Whether it has decided a round since it last saw an order.
    pub fn has_decided(&self) -> bool {
        self.flight.pending.is_some() || self.flight.memory.is_some()
    }

    /// The stage of the round being decided; `None` between rounds and once decided.
    pub fn stage(&self) -> Option<usize> {
        self.current
            .as_ref()
            .filter(|c| !c.decided)
            .map(|c| c.node.stage())
    }

    /// Keep or adopt and position allocation of the current round, once settled.
    pub fn settled(&self) -> Option<&Settled> {
        self.current.as_ref().and_then(|c| c.node.settled())
    }

    /// The current round's decision as published: `times` and `bytes` are what the driver
    /// measured.
    pub fn report(&self, times: StageTimes, bytes: u64) -> Option<RoundReport> {
        let mut r = self.current.as_ref()?.node.report(times, bytes)?;
        r.refused = self.refused();
        Some(r)
    }

    /// What it refused from the network so far.
    pub fn refused(&self) -> Refused {
        let mut r = self.refused;
        if let Some(c) = &self.current {
            r = r.plus(&c.node.refused());
        }
        r
    }

    /// Feeds one input (see the module docs).
    pub fn handle(&mut self, now: Micros, input: Input) {
        if self.ended {
            return;
        }
        let due = self.tokens.due(&self.settings.graces, now);
        if let Some(why) = due.stranded {
            return self.end(Event::Stranded(why));
        }
        if due.orchestrator_gone {
            self.orchestrator_lost(now);
            if self.ended {
                return;
            }
        }
        for id in due.lost {
            self.lose(id);
        }
        self.check_deadline(now);
        match input {
            Input::Control(c) => self.handle_control(now, c),
            Input::TokenGone(id) => {
                if self.tokens.agent_gone(&self.settings.graces, now, id) {
                    self.lose(id);
                }
            }
            Input::TokenBack(id) => {
                if self.tokens.agent_back(now, id).is_some() {
                    tracing::info!(agent = id, "a token came back within the grace");
                }
                // Back before this agent dropped it (alone): a member again.
                if !self.dropped.iter().any(|(d, _)| *d == id) {
                    self.gone.remove(&id);
                }
            }
            Input::OrchestratorGone => {
                if self.tokens.orchestrator_gone(&self.settings.graces, now) {
                    self.orchestrator_lost(now);
                }
            }
            Input::Link { up } => {
                self.tokens.link(now, up);
            }
            Input::OrchestratorBack => {
                if self.tokens.orchestrator_back() && self.autonomous.is_none() {
                    tracing::info!("the orchestrator's token came back within the grace");
                    if let Some(c) = self.current.as_ref().filter(|c| c.decided) {
                        self.events.push_back(Event::Decided(c.order.tag));
                    }
                }
            }
            Input::Frame { sender, bytes } => match protocol::decode(bytes, self.mission) {
                Ok(f) if sender.is_some_and(|s| s != f.from) => self.refused.forged_sender += 1,
                Ok(f) => self.deliver(now, f.from, &f.body, bytes.len()),
                Err(DecodeError::NonFinite) => self.refused.non_finite += 1,
                Err(_) => self.refused.undecodable += 1,
            },
            Input::Timeout => {
                if let Some(c) = &mut self.current {
                    c.node.handle_timeout(now);
                }
            }
        }
        self.check_decided();
        self.restart_without_lost(now);
        self.run_schedule(now);
    }

    /// Next frame to publish on the agent's own key.
    pub fn poll_transmit(&mut self, now: Micros) -> Option<Body> {
        if self.ended {
            return None;
        }
        let b = self.current.as_mut()?.node.poll_transmit(now);
        self.check_decided();
        b
    }

    pub fn poll_event(&mut self) -> Option<Event> {
        self.events.pop_front()
    }

    /// When to call [`AgentLife::handle`] with [`Input::Timeout`] next.
    pub fn poll_timeout(&self) -> Option<Micros> {
        if self.ended {
            return None;
        }
        let node = self.current.as_ref().and_then(|c| c.node.poll_timeout());
        let deadline = self
            .current
            .as_ref()
            .filter(|c| !c.decided)
            .and_then(|c| c.deadline);
        let tokens = self.tokens.next(&self.settings.graces);
        let schedule = self.autonomous.and_then(|_| self.next_step());
        node.into_iter()
            .chain(deadline)
            .chain(tokens)
            .chain(schedule)
            .min()
    }

    /// Agent `id`'s token went and stayed away: the clock will drop it from the rounds (and
    /// say so in its next order); this agent notes it (and, running the schedule alone,
    /// drops it itself: [`AgentLife::drop_lost`]).
    fn lose(&mut self, id: AgentId) {
        if id == self.me {
            if !self.out {
                tracing::warn!("{LOST_MYSELF}");
            }
            self.out = true;
            return;
        }
        self.fresh_loss |= self.gone.insert(id);
        let what = if self.autonomous.is_some() {
            "a token went: I drop it from the rounds I announce, if I can"
        } else {
            TOKEN_WENT
        };
        if self.log_losses {
            tracing::info!(agent = id, "{what}");
        } else {
            tracing::debug!(agent = id, "{what}");
        }
    }

    fn handle_control(&mut self, now: Micros, c: Control) {
        if c.mission() != self.mission {
            return;
        }
        match c {
            Control::Round {
                round,
                epoch,
                t,
                members,
                deadline_in_s,
                time_scale,
                out,
                rejoined,
                ..
            } => {
                if self.autonomous.is_some() {
                    // Alone it stays: its flight since is its own (the clock counts it out).
                    tracing::debug!(round, epoch, "a round order after I went on alone: ignored");
                    return;
                }
                let valid = valid_round(&self.scenario, round, epoch, t, &members)
                    .and_then(|()| valid_out(&self.scenario, round, t, &members, &out, &rejoined))
                    .and_then(|()| match (deadline_in_s, time_scale) {
                        (Some(d), _) if !d.is_finite() => Err(format!("a deadline of {d} s")),
                        (_, Some(x)) if !(x.is_finite() && x > 0.0) => {
                            Err(format!("a time scale of {x}"))
                        }
                        _ => Ok(()),
                    });
                if let Err(why) = valid {
                    self.refused.invalid_control += 1;
                    tracing::warn!(round, epoch, t, "refused a round order: {why}");
                    return;
                }
                let tag = RoundTag { round, epoch };
                if self.latest.is_some_and(|l| tag <= l) {
                    return;
                }
                self.latest = Some(tag);
                let order = Order {
                    tag,
                    t,
                    members,
                    deadline_in_s,
                    out: out.into(),
                    rejoined,
                };
                let clock = deadline_in_s
                    .zip(time_scale)
                    .map(|(d, x)| (signed_after(now, d), x));
                self.last = Some((order.clone(), clock));
                if order.members.contains(&self.me) {
                    self.begin(now, order);
                } else {
                    // Out of the rounds: it stops deciding and flies on.
                    if !self.out {
                        tracing::warn!(
                            round,
                            epoch,
                            "the clock left me out of the round: flying my plan until it takes me back"
                        );
                    }
                    self.out = true;
                    self.leave_round();
                    // It saw not the round's last epoch: what it held of the round is not
                    // what the members fly on from it.
                    self.finals.remove(&round);
                }
            }
            Control::Stop { .. } => self.end(Event::Exit("stopped by the orchestrator".into())),
            Control::Fail { agents, .. } if agents.contains(&self.me) => {
                self.end(Event::Exit("failed by the orchestrator".into()))
            }
            Control::Fail { agents, .. } => {
                // Every agent hears the same command: the schedule alone leaves them out.
                if let Some((o, _)) = &mut self.last {
                    o.members.retain(|m| !agents.contains(m));
                }
                let t = self.mission_time(now);
                self.events.push_back(Event::FailureHeard { t, agents });
            }
        }
    }

    /// The orchestrator's token is gone for good. Once the real-time clock runs (an order
    /// with a deadline came), and if its router is not the orchestrator
    /// ([`Settings::outlives_orchestrator`]), the agent flies the mission's schedule on its
    /// own clock: [`AgentLife::run_schedule`]. Otherwise (lockstep, a simulation
    /// meaningless without its clock; before the clock started; the router gone with the
    /// orchestrator) it cannot go on.
    fn orchestrator_lost(&mut self, now: Micros) {
        if self.autonomous.is_some() {
            return;
        }
        let Some((round, t)) = self.real_clock().map(|(o, _, _)| (o.tag.round, o.t)) else {
            return self.end(Event::Stranded(ORCHESTRATOR_GONE.into()));
        };
        if !self.settings.outlives_orchestrator {
            // Its router was the orchestrator: the others are out of reach too.
            return self.end(Event::Stranded(format!(
                "{ORCHESTRATOR_GONE}, and the router with it"
            )));
        }
        tracing::warn!(
            round,
            "{ORCHESTRATOR_GONE}: flying the mission's schedule on my own clock until t_f"
        );
        self.autonomous = Some(self.mission_time(now).unwrap_or(t));
        self.unordered = Some(round);
        self.quorum_of = self
            .real_clock()
            .map(|(o, _, _)| o.members.clone())
            .unwrap_or_default();
        self.drop_unordered_plan();
        self.run_schedule(now);
    }

    /// Going on alone, the plan of the round of the clock's last order is not flown (no
    /// order took it up): every agent that goes on alone does the same, whether it decided
    /// that round before or after it went on alone — so all fly iteration 0 of that round,
    /// which the planner's case (h) covers. The decision (task, position) holds. (A clock
    /// that is alive but out of reach may count the agent as flying that plan: a split
    /// outside the guarantee, see docs/deployment.md.)
    fn drop_unordered_plan(&mut self) {
        let Some(round) = self.unordered else {
            return;
        };
        let Some((tag, memory, _)) = self
            .flight
            .pending
            .take_if(|(tag, _, _)| tag.round == round)
        else {
            return;
        };
        self.flight.memory = Some(memory);
        // The round's window start, as the order gave it (where `advance` flew to).
        let t = self.flight.t;
        let s = self.scenario.clone();
        let kept = self.flight.previous(&s, &Grid::for_scenario(&s, t));
        tracing::info!(
            round = tag.round,
            "going on alone: flying my plan in force through that round's window, not its new plan"
        );
        match kept {
            Some(plan) => self.events.push_back(Event::PlanDropped {
                tag,
                plan: plan.to_wire(),
            }),
            None => self.end(Event::Stranded(format!(
                "{ORCHESTRATOR_GONE}, and my plan in force cannot be continued"
            ))),
        }
    }

    /// The latest order with the real-time clock it gave: when its window begins on this
    /// agent's clock, and the time scale.
    fn real_clock(&self) -> Option<(&Order, Micros, f64)> {
        match &self.last {
            Some((o, Some((at, scale)))) => Some((o, *at, *scale)),
            _ => None,
        }
    }

    /// Mission time at `now` on the real-time clock as the latest order gave it.
    fn mission_time(&self, now: Micros) -> Option<f64> {
        let (o, at, scale) = self.real_clock()?;
        let ahead = at.as_us() as f64 - now.as_us() as f64;
        Some(o.t - ahead * 1e-6 * scale)
    }

    /// When the schedule moves on next (running it alone): after the last round, at t_f;
    /// else at the latest round's window start once that round is decided, or, while it is
    /// not, half a window later, when it is given up (a round cut before planning still
    /// finishes coalition formation; one that cannot be decided has a member gone).
    fn next_step(&self) -> Option<Micros> {
        let (o, at, scale) = self.real_clock()?;
        let h = &self.scenario.horizon;
        if o.t + h.replan_every >= h.t_f - 1e-6 {
            return Some(at + secs_us((h.t_f - o.t) / scale));
        }
        let undecided = self.current.as_ref().is_some_and(|c| !c.decided);
        Some(if undecided {
            at + secs_us(0.5 * h.replan_every / scale)
        } else {
            at
        })
    }

    /// Running the schedule alone: at each window's start (once the round for it is
    /// decided) it announces the next round to itself, as the clock would have — the
    /// members and out agents of the clock's last order (their plans continued), less the
    /// members it dropped itself ([`AgentLife::drop_lost`]: their exact plans join the out
    /// agents', their other bounds the planner's walls and discs), in the epoch of the
    /// dropped set ([`epoch_of`]; 0 for none), its deadline at that round's window start —
    /// so every member that saw the same losses announces the same order. At t_f it ends
    /// ([`Event::Exit`]). A round that cannot be decided (a member gone that is not
    /// dropped, or views of the losses that differ) is given up half a window after its
    /// deadline, and the agent flies the plan it has: safe, without progress. It takes no
    /// out agent back. Round orders of a clock that comes back are ignored (its flight
    /// since is its own); a stop or failure command still ends it.
    fn run_schedule(&mut self, now: Micros) {
        if self.autonomous.is_none() || self.ended {
            return;
        }
        // The driver must take the decided round's report (and publish its last frames)
        // before the next round replaces it: the next call moves on.
        if self
            .events
            .iter()
            .any(|e| matches!(e, Event::Decided(_) | Event::PlanDropped { .. }))
        {
            return;
        }
        if self.next_step().is_none_or(|step| now < step) {
            return;
        }
        let Some((o, at, scale)) = self.real_clock().map(|(o, at, x)| (o.clone(), at, x)) else {
            return;
        };
        let h = self.scenario.horizon;
        let t = o.t + h.replan_every;
        if t >= h.t_f - 1e-6 {
            let since = self.autonomous.unwrap_or(t);
            return self.end(Event::Exit(format!(
                "the mission is over (t_f = {} s; I ran its schedule myself from t = {since} s)",
                h.t_f
            )));
        }
        self.note_bases();
        // Not decided by the time it is given up: dropped, and the agent flies the plan it
        // has.
        if let Some(c) = self.current.as_ref().filter(|c| !c.decided) {
            tracing::warn!(
                round = c.order.tag.round,
                "the round was not decided half a window after its deadline: dropped, flying the plan I have"
            );
            self.leave_round();
        }
        let window = at + secs_us(h.replan_every / scale);
        let steps = (h.replan_every / h.dt_inner).round() as usize;
        let len = Grid::for_scenario(&self.scenario, t).inner + 1;
        let out: Vec<OutPlan> = o.out.iter().map(|p| shifted(p, steps, len)).collect();
        let (members, out, epoch) = self.with_drops(o.members.clone(), out, t, len);
        let tag = RoundTag {
            round: o.tag.round + 1,
            epoch,
        };
        tracing::info!(round = tag.round, t, "announced the round to myself");
        self.announce(now, tag, t, members, out, (window, scale));
    }

    /// Running the schedule alone: round `tag` for the window from `t`, which begins at
    /// `clock.0` on this agent's clock (time scale `clock.1`), becomes the latest order, and
    /// it begins that round if it is a member.
    fn announce(
        &mut self,
        now: Micros,
        tag: RoundTag,
        t: f64,
        members: Vec<AgentId>,
        out: Vec<OutPlan>,
        clock: (Micros, f64),
    ) {
        let order = Order {
            tag,
            t,
            members,
            deadline_in_s: Some(clock.0.as_us().saturating_sub(now.as_us()) as f64 * 1e-6),
            out: out.into(),
            rejoined: Vec::new(),
        };
        self.latest = Some(order.tag);
        self.last = Some((order.clone(), Some(clock)));
        if order.members.contains(&self.me) {
            self.begin(now, order);
        }
    }

    /// Running the schedule alone: `members` and `out` of a round for the window from `t`
    /// (grids of `len` states) without the members it drops now ([`AgentLife::drop_lost`]),
    /// each dropped one's exact plan among the out agents', and the round's epoch.
    fn with_drops(
        &mut self,
        mut members: Vec<AgentId>,
        mut out: Vec<OutPlan>,
        t: f64,
        len: usize,
    ) -> (Vec<AgentId>, Vec<OutPlan>, u32) {
        let dt = self.scenario.horizon.dt_inner;
        for (id, b) in self.drop_lost(&members) {
            members.retain(|&m| m != id);
            if let Bound::Exact { t0, plan } = &b {
                let since = ((t - t0) / dt).round() as usize;
                out.push(shifted(plan, since, len));
            }
            self.dropped.push((id, b));
        }
        (
            members,
            out,
            epoch_of(self.dropped.iter().map(|(id, _)| *id)),
        )
    }

    /// Running the schedule alone: a member of the current round, which has not begun
    /// planning, is gone: the round starts again at once without it (an epoch of its own),
    /// as the next window's would. What it may be flying is what it flew before: in a gated
    /// round it computes nothing before this agent holds its iteration 0, which needs this
    /// agent's planning to have begun. (Once planning has begun, the drop waits for the
    /// next window: meanwhile each is cut at the window's start and flies its latest
    /// iterate, the planner's case (h).)
    fn restart_without_lost(&mut self, now: Micros) {
        if !std::mem::take(&mut self.fresh_loss) || self.autonomous.is_none() || self.ended {
            return;
        }
        let Some(c) = self.current.as_ref() else {
            return;
        };
        if c.decided
            || c.node.stage() >= super::STAGE_PLANNING
            || Some(c.order.tag.round) == self.unordered
        {
            return;
        }
        let Some((o, window, scale)) = self.real_clock().map(|(o, at, x)| (o.clone(), at, x))
        else {
            return;
        };
        if o.tag != c.order.tag {
            return;
        }
        // What this round, not yet planning, tells of the members (non-neighbours' discs).
        self.note_bases();
        let len = Grid::for_scenario(&self.scenario, o.t).inner + 1;
        let (members, out, epoch) = self.with_drops(o.members.clone(), o.out.to_vec(), o.t, len);
        if members.len() == o.members.len() {
            return;
        }
        let tag = RoundTag {
            round: o.tag.round,
            epoch,
        };
        tracing::info!(
            round = tag.round,
            "restarted the round I announced without members that are gone"
        );
        self.announce(now, tag, o.t, members, out, (window, scale));
    }

    /// Running the schedule alone, as it leaves a round it announced to itself (or restarts
    /// it): what each member may be flying if it is lost now ([`Bound`]). For a member that
    /// does not neighbour this agent in the round (by the planner, or before planning by
    /// the members' start states): the disc it cannot leave, reach(T_H) of its start plus
    /// r_col. For a neighbour: what this agent holds of it
    /// ([`crate::planner::agent::PlannerAgent::ghost`]); where it holds nothing of it in
    /// the round (or has not begun planning), the neighbour computed nothing in it — its
    /// iteration 1 waits for this agent's `Ready` of its iteration 0 — and flies the plan
    /// of the round before: the basis stays. Where the start states are not known (from
    /// coalition formation, or from an exact plan held), the basis stays as long as this
    /// agent has broadcast no coalition state in the round (nobody can have decided it);
    /// after that the member may have planned with others: its basis goes (it is not
    /// dropped).
    ///
    /// The round of the clock's last order is not gated, but its plan is flown by nobody:
    /// through its window every member flies the plan it flew into it, its iteration 0,
    /// which is then its exact bound where this agent holds it — or else, for a member
    /// this agent heard in the round's coalition formation (it had the order, so it took up
    /// its plan of the round before) and that was not taken back in it, its last plan of
    /// the clock's last epoch of the round before, which is that iteration 0 (`finals`).
    fn note_bases(&mut self) {
        let Some(c) = &self.current else {
            return;
        };
        if self.autonomous.is_none() {
            return;
        }
        let unordered = Some(c.order.tag.round) == self.unordered;
        let s = &self.scenario;
        let d = &s.dynamics;
        let reach = grid::reach_at_rest(d.v_max, d.u_max, s.horizon.t_h);
        let t0 = c.order.t;
        let last = Grid::for_scenario(s, t0).inner;
        let mine = c.node.start_of(self.me).unwrap_or(self.flight.p);
        let r_comm = self.settings.plan.r_comm;
        let dt = s.horizon.dt_inner;
        let mut unknown = Vec::new();
        for &id in c.order.members.iter().filter(|&&m| m != self.me) {
            // Where it started this round: as coalition formation heard, or on the exact
            // plan this agent holds of it.
            let p0 = c.node.start_of(id).or_else(|| match self.basis.get(&id)? {
                Bound::Exact { t0: since, plan } => {
                    let k = ((t0 - since) / dt).round().max(0.0) as usize;
                    plan.p.get(k).or(plan.p.last()).copied()
                }
                _ => None,
            });
            // Whether it neighbours this agent in this round: the planner's word, or (before
            // planning) the start states, as the planner would judge them.
            let near = c
                .node
                .neighbours_with(id)
                .or_else(|| Some(crate::planner::swarm::neighbours(p0?, mine, r_comm)));
            let (Some(near), Some(p0)) = (near, p0) else {
                // Where it started this round is not known here. Before this agent took part
                // in its coalition formation nobody decided the round, so nobody planned it:
                // the basis stays. After, it may have planned with agents this agent does not
                // neighbour: no bound.
                if c.node.took_part() {
                    unknown.push(id);
                }
                continue;
            };
            let far = Circle {
                center: p0,
                radius: reach + d.r_col,
            };
            let b = if !near {
                Bound::Far(far)
            } else if unordered {
                // Its iteration 0 here: the plan it flew into the round — which, if it took
                // part in the round's coalition formation (so it had the round's order and
                // took up its plan of the round before) and was no agent taken back, is its
                // last plan of the round before, if this agent left it in the clock's last
                // epoch of that round (each epoch's order reaches every member).
                let before = c.order.tag.round.checked_sub(1);
                let last_before = before
                    .and_then(|r| self.finals.get(&r))
                    .and_then(|(_, held)| held.get(&id))
                    .filter(|_| c.node.start_of(id).is_some())
                    .filter(|_| c.order.rejoined.iter().all(|r| r.agent != id));
                match (c.node.start_plan(id), last_before) {
                    (Some((p, v)), _) => Bound::Exact {
                        t0,
                        plan: OutPlan { agent: id, p, v },
                    },
                    (None, Some(b)) => b.clone(),
                    (None, None) => {
                        unknown.push(id);
                        continue;
                    }
                }
            } else {
                match c.node.ghost(id) {
                    Some(Ghost::Plan { p, v }) => Bound::Exact {
                        t0,
                        plan: OutPlan { agent: id, p, v },
                    },
                    Some(Ghost::Planes { pair, fixed }) => Bound::Planes {
                        t0,
                        planes: pair.into_iter().chain(fixed).collect(),
                        last,
                        far,
                    },
                    // A neighbour this agent holds nothing of in this round (or before its
                    // planning): it computed nothing here, its plan is the round before's.
                    None => continue,
                }
            };
            self.basis.insert(id, b);
        }
        for id in unknown {
            self.basis.remove(&id);
        }
    }

    /// Running the schedule alone, at a round's announcement: the members of `members`
    /// whose tokens went and stayed away, with what each may be flying, to drop from the
    /// rounds — all of them, or none: only while this agent still sees a strict majority
    /// of the members of the clock's last order, a set every agent alone shares (so that
    /// an agent cut off from the others, which sees them all go, drops nobody and stays in
    /// rounds that cannot be decided, flying the plan it has; and of two groups cut off
    /// from each other at most one drops the other, even after their views of earlier
    /// losses differed), and only when it has a bound for each (see
    /// [`AgentLife::note_bases`]).
    fn drop_lost(&self, members: &[AgentId]) -> Vec<(AgentId, Bound)> {
        let lost: Vec<AgentId> = members
            .iter()
            .copied()
            .filter(|m| *m != self.me && self.gone.contains(m))
            .collect();
        if lost.is_empty() {
            return Vec::new();
        }
        let base = if self.quorum_of.is_empty() {
            members
        } else {
            &self.quorum_of
        };
        let left = base.iter().filter(|m| !self.gone.contains(m)).count();
        let why = if 2 * left <= base.len() {
            Some(format!(
                "only {left} of the {} members of the clock's last order are left",
                base.len()
            ))
        } else {
            lost.iter()
                .find(|id| !self.basis.contains_key(id))
                .map(|id| format!("I hold no bound on what agent {id} flies"))
        };
        if let Some(why) = why {
            tracing::warn!(?lost, "members are gone but I cannot drop them: {why}");
            return Vec::new();
        }
        let dropped: Vec<(AgentId, Bound)> = lost
            .into_iter()
            .filter_map(|id| Some((id, self.basis.get(&id)?.clone())))
            .collect();
        let bounds: Vec<&str> = dropped.iter().map(|(_, b)| b.kind()).collect();
        tracing::info!(
            lost = ?dropped.iter().map(|(id, _)| id).collect::<Vec<_>>(),
            ?bounds,
            "dropping members that are gone from the rounds I announce"
        );
        dropped
    }

    /// This agent's side of the bounds of the agents it dropped, on `g`'s safe states: the
    /// half-planes and the discs ([`Bound`]; exact plans go as out agents' plans). `mine`:
    /// this agent's plan flown into the round (its iteration 0), on `g`.
    ///
    /// After the horizon of the grid a dropped agent's planes were built on, it rests, for
    /// one of the planes P of that grid's last state, beyond P (by r_col and P's pair bow)
    /// and within its reach of its start (`far` less r_col): in a disc segment. On each
    /// step there this agent keeps, for each P, either P or, where its plan flown into the
    /// round keeps the step (both ends, with its bow) r_col clear of P's segment, the plane
    /// supporting the segment at its point nearest the step, moved out by r_col and the bow:
    /// either holds the whole step clear of the dropped agent, and the plan flown in keeps
    /// it, so the round's problems stay feasible. (P alone, kept for the rest of the
    /// mission, is a wall across the plane: measured, two agents held 314 m short of a
    /// task behind the planes of one lost near it.)
    fn bounds_on(&self, g: &Grid, mine: Option<&Plan>) -> (Vec<HalfPlane>, Vec<Circle>) {
        let dt = self.scenario.horizon.dt_inner;
        let margins = self.settings.plan.margins();
        let mut walls = Vec::new();
        let mut discs = Vec::new();
        for (_, b) in &self.dropped {
            match b {
                Bound::Exact { .. } => {}
                Bound::Far(c) => discs.push(*c),
                Bound::Planes {
                    t0,
                    planes,
                    last,
                    far,
                } => {
                    let shift = ((g.t0 - t0) / dt).round().max(0.0) as usize;
                    let at_last: Vec<&HalfPlane> =
                        planes.iter().filter(|h| h.point.state == *last).collect();
                    // Where the dropped agent rests for each plane P at `last`: beyond P by
                    // r_col and P's pair bow, within its reach of its start.
                    let old = Grid::for_scenario(&self.scenario, *t0);
                    let old_dt = last.checked_sub(1).and_then(|k| old.dt.get(k)).copied();
                    let rests: Vec<Option<DiscSegment>> = at_last
                        .iter()
                        .map(|h| {
                            Some(DiscSegment {
                                normal: h.normal,
                                h: h.offset
                                    - h.tolerance
                                    - margins.r_col
                                    - margins.pair_bow(old_dt?),
                                center: far.center,
                                radius: far.radius - margins.r_col,
                            })
                        })
                        .collect();
                    // Step j (states j − 1 and j) wholly after the old horizon (both states
                    // beyond `last`: a step from `last` keeps P at both ends): the plane that
                    // supports P's segment nearest the step, if this agent's plan flown in
                    // keeps the step clear of it by r_col and its bow.
                    let support = |seg: &DiscSegment, j: usize| -> Option<(Vec2, f64, f64)> {
                        let m = mine?;
                        if j == 0 || j > g.inner || j - 1 + shift <= *last {
                            return None;
                        }
                        let (a, b) = (m.safe_p(j - 1), m.safe_p(j));
                        let x = nearest_on_segment_to(seg, a, b)?;
                        let q = seg.nearest(x)?;
                        let d = dist(x, q);
                        if d.is_nan() || d <= 0.0 {
                            return None;
                        }
                        let n = [(x[0] - q[0]) / d, (x[1] - q[1]) / d];
                        let need = dot(n, q) + margins.r_col + margins.bow(g.dt[j - 1]);
                        let clear = dot(n, a).min(dot(n, b)) - need;
                        // A plan that met a support to the solver's rounding last round
                        // meets it again: held where it is, as the corridor's planes are.
                        if clear.is_nan() || clear < -1e-9 {
                            return None;
                        }
                        let slack = clear.clamp(0.0, margins.delta);
                        Some((n, need + clear.min(slack), slack))
                    };
                    let supports: Vec<Vec<Option<(Vec2, f64, f64)>>> = rests
                        .iter()
                        .map(|seg| {
                            (0..=g.inner + 1)
                                .map(|j| support(seg.as_ref()?, j))
                                .collect()
                        })
                        .collect();
                    let mut beyond = false;
                    for k in 1..=g.inner {
                        let at = (k + shift).min(*last);
                        if k + shift <= *last {
                            walls.extend(planes.iter().filter(|h| h.point.state == at).map(|h| {
                                let mut h = *h;
                                h.point.state = k;
                                h
                            }));
                            continue;
                        }
                        if at_last.is_empty() {
                            beyond = true;
                        }
                        for (h, sup) in at_last.iter().zip(&supports) {
                            // P itself, unless both steps at this state keep its segment's
                            // supports instead (the last state's hover has no step after it).
                            if !(sup[k].is_some() && (k == g.inner || sup[k + 1].is_some())) {
                                let mut h = **h;
                                h.point.state = k;
                                walls.push(h);
                            }
                            for j in [k, k + 1] {
                                if let Some((normal, offset, tolerance)) = sup[j] {
                                    walls.push(HalfPlane {
                                        point: Point {
                                            branch: Branch::Safe,
                                            state: k,
                                            mid: false,
                                        },
                                        normal,
                                        offset,
                                        tolerance,
                                    });
                                }
                            }
                        }
                    }
                    if beyond {
                        discs.push(*far);
                    }
                }
            }
        }
        (walls, discs)
    }

    /// Starts the round `o` names (taken back first, if the order says so).
    fn begin(&mut self, now: Micros, o: Order) {
        self.leave_round();
        let s = self.scenario.clone();
        let back = o.rejoined.iter().find(|r| r.agent == self.me);
        let flown = match back {
            Some(r) => self.flight.rejoin(&s, r.since),
            None => Ok(()),
        };
        if let Err(reason) = flown {
            // It cannot be where the clock says (a process started afresh under this id):
            // it leaves, and the clock keeps it out (a report of this round would be wrong).
            return self.end(Event::Stranded(format!("cannot be taken back: {reason}")));
        }
        if let Err(reason) = self.flight.advance(&s, &o) {
            return self.end(Event::Failed { tag: o.tag, reason });
        }
        if back.is_some() || self.out {
            tracing::info!(
                round = o.tag.round,
                epoch = o.tag.epoch,
                "taken back into the rounds"
            );
        }
        self.out = false;
        let grid = Arc::new(Grid::for_scenario(&s, o.t));
        // Iteration 0 of its planning: the plan it flies now, on this round's grid.
        let previous = self.flight.previous(&s, &grid);
        let (walls, far) = self.bounds_on(&grid, previous.as_ref());
        let ctx = Arc::new(Context {
            scenario: s.clone(),
            map: self.map.clone(),
            grid: grid.clone(),
            settings: self.settings.clone(),
            mission: self.mission,
            tag: o.tag,
            t: o.t,
            out: o.out.clone(),
            fresh: !o.rejoined.is_empty(),
            gated: self.autonomous.is_some(),
            walls: walls.into(),
            far: far.into(),
        });
        let own = Own {
            id: self.me,
            p: self.flight.p,
            v: self.flight.v,
            k_a: self.flight.k_a,
            previous,
        };
        let seed = agent_seed(&s, self.me, o.tag);
        let memory = self.flight.memory.clone();
        let mut node = match RoundAgent::new(ctx, own, &o.members, memory, self.reaches_all, seed) {
            Ok(n) => n,
            Err(reason) => return self.end(Event::Failed { tag: o.tag, reason }),
        };
        if let Some(cache) = &self.table_cache {
            node = node.with_table_cache(cache.clone());
        }
        for (from, body) in self.stash.take(o.tag) {
            node.handle_message(now, from, &body);
        }
        tracing::debug!(round = o.tag.round, epoch = o.tag.epoch, t = o.t, "round");
        let deadline = o.deadline_in_s.map(|d| signed_after(now, d));
        self.current = Some(Current {
            order: o,
            node,
            decided: false,
            deadline,
        });
    }

    /// Leaves the current round, if any, keeping what it refused.
    fn leave_round(&mut self) {
        if let Some(c) = self.current.take() {
            self.refused = self.refused.plus(&c.node.refused());
            // Only an agent that can go on alone ever uses them.
            if self.autonomous.is_none() && self.settings.outlives_orchestrator {
                let (t0, tag) = (c.order.t, c.order.tag);
                let held: BTreeMap<AgentId, Bound> = c
                    .order
                    .members
                    .iter()
                    .filter_map(|&id| {
                        let (p, v) = c.node.final_plan(id)?;
                        let plan = OutPlan { agent: id, p, v };
                        Some((id, Bound::Exact { t0, plan }))
                    })
                    .collect();
                if self
                    .finals
                    .get(&tag.round)
                    .is_none_or(|(epoch, _)| *epoch <= tag.epoch)
                {
                    self.finals.insert(tag.round, (tag.epoch, held));
                }
                while self.finals.len() > 2 {
                    self.finals.pop_first();
                }
            }
        }
    }

    /// A decoded frame of `size` wire bytes: to the round it belongs to, or kept for a later
    /// one.
    fn deliver(&mut self, now: Micros, from: AgentId, body: &Body, size: usize) {
        let tag = body.tag();
        // Alone, epochs digest the agents dropped, in no order of time: a frame of the
        // current round in another epoch may be of the round this agent restarts next.
        let alone_epoch = |c: &Current| {
            self.autonomous.is_some()
                && tag.round == c.order.tag.round
                && tag.epoch != c.order.tag.epoch
        };
        match &mut self.current {
            Some(c) if tag <= c.order.tag && !alone_epoch(c) => {
                c.node.handle_message(now, from, body)
            }
            // Out of the rounds: frames of rounds it is not in are none of its business.
            None if self.latest.is_some_and(|l| tag <= l) => {}
            _ => self.refused.stash_overflow += self.stash.keep(tag, from, body.clone(), size),
        }
    }

    /// The round's deadline has come and its plan has not settled: it is cut there.
    fn check_deadline(&mut self, now: Micros) {
        if let Some(c) = self.current.as_mut().filter(|c| !c.decided) {
            if c.deadline.is_some_and(|d| now >= d) {
                tracing::info!(
                    round = c.order.tag.round,
                    epoch = c.order.tag.epoch,
                    "the round's window began before my plan settled: flying my latest iterate"
                );
                c.deadline = None;
                c.node.cut();
            }
        }
    }

    /// Once the current round is done: its plan and memory wait for the next order.
    fn check_decided(&mut self) {
        let Some(c) = self.current.as_mut().filter(|c| !c.decided) else {
            return;
        };
        if !c.node.is_done() {
            return;
        }
        c.decided = true;
        let tag = c.order.tag;
        if let Some(reason) = c.node.error() {
            let reason = reason.to_string();
            return self.end(Event::Failed { tag, reason });
        }
        // The plan as every other party sees it: through its wire form.
        let plan = c
            .node
            .outcome()
            .and_then(|o| Plan::from_wire(&o.plan.to_wire()));
        match (c.node.memory(), plan) {
            (Some(m), Some(p)) => self.flight.pending = Some((tag, m, p)),
            // The clock ends the mission with this agent named (its report says why).
            _ => tracing::warn!(round = tag.round, "no plan in this round"),
        }
        self.events.push_back(Event::Decided(tag));
        self.drop_unordered_plan();
    }

    fn end(&mut self, e: Event) {
        self.ended = true;
        self.events.push_back(e);
    }
}

/// The epoch of the rounds an agent announces to itself after dropping `dropped` (0 for
/// none): a digest of the set, so that agents that dropped different sets do not take each
/// other's frames for their round's (such rounds cannot be decided; safe, but without
/// progress). A 32-bit digest: two different sets share one with odds of about one in
/// four billion.
fn epoch_of(dropped: impl Iterator<Item = AgentId>) -> u32 {
    let mut ids: Vec<AgentId> = dropped.collect();
    if ids.is_empty() {
        return 0;
    }
    ids.sort_unstable();
    ids.dedup();
    // FNV-1a over the sorted ids; never 0.
    let mut h: u32 = 0x811c_9dc5;
    for id in ids {
        for b in id.to_le_bytes() {
            h = (h ^ u32::from(b)).wrapping_mul(0x0100_0193);
        }
    }
    h.max(1)
}

/// `s` seconds after `now` (before it, for negative `s`; saturating at 0).
fn signed_after(now: Micros, s: f64) -> Micros {
    if s >= 0.0 {
        now + secs_us(s)
    } else {
        Micros::ZERO + now.as_us().saturating_sub(secs_us(-s))
    }
}

/// An out agent's plan (safe states on a round's inner grid, at rest at the end) on a grid
/// `steps` fine steps later with `len` states: the same states from there, then hovering
/// where it ended.
fn shifted(o: &OutPlan, steps: usize, len: usize) -> OutPlan {
    let n = o.p.len().min(o.v.len());
    let (p, v) = if n == 0 {
        (Vec::new(), Vec::new())
    } else {
        (0..len)
            .map(|k| {
                let i = (k + steps).min(n - 1);
                let v = if k + steps >= n { [0.0, 0.0] } else { o.v[i] };
                (o.p[i], v)
            })
            .unzip()
    };
    OutPlan {
        agent: o.agent,
        p,
        v,
    }
}

/// An [`AgentLife`] in the simulator: frames in, frames out, done once its round is decided.
impl crate::node::Node for AgentLife {
    fn id(&self) -> AgentId {
        self.me
    }
    fn handle_message(&mut self, now: Micros, from: AgentId, msg: &Body) {
        if !self.ended {
            self.check_deadline(now);
            self.deliver(now, from, msg, 0);
            self.check_decided();
        }
    }
    fn handle_bytes(&mut self, now: Micros, bytes: &[u8]) {
        self.handle(
            now,
            Input::Frame {
                sender: None,
                bytes,
            },
        )
    }
    fn handle_timeout(&mut self, now: Micros) {
        self.handle(now, Input::Timeout)
    }
    fn poll_transmit(&mut self, now: Micros) -> Option<Body> {
        AgentLife::poll_transmit(self, now)
    }
    fn poll_timeout(&self) -> Option<Micros> {
        AgentLife::poll_timeout(self)
    }
    fn is_done(&self) -> bool {
        self.ended || self.current.as_ref().is_none_or(|c| c.decided)
    }
    fn stage(&self) -> usize {
        self.current.as_ref().map_or(0, |c| c.node.stage())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{self, Network, Topology};
    use protocol::control::Rejoin;

    const T0: Micros = Micros::ZERO;

    fn scenario() -> Arc<Scenario> {
        let text = include_str!("../../../scenarios/small-4.toml");
        Arc::new(Scenario::from_toml(text, "small-4.toml").expect("small-4"))
    }

    fn lives(s: &Arc<Scenario>) -> Vec<AgentLife> {
        let map = Arc::new(ObstacleMap::new(&s.circles()));
        s.agents
            .iter()
            .map(|a| {
                AgentLife::new(
                    s.clone(),
                    map.clone(),
                    Settings::for_scenario(s),
                    a.id,
                    1024,
                )
                .expect("a life")
            })
            .collect()
    }

    /// A round order of the clock, whole.
    fn round_order(
        s: &Scenario,
        (round, epoch, t): (u32, u32, f64),
        members: Vec<AgentId>,
        out: Vec<OutPlan>,
        rejoined: Vec<Rejoin>,
    ) -> Input<'static> {
        Input::Control(Control::Round {
            mission: s.mission_id(),
            round,
            epoch,
            t,
            members,
            deadline_in_s: None,
            time_scale: None,
            out,
            rejoined,
        })
    }

    /// A round order at the round's own time, with nobody out or taken back.
    fn order(s: &Scenario, round: u32, epoch: u32, members: &[AgentId]) -> Input<'static> {
        let t = f64::from(round) * s.horizon.replan_every;
        round_order(s, (round, epoch, t), members.to_vec(), vec![], vec![])
    }

    /// `order` on the real-time clock: with its deadline and (for a schedule an agent can
    /// run alone) the time scale.
    fn on_clock(mut order: Input<'static>, deadline: f64, scale: Option<f64>) -> Input<'static> {
        if let Input::Control(Control::Round {
            deadline_in_s,
            time_scale,
            ..
        }) = &mut order
        {
            *deadline_in_s = Some(deadline);
            *time_scale = scale;
        }
        order
    }

    /// A failure command for others is told to the driver (for the flight record) with the
    /// mission time it came at, by the real-time clock of the latest order.
    #[test]
    fn a_failure_command_heard_is_told_with_its_mission_time() {
        let s = scenario();
        let all = ids(&s);
        let at = wall;
        let mut l = lives(&s).remove(0);
        // Round 1's window (t = 20 s) begins 5 s of wall time from now, at ×4 (an order
        // that leaves this agent out: it has no plan to fly there).
        l.handle(
            at(0.0),
            on_clock(order(&s, 1, 0, &all[1..]), 5.0, Some(4.0)),
        );
        let fail = |agents: Vec<AgentId>| {
            Input::Control(Control::Fail {
                mission: s.mission_id(),
                agents,
            })
        };
        l.handle(at(1.0), fail(vec![all[1], all[2]]));
        assert_eq!(
            l.poll_event(),
            Some(Event::FailureHeard {
                t: Some(20.0 - 4.0 * 4.0),
                agents: vec![all[1], all[2]]
            })
        );
        assert_eq!(l.poll_event(), None);
    }

    /// An out agent's plan moved on to a later, shorter grid: the same states from the
    /// shift on, then at rest where it ended.
    #[test]
    fn an_out_plan_moves_on_and_then_hovers() {
        let o = OutPlan {
            agent: 3,
            p: (0..6).map(|k| [f64::from(k), 0.0]).collect(),
            v: vec![
                [1.0, 0.0],
                [1.0, 0.0],
                [1.0, 0.0],
                [1.0, 0.0],
                [1.0, 0.0],
                [0.0, 0.0],
            ],
        };
        let s = shifted(&o, 4, 4);
        assert_eq!(s.agent, 3);
        assert_eq!(s.p, vec![[4.0, 0.0], [5.0, 0.0], [5.0, 0.0], [5.0, 0.0]]);
        assert_eq!(s.v, vec![[1.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]);
        assert!(shifted(
            &OutPlan {
                agent: 1,
                p: vec![],
                v: vec![]
            },
            2,
            5
        )
        .p
        .is_empty());
    }

    /// Every life of `lives` takes `input` at T0.
    fn tell(lives: &mut [AgentLife], input: Input<'static>) {
        for l in lives {
            l.handle(T0, input.clone());
        }
    }

    fn ids(s: &Scenario) -> Vec<AgentId> {
        s.agents.iter().map(|a| a.id).collect()
    }

    fn decide(lives: &mut [AgentLife], s: &Scenario) -> Vec<RoundReport> {
        sim::run(
            lives,
            &Topology::Complete,
            &Network::ideal(s.mission_id(), s.seed),
            3_600_000_000,
            100_000_000,
        );
        lives
            .iter_mut()
            .map(|l| {
                assert!(matches!(l.poll_event(), Some(Event::Decided(_))));
                l.report(StageTimes::default(), 0).expect("a report")
            })
            .collect()
    }

    /// Deadlines drawn at random over the round (with random delivery delays) cut each agent
    /// at its own moment — in coalition formation, at iteration 0, midway or not at all —
    /// with no word between them: the plans they stop at are safe together in continuous
    /// time and keep the invariant, however the cuts fall.
    #[test]
    fn deadlines_cut_each_agent_on_its_own_and_any_mix_of_iterates_is_safe() {
        use crate::planner::check::check_safe;
        use crate::planner::corridor::pair_margin;
        use rand::{Rng, SeedableRng};
        let text = include_str!("../../../scenarios/small-8.toml");
        let s = Arc::new(Scenario::from_toml(text, "small-8.toml").expect("small-8"));
        let all = ids(&s);
        let net = |seed| Network {
            delay_us: (200, 5000),
            ..Network::ideal(s.mission_id(), seed)
        };
        // How long the round takes undisturbed (simulated µs).
        let mut ls = lives(&s);
        tell(&mut ls, order(&s, 0, 0, &all));
        let end = sim::run(
            &mut ls,
            &Topology::Complete,
            &net(0),
            3_600_000_000,
            100_000_000,
        )
        .end_us;
        let grid = Grid::for_scenario(&s, 0.0);
        let d = s.dynamics;
        let m = s.margins();
        let (mut whole, mut at_start, mut midway) = (0, 0, 0);
        for seed in 0..16u64 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut ls = lives(&s);
            for l in &mut ls {
                let deadline = rng.random_range(0.0..1.3 * end as f64) / 1e6;
                l.handle(T0, on_clock(order(&s, 0, 0, &all), deadline, None));
            }
            sim::run(
                &mut ls,
                &Topology::Complete,
                &net(seed),
                3_600_000_000,
                100_000_000,
            );
            let reports: Vec<RoundReport> = ls
                .iter_mut()
                .map(|l| {
                    assert!(
                        matches!(l.poll_event(), Some(Event::Decided(_))),
                        "seed {seed}"
                    );
                    l.report(StageTimes::default(), 0).expect("a report")
                })
                .collect();
            let plans: Vec<Plan> = reports
                .iter()
                .map(|r| Plan::from_wire(r.plan.as_ref().expect("a plan")).expect("a plan"))
                .collect();
            for r in &reports {
                match (r.planning.cut, r.planning.iters) {
                    (false, _) => whole += 1,
                    (true, 0) => at_start += 1,
                    (true, _) => midway += 1,
                }
            }
            let refs: Vec<&Plan> = plans.iter().collect();
            let rep = check_safe(&grid, &refs, &s.circles());
            assert!(
                rep.holds(d.r_col, d.v_max, d.u_max, 1e-6),
                "seed {seed}: {rep:?} ({:?})",
                reports
                    .iter()
                    .map(|r| (r.planning.cut, r.planning.iters))
                    .collect::<Vec<_>>()
            );
            for (i, a) in plans.iter().enumerate() {
                for b in &plans[i + 1..] {
                    assert!(pair_margin(&grid, a, b, &m) >= -1e-9, "seed {seed}");
                }
            }
        }
        // The draws cut agents at every kind of moment.
        assert!(
            whole > 0 && at_start > 0 && midway > 0,
            "{whole} {at_start} {midway}"
        );
    }

    #[test]
    fn only_later_orders_that_name_the_agent_start_a_round() {
        let s = scenario();
        let mut l = lives(&s).remove(0);
        let all = ids(&s);
        let mut other = order(&s, 0, 0, &all);
        if let Input::Control(Control::Round { mission, .. }) = &mut other {
            *mission ^= 1;
        }
        l.handle(T0, other);
        assert_eq!(l.round(), None, "another mission's order");
        l.handle(T0, order(&s, 0, 0, &all[1..]));
        assert_eq!(l.round(), None, "an order without this agent");
        l.handle(T0, order(&s, 0, 1, &all));
        assert_eq!(l.round(), Some(RoundTag { round: 0, epoch: 1 }));
        l.handle(T0, order(&s, 0, 0, &all));
        assert_eq!(
            l.round(),
            Some(RoundTag { round: 0, epoch: 1 }),
            "an older epoch"
        );
        assert_eq!(l.poll_event(), None);
    }

    #[test]
    fn a_lost_member_is_the_clocks_to_drop() {
        let s = scenario();
        let mut l = lives(&s).remove(0);
        let all = ids(&s);
        l.handle(T0, order(&s, 0, 0, &all));
        // A token that goes restarts nothing here: the clock's order does.
        l.handle(T0, Input::TokenGone(all[2]));
        assert_eq!(l.round(), Some(RoundTag { round: 0, epoch: 0 }));
        let rest: Vec<AgentId> = all.iter().copied().filter(|&i| i != all[2]).collect();
        l.handle(T0, order(&s, 0, 1, &rest));
        assert_eq!(l.round(), Some(RoundTag { round: 0, epoch: 1 }));
        let report = l.report(StageTimes::default(), 0);
        assert!(report.is_none(), "not decided yet");
        // The clock names whom it names.
        l.handle(T0, order(&s, 0, 2, &all));
        assert_eq!(l.round(), Some(RoundTag { round: 0, epoch: 2 }));
        // A later window with no plan decided to fly there: the agent cannot go on.
        l.handle(T0, order(&s, 1, 0, &rest));
        match l.poll_event() {
            Some(Event::Failed { reason, .. }) => assert!(reason.contains("no plan"), "{reason}"),
            e => panic!("expected a failure, got {e:?}"),
        }
    }

    const GRACE: u64 = 3_000_000;

    fn with_grace(mut lives: Vec<AgentLife>) -> Vec<AgentLife> {
        for l in &mut lives {
            l.settings.graces.agents = Some(GRACE);
            l.settings.graces.orchestrator = Some(GRACE);
        }
        lives
    }

    #[test]
    fn a_token_back_within_the_grace_is_no_loss_and_one_that_stays_away_is() {
        let s = scenario();
        let mut l = with_grace(lives(&s)).remove(0);
        let all = ids(&s);
        let t = |us: u64| Micros(us);
        l.handle(T0, order(&s, 0, 0, &all));
        let start = RoundTag { round: 0, epoch: 0 };
        // A blink: gone and back within the grace, then the grace runs out.
        l.handle(t(1_000), Input::TokenGone(all[2]));
        assert_eq!(l.round(), Some(start), "not yet counted");
        assert!(l.poll_timeout().is_some_and(|w| w <= t(1_000 + GRACE)));
        l.handle(t(2_000_000), Input::TokenBack(all[2]));
        l.handle(t(1_000 + GRACE), Input::Timeout);
        l.handle(t(10 * GRACE), Input::Timeout);
        assert_eq!(l.round(), Some(start), "a token back in time is no loss");
        // Gone and not back: counted when the grace ends, whatever input comes then.
        l.handle(t(20 * GRACE), Input::TokenGone(all[3]));
        l.handle(t(21 * GRACE - 1), Input::Timeout);
        assert_eq!(l.round(), Some(start));
        assert!(l.poll_timeout().is_some_and(|w| w <= t(21 * GRACE)));
        l.handle(t(21 * GRACE), Input::Timeout);
        assert_eq!(
            l.round(),
            Some(start),
            "counted, but the clock drops members"
        );
        l.handle(t(22 * GRACE), Input::TokenBack(all[3]));
        assert_eq!(l.round(), Some(start));
        // The orchestrator blinks: nothing; it stays away: stranded when the grace ends.
        l.handle(t(30 * GRACE), Input::OrchestratorGone);
        l.handle(t(30 * GRACE + 5), Input::OrchestratorBack);
        l.handle(t(40 * GRACE), Input::OrchestratorGone);
        l.handle(t(41 * GRACE - 1), Input::Timeout);
        assert_eq!(l.poll_event(), None);
        l.handle(t(41 * GRACE), Input::Timeout);
        assert_eq!(
            l.poll_event(),
            Some(Event::Stranded(ORCHESTRATOR_GONE.into()))
        );
        // Its own token away beyond the grace: it flies on and waits for the clock.
        let mut l = with_grace(lives(&s)).remove(0);
        l.handle(T0, order(&s, 0, 0, &all));
        l.handle(T0, Input::TokenGone(all[0]));
        l.handle(t(GRACE), Input::Timeout);
        assert_eq!(l.poll_event(), None);
        assert!(l.out, "out of the rounds");
        assert_eq!(l.round(), Some(start));
    }

    #[test]
    fn tokens_that_go_while_the_link_is_down_get_their_grace_once_it_is_back() {
        let s = scenario();
        let mut l = with_grace(lives(&s)).remove(0);
        let all = ids(&s);
        let start = RoundTag { round: 0, epoch: 0 };
        l.handle(T0, order(&s, 0, 0, &all));
        // The router restarts: every other token and the orchestrator's go with the link.
        l.handle(Micros(10), Input::TokenGone(all[1]));
        l.handle(Micros(20), Input::OrchestratorGone);
        l.handle(Micros(30), Input::Link { up: false });
        l.handle(Micros(4 * GRACE), Input::Timeout);
        assert_eq!(
            l.round(),
            Some(start),
            "no grace runs while the link is down"
        );
        assert_eq!(l.poll_event(), None);
        // Back (within the link's grace): the orchestrator's token comes back, agent 1's
        // does not.
        let up = Micros(4 * GRACE + 1_000);
        l.handle(up, Input::Link { up: true });
        l.handle(up + 1, Input::OrchestratorBack);
        l.handle(up + (GRACE - 1), Input::Timeout);
        assert_eq!(l.round(), Some(start));
        l.handle(up + GRACE, Input::Timeout);
        assert_eq!(l.round(), Some(start), "the clock drops members");
        assert_eq!(l.poll_event(), None);
        // A link that stays down beyond its grace strands the agent.
        let down = Micros(100 * GRACE);
        l.handle(down, Input::Link { up: false });
        let end = down + l.settings.graces.link;
        assert!(l.poll_timeout().is_some_and(|w| w <= end));
        l.handle(end, Input::Timeout);
        match l.poll_event() {
            Some(Event::Stranded(why)) => assert!(why.contains("no link"), "{why}"),
            e => panic!("expected the agent stranded, got {e:?}"),
        }
    }

    #[test]
    fn a_decision_is_announced_again_when_the_orchestrator_comes_back() {
        let s = scenario();
        let mut all_lives = with_grace(lives(&s));
        let all = ids(&s);
        tell(&mut all_lives, order(&s, 0, 0, &all));
        let reports = decide(&mut all_lives, &s);
        let l = &mut all_lives[0];
        l.handle(Micros(1), Input::OrchestratorGone);
        l.handle(Micros(2), Input::OrchestratorBack);
        assert_eq!(
            l.poll_event(),
            Some(Event::Decided(RoundTag { round: 0, epoch: 0 }))
        );
        let again = l.report(StageTimes::default(), 0).expect("the same report");
        assert_eq!(again.plan, reports[0].plan);
        // A token that comes back without having gone announces nothing.
        l.handle(Micros(3), Input::OrchestratorBack);
        assert_eq!(l.poll_event(), None);
    }

    #[test]
    fn orders_that_do_not_fit_the_mission_are_refused_and_counted() {
        let s = scenario();
        let mut l = lives(&s).remove(0);
        let all = ids(&s);
        let me = all[0];
        let bad = |round, epoch, t: f64, members: Vec<AgentId>| {
            round_order(&s, (round, epoch, t), members, vec![], vec![])
        };
        let dt = s.horizon.replan_every;
        let cases = [
            bad(0, 0, dt * 2f64.powi(900), all.clone()),
            bad(1, 0, 0.5 * dt, all.clone()),
            bad(0, 0, f64::NAN, all.clone()),
            bad(u32::MAX, 0, 0.0, all.clone()),
            bad(0, u32::MAX, 0.0, all.clone()),
            bad(0, 0, 0.0, vec![me, 999_999]),
            bad(0, 0, 0.0, vec![me, me]),
            bad(0, 0, 0.0, (0..10_000_000).collect()),
        ];
        // Agents out and taken back that do not fit: an out plan of the wrong length, too
        // fast, not finite or not at rest at its end, an out agent that is a member or
        // unknown, a rejoined one that is no member or claims a round not before this one.
        let rest: Vec<AgentId> = all[..all.len() - 1].to_vec();
        let x = all[all.len() - 1];
        let states = Grid::for_scenario(&s, 0.0).inner + 1;
        let plan = |agent, speed: f64, n: usize| OutPlan {
            agent,
            p: vec![[0.0, 0.0]; n],
            v: (0..n)
                .map(|k| if k + 1 < n { [speed, 0.0] } else { [0.0, 0.0] })
                .collect(),
        };
        let with = |out: Vec<OutPlan>, rejoined: Vec<Rejoin>, members: Vec<AgentId>| {
            round_order(&s, (0, 0, 0.0), members, out, rejoined)
        };
        let mut nan = plan(x, 0.0, states);
        nan.p[3][1] = f64::NAN;
        let mut moving = plan(x, 0.0, states);
        moving.v[states - 1] = [1.0, 0.0];
        let extra = [
            with(vec![plan(x, 0.0, states + 1)], vec![], rest.clone()),
            with(vec![plan(x, 1e3, states)], vec![], rest.clone()),
            with(vec![nan], vec![], rest.clone()),
            with(vec![moving], vec![], rest.clone()),
            with(vec![plan(me, 0.0, states)], vec![], rest.clone()),
            with(vec![plan(999_999, 0.0, states)], vec![], rest.clone()),
            with(
                vec![plan(x, 0.0, states), plan(x, 0.0, states)],
                vec![],
                rest.clone(),
            ),
            with(
                vec![],
                vec![Rejoin {
                    agent: x,
                    since: None,
                }],
                rest.clone(),
            ),
            with(
                vec![],
                vec![Rejoin {
                    agent: me,
                    since: Some(0),
                }],
                all.clone(),
            ),
        ];
        let n = (cases.len() + extra.len()) as u64;
        for c in cases.into_iter().chain(extra) {
            l.handle(T0, c);
            assert_eq!(l.round(), None);
        }
        assert_eq!(l.refused().invalid_control, n);
        assert_eq!(l.poll_event(), None);
        // A fitting order is still taken.
        l.handle(T0, order(&s, 0, 0, &all));
        assert_eq!(l.round(), Some(RoundTag { round: 0, epoch: 0 }));
    }

    #[test]
    fn forged_and_non_finite_frames_are_refused_and_counted() {
        let s = scenario();
        let all = ids(&s);
        let mut ls = lives(&s);
        tell(&mut ls, order(&s, 0, 0, &all));
        let (first, rest) = ls.split_at_mut(1);
        let b = rest[0].poll_transmit(T0).expect("a first frame");
        let honest = protocol::encode(s.mission_id(), all[1], &b);
        // Agent 1's frame on agent 2's key; on a key of no agent; garbage.
        let l = &mut first[0];
        for sender in [all[2], AgentId::MAX] {
            l.handle(
                T0,
                Input::Frame {
                    sender: Some(sender),
                    bytes: &honest,
                },
            );
        }
        l.handle(
            T0,
            Input::Frame {
                sender: Some(all[1]),
                bytes: &[1, 2, 3],
            },
        );
        let nominal = Body::Nominal(Arc::new(protocol::Nominal {
            tag: RoundTag { round: 0, epoch: 0 },
            iter: 1,
            last: false,
            quiet: false,
            goal: [f64::NAN, 0.0],
            p: Vec::new(),
            v: Vec::new(),
        }));
        let nan = protocol::encode(s.mission_id(), all[1], &nominal);
        l.handle(
            T0,
            Input::Frame {
                sender: Some(all[1]),
                bytes: &nan,
            },
        );
        let r = l.refused();
        assert_eq!((r.forged_sender, r.undecodable, r.non_finite), (2, 1, 1));
        // The honest frame on its own key is taken (not counted).
        l.handle(
            T0,
            Input::Frame {
                sender: Some(all[1]),
                bytes: &honest,
            },
        );
        assert_eq!(l.refused().total(), 4);
    }

    #[test]
    fn the_stash_is_bounded_in_bytes() {
        let s = scenario();
        let mut l = lives(&s).remove(0);
        let all = ids(&s);
        let body = Body::ProfileRequest(protocol::ProfileRequest {
            tag: RoundTag { round: 5, epoch: 0 },
            missing: vec![u64::MAX],
        });
        // Claimed sizes: as if each frame were 1 MiB on the wire.
        let n = STASH_BYTES / (1 << 20) + 10;
        for _ in 0..n {
            l.deliver(T0, all[1], &body, 1 << 20);
        }
        assert!(l.stash.bytes <= STASH_BYTES);
        assert_eq!(l.refused().stash_overflow, 10);
    }

    #[test]
    fn stop_failure_and_lost_tokens_end_the_life() {
        let s = scenario();
        let all = ids(&s);
        let me = all[0];
        // (input, why, whether it is an error)
        let cases: Vec<(Input, &str, bool)> = vec![
            (
                Input::Control(Control::Stop {
                    mission: s.mission_id(),
                }),
                "stopped",
                false,
            ),
            (
                Input::Control(Control::Fail {
                    mission: s.mission_id(),
                    agents: vec![me],
                }),
                "failed",
                false,
            ),
            (Input::OrchestratorGone, "orchestrator is gone", true),
        ];
        for (input, why, error) in cases {
            let mut l = lives(&s).remove(0);
            l.handle(T0, order(&s, 0, 0, &all));
            l.handle(
                T0,
                Input::Control(Control::Fail {
                    mission: s.mission_id(),
                    agents: vec![all[1]],
                }),
            );
            assert_eq!(
                l.poll_event(),
                Some(Event::FailureHeard {
                    t: None,
                    agents: vec![all[1]]
                }),
                "another agent's failure command (lockstep: no mission time)"
            );
            l.handle(T0, input);
            match l.poll_event() {
                Some(Event::Exit(e)) if !error => assert!(e.contains(why), "{e}"),
                Some(Event::Stranded(e)) if error => assert!(e.contains(why), "{e}"),
                e => panic!("expected an exit ({why}), got {e:?}"),
            }
            l.handle(T0, order(&s, 1, 0, &all));
            assert_eq!(l.poll_event(), None);
            assert_eq!(l.poll_transmit(T0), None);
            assert_eq!(l.poll_timeout(), None);
        }
    }

    /// The ground station gone once the real-time clock runs: no agent leaves; at the
    /// window's start each announces to itself the next round the clock would have (the
    /// same members, epoch 0, its deadline at the next window), they decide it among
    /// themselves, and at t_f each ends. Gone before the clock ran (round 0 has no
    /// deadline), it is an error, as in lockstep.
    #[test]
    fn without_the_orchestrator_the_agents_run_the_schedule_to_t_f() {
        let s = scenario();
        let all = ids(&s);
        let at = wall;
        let scale = 4.0;
        let window = s.horizon.replan_every / scale;
        let realtime =
            |round: u32, deadline: f64| on_clock(order(&s, round, 0, &all), deadline, Some(scale));
        let lives = |s: &Arc<Scenario>| -> Vec<AgentLife> {
            let mut ls = lives(s);
            for l in &mut ls {
                l.settings.outlives_orchestrator = true;
            }
            ls
        };
        // Before the clock runs: stranded.
        let mut early = lives(&s).remove(0);
        early.handle(T0, order(&s, 0, 0, &all));
        early.handle(T0, Input::OrchestratorGone);
        assert!(matches!(early.poll_event(), Some(Event::Stranded(_))));
        let mut ls = lives(&s);
        tell(&mut ls, order(&s, 0, 0, &all));
        decide(&mut ls, &s);
        tell(&mut ls, realtime(1, window));
        decide(&mut ls, &s);
        for l in &mut ls {
            l.handle(at(1.0), Input::OrchestratorGone);
            // It does not leave; round 1's plan, which no order took up, it does not fly.
            match l.poll_event() {
                Some(Event::PlanDropped { tag, plan }) => {
                    assert_eq!(tag, RoundTag { round: 1, epoch: 0 });
                    assert_eq!(plan.t[0], s.horizon.replan_every);
                }
                e => panic!("expected round 1's plan dropped, got {e:?}"),
            }
            assert_eq!(l.poll_event(), None, "it does not leave");
            // 1 s of wall time is 4 s of mission time before round 1's window at t = 20 s.
            assert_eq!(l.on_its_own_from(), Some(4.0));
            // The next step of the schedule: round 2 at round 1's window start.
            assert_eq!(l.poll_timeout(), Some(at(window)));
            l.handle(at(window), Input::Timeout);
            assert_eq!(l.round(), Some(RoundTag { round: 2, epoch: 0 }));
        }
        // They decide it among themselves (frames only: no clock), and every report is
        // the round the clock would have ordered.
        let reports = decide(&mut ls, &s);
        for r in &reports {
            assert_eq!((r.round, r.epoch, &r.members), (2, 0, &all));
            assert_eq!(r.t, 2.0 * s.horizon.replan_every);
        }
        // A member gone meanwhile (nobody drops it alone): the others cannot decide round 3
        // and give it up half a window after its deadline, flying the plans they have.
        ls.pop().expect("four lives");
        for l in &mut ls {
            l.handle(at(2.0 * window), Input::Timeout);
            assert_eq!(l.round(), Some(RoundTag { round: 3, epoch: 0 }));
        }
        // (The simulator's time runs to just after that round's start, not beyond.)
        sim::run(
            &mut ls,
            &Topology::Complete,
            &Network::ideal(s.mission_id(), s.seed),
            (2.0 * window * 1e6) as u64 + 1_000_000,
            100_000_000,
        );
        for l in &mut ls {
            assert_eq!(l.poll_event(), None, "decided without a member");
            l.handle(at(3.0 * window), Input::Timeout);
            assert_eq!(
                l.round(),
                Some(RoundTag { round: 3, epoch: 0 }),
                "before it gives up"
            );
            assert_eq!(l.poll_timeout(), Some(at(3.5 * window)));
            l.handle(at(3.5 * window), Input::Timeout);
            assert_eq!(l.round(), Some(RoundTag { round: 4, epoch: 0 }), "given up");
        }
        // So it goes round by round (each begun half a window after its predecessor's
        // window began) to t_f, where each ends.
        let rounds = (s.horizon.t_f / s.horizon.replan_every).ceil() as u32;
        for round in 5..rounds {
            for l in &mut ls {
                l.handle(at((f64::from(round) - 0.5) * window), Input::Timeout);
                assert_eq!(l.round(), Some(RoundTag { round, epoch: 0 }));
            }
        }
        // Round 1's window begins 5 s (20 s of mission time at ×4) after its order: mission
        // time t is at t / 4 s.
        let end = s.horizon.t_f / scale;
        for l in &mut ls {
            // The last round's deadline, then t_f.
            l.handle(at(f64::from(rounds - 1) * window), Input::Timeout);
            let due = l.poll_timeout().expect("the mission's end");
            assert!(
                (due.as_us() as f64 * 1e-6 - end).abs() < 1e-3,
                "{due:?} against {end}"
            );
            l.handle(due, Input::Timeout);
            match l.poll_event() {
                Some(Event::Exit(why)) => assert!(why.contains("the mission is over"), "{why}"),
                e => panic!("expected the end at t_f, got {e:?}"),
            }
        }
    }

    /// The time scale of the tests of agents alone.
    const SCALE: f64 = 4.0;

    /// `s`'s lives through rounds 0 and 1 ordered by the clock (round 1 on the real-time
    /// clock at [`SCALE`]), then the orchestrator gone at 1 s of wall time: each drops round
    /// 1's plan and, at round 1's window, announces round 2 to itself. With round 0's
    /// reports.
    fn alone_from_round_2(s: &Arc<Scenario>) -> (Vec<AgentLife>, Vec<RoundReport>) {
        let all = ids(s);
        let window = s.horizon.replan_every / SCALE;
        let mut ls = lives(s);
        for l in &mut ls {
            l.settings.outlives_orchestrator = true;
        }
        tell(&mut ls, order(s, 0, 0, &all));
        let round_0 = decide(&mut ls, s);
        tell(&mut ls, on_clock(order(s, 1, 0, &all), window, Some(SCALE)));
        decide(&mut ls, s);
        for l in &mut ls {
            l.handle(wall(1.0), Input::OrchestratorGone);
            assert!(matches!(l.poll_event(), Some(Event::PlanDropped { .. })));
            l.handle(wall(window), Input::Timeout);
            assert_eq!(l.round(), Some(RoundTag { round: 2, epoch: 0 }));
        }
        (ls, round_0)
    }

    /// `secs` seconds of the simulator's wall clock.
    fn wall(secs: f64) -> Micros {
        Micros::ZERO + (secs * 1e6) as u64
    }

    /// The ground station gone, a member's token goes and stays away: at the next window
    /// each of the others drops it from the round it announces (an epoch of its own), with
    /// what it may be flying — here its very plan (they hold its last) as an out agent's —
    /// and they decide that round among themselves, clear of that plan in continuous time.
    /// An agent that sees most of the members go drops nobody.
    #[test]
    fn without_the_orchestrator_the_agents_drop_a_lost_member_themselves() {
        use crate::geometry::{dist, dot};
        use crate::planner::corridor::pair_margin;
        let s = scenario();
        let all = ids(&s);
        let at = wall;
        let window = s.horizon.replan_every / SCALE;
        // Rounds 0 and 1 ordered by the clock, which dies; round 2 announced alone ...
        let to_round_2 = || alone_from_round_2(&s);
        // ... and decided alone.
        let alone = || {
            let (mut ls, _) = to_round_2();
            let reports = decide(&mut ls, &s);
            (ls, reports)
        };
        // Gone in the first window flown alone (round 1's, whose plan nobody flies: each
        // flies its plan in force, round 0's): the others restart round 2 without it, its
        // plan in force exactly as an out agent's.
        let (mut first, round_0) = to_round_2();
        let gone = all[3];
        first.pop();
        let in_force = round_0
            .iter()
            .find(|r| r.agent == gone)
            .and_then(|r| Plan::from_wire(r.plan.as_ref()?))
            .expect("its plan of round 0");
        let g2 = Grid::for_scenario(&s, 2.0 * s.horizon.replan_every);
        let want = carry(&s, &in_force, &g2).expect("carried").safe_states(&g2);
        for l in &mut first {
            l.handle(at(window), Input::TokenGone(gone));
            assert_round_2_without(l, gone, &want, "restarted without it");
        }
        for r in decide(&mut first, &s) {
            assert_eq!((r.round, r.members.len()), (2, 3));
        }
        // An agent that sees two of the four go drops nobody.
        let (mut few, _) = alone();
        few[0].handle(at(1.5 * window), Input::TokenGone(gone));
        few[0].handle(at(1.5 * window), Input::TokenGone(all[1]));
        few[0].handle(at(2.0 * window), Input::Timeout);
        assert_eq!(few[0].round(), Some(RoundTag { round: 3, epoch: 0 }));
        // A token that comes back before the drop: still a member.
        let (mut blink, _) = alone();
        blink[0].handle(at(1.5 * window), Input::TokenGone(gone));
        blink[0].handle(at(1.6 * window), Input::TokenBack(gone));
        blink[0].handle(at(2.0 * window), Input::Timeout);
        assert_eq!(blink[0].round(), Some(RoundTag { round: 3, epoch: 0 }));
        // Gone while round 3's coalition formation runs (before planning): round 3 starts
        // again at once without it.
        let (mut early, _) = alone();
        early.pop();
        for l in &mut early {
            l.handle(at(2.0 * window), Input::Timeout);
            assert_eq!(l.round(), Some(RoundTag { round: 3, epoch: 0 }));
            l.handle(at(2.0 * window), Input::TokenGone(gone));
            let tag = l.round().expect("round 3");
            assert_eq!(tag.round, 3);
            assert_ne!(tag.epoch, 0, "restarted without it");
        }
        for r in decide(&mut early, &s) {
            assert_eq!((r.round, r.members.len()), (3, 3));
        }
        // The others see one go.
        let (mut ls, round_2) = alone();
        let lost = ls.pop().expect("four lives");
        assert_eq!(lost.id(), gone);
        let flown = round_2
            .iter()
            .find(|r| r.agent == gone)
            .and_then(|r| Plan::from_wire(r.plan.as_ref()?))
            .expect("its plan of round 2");
        for l in &mut ls {
            l.handle(at(1.5 * window), Input::TokenGone(gone));
            l.handle(at(2.0 * window), Input::Timeout);
            let tag = l.round().expect("round 3");
            assert_eq!(tag.round, 3);
            assert_ne!(tag.epoch, 0, "a member dropped: an epoch of its own");
        }
        // Each keeps clear of what the dropped agent may be flying, on round 3's grid: its
        // plan exactly, as an out agent's; or half-planes that its plan stays beyond by
        // r_col and the pair bow (its last frame went down with it: they hold only its
        // iteration before); or a disc it cannot leave.
        let d = &s.dynamics;
        let m = s.margins();
        let mut walls = 0;
        let mut supported = 0;
        for l in &ls {
            let c = l.current.as_ref().expect("round 3");
            let g3 = Grid::for_scenario(&s, c.order.t);
            let theirs = carry(&s, &flown, &g3).expect("carried");
            assert_eq!(l.dropped.len(), 1);
            match &l.dropped[0].1 {
                Bound::Exact { .. } => {
                    assert_out_plan(&c.order, gone, &theirs.safe_states(&g3), "round 3");
                }
                Bound::Planes { .. } => {
                    let (hs, _) = l.bounds_on(&g3, None);
                    assert!(!hs.is_empty());
                    for h in &hs {
                        let k = h.point.state;
                        let gap = h.offset - h.tolerance - dot(h.normal, theirs.safe_p(k));
                        let need = m.r_col + m.pair_bow(g3.dt[k - 1]);
                        assert!(gap >= need - 1e-9, "state {k}: {gap} < {need}");
                    }
                    walls += hs.len();
                    // With the plan it flies into the round: after the old horizon, where
                    // that plan is clear, the planes supporting where the dropped agent
                    // rests; it rests beyond them by r_col and a step's bow, and the plan
                    // flown in keeps them all.
                    let mine = l.flight.previous(&s, &g3).expect("its plan flown in");
                    let (hs, _) = l.bounds_on(&g3, Some(&mine));
                    for h in &hs {
                        let k = h.point.state;
                        assert!(h.holds(&g3, &mine), "state {k}: {h:?}");
                        let gap = h.offset - h.tolerance - dot(h.normal, theirs.safe_p(k));
                        let need = m.r_col + m.bow(g3.dt[k - 1]);
                        assert!(gap >= need - 1e-9, "state {k}: {gap} < {need}");
                    }
                    supported += usize::from(hs != l.bounds_on(&g3, None).0);
                }
                Bound::Far(disc) => {
                    for k in 0..=g3.inner {
                        assert!(dist(theirs.safe_p(k), disc.center) <= disc.radius - d.r_col);
                    }
                }
            }
        }
        assert!(walls > 0, "no case with half-planes");
        assert!(supported > 0, "no case with supports after the old horizon");
        let round_3 = decide(&mut ls, &s);
        let rest: Vec<AgentId> = all.iter().copied().filter(|&a| a != gone).collect();
        let g3 = Grid::for_scenario(&s, 3.0 * s.horizon.replan_every);
        let theirs = carry(&s, &flown, &g3).expect("its plan carried to round 3");
        for r in &round_3 {
            assert_eq!(r.members, rest);
            let mine = Plan::from_wire(r.plan.as_ref().expect("a plan")).expect("a plan");
            assert!(
                pair_margin(&g3, &mine, &theirs, &m) >= -1e-9,
                "agent {} against the dropped agent's plan",
                r.agent
            );
        }
        // A second member gone leaves two of the clock's last four: nobody drops it (the
        // round stays among the three, in the same epoch).
        let epoch = round_3[0].epoch;
        let second = rest[2];
        for l in ls.iter_mut().filter(|l| l.id() != second) {
            l.handle(at(2.5 * window), Input::TokenGone(second));
            l.handle(at(3.0 * window), Input::Timeout);
            let c = l.current.as_ref().expect("round 4");
            assert_eq!((c.order.tag.round, c.order.tag.epoch), (4, epoch));
            assert_eq!(c.order.members, rest);
        }
    }

    /// With R_comm finite and the radio graph split (`small-4` with its second radar 247 m
    /// farther south, R_comm 615 m): a member dropped alone that did not neighbour an agent
    /// in the round is bounded, for that agent, by the disc of reach(T_H) + r_col round its
    /// start in the round, which the plan it flies stays in and that agent's plans stay out
    /// of.
    #[test]
    fn a_member_dropped_alone_that_was_no_neighbour_is_kept_to_its_disc() {
        use crate::geometry::dist;
        let mut sc = (*scenario()).clone();
        sc.algorithm.r_comm = Some(615.0);
        sc.tasks[1].center[1] -= 247.0;
        let s = Arc::new(sc);
        let at = wall;
        let window = s.horizon.replan_every / SCALE;
        let (mut ls, _) = alone_from_round_2(&s);
        // Rounds alone until two members start one more than R_comm apart.
        let rounds = (s.horizon.t_f / s.horizon.replan_every).ceil() as u32;
        let mut k = 2;
        let (reports, a, b) = loop {
            let reports = decide(&mut ls, &s);
            let apart = reports.iter().find_map(|x| {
                reports
                    .iter()
                    .find(|y| dist(x.p, y.p) > 615.0)
                    .map(|y| (x.agent, y.agent))
            });
            if let Some((a, b)) = apart {
                break (reports, a, b);
            }
            k += 1;
            assert!(k + 1 < rounds, "the radio graph never split");
            for l in &mut ls {
                l.handle(at(f64::from(k - 1) * window), Input::Timeout);
            }
        };
        let i = ls.iter().position(|l| l.id() == b).expect("b");
        ls.remove(i);
        let flown = reports
            .iter()
            .find(|r| r.agent == b)
            .and_then(|r| Plan::from_wire(r.plan.as_ref()?))
            .expect("its plan");
        for l in &mut ls {
            l.handle(at((f64::from(k) - 0.5) * window), Input::TokenGone(b));
            l.handle(at(f64::from(k) * window), Input::Timeout);
            assert_eq!(l.round().map(|t| t.round), Some(k + 1));
        }
        let keeper = ls.iter().find(|l| l.id() == a).expect("a");
        let Some((_, Bound::Far(disc))) = keeper.dropped.first() else {
            panic!("agent {a}: {:?}", keeper.dropped);
        };
        let disc = *disc;
        let g = Grid::for_scenario(&s, f64::from(k) * s.horizon.replan_every);
        for j in 0..=g.inner {
            assert!(dist(flown.safe_p(j), disc.center) <= disc.radius - s.dynamics.r_col);
        }
        let next = decide(&mut ls, &s);
        let mine = next
            .iter()
            .find(|r| r.agent == a)
            .and_then(|r| Plan::from_wire(r.plan.as_ref()?))
            .expect("its plan of the next round");
        let g1 = Grid::for_scenario(&s, f64::from(k + 1) * s.horizon.replan_every);
        for j in 0..=g1.inner {
            assert!(
                dist(mine.safe_p(j), disc.center) >= disc.radius,
                "state {j}"
            );
        }
    }

    /// The plan of `report`, as its agent's last frame of that round (which the simulator,
    /// done once every agent decided, has not delivered), handed to `to`.
    fn hand_last_plan(s: &Scenario, report: &RoundReport, to: &mut [AgentLife]) -> Plan {
        let plan = report
            .plan
            .as_ref()
            .and_then(Plan::from_wire)
            .expect("its plan");
        let (p, v) = plan.safe_states(&Grid::for_scenario(s, report.t));
        let last = Body::Nominal(Arc::new(protocol::Nominal {
            tag: RoundTag {
                round: report.round,
                epoch: report.epoch,
            },
            iter: report.planning.iters,
            last: true,
            quiet: true,
            goal: report.goal,
            p,
            v,
        }));
        let bytes = protocol::encode(s.mission_id(), report.agent, &last);
        hand(&bytes, report.agent, to);
        plan
    }

    /// A frame of `from`'s, handed to every one of `to`.
    fn hand(bytes: &[u8], from: AgentId, to: &mut [AgentLife]) {
        for l in to {
            let sender = Some(from);
            l.handle(T0, Input::Frame { sender, bytes });
        }
    }

    /// `order` carries `gone`'s plan as an out agent's, on the states `want`.
    fn assert_out_plan(order: &Order, gone: AgentId, want: &(Vec<Vec2>, Vec<Vec2>), what: &str) {
        let kept = order
            .out
            .iter()
            .find(|p| p.agent == gone)
            .expect("its plan");
        assert_eq!((&kept.p, &kept.v), (&want.0, &want.1), "{what}");
    }

    /// `l` is in round 2, announced without `gone` (a later epoch), and carries `gone`'s
    /// plan as an out agent's, on the states `want`.
    fn assert_round_2_without(
        l: &AgentLife,
        gone: AgentId,
        want: &(Vec<Vec2>, Vec<Vec2>),
        what: &str,
    ) {
        let c = l.current.as_ref().expect("round 2");
        assert_eq!(c.order.tag.round, 2, "{what}");
        assert_ne!(c.order.tag.epoch, 0, "announced without it ({what})");
        assert_out_plan(&c.order, gone, want, what);
    }

    /// The ground station dies before the round of its last order is planned, and a member
    /// with it: nobody holds that member's iteration 0 of the round, but it is its last
    /// plan of the round before (which it flies into the round and, the round's plan being
    /// flown by nobody, through its window): with that as its bound the others drop it at
    /// the next window, its plan carried on as an out agent's, and decide without it.
    #[test]
    fn a_member_lost_before_the_first_window_alone_was_planned_is_dropped_with_its_last_plan() {
        let s = scenario();
        let all = ids(&s);
        let window = s.horizon.replan_every / SCALE;
        let gone = all[3];
        // Round 0 decided; round 1 ordered on the real-time clock; what the lost member sent
        // in round 1 (its coalition state: it had the order and took up its plan of round
        // 0), to deliver or not before it goes.
        // `restart`: round 1 is decided, and the clock restarts it (epoch 1) before it dies:
        // the lost member then flies round 0's plan through round 1's window, not its last
        // plan of round 1's first epoch, which the others hold too.
        let prepare = |restart: bool| {
            let mut ls = lives(&s);
            for l in &mut ls {
                l.settings.outlives_orchestrator = true;
            }
            tell(&mut ls, order(&s, 0, 0, &all));
            let round_0 = decide(&mut ls, &s);
            let report = round_0
                .iter()
                .find(|r| r.agent == gone)
                .expect("its report");
            let in_force = hand_last_plan(&s, report, &mut ls[..3]);
            let mut wrong = None;
            if restart {
                tell(
                    &mut ls,
                    on_clock(order(&s, 1, 0, &all), window, Some(SCALE)),
                );
                let round_1 = decide(&mut ls, &s);
                let r1 = round_1
                    .iter()
                    .find(|r| r.agent == gone)
                    .expect("its report");
                wrong = Some(hand_last_plan(&s, r1, &mut ls[..3]));
            }
            let epoch = u32::from(restart);
            tell(
                &mut ls,
                on_clock(order(&s, 1, epoch, &all), window, Some(SCALE)),
            );
            // The survivors' first frames of round 1 reach one another; the lost member's
            // are kept apart.
            let mut sent = Vec::new();
            while let Some(b) = ls[3].poll_transmit(T0) {
                sent.push(protocol::encode(s.mission_id(), gone, &b));
            }
            assert!(!sent.is_empty());
            ls.pop();
            let mut theirs = Vec::new();
            for (k, l) in ls.iter_mut().enumerate() {
                while let Some(b) = l.poll_transmit(T0) {
                    theirs.push((k, protocol::encode(s.mission_id(), all[k], &b)));
                }
            }
            for (k, bytes) in &theirs {
                for (q, l) in ls.iter_mut().enumerate() {
                    if q != *k {
                        let sender = Some(all[*k]);
                        l.handle(T0, Input::Frame { sender, bytes });
                    }
                }
            }
            (ls, sent, in_force, wrong)
        };
        let lose = |ls: &mut [AgentLife]| {
            for l in ls.iter_mut() {
                l.handle(wall(1.0), Input::OrchestratorGone);
                // (A decided round of the clock's last order is dropped: the driver takes
                // the event.)
                while l.poll_event().is_some() {}
                l.handle(wall(1.0), Input::TokenGone(gone));
                assert!(l
                    .current
                    .as_ref()
                    .is_some_and(|c| c.node.start_plan(gone).is_none()));
                // Round 1, which cannot be decided, is given up half a window after its
                // start.
                l.handle(wall(1.5 * window), Input::Timeout);
            }
        };
        // Nothing of it heard in round 1: it may have missed the order (and fly its plan of
        // the round before round 0's): no bound, nobody drops it.
        let (mut unheard, _, _, _) = prepare(false);
        lose(&mut unheard);
        for l in &unheard {
            assert_eq!(l.round(), Some(RoundTag { round: 2, epoch: 0 }));
        }
        // Its coalition state heard: dropped with its last plan of round 0, carried on — also
        // when round 1 was decided and restarted (not with its plan of round 1's epoch 0).
        let g2 = Grid::for_scenario(&s, 2.0 * s.horizon.replan_every);
        let mut decided_alone = Vec::new();
        for restart in [false, true] {
            let (mut ls, sent, in_force, wrong) = prepare(restart);
            for bytes in &sent {
                hand(bytes, gone, &mut ls);
            }
            lose(&mut ls);
            let want = carry(&s, &in_force, &g2).expect("carried").safe_states(&g2);
            if let Some(w) = &wrong {
                let w = carry(&s, w, &g2).expect("carried").safe_states(&g2);
                assert_ne!(w, want, "the test needs two plans that differ");
            }
            for l in &ls {
                assert_round_2_without(l, gone, &want, &format!("restart {restart}"));
            }
            decided_alone.push(ls);
        }
        let mut ls = decided_alone.remove(0);
        for r in decide(&mut ls, &s) {
            assert_eq!((r.round, r.members.len()), (2, 3));
        }
    }

    /// A dropped agent's half-planes, built on the grid of the round it was lost in, land
    /// on a later round's states by time: the same moment's plane while that grid lasts,
    /// then those of its last state (both at rest); with none there, its disc.
    #[test]
    fn a_dropped_agents_planes_move_with_time_onto_later_grids() {
        use crate::planner::convex::{Branch, Point};
        let s = scenario();
        let mut l = lives(&s).remove(0);
        let plane = |state: usize| HalfPlane {
            point: Point {
                branch: Branch::Safe,
                state,
                mid: false,
            },
            normal: [1.0, 0.0],
            offset: state as f64,
            tolerance: 0.0,
        };
        let g0 = Grid::for_scenario(&s, 0.0);
        let last = g0.inner;
        let far = Circle {
            center: [0.0, 0.0],
            radius: 300.0,
        };
        l.dropped.push((
            7,
            Bound::Planes {
                t0: 0.0,
                planes: (1..=last).map(plane).collect(),
                last,
                far,
            },
        ));
        let g1 = Grid::for_scenario(&s, 20.0);
        let (walls, discs) = l.bounds_on(&g1, None);
        assert!(discs.is_empty());
        assert_eq!(walls.len(), g1.inner);
        for h in &walls {
            let k = h.point.state;
            assert_eq!(h.offset, (k + 20).min(last) as f64, "state {k}");
        }
        // Planes only early in the old horizon: after it, the disc.
        l.dropped[0].1 = Bound::Planes {
            t0: 0.0,
            planes: (1..=10).map(plane).collect(),
            last,
            far,
        };
        assert_eq!(l.bounds_on(&g1, None), (Vec::new(), vec![far]));
        // On its own grid the steps without planes are those the two cannot meet at.
        let (walls, discs) = l.bounds_on(&g0, None);
        assert_eq!((walls.len(), discs), (10, Vec::new()));
        // After the old horizon the dropped agent rests beyond the last state's plane
        // (x ≥ last, r_col and the pair bow on) and within its reach: the disc segment
        // x ≤ last − r_col − bow inside the reach disc. Where this agent's plan flown in keeps
        // clear of it, the plane supporting the segment nearest each step, instead of the
        // plane itself, which would keep it east of x = last for the rest of the mission.
        l.dropped[0].1 = Bound::Planes {
            t0: 0.0,
            planes: (1..=last).map(plane).collect(),
            last,
            far,
        };
        let m = s.margins();
        let rest = |y: Vec2| {
            y[0] <= last as f64 - m.r_col - m.pair_bow(g0.dt[last - 1])
                && dist(y, far.center) <= far.radius - m.r_col
        };
        let segment: Vec<Vec2> = (-300..=300)
            .flat_map(|i| (-300..=300).map(move |j| [f64::from(i), f64::from(j)]))
            .filter(|&y| rest(y))
            .collect();
        let u_max = s.dynamics.u_max;
        let outside = Plan::brake(&g1, [100.0, 1000.0], [0.0, 0.0], u_max).unwrap();
        let (walls, discs) = l.bounds_on(&g1, Some(&outside));
        assert!(discs.is_empty());
        let beyond = last - 20 + 1;
        for k in 1..=g1.inner {
            let at_k: Vec<&HalfPlane> = walls.iter().filter(|h| h.point.state == k).collect();
            assert!(!at_k.is_empty(), "state {k}");
            for h in &at_k {
                // Every plane holds the plan flown in, and the supports keep r_col and a
                // step's bow from every point of the segment.
                assert!(h.holds(&g1, &outside), "state {k}: {h:?}");
                if h.normal != [1.0, 0.0] {
                    assert!(k + 1 >= beyond, "a support at state {k}");
                    let room = h.offset - h.tolerance - m.r_col - m.bow(g1.dt[k - 1]);
                    assert!(segment.iter().all(|&y| dot(h.normal, y) <= room + 1e-9));
                }
            }
            // P up to the first state beyond the old horizon: the step from the last state
            // within it keeps P at both ends.
            let planes = at_k.iter().filter(|h| h.normal == [1.0, 0.0]).count();
            assert_eq!(planes, usize::from(k <= beyond), "state {k}");
        }
        // Every step after the old horizon has one plane at both its ends (so the bow
        // argument covers it in continuous time): the last state's or a support.
        for j in beyond..=g1.inner {
            let at = |k: usize| walls.iter().filter(move |h| h.point.state == k);
            assert!(
                at(j).any(|h| at(j - 1).any(
                    |e| (e.normal, e.offset, e.tolerance) == (h.normal, h.offset, h.tolerance)
                )),
                "step {j}: no plane at both ends"
            );
        }
        // West of the last state's plane, beyond the segment: allowed by the supports.
        let west = [-500.0, 1000.0];
        assert!(walls
            .iter()
            .filter(|h| h.point.state > beyond)
            .all(|h| dot(h.normal, west) >= h.offset));
        // A plan flown in that the planes do not hold (never: they held it) keeps them.
        let inside = Plan::brake(&g1, [0.0, 200.0], [0.0, 0.0], u_max).unwrap();
        assert_eq!(l.bounds_on(&g1, Some(&inside)), l.bounds_on(&g1, None));
    }

    /// Out of the rounds: an agent left out stops deciding and keeps no frames of rounds
    /// it is not in; one started afresh cannot be taken back as having flown a plan it
    /// never had, and leaves.
    #[test]
    fn an_agent_left_out_drops_their_frames_and_a_fresh_one_cannot_be_taken_back() {
        let s = scenario();
        let all = ids(&s);
        let mut ls = lives(&s);
        tell(&mut ls, order(&s, 0, 0, &all));
        let _ = decide(&mut ls, &s);
        let rest: Vec<AgentId> = all[1..].to_vec();
        tell(&mut ls, order(&s, 1, 0, &rest));
        let (first, others) = ls.split_at_mut(1);
        let me = &mut first[0];
        assert!(me.out && me.round().is_none(), "left out");
        // The others' frames of round 1 reach it; none is kept.
        let mut n = 0;
        while let Some(body) = others[0].poll_transmit(T0) {
            let bytes = protocol::encode(s.mission_id(), others[0].id(), &body);
            me.handle(
                T0,
                Input::Frame {
                    sender: Some(others[0].id()),
                    bytes: &bytes,
                },
            );
            n += 1;
        }
        assert!(n > 0);
        assert_eq!(me.stash.bytes, 0);
        assert_eq!(me.refused().stash_overflow, 0);
        // A fresh life taken back as having flown round 0's plan: it has none.
        let mut fresh = lives(&s).remove(0);
        let back = Rejoin {
            agent: all[0],
            since: Some(0),
        };
        let t = 2.0 * s.horizon.replan_every;
        fresh.handle(
            T0,
            round_order(&s, (2, 0, t), all.clone(), vec![], vec![back]),
        );
        match fresh.poll_event() {
            Some(Event::Stranded(why)) => assert!(why.contains("cannot be taken back"), "{why}"),
            e => panic!("expected it to leave, got {e:?}"),
        }
    }

    #[test]
    fn frames_of_a_round_not_reached_yet_wait_for_it() {
        let s = scenario();
        let all = ids(&s);
        // Together: every agent gets each order at once.
        let mut together = lives(&s);
        for r in 0..2 {
            tell(&mut together, order(&s, r, 0, &all));
            decide(&mut together, &s);
        }
        let reference: Vec<_> = together
            .iter()
            .map(|l| l.report(StageTimes::default(), 0).expect("a report"))
            .collect();
        // Apart: agent 0 hears round 1's first frames before its own order of round 1.
        let mut apart = lives(&s);
        tell(&mut apart, order(&s, 0, 0, &all));
        decide(&mut apart, &s);
        tell(&mut apart[1..], order(&s, 1, 0, &all));
        let mut early = Vec::new();
        for k in 1..apart.len() {
            while let Some(b) = apart[k].poll_transmit(T0) {
                early.push((k, protocol::encode(s.mission_id(), all[k], &b)));
            }
        }
        assert!(!early.is_empty());
        for (k, bytes) in &early {
            for (q, l) in apart.iter_mut().enumerate() {
                if q != *k {
                    let sender = Some(all[*k]);
                    l.handle(T0, Input::Frame { sender, bytes });
                }
            }
        }
        assert_eq!(apart[0].round(), Some(RoundTag { round: 0, epoch: 0 }));
        apart[0].handle(T0, order(&s, 1, 0, &all));
        let reports = decide(&mut apart, &s);
        for (a, b) in reports.iter().zip(&reference) {
            assert_eq!((a.round, a.agent), (b.round, b.agent));
            assert_eq!(a.partition, b.partition);
            assert_eq!(
                (a.p, a.v, a.k_a),
                (b.p, b.v, b.k_a),
                "flown to the window alike"
            );
            assert_eq!(a.goal, b.goal);
        }
    }
}
