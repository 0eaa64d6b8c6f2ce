//! Small PNG line charts (no plotting dependency): axes, one coloured line per series, a legend.

use std::io::Write;

use wsc_envs::font::{draw_text, CELL_WIDTH};

const PALETTE: [[u8; 3]; 9] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [23, 190, 207],
];

/// A named series of (x, y) points.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// Draws `series` on fixed y limits (values outside are clipped) and writes a PNG.
pub fn line_chart(
    title: &str,
    series: &[Series],
    y_limits: (f64, f64),
    out: impl Write,
) -> Result<(), wsc_envs::preview::PngError> {
    let (width, height) = (640usize, 400usize);
    let (left, right, top, bottom) = (50usize, 150usize, 30usize, 40usize);
    let mut canvas = vec![255u8; width * height * 3];
    let plot_w = width - left - right;
    let plot_h = height - top - bottom;
    let xs = series.iter().flat_map(|s| s.points.iter().map(|p| p.0));
    let (x_min, x_max) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
        (lo.min(x), hi.max(x))
    });
    let (x_min, x_max) = if x_min.is_finite() && x_max > x_min {
        (x_min, x_max)
    } else {
        (0.0, 1.0)
    };
    let to_px = |x: f64, y: f64| -> (f64, f64) {
        let px = left as f64 + (x - x_min) / (x_max - x_min) * plot_w as f64;
        let yc = y.clamp(y_limits.0, y_limits.1);
        let py = top as f64 + (y_limits.1 - yc) / (y_limits.1 - y_limits.0) * plot_h as f64;
        (px, py)
    };
    let mut put = |x: usize, y: usize, c: [u8; 3]| {
        if x < width && y < height {
            let o = 3 * (y * width + x);
            canvas[o..o + 3].copy_from_slice(&c);
        }
    };
    // Enough decimals that the six grid labels are exact (0.40 for a range of 2, 0.024 for 0.12).
    let step = (y_limits.1 - y_limits.0) / 5.0;
    let digits = if step > 0.0 {
        (-step.log10()).ceil().clamp(0.0, 5.0) as usize + 1
    } else {
        1
    };
    // Axes and horizontal grid at every 0.2 of the range.
    for i in 0..=5 {
        let y = y_limits.0 + (y_limits.1 - y_limits.0) * i as f64 / 5.0;
        let (_, py) = to_px(x_min, y);
        for x in left..left + plot_w {
            put(
                x,
                py as usize,
                if i == 0 { [0, 0, 0] } else { [225, 225, 225] },
            );
        }
    }
    for y in top..=top + plot_h {
        put(left, y, [0, 0, 0]);
    }
    for (i, s) in series.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        for w in s.points.windows(2) {
            let (a, b) = (to_px(w[0].0, w[0].1), to_px(w[1].0, w[1].1));
            let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()) as usize).max(1);
            for t in 0..=steps {
                let f = t as f64 / steps as f64;
                let (x, y) = (a.0 + (b.0 - a.0) * f, a.1 + (b.1 - a.1) * f);
                put(x as usize, y as usize, color);
                put(x as usize, y as usize + 1, color);
            }
        }
    }
    let mut text =
        |x: usize, y: usize, s: &str, c: [u8; 3]| draw_text(&mut canvas, width, x, y, s, 2, c);
    text(left, 8, title, [0, 0, 0]);
    for i in 0..=5 {
        let y = y_limits.0 + (y_limits.1 - y_limits.0) * i as f64 / 5.0;
        let (_, py) = to_px(x_min, y);
        text(
            2,
            (py as usize).saturating_sub(5),
            &format!("{y:.digits$}"),
            [0, 0, 0],
        );
    }
    text(left, top + plot_h + 8, &format!("{x_min:.0}"), [0, 0, 0]);
    let last = format!("{x_max:.0}");
    text(
        left + plot_w - last.len() * CELL_WIDTH * 2,
        top + plot_h + 8,
        &last,
        [0, 0, 0],
    );
    for (i, s) in series.iter().enumerate() {
        let y = top + i * 16;
        text(
            left + plot_w + 10,
            y,
            &s.name.chars().take(16).collect::<String>(),
            PALETTE[i % PALETTE.len()],
        );
    }
    wsc_envs::preview::write_rgb_png(width, height, &canvas, out)
}
