//! What an agent does with each message of the round: profiles (and requests for missing
//! ones), coalition states merged by D-MUTEX (Alg. 5), and the instance built once every
//! member's profile is known.

use super::*;

impl CoalitionAgent {
    pub(super) fn valid_rows(&self, w: &[f64], c: &[f64]) -> bool {
        w.len() == self.n_tasks
            && c.len() == self.n_tasks
            && w.iter().chain(c).all(|x| x.is_finite())
    }

    pub(super) fn on_profile(&mut self, p: &Profile) {
        if p.tag != self.tag {
            self.stats.other_round += 1;
            return;
        }
        let Some(k) = self.member_index(p.owner) else {
            self.stats.dropped += 1;
            return;
        };
        let state_ok = p.position.iter().all(|x| x.is_finite()) && p.k_a.is_finite();
        if !(self.valid_rows(&p.w, &p.c) && state_ok) {
            self.stats.dropped += 1;
            return;
        }
        if self.tables.is_none() && self.profiles[k].is_none() {
            self.profiles[k] = Some((p.w.clone(), p.c.clone()));
            self.states[k] = Some(AgentState {
                position: p.position,
                k_a: p.k_a,
            });
            self.direct[k] = p.reaches_all;
            self.n_profiles += 1;
            if !p.reaches_all {
                self.out.push_back(Body::Profile(p.clone()));
            }
            self.try_build_instance();
        }
    }

    pub(super) fn on_request(&mut self, r: &ProfileRequest) {
        if r.tag != self.tag {
            self.stats.other_round += 1;
            return;
        }
        if r.missing.len() != bits::words(self.members.len()) {
            self.stats.dropped += 1;
            return;
        }
        // Relay the request once per retransmission period: on a directed graph the agents
        // that can answer need not hear the requester directly.
        if !self.request_relayed {
            self.request_relayed = true;
            self.out.push_back(Body::ProfileRequest(r.clone()));
        }
        for k in 0..self.members.len() {
            if !bits::get(&r.missing, k) || bits::get(&self.answered, k) {
                continue;
            }
            bits::set(&mut self.answered, k);
            let row = match (&self.tables, self.profiles.get(k)) {
                (Some(t), _) => Some((
                    (0..self.n_tasks).map(|j| t.inst.w(k, j)).collect(),
                    (0..self.n_tasks).map(|j| t.inst.c(k, j)).collect(),
                )),
                (None, Some(Some((w, c)))) => Some((w.clone(), c.clone())),
                _ => None,
            };
            if let (Some((w, c)), Some(Some(st))) = (row, self.states.get(k)) {
                self.out.push_back(Body::Profile(Profile {
                    tag: self.tag,
                    owner: self.members[k],
                    reaches_all: false,
                    w,
                    c,
                    position: st.position,
                    k_a: st.k_a,
                }));
            }
        }
    }

    pub(super) fn valid_state(&self, c: &Coalition) -> bool {
        let n = self.members.len();
        // A max-reduction (vectorises) rather than an early-exit scan: this runs on every
        // adopted state.
        let ok_part = |p: &[Slot]| {
            p.len() == n && p.iter().fold(0, |m, &s| m.max(s)) as usize <= self.n_tasks
        };
        let counters_ok = match c.stage {
            Stage::Game { iter } => iter <= MAX_EVOLUTIONS,
            Stage::Improve {
                iterations, wide, ..
            } => iterations <= MAX_EVOLUTIONS && wide.is_none_or(|w| w <= c.r),
        };
        c.r <= MAX_EVOLUTIONS
            && counters_ok
            && ok_part(&c.partition)
            && c.satisfied.len() == bits::words(n)
            && c.search.nominal.is_finite()
            && c.search.beta.is_finite()
            // Zero when J_LHR is: no member brings anything to any task.
            && c.search.beta >= 0.0
            && c.search
                .best
                .as_ref()
                .is_none_or(|b| ok_part(&b.partition) && b.min_rsi.is_finite())
    }

