//! The scenario file: schema (TOML) and validation.
//!
//! Parsing rejects unknown fields and wrong types (the TOML error names the key and line).
//! [`Scenario::validate`] then checks the meaning and reports every problem it finds, each
//! naming the field (e.g. `agents[3].position`) and the reason.

use std::fmt;

use serde::{Deserialize, Serialize};

use super::jamming::{self, JammingModel};
use crate::geometry::{dist, Circle, Vec2};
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

    /// Checks the meaning of every field; returns every problem found.
    pub fn validate(&self) -> Vec<FieldError> {
        // Sizes first: beyond them nothing below may even expand the positions.
        let limits = super::limits::check(self);
        if !limits.is_empty() {
            return limits;
        }
        let mut e = Errors::default();
        let m = &self.model;
        e.positive("model.d_min", m.d_min);
        e.positive("model.g_side", m.g_side);
        e.non_negative("model.k_a_loss_per_km", m.k_a_loss_per_km);
        let d = &self.dynamics;
        e.positive("dynamics.v_max", d.v_max);
        e.positive("dynamics.u_max", d.u_max);
        e.positive("dynamics.r_col", d.r_col);
        let h = &self.horizon;
        e.positive("horizon.t_h", h.t_h);
        e.positive("horizon.replan_every", h.replan_every);
        e.positive("horizon.dt_inner", h.dt_inner);
        e.positive("horizon.dt_outer", h.dt_outer);
        e.positive("horizon.t_f", h.t_f);
        if h.replan_every > h.t_h {
            e.push("horizon.replan_every", format!("{} s is longer than the horizon t_h = {} s: agents would fly beyond their collision-checked plan", h.replan_every, h.t_h));
        }
        if h.dt_inner > 0.0
            && ((h.replan_every / h.dt_inner).round() * h.dt_inner - h.replan_every).abs() > 1e-9
        {
            e.push(
                "horizon.replan_every",
                format!(
                    "{} s is not a multiple of dt_inner = {} s: agents fly the plan's samples between replans",
                    h.replan_every, h.dt_inner
                ),
            );
        }
        if h.t_h > h.t_f {
            e.push(
                "horizon.t_h",
                format!("{} s is longer than the mission t_f = {} s", h.t_h, h.t_f),
            );
        }
        if h.dt_inner > 0.0 && ((h.t_h / h.dt_inner).round() * h.dt_inner - h.t_h).abs() > 1e-9 {
            e.push(
                "horizon.t_h",
                format!(
                    "{} s is not a multiple of dt_inner = {} s",
                    h.t_h, h.dt_inner
                ),
            );
        }
        let a = &self.algorithm;
        e.positive("algorithm.eps_cf", a.eps_cf);
        e.positive("algorithm.eps_scp", a.eps_scp);
        e.positive("algorithm.lambda", a.lambda);
        if let Some(r) = a.r_comm {
            e.positive("algorithm.r_comm", r);
        }
        if let Some(p) = a.progress {
            e.non_negative("algorithm.progress", p);
        }
        // Assumption 10: agents farther apart than R_comm at a round's start cannot meet
        // (each plan's safe part stays within reach_at_rest(T_H) of its start, for ever), so
        // a plan only has to keep clear of the neighbours it hears. The paper's
        // 2·V_max·T_H + r_col is more than this whenever dt_inner ≤ 2·V_max/U_max.
        // What a step of constant acceleration may leave its chord by: one agent, and the
        // relative motion of two ([`crate::planner::corridor`]).
        let bow = self.margins().bow(h.dt_inner).max(0.0);
        let pair_bow = self.margins().pair_bow(h.dt_inner).max(0.0);
        if let (Some(r), true) = (a.r_comm, d.u_max > 0.0 && d.v_max > 0.0) {
            let reach = crate::planner::grid::reach_at_rest(d.v_max, d.u_max, h.t_h);
            let need = 2.0 * reach + d.r_col + pair_bow;
            if r < need * (1.0 - 1e-12) {
                e.push(
                    "algorithm.r_comm",
                    format!("{r} m is less than {need:.2} m = 2·(V_max·T_H − V_max²/(2·U_max)) + r_col + U_max·dt_inner²/4 (Assumption 10): agents out of each other's hearing could meet within a horizon"),
                );
            }
        }
        // The window flown before the next plan must end before a plan's braking branch
        // leaves its main one.
        let brake =
            crate::planner::grid::braking_steps(d.v_max, d.u_max, h.dt_inner) as f64 * h.dt_inner;
        if h.dt_inner > 0.0 && h.replan_every + brake > h.t_h + 1e-9 && h.t_h < h.t_f {
            e.push(
                "horizon.t_h",
                format!("{} s leaves no {} s to brake in after the {} s window flown before the next plan (V_max/U_max in steps of dt_inner)", h.t_h, brake, h.replan_every),
            );
        }
        e.positive("ally.rcs", self.ally.rcs);
        e.positive("ally.distance", self.ally.distance);

        if self.tasks.is_empty() {
            e.push("tasks", "a mission needs at least one task".into());
        }
        if self.agents.len() <= self.tasks.len() {
            e.push("agents", format!("{} agents for {} tasks: the paper's setting needs more agents than tasks (n_t < n_a)", self.agents.len(), self.tasks.len()));
        }
        if self.tasks.len() > u16::MAX as usize - 1 {
            e.push("tasks", "too many tasks".into());
        }

        // Obstacles.
        for (k, o) in self.obstacles.iter().enumerate() {
            e.finite_vec(&format!("obstacles[{k}].center"), o.center);
            e.positive(&format!("obstacles[{k}].radius"), o.radius);
        }
        let circles = self.circles();

        // Agents.
        let mut ids = std::collections::HashMap::new();
        let mut imps = std::collections::HashMap::new();
        for (i, ag) in self.agents.iter().enumerate() {
            let f = format!("agents[{i}]");
            if ag.id == AgentId::MAX {
                e.push(&format!("{f}.id"), format!("{} is reserved", AgentId::MAX));
            }
            if let Some(prev) = ids.insert(ag.id, i) {
                e.push(
                    &format!("{f}.id"),
                    format!("id {} is also used by agents[{prev}]", ag.id),
                );
            }
            if let Some(prev) = imps.insert(ag.importance(), i) {
                e.push(&format!("{f}.importance"), format!("importance {} is also that of agents[{prev}]; Assumption 8 needs distinct importances", ag.importance()));
            }
            e.finite_vec(&format!("{f}.position"), ag.position);
            e.finite_vec(&format!("{f}.velocity"), ag.velocity);
            if crate::geometry::norm(ag.velocity) > d.v_max * (1.0 + 1e-9) {
                e.push(
                    &format!("{f}.velocity"),
                    format!(
                        "speed {:.2} m/s exceeds v_max = {} m/s",
                        crate::geometry::norm(ag.velocity),
                        d.v_max
                    ),
                );
            }
            e.positive(&format!("{f}.k_a"), ag.k_a);
            // The planner proves a step clear of an obstacle by its chord, with the step's
            // bow U_max·dt_inner²/8 to spare.
            for (k, c) in circles.iter().enumerate() {
                let dd = dist(ag.position, c.center);
                if dd < c.radius {
                    e.push(
                        &format!("{f}.position"),
                        format!(
                            "starts inside obstacles[{k}] ({dd:.1} m from its centre, radius {})",
                            c.radius
                        ),
                    );
                } else if dd < c.radius + bow {
                    e.push(
                        &format!("{f}.position"),
                        format!(
                            "starts {dd:.2} m from the centre of obstacles[{k}], within its radius {} plus U_max·dt_inner²/8 = {bow} m",
                            c.radius
                        ),
                    );
                }
            }
        }
        // Agents that stand still this far apart can be proved apart by r_col in continuous
        // time once they move.
        let clear = d.r_col + pair_bow;
        // Pairwise start distances (sorted sweep on x keeps this near-linear).
        let mut order: Vec<usize> = (0..self.agents.len()).collect();
        order.sort_by(|&x, &y| self.agents[x].position[0].total_cmp(&self.agents[y].position[0]));
        for (oi, &x) in order.iter().enumerate() {
            for &y in &order[oi + 1..] {
                let (px, py) = (self.agents[x].position, self.agents[y].position);
                if py[0] - px[0] >= clear {
                    break;
                }
                let dd = dist(px, py);
                if dd < clear {
                    let (lo, hi) = (x.min(y), x.max(y));
                    e.push(
                        &format!("agents[{hi}].position"),
                        format!(
                            "{dd:.2} m from agents[{lo}], closer than r_col + U_max·dt_inner²/4 = {clear} m"
                        ),
                    );
                }
            }
        }

        // Tasks and work positions.
        let mut names = std::collections::HashMap::new();
        let mut all_positions: Vec<(usize, usize, Vec2)> = Vec::new();
        for (j, t) in self.tasks.iter().enumerate() {
            let f = format!("tasks[{j}]");
            if let Some(prev) = names.insert(t.name.clone(), j) {
                e.push(
                    &format!("{f}.name"),
                    format!("name {:?} is also used by tasks[{prev}]", t.name),
                );
            }
            e.finite_vec(&format!("{f}.center"), t.center);
            e.positive(&format!("{f}.k_r"), t.k_r);
            e.positive(&format!("{f}.burn_through"), t.burn_through);
            if let Some(l) = &t.main_lobe {
                if !l.direction_deg.is_finite() {
                    e.push(
                        &format!("{f}.main_lobe.direction_deg"),
                        format!("must be finite, got {}", l.direction_deg),
                    );
                }
                if !(l.width_deg >= 0.0 && l.width_deg < 360.0) {
                    e.push(
                        &format!("{f}.main_lobe.width_deg"),
                        format!("{} is not in [0, 360)", l.width_deg),
                    );
                }
            }
            for (k, c) in circles.iter().enumerate() {
                if dist(t.center, c.center) < c.radius {
                    e.push(
                        &format!("{f}.center"),
                        format!("lies inside obstacles[{k}]"),
                    );
                }
            }
            if let PositionsSpec::Rings(r) = &t.positions {
                if r.spacing.is_nan() || r.spacing < clear {
                    e.push(&format!("{f}.positions.rings.spacing"), format!("{} m is below r_col + U_max·dt_inner²/4 = {clear} m: agents parked on neighbouring positions could not be proved apart", r.spacing));
                    continue;
                }
                if let Some(fr) = r.first_radius {
                    if fr.is_nan() || fr < m.d_min {
                        e.push(
                            &format!("{f}.positions.rings.first_radius"),
                            format!("{fr} m is inside d_min = {} m", m.d_min),
                        );
                        continue;
                    }
                }
            }
            let ps = self.positions(j);
            let pf = match &t.positions {
                PositionsSpec::List(_) => format!("{f}.positions.list"),
                PositionsSpec::Rings(_) => format!("{f}.positions.rings"),
            };
            if ps.len() < self.agents.len() {
                e.push(&pf, format!("{} work positions for {} agents: every task must be able to hold every agent (add positions or raise rings.count)", ps.len(), self.agents.len()));
            }
            for (m_idx, p) in ps.iter().enumerate() {
                let pfm = format!("{pf}[{m_idx}]");
                if !(p[0].is_finite() && p[1].is_finite()) {
                    e.push(&pfm, "is not finite".into());
                    continue;
                }
                let dd = dist(*p, t.center);
                if dd < m.d_min * (1.0 - 1e-9) {
                    e.push(
                        &pfm,
                        format!("{dd:.2} m from the radar, inside d_min = {} m", m.d_min),
                    );
                }
                if let Some(l) = &t.main_lobe {
                    if l.contains(t.center, *p) {
                        e.push(&pfm, "lies in the radar's main lobe".into());
                    }
                }
                for (k, c) in circles.iter().enumerate() {
                    if dist(*p, c.center) < c.radius {
                        e.push(&pfm, format!("lies inside obstacles[{k}]"));
                    }
                }
                all_positions.push((j, m_idx, *p));
            }
        }
        // Positions closer than r_col (of one task, or of two tasks).
        all_positions.sort_by(|x, y| x.2[0].total_cmp(&y.2[0]));
        let mut reported = 0usize;
        for (a_i, &(ja, ma, pa)) in all_positions.iter().enumerate() {
            for &(jb, mb, pb) in &all_positions[a_i + 1..] {
                if pb[0] - pa[0] >= clear {
                    break;
                }
                let dd = dist(pa, pb);
                if dd < clear * (1.0 - 1e-9) && reported < 20 {
                    reported += 1;
                    e.push(
                        &format!("tasks[{jb}].positions[{mb}]"),
                        format!(
                            "{dd:.2} m from tasks[{ja}].positions[{ma}], closer than r_col + U_max·dt_inner²/4 = {clear} m"
                        ),
                    );
                }
            }
        }

        // Failures.
        for (k, fl) in self.failures.iter().enumerate() {
            let f = format!("failures[{k}]");
            if !(fl.at >= 0.0 && fl.at <= h.t_f) {
                e.push(
                    &format!("{f}.at"),
                    format!("{} s is outside the mission [0, {}] s", fl.at, h.t_f),
                );
            }
            for id in &fl.agents {
                if !ids.contains_key(id) {
                    e.push(
                        &format!("{f}.agents"),
                        format!("agent {id} is not in the mission"),
                    );
                }
            }
            match (&fl.task, fl.fraction) {
                (Some(name), Some(fr)) => {
                    if !names.contains_key(name) {
                        e.push(&format!("{f}.task"), format!("no task is named {name:?}"));
                    }
                    if !(fr > 0.0 && fr <= 1.0) {
                        e.push(&format!("{f}.fraction"), format!("{fr} is not in (0, 1]"));
                    }
                }
                (None, None) => {
                    if fl.agents.is_empty() {
                        e.push(&f, "names neither agents nor a task and fraction".into());
                    }
                }
                _ => e.push(&f, "task and fraction go together".into()),
            }
        }

        // Agents that start moving: the first round's plans grow from each braking to rest
        // where it is, and the planner's guarantee needs those plans safe to begin with.
        if e.0.is_empty() && self.agents.iter().any(|a| a.velocity != [0.0, 0.0]) {
            self.check_braking(&mut e);
        }

        // Assumption 1 (necessary conditions), only when the rest is sound.
        if e.0.is_empty() {
            let inst = super::costs::abstract_instance_at_start(self);
            match inst {
                Ok(inst) => {
                    let total_best: f64 = (0..inst.n_agents)
                        .map(|i| (0..inst.n_tasks).map(|j| inst.w(i, j)).fold(0.0, f64::max))
                        .sum();
                    let total_req: f64 = inst.r.iter().sum();
                    if total_best < total_req {
                        e.push("agents", format!(
                            "Assumption 1 fails: even with every agent on its best task the swarm brings Σ max_j w̄_ij = {total_best:.4e}, short of Σ R_j = {total_req:.4e} by {:.4e} ({:.1} %)",
                            total_req - total_best,
                            100.0 * (total_req - total_best) / total_req
                        ));
                    }
                    for j in 0..inst.n_tasks {
                        let all: f64 = (0..inst.n_agents).map(|i| inst.w(i, j).max(0.0)).sum();
                        if all < inst.r[j] {
                            e.push(&format!("tasks[{j}]"), format!(
                                "Assumption 1 fails: all agents together bring {all:.4e} to this task, short of R = {:.4e} by {:.1} %",
                                inst.r[j],
                                100.0 * (inst.r[j] - all) / inst.r[j]
                            ));
                        }
                    }
                }
                Err(err) => e.push("agents", err.to_string()),
            }
        }
        e.0
    }

    /// The corridor's geometry for this scenario's dynamics, without the planner's δ: what
    /// validation checks the proof's margins with.
    fn margins(&self) -> crate::planner::corridor::Margins {
        crate::planner::corridor::Margins {
            r_col: self.dynamics.r_col,
            delta: 0.0,
            v_max: self.dynamics.v_max,
            u_max: self.dynamics.u_max,
        }
    }

    /// The first round's start plans (every agent braking to rest at U_max from its start
    /// state) must keep the invariant of the planner ([`crate::planner`]): pairwise and from
    /// the obstacles, with the margins a step's bow needs.
    fn check_braking(&self, e: &mut Errors) {
        use crate::planner::{corridor, grid::Grid, plan::Plan};
        let d = &self.dynamics;
        let grid = Grid::for_scenario(self, 0.0);
        let m = self.margins();
        let mut plans = Vec::with_capacity(self.agents.len());
        for (i, a) in self.agents.iter().enumerate() {
            match Plan::brake(&grid, a.position, a.velocity, d.u_max) {
                Some(p) => plans.push(p),
                None => {
                    e.push(
                        &format!("agents[{i}].velocity"),
                        format!(
                            "braking from it takes longer than the horizon t_h = {} s",
                            self.horizon.t_h
                        ),
                    );
                    return;
                }
            }
        }
        let circles = self.circles();
        let reach = d.v_max * self.horizon.t_h;
        let mut reported = 0;
        for i in 0..plans.len() {
            if self.agents[i].velocity != [0.0, 0.0] {
                let x = corridor::obstacle_margin(&grid, &plans[i], &circles, &m);
                if x < 0.0 {
                    e.push(&format!("agents[{i}].velocity"), format!("braking from it comes {:.2} m short of an obstacle's radius plus U_max·dt_inner²/8", -x));
                }
            }
            for j in i + 1..plans.len() {
                let moving =
                    self.agents[i].velocity != [0.0, 0.0] || self.agents[j].velocity != [0.0, 0.0];
                if !moving
                    || dist(self.agents[i].position, self.agents[j].position)
                        > 2.0 * reach + d.r_col + 1.0
                {
                    continue;
                }
                let x = corridor::pair_margin(&grid, &plans[i], &plans[j], &m);
                if x < 0.0 && reported < 20 {
                    reported += 1;
                    e.push(&format!("agents[{j}].velocity"), format!("braking from the start states, agents[{i}] and agents[{j}] come {:.2} m closer than r_col + U_max·dt_inner²/4", -x));
                }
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

#[derive(Default)]
struct Errors(Vec<FieldError>);

impl Errors {
    fn push(&mut self, field: &str, reason: String) {
        self.0.push(FieldError {
            field: field.to_string(),
            reason,
        });
    }
    fn positive(&mut self, field: &str, v: f64) {
        if !(v.is_finite() && v > 0.0) {
            self.push(field, format!("must be a positive number, got {v}"));
        }
    }
    fn non_negative(&mut self, field: &str, v: f64) {
        if !(v.is_finite() && v >= 0.0) {
            self.push(field, format!("must be a non-negative number, got {v}"));
        }
    }
    fn finite_vec(&mut self, field: &str, v: Vec2) {
        if !(v[0].is_finite() && v[1].is_finite()) {
            self.push(field, format!("must be finite, got [{}, {}]", v[0], v[1]));
        }
    }
}
