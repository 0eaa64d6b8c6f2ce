//! Training the rank-pairing model on a weakly-labelled dataset (`wsc disentangle`), with periodic
//! evaluation, checkpoints that resume exactly, and the outputs the RL phase needs.
//!
//! Each iteration draws 64 pairs uniformly, with replacement, from the dataset's fixed set of N labelled
//! pairs, so the model sees exactly the label budget `wsc dataset --pairs N` produced and nothing else.
//!
//! Files in the output folder:
//! * `model.json`: what the model is (kind, latent size, factor names, indices I, iterations trained);
//! * `encoder.safetensors`: the encoder's weights (PyTorch users can load them with `safetensors`);
//! * `z_range.json`: per-dimension min and max of the encoder mean over the training images;
//! * `metrics.json`: Pearson correlation of latent k with factor k, train and eval, at the end;
//! * `metrics.jsonl`: the same, with losses, speed and the pair agreement, every `eval_every` iterations;
//! * `best/`: `model.json`, `encoder.safetensors`, `z_range.json` and `metrics.json` of the evaluation
//!   with the highest mean pair agreement so far, a model choice that needs only the weak labels (the
//!   Pearson numbers need true factors): on Push n=1 the hand's correlation falls after about 10,000
//!   iterations, and the agreement with it (results/representation.md);
//! * `checkpoint/`: all three networks, their optimisers and the sampler state, every `checkpoint_every`
//!   and at the end ([`load_generator`] reads the generator from there).

use std::collections::BTreeMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

use crate::compute::Precision;
use crate::metrics::{diagonal_correlations, pair_agreement};
use crate::rank_pairing::{
    encode_means, images_to_tensor, Encoder, Generator, Losses, RankPairing, RankPairingConfig,
};

#[derive(Debug, thiserror::Error)]
pub enum DisentangleError {
    #[error("{0}")]
    Data(String),
    #[error("training became {what} at iteration {iteration} (discriminator {d}, encoder {e}, generator {g}); the last good checkpoint is {checkpoint}")]
    NonFinite {
        what: &'static str,
        iteration: u64,
        d: f64,
        e: f64,
        g: f64,
        checkpoint: String,
    },
    #[error("cannot resume: {0}")]
    Resume(String),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Torch {
        path: PathBuf,
        source: tch::TchError,
    },
    #[error("{path}: {source}")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error(transparent)]
    TensorBoard(#[from] wsc_tensorboard::TensorBoardError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DisentangleError + '_ {
    move |source| DisentangleError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn torch(path: &Path) -> impl FnOnce(tch::TchError) -> DisentangleError + '_ {
    move |source| DisentangleError::Torch {
        path: path.to_path_buf(),
        source,
    }
}

/// Images and what is known about them. Images are M x 48 x 48 x 3 uint8; factors M x K, `None` for
/// a user's own images (then every Pearson number is `None` and only the pair agreement measures the
/// encoder).
#[derive(Debug, Clone, Copy)]
pub struct ImagesWithFactors<'a> {
    pub images: &'a [u8],
    pub factors: Option<&'a [f32]>,
}

/// The weak supervision: pairs of image indices and their N x K labels, with the labelled factors.
#[derive(Debug, Clone, Copy)]
pub struct RankLabels<'a> {
    pub pairs: &'a [[usize; 2]],
    pub labels: &'a [u8],
    /// N x K: false where the label is unknown (a person answered "Same" or "Can't tell"); `None` when
    /// every label is known. See [`LabelledPairs`] for how an unknown label enters the loss.
    pub known: Option<&'a [bool]>,
    pub labelled: &'a [bool],
}

impl RankLabels<'_> {
    /// Indices of the labelled factors, in factor order.
    pub fn labelled_indices(&self) -> Vec<usize> {
        (0..self.labelled.len())
            .filter(|&i| self.labelled[i])
            .collect()
    }
}

