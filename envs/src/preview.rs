//! `preview.png`: dataset images, enlarged, each captioned with its factor values and their units, so
//! that a person can check at a glance that images and factors agree.

use std::path::Path;

use wsc_plots::{ImageGrid, PlotError, RgbView, Tile};
use wsc_tasks::FactorSpec;

use crate::scene::IMAGE_SIZE;

/// Each 48x48 image is drawn this many times larger.
pub const ZOOM: u32 = 3;

/// Writes up to `columns * rows` images (in order), captioned `name = value unit`, to `path`.
pub fn write_preview(
    path: &Path,
    title: &str,
    images: &[u8],
    factors: &[f32],
    specs: &[FactorSpec],
    columns: usize,
    rows: usize,
) -> Result<(), PlotError> {
    let k = specs.len();
    let tiles = images
        .chunks_exact(IMAGE_SIZE * IMAGE_SIZE * 3)
        .zip(factors.chunks_exact(k.max(1)))
        .take(columns * rows)
        .map(|(pixels, values)| {
            let caption = specs
                .iter()
                .zip(values)
                .map(|(spec, &v)| format!("{} = {} {}", spec.name, value(v), spec.kind.unit()))
                .map(|line| line.trim_end().to_string())
                .collect();
            Tile::new(RgbView::new(IMAGE_SIZE as u32, IMAGE_SIZE as u32, pixels))
                .with_caption(caption)
        })
        .collect();
    let mut grid = ImageGrid::new(tiles, columns, ZOOM);
    grid.title = Some(title.to_string());
    wsc_plots::write_image_grid(&grid, path)
}

fn value(v: f32) -> String {
    if v.fract() == 0.0 && v.abs() < 100.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.3}")
    }
}
