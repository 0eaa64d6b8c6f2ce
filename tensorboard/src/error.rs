//! What can go wrong writing event files.

use std::io;
use std::path::PathBuf;

/// An event file could not be created or written.
#[derive(Debug, thiserror::Error)]
pub enum TensorBoardError {
    #[error("cannot create the event file directory {dir}")]
    CreateDir {
        dir: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("cannot create the event file {path}")]
    CreateFile {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("cannot write the event file {path}")]
    Write {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}
