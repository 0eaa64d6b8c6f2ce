//! TFRecord framing: how TensorFlow (and so TensorBoard) delimits records in a file.

use std::io::{self, Write};

use crate::crc32c::masked_crc32c;

/// Writes one record: the data's length (u64 little-endian), the masked CRC-32C of those 8 bytes,
/// the data, and the masked CRC-32C of the data. The length has its own CRC so that a reader can
/// trust it before reading that many bytes.
pub fn write_record<W: Write>(out: &mut W, data: &[u8]) -> io::Result<()> {
    let length = (data.len() as u64).to_le_bytes();
    out.write_all(&length)?;
    out.write_all(&masked_crc32c(&length).to_le_bytes())?;
    out.write_all(data)?;
    out.write_all(&masked_crc32c(data).to_le_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn record_is_length_crc_data_crc() {
        let mut out = Vec::new();
        write_record(&mut out, b"abc").expect("writing to a Vec cannot fail");
        assert_eq!(out.len(), 8 + 4 + 3 + 4);
        assert_eq!(out[..8], 3u64.to_le_bytes());
        assert_eq!(out[8..12], masked_crc32c(&3u64.to_le_bytes()).to_le_bytes());
        assert_eq!(&out[12..15], b"abc");
        assert_eq!(out[15..], masked_crc32c(b"abc").to_le_bytes());
    }
}
