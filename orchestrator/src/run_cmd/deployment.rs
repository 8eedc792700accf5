//! The deployment's driver of the rounds: the orchestrator's side of the lockstep (or
//! real-time) clock. It publishes each round's order, collects the agents' reports, notices
//! agents lost without its doing, and injects the scheduled failures.

use std::time::{Duration, Instant};

use agent::mission::Scenario;
use agent::mission_loop::{Decider, Decisions, MissionError, RoundCall};
use agent::round::tokens::{Graces, Tokens};
use protocol::control::{Control, Refused, RoundReport, Telemetry};
use protocol::{keys, AgentId, MissionId};
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};

use super::interrupt::{Interrupt, INTERRUPTED};
use super::record::RoundNet;
use super::start::{Fleet, Sub};

/// How long the clock takes in further lost tokens before it announces the restart of a
/// round, so that one restart covers losses that come together.
const LOSS_GRACE: Duration = Duration::from_millis(250);

/// The lockstep clock's side of the deployment: publishes rounds, collects reports,
/// injects failures.
pub struct Deployment<'r> {
    pub rt: &'r tokio::runtime::Runtime,
    pub session: zenoh::Session,
    pub alive: Sub,
    pub telemetry: Sub,
    pub fleet: Fleet,
    pub mission: MissionId,
    pub timeout: Duration,
    pub gone: std::collections::BTreeSet<AgentId>,
    /// Agents told to the mission loop as lost (out of the rounds), not yet taken back.
    pub out: std::collections::BTreeSet<AgentId>,
    /// Out agents whose tokens came back: the mission loop takes them back at its next
    /// round.
    pub returned: std::collections::BTreeSet<AgentId>,
    /// Agents whose tokens went and are not yet counted, and the link to the router: the
    /// same rule as every agent's (`agent::round::tokens`), on `clock`, with `graces` (a
    /// token back within its grace was a blinking link, not a failure).
    pub tokens: Tokens,
    pub graces: Graces,
    pub clock: agent_net::Clock,
    /// Agents whose tokens came back within the grace, and how long they were away (s;
    /// counted from when the orchestrator's own link was back, if that was down), not yet
    /// told to the mission loop.
    pub blinked: Vec<(AgentId, f64)>,
    /// When it last looked at its link to the router, if the router is another process
    /// (`--connect`); `None` with an embedded router.
    pub link_checked: Option<Instant>,
    pub rounds: Vec<RoundNet>,
    pub killed: Vec<(f64, AgentId)>,
    /// `realtime`: mission seconds per wall second, and the wall time of t = 0 (set when
    /// round 0, decided before the start, is in).
    pub realtime: Option<(f64, Option<Instant>)>,
    /// SIGINT or SIGTERM: every wait gives up.
    pub interrupt: Interrupt,
    /// What each agent said it refused from the network, as of its latest report.
    pub refused: std::collections::BTreeMap<AgentId, Refused>,
    /// Reports of a later epoch of the round being decided, kept for it with the mission
    /// time they came in at.
    pub early: Vec<(RoundReport, Option<f64>)>,
}

fn driver(m: impl Into<String>) -> MissionError {
    MissionError::Driver(m.into())
}

