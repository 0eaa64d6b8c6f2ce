//! Zenoh endpoints. Every wsc process is a zenoh *client* of one router (the `wsc router` process that
//! compose starts, or a router per machine), so N actors never build an N-squared peer mesh and a
//! restarted replay server or learner simply reconnects to the router that outlives it.

use std::path::PathBuf;
use std::time::Duration;

use clap::Args;
use zenoh::{Config, Session, Wait};

/// The default meeting point on one machine (DESIGN section 4).
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

#[derive(Debug, thiserror::Error)]
pub enum NetworkError {
    #[error("zenoh config {path}: {reason}")]
    ConfigFile { path: PathBuf, reason: String },
    #[error("zenoh setting {key} = {value}: {reason}")]
    Setting {
        key: String,
        value: String,
        reason: String,
    },
    #[error(
        "could not open a zenoh session ({mode} to {endpoints}): {reason}; is `wsc router` (or \
         `deploy/compose up`) running there?"
    )]
    Open {
        mode: Mode,
        endpoints: String,
        reason: String,
    },
}

/// How a process takes part in the zenoh network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Every service, tool and test: connects to a router.
    Client,
    /// `wsc router`: listens, routes, holds no state.
    Router,
}

impl Mode {
    /// The name zenoh's configuration uses.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Network flags shared by every wsc binary.
#[derive(Debug, Clone, Args)]
pub struct NetworkArgs {
    /// A zenoh configuration file (json5 or yaml). The flags below override what it says.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// Endpoint to connect to; repeatable. Default: tcp/127.0.0.1:7447 unless the config file sets one.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoint to listen on; repeatable (routers listen; clients normally do not).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// How long to keep trying to reach the router at start, in seconds.
    #[arg(long, default_value_t = 30.0, value_name = "SECONDS")]
    pub connect_timeout: f64,
}

impl NetworkArgs {
    /// Loopback client of the default endpoint (for tests and tools).
    pub fn client_of(endpoint: &str) -> Self {
        Self {
            zenoh_config: None,
            connect: vec![endpoint.to_string()],
            listen: Vec::new(),
            connect_timeout: 30.0,
        }
    }

    /// The zenoh configuration for a process in `mode`.
    pub fn config(&self, mode: Mode) -> Result<Config, NetworkError> {
        let mut config = match &self.zenoh_config {
            Some(path) => Config::from_file(path).map_err(|e| NetworkError::ConfigFile {
                path: path.clone(),
                reason: e.to_string(),
            })?,
            None => {
                let mut c = Config::default();
                // Multicast discovery fails or goes silent in containers and CI; endpoints are explicit.
                set(&mut c, "scouting/multicast/enabled", "false")?;
                c
            }
        };
        set(&mut config, "mode", &json_string(mode.as_str()))?;
        let mut connect = self.connect.clone();
        if connect.is_empty() && self.zenoh_config.is_none() && mode == Mode::Client {
            connect.push(DEFAULT_ENDPOINT.to_string());
        }
        if !connect.is_empty() {
            set(&mut config, "connect/endpoints", &json_list(&connect))?;
        }
        if !self.listen.is_empty() {
            set(&mut config, "listen/endpoints", &json_list(&self.listen))?;
        }
        let timeout_ms = (self.connect_timeout * 1000.0).round().max(0.0) as i64;
        set(
            &mut config,
            "connect/timeout_ms",
            &format!("{{router: -1, peer: -1, client: {timeout_ms}}}"),
        )?;
        Ok(config)
    }

    /// Opens the session, logging where it connects.
    pub fn open(&self, mode: Mode) -> Result<Session, NetworkError> {
        let config = self.config(mode)?;
        let endpoints = if self.connect.is_empty() && self.listen.is_empty() {
            match &self.zenoh_config {
                Some(p) => format!("the endpoints in {}", p.display()),
                None if mode == Mode::Client => DEFAULT_ENDPOINT.to_string(),
                None => "no endpoint".to_string(),
            }
        } else {
            [self.connect.clone(), self.listen.clone()]
                .concat()
                .join(", ")
        };
        tracing::info!(%mode, endpoints, "opening zenoh session");
        zenoh::open(config).wait().map_err(|e| NetworkError::Open {
            mode,
            endpoints,
            reason: e.to_string(),
        })
    }
}

fn set(config: &mut Config, key: &str, value: &str) -> Result<(), NetworkError> {
    config
        .insert_json5(key, value)
        .map_err(|e| NetworkError::Setting {
            key: key.to_string(),
            value: value.to_string(),
            reason: e.to_string(),
        })
}

fn json_string(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).unwrap_or_else(|_| "[]".to_string())
}

/// How long the last clone of a session may take to close before the process exits anyway (zenoh's
/// close can hang on a lossy link, zenoh#2675).
pub const CLOSE_TIMEOUT: Duration = Duration::from_secs(3);

/// Closes `session` on a helper thread and waits at most [`CLOSE_TIMEOUT`].
pub fn close(session: Session) {
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = session.close().wait();
        let _ = done_tx.send(());
    });
    if done_rx.recv_timeout(CLOSE_TIMEOUT).is_err() {
        tracing::warn!("zenoh session did not close within {CLOSE_TIMEOUT:?}; exiting anyway");
    }
}
