//! The router's access-control policy of a secure deployment (default deny), in Zenoh's
//! `access_control` form: subjects are matched by their certificates' common names.
//!
//! - agent i may publish only on its own frames and telemetry keys, declare only its own
//!   liveliness token, subscribe to every agent's frames, the control key and the
//!   liveliness tokens, and ask for the mission;
//! - the observer may only subscribe (and ask for the mission);
//! - the orchestrator, when it is a client of a standalone router, may publish on the
//!   control and results keys, serve the mission, declare its own token and watch
//!   everything of the mission (inside its embedded router its own session is not
//!   filtered);
//! - standalone routers of the mission (`router`) may exchange everything of the mission
//!   with each other;
//! - all of them may receive what the mission publishes. Nobody else gets anything: a
//!   link without a certificate of the mission's authority is not even accepted.

use agent_net::{cert_name, OBSERVER_CERT, ORCHESTRATOR_CERT, ROUTER_CERT};
use protocol::{keys, AgentId, MissionId};
use serde_json::{json, Value};

/// Every message kind of Zenoh's access control.
const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "query",
    "reply",
    "declare_subscriber",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

fn rule(id: &str, flow: &str, messages: &[&str], keys: Vec<String>) -> Value {
    json!({
        "id": id,
        "flows": [flow],
        "messages": messages,
        "key_exprs": keys,
        "permission": "allow",
    })
}

/// The policy of mission `mission` with these agents.
pub fn policy(mission: MissionId, agents: &[AgentId]) -> Value {
    let all = format!("swarm/{mission:016x}/**");
    let mut rules = vec![
        rule(
            "receive",
            "egress",
            &[
                "put",
                "delete",
                "liveliness_token",
                "reply",
                "declare_subscriber",
                "declare_queryable",
                "declare_liveliness_subscriber",
            ],
            vec![all.clone(), keys::scenario()],
        ),
        rule("ask-mission", "ingress", &["query"], vec![keys::scenario()]),
        rule(
            "watch-agents",
            "ingress",
            &["declare_subscriber"],
            vec![keys::all_agent_frames(mission), keys::control(mission)],
        ),
        rule(
            "watch-tokens",
            "ingress",
            &["declare_liveliness_subscriber", "liveliness_query"],
            vec![keys::all_alive(mission), keys::orchestrator_alive(mission)],
        ),
        rule(
            "observe",
            "ingress",
            &[
                "declare_subscriber",
                "declare_liveliness_subscriber",
                "liveliness_query",
            ],
            vec![all.clone()],
        ),
        rule(
            "clock",
            "ingress",
            &["put"],
            vec![keys::control(mission), keys::results(mission)],
        ),
        rule(
            "serve-mission",
            "ingress",
            &["declare_queryable", "reply"],
            vec![keys::scenario()],
        ),
        rule(
            "asked-mission",
            "egress",
            &["query"],
            vec![keys::scenario()],
        ),
        rule(
            "clock-token",
            "ingress",
            &["liveliness_token"],
            vec![keys::orchestrator_alive(mission)],
        ),
        rule(
            "route",
            "ingress",
            &ALL_MESSAGES,
            vec![all.clone(), keys::scenario()],
        ),
        rule(
            "route-out",
            "egress",
            &ALL_MESSAGES,
            vec![all, keys::scenario()],
        ),
    ];
    let names: Vec<String> = agents.iter().map(|&i| cert_name(i)).collect();
    let mut subjects = vec![
        json!({"id": "agents", "cert_common_names": names}),
        json!({"id": "observer", "cert_common_names": [OBSERVER_CERT]}),
        json!({"id": "orchestrator", "cert_common_names": [ORCHESTRATOR_CERT]}),
        json!({"id": "routers", "cert_common_names": [ROUTER_CERT]}),
    ];
    let mut policies = vec![
        json!({"rules": ["receive", "ask-mission", "watch-agents", "watch-tokens"], "subjects": ["agents"]}),
        json!({"rules": ["receive", "ask-mission", "observe"], "subjects": ["observer"]}),
        json!({"rules": ["receive", "observe", "clock", "serve-mission", "asked-mission", "clock-token"], "subjects": ["orchestrator"]}),
        json!({"rules": ["route", "route-out"], "subjects": ["routers"]}),
    ];
    for &i in agents {
        let (speak, token, me) = (format!("speak-{i}"), format!("token-{i}"), cert_name(i));
        rules.push(rule(
            &speak,
            "ingress",
            &["put"],
            vec![keys::agent_frames(mission, i), keys::telemetry(mission, i)],
        ));
        rules.push(rule(
            &token,
            "ingress",
            &["liveliness_token"],
            vec![keys::alive(mission, i)],
        ));
        subjects.push(json!({"id": me, "cert_common_names": [me]}));
        policies.push(json!({"rules": [speak, token], "subjects": [me]}));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}
