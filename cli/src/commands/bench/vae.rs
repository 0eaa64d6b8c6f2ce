//! `wsc bench vae`: milliseconds per beta-VAE training step against the same network in PyTorch.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::bail;

use super::baseline::{torch_baseline, BaselineArgs};

#[derive(Debug, clap::Args)]
pub struct VaeArgs {
    /// Timed steps per implementation (after 5 warm-up steps).
    #[arg(long, default_value_t = 50)]
    iters: usize,
    /// Torch intra-op threads for both implementations [default: all cores].
    #[arg(long)]
    threads: Option<i32>,
    #[command(flatten)]
    baseline: BaselineArgs,
}

const VAE_SCRIPT: &str = include_str!("../../../../bench/vae_step.py");

pub fn run(args: VaeArgs) -> anyhow::Result<ExitCode> {
    use tch::{nn, Device, Kind, Tensor};
    if args.iters == 0 {
        bail!("--iters must be at least 1");
    }
    let threads = crate::commands::set_torch_threads(args.threads);
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let model = wsc_models::vae::Vae::new(vs.root(), 256);
    let mut adam = wsc_models::adam::Adam::new(&vs, 1e-3, 0.9, 0.999);
    let x = Tensor::rand([128, 3, 48, 48], (Kind::Float, Device::Cpu));
    let mut step = || adam.backward_step(&model.loss(&x, 20.0).0);
    for _ in 0..super::disentangle::WARMUP_ITERATIONS {
        step();
    }
    let start = Instant::now();
    for _ in 0..args.iters {
        step();
    }
    let rust_ms = start.elapsed().as_secs_f64() * 1000.0 / args.iters as f64;
    println!(
        "beta-VAE training step, batch 128, 256 latents, {threads} threads, {} timed steps",
        args.iters
    );
    println!("{:<28} {:>10}", "implementation", "ms/step");
    println!("{:<28} {:>10.2}", "wsc (tch, fp32)", rust_ms);
    if !args.baseline.skip {
        let script_args = [
            "--iters".to_string(),
            args.iters.to_string(),
            "--threads".into(),
            threads.to_string(),
        ];
        let python_ms = torch_baseline(
            args.baseline.python,
            "vae_step.py",
            VAE_SCRIPT,
            &script_args,
        )?;
        println!("{:<28} {:>10.2}", "PyTorch from Python, fp32", python_ms);
        println!("speed-up (PyTorch / wsc): {:.2}x", python_ms / rust_ms);
    }
    Ok(ExitCode::SUCCESS)
}
