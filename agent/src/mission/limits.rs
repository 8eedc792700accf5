//! Bounds on a scenario's sizes and values, each with its reason, and an estimate of the
//! memory a mission needs, so that a scenario too large to fly is refused before anything
//! is allocated for it.
//!
//! The bounds are far above every mission measured (200 agents, 5 tasks, 3 obstacles, 45
//! plan steps, 240 s); what they exclude are files that would exhaust memory or time, or
//! values at which the geometry's floating-point arithmetic loses the precision the
//! planner's proof relies on.

use super::scenario::{FieldError, PositionsSpec, Scenario};

/// Agents: ids are u32 and membership sets are bit sets sent in every frame; the in-process
/// simulator delivers every broadcast to every agent (n_a² deliveries per message round).
pub const MAX_AGENTS: usize = 10_000;
/// Tasks: partitions travel as u16 per member, cost rows have one entry per task.
pub const MAX_TASKS: usize = 1_000;
/// Obstacles: the shortest paths (Assumption 2) build a tangent graph of O(K²) edges, each
/// checked against every obstacle.
pub const MAX_OBSTACLES: usize = 1_000;
/// Work positions of one task (a list or `rings.count`): the exact position assignment is
/// cubic in them.
pub const MAX_POSITIONS: usize = 20_000;
/// Scheduled failures.
pub const MAX_FAILURES: usize = 10_000;
/// Steps of one plan (T_H/Δt_inner plus (t_f − T_H)/Δt_outer): every solve of Problem 6 has
/// about ten variables and one cone per step.
pub const MAX_PLAN_STEPS: usize = 10_000;
/// Samples of the flown trajectory per agent (t_f/Δt_inner), all kept in results.json.
pub const MAX_SAMPLES: usize = 1_000_000;
/// Rounds of the mission (t_f/Δ_replan).
pub const MAX_ROUNDS: usize = 100_000;
/// Largest coordinate, radius or length, m: f64 then still resolves 2e-9 m, well inside
/// the 1e-6 m tolerances of the planner's checks.
pub const MAX_COORDINATE: f64 = 1e7;
/// Largest angle, degrees: the lobe test reduces directions modulo 360°, which loses all
/// precision (and takes ever longer) for huge values.
pub const MAX_DEGREES: f64 = 3_600.0;
/// Largest scenario file, bytes (10 000 agents with every optional field take about 2 MB).
pub const MAX_FILE_BYTES: u64 = 16 << 20;
/// Default limit of [`Scenario::memory_estimate`], bytes; a flag of `sim` and `run` raises it.
pub const DEFAULT_MEMORY_LIMIT: u64 = 4 << 30;

/// Counts that a mission's arrays are sized by, computed without allocating.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sizes {
    pub agents: usize,
    pub tasks: usize,
    pub positions: usize,
    pub plan_steps: usize,
    pub inner_steps: usize,
    pub samples: usize,
    pub rounds: usize,
}

/// `x / step` rounded up, saturated at `usize::MAX` (NaN and negatives count as 0).
fn count(x: f64, step: f64) -> usize {
    let n = (x / step).ceil();
    if n.is_nan() || n <= 0.0 {
        0
    } else if n >= usize::MAX as f64 {
        usize::MAX
    } else {
        n as usize
    }
}

impl Scenario {
    /// The counts the mission's arrays are sized by (saturating; no allocation).
    pub fn sizes(&self) -> Sizes {
        let h = &self.horizon;
        let inner = count(h.t_h.min(h.t_f), h.dt_inner);
        let outer = count(h.t_f - h.t_h, h.dt_outer);
        Sizes {
            agents: self.agents.len(),
            tasks: self.tasks.len(),
            positions: self
                .tasks
                .iter()
                .map(|t| match &t.positions {
                    PositionsSpec::List(l) => l.len(),
                    PositionsSpec::Rings(r) => r.count,
                })
                .fold(0usize, usize::saturating_add),
            plan_steps: inner.saturating_add(outer),
            inner_steps: inner,
            samples: count(h.t_f, h.dt_inner),
            rounds: count(h.t_f, h.replan_every),
        }
    }

    /// An estimate of the memory a mission needs at its peak, bytes: the flown samples
    /// (kept for results.json, about 400 bytes each with their JSON), every agent's copy
    /// of every neighbour's plan (48 bytes per step), the round records and cost tables.
    /// Saturating: sizes beyond every bound never wrap round to small estimates.
    pub fn memory_estimate(&self) -> u64 {
        let s = self.sizes();
        let (n, m) = (s.agents as u64, s.tasks as u64);
        let samples = n.saturating_mul(s.samples as u64).saturating_mul(400);
        let series = (s.samples as u64).saturating_mul(n.saturating_mul(16).saturating_add(m * 8));
        let plans = n
            .saturating_mul(n)
            .saturating_mul(s.plan_steps as u64)
            .saturating_mul(48);
        let rounds = (s.rounds as u64).saturating_mul(n.saturating_mul(200 + 64 * m));
        let positions = (s.positions as u64).saturating_mul(16);
        samples
            .saturating_add(series)
            .saturating_add(plans)
            .saturating_add(rounds)
            .saturating_add(positions)
    }

