//! How an agent evolves the round's coalition state: its turn and back-off slot on a state,
//! its best response (Alg. 2), the state it proposes, Algorithm 1's transitions and the
//! improvement phase's widening — the decision logic [`CoalitionAgent`] runs after every
//! input.

use protocol::{bits, AgentId, Coalition, SearchState, Stage};
use rand::Rng;

use super::*;

impl CoalitionAgent {
    /// Pseudo-random evaluation slot of this agent on state `st`: a whole number of slots
    /// in [0, n), derived from the state and the agent, so that of the agents that want to
    /// move the one with the earliest slot usually evolves the state alone and the others
    /// see its evolution before their own slot comes.
    pub(super) fn backoff(&self, st: &Coalition) -> u64 {
        self.rank(st, self.me).0 * self.cfg.slot_us
    }

    /// Member k's turn on state `st`: (slot in [0, n), id), a pseudo-random order of the
    /// members derived from the state.
    pub(super) fn rank(&self, st: &Coalition, k: usize) -> (u64, AgentId) {
        self.rank_on(mutex::key(st), k)
    }

    /// Member k's turn on the state of key (r, s, proposer): see [`Self::rank`].
    pub(super) fn rank_on(&self, (r, s, _): mutex::Key, k: usize) -> (u64, AgentId) {
        let id = self.members[k];
        let h = mutex::mix(
            s ^ u64::from(r).rotate_left(32) ^ u64::from(id).wrapping_mul(0x9e37_79b9_7f4a_7c15),
        );
        (h % self.members.len() as u64, id)
    }

    /// Whether this agent may evolve `st`: every member before it in the state's turn order
    /// has set its bit (declared it stays). Of the agents that want to move, only the first
    /// in that order ever evolves a state, so the run of Algorithm 2 (and the round's
    /// outcome) is a function of the instance and the seeds alone, whatever the message
    /// delays and the CPU speed: the in-process simulator and the agent processes agree.
    /// The back-off slots and the claims only save messages (agents after the first mover
    /// rarely evaluate; a claim silences only members after the claimer, and every claimer
    /// is at or after the first mover).
    pub(super) fn my_turn(st: &Coalition, before: &[usize]) -> bool {
        before.iter().all(|&k| bits::get(&st.satisfied, k))
    }

    /// The members before this agent in `st`'s turn order.
    pub(super) fn predecessors(&self, st: &Coalition) -> Vec<usize> {
        let mine = self.rank(st, self.me);
        (0..self.members.len())
            .filter(|&k| k != self.me && self.rank(st, k) < mine)
            .collect()
    }

    /// This agent's own decision on `st`: a new partition to propose (with Remark 2's
    /// notice flag), or `None` when it is satisfied.
    pub(super) fn evaluate(
        &mut self,
        inst: &Instance,
        orders: &game::Orders,
        st: &Coalition,
    ) -> Option<(Partition, bool)> {
        match st.stage {
            Stage::Game { iter } => {
                if self.learnt_iter != Some(iter) {
                    self.learnt = (0..self.n_tasks).map(|j| inst.c(self.me, j)).collect();
                    self.learnt_iter = Some(iter);
                }
                let ev = self
                    .evaluator
                    .get_or_insert_with(|| game::Evaluator::new(inst, self.me));
                let j_star =
                    ev.best_response(inst, orders, &st.partition, &self.learnt, st.search.nominal);
                let notice = self.cfg.remark2 && j_star == VOID && inst.useful(self.me);
                if j_star != st.partition[self.me] || notice {
                    let mut p = st.partition.to_vec();
                    p[self.me] = j_star;
                    Some((p, notice))
                } else {
                    None
                }
            }
            Stage::Improve { wide, .. } => {
                // The wide stage's budget of evolutions is spent: everyone stays.
                let spent = wide.is_some_and(|r0| st.r.saturating_sub(r0) >= self.cfg.wide_budget);
                if self.cfg.improve && !spent {
                    let hood = if wide.is_some() {
                        improve::Neighbourhood::Wide
                    } else {
                        improve::Neighbourhood::Basic
                    };
                    self.improver
                        .best_move(inst, &st.partition, self.me, hood)
                        .map(|p| (p, false))
                } else {
                    None
                }
            }
        }
    }

