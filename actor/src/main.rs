//! `wsc-actor`: flags and the run file become [`ActorOptions`], and [`wsc_actor::service::serve`] is the
//! service.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use wsc_actor::config::ActorOptions;
use wsc_actor::service::serve;
use wsc_config::RunConfig;
use wsc_node::network::NetworkArgs;
use wsc_node::shutdown::Shutdown;

/// A rollout worker of a wsc run.
#[derive(Debug, Parser)]
#[command(name = "wsc-actor", version)]
struct Args {
    /// Run name: every key is under wsc/<run>/.
    #[arg(long, default_value = "default")]
    run: String,
    #[arg(long = "env", default_value = "push1")]
    task: String,
    /// Actor id (letters, digits, '-', '_', '.'); unique within the run.
    #[arg(long)]
    id: String,
    /// `wsc disentangle` output: encoder weights and z_range.json (WSC's goal space; a RIG run does
    /// not need it).
    #[arg(long, value_name = "DIR")]
    disentangle: Option<PathBuf>,
    /// `wsc vae` output: the observation encoder.
    #[arg(long, value_name = "DIR")]
    vae: PathBuf,
    /// Goal images with their factors (a dataset's eval.npz) for evaluation episodes.
    #[arg(long, value_name = "FILE.npz")]
    goals: PathBuf,
    /// Goal images for exploration episodes when [actor] image_goal_fraction > 0 (a dataset's
    /// train.npz; never the evaluation images).
    #[arg(long, value_name = "FILE.npz")]
    exploration_goals: Option<PathBuf>,
    /// Run configuration (TOML), checked whole at start; this actor uses `method`, [actor] and [sac].
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Where the actor keeps its epoch counter (`<id>.epoch`), so a restart gets a new epoch.
    #[arg(long, default_value = "actor-state", value_name = "DIR")]
    state_dir: PathBuf,
    /// Stop after this many exploration episodes (default: run until SIGTERM).
    #[arg(long)]
    max_episodes: Option<u64>,
    /// Print the effective run configuration (every section, defaults filled in) as TOML and exit.
    #[arg(long)]
    print_config: bool,
    #[command(flatten)]
    network: NetworkArgs,
}

fn main() -> ExitCode {
    // Before any thread exists (ARCHITECTURE.md, invariants).
    wsc_envs::render_threads::prefer_synchronous_rasteriser();
    wsc_node::init_logging();
    wsc_models::compute::keep_freed_memory();
    wsc_node::exit_code("wsc-actor", run(Args::parse()))
}

fn run(args: Args) -> anyhow::Result<()> {
    let run = RunConfig::load(args.config.as_deref())?;
    if args.print_config {
        print!("{}", run.to_toml());
        return Ok(());
    }
    let options = ActorOptions {
        run: args.run,
        task: args.task,
        id: args.id,
        disentangle: args.disentangle,
        vae: args.vae,
        goals: args.goals,
        exploration_goals: args.exploration_goals,
        state_dir: args.state_dir,
        max_episodes: args.max_episodes,
        method: run.method,
        online_vae: run.vae_online(),
        actor: run.actor,
        sac: run.sac,
        network: args.network,
    };
    let shutdown = Shutdown::install().context("installing signal handlers")?;
    serve(&options, &shutdown)
}
