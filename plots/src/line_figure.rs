//! Line figures: learning curves and correlation curves, one line per series with an optional
//! shaded spread across seeds, dashed reference levels, ticks on both axes, a light grid and a
//! legend inside the frame.

use std::path::Path;

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::backend::{Clip, FigureBackend};
use crate::canvas::{paint, Area};
use crate::clipping::Bounds;
use crate::extent::Extent;
use crate::palette::{series_rgb, GRID, INK, MUTED, REFERENCE};
use crate::ticks::Ticks;
use crate::{font, PlotError, RgbImage};

/// Text sizes in plotters' units (0.86 of it is the em in DejaVu Sans): at the default 900x560 the
/// smallest text, the tick labels, is 15.5 px, readable when the figure is a column wide in print.
const TITLE_SIZE: f64 = 26.0;
const AXIS_LABEL_SIZE: f64 = 22.0;
const TICK_LABEL_SIZE: f64 = 18.0;
const LEGEND_SIZE: f64 = 18.0;
/// Lines thick enough to tell colours apart at a column's width.
const LINE_WIDTH: u32 = 3;
/// How strongly a band covers the white behind it: light enough to see the grid and other bands.
const BAND_OPACITY: f64 = 0.22;
/// Blank border around the chart, in pixels; more on the right, where the last x tick label's
/// right half stands beyond the frame.
const MARGIN: u32 = 14;
const MARGIN_RIGHT: u32 = 26;
/// About this many ticks per axis.
const TICK_COUNT: usize = 6;

/// A figure of lines over a shared x axis, e.g. final goal distance against environment steps.
#[derive(Debug, Clone, PartialEq)]
pub struct LineFigure {
    pub title: String,
    /// What x is, with its unit: "environment steps".
    pub x_label: String,
    /// What y is, with its unit: "final goal distance (m)".
    pub y_label: String,
    pub series: Vec<Series>,
    /// Dashed horizontal levels, such as the distance before acting.
    pub references: Vec<Reference>,
    /// A fixed y range; `None` fits the data (see the crate docs).
    pub y_range: Option<(f64, f64)>,
    pub legend: LegendCorner,
    /// Width and height in pixels.
    pub size: (u32, u32),
}

impl LineFigure {
    /// An empty 900x560 figure with the legend in the upper right.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        LineFigure {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            references: Vec::new(),
            y_range: None,
            legend: LegendCorner::UpperRight,
            size: (900, 560),
        }
    }
}

/// One line. Points are joined in the order given; a non-finite coordinate breaks the line, and a
/// point with no finite neighbour is drawn as a dot.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    /// The spread across seeds (e.g. min..max or mean ± std), shaded in the series' colour.
    pub band: Option<Vec<BandPoint>>,
}

impl Series {
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Series {
            name: name.into(),
            points,
            band: None,
        }
    }

    pub fn with_band(mut self, band: Vec<BandPoint>) -> Self {
        self.band = Some(band);
        self
    }
}

/// The band's extent at one x.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BandPoint {
    pub x: f64,
    pub lo: f64,
    pub hi: f64,
}

impl BandPoint {
    pub(crate) fn is_finite(&self) -> bool {
        self.x.is_finite() && self.lo.is_finite() && self.hi.is_finite()
    }
}

/// A labelled horizontal level, drawn dashed across the figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    pub label: String,
    pub y: f64,
}

impl Reference {
    pub fn new(label: impl Into<String>, y: f64) -> Self {
        Reference {
            label: label.into(),
            y,
        }
    }
}

/// Which corner of the frame the legend sits in; pick the one the data leaves empty, or let
/// `Emptiest` find it when the data's shape is not known in advance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LegendCorner {
    #[default]
    UpperRight,
    UpperLeft,
    LowerRight,
    LowerLeft,
    /// The corner whose data the legend would cover least ([`crate::legend_corner`]).
    Emptiest,
}

/// Draws `figure` and writes it as a PNG at `path` (through `path.partial`).
pub fn write_line_figure(figure: &LineFigure, path: &Path) -> Result<(), PlotError> {
    render_line_figure(figure)?.write_png(path)
}

/// Draws `figure` in memory.
pub fn render_line_figure(figure: &LineFigure) -> Result<RgbImage, PlotError> {
    let extent = Extent::of(figure)?;
    let (width, height) = figure.size;
    paint(width.into(), height.into(), |root, clip| {
        draw(root, clip, figure, &extent)
    })
}

/// `Emptiest` made a corner.
fn resolve(corner: LegendCorner, figure: &LineFigure, extent: &Extent) -> LegendCorner {
    match corner {
        LegendCorner::Emptiest => crate::legend_corner::emptiest(figure, extent),
        fixed => fixed,
    }
}

