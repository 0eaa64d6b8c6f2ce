//! Weakly-labelled datasets (DESIGN section 6): M training and M eval images rendered at feasible factor
//! samples, N rank pairs per set with labels `y_k = 1[f_k(s1) < f_k(s2)]` on the labelled factors, and
//! optional label noise on the training labels.
//!
//! Files are written under a temporary name and renamed when complete, so an interrupted run never
//! leaves a file that looks finished.

use std::fs;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::npz::{write_npz, NpyArray, NpyData};
use crate::sampling::{HandPlacement, PuckSpacing};
use crate::scene::IMAGE_SIZE;
use crate::task::Family;
use crate::{sampling, Env, EnvError, Task};

/// Largest `--images` accepted: 1M images are 6.9 GB in memory, beyond any use of this format.
pub const MAX_IMAGES: usize = 1_000_000;
/// Largest `--pairs` accepted.
pub const MAX_PAIRS: usize = 100_000_000;
/// Images shown in `preview.png` (a 4 x 4 grid).
pub const PREVIEW_COLUMNS: usize = 4;
pub const PREVIEW_ROWS: usize = 4;

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetConfig {
    pub task: &'static Task,
    /// M: images in each of the train and eval sets.
    pub images: usize,
    /// N: rank pairs in each set.
    pub pairs: usize,
    /// Probability with which each stored training label is flipped (eval labels stay clean).
    pub noise: f64,
    pub seed: u64,
    /// Push tasks: whether the hand is kept clear of the pucks or drawn independently.
    pub hand: HandPlacement,
    /// Push tasks with two or more pucks: whether the training set's pucks are kept apart or may
    /// overlap. The eval set's pucks are always apart, so its images (and the goals drawn from them)
    /// stay physically possible.
    pub train_pucks: PuckSpacing,
}

impl DatasetConfig {
    /// Checks the numbers before anything is rendered or written.
    pub fn validate(&self) -> Result<(), EnvError> {
        if self.images < 2 || self.images > MAX_IMAGES {
            return Err(EnvError::Dataset(format!(
                "--images {} is out of range: a set needs 2 to {MAX_IMAGES} images to form pairs",
                self.images
            )));
        }
        if self.pairs == 0 || self.pairs > MAX_PAIRS {
            return Err(EnvError::Dataset(format!(
                "--pairs {} is out of range: 1 to {MAX_PAIRS}",
                self.pairs
            )));
        }
        if !(0.0..=0.5).contains(&self.noise) || self.noise.is_nan() {
            return Err(EnvError::Dataset(format!(
                "--noise {} is out of range: a flip probability from 0 to 0.5 (above 0.5 labels invert)",
                self.noise
            )));
        }
        if self.hand == HandPlacement::Independent
            && !matches!(self.task.family, Family::Push { .. })
        {
            return Err(EnvError::Dataset(format!(
                "--independent-hand applies to Push tasks only, not {}",
                self.task.name
            )));
        }
        if self.train_pucks == PuckSpacing::MayOverlap {
            if !matches!(self.task.family, Family::Push { pucks } if pucks >= 2) {
                return Err(EnvError::Dataset(format!(
                    "--overlapping-pucks applies to Push tasks with two or more pucks, not {}",
                    self.task.name
                )));
            }
            if self.hand != HandPlacement::Independent {
                return Err(EnvError::Dataset(
                    "--overlapping-pucks poses scenes without physics, so it cannot be combined \
                     with --hand-clear-of-pucks"
                        .into(),
                ));
            }
        }
        Ok(())
    }
}

/// Images and their achieved factors.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageSet {
    /// M x 48 x 48 x 3.
    pub images: Vec<u8>,
    /// M x K, raw units.
    pub factors: Vec<f32>,
}

/// Rank pairs and their labels.
#[derive(Debug, Clone, PartialEq)]
pub struct RankPairs {
    /// N x 2 image indices, distinct within a pair.
    pub pairs: Vec<i64>,
    /// N x K; zero on unlabelled factors.
    pub labels: Vec<u8>,
}

/// Where the phases of a generation run are; for progress output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Train,
    Eval,
    Writing,
}

