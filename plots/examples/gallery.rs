//! Draws one example of each figure into a folder (default `/tmp/plots-examples`), to look at:
//! `cargo run -p wsc-plots --example gallery -- /tmp/plots-examples`.

use std::path::{Path, PathBuf};

use wsc_plots::{
    write_image_grid, write_line_figure, write_trajectory_figure, BandPoint, ImageGrid, LineFigure,
    PlotError, Reference, RgbView, Series, Tile, Trajectory, TrajectoryFigure,
};

fn main() -> Result<(), PlotError> {
    let out = std::env::args_os()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/tmp/plots-examples"));
    std::fs::create_dir_all(&out).map_err(|source| PlotError::Write {
        path: out.clone(),
        source,
    })?;
    learning_curve(&out)?;
    correlation(&out)?;
    empty(&out)?;
    preview(&out)?;
    traversals(&out)?;
    interpret(&out)?;
    Ok(())
}

/// A decaying curve per method with a spread across seeds, like `learning_curve.png`.
fn learning_curve(out: &Path) -> Result<(), PlotError> {
    let mut figure = LineFigure::new(
        "Push 1 puck: final goal distance",
        "environment steps",
        "final goal distance (m)",
    );
    for (method, rate, floor) in [
        ("WSC", 3.0, 0.03),
        ("RIG", 1.6, 0.07),
        ("SAC (oracle goals)", 4.0, 0.02),
    ] {
        let steps: Vec<f64> = (0..=40).map(|k| k as f64 * 2_500.0).collect();
        let mean = |x: f64| floor + (0.19 - floor) * (-rate * x / 100_000.0).exp();
        let wiggle = |x: f64| 0.006 * (x / 7_000.0).sin();
        let points = steps.iter().map(|&x| (x, mean(x) + wiggle(x))).collect();
        let band = steps
            .iter()
            .map(|&x| BandPoint {
                x,
                lo: mean(x) + wiggle(x) - 0.012 - 0.02 * (-x / 40_000.0).exp(),
                hi: mean(x) + wiggle(x) + 0.012 + 0.02 * (-x / 40_000.0).exp(),
            })
            .collect();
        figure
            .series
            .push(Series::new(method, points).with_band(band));
    }
    figure
        .references
        .push(Reference::new("before acting", 0.21));
    write_line_figure(&figure, &out.join("learning_curve.png"))
}

/// Correlation of each latent goal dimension with a factor, negative values included.
fn correlation(out: &Path) -> Result<(), PlotError> {
    let mut figure = LineFigure::new(
        "Latent goal dimensions against puck position",
        "training iteration",
        "Pearson correlation",
    );
    figure.y_range = Some((-1.0, 1.0));
    figure.legend = wsc_plots::LegendCorner::LowerRight;
    let iterations: Vec<f64> = (0..=50).map(|k| k as f64 * 200.0).collect();
    figure.series.push(Series::new(
        "z0 vs puck x",
        iterations
            .iter()
            .map(|&i| (i, 0.95 * (1.0 - (-i / 2_000.0).exp())))
            .collect(),
    ));
    figure.series.push(Series::new(
        "z1 vs puck y",
        iterations
            .iter()
            .map(|&i| (i, -0.9 * (1.0 - (-i / 3_500.0).exp())))
            .collect(),
    ));
    figure.series.push(Series::new(
        "z2 vs hand x (one point)",
        vec![(5_000.0, 0.1)],
    ));
    figure
        .references
        .push(Reference::new("no correlation", 0.0));
    write_line_figure(&figure, &out.join("correlation.png"))
}

/// A run that has not evaluated yet.
fn empty(out: &Path) -> Result<(), PlotError> {
    let mut figure = LineFigure::new(
        "Door: final goal distance",
        "environment steps",
        "final goal distance (rad)",
    );
    figure.series.push(Series::new("WSC", Vec::new()));
    write_line_figure(&figure, &out.join("empty.png"))
}

