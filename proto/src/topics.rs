//! Zenoh key builders. Every key lives under `wsc/<run>/`, so two runs on one network never see each
//! other's traffic, and the run name is checked once here instead of at every call site.

use std::fmt;

/// Why a run name or process id cannot be part of a key.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum KeyError {
    #[error("{what} is empty")]
    Empty { what: &'static str },
    #[error("{what} {value:?} contains {ch:?}; use letters, digits, '-', '_' and '.'")]
    BadChar {
        what: &'static str,
        value: String,
        ch: char,
    },
    #[error("unknown process role {value:?}; roles are actor, replay, learner and monitor")]
    UnknownRole { value: String },
}

/// Process roles, as they appear in stats and liveliness keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Role {
    Actor,
    Replay,
    Learner,
    Monitor,
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Role::Actor => "actor",
            Role::Replay => "replay",
            Role::Learner => "learner",
            Role::Monitor => "monitor",
        })
    }
}

impl std::str::FromStr for Role {
    type Err = KeyError;

    fn from_str(s: &str) -> Result<Self, KeyError> {
        Ok(match s {
            "actor" => Role::Actor,
            "replay" => Role::Replay,
            "learner" => Role::Learner,
            "monitor" => Role::Monitor,
            other => {
                return Err(KeyError::UnknownRole {
                    value: other.to_string(),
                })
            }
        })
    }
}

/// Who a stats or liveliness key belongs to: `wsc/<run>/<kind>/<role>/<id>`.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ProcessKey {
    pub run: String,
    pub role: Role,
    pub id: String,
}

impl ProcessKey {
    /// Reads `wsc/<run>/<kind>/<role>/<id>`; `None` for any other key.
    pub fn parse(key: &str, kind: &str) -> Option<Self> {
        let mut parts = key.split('/');
        let (Some("wsc"), Some(run), Some(k), Some(role), Some(id), None) = (
            parts.next(),
            parts.next(),
            parts.next(),
            parts.next(),
            parts.next(),
            parts.next(),
        ) else {
            return None;
        };
        (k == kind).then_some(())?;
        Some(Self {
            run: run.to_string(),
            role: role.parse().ok()?,
            id: id.to_string(),
        })
    }
}

/// The keys of one training run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topics {
    prefix: String,
}

impl Topics {
    pub fn new(run: &str) -> Result<Self, KeyError> {
        check_segment("run name", run)?;
        Ok(Self {
            prefix: format!("wsc/{run}"),
        })
    }

    /// `wsc/<run>/episodes/<actor>`.
    pub fn episodes(&self, actor: &str) -> Result<String, KeyError> {
        check_segment("actor id", actor)?;
        Ok(format!("{}/episodes/{actor}", self.prefix))
    }

    /// `wsc/<run>/episodes/*`: what the replay server subscribes to.
    pub fn all_episodes(&self) -> String {
        format!("{}/episodes/*", self.prefix)
    }

    /// `wsc/<run>/sample`: the replay server's queryable.
    pub fn sample(&self) -> String {
        format!("{}/sample", self.prefix)
    }

    /// `wsc/<run>/admit`: the replay server's queryable that tells an actor whether the rate limiter
    /// admits its next episode.
    pub fn admit(&self) -> String {
        format!("{}/admit", self.prefix)
    }

    /// `wsc/<run>/weights`.
    pub fn weights(&self) -> String {
        format!("{}/weights", self.prefix)
    }

    /// `wsc/<run>/vae`: the observation VAE's weights as the replay server trains them online
    /// (published on each new version, and answered to actors that ask).
    pub fn vae(&self) -> String {
        format!("{}/vae", self.prefix)
    }

    /// `wsc/<run>/stats/<role>/<id>`.
    pub fn stats(&self, role: Role, id: &str) -> Result<String, KeyError> {
        check_segment("process id", id)?;
        Ok(format!("{}/stats/{role}/{id}", self.prefix))
    }

    /// `wsc/<run>/stats/**`: what `wsc monitor` subscribes to.
    pub fn all_stats(&self) -> String {
        format!("{}/stats/**", self.prefix)
    }

    /// `wsc/<run>/alive/<role>/<id>`: liveliness token key.
    pub fn alive(&self, role: Role, id: &str) -> Result<String, KeyError> {
        check_segment("process id", id)?;
        Ok(format!("{}/alive/{role}/{id}", self.prefix))
    }

    /// `wsc/<run>/alive/**`: every liveliness token of the run.
    pub fn all_alive(&self) -> String {
        format!("{}/alive/**", self.prefix)
    }

    /// `wsc/<run>/**`: every key of the run.
    pub fn everything(&self) -> String {
        format!("{}/**", self.prefix)
    }

    /// `wsc/<run>/stats/<role>/*`: the stats of every process of one role.
    pub fn stats_of(&self, role: Role) -> String {
        format!("{}/stats/{role}/*", self.prefix)
    }

    /// `wsc/<run>/alive/<role>/*`: the liveliness tokens of every process of one role.
    pub fn alive_of(&self, role: Role) -> String {
        format!("{}/alive/{role}/*", self.prefix)
    }