fn draw(
    root: &Area<'_>,
    clip: &Clip,
    figure: &LineFigure,
    extent: &Extent,
) -> Result<(), PlotError> {
    let x_ticks = Ticks::new(extent.x.0, extent.x.1, TICK_COUNT);
    let y_ticks = Ticks::new(extent.y.0, extent.y.1, TICK_COUNT);
    let mut chart = draw_axes(root, figure, &x_ticks, &y_ticks)?;

    // Data beyond a fixed y range stops at the frame: cut there geometrically, and the pixels
    // of thick lines and dots that stick out past the frame are clipped.
    let bounds = Bounds {
        x: extent.x,
        y: extent.y,
    };
    let frame = chart.plotting_area().get_pixel_range();
    clip.within(frame, || -> Result<(), PlotError> {
        for (index, series) in figure.series.iter().enumerate() {
            if let Some(band) = &series.band {
                draw_band(&mut chart, &bounds, band, series_rgb(index))?;
            }
        }
        for (index, reference) in figure.references.iter().enumerate() {
            draw_reference(&mut chart, &bounds, reference, index)?;
        }
        for (index, series) in figure.series.iter().enumerate() {
            draw_series(&mut chart, &bounds, series, series_rgb(index))?;
        }
        Ok(())
    })?;

    // The mesh draws the left and bottom axes; the top and right edges close the frame, so the
    // legend reads as inside it.
    let plot = chart.plotting_area();
    plot.draw(&PathElement::new(
        vec![
            (extent.x.0, extent.y.1),
            (extent.x.1, extent.y.1),
            (extent.x.1, extent.y.0),
        ],
        INK.stroke_width(1),
    ))?;
    if !extent.has_data {
        let area = plot.strip_coord_spec();
        let (w, h) = area.dim_in_pixel();
        let style = font::text(AXIS_LABEL_SIZE, MUTED).pos(Pos::new(HPos::Center, VPos::Center));
        let centre = (w as i32 / 2, h as i32 / 2);
        area.draw(&Text::new("no data yet", centre, style))?;
    }
    if !figure.series.is_empty() || !figure.references.is_empty() {
        chart
            .configure_series_labels()
            .position(match resolve(figure.legend, figure, extent) {
                LegendCorner::UpperRight => SeriesLabelPosition::UpperRight,
                LegendCorner::UpperLeft => SeriesLabelPosition::UpperLeft,
                LegendCorner::LowerRight => SeriesLabelPosition::LowerRight,
                LegendCorner::LowerLeft | LegendCorner::Emptiest => SeriesLabelPosition::LowerLeft,
            })
            .margin(10)
            .legend_area_size(34)
            .label_font(font::text(LEGEND_SIZE, INK))
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .draw()?;
    }
    Ok(())
}

/// The title, the tick labels and axis labels with room made for the widest y label, the grid
/// and the left and bottom axes; returns the chart to draw the data on.
fn draw_axes<'a, 'b>(
    root: &'a Area<'b>,
    figure: &LineFigure,
    x_ticks: &Ticks,
    y_ticks: &Ticks,
) -> Result<Chart<'a, 'b>, PlotError> {
    let tick_style = font::text(TICK_LABEL_SIZE, INK);
    let axis_style = font::text(AXIS_LABEL_SIZE, INK);
    let mut widest_y_label = 0;
    for &y in &y_ticks.values {
        let (width, _) = root.estimate_text_size(&y_ticks.label(y), &tick_style)?;
        widest_y_label = widest_y_label.max(width);
    }
    let (_, axis_label_height) = root.estimate_text_size("Ag", &axis_style)?;
    let (_, tick_label_height) = root.estimate_text_size("0", &tick_style)?;
    let mut chart = ChartBuilder::on(root)
        .caption(&figure.title, font::bold(title_size(figure)?, INK))
        .margin(MARGIN)
        .margin_right(MARGIN_RIGHT)
        .x_label_area_size(tick_label_height + axis_label_height + 28)
        .y_label_area_size(widest_y_label + axis_label_height + 30)
        .build_cartesian_2d(x_ticks.clone(), y_ticks.clone())?;
    let x_format = |x: &f64| x_ticks.label(*x);
    let y_format = |y: &f64| y_ticks.label(*y);
    chart
        .configure_mesh()
        .x_desc(figure.x_label.as_str())
        .y_desc(figure.y_label.as_str())
        .axis_desc_style(axis_style)
        .label_style(tick_style)
        .x_label_formatter(&x_format)
        .y_label_formatter(&y_format)
        .bold_line_style(GRID)
        .light_line_style(TRANSPARENT)
        .axis_style(INK)
        .set_all_tick_mark_size(6)
        .draw()?;
    Ok(chart)
}