    /// Evolves `st` into the proposal (Alg. 2, lines 10–16), or for Remark 2's notice
    /// straight into the next iteration.
    pub(super) fn evolve(
        &mut self,
        inst: &Instance,
        st: &Coalition,
        p: Partition,
        notice: bool,
    ) -> Coalition {
        let n = self.members.len();
        if let Stage::Game { .. } = st.stage {
            let left = st.partition[self.me];
            if left != p[self.me] {
                game::penalise(inst, &mut self.learnt, self.me, left, self.cfg.lambda);
            }
        }
        let mut satisfied = vec![0u64; bits::words(n)];
        bits::set(&mut satisfied, self.me);
        let evolved = Coalition {
            tag: self.tag,
            r: st.r + 1,
            s: self.rng.random::<u64>(),
            proposer: self.members[self.me],
            stage: st.stage,
            search: st.search.clone(),
            partition: Arc::new(p),
            satisfied,
        };
        self.stats.evolutions += 1;
        match (notice, st.stage) {
            (true, Stage::Game { iter }) => {
                let next = binary_search::conclude(
                    inst,
                    &evolved.search,
                    &evolved.partition,
                    true,
                    self.cfg.eps_cf,
                );
                self.transition(&evolved, iter, next)
            }
            _ => evolved,
        }
    }

    /// Runs the decision logic until the state needs input from others or a timer.
    pub(super) fn process(&mut self, now: Micros) {
        if !self.dirty && !self.changed && self.fire.is_none() {
            return;
        }
        // A fired evaluation timer is handled by the loop below.
        self.dirty = false;
        let Some(tables) = self.tables.clone() else {
            return;
        };
        let (inst, orders) = (&tables.inst, &tables.orders);
        let n = self.members.len();
        let mut urgent = false;
        // Each pass either changes the state or stops; bound the passes defensively.
        for _ in 0..(4 * n + 64) {
            if self.decision.is_some() {
                break;
            }
            let Some(st) = self.state.clone() else { break };
            if bits::all(&st.satisfied, n) {
                // Commit point (see `mutex`): every agent derives the same next state.
                self.pending_eval = None;
                self.fire = None;
                self.waiting = None;
                match st.stage {
                    Stage::Game { iter } => {
                        let next = binary_search::conclude(
                            inst,
                            &st.search,
                            &st.partition,
                            false,
                            self.cfg.eps_cf,
                        );
                        self.state = Some(Arc::new(self.transition(&st, iter, next)));
                        urgent = true;
                        continue;
                    }
                    Stage::Improve {
                        iterations,
                        guard,
                        wide: None,
                    } if self.cfg.improve
                        && self.cfg.neighbourhood == improve::Neighbourhood::Wide =>
                    {
                        // The basic neighbourhood is settled: search the wide one from here.
                        self.state = Some(Arc::new(self.widen(&st, iterations, guard)));
                        urgent = true;
                        continue;
                    }
                    Stage::Improve {
                        iterations, guard, ..
                    } => {
                        self.decision = Some(Decision {
                            partition: st.partition.to_vec(),
                            iterations,
                            guard,
                            r: st.r,
                        });
                        urgent = true;
                        break;
                    }
                }
            }
            if bits::get(&st.satisfied, self.me) {
                break;
            }
            let key = mutex::key(&st);
            // A member before this one in the state's turn order wants to evolve it (its
            // `Claim`): the state will not stand, so this agent neither evaluates it nor
            // says it stays on it. Whoever moves first is unchanged: every claimer is at or
            // after the first mover, so no claim silences a member before it.
            if self
                .claim
                .is_some_and(|(k, t)| k == key && t < self.rank(&st, self.me))
            {
                self.pending_eval = None;
                self.fire = None;
                self.waiting = None;
                break;
            }
            // A move already found on this state waits for its turn (`my_turn`).
            if let Some((k, _, _, before)) = &self.waiting {
                if *k == key {
                    if !Self::my_turn(&st, before) {
                        break;
                    }
                    let (_, p, notice, _) = self.waiting.take().expect("waiting");
                    let next = self.evolve(inst, &st, p, notice);
                    self.state = Some(Arc::new(next));
                    urgent = true;
                    continue;
                }
                self.waiting = None;
            }
            // With back-off slots the agent looks at a state only when its slot comes, and
            // only if nobody evolved the state before: most agents never evaluate most
            // states.
            let due = self.cfg.slot_us == 0 || self.fire == Some(key);
            if !due {
                if self.pending_eval.is_none_or(|x| x.0 != key) {
                    self.pending_eval = Some((key, now + self.backoff(&st)));
                }
                break;
            }
            self.fire = None;
            self.pending_eval = None;
            match self.evaluate(inst, orders, &st) {
                None => {
                    // It stays: its bit goes out at once (the agents after it in the turn
                    // order wait for it).
                    let s = Arc::make_mut(self.state.as_mut().expect("state present"));
                    bits::set(&mut s.satisfied, self.me);
                    self.changed = true;
                }
                Some((p, notice)) => {
                    let before = self.predecessors(&st);
                    // With back-off slots, the members after it that have not yet looked
                    // at the state need not: it claims the state while it waits its turn.
                    if self.cfg.claims && self.cfg.slot_us > 0 && !Self::my_turn(&st, &before) {
                        self.out.push_back(Body::Claim(Claim::of(&st)));
                        self.stats.claims += 1;
                    }
                    self.waiting = Some((key, p, notice, before));
                }
            }
        }
        if self.relay {
            self.relay = false;
            if self.cfg.slot_us == 0 {
                self.changed = true;
            } else {
                let at = now + self.cfg.slot_us;
                self.pending_send = Some(self.pending_send.map_or(at, |t| t.min(at)));
            }
        }
        if urgent || self.changed {
            self.changed = false;
            self.pending_send = None;
            if let Some(s) = &self.state {
                self.out.push_back(Body::Coalition(s.clone()));
            }
        }
    }

