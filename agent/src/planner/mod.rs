//! Path planning (Sec. 6): the building blocks of MPC-SCP.
//!
//! - [`grid`]: the time grid of a plan — Δt inside the horizon T_H, a coarser Δt beyond it
//!   up to t_f (Sec. 8.2) — and the exact discretisation of the double integrator (Eq. 46,
//!   51) on it.
//! - [`convex`]: one convexified Problem 6 for one agent as an SOCP solved with Clarabel:
//!   path length (Eq. 39) through second-order cones, ‖u‖ ≤ U_max (56), ‖v‖ ≤ V_max (57),
//!   the terminal state (53), and linearised avoidance half-planes (Eq. 37, 38) given by the
//!   caller.
//!
//! - [`check`]: the hard check of trajectories against Eq. 54–57, between samples too.
//! - [`swarm`]: Algorithm 3's per-agent iteration (importance-ordered linearised avoidance
//!   with held passing sides, penalised slacks and a proximal term; its stopping test) and a
//!   sequential reference for a whole swarm.
//! - [`agent`]: Algorithm 3 for one agent as a sans-IO state machine exchanging
//!   [`protocol::Nominal`] messages.
//! - [`scp`]: sequential convex programming for one agent among obstacles (Algorithm 3,
//!   line 1), from the shortest tangent-and-arc path, with margins that keep the straight
//!   steps between samples clear.
//!
//! The moving horizon (Algorithm 4) that runs these every round is `crate::mission_loop`.

pub mod agent;
pub mod check;
pub mod convex;
pub mod grid;
pub mod scp;
pub mod swarm;
