//! Files that survive a crash at any instant: written under a temporary name, fsynced, swapped in by
//! one atomic rename, and the folder fsynced so the rename itself is on disk; a checksum over what was
//! written, so a torn or corrupted file is found when read back instead of being loaded.
//!
//! * [`write_file`]: one file, replaced atomically; the file it replaces is kept as `NAME.prev`.
//! * [`Manifest`]: the sizes and CRC-32s of every file in a folder, written last, checked first.

use std::collections::BTreeMap;
use std::fs;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error)]
pub enum DurableError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is damaged: {reason}")]
    Damaged { path: PathBuf, reason: String },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DurableError + '_ {
    move |source| DurableError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Makes a rename, creation or removal in `dir` durable.
pub fn sync_dir(dir: &Path) -> Result<(), DurableError> {
    fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io(dir))
}

/// Where [`write_file`] keeps the file it replaced.
pub fn previous(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".prev");
    path.with_file_name(name)
}

/// Writes `path` through `fill` (which gets a buffered writer), so that at every instant `path` is
/// either the old file or the complete new one. The old one stays as [`previous`]. On any error the
/// temporary file is removed (a full disk keeps the last good file and frees what it took).
pub fn write_file(
    path: &Path,
    fill: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), DurableError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    fs::create_dir_all(dir).map_err(io(dir))?;
    let mut partial_name = path.file_name().unwrap_or_default().to_os_string();
    partial_name.push(".partial");
    let partial = path.with_file_name(partial_name);
    let written = (|| {
        let file = fs::File::create(&partial)?;
        let mut w = std::io::BufWriter::with_capacity(1 << 20, file);
        fill(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()
    })();
    if let Err(e) = written {
        let _ = fs::remove_file(&partial);
        return Err(io(&partial)(e));
    }
    if path.exists() {
        let prev = previous(path);
        let _ = fs::remove_file(&prev);
        // A second name for the current file: the rename below replaces `path` atomically and the
        // old contents live on as `.prev`.
        fs::hard_link(path, &prev).map_err(io(&prev))?;
    }
    fs::rename(&partial, path).map_err(io(path))?;
    sync_dir(dir)
}

/// A `Write` that also keeps the CRC-32 of what went through it.
pub struct Checksummed<W> {
    inner: W,
    hasher: crc32fast::Hasher,
}

impl<W: Write> Checksummed<W> {
    pub fn new(inner: W) -> Self {
        Self {
            inner,
            hasher: crc32fast::Hasher::new(),
        }
    }

    /// The CRC-32 so far.
    pub fn crc(&self) -> u32 {
        self.hasher.clone().finalize()
    }

    pub fn into_inner(self) -> W {
        self.inner
    }
}

impl<W: Write> Write for Checksummed<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// A `Read` that keeps the CRC-32 of what it read.
pub struct ChecksummedReader<R> {
    inner: R,
    hasher: crc32fast::Hasher,
}

impl<R: Read> ChecksummedReader<R> {
    pub fn new(inner: R) -> Self {
        Self {
            inner,
            hasher: crc32fast::Hasher::new(),
        }
    }

    pub fn crc(&self) -> u32 {
        self.hasher.clone().finalize()
    }

    pub fn into_inner(self) -> R {
        self.inner
    }
}

impl<R: Read> Read for ChecksummedReader<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.hasher.update(&buf[..n]);
        Ok(n)
    }
}

/// The file name of a folder's manifest.
pub const MANIFEST: &str = "MANIFEST.json";

/// Every file of a folder with its size and CRC-32.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Manifest {
    pub files: BTreeMap<String, FileSum>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileSum {
    pub bytes: u64,
    pub crc32: u32,
}

fn sum_file(path: &Path) -> Result<FileSum, DurableError> {
    let mut reader = ChecksummedReader::new(fs::File::open(path).map_err(io(path))?);
    let bytes = std::io::copy(&mut reader, &mut std::io::sink()).map_err(io(path))?;
    Ok(FileSum {
        bytes,
        crc32: reader.crc(),
    })
}

