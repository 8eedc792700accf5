//! Shared helpers of the integration tests: random instances of Problem 2, random
//! strongly connected graphs, and a driver that runs one coalition-formation round of every
//! agent's state machine over an instance.

use agent::coalition::{CoalitionAgent, Config, Decision, Stats};
use agent::mission::Instance;
use agent::sim::{self, Network, Report, Topology};
use protocol::RoundTag;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub const MISSION: u64 = 0x5eed;

/// A random instance in the jamming model's shape: w̄_ij = w_i0 − c̄_ij with heterogeneous
/// w_i0 and task-dependent costs; requirements chosen so that J_LHR lies in [1.3, 3.5].
pub fn random_instance(rng: &mut ChaCha8Rng, n: usize, t: usize) -> Instance {
    let mut w = Vec::with_capacity(n * t);
    let mut c = Vec::with_capacity(n * t);
    for _ in 0..n {
        let w0: f64 = rng.random_range(1.0..2.0);
        for _ in 0..t {
            let cost = w0 * rng.random_range(0.05..0.35);
            c.push(cost);
            w.push(w0 - cost);
        }
    }
    let shares: Vec<f64> = (0..t).map(|_| rng.random_range(0.5..1.5)).collect();
    let total_best: f64 = (0..n)
        .map(|i| (0..t).map(|j| w[i * t + j]).fold(0.0, f64::max))
        .sum();
    let target = rng.random_range(1.3..3.5);
    let sum_shares: f64 = shares.iter().sum();
    let r = shares
        .iter()
        .map(|s| total_best / target * s / sum_shares)
        .collect();
    Instance {
        n_agents: n,
        n_tasks: t,
        w,
        c,
        r,
    }
}

/// A random strongly connected directed graph: a random Hamiltonian cycle plus each other
/// arc with probability `p`.
pub fn random_strongly_connected(rng: &mut ChaCha8Rng, n: usize, p: f64) -> Topology {
    let mut perm: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i);
        perm.swap(i, j);
    }
    let mut out = vec![Vec::new(); n];
    for k in 0..n {
        let (a, b) = (perm[k], perm[(k + 1) % n]);
        if a != b {
            out[a].push(b);
        }
    }
    for (a, row) in out.iter_mut().enumerate() {
        for b in 0..n {
            if a != b && !row.contains(&b) && rng.random::<f64>() < p {
                row.push(b);
            }
        }
        row.sort_unstable();
    }
    Topology::Directed(out)
}

/// Outcome of one round over an instance.
pub struct RunOutcome {
    pub decisions: Vec<Option<Decision>>,
    pub stats: Vec<Stats>,
    pub report: Report,
    /// Per agent: (r, stage, satisfied bits, profiles known) of its final state.
    pub states: Vec<String>,
}

impl RunOutcome {
    /// The common decision, when every agent decided the same partition.
    pub fn agreed(&self) -> Option<&Decision> {
        let first = self.decisions.first()?.as_ref()?;
        self.decisions
            .iter()
            .all(|d| d.as_ref().map(|d| &d.partition) == Some(&first.partition))
            .then_some(first)
    }
}

/// Runs one round of every agent's state machine over `inst` (agent ids 0..n).
pub fn run_instance(
    inst: &Instance,
    cfg: Config,
    topo: &Topology,
    net: &Network,
    seed: u64,
) -> RunOutcome {
    let n = inst.n_agents;
    let ids: Vec<u32> = (0..n as u32).collect();
    let mut nodes: Vec<CoalitionAgent> = (0..n)
        .map(|i| {
            let w = (0..inst.n_tasks).map(|j| inst.w(i, j)).collect();
            let c = (0..inst.n_tasks).map(|j| inst.c(i, j)).collect();
            CoalitionAgent::new(
                agent::coalition::RoundSetup {
                    cfg,
                    mission: net.mission,
                    tag: RoundTag { round: 0, epoch: 0 },
                    members: &ids,
                    requirements: inst.r.clone(),
                    initial: None,
                },
                agent::coalition::Joining {
                    me: i as u32,
                    reaches_all: topo.out_degree(n, i) + 1 == n,
                    w,
                    c,
                    state: agent::mission::costs::AgentState {
                        position: [i as f64, 0.0],
                        k_a: 0.0,
                    },
                    seed: seed ^ (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15),
                },
            )
            .expect("valid agent")
        })
        .collect();
    let report = sim::run(&mut nodes, topo, net, 600_000_000, 50_000_000);
    RunOutcome {
        decisions: nodes.iter().map(|x| x.decision().cloned()).collect(),
        stats: nodes.iter().map(|x| x.stats()).collect(),
        states: nodes
            .iter()
            .map(|x| match x.state() {
                Some(s) => format!(
                    "r={} stage={:?} bits={} part={:?}",
                    s.r,
                    s.stage,
                    protocol::bits::count(&s.satisfied),
                    s.partition
                ),
                None => "no state".into(),
            })
            .collect(),
        report,
    }
}

pub fn config(improve: bool) -> Config {
    Config {
        improve,
        ..Config::paper(0.05, 0.5)
    }
}

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}
