//! Coalition formation (Sec. 4) as one agent's sans-IO state machine.
//!
//! [`CoalitionAgent`] runs Algorithm 1 (binary search, [`binary_search`]) around Algorithm 2
//! (MinGAP-MR with tabu learning, [`game`]) with the distributed mutex of Algorithm 5
//! ([`mutex`]), followed by the max-min improvement phase ([`improve`]). It consumes
//! messages ([`CoalitionAgent::handle_message`], [`CoalitionAgent::handle_bytes`]) and the
//! mission clock ([`CoalitionAgent::handle_timeout`]), and produces messages to broadcast
//! to its neighbours ([`CoalitionAgent::poll_transmit`]) and, at the end, a [`Decision`]. It
//! never touches a socket or a clock, and its only randomness is a seeded generator.
//!
//! Protocol, per decision round (tagged by [`RoundTag`]):
//! 1. Each agent broadcasts its [`Profile`] (its row w̄_i·, c̄_i·: Assumption 5). Profiles of
//!    agents that do not reach every member directly are relayed by whoever learns them.
//! 2. Once an agent knows every member's profile it builds the [`Instance`] and starts from
//!    the agreed initial state: r = 0, Algorithm 1's first nominal value J_LHR (Eq. 32),
//!    and the round's initial partition (the previous round's, or all void).
//! 3. Algorithm 2: an agent whose `satisfied` bit is clear computes its best response; if it
//!    differs it evolves the state (r + 1, fresh s, penalises the coalition it left), else it
//!    sets its bit. Every change is broadcast; received states are merged by D-MUTEX. With
//!    back-off slots, an agent that must wait its turn to evolve a state claims it
//!    ([`Claim`]), which spares the members after it in the state's turn order.
//! 4. When an agent holds a state with every bit set (a Nash-stable partition that is now
//!    the system-wide maximum, see [`mutex`]), it applies Algorithm 1's Table 2 and starts the
//!    next iteration from that partition. The transition is a pure function of the state,
//!    with a derived time stamp, so every agent derives the identical next state.
//!    Remark 2: an agent whose best response is the void coalition ends the iteration at
//!    once with "Condition 1 failed".
//! 5. After Algorithm 1 ends (or its guard fires), the improvement phase runs the same way
//!    in two stages: the basic neighbourhood, and once every bit is set there, the wide one
//!    from that partition (a new state derived like Alg. 1's transitions, at most
//!    [`Config::wide_budget`] evolutions); every bit set in the wide stage is the decision.

pub mod binary_search;
mod evolve;
pub mod game;
pub mod improve;
mod inbox;
pub mod mutex;
mod tables;

use tables::cache_or;
pub use tables::{TableCache, Tables};

use std::collections::VecDeque;
use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use protocol::{
    bits, AgentId, Body, Claim, Coalition, MissionId, Profile, ProfileRequest, RoundTag, Stage,
};

use crate::mission::costs::AgentState;
use crate::mission::Instance;
use crate::node::Micros;
use crate::partition::{Partition, Slot, VOID};

/// Default budget of the wide improvement stage, evolutions. On the quality suite (30–60
/// agents) the stage needs fewer; on 1 000 agents and 10 tasks an unbounded stage made
/// 2 860 more evolutions and doubled the round's time (min RSI / J_LHR 0.669 -> 0.768).
pub const WIDE_BUDGET: u32 = 64;

