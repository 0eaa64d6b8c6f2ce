//! The one error type this crate returns: what was wrong with the figure's data, or which step of
//! drawing, encoding or writing failed, with the values that explain it.

use std::path::PathBuf;

use plotters::drawing::DrawingAreaErrorKind;

/// Why a figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// An RGB image's byte count does not match its stated size.
    #[error("{what} is {width}x{height} RGB, so {expected} bytes, but has {actual}")]
    ImageBytes {
        /// Which image ("tile 3", "background").
        what: String,
        width: u32,
        height: u32,
        expected: usize,
        actual: usize,
    },
    /// A size that must be at least 1 is 0 (a zoom factor, a column count, a canvas side).
    #[error("{what} must be at least 1, got 0")]
    Zero { what: &'static str },
    /// A fixed axis range that is empty, reversed or not finite.
    #[error("y range {lo}..{hi} is not an increasing finite range")]
    Range { lo: f64, hi: f64 },
    /// More labels than there are rows or columns to put them on.
    #[error("{given} {what} labels given for {available} {what}s")]
    Labels {
        what: &'static str,
        given: usize,
        available: usize,
    },
    /// The figure would be larger than a PNG (or memory) should hold.
    #[error("figure of {width}x{height} pixels is larger than {max}x{max}")]
    TooLarge { width: u64, height: u64, max: u32 },
    /// The embedded font could not be registered with plotters.
    #[error("the embedded font {name} could not be parsed")]
    Font { name: &'static str },
    /// plotters failed while drawing.
    #[error("drawing failed: {0}")]
    Drawing(String),
    /// The PNG encoder failed.
    #[error("PNG encoding failed: {0}")]
    Encode(#[from] png::EncodingError),
    /// Writing, syncing or renaming the output file failed.
    #[error("could not write {path}: {source}")]
    Write {
        path: PathBuf,
        source: std::io::Error,
    },
}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(error: DrawingAreaErrorKind<E>) -> Self {
        PlotError::Drawing(error.to_string())
    }
}
