//! Random scenarios of the jamming-50 family, for tests, benchmarks and users' own studies.
//!
//! Layout (the same choices as `scenarios/jamming-50.toml`): agents start at rest in a grid
//! block around the origin (2·r_col apart); radars stand on an arc to the east, far enough
//! that the block is clear of their position rings; obstacles of 60 m lie between; each radar's
//! main lobe (30° wide) points west, towards the protected allies. k^A is uniform in
//! [0.025, 0.050]; k^R is drawn so that the swarm holds about 2–3 times the total
//! requirement (Assumption 1 with margin). t_f leaves 40 % slack over the longest straight
//! flight at V_max.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::jamming::{self, JammingModel};
use super::scenario::*;
use crate::geometry::{dist, Vec2};

/// Parameters of a generated scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FamilyParams {
    pub agents: usize,
    pub tasks: usize,
    pub obstacles: usize,
    pub seed: u64,
    /// Communication radius; `None`: complete graph.
    pub r_comm: Option<f64>,
    /// Schedule the paper's failure (half of the first task's agents at 35 s).
    pub failure: bool,
}

pub const PAPER_MODEL: JammingModel = JammingModel {
    d_min: 60.0,
    g_side: 0.001,
    k_a_loss_per_km: 0.005,
};

/// Agents in a grid block centred on `center`, `spacing` apart, about twice as tall as wide.
pub fn grid_block(n: usize, spacing: f64, center: Vec2) -> Vec<Vec2> {
    let cols = ((n as f64 / 2.0).sqrt().ceil() as usize).max(1);
    let rows = n.div_ceil(cols);
    (0..n)
        .map(|k| {
            let (c, r) = (k % cols, k / cols);
            [
                center[0] + (c as f64 - (cols - 1) as f64 / 2.0) * spacing,
                center[1] + (r as f64 - (rows - 1) as f64 / 2.0) * spacing,
            ]
        })
        .collect()
}

/// A valid random scenario of the family.
pub fn family(p: FamilyParams) -> Scenario {
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let r_col = 15.0;
    let spacing = 2.0 * r_col;
    let starts = grid_block(p.agents, spacing, [0.0, 0.0]);
    let block_h = starts.iter().map(|q| q[1].abs()).fold(0.0, f64::max);
    let block_w = starts.iter().map(|q| q[0].abs()).fold(0.0, f64::max);
    // Rings of N positions 20 m apart reach out to about this radius.
    let ring_r = 60.0 + (p.agents as f64 * 400.0 / std::f64::consts::PI + 3600.0).sqrt();
    let reach = (block_w + 1000.0).max(block_h * 0.8 + 2.0 * ring_r);
    let agents: Vec<AgentSpec> = starts
        .iter()
        .enumerate()
        .map(|(k, &q)| AgentSpec {
            id: k as u32,
            position: q,
            velocity: [0.0, 0.0],
            k_a: round6(rng.random_range(0.025..=0.050)),
            importance: None,
        })
        .collect();
    // Radars on an arc east of the block, spread ±(block height) in y, 2.2 ring radii apart.
    let spread = (block_h + ring_r).max(1.1 * ring_r * p.tasks as f64);
    let mut tasks = Vec::with_capacity(p.tasks);
    let mean_w = PAPER_MODEL.initial_resource(0.0375) - PAPER_MODEL.cost(reach * 1.1);
    let total_req = p.agents as f64 * mean_w / 2.5;
    let unit = jamming::requirement(1.0, 5.0, 20_000.0, 1.0);
    let shares: Vec<f64> = (0..p.tasks).map(|_| rng.random_range(0.5..=1.0)).collect();
    let share_sum: f64 = shares.iter().sum();
    for (j, share) in shares.iter().enumerate() {
        let y = if p.tasks == 1 {
            0.0
        } else {
            spread * (1.0 - 2.0 * j as f64 / (p.tasks - 1) as f64)
        };
        let x = reach + rng.random_range(0.0..100.0) + if j % 2 == 1 { ring_r } else { 0.0 };
        let k_r = (total_req * share / share_sum / unit / 1e6).round() * 1e6;
        tasks.push(TaskSpec {
            name: format!("radar-{}", j + 1),
            center: [x.round(), y.round()],
            k_r,
            burn_through: 1.0,
            main_lobe: Some(MainLobe {
                direction_deg: 180.0,
                width_deg: 30.0,
            }),
            positions: PositionsSpec::Rings(RingsRule {
                spacing: 20.0,
                count: p.agents,
                first_radius: None,
            }),
        });
    }
    let mut s = Scenario {
        name: format!(
            "family-{}a-{}t-{}o-seed{}",
            p.agents, p.tasks, p.obstacles, p.seed
        ),
        seed: p.seed,
        model: PAPER_MODEL,
        dynamics: Dynamics {
            v_max: 10.0,
            u_max: 3.0,
            r_col,
        },
        horizon: Horizon {
            t_h: 30.0,
            replan_every: 20.0,
            dt_inner: 1.0,
            dt_outer: 10.0,
            t_f: 180.0,
        },
        algorithm: AlgorithmParams {
            eps_cf: 0.05,
            eps_scp: 2.5,
            lambda: 0.5,
            r_comm: p.r_comm,
            progress: None,
            balance_positions: None,
            stop_unpressed: None,
        },
        ally: Ally {
            rcs: 5.0,
            distance: 20_000.0,
        },
        agents,
        tasks,
        obstacles: Vec::new(),
        failures: Vec::new(),
    };
    // Obstacles between block and radars, clear of agents, radars and positions.
    let positions: Vec<Vec2> = (0..p.tasks).flat_map(|j| s.positions(j)).collect();
    let mut tries = 0;
    while s.obstacles.len() < p.obstacles && tries < 10_000 {
        tries += 1;
        let c = [
            rng.random_range(block_w + 150.0..(reach - ring_r).max(block_w + 200.0)),
            rng.random_range(-spread..=spread),
        ];
        let r = 60.0;
        let clear = s.agents.iter().all(|a| dist(a.position, c) > r + r_col)
            && s.tasks.iter().all(|t| dist(t.center, c) > r + 60.0)
            && positions.iter().all(|q| dist(*q, c) > r + r_col)
            && s.obstacles
                .iter()
                .all(|o| dist(o.center, c) > o.radius + r + 2.0 * r_col);
        if clear {
            s.obstacles.push(ObstacleSpec {
                center: [c[0].round(), c[1].round()],
                radius: r,
            });
        }
    }
    let longest = s
        .agents
        .iter()
        .flat_map(|a| s.tasks.iter().map(move |t| dist(a.position, t.center)))
        .fold(0.0, f64::max);
    s.horizon.t_f = ((1.4 * longest / s.dynamics.v_max) / 10.0).ceil().max(6.0) * 10.0;
    if p.failure && !s.tasks.is_empty() {
        s.failures.push(FailureSpec {
            at: 35.0,
            agents: Vec::new(),
            task: Some(s.tasks[0].name.clone()),
            fraction: Some(0.5),
        });
    }
    s
}

fn round6(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}