/// Tunables of coalition formation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Config {
    /// ε_CF of Algorithm 1.
    pub eps_cf: f64,
    /// Learning rate λ (Eq. 34).
    pub lambda: f64,
    /// Remark 2: end an iteration as soon as some agent prefers the void coalition.
    pub remark2: bool,
    /// Run the max-min improvement phase after Algorithm 1.
    pub improve: bool,
    /// The candidates of the improvement phase.
    pub neighbourhood: improve::Neighbourhood,
    /// Evolutions the wide improvement stage may make (then every agent stays).
    pub wide_budget: u32,
    /// Re-broadcast the current state this often (µs of mission time) when nothing else
    /// was sent; needed only on lossy links. `None`: never.
    pub retransmit_us: Option<u64>,
    /// Back-off slot (µs). 0: every agent evaluates every state at once, as Algorithm 2
    /// reads. Otherwise each agent evaluates a state only when its pseudo-random slot in
    /// [0, n) comes, and only if nobody evolved the state before. Either way an agent that
    /// stays sets its bit and broadcasts it, and an agent that wants to move evolves the
    /// state only on its turn (every member before it in the state's order has set its
    /// bit): the outcome is the same for any slot, delay or CPU speed, and with a slot of
    /// about one message delay most agents after the first mover never evaluate the state.
    pub slot_us: u64,
    /// With back-off slots, a mover that waits its turn claims the state ([`Claim`]) and a
    /// member after a claimer in the state's turn order stays silent on it: fewer messages
    /// when deliveries are slower than the slots, the same outcome. Claims reach the
    /// claimer's direct neighbours only (a relayed claim would be ranked at the relayer's
    /// turn). On by default.
    pub claims: bool,
}

impl Config {
    pub fn paper(eps_cf: f64, lambda: f64) -> Config {
        Config {
            eps_cf,
            lambda,
            remark2: true,
            improve: true,
            neighbourhood: improve::Neighbourhood::Wide,
            wide_budget: WIDE_BUDGET,
            retransmit_us: None,
            slot_us: 0,
            claims: true,
        }
    }
}

/// The agreed outcome of coalition formation.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// Coalition of every member (members sorted by id).
    pub partition: Partition,
    /// Iterations of Algorithm 1.
    pub iterations: u32,
    /// Whether Algorithm 1's termination guard fired.
    pub guard: bool,
    /// Evolution counter r of the final state (evolutions plus stage transitions).
    pub r: u32,
}

/// Counters of one agent, for benchmarks and logs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    /// Evolutions this agent proposed (moves in Algorithm 2 or the improvement phase).
    pub evolutions: u64,
    /// Messages this agent broadcast.
    pub sent: u64,
    /// Of them, claims of a state it waited to evolve ([`Claim`]).
    pub claims: u64,
    /// Of them, coalition states ([`Coalition`]): before its first, no member can hold a
    /// state with this agent's bit set, so none has decided the round.
    pub states: u64,
    /// Received states that dominated ours and were adopted.
    pub adopted: u64,
    /// Frames dropped: undecodable, another mission or version, a non-member sender, or
    /// contents that do not fit the round.
    pub dropped: u64,
    /// Frames of another round (stale or early).
    pub other_round: u64,
    /// Of the dropped: coalition states that do not fit the round.
    pub invalid_states: u64,
}

/// The round of coalition formation every member shares.
#[derive(Debug, Clone)]
pub struct RoundSetup<'a> {
    pub cfg: Config,
    pub mission: MissionId,
    pub tag: RoundTag,
    /// The live agents of the round (any order; sorted here).
    pub members: &'a [AgentId],
    /// R_j.
    pub requirements: Vec<f64>,
    /// The agreed starting partition, aligned with the sorted members (`None`: all void).
    pub initial: Option<Partition>,
}

/// What one agent brings into a round of coalition formation.
#[derive(Debug, Clone)]
pub struct Joining {
    pub me: AgentId,
    /// Whether its broadcasts reach every member directly.
    pub reaches_all: bool,
    /// Its profile row w̄_i·, c̄_i· (Assumption 5) and its state at the window's start.
    pub w: Vec<f64>,
    pub c: Vec<f64>,
    pub state: AgentState,
    /// Its own seed (its random time stamps).
    pub seed: u64,
}

/// The largest evolution counter r (and Algorithm 1 iteration count) a state may carry. A
/// round's honest agents stay far below it (hundreds to thousands of evolutions); a state
/// from the network beyond it is refused, so that counting on from it cannot overflow and a
/// forged state cannot win the merge by an absurd r.
pub const MAX_EVOLUTIONS: u32 = 1 << 20;

