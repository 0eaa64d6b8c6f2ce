//! `wsc bench disentangle`: milliseconds per rank-pairing iteration against the same step in PyTorch.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::bail;
use rand::{Rng, SeedableRng};
use wsc_config::precision::PrecisionChoice;
use wsc_models::cpu::{Bf16Work, ResolvePrecision};

use super::baseline::{torch_baseline, BaselineArgs};
use wsc_models::metrics::median;

#[derive(Debug, clap::Args)]
pub struct DisentangleArgs {
    /// Timed iterations per implementation (after 5 warm-up iterations).
    #[arg(long, default_value_t = 30)]
    iters: usize,
    /// Factors K (all labelled), as in push1.
    #[arg(long, default_value_t = 4)]
    factors: usize,
    /// Torch intra-op threads for both implementations [default: OMP_NUM_THREADS when set, else all
    /// cores].
    #[arg(long)]
    threads: Option<i32>,
    #[command(flatten)]
    baseline: BaselineArgs,
    /// Also time wsc with bf16 convolutions and products.
    #[arg(long)]
    bf16: bool,
    /// Rounds alternating the implementations; the table has the medians.
    #[arg(long, default_value_t = 1)]
    rounds: usize,
}

const DISENTANGLE_SCRIPT: &str = include_str!("../../../../bench/disentangle_step.py");

pub const WARMUP_ITERATIONS: usize = 5;

pub fn run(args: DisentangleArgs) -> anyhow::Result<ExitCode> {
    use tch::{Device, Kind, Tensor};
    use wsc_models::compute::Precision;
    use wsc_models::rank_pairing::{RankPairing, RankPairingConfig};
    if args.iters == 0 || args.factors == 0 || args.rounds == 0 {
        bail!("--iters, --factors and --rounds must be at least 1");
    }
    let threads = crate::commands::set_torch_threads(args.threads);
    tch::manual_seed(0);
    let k = args.factors;
    let labelled: Vec<usize> = (0..k).collect();
    let time = |precision: Precision| {
        let config = RankPairingConfig {
            precision,
            ..RankPairingConfig::default()
        };
        let mut model = RankPairing::new(k, &labelled, config, Device::Cpu);
        let batch = model.config().batch;
        let x1 = Tensor::rand([batch, 3, 48, 48], (Kind::Float, Device::Cpu));
        let x2 = Tensor::rand([batch, 3, 48, 48], (Kind::Float, Device::Cpu));
        let y = Tensor::rand([batch, k as i64], (Kind::Float, Device::Cpu)).round();
        for _ in 0..WARMUP_ITERATIONS {
            model.train_step(&x1, &x2, &y);
        }
        let start = Instant::now();
        for _ in 0..args.iters {
            std::hint::black_box(model.train_step(&x1, &x2, &y));
        }
        start.elapsed().as_secs_f64() * 1000.0 / args.iters as f64
    };
    println!(
        "rank-pairing iteration, batch 64 pairs, K = {k}, {threads} threads, {} timed iterations",
        args.iters
    );
    let mut precisions = vec![Precision::F32];
    if args.bf16 {
        precisions.push(PrecisionChoice::Bf16.resolve(Bf16Work::Convolutions, "--bf16")?);
    }
    let script_args = [
        "--iters".to_string(),
        args.iters.to_string(),
        "--warmup".into(),
        WARMUP_ITERATIONS.to_string(),
        "--factors".into(),
        k.to_string(),
        "--threads".into(),
        threads.to_string(),
    ];
    // Rounds alternate the implementations, so a slow minute of this shared machine hits all of them.
    let mut wsc_ms: Vec<Vec<f64>> = vec![Vec::new(); precisions.len()];
    let mut torch_ms = Vec::new();
    for round in 0..args.rounds {
        for (times, &precision) in wsc_ms.iter_mut().zip(&precisions) {
            times.push(time(precision));
        }
        if !args.baseline.skip {
            torch_ms.push(torch_baseline(
                args.baseline.python.clone(),
                "disentangle_step.py",
                DISENTANGLE_SCRIPT,
                &script_args,
            )?);
        }
        if args.rounds > 1 {
            eprintln!("round {} of {} done", round + 1, args.rounds);
        }
    }
    println!(
        "{:<28} {:>10}  (medians over {} rounds)",
        "implementation", "ms/iter", args.rounds
    );
    let rows: Vec<(&str, f64)> = precisions
        .iter()
        .zip(wsc_ms)
        .map(|(precision, mut times)| {
            let name = match precision {
                Precision::F32 => "wsc (tch, fp32)",
                Precision::Bf16 => "wsc (tch, bf16 products)",
            };
            (name, median(&mut times))
        })
        .collect();
    for (name, ms) in &rows {
        println!("{name:<28} {ms:>10.1}");
    }
    println!(
        "{:<28} {:>10.3}",
        "drawing a batch of pairs",
        batch_draw_ms(k, args.iters)
    );
    if !torch_ms.is_empty() {
        let python_ms = median(&mut torch_ms);
        println!("{:<28} {:>10.1}", "PyTorch from Python, fp32", python_ms);
        for (name, ms) in &rows {
            println!("time ratio ({name} / PyTorch): {:.2}", ms / python_ms);
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// What `wsc disentangle` does before each iteration (draw 64 of 4,096 pairs of 256 images, gather them
/// and their labels): the most that overlapping the data pipeline with compute could save.
fn batch_draw_ms(k: usize, iters: usize) -> f64 {
    use wsc_models::disentangle::{LabelledPairs, RankLabels};
    use wsc_models::rank_pairing::{images_to_tensor, RankPairingConfig};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let (m, n) = (256, 4096);
    let images: Vec<u8> = (0..m * 48 * 48 * 3).map(|_| rng.gen()).collect();
    let pairs: Vec<[usize; 2]> = (0..n)
        .map(|_| [rng.gen_range(0..m), rng.gen_range(0..m)])
        .collect();
    let labels: Vec<u8> = (0..n * k).map(|_| rng.gen_range(0..2)).collect();
    let labelled = vec![true; k];
    let rank_labels = RankLabels {
        pairs: &pairs,
        labels: &labels,
        known: None,
        labelled: &labelled,
    };
    let drawn = LabelledPairs::new(&images_to_tensor(&images, tch::Device::Cpu), &rank_labels);
    let batch = RankPairingConfig::default().batch;
    let start = Instant::now();
    for _ in 0..iters {
        let _ = std::hint::black_box(drawn.draw(&mut rng, batch));
    }
    start.elapsed().as_secs_f64() * 1000.0 / iters as f64
}
