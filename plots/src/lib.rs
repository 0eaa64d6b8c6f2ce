//! The figures wsc writes, as PNG files a person would put in a paper: learning and correlation
//! curves ([`LineFigure`]), grids of captioned images ([`ImageGrid`]: `preview.png`,
//! `traversals.png`) and paths over a camera frame ([`TrajectoryFigure`]: `interpret.png`).
//!
//! Figures are plain data in, pixels or a file out. Drawing goes through plotters with an
//! embedded DejaVu Sans, so the output is the same on every machine and needs no system fonts.
//! Files are written as `NAME.partial` and renamed when complete.
//!
//! ```no_run
//! use wsc_plots::{write_line_figure, LineFigure, Reference, Series};
//!
//! let mut figure = LineFigure::new("Push: final goal distance", "environment steps", "distance (m)");
//! figure.series.push(Series::new("WSC", vec![(0.0, 0.21), (50_000.0, 0.09), (100_000.0, 0.04)]));
//! figure.references.push(Reference::new("before acting", 0.22));
//! write_line_figure(&figure, std::path::Path::new("learning_curve.png"))?;
//! # Ok::<(), wsc_plots::PlotError>(())
//! ```
//!
//! Several seeds of one configuration become one [`Series`] with a band (the seeds' spread or the
//! mean's 95% confidence interval, [`SeedBand`]) through [`across_seeds`]; [`moving_mean`] smooths a
//! noisy curve first.
//!
//! A line figure's x axis spans its data exactly; its y axis adds 5% above and below and starts at
//! 0 when no value is negative, unless [`LineFigure::y_range`] fixes it.

mod backend;
mod canvas;
mod clipping;
mod error;
mod extent;
mod font;
mod image_grid;
mod legend_corner;
mod line_figure;
mod palette;
mod png_file;
mod raster;
mod seeds;
mod ticks;
mod trajectory_figure;

pub use error::PlotError;
pub use image_grid::{render_image_grid, write_image_grid, ImageGrid, Tile};
pub use line_figure::{
    render_line_figure, write_line_figure, BandPoint, LegendCorner, LineFigure, Reference, Series,
};
pub use palette::series_colour;
pub use png_file::partial_path;
pub use raster::{RgbImage, RgbView};
pub use seeds::{across_seeds, moving_mean, moving_mean_points, SeedBand};
pub use trajectory_figure::{
    render_trajectory_figure, write_trajectory_figure, Trajectory, TrajectoryFigure,
};
