//! `wsc-learner`: flags and the run file become [`LearnerOptions`], and
//! [`wsc_learner::service::serve`] is the service.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Parser;
use wsc_config::RunConfig;
use wsc_learner::config::LearnerOptions;
use wsc_learner::service::serve;
use wsc_node::network::NetworkArgs;
use wsc_node::shutdown::Shutdown;

/// The SAC learner of a wsc run.
#[derive(Debug, Parser)]
#[command(name = "wsc-learner", version)]
struct Args {
    /// Run name: every key is under wsc/<run>/.
    #[arg(long, default_value = "default")]
    run: String,
    #[arg(long = "env", default_value = "push1")]
    task: String,
    /// `wsc vae` output (the policy's observation size comes from it).
    #[arg(long, value_name = "DIR")]
    vae: PathBuf,
    /// Output directory: `checkpoint/` and `metrics.jsonl`. Resumes from the checkpoint there.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Run configuration (TOML), checked whole at start; the learner uses `method`, [learner] and
    /// [sac].
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Stop (checkpointing first) once the replay has received this many env steps.
    #[arg(long, value_name = "ENV_STEPS")]
    budget: Option<u64>,
    /// Stop after this many updates in total.
    #[arg(long)]
    max_updates: Option<u64>,
    #[arg(long, default_value = "learner")]
    id: String,
    /// Print the effective run configuration (every section, defaults filled in) as TOML and exit.
    #[arg(long)]
    print_config: bool,
    #[command(flatten)]
    network: NetworkArgs,
}

fn main() -> ExitCode {
    let reexec = wsc_models::openmp::wait_passively();
    wsc_node::init_logging();
    wsc_models::openmp::warn_if_still_spinning(reexec);
    wsc_models::compute::keep_freed_memory();
    wsc_node::exit_code("wsc-learner", run(Args::parse()))
}

fn run(args: Args) -> anyhow::Result<()> {
    let run = RunConfig::load(args.config.as_deref())?;
    if args.print_config {
        print!("{}", run.to_toml());
        return Ok(());
    }
    let options = LearnerOptions {
        run: args.run,
        task: args.task,
        vae: args.vae,
        out: args.out,
        method: run.method,
        learner: run.learner,
        sac: run.sac,
        budget: args.budget,
        max_updates: args.max_updates,
        id: args.id,
        network: args.network,
    };
    let shutdown = Shutdown::install().context("installing signal handlers")?;
    serve(&options, &shutdown)
}