    pub(super) fn on_coalition(&mut self, c: &Arc<Coalition>) {
        if c.tag != self.tag {
            self.stats.other_round += 1;
            return;
        }
        let slot = if self.state.is_some() {
            &self.state
        } else {
            &self.early
        };
        let order = slot.as_ref().map(|cur| mutex::compare(c, cur));
        if order == Some(std::cmp::Ordering::Less) {
            return;
        }
        // An equal key only contributes its satisfied bits; anything else is validated whole.
        let fits = if order == Some(std::cmp::Ordering::Equal) {
            c.satisfied.len() == bits::words(self.members.len())
        } else {
            self.valid_state(c)
        };
        if !fits {
            self.stats.dropped += 1;
            self.stats.invalid_states += 1;
            return;
        }
        let slot = if self.state.is_some() {
            &mut self.state
        } else {
            &mut self.early
        };
        match (order, slot) {
            (Some(std::cmp::Ordering::Equal), Some(cur)) => {
                // D-MUTEX, equal keys: the same state; merge the satisfied bits. Bits of
                // members that reach everyone directly need no relaying by us.
                let mut gained = false;
                let mut relay = false;
                for (w, (a, b)) in cur.satisfied.iter().zip(&c.satisfied).enumerate() {
                    let new = b & !a;
                    if new != 0 {
                        gained = true;
                        relay |= !self.all_direct
                            && (0..64).any(|bit| {
                                new >> bit & 1 == 1
                                    && !self.direct.get(w * 64 + bit).copied().unwrap_or(false)
                            });
                    }
                }
                if gained {
                    let s = Arc::make_mut(cur);
                    mutex::merge_satisfied(&mut s.satisfied, &c.satisfied);
                    self.dirty = true;
                    self.relay |= relay;
                }
            }
            (_, slot) => {
                *slot = Some(c.clone());
                self.stats.adopted += 1;
                self.dirty = true;
                // What we planned for the old state is moot.
                self.pending_eval = None;
                self.fire = None;
                self.waiting = None;
                self.pending_send = None;
                // Forward it unless its maker reached everyone directly.
                self.changed |= !self.all_direct;
            }
        }
    }

    /// A member `from` wants to evolve the state of the claim's key: remembered for the
    /// current state only (a claim on another state is moot, or early and not needed: it
    /// only saves messages).
    pub(super) fn on_claim(&mut self, from: usize, c: &Claim) {
        if c.tag != self.tag {
            self.stats.other_round += 1;
            return;
        }
        if !self.cfg.claims {
            return;
        }
        let Some(key) = self
            .state
            .as_ref()
            .filter(|st| Claim::of(st) == *c)
            .map(|st| mutex::key(st))
        else {
            return;
        };
        let turn = self.rank_on(key, from);
        if self.claim.is_none_or(|(k, t)| k != key || turn < t) {
            self.claim = Some((key, turn));
            self.dirty = true;
        }
    }

    pub(super) fn try_build_instance(&mut self) {
        if self.tables.is_some() || self.n_profiles < self.members.len() {
            return;
        }
        // The table moves into the instance; answers to profile requests read it from there.
        let rows: Vec<(Vec<f64>, Vec<f64>)> = std::mem::take(&mut self.profiles)
            .into_iter()
            .map(Option::unwrap_or_default)
            .collect();
        let inst = Instance::from_rows(&rows, self.requirements.clone());
        let n = self.members.len();
        let initial = Arc::new(Coalition {
            tag: self.tag,
            r: 0,
            s: 0,
            proposer: 0,
            stage: Stage::Game { iter: 0 },
            search: binary_search::start(inst.lhr()),
            partition: Arc::new(self.initial.clone()),
            satisfied: vec![0; bits::words(n)],
        });
        let state = match self.early.take() {
            Some(e) if mutex::compare(&e, &initial) != std::cmp::Ordering::Less => e,
            _ => initial,
        };
        self.state = Some(state);
        self.tables = Some(match &self.cache {
            Some(c) => c.intern(inst),
            None => Arc::new(Tables::new(inst)),
        });
        self.all_direct = self.direct.iter().all(|&d| d);
        self.changed = !self.all_direct;
        self.dirty = true;
    }
}