/// A 48x48 stand-in for a camera frame: a wooden table, a blue puck at (`puck_x`, `puck_y`) in
/// [-1, 1], and a grey hand at `hand_x`.
fn scene(puck_x: f64, puck_y: f64, hand_x: f64) -> Vec<u8> {
    let mut pixels = Vec::with_capacity(48 * 48 * 3);
    for row in 0..48 {
        for column in 0..48 {
            let (x, y) = (column as f64 + 0.5, row as f64 + 0.5);
            let puck =
                ((x - 24.0 - 16.0 * puck_x).powi(2) + (y - 24.0 - 16.0 * puck_y).powi(2)).sqrt();
            let hand = (x - 24.0 - 16.0 * hand_x).abs().max((y - 8.0).abs());
            let pixel = if puck < 4.5 {
                [40, 90, 200]
            } else if hand < 3.5 {
                [90, 90, 95]
            } else {
                let grain = ((y * 0.7 + (x * 0.15).sin() * 2.0).sin() * 10.0) as i32;
                [
                    (170 + grain) as u8,
                    (125 + grain) as u8,
                    (80 + grain / 2) as u8,
                ]
            };
            pixels.extend_from_slice(&pixel);
        }
    }
    pixels
}

/// Dataset images with their factor values, like `preview.png`.
fn preview(out: &Path) -> Result<(), PlotError> {
    let factors: Vec<(f64, f64, f64)> = (0..8)
        .map(|k| {
            let t = k as f64;
            (
                (t * 1.7).sin() * 0.8,
                (t * 2.3).cos() * 0.7,
                (t * 0.9).sin() * 0.9,
            )
        })
        .collect();
    let images: Vec<Vec<u8>> = factors.iter().map(|&(x, y, h)| scene(x, y, h)).collect();
    let tiles = images
        .iter()
        .zip(&factors)
        .map(|(image, &(x, y, h))| {
            Tile::new(RgbView::new(48, 48, image)).with_caption(vec![
                format!("puck_x = {:.3} m", 0.1 * x),
                format!("puck_y = {:.3} m", 0.1 * y),
                format!("hand_x = {:.3} m", 0.1 * h),
            ])
        })
        .collect();
    let mut grid = ImageGrid::new(tiles, 4, 3);
    grid.title = Some("Push 1 puck: dataset preview".into());
    write_image_grid(&grid, &out.join("preview.png"))
}

/// Generated images as one latent moves from -2 to 2, like `traversals.png`.
fn traversals(out: &Path) -> Result<(), PlotError> {
    let values = [-2.0, -1.0, 0.0, 1.0, 2.0];
    let rows = ["puck_x", "puck_y", "hand_x"];
    let images: Vec<Vec<u8>> = rows
        .iter()
        .enumerate()
        .flat_map(|(factor, _)| {
            values.iter().map(move |&v| {
                let mut f = [0.0, 0.0, 0.0];
                f[factor] = v / 2.5;
                scene(f[0], f[1], f[2])
            })
        })
        .collect();
    let tiles = images
        .iter()
        .map(|image| Tile::new(RgbView::new(48, 48, image)))
        .collect();
    let mut grid = ImageGrid::new(tiles, values.len(), 2);
    grid.title = Some("Latent traversals (z from \u{2212}2 to 2)".into());
    grid.row_labels = rows.iter().map(|r| r.to_string()).collect();
    grid.column_labels = values
        .iter()
        .map(|v: &f64| format!("{v}").replace('-', "\u{2212}"))
        .collect();
    write_image_grid(&grid, &out.join("traversals.png"))
}

/// Puck paths for a 3x3 grid of latent goals, coloured by the goal, like `interpret.png`.
fn interpret(out: &Path) -> Result<(), PlotError> {
    let background = scene(0.0, 0.0, -0.5);
    let mut trajectories = Vec::new();
    for gx in [-1.0, 0.0, 1.0] {
        for gy in [-1.0, 0.0, 1.0] {
            let goal = (24.0 + 14.0 * gx, 24.0 + 14.0 * gy);
            let points = (0..=30)
                .map(|k| {
                    let t = k as f64 / 30.0;
                    let ease = 1.0 - (1.0 - t).powi(2);
                    let wobble = (t * 9.0 + gx * 2.0 + gy).sin() * 1.2 * (1.0 - t);
                    (
                        24.0 + (goal.0 - 24.0) * ease + wobble,
                        24.0 + (goal.1 - 24.0) * ease - wobble,
                    )
                })
                .collect();
            let colour = [(127.5 + 127.5 * gx) as u8, 60, (127.5 + 127.5 * gy) as u8];
            trajectories.push(Trajectory { points, colour });
        }
    }
    let figure = TrajectoryFigure {
        title: "Push 1 puck: puck paths for latent goals".into(),
        background: RgbView::new(48, 48, &background),
        zoom: 10,
        trajectories,
        caption: vec![
            "colour: goal z0 (red, low to high) / goal z1 (blue, low to high)".into(),
            "background: first camera frame".into(),
        ],
    };
    write_trajectory_figure(&figure, &out.join("interpret.png"))
}
