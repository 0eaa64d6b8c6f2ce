//! `wsc vae`: train the observation beta-VAE on a dataset's training images.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use wsc_config::baselines::{BaselineVae, SceneFamily};
use wsc_config::device::DeviceChoice;
use wsc_envs::{Family, Task};
use wsc_models::rank_pairing::images_to_tensor;
use wsc_models::vae::{self, FactorPrediction, Likelihood, VaeConfig};

use wsc_plots::{ImageGrid, LineFigure, RgbView, Series, Tile};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Dataset folder written by `wsc dataset` (its train.npz images are used).
    #[arg(long)]
    data: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Epochs of --batches-per-epoch batches of 128 drawn with replacement (reference pretraining: 1000
    /// epochs of 100 batches).
    #[arg(long, default_value_t = 1000)]
    epochs: u64,
    #[arg(long, default_value_t = 100)]
    batches_per_epoch: u64,
    /// The method whose observation VAE this is: wsc (the policy's 256-d encoder), or a baseline whose
    /// VAE is also its goal space (her, rig, skewfit: their `[M.vae]` of --config, by default the paper's
    /// size for the task family with WSC's VAE's decoder and beta). skewfit-pred is skewfit's VAE with a
    /// head that predicts the dataset's labelled factors (weight `[skewfit-pred] weight`); it needs the
    /// true factor values in train.npz. The flags below override it.
    #[arg(long, default_value = "wsc")]
    method: wsc_config::method::Method,
    /// Run configuration file whose `[her]`, `[rig]` or `[skewfit]` section sets a baseline's VAE.
    #[arg(long)]
    config: Option<PathBuf>,
    /// KL weight [default: the method's; for wsc 30 on Pickup tasks, else 20].
    #[arg(long)]
    beta: Option<f64>,
    /// Latent size [default: the method's; for wsc 256].
    #[arg(long)]
    latents: Option<i64>,
    /// The decoder's distribution: bernoulli (binary cross-entropy summed over pixels) or gaussian
    /// (rlkit's unit-variance decoder: mean squared error per pixel, as its Skew-Fit examples train)
    /// [default: the method's; for wsc bernoulli].
    #[arg(long)]
    likelihood: Option<Likelihood>,
    /// Seed of the initial weights, the held-out split, the batches and the latent noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Torch intra-op threads [default: OMP_NUM_THREADS when set, else all cores].
    #[arg(long)]
    threads: Option<i32>,
    /// Where to train: auto (a CUDA GPU when libtorch sees one), cpu or cuda.
    #[arg(long, default_value_t = DeviceChoice::Auto)]
    device: DeviceChoice,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let path = args.data.join("train.npz");
    let data =
        wsc_envs::dataset::load(&path).with_context(|| format!("reading {}", path.display()))?;
    let task = task_name(&path);
    let run_config = wsc_config::RunConfig::load(args.config.as_deref())?;
    let defaults = method_defaults(args.method, &run_config, &task);
    let (prediction, targets) = if args.method.predicts_factors() {
        let (prediction, targets) = factor_targets(&data, run_config.skewfit_pred.weight, &path)?;
        (Some(prediction), Some(targets))
    } else {
        (None, None)
    };
    let beta = args.beta.unwrap_or(defaults.beta);
    let latents = args.latents.unwrap_or(i64::from(defaults.latents));
    let likelihood = args.likelihood.unwrap_or(defaults.likelihood);
    super::set_torch_threads(args.threads);
    let device = wsc_models::device::resolve(args.device, "--device")?;
    let config = VaeConfig {
        latents,
        likelihood,
        beta,
        epochs: args.epochs,
        batches_per_epoch: args.batches_per_epoch,
        seed: args.seed,
        prediction,
        ..Default::default()
    };
    tracing::info!(
        images = data.len(),
        beta,
        latents,
        likelihood = likelihood.name(),
        method = args.method.name(),
        epochs = args.epochs,
        batches_per_epoch = args.batches_per_epoch,
        "training the observation VAE"
    );
    let (_vs, vae, records) = vae::train(
        &config,
        &data.images,
        targets.as_deref(),
        device,
        &args.out,
        |r| {
            if r.epoch % 10 == 0 || r.epoch == 1 {
                tracing::info!(
                    epoch = r.epoch,
                    loss = format!("{:.4}", r.train_loss),
                    reconstruction = format!("{:.1}", r.train_reconstruction),
                    kl = format!("{:.3}", r.train_kl),
                    factor_mse = r.train_prediction.map(|p| format!("{p:.4}")),
                    test = format!("{:.4}", r.test_loss),
                    "epoch"
                );
            }
        },
    )
    .with_context(|| format!("training into {}", args.out.display()))?;

    // recon.png: 8 originals above their reconstructions.
    let shown = data.len().min(8);
    let originals = &data.images[..shown * 48 * 48 * 3];
    let x = images_to_tensor(originals, tch::Device::Cpu);
    let recon = vae::reconstruct(&vae, &x)
        .permute([0, 2, 3, 1])
        .flatten(0, -1)
        * 255.0;
    let recon: Vec<u8> = Vec::<f32>::try_from(&recon)
        .context("reading reconstructions")?
        .into_iter()
        .map(|v| v.round().clamp(0.0, 255.0) as u8)
        .collect();
    let tiles = originals
        .chunks_exact(48 * 48 * 3)
        .chain(recon.chunks_exact(48 * 48 * 3))
        .map(|pixels| Tile::new(RgbView::new(48, 48, pixels)))
        .collect();
    let mut grid = ImageGrid::new(tiles, shown, 2);
    grid.title = Some("beta-VAE reconstructions of training images".into());
    grid.row_labels = vec!["original".into(), "reconstruction".into()];
    let png = args.out.join("recon.png");
    wsc_plots::write_image_grid(&grid, &png)
        .with_context(|| format!("writing {}", png.display()))?;

    let curve = |name: &str, f: fn(&vae::EpochRecord) -> f64| {
        let points = records
            .iter()
            .map(|r| (r.epoch as f64, f(r)))
            .filter(|p| p.1.is_finite())
            .collect();
        Series::new(name, points)
    };
    let mut figure = LineFigure::new(
        format!("beta-VAE training (beta {beta})"),
        "epoch",
        "loss per image (reconstruction + beta x KL)",
    );
    figure.series = vec![
        curve("train", |r| r.train_loss),
        curve("test", |r| r.test_loss),
    ];
    let chart = args.out.join("loss.png");
    wsc_plots::write_line_figure(&figure, &chart)
        .with_context(|| format!("writing {}", chart.display()))?;
    let eval = load_eval(&args.data)?;
    let factors = eval
        .as_ref()
        .map(|eval| eval_correlations(&vae, eval, &args.out))
        .transpose()?;
    let head = match (&eval, &config.prediction) {
        (Some(eval), Some(prediction)) => Some(eval_head(&vae, prediction, eval, &args.out)?),
        _ => None,
    };
    let last = records.last().context("no epoch ran")?;
    println!(
        "trained {} epochs into {}: train loss {:.4} (reconstruction {:.1}, KL {:.2}), test loss {:.4}",
        last.epoch,
        args.out.display(),
        last.train_loss,
        last.train_reconstruction,
        last.train_kl,
        last.test_loss
    );
    if let (Some(mse), Some(p)) = (last.train_prediction, &config.prediction) {
        println!(
            "factor head ({}): mean squared error {mse:.4} on targets in [0, 1]",
            p.factors.join(", ")
        );
    }
    if let Some(head) = head {
        let shown: Vec<String> = head
            .iter()
            .map(|f| format!("{} {:.4} (Pearson {:.2})", f.factor, f.mse, f.pearson))
            .collect();
        println!(
            "factor head on the eval images (held out), mean squared error on the training targets' scale: {}",
            shown.join(", ")
        );
    }
    if let Some(factors) = factors {
        let shown: Vec<String> = factors
            .iter()
            .map(|f| format!("{} {:.2} (dim {})", f.factor, f.pearson, f.dimension))
            .collect();
        println!(
            "eval images, per factor the latent dimension most correlated with it (Pearson): {}",
            shown.join(", ")
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// One factor's most correlated latent dimension, in `factors.json`.
#[derive(Debug, serde::Serialize)]
struct FactorCorrelation {
    factor: String,
    dimension: usize,
    pearson: f64,
}

/// The dataset's eval images with their factor values, held out from training; `None` where the
/// dataset has no eval set or its images came without factor values.
fn load_eval(data: &std::path::Path) -> anyhow::Result<Option<wsc_envs::dataset::WeakDataset>> {
    let path = data.join("eval.npz");
    if !path.exists() {
        return Ok(None);
    }
    let eval =
        wsc_envs::dataset::load(&path).with_context(|| format!("reading {}", path.display()))?;
    Ok(eval.factors.is_some().then_some(eval))
}

/// Whether the VAE represents each true factor at all: on the eval images, the latent dimension
/// whose mean correlates most with the factor, written to `factors.json`. An entangled VAE spreads a
/// factor over dimensions, so this is a floor on what it knows, but a VAE that collapsed to the mean
/// image shows near zero for the object here whatever its loss says.
fn eval_correlations(
    vae: &vae::Vae,
    eval: &wsc_envs::dataset::WeakDataset,
    out: &std::path::Path,
) -> anyhow::Result<Vec<FactorCorrelation>> {
    let values = eval
        .factors
        .as_deref()
        .context("eval images without factor values")?;
    let x = images_to_tensor(&eval.images, tch::Device::Cpu);
    let means = vae::encode_means(vae, &x).flatten(0, -1);
    let latents = Vec::<f32>::try_from(&means).context("reading the eval encodings")?;
    let k = eval.factor_names.len();
    let best =
        wsc_models::metrics::most_correlated_dimensions(&latents, vae.latents as usize, values, k);
    let factors: Vec<FactorCorrelation> = eval
        .factor_names
        .iter()
        .zip(best)
        .map(|(name, (dimension, pearson))| FactorCorrelation {
            factor: name.clone(),
            dimension,
            pearson,
        })
        .collect();
    let json = out.join("factors.json");
    std::fs::write(&json, serde_json::to_string_pretty(&factors)?)
        .with_context(|| format!("writing {}", json.display()))?;
    Ok(factors)
}

/// One factor of SkewFit+pred's head on the eval images, in `head.json`.
#[derive(Debug, serde::Serialize)]
struct HeadError {
    factor: String,
    /// Mean squared error against (value - min) / (max - min), min and max over the training images.
    mse: f64,
    /// Pearson of the prediction with the true value.
    pearson: f64,
}

/// The factor head's error on images it never trained on (the training loss only shows how well it
/// fits its own targets), written to `head.json`.
fn eval_head(
    vae: &vae::Vae,
    prediction: &FactorPrediction,
    eval: &wsc_envs::dataset::WeakDataset,
    out: &std::path::Path,
) -> anyhow::Result<Vec<HeadError>> {
    let values = eval
        .factors
        .as_deref()
        .context("eval images without factor values")?;
    let k = eval.factor_count();
    let x = images_to_tensor(&eval.images, tch::Device::Cpu);
    let predicted = vae
        .predict_factors(&x)
        .context("the VAE has no factor head")?;
    let predicted = Vec::<f32>::try_from(&predicted.flatten(0, -1))
        .context("reading the head's predictions")?;
    let heads = prediction.factors.len();
    let errors = prediction
        .factors
        .iter()
        .zip(&prediction.ranges)
        .enumerate()
        .map(|(h, (name, &range))| {
            let j = eval
                .factor_names
                .iter()
                .position(|n| n == name)
                .with_context(|| format!("the eval images have no factor {name}"))?;
            let truth: Vec<f32> = values.iter().skip(j).step_by(k).copied().collect();
            let guess: Vec<f64> = predicted
                .iter()
                .skip(h)
                .step_by(heads)
                .map(|&v| f64::from(v))
                .collect();
            let mse = truth
                .iter()
                .zip(&guess)
                .map(|(&t, g)| (f64::from(vae::normalise(t, range)) - g).powi(2))
                .sum::<f64>()
                / truth.len().max(1) as f64;
            let truth: Vec<f64> = truth.into_iter().map(f64::from).collect();
            Ok(HeadError {
                factor: name.clone(),
                mse,
                pearson: wsc_models::metrics::pearson(&truth, &guess),
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let json = out.join("head.json");
    std::fs::write(&json, serde_json::to_string_pretty(&errors)?)
        .with_context(|| format!("writing {}", json.display()))?;
    Ok(errors)
}

/// SkewFit+pred's head and its targets: every labelled factor of the dataset, its true values
/// normalised over the training images.
fn factor_targets(
    data: &wsc_envs::dataset::WeakDataset,
    weight: f64,
    path: &std::path::Path,
) -> anyhow::Result<(FactorPrediction, Vec<f32>)> {
    let Some(values) = data.factors.as_deref() else {
        anyhow::bail!(
            "method skewfit-pred trains its VAE to predict the labelled factors' true values, and {} \
             has none (images imported without them); use a dataset from `wsc dataset`",
            path.display()
        );
    };
    let chosen: Vec<usize> = (0..data.factor_count())
        .filter(|&j| data.labelled[j])
        .collect();
    anyhow::ensure!(
        !chosen.is_empty(),
        "{}: no factor is labelled, so skewfit-pred's head has nothing to predict",
        path.display()
    );
    let (targets, ranges) = vae::normalised_targets(values, data.factor_count(), &chosen);
    let prediction = FactorPrediction {
        factors: chosen
            .iter()
            .map(|&j| data.factor_names[j].clone())
            .collect(),
        ranges,
        weight,
    };
    Ok((prediction, targets))
}

/// The VAE a method trains by default on a dataset of `task`: WSC's observation encoder, or the
/// baseline's own from its section of the run file (defaults per family when there is none).
/// SkewFit+pred's and SkewFit+DR's are SkewFit's.
fn method_defaults(
    method: wsc_config::method::Method,
    run: &wsc_config::RunConfig,
    task: &str,
) -> BaselineVae {
    use wsc_config::method::Method;
    let family = match Task::by_name(task).map(|t| t.family) {
        Ok(Family::Pickup) => SceneFamily::Pickup,
        Ok(Family::Door) => SceneFamily::Door,
        // A user's own images name no task; they get the Push settings.
        Ok(Family::Push { .. }) | Err(_) => SceneFamily::Push,
    };
    match method {
        Method::Wsc => BaselineVae {
            latents: 256,
            beta: if family == SceneFamily::Pickup {
                30.0
            } else {
                20.0
            },
            likelihood: Likelihood::Bernoulli,
        },
        Method::Her => run.her.vae.resolve(family),
        Method::Rig => run.rig.vae.resolve(family),
        Method::SkewFit | Method::SkewFitPred | Method::SkewFitDr => {
            run.skewfit.vae.resolve(family)
        }
    }
}

/// The task recorded in a dataset file, if any.
fn task_name(path: &std::path::Path) -> String {
    std::fs::File::open(path)
        .ok()
        .and_then(|f| wsc_envs::npz::read_npz(std::io::BufReader::new(f)).ok())
        .and_then(|mut a| a.remove("task"))
        .and_then(|a| match a.data {
            wsc_envs::npz::NpyData::Str(mut s) if !s.is_empty() => Some(s.remove(0)),
            _ => None,
        })
        .unwrap_or_default()
}
