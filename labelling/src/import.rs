//! `wsc import`: a folder of a user's own PNG or JPEG images, of any size, becomes a dataset.

use std::fs;
use std::path::{Path, PathBuf};

use image::imageops::FilterType;
use image::{DynamicImage, GenericImageView, RgbImage};
use wsc_envs::scene::IMAGE_SIZE;

use crate::label_set::{Factor, LabelSet};
use crate::LabellingError;

/// Images are scaled with a triangle filter, whose support widens with the scale: an antialiased
/// reduction, so a 4000-pixel photograph does not alias down to 48 pixels.
const FILTER: FilterType = FilterType::Triangle;
/// Largest side accepted, so a corrupt header cannot ask for gigabytes.
const MAX_SIDE: u32 = 20_000;

/// How a non-square image becomes square.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fit {
    /// Keep the centre square (loses the edges of the longer side).
    Crop,
    /// Pad the shorter side with black (keeps everything, shrinks it).
    Pad,
}

impl Fit {
    pub fn name(self) -> &'static str {
        match self {
            Fit::Crop => "crop",
            Fit::Pad => "pad",
        }
    }
}

#[derive(Debug, Clone)]
pub struct ImportConfig {
    pub images: PathBuf,
    /// The dataset folder; `train.npz` is written there.
    pub out: PathBuf,
    pub factors: Vec<Factor>,
    /// Indices into `factors`; all of them when empty.
    pub interest: Vec<usize>,
    pub fit: Fit,
    /// Convert every image to RGB even when the folder mixes channel counts (grey, RGBA, ...).
    pub convert_to_rgb: bool,
}

/// A file that was not imported, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Skipped {
    pub file: String,
    pub reason: String,
}

#[derive(Debug, Clone)]
pub struct ImportSummary {
    pub dataset: PathBuf,
    pub images: usize,
    pub skipped: Vec<Skipped>,
}

/// Parses `--factors "name:question,name:question"`. A question completes "In which image is ...?".
pub fn parse_factors(spec: &str) -> Result<Vec<Factor>, LabellingError> {
    let mut factors: Vec<Factor> = Vec::new();
    for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (name, question) = item.split_once(':').ok_or_else(|| {
            LabellingError::Input(format!(
                "--factors item {item:?} needs a name and a question: name:question, e.g. \
                 \"puck_x:the puck further right\""
            ))
        })?;
        let (name, question) = (name.trim(), question.trim());
        let name_ok = !name.is_empty()
            && name.len() <= 64
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !name_ok {
            return Err(LabellingError::Input(format!(
                "factor name {name:?}: use 1 to 64 letters, digits, '_' or '-'"
            )));
        }
        if question.is_empty() || question.chars().count() > 200 {
            return Err(LabellingError::Input(format!(
                "factor {name}: the question must be 1 to 200 characters"
            )));
        }
        if factors.iter().any(|f| f.name == name) {
            return Err(LabellingError::Input(format!(
                "factor {name} is named twice"
            )));
        }
        factors.push(Factor {
            name: name.into(),
            question: question.into(),
        });
    }
    if factors.is_empty() {
        return Err(LabellingError::Input(
            "--factors names no factor: give at least one name:question".into(),
        ));
    }
    Ok(factors)
}

