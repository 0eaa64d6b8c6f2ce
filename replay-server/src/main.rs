//! `wsc-replay`: flags and the run file become [`ReplayOptions`], and [`wsc_replay::service::serve`]
//! is the service.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use wsc_config::RunConfig;
use wsc_node::network::NetworkArgs;
use wsc_node::shutdown::Shutdown;
use wsc_replay::config::{OnlineVaeOptions, ReplayOptions};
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
    /// Run configuration (TOML), checked whole at start; this server uses `method` and [replay], and
    /// missing keys keep their defaults (see --print-config).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Directory for the checkpoint (`replay.ckpt`); restored from on start when present.
    #[arg(long, default_value = "replay-state", value_name = "DIR")]
    state_dir: PathBuf,
    /// Process id in stats and liveliness keys.
    #[arg(long, default_value = "replay")]
    id: String,
    /// The observation VAE's latent size (its `wsc vae --latents`); episodes with other latents are
    /// refused. Without it, that size is not checked.
    #[arg(long, value_name = "N")]
    latent_dim: Option<u32>,
    /// The phase-1 observation VAE (`wsc vae` output), which this server trains on replay images when
    /// the run file's `[vae] online` says so for its method (by default it does).
    #[arg(long, value_name = "DIR")]
    vae: Option<PathBuf>,
    /// Print the effective run configuration (every section, defaults filled in) as TOML and exit.
    #[arg(long)]
    print_config: bool,
    /// Print whether this run trains the VAE online (`true` or `false`: `[vae] online` resolved for
    /// the run's method) and exit.
    #[arg(long)]
    print_vae_online: bool,
    #[command(flatten)]
    network: NetworkArgs,
}

fn main() -> ExitCode {
    let reexec = wsc_models::openmp::wait_passively();
    wsc_node::init_logging();
    wsc_models::openmp::warn_if_still_spinning(reexec);
    wsc_node::exit_code("wsc-replay", run(Args::parse()))
}

fn run(args: Args) -> anyhow::Result<()> {
    let run = RunConfig::load(args.config.as_deref())?;
    if args.print_config {
        print!("{}", run.to_toml());
        return Ok(());
    }
    if args.print_vae_online {
        println!("{}", run.vae_online());
        return Ok(());
    }
    let online_vae = run.vae_online().then(|| OnlineVaeOptions {
        pretrained: args.vae,
        config: run.vae.clone(),
        skewfit: run.skewfit.clone(),
    });
    let options = ReplayOptions {
        run: args.run,
        task: args.task,
        state_dir: args.state_dir,
        id: args.id,
        method: run.method,
        latent_dim: args.latent_dim,
        replay: run.replay,
        skewfit_dr: run.skewfit_dr,
        online_vae,
        network: args.network,
    };
    let shutdown = Shutdown::install().context("installing signal handlers")?;
    serve(&options, &shutdown)
}
