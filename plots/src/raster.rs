//! RGB pixel buffers: the borrowed images figures take in and the owned image they give back.

use crate::PlotError;

/// A borrowed 8-bit RGB image, rows top to bottom, 3 bytes per pixel (as the cameras and the
/// generator produce them).
#[derive(Debug, Clone, Copy)]
pub struct RgbView<'a> {
    pub width: u32,
    pub height: u32,
    pub pixels: &'a [u8],
}

impl<'a> RgbView<'a> {
    pub fn new(width: u32, height: u32, pixels: &'a [u8]) -> Self {
        RgbView {
            width,
            height,
            pixels,
        }
    }

    /// Refuses a buffer whose length is not `width * height * 3`, naming the image as `what`.
    pub(crate) fn check(&self, what: impl FnOnce() -> String) -> Result<(), PlotError> {
        let expected = self.width as usize * self.height as usize * 3;
        if self.width == 0 || self.height == 0 || self.pixels.len() != expected {
            return Err(PlotError::ImageBytes {
                what: what(),
                width: self.width,
                height: self.height,
                expected,
                actual: self.pixels.len(),
            });
        }
        Ok(())
    }

    /// Each pixel repeated `zoom` times in both directions (nearest neighbour, so the model's
    /// pixels stay visible as pixels rather than being smoothed into something it did not draw).
    pub(crate) fn zoomed(&self, zoom: u32) -> Vec<u8> {
        let (w, z) = (self.width as usize, zoom as usize);
        let row_bytes = w * z * 3;
        let mut out = Vec::with_capacity(row_bytes * self.height as usize * z);
        for row in self.pixels.chunks_exact(w * 3) {
            let start = out.len();
            for pixel in row.chunks_exact(3) {
                for _ in 0..z {
                    out.extend_from_slice(pixel);
                }
            }
            for _ in 1..z {
                out.extend_from_within(start..start + row_bytes);
            }
        }
        out
    }
}

/// A drawn figure: 8-bit RGB, rows top to bottom.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<u8>,
}

impl RgbImage {
    /// The colour at column `x`, row `y`; `None` outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let at = 3 * (y as usize * self.width as usize + x as usize);
        Some([self.pixels[at], self.pixels[at + 1], self.pixels[at + 2]])
    }

    pub fn view(&self) -> RgbView<'_> {
        RgbView::new(self.width, self.height, &self.pixels)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zoom_repeats_each_pixel_in_a_square() {
        // 2x1: red, blue.
        let pixels = [255, 0, 0, 0, 0, 255];
        let zoomed = RgbView::new(2, 1, &pixels).zoomed(2);
        let image = RgbImage {
            width: 4,
            height: 2,
            pixels: zoomed,
        };
        for y in 0..2 {
            assert_eq!(image.pixel(0, y), Some([255, 0, 0]));
            assert_eq!(image.pixel(1, y), Some([255, 0, 0]));
            assert_eq!(image.pixel(2, y), Some([0, 0, 255]));
            assert_eq!(image.pixel(3, y), Some([0, 0, 255]));
        }
        assert_eq!(image.pixel(4, 0), None);
    }

    #[test]
    fn a_short_buffer_is_refused_with_its_sizes() {
        let error = RgbView::new(2, 2, &[0; 11])
            .check(|| "tile 0".into())
            .unwrap_err();
        assert_eq!(
            error.to_string(),
            "tile 0 is 2x2 RGB, so 12 bytes, but has 11"
        );
    }
}