    /// Refuses a mission whose [`Scenario::memory_estimate`] exceeds `limit` bytes.
    pub fn check_memory(&self, limit: u64) -> Result<u64, String> {
        let need = self.memory_estimate();
        let sz = self.sizes();
        if need > limit {
            Err(format!(
                "the mission {:?} needs about {} of memory, more than the limit of {} (raise it with --memory-limit-gib): {} agents, {} samples each, {} plan steps, {} rounds",
                self.name,
                gib(need),
                gib(limit),
                sz.agents,
                sz.samples,
                sz.plan_steps,
                sz.rounds
            ))
        } else {
            Ok(need)
        }
    }
}

fn gib(bytes: u64) -> String {
    format!("{:.2} GiB", bytes as f64 / (1u64 << 30) as f64)
}

/// Every bound a scenario breaks, by field. When any size bound fails, the scenario's
/// positions must not be expanded nor its pairs compared: the caller stops there.
pub fn check(s: &Scenario) -> Vec<FieldError> {
    let mut e = Vec::new();
    let mut push = |field: String, reason: String| e.push(FieldError { field, reason });
    let most = |what: &str, n: usize, max: usize| {
        (n > max).then(|| format!("{n} {what}, more than the {max} a mission may have"))
    };
    let sz = s.sizes();
    if let Some(r) = most("agents", sz.agents, MAX_AGENTS) {
        push("agents".into(), r);
    }
    if let Some(r) = most("tasks", sz.tasks, MAX_TASKS) {
        push("tasks".into(), r);
    }
    if let Some(r) = most("obstacles", s.obstacles.len(), MAX_OBSTACLES) {
        push("obstacles".into(), r);
    }
    if let Some(r) = most("failures", s.failures.len(), MAX_FAILURES) {
        push("failures".into(), r);
    }
    for (j, t) in s.tasks.iter().enumerate() {
        let (field, n) = match &t.positions {
            PositionsSpec::List(l) => (format!("tasks[{j}].positions.list"), l.len()),
            PositionsSpec::Rings(r) => (format!("tasks[{j}].positions.rings.count"), r.count),
        };
        if let Some(r) = most("work positions", n, MAX_POSITIONS) {
            push(field, r);
        }
    }
    let h = &s.horizon;
    for (counted, n, max, what) in [
        (
            h.dt_inner > 0.0 && h.dt_outer > 0.0,
            sz.plan_steps,
            MAX_PLAN_STEPS,
            format!(
                "a plan from 0 to t_f = {} s on steps of {} s (inside t_h = {} s) and {} s would have {} steps",
                h.t_f, h.dt_inner, h.t_h, h.dt_outer, sz.plan_steps
            ),
        ),
        (
            h.dt_inner > 0.0,
            sz.samples,
            MAX_SAMPLES,
            format!(
                "t_f = {} s in samples of dt_inner = {} s is {} samples per agent",
                h.t_f, h.dt_inner, sz.samples
            ),
        ),
        (
            h.replan_every > 0.0,
            sz.rounds,
            MAX_ROUNDS,
            format!(
                "t_f = {} s replanned every {} s is {} rounds",
                h.t_f, h.replan_every, sz.rounds
            ),
        ),
    ] {
        if counted && n > max {
            push("horizon.t_f".into(), format!("{what}, more than {max}"));
        }
    }
    for (j, t) in s.tasks.iter().enumerate() {
        if let Some(l) = &t.main_lobe {
            if l.direction_deg.is_finite() && l.direction_deg.abs() > MAX_DEGREES {
                push(
                    format!("tasks[{j}].main_lobe.direction_deg"),
                    format!(
                        "{}° is beyond ±{MAX_DEGREES}°: give the direction within one turn",
                        l.direction_deg
                    ),
                );
            }
        }
    }
    // Magnitudes: every length and coordinate within MAX_COORDINATE.
    let mut length = |field: String, v: f64| {
        if v.is_finite() && v.abs() > MAX_COORDINATE {
            push(
                field,
                format!("{v} m is beyond ±{MAX_COORDINATE:e} m, where the geometry loses the precision the planner's checks need"),
            );
        }
    };
    let xy = |length: &mut dyn FnMut(String, f64), field: String, p: [f64; 2]| {
        length(format!("{field}[0]"), p[0]);
        length(format!("{field}[1]"), p[1]);
    };
    for (i, a) in s.agents.iter().enumerate() {
        xy(&mut length, format!("agents[{i}].position"), a.position);
    }
    for (j, t) in s.tasks.iter().enumerate() {
        xy(&mut length, format!("tasks[{j}].center"), t.center);
        match &t.positions {
            PositionsSpec::List(l) => {
                for (k, p) in l.iter().enumerate().take(MAX_POSITIONS) {
                    xy(&mut length, format!("tasks[{j}].positions.list[{k}]"), *p);
                }
            }
            PositionsSpec::Rings(r) => {
                length(format!("tasks[{j}].positions.rings.spacing"), r.spacing);
                if let Some(f) = r.first_radius {
                    length(format!("tasks[{j}].positions.rings.first_radius"), f);
                }
            }
        }
    }
    for (k, o) in s.obstacles.iter().enumerate().take(MAX_OBSTACLES) {
        xy(&mut length, format!("obstacles[{k}].center"), o.center);
        length(format!("obstacles[{k}].radius"), o.radius);
    }
    length("model.d_min".into(), s.model.d_min);
    length("dynamics.r_col".into(), s.dynamics.r_col);
    if let Some(r) = s.algorithm.r_comm {
        length("algorithm.r_comm".into(), r);
    }
    length("ally.distance".into(), s.ally.distance);
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Scenario {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/jamming-50.toml");
        Scenario::load(std::path::Path::new(path)).expect("jamming-50 is valid")
    }

    fn fields(s: &Scenario) -> Vec<String> {
        s.validate().into_iter().map(|e| e.field).collect()
    }

    #[test]
    fn the_papers_mission_is_well_inside_every_bound() {
        let s = paper();
        assert!(check(&s).is_empty());
        let need = s.memory_estimate();
        assert!(need > 1 << 20 && need < 100 << 20, "{need}");
        assert_eq!(s.check_memory(DEFAULT_MEMORY_LIMIT), Ok(need));
        assert!(s
            .check_memory(need - 1)
            .unwrap_err()
            .contains("--memory-limit-gib"));
    }

    #[test]
    fn an_endless_mission_is_refused_by_its_t_f() {
        let mut s = paper();
        s.horizon.t_f = 1e12;
        let f = fields(&s);
        assert!(
            !f.is_empty() && f.iter().all(|f| f == "horizon.t_f"),
            "{f:?}"
        );
        assert!(s.memory_estimate() > DEFAULT_MEMORY_LIMIT);
        s.horizon.t_f = f64::INFINITY;
        assert!(fields(&s).contains(&"horizon.t_f".to_string()));
    }

    #[test]
    fn every_size_bound_names_its_field() {
        let base = paper();
        let mut s = base.clone();
        s.agents = vec![s.agents[0].clone(); MAX_AGENTS + 1];
        assert_eq!(fields(&s), ["agents"]);
        let mut s = base.clone();
        s.tasks = vec![s.tasks[0].clone(); MAX_TASKS + 1];
        assert!(fields(&s).contains(&"tasks".to_string()));
        let mut s = base.clone();
        s.obstacles = vec![s.obstacles[0]; MAX_OBSTACLES + 1];
        assert_eq!(fields(&s), ["obstacles"]);
        let mut s = base.clone();
        s.failures = vec![s.failures[0].clone(); MAX_FAILURES + 1];
        assert_eq!(fields(&s), ["failures"]);
        let mut s = base.clone();
        match &mut s.tasks[1].positions {
            PositionsSpec::Rings(r) => r.count = usize::MAX,
            PositionsSpec::List(_) => unreachable!("jamming-50 uses rings"),
        }
        assert_eq!(fields(&s), ["tasks[1].positions.rings.count"]);
        let mut s = base.clone();
        s.tasks[0].positions = PositionsSpec::List(vec![[0.0, 0.0]; MAX_POSITIONS + 1]);
        assert_eq!(fields(&s), ["tasks[0].positions.list"]);
        let mut s = base.clone();
        s.horizon.dt_outer = 1e-3;
        assert_eq!(fields(&s), ["horizon.t_f"]);
        let mut s = base.clone();
        s.horizon.replan_every = 1e-3;
        assert!(fields(&s).contains(&"horizon.t_f".to_string()));
    }

    #[test]
    fn lengths_beyond_the_precision_bound_are_refused() {
        let base = paper();
        let mut s = base.clone();
        s.agents[3].position = [2e7, 0.0];
        assert_eq!(fields(&s), ["agents[3].position[0]"]);
        let mut s = base.clone();
        s.obstacles[1].radius = 1e9;
        assert_eq!(fields(&s), ["obstacles[1].radius"]);
        let mut s = base;
        s.tasks[2].center = [0.0, -1e300];
        assert_eq!(fields(&s), ["tasks[2].center[1]"]);
    }

    #[test]
    fn non_finite_values_are_named() {
        let base = paper();
        let mut s = base.clone();
        s.tasks[0].main_lobe.as_mut().expect("a lobe").direction_deg = f64::NAN;
        assert_eq!(fields(&s), ["tasks[0].main_lobe.direction_deg"]);
        let mut s = base.clone();
        // Found by the generated-input test: a lobe direction of 1e300 made every ring
        // point fall in the lobe and the rings rule try points for 40 s.
        s.tasks[1].main_lobe.as_mut().expect("a lobe").direction_deg = 1e300;
        assert_eq!(fields(&s), ["tasks[1].main_lobe.direction_deg"]);
        let mut s = base.clone();
        if let PositionsSpec::Rings(r) = &mut s.tasks[2].positions {
            r.first_radius = Some(f64::NAN);
        }
        assert_eq!(fields(&s), ["tasks[2].positions.rings.first_radius"]);
        let mut s = base;
        s.dynamics.u_max = f64::INFINITY;
        assert!(fields(&s).contains(&"dynamics.u_max".to_string()));
    }
}
