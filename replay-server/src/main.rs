//! `wsc-replay`: flags and the run file become [`ReplayOptions`], and [`wsc_replay::service::serve`]
//! is the service.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use wsc_node::network::NetworkArgs;
use wsc_node::shutdown::Shutdown;
use wsc_replay::config::{ReplayConfig, ReplayOptions};
use wsc_replay::service::serve;

/// The replay server of a wsc run.
#[derive(Debug, Parser)]
#[command(name = "wsc-replay", version)]
struct Args {
    /// Run name: every key is under wsc/<run>/.
    #[arg(long, default_value = "default")]
    run: String,
    /// Task the episodes come from (decides the relabelling fractions and the episode length).
    #[arg(long = "env", default_value = "push1")]
    task: String,
    /// Run configuration (TOML); this server reads `method` and its [replay] section, and missing
    /// keys keep their defaults (see --print-config).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Directory for the checkpoint (`replay.ckpt`); restored from on start when present.
    #[arg(long, default_value = "replay-state", value_name = "DIR")]
    state_dir: PathBuf,
    /// Process id in stats and liveliness keys.
    #[arg(long, default_value = "replay")]
    id: String,
    /// Print the effective `method` and [replay] configuration as TOML and exit.
    #[arg(long)]
    print_config: bool,
    #[command(flatten)]
    network: NetworkArgs,
}

fn main() -> ExitCode {
    wsc_node::init_logging();
    wsc_node::exit_code("wsc-replay", run(Args::parse()))
}

fn run(args: Args) -> anyhow::Result<()> {
    let replay: ReplayConfig =
        wsc_node::config_file::load_section(args.config.as_deref(), "replay")?;
    let method = wsc_node::method::load(args.config.as_deref())?;
    if args.print_config {
        // The printout is itself a valid run file: [replay] has tables of its own, so it is printed
        // as one document rather than section by section.
        #[derive(serde::Serialize)]
        struct RunFile<'a> {
            method: wsc_node::method::Method,
            replay: &'a ReplayConfig,
        }
        let file = RunFile {
            method,
            replay: &replay,
        };
        print!("{}", wsc_node::config_file::to_toml(&file));
        return Ok(());
    }
    let options = ReplayOptions {
        run: args.run,
        task: args.task,
        state_dir: args.state_dir,
        id: args.id,
        method,
        replay,
        network: args.network,
    };
    let shutdown = Shutdown::install().context("installing signal handlers")?;
    serve(&options, &shutdown)
}
