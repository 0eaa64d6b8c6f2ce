//! A dataset made by `wsc import`, as `wsc label` reads it and `wsc label export` rewrites it.
//!
//! It is a `train.npz` in the dataset format (README, "Dataset format") without `factors`, plus:
//!
//! | array | dtype, shape | meaning |
//! |---|---|---|
//! | `factor_questions` | str (K,) | what the page asks for factor k, completing "In which image is ...?" |
//! | `source_files` | str (M,) | the file each image came from, relative to the imported folder |
//! | `fit` | str (1,) | how images were made square: `crop` or `pad` |
//! | `label_mask` | bool (N, K) | whether `labels[i, k]` is known (false: Same, Can't tell or not asked) |
//! | `answers` | uint8 (N, K) | what was answered: 0 Left, 1 Right, 2 Same, 3 Can't tell, 255 not asked |
//! | `labellers` | str (N,) | who answered row i |
//!
//! Every factor is labelled. Before the first export there are no pairs (N = 0).

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;

use sha2::{Digest, Sha256};
use wsc_envs::dataset::write_atomically;
use wsc_envs::npz::{read_npz, write_npz, NpyArray, NpyData};
use wsc_envs::scene::IMAGE_SIZE;

use crate::answer::{Answer, NOT_ASKED};
use crate::LabellingError;

/// Bytes of one 48 x 48 RGB image.
pub const IMAGE_BYTES: usize = IMAGE_SIZE * IMAGE_SIZE * 3;
/// `task` of an imported dataset.
pub const IMPORTED_TASK: &str = "imported";

/// A factor the user cares about and the question that asks for it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Factor {
    pub name: String,
    /// Completes "In which image is ...?", e.g. "the puck further left".
    pub question: String,
}

/// One exported row: a pair shown to one person and their answer per factor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabelRow {
    pub pair: [usize; 2],
    pub labeller: String,
    /// Per factor; `None` where this person was not asked.
    pub answers: Vec<Option<Answer>>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct LabelSet {
    /// M x 48 x 48 x 3 RGB.
    pub images: Vec<u8>,
    pub factors: Vec<Factor>,
    /// Indices of the factors of interest (the goal space).
    pub interest: Vec<usize>,
    pub source_files: Vec<String>,
    pub fit: String,
    pub rows: Vec<LabelRow>,
}

impl LabelSet {
    pub fn image_count(&self) -> usize {
        self.images.len() / IMAGE_BYTES
    }

    pub fn image(&self, i: usize) -> &[u8] {
        &self.images[i * IMAGE_BYTES..(i + 1) * IMAGE_BYTES]
    }

    /// Names this dataset's images and factors, so that a journal can be matched to the dataset it
    /// was written for (the first 16 hex digits of a SHA-256).
    pub fn id(&self) -> String {
        let mut hash = Sha256::new();
        hash.update(&self.images);
        for f in &self.factors {
            hash.update(f.name.as_bytes());
            hash.update([0]);
        }
        let digest = hash.finalize();
        digest[..8].iter().map(|b| format!("{b:02x}")).collect()
    }

    /// Writes `path` atomically (a `.partial` file renamed when complete).
    pub fn write(&self, path: &Path) -> Result<(), LabellingError> {
        let m = self.image_count();
        let k = self.factors.len();
        let n = self.rows.len();
        let mut labels = Vec::with_capacity(n * k);
        let mut mask = Vec::with_capacity(n * k);
        let mut answers = Vec::with_capacity(n * k);
        for row in &self.rows {
            for a in &row.answers {
                let label = a.and_then(Answer::rank_label);
                labels.push(label.unwrap_or(0));
                mask.push(label.is_some());
                answers.push(a.map_or(NOT_ASKED, Answer::code));
            }
        }
        let pairs: Vec<i64> = self
            .rows
            .iter()
            .flat_map(|r| r.pair.map(|i| i as i64))
            .collect();
        let strings = |v: Vec<String>| NpyArray::new(vec![v.len()], NpyData::Str(v));
        let arrays = [
            (
                "images",
                NpyArray::new(
                    vec![m, IMAGE_SIZE, IMAGE_SIZE, 3],
                    NpyData::U8(self.images.clone()),
                ),
            ),
            (
                "factor_names",
                strings(self.factors.iter().map(|f| f.name.clone()).collect()),
            ),
            (
                "factor_questions",
                strings(self.factors.iter().map(|f| f.question.clone()).collect()),
            ),
            (
                "labelled",
                NpyArray::new(vec![k], NpyData::Bool(vec![true; k])),
            ),
            (
                "interest",
                NpyArray::new(
                    vec![self.interest.len()],
                    NpyData::I64(self.interest.iter().map(|&i| i as i64).collect()),
                ),
            ),
            ("pairs", NpyArray::new(vec![n, 2], NpyData::I64(pairs))),
            ("labels", NpyArray::new(vec![n, k], NpyData::U8(labels))),
            ("label_mask", NpyArray::new(vec![n, k], NpyData::Bool(mask))),
            ("answers", NpyArray::new(vec![n, k], NpyData::U8(answers))),
            (
                "labellers",
                strings(self.rows.iter().map(|r| r.labeller.clone()).collect()),
            ),
            ("source_files", strings(self.source_files.clone())),
            ("task", strings(vec![IMPORTED_TASK.into()])),
            ("fit", strings(vec![self.fit.clone()])),
        ];
        write_atomically(path, |w| {
            write_npz(w, &arrays)
                .map(|_| ())
                .map_err(std::io::Error::other)
        })?;
        Ok(())
    }

