//! The router's access control for a run: deny by default, and for each identity, allow what comes
//! *in* from it only where its role needs it. What goes *out* to an authenticated identity is allowed
//! on the run's keys: a receiver only gets what it subscribed to or asked for, and every sender was
//! checked on the way in.
//!
//! | identity | may publish | may serve (queryable, reply) | may ask | may subscribe |
//! |---|---|---|---|---|
//! | learner | weights, its stats | weights | sample | stats |
//! | replay | vae, its stats | sample, admit, vae | - | episodes, weights, actors' liveliness |
//! | actor X | episodes/X, stats/actor/X | - | admit, weights, vae | weights, vae |
//! | edge P | what its actors (`actor-P-*`) may | - | admit, weights, vae | weights, vae |
//! | monitor | - | - | liveliness | stats, liveliness |
//! | router | everything (on an edge router: the main router's traffic) | | | |
//!
//! Liveliness tokens follow the stats keys: each process only under its own role and id.

use serde_json::{json, Value};
use wsc_proto::topics::{Role, Topics};

use super::Identity;

/// One `allow` rule: these message kinds, on these keys, coming in.
struct Grant {
    messages: &'static [&'static str],
    keys: Vec<String>,
}

const PUT: &[&str] = &["put"];
const SERVE: &[&str] = &["declare_queryable", "reply"];
const ASK: &[&str] = &["query"];
const SUBSCRIBE: &[&str] = &["declare_subscriber"];
const TOKEN: &[&str] = &["liveliness_token"];
const WATCH_LIVELINESS: &[&str] = &["liveliness_query", "declare_liveliness_subscriber"];
const ALL: &[&str] = &[
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

fn grant(messages: &'static [&'static str], keys: Vec<String>) -> Grant {
    Grant { messages, keys }
}

fn grants(topics: &Topics, identity: &Identity) -> Vec<Grant> {
    match identity {
        Identity::Router => vec![grant(ALL, vec![topics.everything()])],
        Identity::Learner => vec![
            grant(PUT, vec![topics.weights(), topics.stats_of(Role::Learner)]),
            grant(SERVE, vec![topics.weights()]),
            grant(ASK, vec![topics.sample()]),
            grant(SUBSCRIBE, vec![topics.all_stats()]),
            grant(TOKEN, vec![topics.alive_of(Role::Learner)]),
        ],
        Identity::Replay => vec![
            // It trains the observation VAE online and is the only source of its versions.
            grant(PUT, vec![topics.vae(), topics.stats_of(Role::Replay)]),
            grant(SERVE, vec![topics.sample(), topics.admit(), topics.vae()]),
            // The learner's weights give it the stale window's reference version.
            grant(SUBSCRIBE, vec![topics.all_episodes(), topics.weights()]),
            grant(TOKEN, vec![topics.alive_of(Role::Replay)]),
            // It forgets an actor whose liveliness token goes.
            grant(WATCH_LIVELINESS, vec![topics.alive_of(Role::Actor)]),
        ],
        Identity::Actor(_) | Identity::Edge(_) => {
            let actors = identity
                .actors()
                .expect("actor and edge identities speak for actors");
            let [episodes, stats, alive] = topics.actor_keys(&actors);
            vec![
                grant(PUT, vec![episodes, stats]),
                grant(ASK, vec![topics.admit(), topics.weights(), topics.vae()]),
                grant(SUBSCRIBE, vec![topics.weights(), topics.vae()]),
                grant(TOKEN, vec![alive]),
            ]
        }
        Identity::Monitor => vec![
            grant(SUBSCRIBE, vec![topics.all_stats()]),
            grant(WATCH_LIVELINESS, vec![topics.all_alive()]),
        ],
    }
}

/// The `access_control` section of the router's zenoh configuration for run `topics` and the
/// run's issued `identities`.
pub fn access_control(topics: &Topics, identities: &[Identity]) -> Value {
    let mut rules = vec![json!({
        "id": "deliver",
        "permission": "allow",
        "flows": ["egress"],
        "messages": ALL,
        "key_exprs": [topics.everything()],
    })];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    for identity in identities {
        let name = identity.name();
        subjects.push(json!({
            "id": name,
            "cert_common_names": [name],
            "link_protocols": ["tls"],
        }));
        let mut rule_ids = vec!["deliver".to_string()];
        for (i, g) in grants(topics, identity).into_iter().enumerate() {
            let id = format!("{name}-{i}");
            rules.push(json!({
                "id": id,
                "permission": "allow",
                "flows": ["ingress"],
                "messages": g.messages,
                "key_exprs": g.keys,
            }));
            rule_ids.push(id);
        }
        policies.push(json!({ "rules": rule_ids, "subjects": [name] }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_identity_gets_a_subject_and_a_policy_and_zenoh_accepts_the_section() {
        let topics = Topics::new("r").unwrap();
        let identities = [
            Identity::Router,
            Identity::Learner,
            Identity::Replay,
            Identity::Monitor,
            Identity::Actor("actor-0".into()),
            Identity::Edge("gpu1".into()),
        ];
        let acl = access_control(&topics, &identities);
        assert_eq!(acl["subjects"].as_array().unwrap().len(), identities.len());
        assert_eq!(acl["policies"].as_array().unwrap().len(), identities.len());
        let mut config = zenoh::Config::default();
        config
            .insert_json5("access_control", &acl.to_string())
            .expect("zenoh reads the access control section");
        let actor_rules: Vec<&Value> = acl["rules"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["id"].as_str().unwrap().starts_with("actor.actor-0-"))
            .collect();
        let keys: Vec<&str> = actor_rules
            .iter()
            .flat_map(|r| r["key_exprs"].as_array().unwrap())
            .map(|k| k.as_str().unwrap())
            .collect();
        assert!(keys.contains(&"wsc/r/episodes/actor-0"));
        assert!(!keys
            .iter()
            .any(|k| k.ends_with("/sample") || *k == "wsc/r/**"));
    }
}
