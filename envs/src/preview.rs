//! `preview.png`: a grid of dataset images, each enlarged and captioned with its factor values, so a
//! person can check at a glance that images and factors agree.

use std::io::Write;

/// The PNG encoder's error, for callers that draw their own canvases with [`write_rgb_png`].
pub use png::EncodingError as PngError;

use crate::font::{draw_text, CELL_WIDTH, LINE_HEIGHT};
use crate::scene::IMAGE_SIZE;

/// Each 48x48 image is drawn this many times larger.
pub const ZOOM: usize = 3;
/// Captions are drawn with font pixels this large.
pub const TEXT_SCALE: usize = 2;
const PAD: usize = 6;

/// Renders up to `columns * rows` images (in order) with captions `names[k]=value`.
pub fn preview_png(
    images: &[u8],
    factors: &[f32],
    names: &[String],
    columns: usize,
    rows: usize,
    out: impl Write,
) -> Result<(), png::EncodingError> {
    let k = names.len();
    let count = (images.len() / (IMAGE_SIZE * IMAGE_SIZE * 3)).min(columns * rows);
    let tile_w = IMAGE_SIZE * ZOOM;
    let caption_h = k * LINE_HEIGHT * TEXT_SCALE;
    let cell_w = tile_w + PAD;
    let cell_h = tile_w + caption_h + 2 * PAD;
    let rows_used = count.div_ceil(columns).max(1);
    let (width, height) = (columns * cell_w + PAD, rows_used * cell_h + PAD);
    let mut canvas = vec![24u8; width * height * 3];
    for i in 0..count {
        let (ox, oy) = (PAD + (i % columns) * cell_w, PAD + (i / columns) * cell_h);
        let image = &images[i * IMAGE_SIZE * IMAGE_SIZE * 3..(i + 1) * IMAGE_SIZE * IMAGE_SIZE * 3];
        draw_zoomed(&mut canvas, width, ox, oy, image, ZOOM);
        let max_chars = tile_w / (CELL_WIDTH * TEXT_SCALE);
        for (j, name) in names.iter().enumerate() {
            let value = factors[i * k + j];
            let text = format!("{name}={}", format_value(value));
            let text: String = text.chars().take(max_chars).collect();
            let y = oy + tile_w + PAD / 2 + j * LINE_HEIGHT * TEXT_SCALE;
            draw_text(
                &mut canvas,
                width,
                ox,
                y,
                &text,
                TEXT_SCALE,
                [235, 235, 235],
            );
        }
    }
    write_rgb_png(width, height, &canvas, out)
}

/// Copies one 48x48 RGB image into an RGB canvas `width` pixels wide, top-left at (ox, oy), each pixel
/// drawn as a `zoom` x `zoom` square.
pub fn draw_zoomed(
    canvas: &mut [u8],
    width: usize,
    ox: usize,
    oy: usize,
    image: &[u8],
    zoom: usize,
) {
    let tile = IMAGE_SIZE * zoom;
    for y in 0..tile {
        for x in 0..tile {
            let src = 3 * ((y / zoom) * IMAGE_SIZE + x / zoom);
            let dst = 3 * ((oy + y) * width + ox + x);
            canvas[dst..dst + 3].copy_from_slice(&image[src..src + 3]);
        }
    }
}

/// Encodes an 8-bit RGB canvas (rows top to bottom) as PNG.
pub fn write_rgb_png(
    width: usize,
    height: usize,
    rgb: &[u8],
    out: impl Write,
) -> Result<(), png::EncodingError> {
    let mut encoder = png::Encoder::new(out, width as u32, height as u32);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(rgb)?;
    writer.finish()
}

fn format_value(v: f32) -> String {
    if v.fract() == 0.0 && v.abs() < 100.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.3}")
    }
}