/// One agent's coalition-formation state machine for one decision round.
pub struct CoalitionAgent {
    cfg: Config,
    mission: MissionId,
    tag: RoundTag,
    me: usize,
    members: Arc<[AgentId]>,
    n_tasks: usize,
    requirements: Vec<f64>,
    profiles: Vec<Option<(Vec<f64>, Vec<f64>)>>,
    /// Members' states from their profiles (kept after the instance is built).
    states: Vec<Option<AgentState>>,
    /// Members known to reach every member directly (their bits need no relaying).
    direct: Vec<bool>,
    n_profiles: usize,
    own: Profile,
    initial: Partition,
    tables: Option<Arc<Tables>>,
    cache: Option<TableCache>,
    state: Option<Arc<Coalition>>,
    /// Dominant state received before the instance was complete.
    early: Option<Arc<Coalition>>,
    learnt: Vec<f64>,
    learnt_iter: Option<u32>,
    rng: ChaCha8Rng,
    out: VecDeque<Body>,
    /// The state changed in a way neighbours must hear about.
    changed: bool,
    /// The state changed: the decision logic must run.
    dirty: bool,
    /// Bits were merged that neighbours may not have heard from their owners.
    relay: bool,
    /// Every member reaches every other one directly (no relaying needed).
    all_direct: bool,
    /// The evaluation waiting for this agent's slot: (key of the state, when, when the state
    /// arrived).
    pending_eval: Option<(mutex::Key, Micros)>,
    /// The key whose evaluation slot has come.
    fire: Option<mutex::Key>,
    /// This agent's move on the state of this key, waiting for its turn (see `my_turn`),
    /// with the members before it in that state's turn order.
    waiting: Option<(mutex::Key, Partition, bool, Vec<usize>)>,
    /// When the held-back broadcast of the current state goes out.
    pending_send: Option<Micros>,
    /// The earliest member in the current state's turn order known to want to evolve it
    /// (from its [`Claim`]): (key of the state, that member's turn). It applies only to the
    /// state of its key, so it needs no reset when the state changes.
    claim: Option<(mutex::Key, (u64, AgentId))>,
    evaluator: Option<game::Evaluator>,
    improver: improve::Improver,
    started: bool,
    /// A profile request was relayed in the current retransmission period.
    request_relayed: bool,
    /// Members whose profile this agent re-sent in the current retransmission period: each
    /// is answered once per period however many requests come (no amplification).
    answered: Vec<u64>,
    decision: Option<Decision>,
    next_retransmit: Option<Micros>,
    stats: Stats,
}

