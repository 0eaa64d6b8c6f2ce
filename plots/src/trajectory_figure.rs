//! Paths over a camera frame: `interpret.png`, where each path is where an object went while the
//! policy chased one goal, coloured by that goal, drawn on the first frame the camera saw.

use std::path::Path;

use plotters::element::BitMapElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::canvas::{paint, Area};
use crate::clipping::Bounds;
use crate::font::{self, line_height, text_size};
use crate::palette::INK;
use crate::{PlotError, RgbImage, RgbView};

const TITLE_SIZE: f64 = 24.0;
const CAPTION_SIZE: f64 = 18.0;
const MARGIN: u64 = 16;
const GAP: u64 = 10;
/// Paths are drawn over a darker, wider stroke, so any colour stays visible on any background.
const PATH_WIDTH: u32 = 3;
const HALO_WIDTH: u32 = 6;
const HALO: RGBAColor = RGBAColor(0, 0, 0, 0.55);
const END_RADIUS: u32 = 5;

/// Paths in the background image's pixel coordinates: x to the right, y down, pixel (i, j)
/// covering [i, i + 1) x [j, j + 1), so its centre is (i + 0.5, j + 0.5).
#[derive(Debug, Clone)]
pub struct TrajectoryFigure<'a> {
    pub title: String,
    pub background: RgbView<'a>,
    /// Each background pixel becomes a `zoom` x `zoom` square (48 x 48 at 10 gives 480 x 480).
    pub zoom: u32,
    pub trajectories: Vec<Trajectory>,
    /// Lines under the image explaining the colour code ("colour: goal x (red) / goal y (blue)").
    /// A key for the end marker is always drawn first.
    pub caption: Vec<String>,
}

/// One path with its colour; a non-finite point breaks it, its last finite point gets a dot,
/// and what lies outside the background is cut off.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    pub points: Vec<(f64, f64)>,
    pub colour: [u8; 3],
}

/// Draws `figure` and writes it as a PNG at `path` (through `path.partial`).
pub fn write_trajectory_figure(
    figure: &TrajectoryFigure<'_>,
    path: &Path,
) -> Result<(), PlotError> {
    render_trajectory_figure(figure)?.write_png(path)
}

/// The key drawn before the caption, beside a dot like the paths' end markers.
const END_KEY: &str = "end of each path";

