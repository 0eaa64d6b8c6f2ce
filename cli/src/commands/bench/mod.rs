//! `wsc bench ...`: each benchmark prints its own figure next to a named baseline measured in the same
//! invocation, and the ratio, because these machines are too noisy to compare numbers across runs.
//! One module per benchmark; `baseline` runs the Python baselines and `loopback` the routers they share.

use std::process::ExitCode;

mod baseline;
mod disentangle;
mod e2e;
mod env;
mod loopback;
mod replay;
mod sac;
mod thread_cpu;
mod vae;
mod weights;

#[derive(Debug, clap::Subcommand)]
pub enum Bench {
    /// Env steps per second (physics substeps + 48x48 render + factor read-out), against the same MJCF
    /// stepped and rendered by the official Python `mujoco` package.
    Env(env::EnvArgs),
    /// Milliseconds per rank-pairing iteration (D+E step on 64 real and 64 fake pairs, then G step),
    /// against the same networks, batch and optimiser in PyTorch.
    Disentangle(disentangle::DisentangleArgs),
    /// Milliseconds per beta-VAE training step (batch 128, 256 latents), against the same network in PyTorch.
    Vae(vae::VaeArgs),
    /// The replay server's insert and sample + relabel paths, in-process, at capacity.
    Replay(replay::Args),
    /// Milliseconds per SAC update (batch fetch included), against the same update in PyTorch.
    Sac(sac::Args),
    /// Policy broadcast latency actor-side (encode, publish through a router, decode, install),
    /// against the bare zenoh transfer of a message of the same size.
    Weights(weights::Args),
    /// Env steps/s and updates/s of the whole loop (router, replay, learner, N actors) for each
    /// actor count, and the learner's CPU per update in the loop against the same update alone.
    E2e(e2e::Args),
}

pub fn run(bench: Bench) -> anyhow::Result<ExitCode> {
    // Machines of one kind differ in CPU, so every figure is printed with the one it came from.
    println!("{}", wsc_models::cpu::summary());
    match bench {
        Bench::Env(args) => env::run(args),
        Bench::Disentangle(args) => disentangle::run(args),
        Bench::Vae(args) => vae::run(args),
        Bench::Replay(args) => replay::run(args),
        Bench::Sac(args) => sac::run(args),
        Bench::Weights(args) => weights::run(args),
        Bench::E2e(args) => e2e::run(args),
    }
}
