//! Who may take part in a run, and what each may do: the run's certificate authority
//! ([`credentials`]), the identities it certifies ([`identity`]), and the router's access control
//! built from them ([`access_control`]). Every link is mutual TLS: a process proves its identity with
//! its certificate, and the router lets each identity publish, serve and ask only what its role needs.

pub mod access_control;
pub mod credentials;
pub mod identity;

use std::path::PathBuf;

pub use access_control::access_control;
pub use credentials::{Credentials, IdentityFiles};
pub use identity::Identity;

#[derive(Debug, thiserror::Error)]
pub enum SecurityError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is missing; {hint}")]
    Missing { path: PathBuf, hint: &'static str },
    #[error("{path} already exists; credentials are never overwritten")]
    Exists { path: PathBuf },
    #[error("identity {name:?}: {reason}")]
    BadIdentity { name: String, reason: String },
    #[error("making {what}: {reason}")]
    Certificate { what: &'static str, reason: String },
}

impl SecurityError {
    fn io(path: PathBuf) -> impl FnOnce(std::io::Error) -> Self {
        move |source| Self::Io { path, source }
    }

    fn rcgen(what: &'static str) -> impl FnOnce(rcgen::Error) -> Self {
        move |e| Self::Certificate {
            what,
            reason: e.to_string(),
        }
    }
}