impl Deployment<'_> {
    /// With the real-time clock, waits until mission time `t` (once the clock runs), or
    /// until interrupted (then an error).
    pub fn wait_for(&self, t: f64) -> Result<(), MissionError> {
        if let Some((scale, Some(t0))) = self.realtime {
            let at = t0 + Duration::from_secs_f64((t / scale).max(0.0));
            self.rt.block_on(async {
                tokio::select! {
                    _ = tokio::time::sleep_until(tokio::time::Instant::from_std(at)) => Ok(()),
                    _ = self.interrupt.wait() => Err(driver(INTERRUPTED)),
                }
            })?;
        }
        if self.interrupt.is_set() {
            return Err(driver(INTERRUPTED));
        }
        Ok(())
    }

    /// Mission time now (real-time clock running), s.
    fn mission_now(&self) -> Option<f64> {
        match self.realtime {
            Some((scale, Some(t0))) => Some(t0.elapsed().as_secs_f64() * scale),
            _ => None,
        }
    }

    /// Takes in a liveliness sample. A token that goes is missing (gone at once if this
    /// orchestrator failed the agent itself); one that comes back while missing was a
    /// blinking link: `Token::Back`, and whatever it missed meanwhile must be said again.
    fn note_token(&mut self, sample: &Sample) -> Token {
        let Some(id) = keys::agent_of_frames_key(sample.key_expr().as_str()) else {
            return Token::Nothing;
        };
        match sample.kind() {
            SampleKind::Delete if self.killed.iter().any(|&(_, k)| k == id) => {
                self.gone.insert(id);
                Token::Nothing
            }
            SampleKind::Put if self.out.contains(&id) && self.gone.contains(&id) => {
                tracing::info!(
                    agent = id,
                    "a lost agent's token is back: it is taken back at the next round"
                );
                self.gone.remove(&id);
                self.returned.insert(id);
                Token::Nothing
            }
            SampleKind::Put
                if self.gone.contains(&id) && !self.killed.iter().any(|&(_, k)| k == id) =>
            {
                // Counted gone, but back before the mission loop heard of it: still a
                // member, as if it had blinked.
                tracing::info!(
                    agent = id,
                    "a token counted gone came back before it was lost"
                );
                self.gone.remove(&id);
                Token::Back
            }
            SampleKind::Delete if self.returned.remove(&id) => {
                // Back and gone again before it was taken back.
                self.gone.insert(id);
                Token::Nothing
            }
            SampleKind::Delete if !self.gone.contains(&id) => {
                let now = self.clock.now();
                if self.tokens.agent_gone(&self.graces, now, id) {
                    self.gone.insert(id);
                }
                Token::Nothing
            }
            SampleKind::Put => match self.tokens.agent_back(self.clock.now(), id) {
                Some(away_us) => {
                    let away = away_us as f64 * 1e-6;
                    tracing::info!(
                        agent = id,
                        away_s = away,
                        "an agent's token came back within the grace"
                    );
                    self.blinked.push((id, away));
                    Token::Back
                }
                None => Token::Nothing,
            },
            _ => Token::Nothing,
        }
    }

    /// Looks at the link to the router (at most every [`LINK_CHECK`], and only when the
    /// router is another process): whether it just came back.
    async fn check_link(&mut self) -> bool {
        if self.link_checked.is_none_or(|c| c.elapsed() < LINK_CHECK) {
            return false;
        }
        self.link_checked = Some(Instant::now());
        let up = agent_net::has_router(&self.session).await;
        self.tokens.link(self.clock.now(), up)
    }

    /// The agents missing for longer than the grace, now counted as gone (none while the
    /// link to the router is down); the link down beyond its grace ends the mission.
    fn newly_gone(&mut self) -> Result<Vec<AgentId>, MissionError> {
        let due = self.tokens.due(&self.graces, self.clock.now());
        if let Some(why) = due.stranded {
            return Err(driver(why));
        }
        self.gone.extend(&due.lost);
        Ok(due.lost)
    }

    /// When to look again: the next missing token's grace ends, or the link is due a look.
    fn next_due(&self) -> tokio::time::Instant {
        let far = tokio::time::Instant::now() + Duration::from_secs(3600);
        let grace = self.tokens.next(&self.graces).map(|t| self.clock.at(t));
        let link = self
            .link_checked
            .map(|c| tokio::time::Instant::from_std(c + LINK_CHECK));
        grace.into_iter().chain(link).min().unwrap_or(far)
    }
}

/// How often a round's order is said again while reports are missing.
const REANNOUNCE: Duration = Duration::from_secs(2);

/// How often the orchestrator looks at its link to the router.
const LINK_CHECK: Duration = Duration::from_millis(200);

/// How long a spawned agent told to fail may take to leave before it is SIGKILLed.
const FAIL_GRACE: Duration = Duration::from_secs(2);

/// What a liveliness sample meant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Token {
    Nothing,
    /// A missing token came back.
    Back,
}

