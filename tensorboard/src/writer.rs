//! One event file of a run: naming, creation and appending scalar events.

use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, ErrorKind, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::error::TensorBoardError;
use crate::event;
use crate::record::write_record;

/// How many numbered alternatives [`EventWriter::create`] tries when the plain file name is taken.
const NAME_ATTEMPTS: u32 = 1000;

/// Writes scalar summaries to a new event file in a directory.
///
/// Each writer owns one file that it creates. A resumed run calls [`EventWriter::create`] on the
/// same directory and so gets a second file; TensorBoard reads every event file of a directory as
/// one run, so the curves continue. Writes are buffered: call [`EventWriter::flush`] to make them
/// visible to a TensorBoard that is watching. Dropping the writer flushes too, but can only ignore
/// an error there.
#[derive(Debug)]
pub struct EventWriter {
    path: PathBuf,
    file: BufWriter<File>,
}

impl EventWriter {
    /// Creates `dir` if missing and, in it, a new file named the way TensorFlow names event files,
    /// `events.out.tfevents.<unix seconds>.<hostname>.<pid>.wsc`, holding the file-version event.
    ///
    /// An existing file is never appended to or replaced: if that name is taken (a second writer
    /// in the same second), `.001`, `.002`, ... is appended, which keeps the files in creation order
    /// when sorted by name, the order TensorBoard reads them in.
    pub fn create(dir: &Path) -> Result<Self, TensorBoardError> {
        fs::create_dir_all(dir).map_err(|source| TensorBoardError::CreateDir {
            dir: dir.to_owned(),
            source,
        })?;
        let wall_time = unix_time_now();
        let name = format!(
            "events.out.tfevents.{}.{}.{}.wsc",
            wall_time as u64,
            hostname(),
            std::process::id()
        );
        let (path, file) = create_new_file(dir, &name)?;
        let mut writer = Self {
            path,
            file: BufWriter::new(file),
        };
        writer.write_event(&event::file_version_event(wall_time))?;
        writer.flush()?;
        Ok(writer)
    }

    /// The file this writer appends to.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one scalar. See [`EventWriter::add_scalars`] for the value's precision and for
    /// non-finite values.
    pub fn add_scalar(
        &mut self,
        tag: &str,
        step: i64,
        value: f64,
        wall_time: f64,
    ) -> Result<(), TensorBoardError> {
        self.add_scalars(step, wall_time, &[(tag, value)])
    }

    /// Appends one event holding a scalar per `(tag, value)`, all at `step` and `wall_time` (seconds
    /// since the Unix epoch, as from [`unix_time_now`]).
    ///
    /// Values are stored as `f32`, the type of TensorBoard's `simple_value`. Values that are not
    /// finite as `f32` (NaN, infinities, and magnitudes beyond `f32::MAX`) are left out: TensorBoard
    /// draws them as gaps or breaks the chart's scale, and a missing point reads more clearly. When
    /// every value is left out, nothing is written.
    pub fn add_scalars(
        &mut self,
        step: i64,
        wall_time: f64,
        scalars: &[(&str, f64)],
    ) -> Result<(), TensorBoardError> {
        let finite: Vec<(&str, f32)> = scalars
            .iter()
            .map(|&(tag, value)| (tag, value as f32))
            .filter(|(_, value)| value.is_finite())
            .collect();
        if finite.is_empty() {
            return Ok(());
        }
        self.write_event(&event::scalars_event(wall_time, step, &finite))
    }

    /// Hands the buffered events to the operating system, where a reader sees them.
    pub fn flush(&mut self) -> Result<(), TensorBoardError> {
        let result = self.file.flush();
        result.map_err(|source| self.write_error(source))
    }

    fn write_event(&mut self, event: &[u8]) -> Result<(), TensorBoardError> {
        let result = write_record(&mut self.file, event);
        result.map_err(|source| self.write_error(source))
    }

    fn write_error(&self, source: io::Error) -> TensorBoardError {
        TensorBoardError::Write {
            path: self.path.clone(),
            source,
        }
    }
}

/// Seconds since the Unix epoch, the clock TensorBoard's wall times use.
pub fn unix_time_now() -> f64 {
    // A clock before 1970 is a misconfigured machine; 0 keeps the events readable.
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |since| since.as_secs_f64())
}

/// The machine's name for the file name, as TensorFlow puts it there, so that files written by
/// several machines into one shared directory do not collide.
fn hostname() -> String {
    let name = fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    let name = name.trim().replace('/', "_");
    if name.is_empty() {
        "localhost".to_owned()
    } else {
        name
    }
}

fn create_new_file(dir: &Path, name: &str) -> Result<(PathBuf, File), TensorBoardError> {
    let mut path = dir.join(name);
    for attempt in 1..=NAME_ATTEMPTS {
        match OpenOptions::new().write(true).create_new(true).open(&path) {
            Ok(file) => return Ok((path, file)),
            Err(source) if source.kind() == ErrorKind::AlreadyExists && attempt < NAME_ATTEMPTS => {
                path = dir.join(format!("{name}.{attempt:03}"));
            }
            Err(source) => return Err(TensorBoardError::CreateFile { path, source }),
        }
    }
    unreachable!("the last attempt returns")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn create_makes_the_directory_and_a_tensorflow_named_file() {
        let dir = tempfile::tempdir().expect("temp dir");
        let nested = dir.path().join("run/tensorboard");
        let writer = EventWriter::create(&nested).expect("create");
        assert_eq!(writer.path().parent(), Some(nested.as_path()));
        let name = writer
            .path()
            .file_name()
            .and_then(|name| name.to_str())
            .expect("utf-8 name");
        let suffix = format!(".{}.{}.wsc", hostname(), std::process::id());
        assert!(
            name.starts_with("events.out.tfevents.") && name.ends_with(&suffix),
            "{name}"
        );
    }

    #[test]
    fn taken_names_get_numbered_alternatives_in_name_order() {
        let dir = tempfile::tempdir().expect("temp dir");
        File::create(dir.path().join("events")).expect("existing file");
        let created: Vec<PathBuf> = (0..2)
            .map(|_| create_new_file(dir.path(), "events").expect("create").0)
            .collect();
        assert_eq!(
            created,
            [dir.path().join("events.001"), dir.path().join("events.002")]
        );
    }

    #[test]
    fn non_finite_values_are_left_out() {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut writer = EventWriter::create(dir.path()).expect("create");
        writer.flush().expect("flush");
        let header_len = fs::metadata(writer.path()).expect("metadata").len();
        writer
            .add_scalars(
                1,
                2.0,
                &[("nan", f64::NAN), ("inf", f64::INFINITY), ("big", 1e300)],
            )
            .expect("all skipped");
        writer.add_scalar("nan", 1, f64::NAN, 2.0).expect("skipped");
        writer.flush().expect("flush");
        assert_eq!(
            fs::metadata(writer.path()).expect("metadata").len(),
            header_len
        );

        writer
            .add_scalars(1, 2.0, &[("nan", f64::NAN), ("x", 1.0)])
            .expect("one kept");
        writer.flush().expect("flush");
        let expected = event::scalars_event(2.0, 1, &[("x", 1.0)]);
        let written = fs::metadata(writer.path()).expect("metadata").len() - header_len;
        assert_eq!(written, (8 + 4 + expected.len() + 4) as u64);
    }
}
