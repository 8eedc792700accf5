//! The scenario file: schema (TOML) and validation.
//!
//! Parsing rejects unknown fields and wrong types (the TOML error names the key and line).
//! [`Scenario::validate`] then checks the meaning and reports every problem it finds, each
//! naming the field (e.g. `agents[3].position`) and the reason.

use std::fmt;

use serde::{Deserialize, Serialize};

use super::jamming::{self, JammingModel};
use crate::geometry::{Circle, Vec2};
use protocol::AgentId;

/// A whole mission, as read from a scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Human-readable name.
    pub name: String,
    /// Seed of everything random in a run (tie-breaking time stamps, failure choice,
    /// simulated message delivery).
    pub seed: u64,
    pub model: JammingModel,
    pub dynamics: Dynamics,
    pub horizon: Horizon,
    pub algorithm: AlgorithmParams,
    /// Protected ally (Eq. 41): the echo every radar must be jammed against.
    pub ally: Ally,
    pub agents: Vec<AgentSpec>,
    pub tasks: Vec<TaskSpec>,
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
    #[serde(default)]
    pub failures: Vec<FailureSpec>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dynamics {
    /// Maximum speed V_max, m/s.
    pub v_max: f64,
    /// Maximum acceleration U_max, m/s².
    pub u_max: f64,
    /// Inter-agent collision-avoidance radius r_col, m.
    pub r_col: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Horizon {
    /// Planning horizon T_H, s.
    pub t_h: f64,
    /// Replanning interval, s.
    pub replan_every: f64,
    /// Time step inside the horizon, s.
    pub dt_inner: f64,
    /// Time step beyond the horizon up to t_f, s.
    pub dt_outer: f64,
    /// Mission final time t_f, s.
    pub t_f: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlgorithmParams {
    /// ε_CF of Algorithm 1.
    pub eps_cf: f64,
    /// ε_SCP of Algorithm 3.
    pub eps_scp: f64,
    /// Learning rate λ of the tabu learning (Eq. 34).
    pub lambda: f64,
    /// Communication radius R_comm, m. Absent: every agent hears every other one.
    #[serde(default)]
    pub r_comm: Option<f64>,
    /// Path planning's pace: the reward per metre and second of progress along an agent's
    /// way to its goal inside the horizon. 0 (absent): agents spread their flight over the
    /// time to t_f and arrive together just before it (the paper's Problem 4: shortest
    /// paths by t_f), which is what lets a coalition fill its packed ring of positions in
    /// order; about 0.01: as soon as the limits allow.
    #[serde(default)]
    pub progress: Option<f64>,
    /// Balance the coalitions on the positions their members would take, whenever a
    /// partition is adopted (`round::rules::balance_on_positions`). Absent: off.
    #[serde(default)]
    pub balance_positions: Option<bool>,
    /// Path planning's stopping: true lets an agent that no neighbour presses stop as soon
    /// as its own move is quiet, without waiting for its close neighbours to settle (except
    /// in the last horizon): about a third fewer solves, and more agents short at t_f
    /// (`planner::swarm`'s stopping). Absent: off.
    #[serde(default)]
    pub stop_unpressed: Option<bool>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ally {
    /// Radar cross-section σ of the protected ally, m² (F-16: 5 m²).
    pub rcs: f64,
    /// Distance d_a up to which the ally must be protected, m (20 km).
    pub distance: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentSpec {
    pub id: AgentId,
    /// Start position, m.
    pub position: Vec2,
    /// Start velocity, m/s.
    #[serde(default)]
    pub velocity: Vec2,
    /// Jamming coefficient k^A (its initial work resource is Eq. 43).
    pub k_a: f64,
    /// Importance ρ_i (Assumption 8): distinct; a lower value is more important.
    /// Default: the id.
    #[serde(default)]
    pub importance: Option<u32>,
}

impl AgentSpec {
    pub fn importance(&self) -> u32 {
        self.importance.unwrap_or(self.id)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    /// Unique name (failures refer to it).
    pub name: String,
    /// Radar position p_j0, m.
    pub center: Vec2,
    /// Radar coefficient k^R.
    pub k_r: f64,
    /// Burn-through value (J/S)^burn.
    pub burn_through: f64,
    /// The main lobe, where no work position may lie.
    #[serde(default)]
    pub main_lobe: Option<MainLobe>,
    pub positions: PositionsSpec,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MainLobe {
    /// Direction of the lobe's axis, degrees counter-clockwise from +x.
    pub direction_deg: f64,
    /// Full angular width of the lobe, degrees.
    pub width_deg: f64,
}

impl MainLobe {
    /// True when the direction from the radar to `p` lies inside the lobe.
    pub fn contains(&self, center: Vec2, p: Vec2) -> bool {
        let a = (p[1] - center[1]).atan2(p[0] - center[0]).to_degrees();
        let mut d = (a - self.direction_deg) % 360.0;
        if d > 180.0 {
            d -= 360.0;
        }
        if d < -180.0 {
            d += 360.0;
        }
        d.abs() <= self.width_deg / 2.0
    }
}

/// Work positions of a task: a list, or the rings rule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum PositionsSpec {
    /// Explicit positions, m.
    List(Vec<Vec2>),
    /// Concentric rings around the radar, from `first_radius` (default d_min) outward every
    /// `spacing` metres, each ring filled with points at least `spacing` apart, skipping the
    /// main lobe, until `count` positions exist. Closest rings first.
    Rings(RingsRule),
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RingsRule {
    pub spacing: f64,
    pub count: usize,
    #[serde(default)]
    pub first_radius: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    pub center: Vec2,
    pub radius: f64,
}

/// A scheduled failure: at `at` seconds, either the listed agents fail, or a `fraction` of
/// the agents then assigned to task `task` (chosen with the scenario seed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FailureSpec {
    pub at: f64,
    #[serde(default)]
    pub agents: Vec<AgentId>,
    #[serde(default)]
    pub task: Option<String>,
    #[serde(default)]
    pub fraction: Option<f64>,
}

/// One problem of a scenario: the field and the reason.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    pub field: String,
    pub reason: String,
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.reason)
    }
}

/// Why a scenario cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read {path}: {reason}")]
    Io { path: String, reason: String },
    #[error("{path}: {reason}")]
    Parse { path: String, reason: String },
    #[error("{path}: {} problem(s):\n{}", .errors.len(), .errors.iter().map(|e| format!("  - {e}")).collect::<Vec<_>>().join("\n"))]
    Invalid {
        path: String,
        errors: Vec<FieldError>,
    },
}

impl ScenarioError {
    /// The field errors, when the file parsed but is not valid.
    pub fn field_errors(&self) -> &[FieldError] {
        match self {
            ScenarioError::Invalid { errors, .. } => errors,
            _ => &[],
        }
    }
}

impl Scenario {
    /// Reads, parses and validates a scenario file.
    pub fn load(path: &std::path::Path) -> Result<Scenario, ScenarioError> {
        let io = |reason: String| ScenarioError::Io {
            path: path.display().to_string(),
            reason,
        };
        let len = std::fs::metadata(path)
            .map_err(|e| io(e.to_string()))?
            .len();
        if len > super::limits::MAX_FILE_BYTES {
            return Err(io(format!(
                "{len} bytes, more than the {} a scenario file may have",
                super::limits::MAX_FILE_BYTES
            )));
        }
        let text = std::fs::read_to_string(path).map_err(|e| io(e.to_string()))?;
        Scenario::from_toml(&text, &path.display().to_string())
    }

    /// Parses and validates scenario text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Scenario, ScenarioError> {
        if text.len() as u64 > super::limits::MAX_FILE_BYTES {
            return Err(ScenarioError::Parse {
                path: origin.to_string(),
                reason: format!(
                    "{} bytes, more than the {} a scenario may have",
                    text.len(),
                    super::limits::MAX_FILE_BYTES
                ),
            });
        }
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: origin.to_string(),
            reason: e.to_string().trim_end().to_string(),
        })?;
        let errors = s.validate();
        if errors.is_empty() {
            Ok(s)
        } else {
            Err(ScenarioError::Invalid {
                path: origin.to_string(),
                errors,
            })
        }
    }

    /// Serialises the scenario as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Mission id: a hash of the scenario's content, so two missions on one network differ.
    pub fn mission_id(&self) -> u64 {
        fnv1a(self.to_toml().as_bytes())
    }

    pub fn circles(&self) -> Vec<Circle> {
        self.obstacles
            .iter()
            .map(|o| Circle {
                center: o.center,
                radius: o.radius,
            })
            .collect()
    }

    /// R_j of every task (Eq. 41, 45).
    pub fn requirements(&self) -> Vec<f64> {
        self.tasks
            .iter()
            .map(|t| jamming::requirement(t.k_r, self.ally.rcs, self.ally.distance, t.burn_through))
            .collect()
    }

    /// The work positions of task `j` (the rule expanded).
    pub fn positions(&self, j: usize) -> Vec<Vec2> {
        let t = &self.tasks[j];
        match &t.positions {
            PositionsSpec::List(l) => l.clone(),
            PositionsSpec::Rings(rule) => {
                rings(t.center, t.main_lobe.as_ref(), rule, self.model.d_min)
            }
        }
    }
}

