//! Line figures written to disk and read back: size, where the data's colours land, the dashed
//! reference level, the degenerate cases (one point, no data) and refused input.

mod support;

use support::{near, read_png, Decoded};
use wsc_plots::{
    series_colour, write_line_figure, BandPoint, LineFigure, PlotError, Reference, Series,
};

fn write(figure: &LineFigure) -> Decoded {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("figure.png");
    write_line_figure(figure, &path).unwrap();
    read_png(&path)
}

/// The plot frame: the left and right columns and top and bottom rows of the near-black lines
/// that cross most of the figure (the mesh's axes and the frame's top and right edges).
fn frame(image: &Decoded) -> (u32, u32, u32, u32) {
    let ink = |p: [u8; 3]| near(p, [20, 20, 20], 8);
    let rows: Vec<u32> = (0..image.height)
        .filter(|&y| image.count(0..image.width, y..y + 1, ink) > image.width as usize / 2)
        .collect();
    let columns: Vec<u32> = (0..image.width)
        .filter(|&x| image.count(x..x + 1, 0..image.height, ink) > image.height as usize / 2)
        .collect();
    assert!(
        rows.len() >= 2 && columns.len() >= 2,
        "no frame: rows {rows:?}, columns {columns:?}"
    );
    (
        columns[0],
        *columns.last().unwrap(),
        rows[0],
        *rows.last().unwrap(),
    )
}

#[test]
fn the_figure_has_its_size_and_the_series_colour_inside_the_frame() {
    let mut figure = LineFigure::new("curve", "environment steps", "final goal distance (m)");
    figure.series.push(Series::new(
        "WSC",
        (0..20)
            .map(|k| (k as f64 * 1000.0, 0.2 - 0.005 * k as f64))
            .collect(),
    ));
    let image = write(&figure);
    assert_eq!((image.width, image.height), (900, 560));
    let (left, right, top, bottom) = frame(&image);
    let inside = image.count(left + 1..right, top + 1..bottom, |p| p == series_colour(0));
    assert!(
        inside > 500,
        "{inside} pixels of the series colour inside the frame"
    );

    let mut blank = figure.clone();
    blank.series.clear();
    let image = write(&blank);
    assert_eq!(
        image.count(0..900, 0..560, |p| p == series_colour(0)),
        0,
        "colour without a series"
    );
}

#[test]
fn a_band_is_drawn_in_the_series_colour_blended_with_the_white_page() {
    let mut figure = LineFigure::new("band", "x", "y");
    figure.y_range = Some((0.0, 1.0));
    let band = (0..=10)
        .map(|k| BandPoint {
            x: k as f64,
            lo: 0.2,
            hi: 0.8,
        })
        .collect();
    figure
        .series
        .push(Series::new("a", vec![(0.0, 0.5), (10.0, 0.5)]).with_band(band));
    let image = write(&figure);
    // Bands cover the page at 22% opacity.
    let blended = series_colour(0).map(|c| (255.0 * 0.78 + f64::from(c) * 0.22).round() as u8);
    let (left, right, top, bottom) = frame(&image);
    let band_pixels = image.count(left + 1..right, top + 1..bottom, |p| near(p, blended, 3));
    let area = ((right - left) * (bottom - top)) as usize;
    // The band spans 60% of the height; grid lines and the line itself take some of it.
    assert!(
        band_pixels > area / 2,
        "{band_pixels} of {area} pixels have the band colour {blended:?}"
    );
}

#[test]
fn a_reference_is_a_dashed_line_at_its_level() {
    let mut figure = LineFigure::new("reference", "x", "y");
    figure.y_range = Some((0.0, 1.0));
    figure
        .series
        .push(Series::new("a", vec![(0.0, 0.9), (1.0, 0.95)]));
    figure
        .references
        .push(Reference::new("before acting", 0.25));
    let image = write(&figure);
    let (left, right, top, bottom) = frame(&image);
    let expected = bottom as f64 - 0.25 * (bottom - top) as f64;
    let grey = |p: [u8; 3]| p == [70, 70, 70];
    let rows: Vec<u32> = (top..bottom)
        .filter(|&y| image.count(left..right, y..y + 1, grey) > (right - left) as usize / 3)
        .collect();
    assert!(!rows.is_empty(), "no reference row");
    for &row in &rows {
        assert!(
            (f64::from(row) - expected).abs() <= 2.0,
            "reference row {row}, expected {expected}"
        );
        let dashed = image.count(left + 1..right, row..row + 1, |p| !grey(p));
        assert!(dashed > 50, "row {row} has only {dashed} gaps: not dashed");
    }
}