    /// Reads a dataset written by [`LabelSet::write`], checking what the page relies on.
    pub fn read(path: &Path) -> Result<Self, LabellingError> {
        let bad = |what: String| LabellingError::Input(format!("{}: {what}", path.display()));
        let file = fs::File::open(path).map_err(LabellingError::io(path))?;
        let mut arrays: BTreeMap<String, NpyArray> =
            read_npz(std::io::BufReader::new(file)).map_err(|e| bad(e.to_string()))?;
        let mut take = |name: &str| {
            arrays.remove(name).ok_or_else(|| {
                bad(format!(
                    "array {name} is missing: is this a dataset made by `wsc import`?"
                ))
            })
        };
        let strings = |a: NpyArray, name: &str| match a.data {
            NpyData::Str(v) => Ok(v),
            _ => Err(bad(format!("array {name} should hold strings"))),
        };
        let images = take("images")?;
        let m = images.shape.first().copied().unwrap_or(0);
        let NpyData::U8(images) = images.data else {
            return Err(bad("array images should be uint8 (M, 48, 48, 3)".into()));
        };
        if images.len() != m * IMAGE_BYTES || m < 2 {
            return Err(bad(
                "array images should be uint8 (M, 48, 48, 3), M >= 2".into()
            ));
        }
        let names = strings(take("factor_names")?, "factor_names")?;
        let questions = strings(take("factor_questions")?, "factor_questions")?;
        let k = names.len();
        if questions.len() != k || k == 0 {
            return Err(bad(format!(
                "{} factor names but {} questions",
                k,
                questions.len()
            )));
        }
        let source_files = strings(take("source_files")?, "source_files")?;
        if source_files.len() != m {
            return Err(bad(format!(
                "{} source file names for {m} images",
                source_files.len()
            )));
        }
        let interest = match take("interest")?.data {
            NpyData::I64(v) => v
                .iter()
                .map(|&i| usize::try_from(i).ok().filter(|&i| i < k))
                .collect::<Option<Vec<_>>>()
                .ok_or_else(|| bad(format!("interest {v:?} names factors outside 0..{k}")))?,
            _ => return Err(bad("array interest should be int64".into())),
        };
        let fit = strings(take("fit")?, "fit")?
            .into_iter()
            .next()
            .unwrap_or_default();
        let pairs = match take("pairs")?.data {
            NpyData::I64(v) => v,
            _ => return Err(bad("array pairs should be int64 (N, 2)".into())),
        };
        let n = pairs.len() / 2;
        let answers = match take("answers")?.data {
            NpyData::U8(v) if v.len() == n * k => v,
            _ => return Err(bad(format!("array answers should be uint8 ({n}, {k})"))),
        };
        let labellers = strings(take("labellers")?, "labellers")?;
        if labellers.len() != n {
            return Err(bad(format!("{} labellers for {n} rows", labellers.len())));
        }
        let mut rows = Vec::with_capacity(n);
        for (i, pair) in pairs.chunks_exact(2).enumerate() {
            let index = |x: i64| usize::try_from(x).ok().filter(|&x| x < m);
            let (Some(a), Some(b)) = (index(pair[0]), index(pair[1])) else {
                return Err(bad(format!("pairs row {i} is {pair:?}: outside 0..{m}")));
            };
            let row_answers = answers[i * k..(i + 1) * k]
                .iter()
                .map(|&c| match c {
                    NOT_ASKED => Ok(None),
                    c => Answer::from_code(c)
                        .map(Some)
                        .ok_or_else(|| bad(format!("answers row {i} holds code {c}"))),
                })
                .collect::<Result<Vec<_>, _>>()?;
            rows.push(LabelRow {
                pair: [a, b],
                labeller: labellers[i].clone(),
                answers: row_answers,
            });
        }
        Ok(Self {
            images,
            factors: names
                .into_iter()
                .zip(questions)
                .map(|(name, question)| Factor { name, question })
                .collect(),
            interest,
            source_files,
            fit,
            rows,
        })
    }
}