/// Expands the rings rule.
fn rings(center: Vec2, lobe: Option<&MainLobe>, rule: &RingsRule, d_min: f64) -> Vec<Vec2> {
    let mut out = Vec::new();
    let first = rule.first_radius.unwrap_or(d_min);
    if rule.spacing.is_nan() || rule.spacing <= 0.0 || !first.is_finite() {
        return out;
    }
    let mut radius = first;
    let mut ring = 0usize;
    // Bounded work whatever the rule: at most 10 000 rings and 1 000 000 points tried (a
    // lobe that covers every point would otherwise try rings for ever).
    let mut tried = 0usize;
    while out.len() < rule.count && ring < 10_000 && tried < 1_000_000 {
        // Points per ring so that neighbouring chords are at least `spacing`.
        let ratio = (rule.spacing / (2.0 * radius)).min(1.0);
        let n = (std::f64::consts::PI / ratio.asin()).floor().max(1.0) as usize;
        // Stagger alternate rings by half a step.
        let offset = if ring % 2 == 1 { 0.5 } else { 0.0 };
        for k in 0..n {
            if out.len() >= rule.count || tried >= 1_000_000 {
                break;
            }
            tried += 1;
            let a = std::f64::consts::TAU * (k as f64 + offset) / n as f64;
            let p = [center[0] + radius * a.cos(), center[1] + radius * a.sin()];
            if lobe.is_some_and(|l| l.contains(center, p)) {
                continue;
            }
            out.push(p);
        }
        radius += rule.spacing;
        ring += 1;
    }
    out
}

/// FNV-1a, 64 bit.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}
