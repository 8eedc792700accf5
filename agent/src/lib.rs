//! swarm-decide's agent cores: deterministic, sans-IO implementations of the paper's
//! algorithms, plus the in-process drivers that run them as one distributed system. No
//! socket, clock or global randomness inside; the Zenoh process driver is the separate
//! crate `swarm-agent-net` (`agent/net/`).
//!
//! | module | what it implements |
//! |---|---|
//! | [`mission`] | scenario schema and validation, the jamming model (Eq. 40–45), abstracted costs (Eq. 17), LHR (Eq. 32), Proposition 6 |
//! | [`geometry`] | exact shortest paths around circular obstacles (Assumption 2) |
//! | [`minkp`] | MinKP and MinGreedy (Appendix 10.2) |
//! | [`coalition`] | Algorithms 1, 2 and 5 and the max-min improvement phase, as one state machine |
//! | [`position`] | position allocation (Sec. 5, Proposition 4, and the exact assignment) |
//! | [`planner`] | path planning: the time grid (Eq. 46, 51), one convexified Problem 6 as an SOCP (Clarabel), Algorithm 3 per agent as a state machine, the hard check (Eq. 54–57) |
//! | [`round`] | one agent's whole round (Alg. 4, lines 3–12) as one state machine (coalition formation, keep-or-adopt, position allocation, Algorithm 3), its pure rules, and the agent's life from round to round |
//! | [`node`] | the sans-IO interface every core implements, with its call order |
//! | [`sim`] | driver: in process, with seeded message delivery (delay, order, loss, garbage) |
//! | [`allocate`] | driver: one round of coalition formation and position allocation over the whole swarm (the `allocate` command, benchmarks) |
//! | [`mission_loop`] | driver: Algorithm 4 over the moving horizon (rounds, pipelining, failures, flight, results and their assessment), its rounds decided in process or by agent processes |
//! | `exact`, `milp` (features) | exact reference solvers for tests and benchmarks |

pub mod allocate;
pub mod coalition;
#[cfg(feature = "exact")]
pub mod exact;
pub mod geometry;
#[cfg(feature = "milp")]
pub mod milp;
pub mod minkp;
pub mod mission;
pub mod mission_loop;
pub mod node;
pub mod partition;
pub mod planner;
pub mod position;
pub mod round;
pub mod sim;