/// What a finished generation wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub train: PathBuf,
    pub eval: PathBuf,
    pub preview: PathBuf,
    pub flipped_labels: usize,
    /// Largest |commanded - achieved| over all factors and images (how much settling moved things).
    pub max_correction: f32,
}

// Independent random streams, so changing --pairs does not change the images.
const STREAM_TRAIN_IMAGES: u64 = 1;
const STREAM_EVAL_IMAGES: u64 = 2;
const STREAM_TRAIN_PAIRS: u64 = 3;
const STREAM_EVAL_PAIRS: u64 = 4;
const STREAM_NOISE: u64 = 5;

fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// Renders `count` images at factor samples: feasible ones settled by physics, or with an independent
/// hand or overlapping pucks posed exactly. `progress` is called with the number done.
pub fn render_set(
    env: &mut Env,
    count: usize,
    hand: HandPlacement,
    pucks: PuckSpacing,
    rng: &mut impl Rng,
    mut progress: impl FnMut(usize),
) -> Result<(ImageSet, f32), EnvError> {
    let task = env.task();
    let k = task.factors().len();
    let mut images = Vec::with_capacity(count * IMAGE_SIZE * IMAGE_SIZE * 3);
    let mut factors = Vec::with_capacity(count * k);
    let mut max_correction = 0f32;
    for i in 0..count {
        let commanded = sampling::sample_factors(task, rng, hand, pucks)?;
        let achieved = if hand == HandPlacement::Independent || pucks == PuckSpacing::MayOverlap {
            env.pose_factors(&commanded)?
        } else {
            env.set_factors(&commanded)?
        };
        for (c, a) in commanded.iter().zip(&achieved) {
            max_correction = max_correction.max((c - a).abs());
        }
        images.extend(env.render()?);
        factors.extend(achieved);
        progress(i + 1);
    }
    Ok((ImageSet { images, factors }, max_correction))
}

/// Draws `n` pairs of distinct images uniformly and labels them from the factors.
pub fn rank_pairs(
    factors: &[f32],
    k: usize,
    labelled: &[bool],
    n: usize,
    rng: &mut impl Rng,
) -> RankPairs {
    let m = factors.len() / k;
    let mut pairs = Vec::with_capacity(2 * n);
    let mut labels = Vec::with_capacity(n * k);
    for _ in 0..n {
        let a = rng.gen_range(0..m);
        let mut b = rng.gen_range(0..m - 1);
        if b >= a {
            b += 1;
        }
        pairs.extend([a as i64, b as i64]);
        for (j, &is_labelled) in labelled.iter().enumerate() {
            labels.push(u8::from(
                is_labelled && factors[a * k + j] < factors[b * k + j],
            ));
        }
    }
    RankPairs { pairs, labels }
}

/// Flips each labelled entry with probability `p`; returns how many were flipped.
pub fn flip_labels(labels: &mut [u8], labelled: &[bool], p: f64, rng: &mut impl Rng) -> usize {
    if p == 0.0 {
        return 0;
    }
    let k = labelled.len();
    let mut flipped = 0;
    for (i, label) in labels.iter_mut().enumerate() {
        if labelled[i % k] && rng.gen_bool(p) {
            *label = 1 - *label;
            flipped += 1;
        }
    }
    flipped
}