#[test]
fn data_beyond_a_fixed_y_range_is_cut_at_the_frame_not_drawn_along_it() {
    let mut figure = LineFigure::new("clipped", "x", "y");
    figure.y_range = Some((0.0, 1.0));
    figure.legend = wsc_plots::LegendCorner::LowerRight;
    let points = vec![(0.0, 0.5), (1.0, 5.0), (2.0, 5.0), (3.0, 5.0), (4.0, 0.5)];
    figure.series.push(Series::new("a", points));
    let image = write(&figure);
    let (_, _, top, _) = frame(&image);
    let series = |p: [u8; 3]| p == series_colour(0);
    assert_eq!(
        image.count(0..image.width, 0..top, series),
        0,
        "drawn above the frame"
    );
    // Clamped points would draw a plateau across the top; cut lines only touch it twice.
    let along_top = image.count(0..image.width, top..top + 4, series);
    assert!(
        along_top < 60,
        "{along_top} series pixels along the top of the frame"
    );
}

#[test]
fn a_single_point_is_drawn_as_a_marker_where_it_lies() {
    let mut figure = LineFigure::new("one point", "x", "y");
    figure.y_range = Some((0.0, 2.0));
    figure.series.push(Series::new("a", vec![(7.0, 1.0)]));
    let image = write(&figure);
    let (left, right, top, bottom) = frame(&image);
    // A lone x is widened symmetrically, so the point is in the middle of the frame.
    let (x, y) = ((left + right) / 2, (top + bottom) / 2);
    let dot = image.count(x - 8..x + 9, y - 8..y + 9, |p| p == series_colour(0));
    assert!(dot > 40, "{dot} marker pixels around ({x}, {y})");
}

#[test]
fn no_data_gives_a_valid_png_with_axes_and_a_note() {
    let mut figure = LineFigure::new("nothing yet", "environment steps", "distance (m)");
    figure
        .series
        .push(Series::new("WSC", vec![(f64::NAN, 1.0)]));
    let image = write(&figure);
    assert_eq!((image.width, image.height), (900, 560));
    let (left, right, top, bottom) = frame(&image);
    let (x, y) = ((left + right) / 2, (top + bottom) / 2);
    let note = image.count(x - 80..x + 80, y - 15..y + 15, |p| p == [110, 110, 110]);
    assert!(note > 20, "{note} pixels of the 'no data yet' note");

    let empty = write(&LineFigure::new("", "", ""));
    assert_eq!((empty.width, empty.height), (900, 560));
}

#[test]
fn a_reversed_y_range_is_refused_and_nothing_is_written() {
    let mut figure = LineFigure::new("bad", "x", "y");
    figure.y_range = Some((1.0, 0.0));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.png");
    let error = write_line_figure(&figure, &path).unwrap_err();
    assert!(
        matches!(error, PlotError::Range { lo, hi } if lo == 1.0 && hi == 0.0),
        "{error}"
    );
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn a_long_title_is_made_smaller_to_fit_the_page_rather_than_cut_at_its_edges() {
    let title =
        "push1 (her): goal-space against true distance (Pearson -0.02, Spearman -0.03, 5100 steps)";
    let figure = LineFigure::new(title, "true goal distance (m)", "distance to the goal");
    let image = write(&figure);
    let (_, _, top, _) = frame(&image);
    let ink = |p: [u8; 3]| near(p, [20, 20, 20], 60);
    // Above the frame is the title alone: ink in it, and none in the margins at either side.
    let title_ink = image.count(0..image.width, 0..top, ink);
    assert!(title_ink > 500, "{title_ink} title pixels");
    let edges =
        image.count(0..8, 0..top, ink) + image.count(image.width - 8..image.width, 0..top, ink);
    assert_eq!(edges, 0, "the title runs into the page's edges");
}