/// The fixed labelled pairs as tensors, from which every iteration draws its batch.
///
/// A known label is 0 or 1. An unknown one ("Same" or "Can't tell" from a person) is 0.5: the
/// discriminator's logit is `o(x1) + o(x2) + sum_k (2 y_k - 1)(d_k(x1) - d_k(x2))`, so at 0.5 factor k's
/// term vanishes and the pair's logit is the mean of its logits under both orders. The pair still
/// trains the unconditional part (its images are real) and its other factors' terms, but says nothing
/// about the order on factor k. "Same" could be read as a tie; this model has no notion of closeness,
/// and an equal chance of either order is what 0.5 means.
#[derive(Debug)]
pub struct LabelledPairs<'a> {
    images: Tensor,
    pairs: &'a [[usize; 2]],
    /// N x (labelled factors), 0, 1 or (unknown) 0.5 as float.
    labels: Tensor,
}

/// Label value of an unknown label (see [`LabelledPairs`]).
pub const UNKNOWN_LABEL: f32 = 0.5;

impl<'a> LabelledPairs<'a> {
    /// `images` as [`images_to_tensor`] makes them, indexed by `labels.pairs`.
    pub fn new(images: &Tensor, labels: &RankLabels<'a>) -> Self {
        let k = labels.labelled.len();
        let labelled = labels.labelled_indices();
        let rows: Vec<f32> = labels
            .labels
            .chunks_exact(k)
            .enumerate()
            .flat_map(|(i, row)| {
                labelled.iter().map(move |&j| {
                    match labels.known.is_none_or(|known| known[i * k + j]) {
                        true => f32::from(row[j]),
                        false => UNKNOWN_LABEL,
                    }
                })
            })
            .collect();
        Self {
            images: images.shallow_clone(),
            pairs: labels.pairs,
            labels: Tensor::from_slice(&rows)
                .view([labels.pairs.len() as i64, labelled.len() as i64]),
        }
    }

    /// `batch` pairs drawn uniformly with replacement: (first images, second images, their labels).
    pub fn draw(&self, sampler: &mut ChaCha8Rng, batch: i64) -> (Tensor, Tensor, Tensor) {
        let picks: Vec<usize> = (0..batch)
            .map(|_| sampler.gen_range(0..self.pairs.len()))
            .collect();
        let side = |s: usize| -> Tensor {
            let idx: Vec<i64> = picks.iter().map(|&p| self.pairs[p][s] as i64).collect();
            self.images.index_select(0, &Tensor::from_slice(&idx))
        };
        let picked: Vec<i64> = picks.iter().map(|&p| p as i64).collect();
        let y = self.labels.index_select(0, &Tensor::from_slice(&picked));
        (side(0), side(1), y)
    }
}

/// How long and how to train.
#[derive(Debug, Clone, PartialEq)]
pub struct DisentangleConfig {
    /// Total iterations (reference: 1e5).
    pub iters: u64,
    pub seed: u64,
    /// Pearson evaluation and a metrics.jsonl line every this many iterations (reference: 1000).
    pub eval_every: u64,
    pub checkpoint_every: u64,
    pub factor_names: Vec<String>,
    pub interest: Vec<usize>,
    pub model: RankPairingConfig,
    /// Steps down of every learning rate part way through; none keeps the reference's constant
    /// rates.
    pub lr_drops: LearningRateDrops,
}

/// After each iteration in `after` (from the one after it on), every learning rate is multiplied by
/// `factor` once more.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LearningRateDrops {
    pub after: Vec<u64>,
    pub factor: f64,
}

impl LearningRateDrops {
    /// The factor on the configured learning rates at `iteration`.
    pub fn scale(&self, iteration: u64) -> f64 {
        let passed = self.after.iter().filter(|&&a| iteration > a).count();
        self.factor.powi(passed as i32)
    }
}

/// One evaluation record (a line of metrics.jsonl).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    pub iteration: u64,
    pub discriminator_loss: f64,
    pub encoder_loss: f64,
    pub generator_loss: f64,
    pub iterations_per_second: f64,
    /// Pearson(latent k, factor k) per factor; NaN (null in JSON) for constant factors.
    pub pearson_train: Vec<Option<f64>>,
    pub pearson_eval: Vec<Option<f64>>,
    /// Per factor, the fraction of the dataset's labelled pairs whose encoder means (of the training
    /// images) are ordered as their label says; null for unlabelled factors. Absent in runs from
    /// before it was recorded.
    #[serde(default)]
    pub pair_agreement: Vec<Option<f64>>,
    /// The arithmetic of the iterations since the last record (`auto` resolves per CPU, and a
    /// resumed run may differ from its first session). Absent in runs from before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub precision: Option<Precision>,
}

