//! Trajectory figures written to disk and read back: the background enlarged pixel for pixel,
//! paths in their colour at their place, end markers, clipping, and refused input.

mod support;

use support::{read_png, Decoded};
use wsc_plots::{write_trajectory_figure, PlotError, RgbView, Trajectory, TrajectoryFigure};

/// A 4x4 background whose pixels all differ and are colours no path uses.
fn background() -> Vec<u8> {
    (0..16u8).flat_map(|p| [100 + p, 60 + 2 * p, 40]).collect()
}

fn figure<'a>(background: &'a [u8], trajectories: Vec<Trajectory>) -> TrajectoryFigure<'a> {
    TrajectoryFigure {
        title: "paths".into(),
        background: RgbView::new(4, 4, background),
        zoom: 10,
        trajectories,
        caption: vec!["colour: goal x (red) / goal y (blue)".into()],
    }
}

fn write(figure: &TrajectoryFigure<'_>) -> Decoded {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("interpret.png");
    write_trajectory_figure(figure, &path).unwrap();
    read_png(&path)
}

#[test]
fn the_background_is_enlarged_and_a_path_drawn_in_its_colour_with_an_end_marker() {
    let pixels = background();
    // Along the boundary between background rows 1 and 2, from x = 0.5 to x = 3.5.
    let red = Trajectory {
        points: vec![(0.5, 2.0), (2.0, 2.0), (3.5, 2.0)],
        colour: [255, 0, 0],
    };
    let image = write(&figure(&pixels, vec![red]));
    let (left, top) = image.find([100, 60, 40]).expect("background pixel (0, 0)");
    // Rows 0 and 3 are away from the path: every zoomed pixel matches its source.
    for row in [0u32, 3] {
        for column in 0..4u32 {
            let p = (row * 4 + column) as usize * 3;
            let expected = [pixels[p], pixels[p + 1], pixels[p + 2]];
            for dy in 0..10 {
                for dx in 0..10 {
                    let at = (left + column * 10 + dx, top + row * 10 + dy);
                    assert_eq!(
                        image.pixel(at.0, at.1),
                        expected,
                        "background ({column}, {row}) at {at:?}"
                    );
                }
            }
        }
    }
    let on_path = image.count(left + 8..left + 30, top + 18..top + 23, |p| {
        p == [255, 0, 0]
    });
    assert!(on_path > 40, "{on_path} path pixels along y = 2.0");
    let off_path = image.count(left..left + 40, top..top + 14, |p| p == [255, 0, 0]);
    assert_eq!(off_path, 0, "path colour away from the path");
    let (end_x, end_y) = (left + 35, top + 20);
    let marker = image.count(end_x - 6..end_x + 7, end_y - 6..end_y + 7, |p| {
        p == [255, 0, 0]
    });
    assert!(
        marker > 60,
        "{marker} end-marker pixels around ({end_x}, {end_y})"
    );
}

#[test]
fn paths_are_clipped_to_the_image() {
    let pixels = background();
    let outside = Trajectory {
        points: vec![(-30.0, -30.0), (-10.0, -20.0), (-2.0, -1.0)],
        colour: [0, 255, 0],
    };
    let image = write(&figure(&pixels, vec![outside]));
    let green = image.count(0..image.width, 0..image.height, |p| p == [0, 255, 0]);
    let first = image.find([0, 255, 0]);
    let background_at = image.find([100, 60, 40]);
    assert_eq!(
        green, 0,
        "a path outside the background drew {green} pixels, from {first:?}; background at {background_at:?}"
    );
}

#[test]
fn no_paths_still_gives_the_background_and_caption() {
    let pixels = background();
    let image = write(&figure(&pixels, Vec::new()));
    assert!(image.find([100, 60, 40]).is_some());
    let (left, top) = image.find([100, 60, 40]).unwrap();
    let caption = image.count(0..image.width, top + 41..image.height, |p| {
        p.iter().all(|&c| c < 80)
    });
    assert!(
        caption > 50,
        "{caption} caption pixels; figure {}x{} at ({left}, {top})",
        image.width,
        image.height
    );
}

#[test]
fn a_wrong_background_or_a_zero_zoom_is_refused() {
    let short = vec![0u8; 47];
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.png");
    let error = write_trajectory_figure(&figure(&short, Vec::new()), &path).unwrap_err();
    assert_eq!(
        error.to_string(),
        "background is 4x4 RGB, so 48 bytes, but has 47"
    );
    let pixels = background();
    let mut zero = figure(&pixels, Vec::new());
    zero.zoom = 0;
    assert!(matches!(
        write_trajectory_figure(&zero, &path),
        Err(PlotError::Zero { what: "zoom" })
    ));
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}