impl CoalitionAgent {
    /// Creates the state machine of agent `own.me` for `round`.
    pub fn new(round: RoundSetup, own: Joining) -> Result<CoalitionAgent, String> {
        let RoundSetup {
            cfg,
            mission,
            tag,
            members,
            requirements,
            initial,
        } = round;
        let Joining {
            me,
            reaches_all,
            w: own_w,
            c: own_c,
            state: own_state,
            seed,
        } = own;
        let mut members = members.to_vec();
        members.sort_unstable();
        members.dedup();
        let my = members
            .binary_search(&me)
            .map_err(|_| format!("agent {me} is not a member of the round"))?;
        let n_tasks = requirements.len();
        if own_w.len() != n_tasks || own_c.len() != n_tasks {
            return Err(format!(
                "profile of agent {me} has {} / {} entries for {n_tasks} tasks",
                own_w.len(),
                own_c.len()
            ));
        }
        let initial = initial.unwrap_or_else(|| vec![VOID; members.len()]);
        if initial.len() != members.len() || initial.iter().any(|&s| s as usize > n_tasks) {
            return Err("initial partition does not fit the members and tasks".into());
        }
        let own = Profile {
            tag,
            owner: me,
            reaches_all,
            w: own_w.clone(),
            c: own_c.clone(),
            position: own_state.position,
            k_a: own_state.k_a,
        };
        let mut profiles = vec![None; members.len()];
        profiles[my] = Some((own_w, own_c));
        let mut states = vec![None; members.len()];
        states[my] = Some(own_state);
        let answered = vec![0; bits::words(members.len())];
        let mut direct = vec![false; members.len()];
        direct[my] = reaches_all;
        let mut agent = CoalitionAgent {
            cfg,
            mission,
            tag,
            me: my,
            members: members.into(),
            n_tasks,
            requirements,
            profiles,
            states,
            direct,
            n_profiles: 1,
            own,
            initial,
            tables: None,
            cache: None,
            state: None,
            early: None,
            learnt: Vec::new(),
            learnt_iter: None,
            rng: ChaCha8Rng::seed_from_u64(seed),
            out: VecDeque::new(),
            changed: false,
            dirty: false,
            relay: false,
            all_direct: false,
            pending_eval: None,
            fire: None,
            waiting: None,
            pending_send: None,
            claim: None,
            evaluator: None,
            improver: improve::Improver::default(),
            started: false,
            request_relayed: false,
            answered,
            decision: None,
            next_retransmit: None,
            stats: Stats::default(),
        };
        agent.try_build_instance();
        Ok(agent)
    }

    /// Shares the immutable tables (instance, MinGreedy orders) with other agents of the
    /// same process that derive identical ones. Only an in-process driver needs this: it
    /// changes no result (tables are shared only when equal), only memory and cache use.
    pub fn with_table_cache(mut self, cache: TableCache) -> Self {
        self.members = cache.intern_members(self.members.clone());
        self.cache = Some(cache);
        if let Some(t) = self.tables.take() {
            self.tables = Some(cache_or(&self.cache, t));
        }
        self
    }

    pub fn id(&self) -> AgentId {
        self.members[self.me]
    }
    pub fn members(&self) -> &[AgentId] {
        &self.members
    }
    pub fn tag(&self) -> RoundTag {
        self.tag
    }
    pub fn decision(&self) -> Option<&Decision> {
        self.decision.as_ref()
    }
    pub fn instance(&self) -> Option<&Instance> {
        self.tables.as_deref().map(|t| &t.inst)
    }
    /// Every member's state from its profile (members sorted by id), once all are in.
    pub fn member_states(&self) -> Option<Vec<AgentState>> {
        self.states.iter().copied().collect()
    }
    pub fn stats(&self) -> Stats {
        self.stats
    }
    /// The current state (for observers and tests).
    pub fn state(&self) -> Option<&Coalition> {
        self.state.as_deref()
    }

    /// Decodes a frame and handles it; undecodable frames and frames of another mission or
    /// version are counted and dropped.
    pub fn handle_bytes(&mut self, now: Micros, bytes: &[u8]) {
        match protocol::decode(bytes, self.mission) {
            Ok(f) => self.handle_message(now, f.from, &f.body),
            Err(_) => self.stats.dropped += 1,
        }
    }

    fn member_index(&self, id: AgentId) -> Option<usize> {
        // Ids are usually the members' indices (0..n): one load instead of a search. This
        // runs on every delivery; with 1 000 agents in one process, each with its own
        // member list, the binary search's cache misses were 44 % of coalition formation.
        let guess = id as usize;
        if self.members.get(guess) == Some(&id) {
            return Some(guess);
        }
        self.members.binary_search(&id).ok()
    }

    /// Handles a message received from `from`.
    pub fn handle_message(&mut self, _now: Micros, from: AgentId, body: &Body) {
        let Some(k) = self.member_index(from) else {
            self.stats.dropped += 1;
            return;
        };
        match body {
            Body::Profile(p) => self.on_profile(p),
            Body::ProfileRequest(r) => self.on_request(r),
            Body::Coalition(c) => self.on_coalition(c),
            Body::Claim(c) => self.on_claim(k, c),
            // Path planning's messages are not for this state machine.
            Body::Nominal(_) | Body::Ready(_) => self.stats.dropped += 1,
        }
    }

