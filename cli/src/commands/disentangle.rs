//! `wsc disentangle`: learn the disentangled encoder from a weakly-labelled dataset.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use wsc_models::compute::Precision;
use wsc_models::disentangle::{
    self, DisentangleConfig, EvalRecord, Event, ImagesWithFactors, RankLabels,
};
use wsc_models::rank_pairing::RankPairingConfig;

use crate::plot::{line_chart, Series};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Dataset folder written by `wsc dataset` (train.npz and eval.npz).
    #[arg(long)]
    data: PathBuf,
    /// Output folder for the model, metrics and checkpoints.
    #[arg(long)]
    out: PathBuf,
    /// Training iterations in total (the paper trains 1e5).
    #[arg(long, default_value_t = 100_000)]
    iters: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Continue from OUT/checkpoint up to --iters (same --seed and data).
    #[arg(long)]
    resume: bool,
    /// Evaluate (Pearson, metrics.jsonl) every this many iterations.
    #[arg(long, default_value_t = 1000)]
    eval_every: u64,
    /// Write a checkpoint every this many iterations.
    #[arg(long, default_value_t = 5000)]
    checkpoint_every: u64,
    /// Torch intra-op threads [default: all cores].
    #[arg(long)]
    threads: Option<i32>,
    /// Convolutions and products in bfloat16 (AMX on CPUs that have it; fp32 master weights,
    /// BatchNorm, losses and Adam): about 0.55x the fp32 iteration time here (bench/RESULTS.md), its
    /// effect on the Pearson numbers in results/representation.md. The saved encoder is fp32 either way.
    #[arg(long)]
    bf16: bool,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let load = |name: &str| {
        let path = args.data.join(name);
        wsc_envs::dataset::load(&path).with_context(|| format!("reading {}", path.display()))
    };
    let train = load("train.npz")?;
    let eval = load("eval.npz")?;
    anyhow::ensure!(
        train.factor_count() == eval.factor_count(),
        "train.npz has {} factors but eval.npz has {}",
        train.factor_count(),
        eval.factor_count()
    );
    let threads = super::set_torch_threads(args.threads);
    let config = DisentangleConfig {
        iters: args.iters,
        seed: args.seed,
        eval_every: args.eval_every,
        checkpoint_every: args.checkpoint_every,
        factor_names: train.factor_names.clone(),
        interest: train.interest.clone(),
        model: RankPairingConfig {
            precision: if args.bf16 {
                Precision::Bf16
            } else {
                Precision::F32
            },
            ..RankPairingConfig::default()
        },
    };
    let bar = ProgressBar::new(args.iters).with_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} it ({per_sec}, eta {eta}) {msg}")
            .context("progress bar template")?
            .progress_chars("=> "),
    );
    tracing::info!(
        images = train.len(),
        pairs = train.pairs.len(),
        factors = train.factor_count(),
        iters = args.iters,
        threads,
        precision = ?config.model.precision,
        "training the rank-pairing model"
    );
    let mut records: Vec<EvalRecord> = if args.resume {
        read_records(&args.out)
    } else {
        Vec::new()
    };
    let names = train.factor_names.clone();
    let result = disentangle::train(
        &config,
        ImagesWithFactors {
            images: &train.images,
            factors: &train.factors,
        },
        RankLabels {
            pairs: &train.pairs,
            labels: &train.labels,
            labelled: &train.labelled,
        },
        ImagesWithFactors {
            images: &eval.images,
            factors: &eval.factors,
        },
        &args.out,
        args.resume,
        |event| match event {
            Event::Iteration { iteration, losses } => {
                bar.set_position(iteration);
                if iteration % 50 == 0 {
                    bar.set_message(format!(
                        "D {:.3} E {:.3} G {:.3}",
                        losses.discriminator, losses.encoder, losses.generator
                    ));
                }
            }
            Event::Evaluated(r) => {
                let summary = summarise(&names, &r.pearson_eval);
                if bar.is_hidden() {
                    tracing::info!(
                        iteration = r.iteration,
                        it_per_s = format!("{:.2}", r.iterations_per_second),
                        "eval pearson {summary}"
                    );
                } else {
                    bar.println(format!("iteration {}: eval pearson {summary}", r.iteration));
                }
                records.push(r);
            }
            Event::Checkpoint { iteration } => tracing::debug!(iteration, "checkpoint written"),
        },
    );
    bar.finish_and_clear();
    let last = result.with_context(|| format!("training into {}", args.out.display()))?;
    let chart = args.out.join("correlation.png");
    write_correlation_chart(&chart, &names, &records)
        .with_context(|| format!("writing {}", chart.display()))?;
    println!(
        "trained {} iterations into {}",
        last.iteration,
        args.out.display()
    );
    println!(
        "pearson(latent k, factor k), train: {}",
        summarise(&names, &last.pearson_train)
    );
    println!(
        "pearson(latent k, factor k), eval:  {}",
        summarise(&names, &last.pearson_eval)
    );
    Ok(ExitCode::SUCCESS)
}

fn summarise(names: &[String], values: &[Option<f64>]) -> String {
    names
        .iter()
        .zip(values)
        .map(|(n, v)| match v {
            Some(v) => format!("{n}={v:.3}"),
            None => format!("{n}=constant"),
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn read_records(out: &std::path::Path) -> Vec<EvalRecord> {
    std::fs::read_to_string(out.join("metrics.jsonl"))
        .map(|text| {
            text.lines()
                .filter_map(|l| serde_json::from_str(l).ok())
                .collect()
        })
        .unwrap_or_default()
}

fn write_correlation_chart(
    path: &std::path::Path,
    names: &[String],
    records: &[EvalRecord],
) -> anyhow::Result<()> {
    let series: Vec<Series> = names
        .iter()
        .enumerate()
        .map(|(k, name)| Series {
            name: name.clone(),
            points: records
                .iter()
                .filter_map(|r| {
                    r.pearson_eval
                        .get(k)
                        .copied()
                        .flatten()
                        .map(|v| (r.iteration as f64, v))
                })
                .collect(),
        })
        .collect();
    let file = std::fs::File::create(path)?;
    line_chart(
        "eval pearson(latent k, factor k) vs iteration",
        &series,
        (-1.0, 1.0),
        std::io::BufWriter::new(file),
    )?;
    Ok(())
}
