//! `orchestrator collect DIR…`: a mission's results assembled from its agents' flight
//! records (`agent --record DIR`), for a real-time mission whose ground station died
//! before the end. Each record holds every round its agent decided; the mission loop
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
        let alone = r
            .on_its_own_from
            .map(|t| format!("; ran the schedule itself from t = {t} s"))
            .unwrap_or_default();
        tracing::info!(
            agent = r.agent,
            rounds = r.reports.len(),
            "record read{alone}; ended: {}",
            r.end.as_deref().unwrap_or("(still flying when written)")
        );
    }
    // Scheduled failures after the ground station died were never injected: those agents
    // flew on. (Moved past t_f rather than removed: a failure's index seeds its choice.)
    let mut s = s;
    if let Some(alone) = records
        .iter()
        .filter_map(|(_, r)| r.on_its_own_from)
        .reduce(f64::min)
    {
        let mut dropped = 0;
        for f in s.failures.iter_mut().filter(|f| f.at >= alone) {
            f.at = s.horizon.t_f + 1.0;
            dropped += 1;
        }
        if dropped > 0 {
            tracing::info!(
                dropped,
                "scheduled failures after t = {alone} s (the ground station gone) were not injected"
            );
        }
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

/// The agents' recorded decisions in place of the agent processes.
#[derive(Default)]
struct Replay {
    by_round: BTreeMap<(u32, u32), BTreeMap<AgentId, RoundReport>>,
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
    fn back(&mut self, out: &[AgentId], t: f64) -> Vec<AgentId> {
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
        let got = self.by_round.get(&(call.index, call.epoch));
        let mut reports = Vec::with_capacity(call.live.len());
        let mut missing = Vec::new();
        for a in call.live {
            match got.and_then(|g| g.get(&a.id)) {
                Some(r) => reports.push(r.clone()),
                None => missing.push(a.id),
            }
        }
        if missing.is_empty() {
            return Ok(Decisions {
                reports,
                wall_ms: 0.0,
                late_s: None,
                lost: Vec::new(),
                blinked: Vec::new(),
            });
        }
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
                });
            }
        }
        Err(MissionError::Driver(format!(
            "no flight record holds round {} (epoch {}, t = {} s) of agents {missing:?}",
            call.index, call.epoch, call.t
        )))
    }
}