/// The title's size: [`TITLE_SIZE`], or as much smaller as a long title needs to fit between the
/// margins (centred and too wide, it loses its first and last words off the page), but never below
/// the tick labels' size.
fn title_size(figure: &LineFigure) -> Result<f64, PlotError> {
    let room = f64::from(figure.size.0.saturating_sub(MARGIN + MARGIN_RIGHT));
    let (width, _) = font::text_size(&font::bold(TITLE_SIZE, INK), &figure.title)?;
    let width = f64::from(width);
    Ok(if width <= room {
        TITLE_SIZE
    } else {
        // Glyph widths scale with the size; the margin of 2% absorbs kerning's rounding.
        (TITLE_SIZE * 0.98 * room / width).max(TICK_LABEL_SIZE)
    })
}

type Chart<'a, 'b> = ChartContext<'a, FigureBackend<'b>, Cartesian2d<Ticks, Ticks>>;

/// The band as one polygon: along the upper edge, then back along the lower edge.
fn draw_band<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    bounds: &Bounds,
    band: &[BandPoint],
    colour: RGBColor,
) -> Result<(), PlotError> {
    let mut points: Vec<BandPoint> = band.iter().copied().filter(BandPoint::is_finite).collect();
    if points.len() < 2 {
        return Ok(());
    }
    points.sort_by(|a, b| a.x.total_cmp(&b.x));
    let outline: Vec<(f64, f64)> = points
        .iter()
        .map(|p| (p.x, p.hi))
        .chain(points.iter().rev().map(|p| (p.x, p.lo)))
        .collect();
    let outline = bounds.clip_polygon(&outline);
    if outline.len() < 3 {
        return Ok(());
    }
    chart.draw_series(std::iter::once(Polygon::new(
        outline,
        colour.mix(BAND_OPACITY).filled(),
    )))?;
    Ok(())
}

/// Dash patterns, so references stay apart in greyscale too.
const DASHES: [(i32, i32); 3] = [(10, 6), (4, 4), (14, 4)];

fn draw_reference<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    bounds: &Bounds,
    reference: &Reference,
    index: usize,
) -> Result<(), PlotError> {
    let (dash, gap) = DASHES[index % DASHES.len()];
    let style = REFERENCE.stroke_width(2);
    // A level outside a fixed y range is not drawn, but stays in the legend.
    let across = [(bounds.x.0, reference.y), (bounds.x.1, reference.y)];
    let line = bounds.clip_polyline(&across).pop().unwrap_or_default();
    chart
        .draw_series(std::iter::once(DashedPathElement::new(
            line, dash, gap, style,
        )))?
        .label(reference.label.as_str())
        .legend(move |(x, y)| DashedPathElement::new(vec![(x, y), (x + 30, y)], dash, gap, style));
    Ok(())
}

fn draw_series<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    bounds: &Bounds,
    series: &Series,
    colour: RGBColor,
) -> Result<(), PlotError> {
    let style = colour.stroke_width(LINE_WIDTH);
    let runs: Vec<&[(f64, f64)]> = series
        .points
        .split(|(x, y)| !(x.is_finite() && y.is_finite()))
        .filter(|run| !run.is_empty())
        .collect();
    for run in runs.iter().filter(|run| run.len() == 1) {
        if bounds.contains(run[0]) {
            chart.draw_series(std::iter::once(Circle::new(run[0], 5, colour.filled())))?;
        }
    }
    let lines: Vec<_> = runs
        .iter()
        .filter(|run| run.len() > 1)
        .flat_map(|run| bounds.clip_polyline(run))
        .map(|run| PathElement::new(run, style))
        .collect();
    // The legend shows what the plot shows: a band behind the line, or a dot for a series that
    // has only isolated points so far.
    let has_band = series.band.is_some();
    let only_dots = runs.iter().all(|run| run.len() == 1) && !runs.is_empty();
    chart
        .draw_series(lines)?
        .label(series.name.as_str())
        .legend(move |(x, y)| {
            let band = if has_band {
                colour.mix(BAND_OPACITY).filled()
            } else {
                TRANSPARENT.filled()
            };
            let (line, dot) = if only_dots {
                (TRANSPARENT.filled(), colour.filled())
            } else {
                (style, TRANSPARENT.filled())
            };
            EmptyElement::at((0, 0))
                + Rectangle::new([(x, y - 7), (x + 30, y + 7)], band)
                + PathElement::new(vec![(x, y), (x + 30, y)], line)
                + Circle::new((x + 15, y), 5, dot)
        });
    Ok(())
}