    /// Advances the timers: proposal back-off, held-back broadcasts, retransmission.
    pub fn handle_timeout(&mut self, now: Micros) {
        if let Some((key, at)) = self.pending_eval {
            if now >= at {
                self.fire = Some(key);
            }
        }
        if self.pending_send.is_some_and(|t| now >= t) {
            self.pending_send = None;
            self.changed = true;
        }
        let Some(period) = self.cfg.retransmit_us else {
            return;
        };
        if self.next_retransmit.is_some_and(|t| now >= t) {
            if let Some(s) = &self.state {
                self.out.push_back(Body::Coalition(s.clone()));
            }
            if self.n_profiles < self.members.len() {
                let mut missing = vec![0u64; bits::words(self.members.len())];
                for (k, p) in self.profiles.iter().enumerate() {
                    if p.is_none() {
                        bits::set(&mut missing, k);
                    }
                }
                self.out.push_back(Body::ProfileRequest(ProfileRequest {
                    tag: self.tag,
                    missing,
                }));
                self.out.push_back(Body::Profile(self.own.clone()));
            }
            self.request_relayed = false;
            self.answered.fill(0);
            self.next_retransmit = Some(now + period);
        }
    }

    /// When [`handle_timeout`](Self::handle_timeout) next wants to run.
    pub fn poll_timeout(&self) -> Option<Micros> {
        [
            self.next_retransmit,
            self.pending_send,
            self.pending_eval
                .filter(|_| self.fire.is_none())
                .map(|x| x.1),
        ]
        .into_iter()
        .flatten()
        .min()
    }

