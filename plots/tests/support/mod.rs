//! Reading back what a figure wrote: the PNG decoded as a person's viewer would, and the pixel
//! searches the figure tests share. Each test crate uses part of it.

#![allow(dead_code)]

use std::fs;
use std::path::Path;

use wsc_plots::partial_path;

/// A decoded 8-bit RGB PNG.
pub struct Decoded {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<u8>,
}

impl Decoded {
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let at = 3 * (y as usize * self.width as usize + x as usize);
        [self.pixels[at], self.pixels[at + 1], self.pixels[at + 2]]
    }

    /// How many pixels in columns `xs` and rows `ys` satisfy `matches`.
    pub fn count(
        &self,
        xs: std::ops::Range<u32>,
        ys: std::ops::Range<u32>,
        matches: impl Fn([u8; 3]) -> bool,
    ) -> usize {
        let mut n = 0;
        for y in ys.start..ys.end.min(self.height) {
            for x in xs.start..xs.end.min(self.width) {
                if matches(self.pixel(x, y)) {
                    n += 1;
                }
            }
        }
        n
    }

    /// The first pixel, in reading order, that is exactly `colour`.
    pub fn find(&self, colour: [u8; 3]) -> Option<(u32, u32)> {
        (0..self.height)
            .flat_map(|y| (0..self.width).map(move |x| (x, y)))
            .find(|&(x, y)| self.pixel(x, y) == colour)
    }
}

/// Decodes the PNG at `path`, after checking the writer left no `.partial` file beside it.
pub fn read_png(path: &Path) -> Decoded {
    assert!(
        !partial_path(path).exists(),
        "{} is still there after the write",
        partial_path(path).display()
    );
    let dir = path.parent().expect("figure paths have a folder");
    let leftovers: Vec<_> = fs::read_dir(dir)
        .expect("the test folder is readable")
        .filter_map(|entry| entry.ok())
        .map(|entry| entry.file_name().to_string_lossy().into_owned())
        .filter(|name| name.ends_with(".partial"))
        .collect();
    assert!(leftovers.is_empty(), "partial files left: {leftovers:?}");
    let file = fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(file).read_info().expect("a PNG header");
    let mut pixels = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut pixels).expect("one PNG frame");
    assert_eq!(info.color_type, png::ColorType::Rgb, "figures are RGB");
    assert_eq!(info.bit_depth, png::BitDepth::Eight, "figures are 8-bit");
    pixels.truncate(info.buffer_size());
    Decoded {
        width: info.width,
        height: info.height,
        pixels,
    }
}

/// Whether every channel of `a` is within `tolerance` of `b`.
pub fn near(a: [u8; 3], b: [u8; 3], tolerance: u8) -> bool {
    a.iter().zip(b).all(|(x, y)| x.abs_diff(y) <= tolerance)
}