/// Generates the whole dataset into `out`: `train.npz`, `eval.npz`, `preview.png`.
pub fn generate(
    config: &DatasetConfig,
    out: &Path,
    mut progress: impl FnMut(Phase, usize, usize),
) -> Result<Summary, EnvError> {
    config.validate()?;
    prepare_output_dir(out)?;
    let task = config.task;
    let specs = task.factors();
    let k = specs.len();
    let labelled: Vec<bool> = specs.iter().map(|s| s.labelled).collect();
    let names: Vec<String> = specs.iter().map(|s| s.name.clone()).collect();

    let mut env = Env::new(task)?;
    let m = config.images;
    tracing::info!(task = task.name, images = m, pairs = config.pairs, noise = config.noise, out = %out.display(), "rendering dataset");
    let (train, train_correction) = render_set(
        &mut env,
        m,
        config.hand,
        config.train_pucks,
        &mut stream(config.seed, STREAM_TRAIN_IMAGES),
        |i| progress(Phase::Train, i, m),
    )?;
    let (eval, eval_correction) = render_set(
        &mut env,
        m,
        config.hand,
        PuckSpacing::Apart,
        &mut stream(config.seed, STREAM_EVAL_IMAGES),
        |i| progress(Phase::Eval, i, m),
    )?;
    progress(Phase::Writing, 0, 3);

    let mut train_pairs = rank_pairs(
        &train.factors,
        k,
        &labelled,
        config.pairs,
        &mut stream(config.seed, STREAM_TRAIN_PAIRS),
    );
    let eval_pairs = rank_pairs(
        &eval.factors,
        k,
        &labelled,
        config.pairs,
        &mut stream(config.seed, STREAM_EVAL_PAIRS),
    );
    let flipped = flip_labels(
        &mut train_pairs.labels,
        &labelled,
        config.noise,
        &mut stream(config.seed, STREAM_NOISE),
    );

    let meta = Meta {
        task,
        names: &names,
        labelled: &labelled,
        seed: config.seed,
        hand: config.hand,
    };
    let train_path = out.join("train.npz");
    write_set(
        &train_path,
        &meta,
        &train,
        &train_pairs,
        config.noise,
        config.train_pucks,
    )?;
    progress(Phase::Writing, 1, 3);
    let eval_path = out.join("eval.npz");
    write_set(
        &eval_path,
        &meta,
        &eval,
        &eval_pairs,
        0.0,
        PuckSpacing::Apart,
    )?;
    progress(Phase::Writing, 2, 3);
    let preview_path = out.join("preview.png");
    crate::preview::write_preview(
        &preview_path,
        &format!(
            "{}: the first training images and their factors",
            config.task.name
        ),
        &train.images,
        &train.factors,
        &specs,
        PREVIEW_COLUMNS,
        PREVIEW_ROWS,
    )?;
    progress(Phase::Writing, 3, 3);
    tracing::info!(
        flipped,
        max_correction = train_correction.max(eval_correction),
        "dataset written"
    );
    Ok(Summary {
        train: train_path,
        eval: eval_path,
        preview: preview_path,
        flipped_labels: flipped,
        max_correction: train_correction.max(eval_correction),
    })
}

struct Meta<'a> {
    task: &'static Task,
    names: &'a [String],
    labelled: &'a [bool],
    seed: u64,
    hand: HandPlacement,
}

fn write_set(
    path: &Path,
    meta: &Meta,
    set: &ImageSet,
    pairs: &RankPairs,
    noise: f64,
    pucks: PuckSpacing,
) -> Result<(), EnvError> {
    let k = meta.names.len();
    let m = set.factors.len() / k;
    let n = pairs.pairs.len() / 2;
    let interest: Vec<i64> = meta.task.interest().iter().map(|&i| i as i64).collect();
    let arrays = [
        (
            "images",
            NpyArray::new(
                vec![m, IMAGE_SIZE, IMAGE_SIZE, 3],
                NpyData::U8(set.images.clone()),
            ),
        ),
        (
            "factors",
            NpyArray::new(vec![m, k], NpyData::F32(set.factors.clone())),
        ),
        (
            "factor_names",
            NpyArray::new(vec![k], NpyData::Str(meta.names.to_vec())),
        ),
        (
            "pairs",
            NpyArray::new(vec![n, 2], NpyData::I64(pairs.pairs.clone())),
        ),
        (
            "labels",
            NpyArray::new(vec![n, k], NpyData::U8(pairs.labels.clone())),
        ),
        (
            "labelled",
            NpyArray::new(vec![k], NpyData::Bool(meta.labelled.to_vec())),
        ),
        (
            "interest",
            NpyArray::new(vec![interest.len()], NpyData::I64(interest)),
        ),
        (
            "task",
            NpyArray::new(vec![1], NpyData::Str(vec![meta.task.name.to_string()])),
        ),
        (
            "label_noise",
            NpyArray::new(vec![1], NpyData::F32(vec![noise as f32])),
        ),
        (
            "seed",
            NpyArray::new(vec![1], NpyData::I64(vec![meta.seed as i64])),
        ),
        (
            "hand_placement",
            NpyArray::new(vec![1], NpyData::Str(vec![meta.hand.name().to_string()])),
        ),
        (
            "puck_spacing",
            NpyArray::new(vec![1], NpyData::Str(vec![pucks.name().to_string()])),
        ),
    ];
    write_atomically(path, |w| {
        write_npz(w, &arrays)
            .map(|_| ())
            .map_err(std::io::Error::other)
    })
}

