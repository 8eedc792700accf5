//! The sans-IO interface every core implements and both drivers run: the in-process
//! simulator ([`crate::sim`]) and the Zenoh process driver (crate `swarm-agent-net`).
//!
//! A node never touches a socket or reads a clock; time is the driver's `now` ([`Micros`]:
//! microseconds of the driver's clock), never decreasing from call to call. The contract
//! (quinn-proto's `handle_*` / `poll_*` split):
//! 1. feed every input as it arrives: [`Node::handle_message`] for a decoded message (in
//!    process), [`Node::handle_bytes`] for a frame as it came off the wire (the node decodes
//!    it and drops what does not decode or is not for it);
//! 2. when `now` reaches [`Node::poll_timeout`], call [`Node::handle_timeout`];
//! 3. after any `handle_*` call, drain [`Node::poll_transmit`] until it returns `None` and
//!    broadcast each message to the node's out-neighbours;
//! 4. then ask [`Node::poll_timeout`] again for the next wake-up;
//! 5. [`Node::is_done`] tells that the node has its decision; a driver may keep feeding it
//!    (it keeps answering its neighbours) or stop.
//!
//! The driver charges the CPU time of each call to [`Node::stage`] as it was when called.

use protocol::{AgentId, Body};

/// A moment of the driver's clock: microseconds since the driver started. The cores only
/// compare moments and add delays to them (`now + delay_us`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Micros(pub u64);

impl Micros {
    pub const ZERO: Micros = Micros(0);

    /// Microseconds since the driver started.
    pub fn as_us(self) -> u64 {
        self.0
    }
}

/// `s` seconds in µs (negative or non-finite: none; at most 10⁹ s).
pub fn secs_us(s: f64) -> u64 {
    if s.is_finite() && s > 0.0 {
        (s.min(1e9) * 1e6) as u64
    } else {
        0
    }
}

/// `delay` microseconds later (saturating).
impl std::ops::Add<u64> for Micros {
    type Output = Micros;
    fn add(self, delay: u64) -> Micros {
        Micros(self.0.saturating_add(delay))
    }
}

/// What a driver needs of a sans-IO node.
pub trait Node {
    fn id(&self) -> AgentId;
    fn handle_message(&mut self, now: Micros, from: AgentId, msg: &Body);
    fn handle_bytes(&mut self, now: Micros, bytes: &[u8]);
    fn handle_timeout(&mut self, now: Micros);
    /// Next message to broadcast to the node's out-neighbours.
    fn poll_transmit(&mut self, now: Micros) -> Option<Body>;
    fn poll_timeout(&self) -> Option<Micros>;
    fn is_done(&self) -> bool;
    /// The stage of its work the node is in (index below [`STAGES`]): the driver charges
    /// the CPU time of each call to the stage the node was in when called.
    fn stage(&self) -> usize {
        0
    }
}

/// Number of stages a node reports through [`Node::stage`].
pub const STAGES: usize = 3;

impl Node for crate::coalition::CoalitionAgent {
    fn id(&self) -> AgentId {
        crate::coalition::CoalitionAgent::id(self)
    }
    fn handle_message(&mut self, now: Micros, from: AgentId, msg: &Body) {
        crate::coalition::CoalitionAgent::handle_message(self, now, from, msg)
    }
    fn handle_bytes(&mut self, now: Micros, bytes: &[u8]) {
        crate::coalition::CoalitionAgent::handle_bytes(self, now, bytes)
    }
    fn handle_timeout(&mut self, now: Micros) {
        crate::coalition::CoalitionAgent::handle_timeout(self, now)
    }
    fn poll_transmit(&mut self, now: Micros) -> Option<Body> {
        crate::coalition::CoalitionAgent::poll_transmit(self, now)
    }
    fn poll_timeout(&self) -> Option<Micros> {
        crate::coalition::CoalitionAgent::poll_timeout(self)
    }
    fn is_done(&self) -> bool {
        self.decision().is_some()
    }
}
