//! Key expressions, as functions of one place. Shape: `swarm/<mission>/<kind>/<agent>`,
//! mirroring the `<domain>/<ns>/<topic>` shape so that a later ROS 2 bridge stays cheap.

use crate::{AgentId, MissionId};

/// Root of every key of the project.
pub const ROOT: &str = "swarm";

/// Where agent `from` publishes its protocol frames (profiles, coalition states, nominal
/// trajectories).
pub fn agent_frames(mission: MissionId, from: AgentId) -> String {
    format!("{ROOT}/{mission:016x}/frames/{from}")
}

/// Subscription matching every agent's protocol frames of a mission.
pub fn all_agent_frames(mission: MissionId) -> String {
    format!("{ROOT}/{mission:016x}/frames/*")
}

/// The orchestrator's queryable that answers with the mission's scenario (TOML). One
/// mission per router: agents learn the mission id from the scenario itself.
pub fn scenario() -> String {
    format!("{ROOT}/mission/scenario")
}

/// The selector parameters by which agent `id` names itself in its query for the mission
/// (the orchestrator rate-limits queries per named agent, and the rest together).
pub fn scenario_asker(id: AgentId) -> String {
    format!("{SCENARIO_ASKER}={id}")
}

/// The parameter of [`scenario_asker`].
pub const SCENARIO_ASKER: &str = "agent";

/// Control messages from the orchestrator to every agent (JSON, [`crate::control::Control`]:
/// the lockstep clock's rounds, failures, stop).
pub fn control(mission: MissionId) -> String {
    format!("{ROOT}/{mission:016x}/control")
}

/// Liveliness token of agent `id`: its loss is that agent's failure.
pub fn alive(mission: MissionId, id: AgentId) -> String {
    format!("{ROOT}/{mission:016x}/alive/{id}")
}

/// Every agent's liveliness token of a mission.
pub fn all_alive(mission: MissionId) -> String {
    format!("{ROOT}/{mission:016x}/alive/*")
}

/// Every liveliness token of every mission (the orchestrators' and the agents').
pub fn every_token() -> String {
    format!("{ROOT}/**")
}

/// The orchestrator's liveliness token: agents exit when it is gone.
pub fn orchestrator_alive(mission: MissionId) -> String {
    format!("{ROOT}/{mission:016x}/orchestrator")
}

/// Telemetry of agent `id` (JSON, [`crate::control::Telemetry`]: its state, decision and
/// plan every round), for any Zenoh client.
pub fn telemetry(mission: MissionId, id: AgentId) -> String {
    format!("{ROOT}/{mission:016x}/telemetry/{id}")
}

/// Every agent's telemetry of a mission.
pub fn all_telemetry(mission: MissionId) -> String {
    format!("{ROOT}/{mission:016x}/telemetry/*")
}

/// The final results (JSON) the orchestrator publishes at the end.
pub fn results(mission: MissionId) -> String {
    format!("{ROOT}/{mission:016x}/results")
}

/// Parses the agent id out of a key produced by [`agent_frames`], [`alive`] or
/// [`telemetry`] (the last path segment).
pub fn agent_of_frames_key(key: &str) -> Option<AgentId> {
    key.rsplit('/').next()?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn keys_round_trip() {
        let k = agent_frames(0xabc, 17);
        assert_eq!(k, "swarm/0000000000000abc/frames/17");
        assert_eq!(agent_of_frames_key(&k), Some(17));
        assert!(all_agent_frames(0xabc).ends_with("/frames/*"));
        assert_eq!(agent_of_frames_key("swarm/x/frames/notanumber"), None);
        assert_eq!(agent_of_frames_key(&alive(0xabc, 4)), Some(4));
        assert_eq!(agent_of_frames_key(&telemetry(0xabc, 5)), Some(5));
        assert!(all_alive(0xabc).ends_with("/alive/*"));
    }
}
