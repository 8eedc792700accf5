//! `orchestrator collect DIR…`: a mission's results assembled from its agents' flight
//! records (`agent --record DIR`), for a real-time mission whose ground station died
//! before the end. Each record holds every round its agent decided (a killed agent's
//! ends with the last it wrote: the others may have decided a round with it that it
//! never recorded, `Decisions::vanished`); the mission loop
//! (`agent::mission_loop`) flies the mission again from those decisions — the same code
//! that flies a mission the orchestrator sees to the end, with the records in place of the
//! agent processes — and writes the same files: results.json, timings.json, the figures and
//! summary.md.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use agent::mission::Scenario;
use agent::mission_loop::{self, Decider, Decisions, MissionError, Progress, RoundCall};
use protocol::control::{FlightRecord, RoundReport, FLIGHT_RECORD_SCHEMA};
use protocol::AgentId;

#[derive(clap::Args)]
pub struct Args {
    /// Flight records: directories (every `agent-<id>.json` in them) or files.
    #[arg(required = true)]
    pub records: Vec<PathBuf>,
    /// Output directory (created if missing): results.json, timings.json, *.svg, summary.md.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
}

/// The records' files: those given, and every `agent-*.json` in the directories given.
fn record_files(given: &[PathBuf]) -> Result<Vec<PathBuf>, String> {
    let mut files = Vec::new();
    for p in given {
        if p.is_dir() {
            let entries =
                std::fs::read_dir(p).map_err(|e| format!("cannot read {}: {e}", p.display()))?;
            let mut found: Vec<PathBuf> = entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| {
                    f.file_name()
                        .and_then(|n| n.to_str())
                        .is_some_and(|n| n.starts_with("agent-") && n.ends_with(".json"))
                })
                .collect();
            found.sort();
            if found.is_empty() {
                return Err(format!(
                    "{} holds no flight record (agent-<id>.json)",
                    p.display()
                ));
            }
            files.extend(found);
        } else {
            files.push(p.clone());
        }
    }
    Ok(files)
}

fn read_record(path: &Path) -> Result<FlightRecord, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let r: FlightRecord = serde_json::from_str(&text)
        .map_err(|e| format!("{}: not a flight record: {e}", path.display()))?;
    if r.schema != FLIGHT_RECORD_SCHEMA {
        return Err(format!(
            "{}: flight record schema {}, this orchestrator reads {FLIGHT_RECORD_SCHEMA}",
            path.display(),
            r.schema
        ));
    }
    Ok(r)
}

pub fn run(a: Args) -> Result<(), String> {
    let files = record_files(&a.records)?;
    let records: Vec<(PathBuf, FlightRecord)> = files
        .into_iter()
        .map(|f| read_record(&f).map(|r| (f, r)))
        .collect::<Result<_, _>>()?;
    let (first_path, first) = records.first().ok_or("no flight record given")?;
    let s = Scenario::from_toml(&first.scenario, &first_path.display().to_string())
        .map_err(|e| format!("{}: the mission it holds: {e}", first_path.display()))?;
    let mission = format!("{:016x}", s.mission_id());
    let mut replay = Replay::default();
    for (path, r) in &records {
        if r.scenario == first.scenario && r.mission != mission {
            return Err(format!(
                "{}: its mission id {} is not that of the mission it holds ({mission})",
                path.display(),
                r.mission
            ));
        }
        if r.scenario != first.scenario {
            return Err(format!(
                "{} is a record of mission {}, {} of mission {mission}",
                path.display(),
                r.mission,
                first_path.display()
            ));
        }
        for rep in &r.reports {
            if rep.agent != r.agent {
                return Err(format!(
                    "{}: agent {}'s record holds a report of agent {}",
                    path.display(),
                    r.agent,
                    rep.agent
                ));
            }
            replay.add(rep.clone());
        }
        if r.end.is_none() {
            replay.unfinished.insert(r.agent);
        }
        let alone = r
            .on_its_own_from
            .map(|t| format!("; ran the schedule itself from t = {t} s"))
            .unwrap_or_default();
        tracing::info!(
            agent = r.agent,
            rounds = r.reports.len(),
            "record read{alone}; ended: {}",
            r.end
                .as_deref()
                .unwrap_or("(not said: still flying when written, or killed)")
        );
    }
    let mut s = s;
    let recs: Vec<&FlightRecord> = records.iter().map(|(_, r)| r).collect();
    let dropped = as_injected(&mut s, &recs);
    if dropped > 0 {
        tracing::info!(
            dropped,
            "scheduled failures no agent heard of (the ground station gone) were not injected"
        );
    }
    let bar = crate::progress::Rounds::new();
    let mut show = |p: Progress| bar.show(p);
    let flown = mission_loop::run_recorded(&s, &mut replay, mission_loop::TOLERANCE, &mut show);
    drop(bar);
    let (mut results, timings) = flown.map_err(|stopped| {
        format!(
            "the records do not make up the whole mission: {}",
            stopped.error
        )
    })?;
    // The mission as flown is the one the records hold.
    results.mission_id = mission.clone();
    crate::sim_cmd::write_outputs(&a.out, &results, &timings)?;
    println!(
        "{} flight records; {}",
        records.len(),
        crate::sim_cmd::headline(&s, &results, &a.out)
    );
    Ok(())
}

