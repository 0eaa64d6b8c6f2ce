//! Grids of captioned images: `preview.png` (dataset images, each with its factor values) and
//! `traversals.png` (one row per factor, one column per latent value). Images are enlarged by
//! repeating pixels, so what a model saw or drew is shown pixel for pixel.

use std::path::Path;

use plotters::element::BitMapElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::canvas::{paint, Area};
use crate::font::{self, line_height, text_size};
use crate::palette::{INK, MUTED};
use crate::{PlotError, RgbImage, RgbView};

const TITLE_SIZE: f64 = 24.0;
const LABEL_SIZE: f64 = 19.0;
/// Captions at 17 are 14.6 px letters: a factor caption fits under a 144 px tile.
const CAPTION_SIZE: f64 = 17.0;
/// Space around the figure and between cells.
const MARGIN: u64 = 16;
const GAP: u64 = 10;
/// Tiles get a thin grey border, so a white or a black image stays distinct from the page.
const BORDER: RGBColor = RGBColor(150, 150, 150);

/// Images in rows of `columns`, in order, with optional captions, row and column labels.
#[derive(Debug, Clone)]
pub struct ImageGrid<'a> {
    pub title: Option<String>,
    pub tiles: Vec<Tile<'a>>,
    pub columns: usize,
    /// Each image pixel becomes a `zoom` x `zoom` square.
    pub zoom: u32,
    /// Drawn left of each row, e.g. the factor a traversal row varies; at most one per row.
    pub row_labels: Vec<String>,
    /// Drawn above each column, e.g. the latent value; at most one per column.
    pub column_labels: Vec<String>,
}

impl<'a> ImageGrid<'a> {
    /// A grid with no title or labels.
    pub fn new(tiles: Vec<Tile<'a>>, columns: usize, zoom: u32) -> Self {
        ImageGrid {
            title: None,
            tiles,
            columns,
            zoom,
            row_labels: Vec::new(),
            column_labels: Vec::new(),
        }
    }
}

/// One image and the lines of text under it ("puck_x = 0.031 m").
#[derive(Debug, Clone)]
pub struct Tile<'a> {
    pub image: RgbView<'a>,
    pub caption: Vec<String>,
}

impl<'a> Tile<'a> {
    pub fn new(image: RgbView<'a>) -> Self {
        Tile {
            image,
            caption: Vec::new(),
        }
    }

    pub fn with_caption(mut self, caption: Vec<String>) -> Self {
        self.caption = caption;
        self
    }
}

/// Draws `grid` and writes it as a PNG at `path` (through `path.partial`).
pub fn write_image_grid(grid: &ImageGrid<'_>, path: &Path) -> Result<(), PlotError> {
    render_image_grid(grid)?.write_png(path)
}

/// Draws `grid` in memory; its size follows from the tiles, zoom, captions and labels.
pub fn render_image_grid(grid: &ImageGrid<'_>) -> Result<RgbImage, PlotError> {
    let layout = Layout::of(grid)?;
    paint(layout.width, layout.height, |root, _| {
        draw(root, grid, &layout)
    })
}

/// Where everything goes, in pixels.
struct Layout {
    width: u64,
    height: u64,
    rows: usize,
    /// Top of the title, of the column labels, and of the first row of cells.
    title_top: u64,
    column_labels_top: u64,
    cells_left: u64,
    cells_top: u64,
    cell_width: u64,
    cell_height: u64,
    /// The zoomed tile size that cells are made for; a tile sits in its cell's top left corner,
    /// its caption lines left-aligned under it.
    tile_width: u64,
    tile_height: u64,
}

