//! `wsc import`: a folder of the user's own images becomes a dataset for `wsc label`.

use std::path::PathBuf;
use std::process::ExitCode;

use wsc_labelling::import::{self, Fit, ImportConfig};

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum FitArg {
    /// Keep the centre square.
    Crop,
    /// Pad the shorter side with black.
    Pad,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder of PNG or JPEG images, any size (sub-folders are not read).
    #[arg(long)]
    images: PathBuf,
    /// Dataset folder to create; train.npz is written there.
    #[arg(long)]
    out: PathBuf,
    /// The factors and what to ask for each: "name:question,..." where the question completes "In
    /// which image is ...?", e.g. "puck_x:the puck further right,door:the door more open".
    #[arg(long)]
    factors: String,
    /// The factors of interest (the goal space), by name, comma-separated; all of them by default.
    #[arg(long, value_delimiter = ',')]
    interest: Vec<String>,
    /// How a non-square image becomes square before it is scaled to 48 x 48.
    #[arg(long, value_enum, default_value_t = FitArg::Crop)]
    fit: FitArg,
    /// Turn every image into RGB even when the folder mixes grey, RGB and RGBA images.
    #[arg(long)]
    convert_to_rgb: bool,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let factors = import::parse_factors(&args.factors)?;
    let interest = import::parse_interest(&args.interest, &factors)?;
    let config = ImportConfig {
        images: args.images,
        out: args.out,
        factors,
        interest,
        fit: match args.fit {
            FitArg::Crop => Fit::Crop,
            FitArg::Pad => Fit::Pad,
        },
        convert_to_rgb: args.convert_to_rgb,
    };
    let mut last_report = std::time::Instant::now();
    let summary = import::import(&config, |done, total| {
        if last_report.elapsed().as_secs() >= 5 {
            eprintln!("import: {done} of {total} files read");
            last_report = std::time::Instant::now();
        }
    })?;
    for s in &summary.skipped {
        eprintln!("import: skipped {}: {}", s.file, s.reason);
    }
    println!(
        "imported {} images into {} ({} file(s) skipped); label them with: wsc label --data {}",
        summary.images,
        summary.dataset.display(),
        summary.skipped.len(),
        config.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