    /// Runs pending work and returns the next message to broadcast to the neighbours.
    pub fn poll_transmit(&mut self, now: Micros) -> Option<Body> {
        if !self.started {
            self.started = true;
            self.out.push_front(Body::Profile(self.own.clone()));
            if let Some(p) = self.cfg.retransmit_us {
                self.next_retransmit = Some(now + p);
            }
        }
        self.process(now);
        let b = self.out.pop_front();
        if let Some(body) = &b {
            self.stats.sent += 1;
            if matches!(body, Body::Coalition(_)) {
                self.stats.states += 1;
            }
            if let Some(p) = self.cfg.retransmit_us {
                self.next_retransmit = Some(now + p);
            }
        }
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SLOT: u64 = 1_000;

    /// Six members that know each other's profiles, on the round's first state (every
    /// member void, and every one wants to join a task), in their turn order on that state,
    /// and what they sent once they knew the profiles.
    fn joined(slot_us: u64) -> (Vec<CoalitionAgent>, Vec<Body>) {
        joined_on(slot_us, None)
    }

    /// [`joined`] from the initial partition `initial`.
    fn joined_on(slot_us: u64, initial: Option<Partition>) -> (Vec<CoalitionAgent>, Vec<Body>) {
        let ids: Vec<AgentId> = (0..6).collect();
        let mut cfg = Config::paper(0.05, 0.5);
        cfg.slot_us = slot_us;
        let mut agents: Vec<CoalitionAgent> = ids
            .iter()
            .map(|&i| {
                let x = f64::from(i);
                let round = RoundSetup {
                    cfg,
                    mission: 1,
                    tag: RoundTag { round: 0, epoch: 0 },
                    members: &ids,
                    requirements: vec![2.0, 2.0],
                    initial: initial.clone(),
                };
                let own = Joining {
                    me: i,
                    reaches_all: true,
                    w: vec![1.0 + 0.1 * x, 1.2 - 0.1 * x],
                    c: vec![1.0, 1.0],
                    state: AgentState {
                        position: [x, 0.0],
                        k_a: 0.0,
                    },
                    seed: u64::from(i),
                };
                CoalitionAgent::new(round, own).expect("a member")
            })
            .collect();
        let profiles: Vec<Body> = agents
            .iter_mut()
            .map(|a| a.poll_transmit(Micros::ZERO).expect("its profile"))
            .collect();
        let mut sent = Vec::new();
        for a in &mut agents {
            for (from, p) in profiles.iter().enumerate() {
                a.handle_message(Micros::ZERO, from as AgentId, p);
            }
            assert!(a.state().is_some(), "every profile is known");
            sent.extend(std::iter::from_fn(|| a.poll_transmit(Micros::ZERO)));
        }
        let turn = |a: &CoalitionAgent| a.rank(a.state().expect("a state"), a.me);
        agents.sort_by_key(turn);
        (agents, sent)
    }

    /// [`joined`] with back-off slots: nobody has spoken yet.
    fn members(slot_us: u64) -> Vec<CoalitionAgent> {
        let (agents, sent) = joined(slot_us);
        assert_eq!(sent, vec![], "nothing to say before the slots");
        agents
    }

    /// What the agent sends at its evaluation slot on the current state, which it holds
    /// since `since`.
    fn at_slot_since(a: &mut CoalitionAgent, since: Micros) -> Vec<Body> {
        let at = since + a.backoff(a.state().expect("a state"));
        a.handle_timeout(at);
        std::iter::from_fn(|| a.poll_transmit(at)).collect()
    }

    /// [`at_slot_since`] for a state held from the start.
    fn at_slot(a: &mut CoalitionAgent) -> Vec<Body> {
        at_slot_since(a, Micros::ZERO)
    }

    /// The agent's id and its claim of the state it holds.
    fn claim_of(a: &CoalitionAgent) -> (AgentId, Body) {
        (a.id(), Body::Claim(Claim::of(a.state().expect("a state"))))
    }

    #[test]
    fn a_mover_that_must_wait_its_turn_claims_the_state() {
        let mut agents = members(SLOT);
        // The first in the turn order has no one to wait for: it evolves the state.
        let first = at_slot(&mut agents[0]);
        assert!(
            matches!(&first[..], [Body::Coalition(c)] if c.r >= 1),
            "{first:?}"
        );
        // Every later one wants to move too and waits: it claims the state it holds.
        for a in &mut agents[1..] {
            let (_, claim) = claim_of(a);
            assert_eq!(at_slot(a), vec![claim]);
            assert_eq!(a.stats().claims, 1);
        }
    }

    #[test]
    fn a_claim_silences_only_the_members_after_the_claimer() {
        let mut agents = members(SLOT);
        let (claimer, claim) = claim_of(&agents[2]);
        for (k, a) in agents.iter_mut().enumerate() {
            if k == 2 {
                continue;
            }
            a.handle_message(Micros::ZERO, claimer, &claim);
            let out = at_slot(a);
            if k < 2 {
                // Before the claimer: it acts as without the claim (moves or claims).
                assert!(!out.is_empty(), "member {k} of the turn order said nothing");
            } else {
                assert_eq!(
                    out,
                    vec![],
                    "member {k} of the turn order spoke after a claim"
                );
                assert_eq!(a.stats().claims, 0);
            }
        }
    }

    /// Whether the agent, at its slot on the state it holds, says it stays (broadcasts the
    /// state with its own bit set).
    fn stays(out: &[Body], a: &CoalitionAgent) -> bool {
        let r = a.state().expect("a state").r;
        matches!(out, [Body::Coalition(c)] if c.r == r && bits::get(&c.satisfied, a.me))
    }

    #[test]
    fn a_claim_silences_a_member_that_would_stay() {
        // From a partition on which some members stay: find one with an earlier member.
        let initial = Some(vec![1, 2, 1, 2, 1, 2]);
        let (mut free, _) = joined_on(SLOT, initial.clone());
        let acts: Vec<Vec<Body>> = free.iter_mut().map(at_slot).collect();
        let stayer = (1..free.len())
            .find(|&k| stays(&acts[k], &free[k]))
            .expect("a member after the first that stays");
        let (mut agents, sent) = joined_on(SLOT, initial);
        assert_eq!(sent, vec![]);
        let (claimer, claim) = claim_of(&agents[0]);
        let a = &mut agents[stayer];
        a.handle_message(Micros::ZERO, claimer, &claim);
        assert_eq!(at_slot(a), vec![], "it said it stays after a claim");
    }

    #[test]
    fn a_silenced_member_acts_on_the_next_state() {
        let mut agents = members(SLOT);
        let (claimer, claim) = claim_of(&agents[1]);
        let evolved = at_slot(&mut agents[0]);
        let first = agents[0].id();
        let a = &mut agents[3];
        a.handle_message(Micros::ZERO, claimer, &claim);
        assert_eq!(at_slot(a), vec![]);
        // The first mover's evolution arrives: a new state, which the claim does not
        // concern; the member acts on it at its slot (it wants to move too: it claims it,
        // or evolves it when nobody is before it).
        let now = Micros(a.backoff(a.state().expect("a state")));
        for b in &evolved {
            a.handle_message(now, first, b);
        }
        assert!(
            a.state().is_some_and(|s| s.r > 0),
            "it took up the evolution"
        );
        assert_eq!(a.poll_transmit(now), None, "nothing before its slot");
        let out = at_slot_since(a, now);
        assert!(!out.is_empty(), "it said nothing on the next state");
    }

    #[test]
    fn a_waiting_mover_gives_way_to_an_earlier_claim() {
        let mut agents = members(SLOT);
        let (claimer, early) = claim_of(&agents[1]);
        let a = &mut agents[4];
        let (_, own) = claim_of(a);
        assert_eq!(at_slot(a), vec![own], "it claims and waits");
        a.handle_message(Micros::ZERO, claimer, &early);
        assert_eq!(a.poll_transmit(Micros::ZERO), None);
        assert!(
            a.waiting.is_none(),
            "it still waits on a state it cannot evolve"
        );
    }

    #[test]
    fn without_the_switch_nobody_claims_or_is_silenced() {
        let mut agents = members(SLOT);
        for a in &mut agents {
            a.cfg.claims = false;
        }
        let (claimer, claim) = claim_of(&agents[1]);
        for a in &mut agents[2..] {
            a.handle_message(Micros::ZERO, claimer, &claim);
            let out = at_slot(a);
            assert!(out.is_empty(), "a waiting mover said {out:?}");
            assert!(a.waiting.is_some(), "it was silenced");
        }
    }

    #[test]
    fn claims_that_do_not_fit_are_ignored() {
        let mut agents = members(SLOT);
        let last = agents.len() - 1;
        let (first, claim) = claim_of(&agents[0]);
        let Body::Claim(c) = claim else {
            unreachable!()
        };
        let a = &mut agents[last];
        // From a non-member, of another state, of another round: none silences it.
        a.handle_message(Micros::ZERO, 99, &Body::Claim(c));
        assert_eq!(a.stats().dropped, 1);
        let other_state = Claim { s: c.s ^ 1, ..c };
        a.handle_message(Micros::ZERO, first, &Body::Claim(other_state));
        let other_round = Claim {
            tag: RoundTag { round: 1, epoch: 0 },
            ..c
        };
        a.handle_message(Micros::ZERO, first, &Body::Claim(other_round));
        assert_eq!(a.stats().other_round, 1);
        let (_, own) = claim_of(a);
        assert_eq!(at_slot(a), vec![own]);
    }

    #[test]
    fn without_slots_nobody_claims() {
        // Every member evaluates the first state at once; the first in the turn order
        // evolves it, the others wait in silence.
        let (agents, sent) = joined(0);
        assert!(
            matches!(&sent[..], [Body::Coalition(c)] if c.r >= 1),
            "{sent:?}"
        );
        assert!(agents.iter().all(|a| a.stats().claims == 0));
    }
}
