//! `wsc disentangle`: learn the disentangled encoder from a weakly-labelled dataset.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use wsc_config::precision::PrecisionChoice;
use wsc_models::cpu::{Bf16Work, ResolvePrecision};
use wsc_models::disentangle::{
    self, DisentangleConfig, EvalRecord, Event, ImagesWithFactors, LearningRateDrops, RankLabels,
};
use wsc_models::rank_pairing::RankPairingConfig;

use wsc_plots::{ImageGrid, LegendCorner, LineFigure, Reference, RgbView, Series, Tile};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Dataset folder written by `wsc dataset` (train.npz and eval.npz) or by `wsc import` and
    /// `wsc label export` (train.npz only: the training images are then the evaluation set too).
    #[arg(long)]
    data: PathBuf,
    /// Output folder for the model, metrics and checkpoints.
    #[arg(long)]
    out: PathBuf,
    /// Training iterations in total (the paper trains 1e5).
    #[arg(long, default_value_t = 100_000)]
    iters: u64,
    /// Seed of the initial weights, the batches of pairs drawn and the generator's codes.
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
    /// Torch intra-op threads [default: OMP_NUM_THREADS when set, else all cores].
    #[arg(long)]
    threads: Option<i32>,
    /// Arithmetic of the convolutions and products: `auto` is bf16 where the CPU has native bf16 (AMX
    /// or AVX512-BF16; fp32 master weights, BatchNorm, losses and Adam, about half the fp32 iteration
    /// time there, bench/RESULTS.md) and fp32 elsewhere; `bf16` forces it (refused where oneDNN has no
    /// bf16 kernels, slower than fp32 where it is emulated); `f32` never uses it. The saved encoder is
    /// fp32 either way; each metrics.jsonl line records what ran.
    #[arg(long, default_value_t = PrecisionChoice::Auto, conflicts_with = "bf16")]
    precision: PrecisionChoice,
    /// Short for --precision bf16.
    #[arg(long)]
    bf16: bool,
    /// Adam learning rate of the generator and the encoder (the reference's `gen_lr` and `enc_lr`).
    /// A resumed run takes the rates given now, so a run can continue with others.
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// Adam learning rate of the discriminator (the reference's `dis_lr`). With about a thousand labelled
    /// pairs, 1e-4 makes it memorise them less and the encoder learns the hand better
    /// (results/representation.md, PushLights n=3); with tens of thousands keep 1e-3.
    #[arg(long, default_value_t = 1e-3)]
    dis_lr: f64,
    /// After each of these iterations (comma-separated), multiply every learning rate by
    /// --lr-drop-factor once more [default: the reference's constant rates]. results/representation.md
    /// has what drops after 8000 and 30000 do on Push n=1.
    #[arg(long, value_delimiter = ',')]
    lr_drop_after: Vec<u64>,
    /// The factor of each --lr-drop-after.
    #[arg(long, default_value_t = 0.1, requires = "lr_drop_after")]
    lr_drop_factor: f64,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    for (flag, rate) in [
        ("--lr", args.lr),
        ("--dis-lr", args.dis_lr),
        ("--lr-drop-factor", args.lr_drop_factor),
    ] {
        anyhow::ensure!(
            rate.is_finite() && rate > 0.0,
            "{flag} must be a positive number, got {rate}"
        );
    }
    // Before any data is read: a precision this CPU cannot run is one line and a non-zero exit.
    let (choice, setting) = if args.bf16 {
        (PrecisionChoice::Bf16, "--bf16")
    } else {
        (args.precision, "--precision bf16")
    };
    let precision = choice.resolve(Bf16Work::Convolutions, setting)?;
    let load = |name: &str| {
        let path = args.data.join(name);
        wsc_envs::dataset::load(&path).with_context(|| format!("reading {}", path.display()))
    };
    let train = load("train.npz")?;
    let eval = if args.data.join("eval.npz").exists() {
        load("eval.npz")?
    } else {
        tracing::info!(
            "{} has no eval.npz: evaluating on the training images",
            args.data.display()
        );
        train.clone()
    };
    // Imported images have no true factor values: their Pearson numbers are not available (an
    // eval.npz with true factors, rendered by `wsc dataset`, still gives eval Pearson numbers).
    let (train_has_factors, eval_has_factors) = (train.factors.is_some(), eval.factors.is_some());
    if !eval_has_factors {
        tracing::info!(
            "no true factor values: progress shows the pair agreement instead of Pearson numbers"
        );
    }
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
            precision,
            lr: args.lr,
            discriminator_lr: args.dis_lr,
            ..RankPairingConfig::default()
        },
        lr_drops: LearningRateDrops {
            after: args.lr_drop_after.clone(),
            factor: args.lr_drop_factor,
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
        lr = config.model.lr,
        dis_lr = config.model.discriminator_lr,
        lr_drops_after = ?config.lr_drops.after,
        "training the rank-pairing model"
    );
    let mut records: Vec<EvalRecord> = if args.resume {
        read_records(&args.out)
    } else {
        Vec::new()
    };
    let names = train.factor_names.clone();
    // When and at which iteration progress was last logged (a resumed run starts past 0).
    let mut logged: Option<(Instant, u64)> = None;
    let result = disentangle::train(
        &config,
        ImagesWithFactors {
            images: &train.images,
            factors: train.factors.as_deref(),
        },
        RankLabels {
            pairs: &train.pairs,
            labels: &train.labels,
            known: train.label_mask.as_deref(),
            labelled: &train.labelled,
        },
        ImagesWithFactors {
            images: &eval.images,
            factors: eval.factors.as_deref(),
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
                // Without a terminal (compose's log, CI, nohup) the bar is hidden, and evaluations
                // may be minutes apart, so progress goes to the log instead.
                let (since, from) = *logged.get_or_insert((Instant::now(), iteration));
                if bar.is_hidden() && since.elapsed() >= super::PROGRESS_LOG_EVERY {
                    let rate =
                        iteration.saturating_sub(from) as f64 / since.elapsed().as_secs_f64();
                    let left_s = args.iters.saturating_sub(iteration) as f64 / rate;
                    let left = if left_s < 120.0 {
                        format!("{left_s:.0} s")
                    } else {
                        format!("{:.0} min", left_s / 60.0)
                    };
                    tracing::info!(
                        "iteration {iteration} of {} ({rate:.2} it/s, about {left} left): \
                         D {:.3} E {:.3} G {:.3}",
                        args.iters,
                        losses.discriminator,
                        losses.encoder,
                        losses.generator
                    );
                    logged = Some((Instant::now(), iteration));
                }
            }
            Event::Evaluated(r) => {
                let mut summary = summarise(&names, &r.pearson_eval, eval_has_factors);
                if let Some(a) = r.mean_pair_agreement() {
                    summary.push_str(&format!(" pair_agreement={a:.4}"));
                }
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
    let traversal_png = args.out.join("traversals.png");
    write_traversals(&args.out, &traversal_png, &names)
        .with_context(|| format!("writing {}", traversal_png.display()))?;
    println!(
        "trained {} iterations into {}",
        last.iteration,
        args.out.display()
    );
    println!(
        "pearson(latent k, factor k), train: {}",
        summarise(&names, &last.pearson_train, train_has_factors)
    );
    println!(
        "pearson(latent k, factor k), eval:  {}",
        summarise(&names, &last.pearson_eval, eval_has_factors)
    );
    // What best/ holds, which after --resume may come from an earlier session of the run.
    let best_dir = args.out.join(disentangle::BEST);
    if let Ok(best) = disentangle::SavedMetrics::read(&best_dir) {
        if let Some(agreement) = best.mean_pair_agreement() {
            let eval: Vec<Option<f64>> = names
                .iter()
                .map(|n| best.pearson_eval.get(n).copied().flatten())
                .collect();
            println!(
                "best mean pair agreement {agreement:.4} at iteration {} (eval pearson {}) in {}",
                best.iteration,
                summarise(&names, &eval, eval_has_factors),
                best_dir.display()
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn summarise(names: &[String], values: &[Option<f64>], has_true_factors: bool) -> String {
    if !has_true_factors {
        return "n/a (no true factor values)".into();
    }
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

/// Base codes per latent in `traversals.png`, and images per sweep.
const TRAVERSAL_BASES: usize = 2;
const TRAVERSAL_STEPS: usize = 9;
/// Each 48x48 image is drawn this many times larger.
const TRAVERSAL_ZOOM: usize = 2;

/// `traversals.png`: the trained generator's images as one latent sweeps [-2, 2] (left to right) with
/// the others held at a base code; two rows per latent, labelled with its factor. A disentangled model
/// moves only that factor along a row.
fn write_traversals(
    out: &std::path::Path,
    path: &std::path::Path,
    names: &[String],
) -> anyhow::Result<()> {
    let (_, _vs, generator) = disentangle::load_generator(out)?;
    let steps = TRAVERSAL_STEPS;
    let images = wsc_models::rank_pairing::traversals(
        &generator,
        names.len() as i64,
        TRAVERSAL_BASES as i64,
        steps as i64,
        0,
    );
    let tiles = images
        .chunks_exact(48 * 48 * 3)
        .map(|pixels| Tile::new(RgbView::new(48, 48, pixels)))
        .collect();
    let mut grid = ImageGrid::new(tiles, steps, TRAVERSAL_ZOOM as u32);
    grid.title = Some("latent traversals: one latent swept, the others fixed".into());
    grid.row_labels = names
        .iter()
        .flat_map(|n| std::iter::repeat_n(format!("z of {n}"), TRAVERSAL_BASES))
        .collect();
    grid.column_labels = (0..steps)
        .map(|c| format!("{:+.1}", -2.0 + 4.0 * c as f64 / (steps - 1) as f64))
        .collect();
    wsc_plots::write_image_grid(&grid, path)?;
    Ok(())
}

/// `correlation.png`: per factor, Pearson's r between its latent and its true value on the evaluation
/// images, over the iterations of this session.
fn write_correlation_chart(
    path: &std::path::Path,
    names: &[String],
    records: &[EvalRecord],
) -> anyhow::Result<()> {
    let mut figure = LineFigure::new(
        "latent k against factor k (evaluation images)",
        "training iteration",
        "Pearson correlation",
    );
    figure.y_range = Some((-1.0, 1.0));
    figure.legend = LegendCorner::LowerRight;
    figure
        .references
        .push(Reference::new("no correlation", 0.0));
    figure.series = names
        .iter()
        .enumerate()
        .map(|(k, name)| {
            let points = records
                .iter()
                .filter_map(|r| {
                    let v = r.pearson_eval.get(k).copied().flatten()?;
                    Some((r.iteration as f64, v))
                })
                .collect();
            Series::new(name.clone(), points)
        })
        .collect();
    wsc_plots::write_line_figure(&figure, path)?;
    Ok(())
}