impl Layout {
    fn of(grid: &ImageGrid<'_>) -> Result<Self, PlotError> {
        if grid.zoom == 0 {
            return Err(PlotError::Zero { what: "zoom" });
        }
        if grid.columns == 0 {
            return Err(PlotError::Zero {
                what: "column count",
            });
        }
        for (index, tile) in grid.tiles.iter().enumerate() {
            tile.image.check(|| format!("tile {index}"))?;
        }
        let rows = grid.tiles.len().div_ceil(grid.columns);
        let columns = grid.columns.min(grid.tiles.len());
        check_labels("row", grid.row_labels.len(), rows)?;
        check_labels("column", grid.column_labels.len(), grid.columns)?;

        let zoom = u64::from(grid.zoom);
        let tile_width = grid.tiles.iter().map(|t| u64::from(t.image.width) * zoom);
        let tile_width = tile_width.max().unwrap_or(0);
        let tile_height = grid.tiles.iter().map(|t| u64::from(t.image.height) * zoom);
        let tile_height = tile_height.max().unwrap_or(0);
        let caption_style = font::text(CAPTION_SIZE, INK);
        let label_style = font::text(LABEL_SIZE, INK);
        let mut caption_width = 0;
        let mut caption_lines = 0;
        for tile in &grid.tiles {
            caption_lines = caption_lines.max(tile.caption.len() as u64);
            for line in &tile.caption {
                caption_width = caption_width.max(u64::from(text_size(&caption_style, line)?.0));
            }
        }
        let cell_width = tile_width.max(caption_width);
        let cell_height = match caption_lines {
            0 => tile_height,
            n => tile_height + 6 + n * u64::from(line_height(CAPTION_SIZE)),
        };
        let mut row_label_width = 0;
        for label in &grid.row_labels {
            row_label_width = row_label_width.max(u64::from(text_size(&label_style, label)?.0));
        }

        let title_top = MARGIN;
        let mut y = MARGIN;
        let mut title_width = 0;
        if let Some(title) = &grid.title {
            title_width = u64::from(text_size(&font::bold(TITLE_SIZE, INK), title)?.0);
            y += u64::from(line_height(TITLE_SIZE)) + GAP;
        }
        let column_labels_top = y;
        if !grid.column_labels.is_empty() {
            y += u64::from(line_height(LABEL_SIZE)) + GAP / 2;
        }
        let cells_top = y;
        let cells_left = match row_label_width {
            0 => MARGIN,
            w => MARGIN + w + GAP,
        };
        let cells_width = match columns {
            0 => 0,
            n => n as u64 * cell_width + (n as u64 - 1) * GAP,
        };
        let cells_height = match rows {
            0 => u64::from(line_height(LABEL_SIZE)) * 3,
            n => n as u64 * cell_height + (n as u64 - 1) * GAP,
        };
        let width = (cells_left + cells_width).max(MARGIN + title_width) + MARGIN;
        // An empty grid still gets room for its "no data yet" note.
        let width = if rows == 0 { width.max(320) } else { width };
        Ok(Layout {
            width,
            height: cells_top + cells_height + MARGIN,
            rows,
            title_top,
            column_labels_top,
            cells_left,
            cells_top,
            cell_width,
            cell_height,
            tile_width,
            tile_height,
        })
    }

    /// The top left corner of cell (`row`, `column`).
    fn cell(&self, row: usize, column: usize) -> (i32, i32) {
        let x = self.cells_left + column as u64 * (self.cell_width + GAP);
        let y = self.cells_top + row as u64 * (self.cell_height + GAP);
        (x as i32, y as i32)
    }
}

fn check_labels(what: &'static str, given: usize, available: usize) -> Result<(), PlotError> {
    if given > available {
        return Err(PlotError::Labels {
            what,
            given,
            available,
        });
    }
    Ok(())
}

fn draw(root: &Area<'_>, grid: &ImageGrid<'_>, layout: &Layout) -> Result<(), PlotError> {
    if let Some(title) = &grid.title {
        let style = font::bold(TITLE_SIZE, INK).pos(Pos::new(HPos::Center, VPos::Top));
        let centre = (layout.width / 2) as i32;
        root.draw(&Text::new(
            title.as_str(),
            (centre, layout.title_top as i32),
            style,
        ))?;
    }
    if layout.rows == 0 {
        let style = font::text(LABEL_SIZE, MUTED).pos(Pos::new(HPos::Center, VPos::Center));
        let middle = (layout.cells_top + (layout.height - MARGIN - layout.cells_top) / 2) as i32;
        root.draw(&Text::new(
            "no data yet",
            ((layout.width / 2) as i32, middle),
            style,
        ))?;
        return Ok(());
    }
    let column_style = font::text(LABEL_SIZE, INK).pos(Pos::new(HPos::Center, VPos::Top));
    for (column, label) in grid.column_labels.iter().enumerate() {
        let (x, _) = layout.cell(0, column);
        let centre = x + (layout.tile_width / 2) as i32;
        let top = layout.column_labels_top as i32;
        root.draw(&Text::new(
            label.as_str(),
            (centre, top),
            column_style.clone(),
        ))?;
    }
    let row_style = font::text(LABEL_SIZE, INK).pos(Pos::new(HPos::Right, VPos::Center));
    for (row, label) in grid.row_labels.iter().enumerate() {
        let (x, y) = layout.cell(row, 0);
        let anchor = (x - GAP as i32, y + (layout.tile_height / 2) as i32);
        root.draw(&Text::new(label.as_str(), anchor, row_style.clone()))?;
    }
    let caption_style = font::text(CAPTION_SIZE, INK);
    for (index, tile) in grid.tiles.iter().enumerate() {
        let (x, y) = layout.cell(index / grid.columns, index % grid.columns);
        let (w, h) = (tile.image.width * grid.zoom, tile.image.height * grid.zoom);
        root.draw(&Rectangle::new(
            [(x - 1, y - 1), (x + w as i32, y + h as i32)],
            BORDER.stroke_width(1),
        ))?;
        let pixels = tile.image.zoomed(grid.zoom);
        let element = BitMapElement::with_owned_buffer((x, y), (w, h), pixels)
            .ok_or_else(|| PlotError::Drawing(format!("tile {index} does not fit its buffer")))?;
        root.draw(&element)?;
        let mut line_top = y + layout.tile_height as i32 + 6;
        for line in &tile.caption {
            root.draw(&Text::new(
                line.as_str(),
                (x, line_top),
                caption_style.clone(),
            ))?;
            line_top += line_height(CAPTION_SIZE) as i32;
        }
    }
    Ok(())
}
