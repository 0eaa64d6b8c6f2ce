//! `wsc router`: the zenoh router every process of a run connects to (DESIGN section 4). It routes
//! and stores nothing, so the replay server, learner and actors can restart while it keeps the network
//! up. Across machines, run one per machine and connect them to each other.
//!
//! With `--credentials`, every link is mutual TLS and the router enforces the run's access control
//! (`wsc_node::security::access_control`), built from the identities issued in the credentials
//! folder when it starts: restart it (clients reconnect) to admit identities issued later.

use std::process::ExitCode;

use wsc_node::network::{Mode, NetworkArgs};
use wsc_node::shutdown::Shutdown;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    network: NetworkArgs,
}

pub fn run(mut args: Args) -> anyhow::Result<ExitCode> {
    if args.network.listen.is_empty() && args.network.zenoh_config.is_none() {
        let endpoint = args.network.default_endpoint().to_string();
        args.network.listen.push(endpoint);
    }
    let shutdown = Shutdown::install()?;
    let (config, identities) = args.network.router_config()?;
    if !identities.is_empty() {
        let names: Vec<String> = identities.iter().map(|i| i.name()).collect();
        tracing::info!(
            identities = names.join(", "),
            "access control on: deny by default, each identity what its role needs"
        );
    }
    let session = args.network.open_with(Mode::Router, config)?;
    tracing::info!(
        zid = %session.zid(),
        listen = args.network.listen.join(", "),
        "router up; stop it with SIGTERM or Ctrl-C"
    );
    while shutdown.sleep(std::time::Duration::from_secs(3600)) {}
    tracing::info!("router stopping");
    wsc_node::network::close(session);
    Ok(ExitCode::SUCCESS)
}
