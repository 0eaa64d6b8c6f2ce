//! `wsc bench vae`: milliseconds per beta-VAE training step against the same network in PyTorch, and
//! what re-encoding a replay costs: encoder means and rlkit's 10-draw density estimate per 1000 images.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::bail;

use super::baseline::{torch_baseline, BaselineArgs};

#[derive(Debug, clap::Args)]
pub struct VaeArgs {
    /// Timed steps per implementation (after 5 warm-up steps).
    #[arg(long, default_value_t = 50)]
    iters: usize,
    /// Torch intra-op threads for both implementations [default: OMP_NUM_THREADS when set, else all
    /// cores].
    #[arg(long)]
    threads: Option<i32>,
    /// Latent size (WSC's observation VAE 256; rlkit's baselines 4 on Push, 16 on Pickup and Door).
    #[arg(long, default_value_t = 256)]
    latents: i64,
    /// The decoder's distribution (the PyTorch baseline has the Bernoulli one only).
    #[arg(long, default_value = "bernoulli")]
    likelihood: wsc_models::vae::Likelihood,
    /// Images encoded for the re-encoding figures.
    #[arg(long, default_value_t = 4096)]
    encode_images: i64,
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
    let model = wsc_models::vae::Vae::with_likelihood(vs.root(), args.latents, args.likelihood);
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
        "beta-VAE training step, batch 128, {} latents, {} decoder, {threads} threads, {} timed steps",
        args.latents,
        args.likelihood.name(),
        args.iters
    );
    println!("{:<28} {:>10}", "implementation", "ms/step");
    println!("{:<28} {:>10.2}", "wsc (tch, fp32)", rust_ms);
    let images = Tensor::rand(
        [args.encode_images.max(1), 3, 48, 48],
        (Kind::Float, Device::Cpu),
    );
    let per_thousand = |f: &dyn Fn()| {
        f();
        let start = Instant::now();
        f();
        start.elapsed().as_secs_f64() * 1e6 / images.size()[0] as f64
    };
    let encode_ms = per_thousand(&|| {
        let _ = wsc_models::vae::encode_means(&model, &images);
    });
    let density_ms = per_thousand(&|| {
        let _ = wsc_models::compute::in_batches(&images, |x| model.log_density(x, 10));
    });
    println!(
        "re-encoding, {} images in chunks of 256: {encode_ms:.1} ms per 1000 images (encoder means), \
         {density_ms:.1} ms per 1000 images (log p(x), 10 latent draws)",
        images.size()[0]
    );
    if !args.baseline.skip && args.likelihood != wsc_models::vae::Likelihood::Bernoulli {
        println!(
            "(no PyTorch baseline for the {} decoder)",
            args.likelihood.name()
        );
    } else if !args.baseline.skip {
        let script_args = [
            "--iters".to_string(),
            args.iters.to_string(),
            "--threads".into(),
            threads.to_string(),
            "--latents".into(),
            args.latents.to_string(),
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