    /// The wide improvement stage from the settled basic one (a pure function of `from`).
    pub(super) fn widen(&self, from: &Coalition, iterations: u32, guard: bool) -> Coalition {
        let stage = Stage::Improve {
            iterations,
            guard,
            wide: Some(from.r + 1),
        };
        self.derived(from, stage, from.search.clone(), from.partition.clone())
    }

    /// The state every agent derives alike at a commit point on `from`: one evolution
    /// later, a time stamp derived from `from`, no proposer, no bit set.
    pub(super) fn derived(
        &self,
        from: &Coalition,
        stage: Stage,
        search: SearchState,
        partition: Arc<Vec<Slot>>,
    ) -> Coalition {
        Coalition {
            tag: self.tag,
            r: from.r + 1,
            s: mutex::mix(from.s ^ u64::from(from.r).rotate_left(32) ^ u64::from(from.proposer)),
            proposer: AgentId::MAX,
            stage,
            search,
            partition,
            satisfied: vec![0; bits::words(self.members.len())],
        }
    }

    /// The state after Algorithm 1 concluded on `from` (a pure function of `from`).
    pub(super) fn transition(
        &self,
        from: &Coalition,
        iter: u32,
        next: binary_search::Next,
    ) -> Coalition {
        let (stage, search, partition) = match next {
            binary_search::Next::Iterate(s) => {
                (Stage::Game { iter: iter + 1 }, s, from.partition.clone())
            }
            binary_search::Next::Done { partition, guard } => (
                Stage::Improve {
                    iterations: iter + 1,
                    guard,
                    wide: None,
                },
                SearchState {
                    best: None,
                    ..from.search.clone()
                },
                Arc::new(partition),
            ),
        };
        self.derived(from, stage, search, partition)
    }
}