impl Manifest {
    /// Fsyncs every file of `dir`, then writes and fsyncs its manifest and the folder: call it once the
    /// folder is complete and before it is swapped in.
    pub fn seal(dir: &Path) -> Result<Self, DurableError> {
        let mut files = BTreeMap::new();
        for entry in fs::read_dir(dir).map_err(io(dir))? {
            let entry = entry.map_err(io(dir))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if name == MANIFEST || !entry.path().is_file() {
                continue;
            }
            fs::File::open(entry.path())
                .and_then(|f| f.sync_all())
                .map_err(io(&entry.path()))?;
            files.insert(name, sum_file(&entry.path())?);
        }
        let manifest = Self { files };
        let path = dir.join(MANIFEST);
        let text = serde_json::to_vec_pretty(&manifest).expect("plain data");
        let mut f = fs::File::create(&path).map_err(io(&path))?;
        f.write_all(&text)
            .and_then(|()| f.sync_all())
            .map_err(io(&path))?;
        sync_dir(dir)?;
        Ok(manifest)
    }

    /// Checks every file the manifest of `dir` lists: present, of its size, of its checksum.
    pub fn verify(dir: &Path) -> Result<Self, DurableError> {
        let path = dir.join(MANIFEST);
        let damaged = |reason: String| DurableError::Damaged {
            path: dir.to_path_buf(),
            reason,
        };
        let text = fs::read(&path).map_err(|e| damaged(format!("{MANIFEST}: {e}")))?;
        let manifest: Self =
            serde_json::from_slice(&text).map_err(|e| damaged(format!("{MANIFEST}: {e}")))?;
        for (name, expected) in &manifest.files {
            let found = sum_file(&dir.join(name)).map_err(|e| damaged(e.to_string()))?;
            if found != *expected {
                return Err(damaged(format!(
                    "{name} has {} bytes with CRC-32 {:08x}, the manifest says {} bytes with {:08x}",
                    found.bytes, found.crc32, expected.bytes, expected.crc32
                )));
            }
        }
        Ok(manifest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_replaced_file_keeps_its_predecessor_and_a_failed_write_changes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("state.bin");
        write_file(&path, |w| w.write_all(b"one")).unwrap();
        write_file(&path, |w| w.write_all(b"two")).unwrap();
        assert_eq!(fs::read(&path).unwrap(), b"two");
        assert_eq!(fs::read(previous(&path)).unwrap(), b"one");
        let failed = write_file(&path, |w| {
            w.write_all(b"thr")?;
            Err(std::io::Error::other("disk full"))
        });
        assert!(failed.is_err());
        assert_eq!(fs::read(&path).unwrap(), b"two");
        let names: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(!names.iter().any(|n| n.ends_with(".partial")), "{names:?}");
    }

    #[test]
    fn a_manifest_finds_a_flipped_byte_a_truncation_and_a_missing_file() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        fs::write(d.join("a.safetensors"), vec![7u8; 5000]).unwrap();
        fs::write(d.join("state.json"), b"{}").unwrap();
        Manifest::seal(d).unwrap();
        Manifest::verify(d).unwrap();

        let mut bytes = fs::read(d.join("a.safetensors")).unwrap();
        bytes[1234] ^= 1;
        fs::write(d.join("a.safetensors"), &bytes).unwrap();
        let e = Manifest::verify(d).unwrap_err().to_string();
        assert!(e.contains("a.safetensors") && e.contains("CRC-32"), "{e}");

        bytes[1234] ^= 1;
        fs::write(d.join("a.safetensors"), &bytes[..4000]).unwrap();
        assert!(Manifest::verify(d)
            .unwrap_err()
            .to_string()
            .contains("4000 bytes"));

        fs::remove_file(d.join("a.safetensors")).unwrap();
        assert!(Manifest::verify(d).is_err());
        fs::remove_file(d.join(MANIFEST)).unwrap();
        assert!(Manifest::verify(d)
            .unwrap_err()
            .to_string()
            .contains(MANIFEST));
    }
}
