//! `wsc`: the user's entry point for the offline phases (task list, datasets) and benchmarks.
//!
//! ```text
//! wsc envs
//! wsc dataset --env push3 --images 512 --pairs 4096 --out data/push3
//! wsc import --images photos/ --out data/mine --factors "puck_x:the puck further right"
//! wsc label --data data/mine
//! wsc label export --data data/mine
//! wsc disentangle --data data/push3 --out models/push3 --iters 100000
//! wsc encode --model models/push3 --data data/push3/eval.npz --out eval_latents.npy
//! wsc credentials init --dir runs/quick-1/credentials --run quick-1 --actor actor-0
//! wsc router --credentials runs/quick-1/credentials/router
//! wsc router --insecure --listen tcp/127.0.0.1:7447
//! wsc monitor --run quick-1 --once
//! wsc eval --run runs/push1 --goals 100
//! wsc curves --run runs/push1-seed0 --run runs/push1-seed1 --out push1.png
//! wsc bench env --env push1 --steps 2000
//! ```

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod commands;

#[derive(Debug, Parser)]
#[command(
    name = "wsc",
    version,
    about = "Weakly-Supervised Control: datasets, training and evaluation"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// List the tasks with their factors, default labelled factors and factors of interest I.
    Envs(commands::envs::Args),
    /// Render a weakly-labelled dataset: train.npz, eval.npz and preview.png.
    Dataset(commands::dataset::Args),
    /// Turn a folder of your own PNG or JPEG images into a dataset to label.
    Import(commands::import::Args),
    /// Label pairs of images in a browser page; `wsc label export` writes the answers into the dataset.
    Label(commands::label::Args),
    /// Learn the disentangled encoder (Shu et al. rank pairing) from a weakly-labelled dataset.
    Disentangle(commands::disentangle::Args),
    /// Train the observation beta-VAE on a dataset's training images.
    Vae(commands::vae::Args),
    /// Encode a dataset's images with a trained encoder (mean latents, float32 .npy).
    Encode(commands::encode::Args),
    /// Live table of every process of a run: rates, versions, lag, limiter, losses, goal distance.
    Monitor(commands::monitor::Args),
    /// Run the zenoh router that a run's processes connect to.
    Router(commands::router::Args),
    /// A run's certificate authority and its processes' certificates (mutual TLS, access control).
    Credentials(commands::credentials::Args),
    /// Evaluate a run's policy on held-out goal images (true goal distance) and plot its curve.
    Eval(commands::eval::Args),
    /// Learning curves of several runs of one task in one figure, seeds of a method as a mean with
    /// a band (the seeds' spread, or the mean's 95% confidence interval).
    Curves(commands::curves::Args),
    /// Benchmarks that print their figure next to a baseline run in the same invocation.
    #[command(subcommand)]
    Bench(commands::bench::Bench),
}

fn main() -> ExitCode {
    wsc_envs::render_threads::prefer_synchronous_rasteriser();
    wsc_node::init_logging();
    wsc_models::compute::keep_freed_memory();
    let cli = Cli::parse();
    if writes_only_files_and_text(&cli.command) {
        die_quietly_when_the_reader_goes();
    }
    match run(cli) {
        Ok(code) => code,
        Err(err) => {
            eprintln!("wsc: error: {}", wsc_node::error_chain(&err));
            ExitCode::FAILURE
        }
    }
}

/// Commands without zenoh sessions or child processes of their own.
fn writes_only_files_and_text(command: &Command) -> bool {
    matches!(
        command,
        Command::Envs(_)
            | Command::Dataset(_)
            | Command::Import(_)
            | Command::Disentangle(_)
            | Command::Vae(_)
            | Command::Encode(_)
            | Command::Eval(_)
            | Command::Curves(_)
            | Command::Credentials(_)
    )
}

/// Ends the process, as Unix tools end, when whatever reads its output closes the pipe
/// (`wsc envs --json | head`). Rust ignores SIGPIPE, which turns the next print into a panic with a
/// backtrace. Commands with zenoh sessions keep ignoring it: a peer closing a socket must not kill a
/// router or a monitor.
fn die_quietly_when_the_reader_goes() {
    // SAFETY: sets the default disposition; no handler of ours runs.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Envs(args) => commands::envs::run(args),
        Command::Dataset(args) => commands::dataset::run(args),
        Command::Import(args) => commands::import::run(args),
        Command::Label(args) => commands::label::run(args),
        Command::Disentangle(args) => commands::disentangle::run(args),
        Command::Vae(args) => commands::vae::run(args),
        Command::Encode(args) => commands::encode::run(args),
        Command::Monitor(args) => commands::monitor::run(args),
        Command::Router(args) => commands::router::run(args),
        Command::Credentials(args) => commands::credentials::run(args),
        Command::Eval(args) => commands::eval::run(args),
        Command::Curves(args) => commands::curves::run(args),
        Command::Bench(bench) => commands::bench::run(bench),
    }
}
