//! `wsc router`: the zenoh router every process of a run connects to (DESIGN section 4). It routes
//! and stores nothing, so the replay server, learner and actors can restart while it keeps the network
//! up. Across machines, run one per machine and connect them to each other.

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
        args.network
            .listen
            .push(wsc_node::network::DEFAULT_ENDPOINT.to_string());
    }
    let shutdown = Shutdown::install()?;
    let session = args.network.open(Mode::Router)?;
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
