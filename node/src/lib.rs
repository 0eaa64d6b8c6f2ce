//! `wsc-node`: what every wsc service process (actor, replay server, learner, router, monitor) shares,
//! so that each binary holds only its own job.
//!
//! * [`network`]: zenoh endpoints from flags or a zenoh config file, multicast scouting off by default.
//! * [`config_file`]: typed TOML configuration files with errors that name the file and the field.
//! * [`method`]: the run's method (WSC or RIG) and its goal prior.
//! * [`query`]: one query, one decoded answer, with a timeout.
//! * [`shutdown`]: SIGTERM/SIGINT as a flag that every loop polls, and sleeps that wake up for it.
//! * [`stats`]: the JSON stats every process publishes, and its liveliness token.
//! * [`waiting`]: rate-limited "still waiting for X" log lines, so no wait is silent.

pub mod config_file;
pub mod method;
pub mod network;
pub mod query;
pub mod shutdown;
pub mod stats;
pub mod waiting;

/// Logs to stderr with `RUST_LOG`-style filtering, `info` by default.
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .try_init();
}

/// A service's exit: success, or the whole error chain both in the log and on stderr (a service's log
/// may go to a file the user is not looking at) and exit status 1.
pub fn exit_code(binary: &str, result: anyhow::Result<()>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            eprintln!("{binary}: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Seconds since the Unix epoch.
pub fn unix_time() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}
