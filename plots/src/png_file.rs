//! PNG bytes and files. Files are written as `NAME.partial` and renamed when complete, so that a
//! crash or a full disk never leaves a truncated figure that looks finished (a project invariant).

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use crate::{PlotError, RgbImage};

impl RgbImage {
    /// The image as PNG bytes (8-bit RGB, default compression).
    pub fn encode_png(&self) -> Result<Vec<u8>, PlotError> {
        let mut bytes = Vec::new();
        let mut encoder = png::Encoder::new(&mut bytes, self.width, self.height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(&self.pixels)?;
        writer.finish()?;
        Ok(bytes)
    }

    /// Writes the image as a PNG file at `path`, through `path.partial`.
    pub fn write_png(&self, path: &Path) -> Result<(), PlotError> {
        write_atomically(path, &self.encode_png()?)
    }
}

/// `path` with `.partial` appended to its file name (`curve.png` -> `curve.png.partial`).
pub fn partial_path(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".partial");
    PathBuf::from(name)
}

/// Writes `bytes` to `path.partial`, syncs it and renames it to `path`; on failure the partial file
/// is removed.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    let partial = partial_path(path);
    let written = (|| {
        let mut file = fs::File::create(&partial)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        drop(file);
        fs::rename(&partial, path)
    })();
    written.map_err(|source| {
        let _ = fs::remove_file(&partial);
        PlotError::Write {
            path: path.to_path_buf(),
            source,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_png_decodes_to_the_same_pixels_and_leaves_no_partial_file() {
        let image = RgbImage {
            width: 2,
            height: 1,
            pixels: vec![1, 2, 3, 250, 251, 252],
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("two.png");
        image.write_png(&path).unwrap();
        assert!(!partial_path(&path).exists());
        let decoder = png::Decoder::new(fs::File::open(&path).unwrap());
        let mut reader = decoder.read_info().unwrap();
        let mut pixels = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut pixels).unwrap();
        assert_eq!((info.width, info.height), (2, 1));
        assert_eq!(&pixels[..info.buffer_size()], &image.pixels[..]);
    }

    #[test]
    fn a_failed_write_names_the_path_and_leaves_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing-folder").join("a.png");
        let image = RgbImage {
            width: 1,
            height: 1,
            pixels: vec![0; 3],
        };
        let error = image.write_png(&path).unwrap_err();
        assert!(error.to_string().contains("missing-folder"), "{error}");
        assert!(!partial_path(&path).exists());
    }
}