/// Makes `s`'s scheduled failures those the ground station injected, from the failure
/// commands the records heard, and returns how many were not injected. Without a record
/// that went on alone the ground station saw the mission to the end: nothing changes.
/// Otherwise each command heard (at a mission time by the agents' real-time clock) belongs
/// to the scheduled failure nearest in time, which then names exactly the agents the
/// commands named (the clock's draw); a failure no record heard was not injected (the
/// ground station was gone): it is moved past t_f rather than removed, since a failure's
/// index seeds the draw.
fn as_injected(s: &mut Scenario, records: &[&FlightRecord]) -> usize {
    if records.iter().all(|r| r.on_its_own_from.is_none()) {
        return 0;
    }
    let mut named: BTreeMap<usize, Vec<AgentId>> = BTreeMap::new();
    for h in records.iter().flat_map(|r| &r.failures) {
        let Some(t) = h.t else { continue };
        let nearest = (0..s.failures.len()).min_by(|&a, &b| {
            let d = |k: usize| (s.failures[k].at - t).abs();
            d(a).total_cmp(&d(b))
        });
        if let Some(k) = nearest {
            named.entry(k).or_default().extend(&h.agents);
        }
    }
    let mut dropped = 0;
    let t_f = s.horizon.t_f;
    for (k, f) in s.failures.iter_mut().enumerate() {
        match named.get_mut(&k) {
            Some(agents) => {
                agents.sort_unstable();
                agents.dedup();
                f.agents = agents.clone();
                f.task = None;
                f.fraction = None;
            }
            None => {
                f.at = t_f + 1.0;
                dropped += 1;
            }
        }
    }
    dropped
}

/// The agents' recorded decisions in place of the agent processes.
#[derive(Default)]
struct Replay {
    by_round: BTreeMap<(u32, u32), BTreeMap<AgentId, RoundReport>>,
    /// Agents whose records do not say how they ended (their processes were killed).
    unfinished: std::collections::BTreeSet<AgentId>,
}

impl Replay {
    fn add(&mut self, r: RoundReport) {
        self.by_round
            .entry((r.round, r.epoch))
            .or_default()
            .insert(r.agent, r);
    }
}

impl Decider for Replay {
    /// Out agents with a report of the round for the window from `t` were taken back.
    fn back(&mut self, out: &[AgentId], t: f64, _at: f64) -> Vec<AgentId> {
        let round = self
            .by_round
            .values()
            .flat_map(|g| g.values())
            .find(|r| (r.t - t).abs() < 1e-6)
            .map(|r| r.round);
        let Some(round) = round else {
            return Vec::new();
        };
        let reported: std::collections::BTreeSet<AgentId> = self
            .by_round
            .range((round, 0)..(round + 1, 0))
            .flat_map(|(_, g)| g.keys().copied())
            .collect();
        out.iter()
            .copied()
            .filter(|a| reported.contains(a))
            .collect()
    }

