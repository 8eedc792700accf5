//! One decision round of coalition formation and position allocation (Algorithm 4, lines
//! 3–11) for a whole swarm in the in-process driver.

use std::time::Instant;

use protocol::{AgentId, RoundTag};
use serde::Serialize;

use crate::coalition::{self, CoalitionAgent, Decision};
use crate::geometry::ObstacleMap;
use crate::mission::costs::{round_row, AgentState};
use crate::mission::{Instance, Scenario};
use crate::partition::{slot_task, Partition};
use crate::position::TaskAllocation;
use crate::round::{self, rules};
pub use crate::round::{agent_seed, AllocError};
use crate::sim::{self, Network, Topology};

/// How the in-process drivers ([`run_round`], [`crate::mission_loop`]) run a round.
#[derive(Debug, Clone)]
pub struct Options {
    /// What every agent runs with.
    pub round: round::Settings,
    /// Message delivery (the mission loop mixes its seed with each round's tag).
    pub net: Network,
    /// Complete graph, or by the scenario's R_comm when it has one.
    pub use_r_comm: bool,
    /// Simulated-time (µs) and event limits of one round.
    pub limit_us: u64,
    pub max_events: u64,
}

impl Options {
    /// The paper's settings for a scenario (those every agent uses,
    /// [`round::Settings::for_scenario`]), synchronous ideal delivery.
    pub fn for_scenario(s: &Scenario) -> Options {
        Options {
            round: round::Settings::for_scenario(s),
            net: Network::ideal(s.mission_id(), s.seed),
            use_r_comm: true,
            limit_us: 3_600_000_000,
            max_events: 2_000_000_000,
        }
    }

    /// A mission round's communication graph among agents at `points`:
    /// [`Options::topology`], or, where the agents' own flight has split the R_comm graph
    /// (Assumption 4 no longer holds), the complete graph that the deployment's router
    /// gives every round. The paper's consensus needs a connected graph; the mission loop
    /// records such a round (event `disconnected`).
    pub fn mission_topology(&self, s: &Scenario, points: &[crate::geometry::Vec2]) -> Topology {
        match self.topology(s, points) {
            Ok(t) => t,
            Err(_) => Topology::Complete,
        }
    }

    /// The round's communication graph among agents at `points`: complete, or by the
    /// scenario's R_comm, which must connect them (Assumption 4).
    pub fn topology(
        &self,
        s: &Scenario,
        points: &[crate::geometry::Vec2],
    ) -> Result<Topology, AllocError> {
        if !self.use_r_comm {
            return Ok(Topology::Complete);
        }
        Ok(r_comm_graph(s, points)?.unwrap_or(Topology::Complete))
    }
}

/// The scenario's R_comm graph among agents at `points` (`None` without an R_comm), or
/// why not: it does not connect them (Assumption 4).
pub fn r_comm_graph(
    s: &Scenario,
    points: &[crate::geometry::Vec2],
) -> Result<Option<Topology>, AllocError> {
    let Some(r) = s.algorithm.r_comm else {
        return Ok(None);
    };
    let t = Topology::by_radius(points, r);
    if !t.strongly_connected(points.len()) {
        return Err(AllocError::Disconnected { r_comm: r });
    }
    Ok(Some(t))
}

/// Position of one member.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Placement {
    pub task: usize,
    /// Index into the task's work positions.
    pub index: usize,
    pub position: [f64; 2],
    pub eta: f64,
    /// The weight position allocation maximised for this member (see [`TaskAllocation`]).
    pub weight: f64,
}

/// Result of one round.
#[derive(Debug, Clone)]
pub struct Round {
    /// Member ids, sorted (the order of every vector below).
    pub members: Vec<AgentId>,
    /// Shortest-path distances d̄_ij.
    pub d: Vec<Vec<f64>>,
    pub instance: Instance,
    pub decision: Decision,
    pub rsi: Vec<f64>,
    pub min_rsi: f64,
    pub lhr: f64,
    /// J*_LHR of Proposition 6 (the dummy problem's LHR value) for the round's states.
    pub dummy_lhr: f64,
    pub placements: Vec<Option<Placement>>,
    pub allocations: Vec<Option<TaskAllocation>>,
    pub sim: sim::Report,
    pub stats: Vec<coalition::Stats>,
    /// CPU time per agent for its own row of abstracted costs (Alg. 4, line 4), ns.
    pub costs_ns: Vec<u64>,
    /// CPU time per agent of position allocation for its coalition, ns.
    pub position_ns: Vec<u64>,
}

