//! The answer journal: one JSON record per line, appended and synced before the page is told the
//! answer is stored, so a crash, a killed server or a closed tab loses nothing already answered.
//!
//! The first record names the dataset (its [`LabelSet::id`](crate::label_set::LabelSet::id)) and its
//! factors, so a journal is never applied to another dataset. An undo is a record too, retracting an
//! earlier answer; nothing is ever rewritten. A last line cut short by a crash is dropped (and the file
//! trimmed to the last whole record) with a warning; damage anywhere else is an error, since guessing
//! could lose answers.

use std::fs::{self, File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::answer::Answer;
use crate::LabellingError;

/// Version of the record layout.
pub const FORMAT: u32 = 1;
/// Journal file name inside a dataset folder.
pub const FILE_NAME: &str = "labels.journal";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Record {
    Header {
        format: u32,
        dataset: String,
        factors: Vec<String>,
    },
    Answer(AnswerRecord),
    Undo {
        /// The retracted answer's `id`.
        id: u64,
        labeller: String,
        at_ms: u64,
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnswerRecord {
    /// Sequence number of this answer in the journal, from 0.
    pub id: u64,
    pub labeller: String,
    /// Index of the pair in the schedule's sequence.
    pub pair_index: u64,
    /// Image indices (left, right).
    pub pair: [usize; 2],
    pub factor: usize,
    pub answer: Answer,
    pub at_ms: u64,
}

#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: File,
    /// Every answer record in order, retracted ones included.
    answers: Vec<AnswerRecord>,
    /// Per answer (by id): whether it was retracted.
    retracted: Vec<bool>,
}

impl Journal {
    /// Opens the journal at `path` for dataset `dataset` with these factor names, creating it if it
    /// does not exist.
    pub fn open(path: &Path, dataset: &str, factors: &[String]) -> Result<Self, LabellingError> {
        let bad = |reason: String| LabellingError::Journal {
            path: path.to_path_buf(),
            reason,
        };
        // An empty file is what a crash between creating the journal and writing its header leaves.
        let empty = fs::metadata(path).is_ok_and(|m| m.len() == 0);
        if !path.exists() || empty {
            let header = Record::Header {
                format: FORMAT,
                dataset: dataset.into(),
                factors: factors.to_vec(),
            };
            let mut file = OpenOptions::new()
                .create_new(!empty)
                .append(true)
                .open(path)
                .map_err(LabellingError::io(path))?;
            write_record(&mut file, &header).map_err(LabellingError::io(path))?;
            sync_dir(path);
            return Ok(Self {
                path: path.to_path_buf(),
                file,
                answers: Vec::new(),
                retracted: Vec::new(),
            });
        }

        let reader = BufReader::new(File::open(path).map_err(LabellingError::io(path))?);
        let mut records = Vec::new();
        let mut good_bytes = 0u64;
        let mut torn_tail = false;
        let mut lines = reader.split(b'\n').peekable();
        let mut line_number = 0;
        while let Some(line) = lines.next() {
            line_number += 1;
            let line = line.map_err(LabellingError::io(path))?;
            let last = lines.peek().is_none();
            match serde_json::from_slice::<Record>(&line) {
                Ok(record) => {
                    records.push(record);
                    good_bytes += line.len() as u64 + 1;
                }
                Err(_) if last => torn_tail = !line.is_empty(),
                Err(e) => {
                    return Err(bad(format!(
                    "line {line_number} is not a journal record ({e}); the journal is damaged and \
                         is left as it is"
                )))
                }
            }
        }
        let mut records = records.into_iter();
        match records.next() {
            Some(Record::Header {
                format,
                dataset: d,
                factors: f,
            }) => {
                if format != FORMAT {
                    return Err(bad(format!(
                        "journal format {format}; this wsc reads format {FORMAT}"
                    )));
                }
                if d != dataset || f != factors {
                    return Err(bad(format!(
                        "this journal belongs to dataset {d} (factors {}), not to this one ({dataset}, \
                         factors {}); keep it with its own dataset",
                        f.join(", "),
                        factors.join(", ")
                    )));
                }
            }
            _ => return Err(bad("the first record is not a journal header".into())),
        }
        let mut journal_answers: Vec<AnswerRecord> = Vec::new();
        let mut retracted: Vec<bool> = Vec::new();
        for record in records {
            match record {
                Record::Answer(a) => {
                    if a.id != journal_answers.len() as u64 || a.factor >= factors.len() {
                        return Err(bad(format!("answer record {} is out of sequence", a.id)));
                    }
                    journal_answers.push(a);
                    retracted.push(false);
                }
                Record::Undo { id, .. } => match retracted.get_mut(id as usize) {
                    Some(r) => *r = true,
                    None => {
                        return Err(bad(format!(
                            "an undo names answer {id}, which is not there"
                        )))
                    }
                },
                Record::Header { .. } => return Err(bad("a second header".into())),
            }
        }
        let file = OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(LabellingError::io(path))?;
        if torn_tail {
            tracing::warn!(
                journal = %path.display(),
                "the last record was cut short (a crash while writing it); it is dropped"
            );
            file.set_len(good_bytes).map_err(LabellingError::io(path))?;
            file.sync_all().map_err(LabellingError::io(path))?;
        }
        Ok(Self {
            path: path.to_path_buf(),
            file,
            answers: journal_answers,
            retracted,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Every answer that stands (not retracted), in the order given.
    pub fn standing(&self) -> impl Iterator<Item = &AnswerRecord> {
        self.answers
            .iter()
            .zip(&self.retracted)
            .filter(|(_, &r)| !r)
            .map(|(a, _)| a)
    }

    /// The id the next answer gets.
    pub fn next_id(&self) -> u64 {
        self.answers.len() as u64
    }

    /// Appends an answer and syncs it to disk before returning.
    pub fn record_answer(&mut self, answer: AnswerRecord) -> Result<(), LabellingError> {
        debug_assert_eq!(answer.id, self.next_id());
        write_record(&mut self.file, &Record::Answer(answer.clone()))
            .map_err(LabellingError::io(&self.path))?;
        self.answers.push(answer);
        self.retracted.push(false);
        Ok(())
    }

    /// Retracts `labeller`'s latest standing answer, returning it; `None` if they have none.
    pub fn undo_last(
        &mut self,
        labeller: &str,
        at_ms: u64,
    ) -> Result<Option<AnswerRecord>, LabellingError> {
        let Some(i) = (0..self.answers.len())
            .rev()
            .find(|&i| !self.retracted[i] && self.answers[i].labeller == labeller)
        else {
            return Ok(None);
        };
        let record = Record::Undo {
            id: i as u64,
            labeller: labeller.into(),
            at_ms,
        };
        write_record(&mut self.file, &record).map_err(LabellingError::io(&self.path))?;
        self.retracted[i] = true;
        Ok(Some(self.answers[i].clone()))
    }
}

fn write_record(file: &mut File, record: &Record) -> std::io::Result<()> {
    let mut line = serde_json::to_vec(record).map_err(std::io::Error::other)?;
    line.push(b'\n');
    // One write of the whole line, then a sync: the page hears "stored" only after this.
    file.write_all(&line)?;
    file.sync_data()
}

/// Makes the new file's directory entry durable (best effort: not every file system allows it).
fn sync_dir(path: &Path) {
    if let Some(dir) = path.parent() {
        if let Ok(d) = fs::File::open(if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        }) {
            let _ = d.sync_all();
        }
    }
}
