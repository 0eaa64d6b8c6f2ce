//! `wsc-replay`: stores the actors' episodes, relabels goals WSC-style at sample time and serves
//! batches to the learner, under a samples-per-insert rate limiter. See the crate documentation.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};

use anyhow::Context;
use clap::Parser;
use wsc_envs::Task;
use wsc_node::network::NetworkArgs;
use wsc_node::shutdown::Shutdown;
use wsc_proto::topics::Topics;
use wsc_replay::config::ReplayConfig;
use wsc_replay::server::{serve, Replay, ServeOptions};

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
    /// Print the effective configuration as TOML and exit.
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
    let config: ReplayConfig =
        wsc_node::config_file::load_section(args.config.as_deref(), "replay")?;
    let method = wsc_node::method::load(args.config.as_deref())?;
    if args.print_config {
        // The printout is itself a valid run configuration file.
        #[derive(serde::Serialize)]
        struct RunFile<'a> {
            method: wsc_node::method::Method,
            replay: &'a ReplayConfig,
        }
        let file = RunFile {
            method,
            replay: &config,
        };
        print!("{}", wsc_node::config_file::to_toml(&file));
        return Ok(());
    }
    let task = Task::by_name(&args.task)?;
    let topics = Topics::new(&args.run)?;
    let shutdown = Shutdown::install().context("installing signal handlers")?;
    let mut replay = Replay::new(task, method, config)?;
    tracing::info!(%method, task = task.name, "relabelling goals for");
    if replay.restore(&args.state_dir)? {
        let c = replay.counters();
        tracing::info!(
            stored = replay.stored_transitions(),
            inserted = c.inserted_transitions,
            sampled = c.limiter.samples,
            "restored the replay checkpoint from {}",
            args.state_dir.display()
        );
    } else {
        tracing::info!(
            "no checkpoint in {}: starting empty",
            args.state_dir.display()
        );
    }
    let session = args.network.open("client")?;
    let options = ServeOptions {
        topics,
        id: args.id,
        state_dir: args.state_dir,
    };
    let result = serve(&session, Arc::new(Mutex::new(replay)), &options, &shutdown);
    wsc_node::network::close(session);
    result
}