/// Creates `dir` if needed and proves it writable before hours of rendering are spent.
pub fn prepare_output_dir(dir: &Path) -> Result<(), EnvError> {
    fs::create_dir_all(dir).map_err(|e| EnvError::io(dir, e))?;
    let probe = dir.join(".wsc-write-test");
    fs::write(&probe, b"").map_err(|e| EnvError::io(dir, e))?;
    fs::remove_file(&probe).map_err(|e| EnvError::io(&probe, e))
}

/// Writes through `<path>.partial` and renames on success; on failure the partial file is removed.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<fs::File>) -> std::io::Result<()>,
) -> Result<(), EnvError> {
    let mut partial = path.as_os_str().to_owned();
    partial.push(".partial");
    let partial = PathBuf::from(partial);
    let result = (|| {
        let file = fs::File::create(&partial)?;
        let mut writer = BufWriter::new(file);
        write(&mut writer)?;
        let file = writer.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        fs::rename(&partial, path)
    })();
    result.map_err(|e| {
        let _ = fs::remove_file(&partial);
        EnvError::io(path, e)
    })
}

/// A weakly-labelled dataset read back from disk (ours, or a user's own in the same format).
#[derive(Debug, Clone, PartialEq)]
pub struct WeakDataset {
    /// M x 48 x 48 x 3 RGB.
    pub images: Vec<u8>,
    /// M x K, raw units; `None` for a user's own images, whose true factor values nobody knows.
    pub factors: Option<Vec<f32>>,
    pub factor_names: Vec<String>,
    /// Image index pairs (s1, s2).
    pub pairs: Vec<[usize; 2]>,
    /// N x K, 0 or 1; meaningful only where `labelled` (and `label_mask`, when there is one).
    pub labels: Vec<u8>,
    /// N x K: whether the label is known. False where a person answered "Same" or "Can't tell", which
    /// the rank-pairing loss takes as neither order (see `wsc_models::disentangle::LabelledPairs`).
    /// `None`: every label of a labelled factor is known.
    pub label_mask: Option<Vec<bool>>,
    pub labelled: Vec<bool>,
    pub interest: Vec<usize>,
}

impl WeakDataset {
    pub fn len(&self) -> usize {
        self.images.len() / (IMAGE_SIZE * IMAGE_SIZE * 3)
    }

    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }

    /// K.
    pub fn factor_count(&self) -> usize {
        self.labelled.len()
    }
}

