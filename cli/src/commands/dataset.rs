//! `wsc dataset`: render a weakly-labelled dataset.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use wsc_envs::dataset::{self, DatasetConfig, Phase};
use wsc_envs::sampling::{HandPlacement, PuckSpacing};
use wsc_envs::{Family, Task};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task name (see `wsc envs`).
    #[arg(long)]
    env: String,
    /// Images in each of the train and eval sets [default: 2048 on Push tasks, else the paper's M, 512].
    #[arg(long)]
    images: Option<usize>,
    /// Rank pairs per set.
    #[arg(long, default_value_t = 4096)]
    pairs: usize,
    /// Probability of flipping each stored training label (simulated labeller error; eval stays clean).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// Seed for factor sampling, pairs and noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Push tasks: draw the hand independently of the pucks and pose each scene without physics, as the
    /// reference does (the hand may then pass through a puck in the image). The default on Push tasks;
    /// the flag is kept so that recorded commands still run.
    #[arg(long, conflicts_with = "hand_clear_of_pucks")]
    independent_hand: bool,
    /// Push tasks: keep the hand clear of the pucks and settle each scene with physics, so every image is
    /// physically possible (this makes hand and puck positions dependent).
    #[arg(long)]
    hand_clear_of_pucks: bool,
    /// Push tasks with two or more pucks: draw each training puck independently of the others, so pucks
    /// may interpenetrate in training images (posed without physics). Kept apart, their positions are
    /// dependent, which the rank-pairing model cannot represent; the eval set keeps them apart.
    #[arg(long)]
    overlapping_pucks: bool,
    /// Output folder (created if missing).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let task = Task::by_name(&args.env)?;
    let config = DatasetConfig {
        task,
        images: args.images.unwrap_or_else(|| task.default_images()),
        pairs: args.pairs,
        noise: args.noise,
        seed: args.seed,
        hand: if args.independent_hand {
            HandPlacement::Independent
        } else if args.hand_clear_of_pucks {
            if !matches!(task.family, Family::Push { .. }) {
                anyhow::bail!(
                    "--hand-clear-of-pucks applies to Push tasks only, not {}",
                    task.name
                );
            }
            HandPlacement::ClearOfPucks
        } else {
            HandPlacement::default_for(task)
        },
        train_pucks: if args.overlapping_pucks {
            PuckSpacing::MayOverlap
        } else {
            PuckSpacing::Apart
        },
    };
    config.validate()?;
    let bar = ProgressBar::new((2 * config.images) as u64).with_style(
        ProgressStyle::with_template(
            "{msg:>14} [{bar:40}] {pos}/{len} images ({per_sec}, eta {eta})",
        )
        .context("progress bar template")?
        .progress_chars("=> "),
    );
    bar.set_message(format!("{} train", task.name));
    let m = config.images as u64;
    // Without a terminal (CI logs, nohup) the bar is hidden, so progress goes to the log every 10%.
    let log_every = (2 * m / 10).max(1);
    let report = |done: u64| {
        bar.set_position(done);
        if bar.is_hidden() && done.is_multiple_of(log_every) {
            tracing::info!("rendered {done} of {} images", 2 * m);
        }
    };
    let summary = dataset::generate(&config, &args.out, |phase, done, _| match phase {
        Phase::Train => report(done as u64),
        Phase::Eval => {
            bar.set_message(format!("{} eval", task.name));
            report(m + done as u64);
        }
        Phase::Writing => bar.set_message("writing"),
    })
    .with_context(|| {
        format!(
            "generating the {} dataset in {}",
            task.name,
            args.out.display()
        )
    })?;
    bar.finish_and_clear();
    println!(
        "wrote {} and {} ({} images, {} pairs each; {} training labels flipped) and {}",
        summary.train.display(),
        summary.eval.display(),
        config.images,
        config.pairs,
        summary.flipped_labels,
        summary.preview.display()
    );
    println!(
        "largest settling correction of a factor: {:.4}",
        summary.max_correction
    );
    Ok(ExitCode::SUCCESS)
}