    /// The episode, stats and liveliness keys of the actors in `actors`, as key expressions.
    pub fn actor_keys(&self, actors: &ActorSet) -> [String; 3] {
        let id = actors.key_chunk();
        [
            format!("{}/episodes/{id}", self.prefix),
            format!("{}/stats/{}/{id}", self.prefix, Role::Actor),
            format!("{}/alive/{}/{id}", self.prefix, Role::Actor),
        ]
    }
}

/// Which actor ids a credential covers.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ActorSet {
    /// One actor.
    One(String),
    /// Every actor of one machine: ids `actor-<prefix>-<anything>`, as `deploy/compose actors` names them.
    Machine(String),
}

impl ActorSet {
    /// A checked set: ids and prefixes use the key alphabet.
    pub fn new_one(id: &str) -> Result<Self, KeyError> {
        check_segment("actor id", id)?;
        Ok(Self::One(id.to_string()))
    }

    pub fn new_machine(prefix: &str) -> Result<Self, KeyError> {
        check_segment("machine prefix", prefix)?;
        Ok(Self::Machine(prefix.to_string()))
    }

    /// The id an actor of machine `prefix` gets for its `index`-th process.
    pub fn machine_actor_id(prefix: &str, index: usize) -> String {
        format!("actor-{prefix}-{index}")
    }

    /// Whether `id` is in the set.
    pub fn contains(&self, id: &str) -> bool {
        match self {
            Self::One(one) => one == id,
            Self::Machine(prefix) => id
                .strip_prefix("actor-")
                .and_then(|rest| rest.strip_prefix(prefix.as_str()))
                .and_then(|rest| rest.strip_prefix('-'))
                .is_some_and(|tail| !tail.is_empty()),
        }
    }

    /// The key chunk that matches exactly the ids of the set (zenoh's `$*` matches within a chunk).
    fn key_chunk(&self) -> String {
        match self {
            Self::One(id) => id.clone(),
            Self::Machine(prefix) => format!("actor-{prefix}-$*"),
        }
    }
}

/// A key segment may not contain zenoh's separators or wildcards (`/ * $ ? #`), so we allow a plain
/// conservative alphabet and say which character broke it.
fn check_segment(what: &'static str, value: &str) -> Result<(), KeyError> {
    if value.is_empty() {
        return Err(KeyError::Empty { what });
    }
    match value
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')))
    {
        Some(ch) => Err(KeyError::BadChar {
            what,
            value: value.to_string(),
            ch,
        }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn process_keys_read_back_what_the_builders_write() {
        let t = Topics::new("exp-1").unwrap();
        let key = t.stats(Role::Actor, "wsc-0").unwrap();
        assert_eq!(
            ProcessKey::parse(&key, "stats"),
            Some(ProcessKey {
                run: "exp-1".into(),
                role: Role::Actor,
                id: "wsc-0".into()
            })
        );
        assert_eq!(ProcessKey::parse(&key, "alive"), None);
        assert_eq!(ProcessKey::parse("wsc/exp-1/stats/router/r", "stats"), None);
        assert_eq!(
            ProcessKey::parse("wsc/exp-1/stats/actor/a/b", "stats"),
            None
        );
    }

    #[test]
    fn keys_are_scoped_by_run() {
        let t = Topics::new("exp-1").unwrap();
        assert_eq!(t.episodes("a0").unwrap(), "wsc/exp-1/episodes/a0");
        assert_eq!(t.all_episodes(), "wsc/exp-1/episodes/*");
        assert_eq!(t.sample(), "wsc/exp-1/sample");
        assert_eq!(t.weights(), "wsc/exp-1/weights");
        assert_eq!(t.admit(), "wsc/exp-1/admit");
        assert_eq!(
            t.stats(Role::Learner, "0").unwrap(),
            "wsc/exp-1/stats/learner/0"
        );
        assert_eq!(
            t.alive(Role::Actor, "a3").unwrap(),
            "wsc/exp-1/alive/actor/a3"
        );
    }

    #[test]
    fn an_actor_set_covers_its_own_ids_only() {
        let t = Topics::new("r").unwrap();
        let one = ActorSet::new_one("actor-0").unwrap();
        assert_eq!(
            t.actor_keys(&one),
            [
                "wsc/r/episodes/actor-0",
                "wsc/r/stats/actor/actor-0",
                "wsc/r/alive/actor/actor-0"
            ]
        );
        assert!(one.contains("actor-0") && !one.contains("actor-01"));
        let machine = ActorSet::new_machine("gpu1").unwrap();
        assert_eq!(t.actor_keys(&machine)[0], "wsc/r/episodes/actor-gpu1-$*");
        assert!(machine.contains(&ActorSet::machine_actor_id("gpu1", 3)));
        for other in ["actor-gpu1", "actor-gpu1-", "actor-gpu10-1", "gpu1-1"] {
            assert!(!machine.contains(other), "{other}");
        }
        assert!(ActorSet::new_machine("a/b").is_err());
    }

    #[test]
    fn run_names_with_key_syntax_are_refused() {
        for bad in ["a/b", "a*", "x$y", "q?", "#"] {
            assert!(
                matches!(Topics::new(bad), Err(KeyError::BadChar { .. })),
                "{bad}"
            );
        }
        assert_eq!(Topics::new(""), Err(KeyError::Empty { what: "run name" }));
        let t = Topics::new("r").unwrap();
        assert!(t.episodes("a/../b").is_err());
    }
}