/// Reads and checks a dataset file. Every problem is reported with the array it concerns and what was
/// expected, so a user converting their own data knows what to fix. `factor_names` is optional (names
/// default to `f0`, `f1`, ...), as are `factors` (absent for imported images) and `label_mask`; every
/// other array of the format is required.
pub fn load(path: &Path) -> Result<WeakDataset, EnvError> {
    use crate::npz::{read_npz, NpyData};
    let bad = |what: String| EnvError::Dataset(format!("{}: {what}", path.display()));
    let file = fs::File::open(path).map_err(|e| EnvError::io(path, e))?;
    let mut arrays = read_npz(std::io::BufReader::new(file)).map_err(|e| bad(e.to_string()))?;
    let mut take = |name: &str| {
        arrays
            .remove(name)
            .ok_or_else(|| bad(format!("array {name} is missing")))
    };
    let shape_error = |name: &str, expected: &str, a: &NpyArray| {
        bad(format!(
            "array {name} should be {expected}, found {} {:?}",
            a.dtype_name(),
            a.shape
        ))
    };

    // The error is worded before the array's data is moved out, so nothing large is copied.
    let images = take("images")?;
    let images_error = shape_error("images", "uint8 (M, 48, 48, 3) with M >= 2", &images);
    let m = images.shape.first().copied().unwrap_or(0);
    let images_shape_ok =
        images.shape.len() == 4 && images.shape[1..] == [IMAGE_SIZE, IMAGE_SIZE, 3] && m >= 2;
    let NpyData::U8(image_bytes) = images.data else {
        return Err(images_error);
    };
    if !images_shape_ok {
        return Err(images_error);
    }

    // K comes from `labelled`, which every dataset has; `factors`, when present, must agree with it.
    let labelled = take("labelled")?;
    let k = match &labelled.data {
        NpyData::Bool(_) if labelled.shape.len() == 1 && labelled.shape[0] > 0 => labelled.shape[0],
        _ => {
            return Err(shape_error(
                "labelled",
                "bool (K,), one flag per factor",
                &labelled,
            ))
        }
    };
    let factor_values = match take("factors").ok() {
        None => None,
        Some(factors) => {
            let factors_error = shape_error(
                "factors",
                &format!("float32 ({m}, {k}) to match images and labelled"),
                &factors,
            );
            let factors_shape_ok = factors.shape == [m, k];
            let NpyData::F32(values) = factors.data else {
                return Err(factors_error);
            };
            if !factors_shape_ok {
                return Err(factors_error);
            }
            if let Some(i) = values.iter().position(|v| !v.is_finite()) {
                return Err(bad(format!(
                    "array factors holds {} at image {}, factor {}",
                    values[i],
                    i / k,
                    i % k
                )));
            }
            Some(values)
        }
    };

    let NpyData::Bool(labelled_flags) = labelled.data else {
        unreachable!("the dtype was checked above")
    };

    let pairs = take("pairs")?;
    let pair_list = match &pairs.data {
        NpyData::I64(v) if pairs.shape.len() == 2 && pairs.shape[1] == 2 => v
            .chunks_exact(2)
            .enumerate()
            .map(|(i, p)| {
                let in_range = |x: i64| usize::try_from(x).ok().filter(|&x| x < m);
                match (in_range(p[0]), in_range(p[1])) {
                    (Some(a), Some(b)) if a != b => Ok([a, b]),
                    _ => Err(bad(format!(
                        "array pairs row {i} is {p:?}: needs two distinct image indices below {m}"
                    ))),
                }
            })
            .collect::<Result<Vec<_>, _>>()?,
        _ => return Err(shape_error("pairs", "integer (N, 2)", &pairs)),
    };
    let n = pair_list.len();

    let labels = take("labels")?;
    if labels.shape != [n, k] {
        return Err(shape_error(
            "labels",
            &format!("uint8 ({n}, {k}): one row per pair, one column per factor"),
            &labels,
        ));
    }
    let label_values: Vec<u8> = match &labels.data {
        NpyData::U8(v) => v.clone(),
        NpyData::Bool(v) => v.iter().map(|&b| u8::from(b)).collect(),
        _ => return Err(shape_error("labels", &format!("uint8 ({n}, {k})"), &labels)),
    };
    if let Some(i) = label_values.iter().position(|&l| l > 1) {
        return Err(bad(format!(
            "array labels holds {} at pair {}, factor {}; labels are 0 or 1",
            label_values[i],
            i / k,
            i % k
        )));
    }

    let label_mask = match take("label_mask").ok() {
        None => None,
        Some(a) => match a.data {
            NpyData::Bool(mask) if a.shape == [n, k] => Some(mask),
            _ => {
                return Err(bad(format!(
                    "array label_mask should be bool ({n}, {k}) like labels, found {:?}",
                    a.shape
                )))
            }
        },
    };

    let interest = take("interest")?;
    let interest_indices = match &interest.data {
        NpyData::I64(v) if interest.shape.len() == 1 && !v.is_empty() => v
            .iter()
            .map(|&i| usize::try_from(i).ok().filter(|&i| i < k))
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| bad(format!("array interest {v:?} names factors outside 0..{k}")))?,
        _ => {
            return Err(shape_error(
                "interest",
                "integer (|I|,) with at least one factor index",
                &interest,
            ))
        }
    };

    let factor_names = match take("factor_names") {
        Ok(a) => match a.data {
            NpyData::Str(names) if names.len() == k => names,
            _ => {
                return Err(bad(format!(
                    "array factor_names should hold {k} strings, found {:?}",
                    a.shape
                )))
            }
        },
        Err(_) => (0..k).map(|i| format!("f{i}")).collect(),
    };

    Ok(WeakDataset {
        images: image_bytes,
        factors: factor_values,
        factor_names,
        pairs: pair_list,
        labels: label_values,
        label_mask,
        labelled: labelled_flags,
        interest: interest_indices,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_follow_the_factor_order_and_skip_unlabelled_factors() {
        // Three images, two factors; only factor 0 is labelled.
        let factors = [0.1, 5.0, 0.3, 1.0, 0.2, 3.0];
        let labelled = [true, false];
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let p = rank_pairs(&factors, 2, &labelled, 500, &mut rng);
        for (i, pair) in p.pairs.chunks(2).enumerate() {
            let (a, b) = (pair[0] as usize, pair[1] as usize);
            assert_ne!(a, b);
            assert_eq!(p.labels[2 * i], u8::from(factors[2 * a] < factors[2 * b]));
            assert_eq!(p.labels[2 * i + 1], 0, "unlabelled factor carries no label");
        }
    }

    #[test]
    fn noise_flips_about_p_of_the_labelled_entries_only() {
        let labelled = [true, true, false];
        let mut labels = vec![0u8; 3 * 20_000];
        let flipped = flip_labels(
            &mut labels,
            &labelled,
            0.1,
            &mut ChaCha8Rng::seed_from_u64(1),
        );
        let rate = flipped as f64 / 40_000.0;
        assert!((rate - 0.1).abs() < 0.01, "flip rate {rate}");
        assert!(labels.chunks(3).all(|row| row[2] == 0));
        assert_eq!(labels.iter().map(|&l| l as usize).sum::<usize>(), flipped);
    }

    #[test]
    fn absurd_sizes_are_refused_before_any_work() {
        let task = Task::by_name("push1").unwrap();
        let ok = DatasetConfig {
            task,
            images: 16,
            pairs: 32,
            noise: 0.0,
            seed: 0,
            hand: HandPlacement::ClearOfPucks,
            train_pucks: PuckSpacing::Apart,
        };
        assert!(ok.validate().is_ok());
        assert!(DatasetConfig {
            hand: HandPlacement::Independent,
            ..ok.clone()
        }
        .validate()
        .is_ok());
        let overlapping = DatasetConfig {
            task: Task::by_name("push2").unwrap(),
            hand: HandPlacement::Independent,
            train_pucks: PuckSpacing::MayOverlap,
            ..ok.clone()
        };
        assert!(overlapping.validate().is_ok());
        for bad in [
            DatasetConfig {
                images: 0,
                ..ok.clone()
            },
            DatasetConfig {
                images: 1,
                ..ok.clone()
            },
            DatasetConfig {
                images: MAX_IMAGES + 1,
                ..ok.clone()
            },
            DatasetConfig {
                pairs: 0,
                ..ok.clone()
            },
            DatasetConfig {
                noise: 0.7,
                ..ok.clone()
            },
            DatasetConfig {
                noise: f64::NAN,
                ..ok.clone()
            },
            DatasetConfig {
                task: Task::by_name("door").unwrap(),
                hand: HandPlacement::Independent,
                ..ok.clone()
            },
            // One puck cannot overlap another; overlapping pucks cannot be settled by physics.
            DatasetConfig {
                task: Task::by_name("push1").unwrap(),
                ..overlapping.clone()
            },
            DatasetConfig {
                hand: HandPlacement::ClearOfPucks,
                ..overlapping.clone()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn failed_writes_leave_no_file_behind() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.npz");
        let err = write_atomically(&path, |w| {
            use std::io::Write;
            w.write_all(b"half")?;
            Err(std::io::Error::other("interrupted"))
        });
        assert!(err.is_err());
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
    }
}