/// Indices of `names` among `factors`.
pub fn parse_interest(names: &[String], factors: &[Factor]) -> Result<Vec<usize>, LabellingError> {
    names
        .iter()
        .map(|n| {
            factors.iter().position(|f| &f.name == n).ok_or_else(|| {
                LabellingError::Input(format!(
                    "--interest {n} is not one of the factors ({})",
                    factors
                        .iter()
                        .map(|f| f.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })
        })
        .collect()
}

fn is_image_name(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
}

/// Makes `image` square by `fit` and scales it to 48 x 48 RGB.
pub fn to_dataset_image(image: &DynamicImage, fit: Fit) -> RgbImage {
    let rgb = image.to_rgb8();
    let (w, h) = rgb.dimensions();
    let square = match fit {
        Fit::Crop => {
            let side = w.min(h);
            image::imageops::crop_imm(&rgb, (w - side) / 2, (h - side) / 2, side, side).to_image()
        }
        Fit::Pad => {
            let side = w.max(h);
            let mut canvas = RgbImage::new(side, side);
            image::imageops::replace(
                &mut canvas,
                &rgb,
                i64::from((side - w) / 2),
                i64::from((side - h) / 2),
            );
            canvas
        }
    };
    let target = IMAGE_SIZE as u32;
    if square.dimensions() == (target, target) {
        square
    } else {
        image::imageops::resize(&square, target, target, FILTER)
    }
}

/// Imports `config.images` into `config.out/train.npz`. Files that cannot be read are skipped and
/// named in the summary; a folder that yields fewer than two images, images of mixed channel counts
/// (unless `convert_to_rgb`), or an output folder that already holds a dataset are errors, and then
/// nothing is written. `progress` is called with (done, total).
pub fn import(
    config: &ImportConfig,
    mut progress: impl FnMut(usize, usize),
) -> Result<ImportSummary, LabellingError> {
    let dir = &config.images;
    let listing = fs::read_dir(dir).map_err(LabellingError::io(dir))?;
    let mut files = Vec::new();
    let mut skipped = Vec::new();
    for entry in listing {
        let path = entry.map_err(LabellingError::io(dir))?.path();
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if name.starts_with('.') || path.is_dir() {
            continue;
        }
        if is_image_name(&path) {
            files.push((name, path));
        } else {
            skipped.push(Skipped {
                file: name,
                reason: "not a .png, .jpg or .jpeg file".into(),
            });
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(LabellingError::Input(format!(
            "{} holds no PNG or JPEG images",
            dir.display()
        )));
    }
    let dataset = config.out.join("train.npz");
    if dataset.exists() {
        return Err(LabellingError::Input(format!(
            "{} already exists; its labels would be lost: choose another --out or remove it",
            dataset.display()
        )));
    }
    for &i in &config.interest {
        if i >= config.factors.len() {
            return Err(LabellingError::Input(format!(
                "interest index {i} is not a factor"
            )));
        }
    }

    let total = files.len();
    let mut decoded: Vec<(String, DynamicImage)> = Vec::with_capacity(total);
    for (done, (name, path)) in files.into_iter().enumerate() {
        match decode(&path) {
            Ok(image) => decoded.push((name, image)),
            Err(reason) => {
                tracing::warn!(file = %name, "skipped: {reason}");
                skipped.push(Skipped { file: name, reason });
            }
        }
        progress(done + 1, total);
    }
    if decoded.len() < 2 {
        return Err(LabellingError::Input(format!(
            "{} holds {} readable image(s); a dataset needs at least 2 to form pairs{}",
            dir.display(),
            decoded.len(),
            describe_skipped(&skipped)
        )));
    }
    if !config.convert_to_rgb {
        check_channels(&decoded)?;
    }

    let mut images = Vec::with_capacity(decoded.len() * crate::label_set::IMAGE_BYTES);
    let mut source_files = Vec::with_capacity(decoded.len());
    for (name, image) in &decoded {
        images.extend_from_slice(to_dataset_image(image, config.fit).as_raw());
        source_files.push(name.clone());
    }
    let interest = if config.interest.is_empty() {
        (0..config.factors.len()).collect()
    } else {
        config.interest.clone()
    };
    let set = LabelSet {
        images,
        factors: config.factors.clone(),
        interest,
        source_files,
        fit: config.fit.name().into(),
        rows: Vec::new(),
    };
    wsc_envs::dataset::prepare_output_dir(&config.out)?;
    set.write(&dataset)?;
    Ok(ImportSummary {
        dataset,
        images: set.image_count(),
        skipped,
    })
}

fn decode(path: &Path) -> Result<DynamicImage, String> {
    let reader = image::ImageReader::open(path)
        .map_err(|e| e.to_string())?
        .with_guessed_format()
        .map_err(|e| e.to_string())?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_SIDE);
    limits.max_image_height = Some(MAX_SIDE);
    let mut reader = reader;
    reader.limits(limits);
    let image = reader.decode().map_err(|e| e.to_string())?;
    let (w, h) = image.dimensions();
    if w == 0 || h == 0 {
        return Err("the image is empty".into());
    }
    Ok(image)
}

fn check_channels(decoded: &[(String, DynamicImage)]) -> Result<(), LabellingError> {
    let channels = |image: &DynamicImage| image.color().channel_count();
    let first = channels(&decoded[0].1);
    if let Some((name, image)) = decoded.iter().find(|(_, i)| channels(i) != first) {
        let with = |c: u8| {
            decoded
                .iter()
                .filter(|(_, i)| channels(i) == c)
                .take(3)
                .map(|(n, _)| n.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let other = channels(image);
        return Err(LabellingError::Input(format!(
            "the images mix channel counts: {first} ({}, ...) and {other} ({name}; {}, ...). Convert \
             them to one kind, or pass --convert-to-rgb to turn every image into RGB (alpha is dropped, \
             grey is repeated)",
            with(first),
            with(other)
        )));
    }
    Ok(())
}

fn describe_skipped(skipped: &[Skipped]) -> String {
    if skipped.is_empty() {
        return String::new();
    }
    let list: Vec<String> = skipped
        .iter()
        .take(5)
        .map(|s| format!("{} ({})", s.file, s.reason))
        .collect();
    format!("; skipped: {}", list.join("; "))
}