/// Draws `figure` in memory.
pub fn render_trajectory_figure(figure: &TrajectoryFigure<'_>) -> Result<RgbImage, PlotError> {
    if figure.zoom == 0 {
        return Err(PlotError::Zero { what: "zoom" });
    }
    figure.background.check(|| "background".to_string())?;
    let zoom = u64::from(figure.zoom);
    let image = (
        u64::from(figure.background.width) * zoom,
        u64::from(figure.background.height) * zoom,
    );
    let title_style = font::bold(TITLE_SIZE, INK);
    let caption_style = font::text(CAPTION_SIZE, INK);
    let mut content_width = image
        .0
        .max(u64::from(text_size(&title_style, &figure.title)?.0));
    let key_width =
        2 * u64::from(END_RADIUS) + 8 + u64::from(text_size(&caption_style, END_KEY)?.0);
    content_width = content_width.max(key_width);
    for line in &figure.caption {
        content_width = content_width.max(u64::from(text_size(&caption_style, line)?.0));
    }
    let title_height = u64::from(line_height(TITLE_SIZE));
    let caption_height = (1 + figure.caption.len() as u64) * u64::from(line_height(CAPTION_SIZE));
    let width = content_width + 2 * MARGIN;
    let height = MARGIN + title_height + GAP + image.1 + GAP + caption_height + MARGIN;
    let image_left = (width - image.0) / 2;
    let image_top = MARGIN + title_height + GAP;
    paint(width, height, |root, clip| {
        let centre = (width / 2) as i32;
        let style = title_style.pos(Pos::new(HPos::Center, VPos::Top));
        root.draw(&Text::new(
            figure.title.as_str(),
            (centre, MARGIN as i32),
            style,
        ))?;

        let pixels = figure.background.zoomed(figure.zoom);
        let at = (image_left as i32, image_top as i32);
        let element =
            BitMapElement::with_owned_buffer(at, (image.0 as u32, image.1 as u32), pixels)
                .ok_or_else(|| PlotError::Drawing("background does not fit its buffer".into()))?;
        root.draw(&element)?;
        // Paths are clipped to the image, whose area has its own pixel origin.
        let picture = root.clone().shrink(at, (image.0 as u32, image.1 as u32));
        clip.within(picture.get_pixel_range(), || {
            draw_trajectories(
                &picture,
                &figure.background,
                &figure.trajectories,
                f64::from(figure.zoom),
            )
        })?;

        let mut top = (image_top + image.1 + GAP) as i32;
        let left = MARGIN as i32;
        let key_style = caption_style
            .clone()
            .pos(Pos::new(HPos::Left, VPos::Center));
        let line = line_height(CAPTION_SIZE) as i32;
        let middle = top + line / 2;
        draw_end_marker(root, (left + END_RADIUS as i32, middle), INK)?;
        let text_left = left + 2 * END_RADIUS as i32 + 8;
        root.draw(&Text::new(END_KEY, (text_left, middle), key_style))?;
        for caption in &figure.caption {
            top += line;
            root.draw(&Text::new(
                caption.as_str(),
                (left, top),
                caption_style.clone(),
            ))?;
        }
        Ok(())
    })
}

/// Draws the paths on `picture`, whose pixel (0, 0) is the background's top left corner.
fn draw_trajectories(
    picture: &Area<'_>,
    background: &RgbView<'_>,
    trajectories: &[Trajectory],
    zoom: f64,
) -> Result<(), PlotError> {
    let bounds = Bounds {
        x: (0.0, f64::from(background.width)),
        y: (0.0, f64::from(background.height)),
    };
    let to_pixels = |(x, y): (f64, f64)| ((x * zoom).round() as i32, (y * zoom).round() as i32);
    // Cut at the image's edge in its own coordinates, so plotters never moves a point.
    let runs = |t: &Trajectory| -> Vec<Vec<(i32, i32)>> {
        t.points
            .split(|(x, y)| !(x.is_finite() && y.is_finite()))
            .flat_map(|run| bounds.clip_polyline(run))
            .map(|run| run.into_iter().map(to_pixels).collect())
            .collect()
    };
    let end = |t: &Trajectory| {
        let last = t
            .points
            .iter()
            .rev()
            .find(|(x, y)| x.is_finite() && y.is_finite());
        last.copied().filter(|&p| bounds.contains(p)).map(to_pixels)
    };
    // All halos first, so that no path's halo covers another path.
    for trajectory in trajectories {
        for run in runs(trajectory) {
            picture.draw(&PathElement::new(run, HALO.stroke_width(HALO_WIDTH)))?;
        }
    }
    for trajectory in trajectories {
        let [r, g, b] = trajectory.colour;
        let colour = RGBColor(r, g, b);
        for run in runs(trajectory) {
            picture.draw(&PathElement::new(run, colour.stroke_width(PATH_WIDTH)))?;
        }
        if let Some(at) = end(trajectory) {
            draw_end_marker(picture, at, colour)?;
        }
    }
    Ok(())
}

/// A dot in the path's colour with a dark rim.
fn draw_end_marker(area: &Area<'_>, at: (i32, i32), colour: RGBColor) -> Result<(), PlotError> {
    area.draw(&Circle::new(
        at,
        END_RADIUS + 1,
        RGBColor(20, 20, 20).filled(),
    ))?;
    area.draw(&Circle::new(at, END_RADIUS, colour.filled()))?;
    Ok(())
}