    fn decide(&mut self, _s: &Scenario, call: &RoundCall) -> Result<Decisions, MissionError> {
        let live: Vec<AgentId> = call.live.iter().map(|a| a.id).collect();
        let covers = |g: &BTreeMap<AgentId, RoundReport>| live.iter().all(|id| g.contains_key(id));
        // The call's epoch, or a later one of the same round whose members are the live
        // ones: agents that ran the schedule alone and dropped members themselves decide in
        // an epoch of their own.
        let found = self
            .by_round
            .get(&(call.index, call.epoch))
            .filter(|g| covers(g))
            .map(|g| (call.epoch, g))
            .or_else(|| {
                self.by_round
                    .range((call.index, call.epoch + 1)..(call.index + 1, 0))
                    .find(|(_, g)| covers(g) && g.values().all(|r| r.members == live))
                    .map(|((_, e), g)| (*e, g))
            });
        if let Some((epoch, g)) = found {
            return Ok(Decisions {
                reports: live.iter().map(|id| g[id].clone()).collect(),
                wall_ms: 0.0,
                late_s: None,
                lost: Vec::new(),
                blinked: Vec::new(),
                epoch: (epoch != call.epoch).then_some(epoch),
                vanished: Vec::new(),
            });
        }
        let missing: Vec<AgentId> = match self.by_round.get(&(call.index, call.epoch)) {
            Some(g) => live
                .iter()
                .copied()
                .filter(|id| !g.contains_key(id))
                .collect(),
            None => live.clone(),
        };
        // The round went on to a later epoch among fewer members: the clock lost the
        // others (the loop restarts it one epoch per lost agent).
        let next = (call.index, call.epoch + 1)..(call.index + 1, 0);
        let later = self
            .by_round
            .range(next)
            .find_map(|(_, g)| g.values().next().map(|r| r.members.clone()));
        if let Some(members) = later {
            let lost: Vec<AgentId> = call
                .live
                .iter()
                .map(|a| a.id)
                .filter(|id| !members.contains(id))
                .collect();
            if !lost.is_empty() {
                return Ok(Decisions {
                    reports: Vec::new(),
                    wall_ms: 0.0,
                    late_s: None,
                    lost,
                    blinked: Vec::new(),
                    epoch: None,
                    vanished: Vec::new(),
                });
            }
        }
        // The others decided the round with them, but no record holds their decision: their
        // records end before it without saying how they ended (killed before they held
        // it), and no later round has them (the others dropped them).
        let ended_before = |id: &AgentId| {
            let rounds = || self.by_round.iter().map(|((round, _), g)| (*round, g));
            let earlier = rounds().any(|(round, g)| round < call.index && g.contains_key(id));
            let since = rounds().any(|(round, g)| {
                (round >= call.index && g.contains_key(id))
                    || (round > call.index && g.values().any(|r| r.members.contains(id)))
            });
            earlier && !since && self.unfinished.contains(id)
        };
        // In the call's epoch, or a later one of the round (agents alone that dropped
        // members decide in an epoch of their own).
        let epochs = (call.index, call.epoch)..(call.index + 1, 0);
        for ((_, epoch), g) in self.by_round.range(epochs) {
            let unreported: Vec<AgentId> = live
                .iter()
                .copied()
                .filter(|id| !g.contains_key(id))
                .collect();
            if !unreported.is_empty()
                && unreported.len() < live.len()
                && g.values().all(|r| r.members == live)
                && unreported.iter().all(ended_before)
            {
                return Ok(Decisions {
                    reports: live.iter().filter_map(|id| g.get(id).cloned()).collect(),
                    wall_ms: 0.0,
                    late_s: None,
                    lost: Vec::new(),
                    blinked: Vec::new(),
                    epoch: (*epoch != call.epoch).then_some(*epoch),
                    vanished: unreported,
                });
            }
        }
        Err(MissionError::Driver(format!(
            "no flight record holds round {} (epoch {}, t = {} s) of agents {missing:?}",
            call.index, call.epoch, call.t
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::control::HeardFailure;

    fn mission() -> Scenario {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/small-8.toml");
        let mut s = Scenario::load(std::path::Path::new(path)).unwrap();
        // Two failures: half of a task's agents at 35 s (the scenario's), agent 3 at 100 s.
        let mut later = s.failures[0].clone();
        later.at = 100.0;
        later.agents = vec![3];
        later.task = None;
        later.fraction = None;
        s.failures.push(later);
        s
    }

    fn record(agent: AgentId, alone: Option<f64>, heard: &[(f64, &[AgentId])]) -> FlightRecord {
        FlightRecord {
            schema: FLIGHT_RECORD_SCHEMA,
            agent,
            mission: String::new(),
            scenario: String::new(),
            reports: Vec::new(),
            on_its_own_from: alone,
            end: None,
            failures: heard
                .iter()
                .map(|&(t, agents)| HeardFailure {
                    t: Some(t),
                    agents: agents.to_vec(),
                })
                .collect(),
        }
    }

    /// A failure is injected when a record heard its command, and names the agents the
    /// command named; one nobody heard was not, even if it was due before the agents went
    /// on alone (the ground station died just before it, and they noticed later).
    #[test]
    fn the_failures_injected_are_those_the_records_heard() {
        let t_f = mission().horizon.t_f;
        // The ground station died at t = 60 s: the first failure was heard, the second not.
        let mut s = mission();
        let recs = [
            record(0, Some(61.0), &[(35.2, &[6])]),
            record(1, Some(61.1), &[(34.9, &[6])]),
        ];
        assert_eq!(as_injected(&mut s, &recs.iter().collect::<Vec<_>>()), 1);
        assert_eq!(s.failures[0].agents, vec![6]);
        assert_eq!(
            (s.failures[0].task.as_ref(), s.failures[0].at),
            (None, 35.0)
        );
        assert_eq!(s.failures[1].at, t_f + 1.0);
        // It died at t = 34.5 s and the agents went on alone at 35.5 s: nobody heard of
        // the failure at 35 s, which was not injected.
        let mut s = mission();
        let recs = [record(0, Some(35.5), &[]), record(1, Some(35.6), &[])];
        assert_eq!(as_injected(&mut s, &recs.iter().collect::<Vec<_>>()), 2);
        assert!(s.failures.iter().all(|f| f.at > t_f));
        // Nobody went on alone: the ground station saw it to the end.
        let mut s = mission();
        let recs = [record(0, None, &[(35.0, &[6])])];
        assert_eq!(as_injected(&mut s, &recs.iter().collect::<Vec<_>>()), 0);
        assert_eq!(s.failures, mission().failures);
    }
}