impl EvalRecord {
    /// The record as TensorBoard scalars, per-factor values tagged with the factor's name.
    pub fn scalars(&self, factor_names: &[String]) -> Vec<(String, f64)> {
        let mut v = vec![
            ("loss/discriminator".to_string(), self.discriminator_loss),
            ("loss/encoder".to_string(), self.encoder_loss),
            ("loss/generator".to_string(), self.generator_loss),
            (
                "speed/iterations_per_s".to_string(),
                self.iterations_per_second,
            ),
        ];
        let per_factor = [
            ("pearson_train", &self.pearson_train),
            ("pearson_eval", &self.pearson_eval),
            ("pair_agreement", &self.pair_agreement),
        ];
        for (what, values) in per_factor {
            for (name, value) in factor_names.iter().zip(values) {
                if let Some(x) = value {
                    v.push((format!("{what}/{name}"), *x));
                }
            }
        }
        v
    }

    /// Mean pair agreement over the labelled factors: what `best/` is chosen by.
    pub fn mean_pair_agreement(&self) -> Option<f64> {
        mean(self.pair_agreement.iter().flatten().copied())
    }
}

/// `metrics.json` of a trained model (the run's folder or `best/`): the evaluation it was written at,
/// each value under its factor's name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SavedMetrics {
    pub iteration: u64,
    pub pearson_train: BTreeMap<String, Option<f64>>,
    pub pearson_eval: BTreeMap<String, Option<f64>>,
    /// Absent in models from before it was recorded.
    #[serde(default)]
    pub pair_agreement: BTreeMap<String, Option<f64>>,
}

impl SavedMetrics {
    fn new(factor_names: &[String], record: &EvalRecord) -> Self {
        let named = |values: &[Option<f64>]| {
            factor_names
                .iter()
                .cloned()
                .zip(values.iter().copied())
                .collect()
        };
        Self {
            iteration: record.iteration,
            pearson_train: named(&record.pearson_train),
            pearson_eval: named(&record.pearson_eval),
            pair_agreement: named(&record.pair_agreement),
        }
    }

    /// `dir/metrics.json`.
    pub fn read(dir: &Path) -> Result<Self, DisentangleError> {
        let path = dir.join("metrics.json");
        let text = fs::read_to_string(&path).map_err(io(&path))?;
        serde_json::from_str(&text)
            .map_err(|e| DisentangleError::Data(format!("{}: {e}", path.display())))
    }

    /// Mean pair agreement over the labelled factors, as [`EvalRecord::mean_pair_agreement`].
    pub fn mean_pair_agreement(&self) -> Option<f64> {
        mean(self.pair_agreement.values().flatten().copied())
    }
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// What is reported while training runs.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Iteration { iteration: u64, losses: Losses },
    Evaluated(EvalRecord),
    Checkpoint { iteration: u64 },
}

/// `model.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelInfo {
    /// "rank_pairing".
    pub kind: String,
    pub latents: usize,
    pub factor_names: Vec<String>,
    pub interest: Vec<usize>,
    pub iterations: u64,
}

/// One dimension of `z_range.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatentRange {
    pub index: usize,
    pub factor: String,
    pub min: f32,
    pub max: f32,
    /// Whether this dimension is one of the factors of interest I (the goal space).
    pub interest: bool,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct CheckpointState {
    iteration: u64,
    seed: u64,
    sampler_word_pos: u128,
}

const CHECKPOINT: &str = "checkpoint";
/// Subfolder of the output with the model of the best mean pair agreement.
pub const BEST: &str = "best";