impl Decider for Deployment<'_> {
    fn back(&mut self, out: &[AgentId], _t: f64, at: f64) -> Vec<AgentId> {
        // Real time: the round is ordered at `at`, so a token back by then is taken in. An
        // interruption meanwhile takes nobody back (the round's own wait then ends the
        // mission).
        if self.wait_for(at).is_err() {
            return Vec::new();
        }
        // Liveliness news since the last round.
        while let Ok(Some(sample)) = self.alive.try_recv() {
            self.note_token(&sample);
        }
        let back: Vec<AgentId> = out
            .iter()
            .copied()
            .filter(|id| self.returned.remove(id))
            .collect();
        for id in &back {
            self.out.remove(id);
        }
        if !back.is_empty() {
            tracing::info!(agents = ?back, "lost agents taken back into the rounds");
        }
        back
    }

    fn decide(&mut self, s: &Scenario, call: &RoundCall) -> Result<Decisions, MissionError> {
        let members: Vec<AgentId> = call.live.iter().map(|a| a.id).collect();
        let (mission, timeout) = (self.mission, self.timeout);
        // Real time: the order says how long until its window begins, as of when it is
        // published (each agent stops planning then, by its own clock).
        let clock = match self.realtime {
            Some((scale, Some(t0))) => Some((scale, t0)),
            _ => None,
        };
        let out_plans = call.out_plans(s);
        let time_scale = self.realtime.map(|(scale, _)| scale);
        let control = || Control::Round {
            mission,
            round: call.index,
            epoch: call.epoch,
            t: call.t,
            members: members.clone(),
            deadline_in_s: clock
                .map(|(scale, t0)| (call.t / scale - t0.elapsed().as_secs_f64()).max(0.0)),
            time_scale,
            out: out_plans.clone(),
            rejoined: call.rejoined.to_vec(),
        };
        // Real time: the round is computed while the window before it is flown.
        self.wait_for(call.computed_at)?;
        let t0 = Instant::now();
        let rt = self.rt;
        // Reports by agent, with the mission time they came in at (real-time clock).
        let mut got: std::collections::BTreeMap<AgentId, (RoundReport, Option<f64>)> =
            Default::default();
        // Reports of this round that came in while an earlier epoch was wound up.
        for (r, at) in std::mem::take(&mut self.early) {
            if r.round == call.index && r.epoch == call.epoch && members.contains(&r.agent) {
                got.insert(r.agent, (r, at));
            } else if r.round == call.index && r.epoch > call.epoch {
                self.early.push((r, at));
            }
        }
        // Members whose tokens were already gone (lost between rounds).
        self.newly_gone()?;
        let gone: Vec<AgentId> = members
            .iter()
            .copied()
            .filter(|i| self.gone.contains(i))
            .collect();
        if !gone.is_empty() {
            self.out.extend(&gone);
            return Ok(Decisions {
                reports: Vec::new(),
                wall_ms: 0.0,
                late_s: None,
                lost: gone,
                blinked: std::mem::take(&mut self.blinked),
                epoch: None,
                vanished: Vec::new(),
            });
        }
        let lost = rt.block_on(async {
            let session = self.session.clone();
            let announce = || async {
                session
                    .put(keys::control(mission), control().to_json())
                    .congestion_control(CongestionControl::Block)
                    .await
                    .map_err(|e| driver(format!("publishing round {}: {e}", call.index)))
            };
            announce().await?;
            let deadline = tokio::time::Instant::now() + timeout;
            // Said again now and then while reports are missing: a member whose link was
            // away (a rejoining agent) may have missed it; a repeated order is a no-op.
            let mut again = tokio::time::interval_at(
                tokio::time::Instant::now() + REANNOUNCE,
                REANNOUNCE,
            );
            while got.len() < members.len() {
                tokio::select! {
                    _ = again.tick() => announce().await?,
                    r = self.telemetry.recv_async() => {
                        let Ok(sample) = r else {
                            return Err(driver("the telemetry subscription closed"));
                        };
                        // Telemetry counts only on its own agent's key.
                        let on_key = keys::agent_of_frames_key(sample.key_expr().as_str());
                        let parsed = Telemetry::from_json(&sample.payload().to_bytes());
                        let of = |t: &Telemetry| match t {
                            Telemetry::Round(r) => r.agent,
                            Telemetry::Error { agent, .. } => *agent,
                        };
                        match parsed.as_ref().map(of) {
                            Ok(a) if on_key != Some(a) => {
                                tracing::warn!(agent = a, key = %sample.key_expr(), "ignored telemetry on another agent's key");
                                continue;
                            }
                            _ => {}
                        }
                        match parsed {
                            Ok(Telemetry::Round(r))
                                if r.mission == mission
                                    && r.round == call.index
                                    && r.epoch == call.epoch
                                    && members.contains(&r.agent) =>
                            {
                                got.insert(r.agent, (*r, self.mission_now()));
                            }
                            Ok(Telemetry::Round(r))
                                if r.mission == mission
                                    && r.round == call.index
                                    && r.epoch > call.epoch =>
                            {
                                self.early.push((*r, self.mission_now()));
                            }
                            Ok(Telemetry::Error { agent, mission: m, round, reason, .. })
                                if m == mission && members.contains(&agent) =>
                            {
                                return Err(MissionError::Agent { agent, round, t: call.t, reason });
                            }
                            Ok(_) => {}
                            Err(e) => tracing::warn!("ignored telemetry: {e}"),
                        }
                    }
                    r = self.alive.recv_async() => {
                        let Ok(sample) = r else {
                            return Err(driver("the liveliness subscription closed"));
                        };
                        if self.note_token(&sample) == Token::Back {
                            // It may have missed the round's order while its link was down.
                            announce().await?;
                        }
                    }
                    _ = tokio::time::sleep_until(self.next_due()) => {
                        if self.check_link().await {
                            // Back on a router: say the round again for whoever missed it.
                            announce().await?;
                        }
                        let lost: Vec<AgentId> = self
                            .newly_gone()?
                            .into_iter()
                            .filter(|id| members.contains(id))
                            .collect();
                        if !lost.is_empty() {
                            // The restart waits a moment to take in other tokens
                            // going at the same time, so that one restart covers them
                            // all.
                            // Out from now: a token back meanwhile is one to take back.
                            let mut lost = lost;
                            self.out.extend(&lost);
                            let until = tokio::time::Instant::now() + LOSS_GRACE;
                            while let Ok(Ok(s)) = tokio::time::timeout_at(until, self.alive.recv_async()).await {
                                self.note_token(&s);
                            }
                            let more: Vec<AgentId> = self.newly_gone()?.into_iter().filter(|id| members.contains(id)).collect();
                            self.out.extend(&more);
                            lost.extend(more);
                            tracing::warn!(agents = ?lost, round = call.index, "lost agents' tokens during the round: restarting it without them");
                            return Ok(lost);
                        }
                    }
                    _ = tokio::time::sleep_until(deadline) => {
                        let missing: Vec<String> = members
                            .iter()
                            .filter(|i| !got.contains_key(*i))
                            .map(|i| i.to_string())
                            .collect();
                        return Err(driver(format!(
                            "round {} (t = {} s): no report within {} s from agents {}",
                            call.index,
                            call.t,
                            timeout.as_secs_f64(),
                            missing.join(", ")
                        )));
                    }
                    _ = self.interrupt.wait() => return Err(driver(INTERRUPTED)),
                }
            }
            Ok(Vec::new())
        })?;
        if !lost.is_empty() {
            self.out.extend(&lost);
            return Ok(Decisions {
                reports: Vec::new(),
                wall_ms: t0.elapsed().as_secs_f64() * 1e3,
                late_s: None,
                lost,
                blinked: std::mem::take(&mut self.blinked),
                epoch: None,
                vanished: Vec::new(),
            });
        }
        let wall_s = t0.elapsed().as_secs_f64();
        // How long after the window began the last report came (round 0 is decided before
        // the clock starts).
        let late_s = got
            .values()
            .filter_map(|(_, at)| *at)
            .reduce(f64::max)
            .map(|at| at - call.t)
            .filter(|&l| l > 0.0);
        let reports: Vec<RoundReport> = got.into_values().map(|(r, _)| r).collect();
        for r in &reports {
            self.refused.insert(r.agent, r.refused);
        }
        let n = reports.len().max(1) as f64;
        let mean = |f: &dyn Fn(&RoundReport) -> f64| reports.iter().map(f).sum::<f64>() / n;
        let compute = mean(&|r| {
            r.times.costs_ms + r.times.coalition_ms + r.times.position_ms + r.times.planning_ms
        });
        self.rounds.push(RoundNet {
            index: call.index,
            epoch: call.epoch,
            t: call.t,
            agents: reports.len(),
            wall_s,
            frames_per_agent: mean(&|r| (r.coalition_frames + r.planning_frames) as f64),
            bytes_per_agent: mean(&|r| r.bytes as f64),
            compute_ms_per_agent: compute,
            compute_share: compute / (wall_s * 1e3).max(1e-9),
            dropped_per_agent: mean(&|r| r.dropped as f64),
        });
        tracing::info!(
            round = call.index,
            epoch = call.epoch,
            t = call.t,
            agents = reports.len(),
            wall_s,
            "round decided by the agent processes"
        );
        if let Some((scale, None)) = self.realtime {
            // Round 0 is decided before the start: the clock starts now.
            self.realtime = Some((scale, Some(Instant::now())));
        }
        if let Some(l) = late_s {
            tracing::warn!(
                round = call.index,
                late_s = l,
                "the round's last report came after its window began"
            );
        }
        Ok(Decisions {
            reports,
            wall_ms: wall_s * 1e3,
            late_s,
            lost: Vec::new(),
            blinked: std::mem::take(&mut self.blinked),
            epoch: None,
            vanished: Vec::new(),
        })
    }

    /// Every failed agent is told (`fail` on the control key): it closes its session, so
    /// its token goes at once — also over QUIC, where a dead client's token would stay until
    /// the lease ran out and the router would hold back traffic to it meanwhile — and
    /// exits. A spawned one that has not left within [`FAIL_GRACE`] is SIGKILLed; every
    /// spawned one is reaped. The next round waits until each one's token is gone.
    fn fail(&mut self, agents: &[AgentId], t: f64) -> Result<(), MissionError> {
        self.wait_for(t)?;
        let mission = self.mission;
        self.killed.extend(agents.iter().map(|&id| (t, id)));
        tracing::warn!(?agents, t, "failures injected");
        let rt = self.rt;
        rt.block_on(async {
            self.session
                .put(
                    keys::control(mission),
                    Control::Fail {
                        mission,
                        agents: agents.to_vec(),
                    }
                    .to_json(),
                )
                .congestion_control(CongestionControl::Block)
                .await
                .map_err(|e| driver(format!("publishing a failure: {e}")))?;
            let now = tokio::time::Instant::now();
            let deadline = now + self.timeout;
            let kill_at = now + FAIL_GRACE;
            let mut killed = false;
            while agents.iter().any(|i| !self.gone.contains(i)) {
                tokio::select! {
                    r = self.alive.recv_async() => {
                        let Ok(sample) = r else {
                            return Err(driver("the liveliness subscription closed"));
                        };
                        self.note_token(&sample);
                    }
                    _ = tokio::time::sleep_until(self.next_due()) => {
                        self.check_link().await;
                        self.newly_gone()?;
                    }
                    _ = tokio::time::sleep_until(kill_at), if !killed => {
                        killed = true;
                        for (id, child) in self.fleet.0.iter_mut() {
                            if agents.contains(id) && !self.gone.contains(id) {
                                tracing::warn!(agent = id, "a failed agent did not leave: SIGKILL");
                                // Still waited for: a router that keeps a dead client holds
                                // back what it routes to it (over QUIC, until the lease).
                                let _ = child.kill();
                                let _ = child.wait();
                            }
                        }
                    }
                    _ = tokio::time::sleep_until(deadline) => {
                        let left: Vec<String> = agents
                            .iter()
                            .filter(|i| !self.gone.contains(*i))
                            .map(|i| i.to_string())
                            .collect();
                        return Err(driver(format!(
                            "failed agents {} still hold their tokens after {} s",
                            left.join(", "),
                            self.timeout.as_secs_f64()
                        )));
                    }
                    _ = self.interrupt.wait() => return Err(driver(INTERRUPTED)),
                }
            }
            // Gone from the network; the process may still be writing its flight record.
            for (id, child) in self.fleet.0.iter_mut() {
                if agents.contains(id) {
                    while tokio::time::Instant::now() < kill_at
                        && matches!(child.try_wait(), Ok(None))
                    {
                        tokio::time::sleep(Duration::from_millis(20)).await;
                    }
                    let _ = child.kill();
                    let _ = child.wait();
                }
            }
            Ok(())
        })
    }
}
