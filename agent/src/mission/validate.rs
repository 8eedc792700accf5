//! Validation of a [`Scenario`]: every field's meaning (not only its type), the sizes the
//! project accepts ([`super::limits`]) and what the planner's safety proof needs of the
//! start (R_comm above the reach bound, starts apart by r_col plus a step's bow, start
//! states that can brake clear).

use super::scenario::{FieldError, PositionsSpec, Scenario};
use protocol::AgentId;

use crate::geometry::{dist, Vec2};

impl Scenario {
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
    /// validation (and the tests) check the proof's margins with.
    pub fn margins(&self) -> crate::planner::corridor::Margins {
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
