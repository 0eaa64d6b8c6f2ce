//! `wsc label export`: the journal's standing answers become the dataset's pairs, labels and mask.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::journal::{self, Journal};
use crate::label_set::{LabelRow, LabelSet};
use crate::LabellingError;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExportSummary {
    pub dataset: PathBuf,
    /// Rows written: one per pair and person.
    pub rows: usize,
    /// Answers with an order (Left or Right): the known labels.
    pub ordered: usize,
    /// Same or Can't tell: unknown labels (mask false).
    pub unordered: usize,
    /// Rows whose every answer was Same or Can't tell, which carry no rank information and are left out
    /// (their answers stay in the journal).
    pub left_out: usize,
    pub labellers: usize,
}

/// One row per (pair, person), in the order the pairs were first answered.
pub fn rows_from_journal(journal: &Journal, factors: usize) -> Vec<LabelRow> {
    let mut rows: BTreeMap<(u64, String), LabelRow> = BTreeMap::new();
    let mut order: Vec<(u64, String)> = Vec::new();
    for a in journal.standing() {
        let key = (a.pair_index, a.labeller.clone());
        let row = rows.entry(key.clone()).or_insert_with(|| {
            order.push(key.clone());
            LabelRow {
                pair: a.pair,
                labeller: a.labeller.clone(),
                answers: vec![None; factors],
            }
        });
        row.answers[a.factor] = Some(a.answer);
    }
    order
        .into_iter()
        .filter_map(|key| rows.remove(&key))
        .collect()
}

/// Rewrites `dir/train.npz` with the answers in `dir`'s journal (atomically: the old file stands until
/// the new one is complete).
pub fn export(dir: &Path) -> Result<ExportSummary, LabellingError> {
    let dataset = dir.join("train.npz");
    let mut set = LabelSet::read(&dataset)?;
    let journal_path = dir.join(journal::FILE_NAME);
    if !journal_path.exists() {
        return Err(LabellingError::Input(format!(
            "{} does not exist: nobody has labelled this dataset yet (run wsc label)",
            journal_path.display()
        )));
    }
    let names: Vec<String> = set.factors.iter().map(|f| f.name.clone()).collect();
    let journal = Journal::open(&journal_path, &set.id(), &names)?;
    let all = rows_from_journal(&journal, names.len());
    let answered_rows = all.len();
    let (mut ordered, mut unordered) = (0, 0);
    let mut labellers = std::collections::BTreeSet::new();
    let rows: Vec<LabelRow> = all
        .into_iter()
        .filter(|row| {
            let known = row
                .answers
                .iter()
                .flatten()
                .filter(|a| a.rank_label().is_some())
                .count();
            known > 0
        })
        .collect();
    for row in &rows {
        labellers.insert(row.labeller.clone());
        for a in row.answers.iter().flatten() {
            match a.rank_label() {
                Some(_) => ordered += 1,
                None => unordered += 1,
            }
        }
    }
    let left_out = answered_rows - rows.len();
    set.rows = rows;
    set.write(&dataset)?;
    Ok(ExportSummary {
        dataset,
        rows: set.rows.len(),
        ordered,
        unordered,
        left_out,
        labellers: labellers.len(),
    })
}
