//! Who a certificate speaks for. The certificate's common name is the identity's name, and the router's
//! access control (`access_control.rs`) grants each identity what its role needs and nothing more.

use std::fmt;

use wsc_proto::topics::ActorSet;

use super::SecurityError;

/// One holder of a certificate of a run.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Identity {
    /// The run's main router (a TLS server for every other identity).
    Router,
    Learner,
    Replay,
    /// `wsc monitor` and other read-only clients.
    Monitor,
    /// One actor process, by its id.
    Actor(String),
    /// The router of another machine and the actors behind it: ids `actor-<prefix>-*`.
    Edge(String),
}

impl Identity {
    /// The certificate common name and the folder name: `router`, `learner`, `replay`, `monitor`,
    /// `actor.<id>`, `edge.<prefix>`.
    pub fn name(&self) -> String {
        match self {
            Self::Router => "router".into(),
            Self::Learner => "learner".into(),
            Self::Replay => "replay".into(),
            Self::Monitor => "monitor".into(),
            Self::Actor(id) => format!("actor.{id}"),
            Self::Edge(prefix) => format!("edge.{prefix}"),
        }
    }

    /// Reads a name written by [`Identity::name`].
    pub fn parse(name: &str) -> Result<Self, SecurityError> {
        let bad = |reason: String| SecurityError::BadIdentity {
            name: name.to_string(),
            reason,
        };
        let checked = |make: fn(&str) -> Result<ActorSet, wsc_proto::topics::KeyError>,
                       value: &str| {
            make(value).map_err(|e| bad(e.to_string()))
        };
        Ok(match name.split_once('.') {
            None => match name {
                "router" => Self::Router,
                "learner" => Self::Learner,
                "replay" => Self::Replay,
                "monitor" => Self::Monitor,
                _ => {
                    return Err(bad(
                        "not router, learner, replay, monitor, actor.ID or edge.PREFIX".into(),
                    ))
                }
            },
            Some(("actor", id)) => {
                checked(ActorSet::new_one, id)?;
                Self::Actor(id.to_string())
            }
            Some(("edge", prefix)) => {
                checked(ActorSet::new_machine, prefix)?;
                Self::Edge(prefix.to_string())
            }
            Some(_) => {
                return Err(bad(
                    "not router, learner, replay, monitor, actor.ID or edge.PREFIX".into(),
                ))
            }
        })
    }

    /// The actors this identity may speak for.
    pub fn actors(&self) -> Option<ActorSet> {
        match self {
            Self::Actor(id) => Some(ActorSet::One(id.clone())),
            Self::Edge(prefix) => Some(ActorSet::Machine(prefix.clone())),
            _ => None,
        }
    }

    /// Whether this identity's certificate also serves TLS (routers do: clients connect to them).
    pub fn is_router(&self) -> bool {
        matches!(self, Self::Router | Self::Edge(_))
    }
}

impl fmt::Display for Identity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_read_back_and_bad_names_are_refused() {
        for identity in [
            Identity::Router,
            Identity::Learner,
            Identity::Replay,
            Identity::Monitor,
            Identity::Actor("actor-0".into()),
            Identity::Edge("gpu-box".into()),
        ] {
            assert_eq!(Identity::parse(&identity.name()).unwrap(), identity);
        }
        for bad in [
            "",
            "admin",
            "actor.",
            "actor.a/b",
            "edge.*",
            "learner.x",
            "actor",
        ] {
            assert!(Identity::parse(bad).is_err(), "{bad:?}");
        }
    }
}