/// Runs coalition formation and position allocation for `members` (scenario agent indices)
/// in states `states` (aligned with `members`), with all of t_f ahead (the rows of
/// [`round_row`] at t = 0).
pub fn run_round(
    s: &Scenario,
    members: &[usize],
    states: &[AgentState],
    tag: RoundTag,
    initial: Option<Partition>,
    opts: &Options,
) -> Result<Round, AllocError> {
    let map = ObstacleMap::new(&s.circles());
    // Sorted by id, as the state machines order members.
    let mut order: Vec<usize> = (0..members.len()).collect();
    order.sort_by_key(|&k| s.agents[members[k]].id);
    let ids: Vec<AgentId> = order.iter().map(|&k| s.agents[members[k]].id).collect();
    let st: Vec<AgentState> = order.iter().map(|&k| states[k]).collect();
    let n = ids.len();

    let pts: Vec<[f64; 2]> = st.iter().map(|x| x.position).collect();
    let topo = opts.topology(s, &pts)?;

    let req = s.requirements();
    // All agents of this process derive equal tables: share them (memory only).
    let cache = coalition::TableCache::default();
    let mut nodes = Vec::with_capacity(n);
    let mut rows = Vec::with_capacity(n);
    let mut costs_ns = Vec::with_capacity(n);
    for (k, &id) in ids.iter().enumerate() {
        let t0 = Instant::now();
        let row = round_row(s, &map, &st[k], 0.0).map_err(|e| AllocError::Path {
            agent: id,
            source: e,
        })?;
        costs_ns.push(t0.elapsed().as_nanos() as u64);
        let seed = agent_seed(s, id, tag);
        let round = coalition::RoundSetup {
            cfg: opts.round.coalition,
            mission: opts.net.mission,
            tag,
            members: &ids,
            requirements: req.clone(),
            initial: initial.clone(),
        };
        let own = coalition::Joining {
            me: id,
            reaches_all: topo.out_degree(n, k) + 1 == n,
            w: row.w.clone(),
            c: row.c.clone(),
            state: st[k],
            seed,
        };
        let node = CoalitionAgent::new(round, own)
            .map_err(AllocError::Setup)?
            .with_table_cache(cache.clone());
        nodes.push(node);
        rows.push(row);
    }
    let report = sim::run(&mut nodes, &topo, &opts.net, opts.limit_us, opts.max_events);
    let done = nodes.iter().filter(|x| x.decision().is_some()).count();
    if done < n {
        return Err(AllocError::Unfinished { done, n });
    }
    let decision = nodes[0]
        .decision()
        .cloned()
        .ok_or(AllocError::Unfinished { done, n })?;
    for x in &nodes[1..] {
        if x.decision().map(|d| &d.partition) != Some(&decision.partition) {
            return Err(AllocError::Disagreement {
                a: ids[0],
                b: x.id(),
            });
        }
    }
    let instance = nodes[0]
        .instance()
        .cloned()
        .ok_or_else(|| AllocError::Setup("no instance".into()))?;
    let stats = nodes.iter().map(|x| x.stats()).collect();
    let rsi = instance.rsi(&decision.partition);
    let min_rsi = rsi.iter().copied().fold(f64::INFINITY, f64::min);
    let lhr = instance.lhr();
    let dummy_lhr =
        crate::mission::costs::dummy_lhr(s, &map, &st).map_err(|e| AllocError::Path {
            agent: ids[0],
            source: e,
        })?;

    // Position allocation: every member of a coalition computes the same pure function; we
    // compute it once per task and charge its time to each member.
    let mut placements = vec![None; n];
    let mut allocations = vec![None; s.tasks.len()];
    let mut position_ns = vec![0u64; n];
    for (j, slot) in allocations.iter_mut().enumerate() {
        let ks: Vec<usize> = (0..n)
            .filter(|&k| slot_task(decision.partition[k]) == Some(j))
            .collect();
        if ks.is_empty() {
            continue;
        }
        let t0 = Instant::now();
        let facts = rules::Facts {
            scenario: s,
            map: &map,
            method: opts.round.method,
            instance: &instance,
            ids: &ids,
            states: &st,
            t: 0.0,
        };
        let (positions, alloc) = rules::place_task(&facts, &ks, j, f64::INFINITY)?;
        let ns = t0.elapsed().as_nanos() as u64;
        for (q, &k) in ks.iter().enumerate() {
            position_ns[k] = ns;
            let m = alloc.positions[q];
            let p = positions[m];
            placements[k] = Some(Placement {
                task: j,
                index: m,
                position: p,
                eta: s
                    .model
                    .efficiency(crate::geometry::dist(p, s.tasks[j].center)),
                weight: alloc.weights[q],
            });
        }
        *slot = Some(alloc);
    }
    Ok(Round {
        members: ids,
        d: rows.iter().map(|r| r.d.clone()).collect(),
        instance,
        decision,
        rsi,
        min_rsi,
        lhr,
        dummy_lhr,
        placements,
        allocations,
        sim: report,
        stats,
        costs_ns,
        position_ns,
    })
}

/// The round at t = 0 for every agent of the scenario.
pub fn run_start(s: &Scenario, opts: &Options) -> Result<Round, AllocError> {
    let members: Vec<usize> = (0..s.agents.len()).collect();
    let states = crate::mission::costs::start_states(s);
    run_round(
        s,
        &members,
        &states,
        RoundTag { round: 0, epoch: 0 },
        None,
        opts,
    )
}
