//! Image grids written to disk and read back: tiles pixel for pixel at their zoomed places, text
//! where the labels go, the empty grid, and refused input.

mod support;

use support::{read_png, Decoded};
use wsc_plots::{write_image_grid, ImageGrid, PlotError, RgbView, Tile};

/// A 2x2 tile whose four pixels are colours no other tile (and no text or border) uses.
fn tile_pixels(k: u8) -> Vec<u8> {
    (0..4u8)
        .flat_map(|p| [10 + 60 * k, 20 + 50 * p, 200 - 30 * k])
        .collect()
}

fn write(grid: &ImageGrid<'_>) -> Decoded {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("grid.png");
    write_image_grid(grid, &path).unwrap();
    read_png(&path)
}

/// Checks the zoomed copy of `source` (2x2) sits with its top left at `at`, and returns `at`.
fn assert_tile_at(image: &Decoded, source: &[u8], zoom: u32, at: (u32, u32)) {
    for y in 0..2 * zoom {
        for x in 0..2 * zoom {
            let p = ((y / zoom) * 2 + x / zoom) as usize * 3;
            let expected = [source[p], source[p + 1], source[p + 2]];
            assert_eq!(
                image.pixel(at.0 + x, at.1 + y),
                expected,
                "tile pixel ({x}, {y}) at {at:?}"
            );
        }
    }
}

#[test]
fn tiles_appear_pixel_for_pixel_at_their_zoomed_positions() {
    let sources: Vec<Vec<u8>> = (0..3).map(tile_pixels).collect();
    let tiles = sources
        .iter()
        .map(|s| Tile::new(RgbView::new(2, 2, s)))
        .collect();
    let zoom = 4;
    let image = write(&ImageGrid::new(tiles, 2, zoom));
    let corner = |k: usize| {
        let first = [sources[k][0], sources[k][1], sources[k][2]];
        image
            .find(first)
            .unwrap_or_else(|| panic!("tile {k} is missing"))
    };
    let (a, b, c) = (corner(0), corner(1), corner(2));
    for (k, at) in [a, b, c].into_iter().enumerate() {
        assert_tile_at(&image, &sources[k], zoom, at);
    }
    assert!(
        b.1 == a.1 && b.0 >= a.0 + 2 * zoom,
        "tile 1 at {b:?} is not right of {a:?}"
    );
    assert!(
        c.0 == a.0 && c.1 >= a.1 + 2 * zoom,
        "tile 2 at {c:?} is not under {a:?}"
    );
    // Two columns and two rows of 8 px tiles, plus margins and gaps, and no more.
    assert!(
        image.width > 16 && image.width < 100,
        "width {}",
        image.width
    );
    assert!(
        image.height > 16 && image.height < 100,
        "height {}",
        image.height
    );
}

#[test]
fn captions_and_labels_are_drawn_beside_their_tiles() {
    let source: Vec<u8> = [[250u8, 0, 250]; 48 * 48].concat();
    let tiles = (0..2)
        .map(|_| {
            Tile::new(RgbView::new(48, 48, &source))
                .with_caption(vec!["puck_x = 0.031 m".into(), "puck_y = 0.120 m".into()])
        })
        .collect();
    let mut grid = ImageGrid::new(tiles, 2, 3);
    grid.title = Some("preview".into());
    grid.row_labels = vec!["puck_x".into()];
    grid.column_labels = vec!["\u{2212}2".into(), "2".into()];
    let image = write(&grid);
    let (x, y) = image.find([250, 0, 250]).expect("the first tile");
    let dark = |p: [u8; 3]| p.iter().all(|&c| c < 80);
    let caption = image.count(x..x + 144, y + 145..y + 200, dark);
    let row_label = image.count(0..x.saturating_sub(2), y..y + 144, dark);
    let column_label = image.count(x..x + 144, y.saturating_sub(30)..y.saturating_sub(2), dark);
    let title = image.count(0..image.width, 0..y.saturating_sub(30), dark);
    assert!(caption > 50, "{caption} caption pixels");
    assert!(row_label > 20, "{row_label} row label pixels");
    assert!(column_label > 5, "{column_label} column label pixels");
    assert!(title > 20, "{title} title pixels");
}

#[test]
fn an_empty_grid_is_a_valid_png() {
    let mut grid = ImageGrid::new(Vec::new(), 4, 3);
    grid.title = Some("Push: dataset preview".into());
    let image = write(&grid);
    assert!(
        image.width >= 300 && image.height > 40,
        "{}x{}",
        image.width,
        image.height
    );
}

#[test]
fn a_tile_with_the_wrong_byte_count_is_refused_by_index() {
    let good = tile_pixels(0);
    let short = vec![0u8; 11];
    let grid = ImageGrid::new(
        vec![
            Tile::new(RgbView::new(2, 2, &good)),
            Tile::new(RgbView::new(2, 2, &short)),
        ],
        2,
        3,
    );
    let dir = tempfile::tempdir().unwrap();
    let error = write_image_grid(&grid, &dir.path().join("g.png")).unwrap_err();
    assert_eq!(
        error.to_string(),
        "tile 1 is 2x2 RGB, so 12 bytes, but has 11"
    );
}

#[test]
fn more_labels_than_rows_or_a_zero_zoom_are_refused() {
    let source = tile_pixels(0);
    let mut grid = ImageGrid::new(vec![Tile::new(RgbView::new(2, 2, &source))], 1, 3);
    grid.row_labels = vec!["a".into(), "b".into()];
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("g.png");
    let error = write_image_grid(&grid, &path).unwrap_err();
    assert!(
        matches!(
            error,
            PlotError::Labels {
                what: "row",
                given: 2,
                available: 1
            }
        ),
        "{error}"
    );
    grid.row_labels.clear();
    grid.zoom = 0;
    assert!(matches!(
        write_image_grid(&grid, &path),
        Err(PlotError::Zero { what: "zoom" })
    ));
}
