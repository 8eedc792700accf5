//! Key expressions, as functions of one place. Shape: `swarm/<mission>/<kind>/<agent>`,
//! mirroring the `<domain>/<ns>/<topic>` shape so that a later ROS 2 bridge stays cheap.

use crate::{AgentId, MissionId};

/// Root of every key of the project.
pub const ROOT: &str = "swarm";

/// Where agent `from` publishes its protocol frames (profiles, coalition messages).
pub fn agent_frames(mission: MissionId, from: AgentId) -> String {
    format!("{ROOT}/{mission:016x}/frames/{from}")
}

/// Subscription matching every agent's protocol frames of a mission.
pub fn all_agent_frames(mission: MissionId) -> String {
    format!("{ROOT}/{mission:016x}/frames/*")
}

/// Parses the agent id out of a key produced by [`agent_frames`].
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
    }
}
