//! JSON messages between the orchestrator and the agents, and the agents' telemetry: the
//! documented, human-readable side of the wire (any Zenoh client can read them; the
//! protocol frames between agents are postcard, see the crate root).

use serde::{Deserialize, Serialize};

use crate::{AgentId, MissionId};

/// What the orchestrator tells every agent on [`crate::keys::control`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case")]
pub enum Control {
    /// Every expected agent is live: start the decision round.
    Start { mission: MissionId },
    /// The listed agents must exit at once (a failure injected without `--spawn`).
    Fail {
        mission: MissionId,
        agents: Vec<AgentId>,
    },
    /// The mission is over: exit.
    Stop { mission: MissionId },
}

impl Control {
    pub fn mission(&self) -> MissionId {
        match self {
            Control::Start { mission }
            | Control::Fail { mission, .. }
            | Control::Stop { mission } => *mission,
        }
    }

    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// Decodes a control message; anything else is an error value.
    pub fn from_json(bytes: &[u8]) -> Result<Control, String> {
        serde_json::from_slice(bytes).map_err(|e| e.to_string())
    }
}

/// An agent's decision of one round, published on [`crate::keys::telemetry`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Decided {
    pub agent: AgentId,
    pub mission: MissionId,
    pub round: u32,
    /// Restarts of the round after failures (the members are the survivors).
    pub epoch: u32,
    /// Task of every member (ids sorted), `None`: void.
    pub partition: Vec<Option<usize>>,
    pub members: Vec<AgentId>,
    /// Iterations of Algorithm 1 and whether its guard fired.
    pub iterations: u32,
    pub guard: bool,
    /// This agent's work position (task, index) when it has a task.
    pub position: Option<(usize, usize)>,
    /// Frames sent and dropped (undecodable, foreign, stale) by this agent, and the encoded
    /// bytes it published until it decided.
    pub sent: u64,
    pub bytes: u64,
    pub dropped: u64,
    /// CPU time of this agent in the round, ms.
    pub compute_ms: f64,
}

/// Telemetry of one agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Telemetry {
    Decided(Decided),
}

impl Telemetry {
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    pub fn from_json(bytes: &[u8]) -> Result<Telemetry, String> {
        serde_json::from_slice(bytes).map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_round_trips_and_rejects_garbage() {
        let c = Control::Fail {
            mission: 7,
            agents: vec![1, 2],
        };
        assert_eq!(Control::from_json(&c.to_json()).unwrap(), c);
        assert!(std::str::from_utf8(&c.to_json())
            .unwrap()
            .contains("\"cmd\":\"fail\""));
        assert!(Control::from_json(b"\xff\x00garbage").is_err());
        assert!(Control::from_json(br#"{"cmd":"launch"}"#).is_err());
    }
}
