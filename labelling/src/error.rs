use std::path::{Path, PathBuf};

/// What can go wrong while importing, labelling or exporting.
#[derive(Debug, thiserror::Error)]
pub enum LabellingError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// Input the user can fix: the message says what and how.
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Dataset(#[from] wsc_envs::EnvError),
    #[error("{path}: {reason}")]
    Journal { path: PathBuf, reason: String },
    #[error("the labelling server could not start on {address}: {reason}")]
    Server { address: String, reason: String },
    #[error("webdriver: {0}")]
    WebDriver(String),
}

impl LabellingError {
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