/// Trains, evaluating on `eval`; with `resume`, continues from `out/checkpoint`.
pub fn train(
    config: &DisentangleConfig,
    train: ImagesWithFactors,
    labels: RankLabels,
    eval: ImagesWithFactors,
    out: &Path,
    resume: bool,
    mut on_event: impl FnMut(Event),
) -> Result<EvalRecord, DisentangleError> {
    let k = labels.labelled.len();
    check_inputs(config, &train, &labels, &eval, k)?;
    fs::create_dir_all(out).map_err(io(out))?;
    let device = Device::Cpu;
    let labelled = labels.labelled_indices();
    tch::manual_seed(config.seed as i64);
    let mut model = RankPairing::new(k, &labelled, config.model.clone(), device);
    let train_images = images_to_tensor(train.images, device);
    let eval_images = images_to_tensor(eval.images, device);
    let pairs = LabelledPairs::new(&train_images, &labels);

    let mut sampler = ChaCha8Rng::seed_from_u64(config.seed);
    let mut start = 0;
    let checkpoint_dir = out.join(CHECKPOINT);
    if resume {
        let state = load_checkpoint(&mut model, &checkpoint_dir)?;
        if state.seed != config.seed {
            return Err(DisentangleError::Resume(format!(
                "the checkpoint was trained with --seed {}, not {}",
                state.seed, config.seed
            )));
        }
        sampler.set_word_pos(state.sampler_word_pos);
        start = state.iteration;
    }
    let best_dir = out.join(BEST);
    let mut best_agreement = if resume {
        SavedMetrics::read(&best_dir)
            .ok()
            .and_then(|m| m.mean_pair_agreement())
    } else {
        // A fresh run in a used folder must not keep the previous run's choice.
        let _ = fs::remove_dir_all(&best_dir);
        None
    };
    let jsonl_path = out.join("metrics.jsonl");
    let mut jsonl = fs::OpenOptions::new()
        .create(true)
        .append(resume)
        .write(true)
        .truncate(!resume)
        .open(&jsonl_path)
        .map_err(io(&jsonl_path))?;
    let tensorboard_dir = out.join("tensorboard");
    if !resume {
        // As for metrics.jsonl: a fresh run's curves must not continue a previous run's.
        let _ = fs::remove_dir_all(&tensorboard_dir);
    }
    let mut tensorboard = wsc_tensorboard::EventWriter::create(&tensorboard_dir)?;

    let batch = config.model.batch;
    let mut last = Losses {
        discriminator: f64::NAN,
        encoder: f64::NAN,
        generator: f64::NAN,
    };
    let mut window_start = (Instant::now(), start);
    let mut evaluation = None;
    for iteration in start + 1..=config.iters {
        // Torch's generator is reseeded per iteration, so a resumed run draws the same z as an
        // uninterrupted one.
        tch::manual_seed((config.seed.wrapping_mul(1_000_003) ^ iteration) as i64);
        let (x1, x2, y) = pairs.draw(&mut sampler, batch);
        model.scale_learning_rates(config.lr_drops.scale(iteration));
        let losses = model.train_step(&x1, &x2, &y);
        if !losses.all_finite() {
            let what = if [losses.discriminator, losses.encoder, losses.generator]
                .iter()
                .any(|v| v.is_nan())
            {
                "NaN"
            } else {
                "infinite"
            };
            return Err(DisentangleError::NonFinite {
                what,
                iteration,
                d: losses.discriminator,
                e: losses.encoder,
                g: losses.generator,
                checkpoint: checkpoint_dir.display().to_string(),
            });
        }
        last = losses;
        on_event(Event::Iteration { iteration, losses });
        if iteration % config.eval_every == 0 || iteration == config.iters {
            let (t0, i0) = window_start;
            let speed = (iteration - i0) as f64 / t0.elapsed().as_secs_f64().max(1e-9);
            let mut e = evaluate(
                &model.encoder,
                (&train_images, train.factors),
                (&eval_images, eval.factors),
                &labels,
                iteration,
                losses,
                speed,
            );
            e.record.precision = Some(config.model.precision);
            writeln!(
                jsonl,
                "{}",
                serde_json::to_string(&e.record).unwrap_or_default()
            )
            .map_err(io(&jsonl_path))?;
            let scalars = e.record.scalars(&config.factor_names);
            let scalars: Vec<(&str, f64)> = scalars.iter().map(|(t, v)| (t.as_str(), *v)).collect();
            tensorboard.add_scalars(
                iteration as i64,
                wsc_tensorboard::unix_time_now(),
                &scalars,
            )?;
            tensorboard.flush()?;
            if let Some(score) = e.record.mean_pair_agreement() {
                if best_agreement.is_none_or(|best| score > best) {
                    write_model_into(&best_dir, |dir| {
                        write_outputs(config, &model, &e, dir, iteration)
                    })?;
                    best_agreement = Some(score);
                }
            }
            on_event(Event::Evaluated(e.record.clone()));
            evaluation = Some(e);
            window_start = (Instant::now(), iteration);
        }
        if iteration % config.checkpoint_every == 0 || iteration == config.iters {
            // A checkpoint must be worth resuming from: weights that went NaN in the last update are not.
            if !model.weights_finite() {
                return Err(DisentangleError::NonFinite {
                    what: "non-finite in the weights",
                    iteration,
                    d: losses.discriminator,
                    e: losses.encoder,
                    g: losses.generator,
                    checkpoint: checkpoint_dir.display().to_string(),
                });
            }
            let state = CheckpointState {
                iteration,
                seed: config.seed,
                sampler_word_pos: sampler.get_word_pos(),
            };
            save_checkpoint(&model, &state, &checkpoint_dir)?;
            on_event(Event::Checkpoint { iteration });
        }
    }
    let evaluation = match evaluation {
        Some(e) => e,
        // Resumed at or past the requested budget: evaluate what the checkpoint holds.
        None => evaluate(
            &model.encoder,
            (&train_images, train.factors),
            (&eval_images, eval.factors),
            &labels,
            start,
            last,
            0.0,
        ),
    };
    // The last evaluation is of the final weights: the loop evaluates at `config.iters`.
    write_outputs(config, &model, &evaluation, out, start.max(config.iters))?;
    Ok(evaluation.record)
}

fn check_inputs(
    config: &DisentangleConfig,
    train: &ImagesWithFactors,
    labels: &RankLabels,
    eval: &ImagesWithFactors,
    k: usize,
) -> Result<(), DisentangleError> {
    let bad = |m: String| Err(DisentangleError::Data(m));
    if config.iters == 0 || config.eval_every == 0 || config.checkpoint_every == 0 {
        return bad(
            "--iters and the evaluation and checkpoint intervals must be at least 1".into(),
        );
    }
    if !labels.labelled.iter().any(|&l| l) {
        return bad("no factor is labelled: the rank-pairing model needs at least one".into());
    }
    if labels.pairs.is_empty() {
        return bad("the dataset has no labelled pairs".into());
    }
    for (name, set) in [("train", train), ("eval", eval)] {
        if set
            .factors
            .is_some_and(|f| f.len() * 48 * 48 * 3 != set.images.len() * k)
        {
            return bad(format!(
                "{name} set: images and factors disagree on the image count"
            ));
        }
    }
    if config.factor_names.len() != k || config.interest.iter().any(|&i| i >= k) {
        return bad(format!(
            "factor names or indices I do not match the {k} factors"
        ));
    }
    Ok(())
}

/// An evaluation of the encoder as it is at one iteration.
struct Evaluation {
    record: EvalRecord,
    /// Per latent dimension, the least and greatest encoder mean over the training images.
    train_range: Vec<(f32, f32)>,
}

/// Pearson numbers on both sets, the pair agreement on the training set's labelled pairs and the
/// training images' latent range.
fn evaluate(
    encoder: &Encoder,
    (train_images, train_factors): (&Tensor, Option<&[f32]>),
    (eval_images, eval_factors): (&Tensor, Option<&[f32]>),
    labels: &RankLabels,
    iteration: u64,
    losses: Losses,
    speed: f64,
) -> Evaluation {
    let k = labels.labelled.len();
    let latent_means = |images: &Tensor| {
        let means = encode_means(encoder, images)
            .to_kind(Kind::Float)
            .flatten(0, -1);
        Vec::<f32>::try_from(&means).unwrap_or_default()
    };
    let correlations = |means: &[f32], factors: Option<&[f32]>| match factors {
        Some(factors) => diagonal_correlations(means, factors, k)
            .into_iter()
            .map(|c| c.is_finite().then_some(c))
            .collect(),
        None => vec![None; k],
    };
    let train_means = latent_means(train_images);
    let mut train_range = vec![(f32::INFINITY, f32::NEG_INFINITY); k];
    for row in train_means.chunks_exact(k) {
        for ((lo, hi), &m) in train_range.iter_mut().zip(row) {
            (*lo, *hi) = (lo.min(m), hi.max(m));
        }
    }
    let record = EvalRecord {
        iteration,
        discriminator_loss: losses.discriminator,
        encoder_loss: losses.encoder,
        generator_loss: losses.generator,
        iterations_per_second: speed,
        pearson_train: correlations(&train_means, train_factors),
        pearson_eval: correlations(&latent_means(eval_images), eval_factors),
        pair_agreement: pair_agreement(
            &train_means,
            k,
            labels.pairs,
            labels.labels,
            labels.known,
            labels.labelled,
        ),
        precision: None,
    };
    Evaluation {
        record,
        train_range,
    }
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<(), DisentangleError> {
    let text = serde_json::to_string_pretty(value).map_err(|source| DisentangleError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    let partial = path.with_extension("json.partial");
    fs::write(&partial, text).map_err(io(&partial))?;
    fs::rename(&partial, path).map_err(io(path))
}

fn write_outputs(
    config: &DisentangleConfig,
    model: &RankPairing,
    evaluation: &Evaluation,
    out: &Path,
    iterations: u64,
) -> Result<(), DisentangleError> {
    let encoder_path = out.join("encoder.safetensors");
    model
        .encoder_vs
        .save(&encoder_path)
        .map_err(torch(&encoder_path))?;
    let k = config.factor_names.len();
    let ranges: Vec<LatentRange> = evaluation
        .train_range
        .iter()
        .enumerate()
        .map(|(i, &(min, max))| LatentRange {
            index: i,
            factor: config.factor_names[i].clone(),
            min,
            max,
            interest: config.interest.contains(&i),
        })
        .collect();
    write_json(
        &out.join("z_range.json"),
        &serde_json::json!({ "interest": config.interest, "dims": ranges }),
    )?;
    write_json(
        &out.join("metrics.json"),
        &SavedMetrics::new(&config.factor_names, &evaluation.record),
    )?;
    let info = ModelInfo {
        kind: "rank_pairing".into(),
        latents: k,
        factor_names: config.factor_names.clone(),
        interest: config.interest.clone(),
        iterations,
    };
    write_json(&out.join("model.json"), &info)
}

fn save_checkpoint(
    model: &RankPairing,
    state: &CheckpointState,
    dir: &Path,
) -> Result<(), DisentangleError> {
    write_model_into(dir, |partial| {
        for (name, vs, opt) in [
            ("generator", &model.generator_vs, &model.generator_opt),
            (
                "discriminator",
                &model.discriminator_vs,
                &model.discriminator_opt,
            ),
            ("encoder", &model.encoder_vs, &model.encoder_opt),
        ] {
            let p = partial.join(format!("{name}.safetensors"));
            vs.save(&p).map_err(torch(&p))?;
            let p = partial.join(format!("{name}.adam.safetensors"));
            opt.save(&p).map_err(torch(&p))?;
        }
        write_json(&partial.join("state.json"), state)
    })
}

/// Fills a folder next to `dir` with `write` and swaps it in, so a crash mid-write keeps the previous
/// contents of `dir`.
fn write_model_into(
    dir: &Path,
    write: impl FnOnce(&Path) -> Result<(), DisentangleError>,
) -> Result<(), DisentangleError> {
    let partial = dir.with_extension("partial");
    let _ = fs::remove_dir_all(&partial);
    fs::create_dir_all(&partial).map_err(io(&partial))?;
    write(&partial)?;
    let old = dir.with_extension("old");
    let _ = fs::remove_dir_all(&old);
    if dir.exists() {
        fs::rename(dir, &old).map_err(io(dir))?;
    }
    fs::rename(&partial, dir).map_err(io(dir))?;
    let _ = fs::remove_dir_all(&old);
    Ok(())
}

fn load_checkpoint(
    model: &mut RankPairing,
    dir: &Path,
) -> Result<CheckpointState, DisentangleError> {
    let state_path = dir.join("state.json");
    let text = fs::read_to_string(&state_path)
        .map_err(|e| DisentangleError::Resume(format!("{}: {e}", state_path.display())))?;
    let state: CheckpointState = serde_json::from_str(&text)
        .map_err(|e| DisentangleError::Resume(format!("{}: {e}", state_path.display())))?;
    let resume_err =
        |p: &Path, e: tch::TchError| DisentangleError::Resume(format!("{}: {e}", p.display()));
    for (name, vs, opt) in [
        (
            "generator",
            &mut model.generator_vs,
            &mut model.generator_opt,
        ),
        (
            "discriminator",
            &mut model.discriminator_vs,
            &mut model.discriminator_opt,
        ),
        ("encoder", &mut model.encoder_vs, &mut model.encoder_opt),
    ] {
        let p = dir.join(format!("{name}.safetensors"));
        vs.load(&p).map_err(|e| resume_err(&p, e))?;
        let p = dir.join(format!("{name}.adam.safetensors"));
        opt.load(&p).map_err(|e| resume_err(&p, e))?;
    }
    Ok(state)
}

/// Reads `z_range.json` of a `wsc disentangle` output folder.
pub fn load_z_range(dir: &Path) -> Result<Vec<LatentRange>, DisentangleError> {
    #[derive(Deserialize)]
    struct File {
        dims: Vec<LatentRange>,
    }
    let path = dir.join("z_range.json");
    let text = fs::read_to_string(&path).map_err(io(&path))?;
    let file: File =
        serde_json::from_str(&text).map_err(|source| DisentangleError::Json { path, source })?;
    Ok(file.dims)
}

/// Loads a trained encoder from a `wsc disentangle` output folder.
pub fn load_encoder(
    dir: &Path,
) -> Result<(ModelInfo, tch::nn::VarStore, Encoder), DisentangleError> {
    load_network(dir, &dir.join("encoder.safetensors"), Encoder::new)
}

/// Loads the generator of a `wsc disentangle` output folder from its latest checkpoint.
pub fn load_generator(
    dir: &Path,
) -> Result<(ModelInfo, tch::nn::VarStore, Generator), DisentangleError> {
    let weights = dir.join(CHECKPOINT).join("generator.safetensors");
    load_network(dir, &weights, Generator::new)
}

/// One fp32 network of the model in `dir`, built with the latent size `model.json` records.
fn load_network<N>(
    dir: &Path,
    weights: &Path,
    build: impl FnOnce(tch::nn::Path, i64, Precision) -> N,
) -> Result<(ModelInfo, tch::nn::VarStore, N), DisentangleError> {
    let info = load_info(dir)?;
    let mut vs = tch::nn::VarStore::new(Device::Cpu);
    let network = build(vs.root(), info.latents as i64, Precision::F32);
    vs.load(weights).map_err(torch(weights))?;
    Ok((info, vs, network))
}

fn load_info(dir: &Path) -> Result<ModelInfo, DisentangleError> {
    let info_path = dir.join("model.json");
    let text = fs::read_to_string(&info_path).map_err(io(&info_path))?;
    let info: ModelInfo = serde_json::from_str(&text).map_err(|source| DisentangleError::Json {
        path: info_path.clone(),
        source,
    })?;
    if info.kind != "rank_pairing" {
        return Err(DisentangleError::Data(format!(
            "{}: model kind {:?} is not a rank-pairing model",
            info_path.display(),
            info.kind
        )));
    }
    Ok(info)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_drop_multiplies_the_rates_again_after_its_iteration() {
        let drops = LearningRateDrops {
            after: vec![8000, 30000],
            factor: 0.1,
        };
        let scales: Vec<f64> = [1, 8000, 8001, 30000, 30001, 100_000]
            .map(|i| drops.scale(i))
            .to_vec();
        let expected = [1.0, 1.0, 0.1, 0.1, 0.01, 0.01];
        for (got, want) in scales.iter().zip(expected) {
            assert!((got - want).abs() < 1e-12, "{scales:?}");
        }
        assert_eq!(LearningRateDrops::default().scale(5), 1.0, "no drops");
    }
}
