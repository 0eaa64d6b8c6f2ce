//! `Vec<f32>` on the wire as one byte string of little-endian values (`#[serde(with = "f32_bytes")]`).
//!
//! bincode writes a `Vec<f32>` element by element through serde, and reads it back the same way: a
//! function call per number. A batch of 1024 transitions carries about half a million of them, and
//! the learner's batch fetch (decoding plus building tensors) took 3.5 ms of a 38 ms update at batch
//! 1024 that way, and 1.1 ms as byte strings (`wsc bench sac`, bench/RESULTS.md).
//! As one byte string both directions are a memory copy (on little-endian machines; elsewhere a loop
//! over the values). On the wire it is a `u64` byte count followed by the values' bytes, 4 per value.

use serde::{de, Deserializer, Serializer};

pub fn serialize<S: Serializer>(values: &[f32], serializer: S) -> Result<S::Ok, S::Error> {
    if cfg!(target_endian = "little") {
        // SAFETY: u8 has alignment 1 and every f32 is 4 initialised bytes, so the slice's memory
        // read as bytes is valid for its whole length; on little-endian targets those bytes are the
        // values' little-endian encoding. The borrow keeps `values` alive for the call.
        let bytes =
            unsafe { std::slice::from_raw_parts(values.as_ptr().cast::<u8>(), values.len() * 4) };
        serializer.serialize_bytes(bytes)
    } else {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        serializer.serialize_bytes(&bytes)
    }
}

pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<f32>, D::Error> {
    deserializer.deserialize_bytes(F32Visitor)
}

struct F32Visitor;

impl<'de> de::Visitor<'de> for F32Visitor {
    type Value = Vec<f32>;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a byte string of little-endian f32 values")
    }

    fn visit_bytes<E: de::Error>(self, bytes: &[u8]) -> Result<Vec<f32>, E> {
        if !bytes.len().is_multiple_of(4) {
            return Err(E::custom(format!(
                "{} bytes of f32 values: not a multiple of 4",
                bytes.len()
            )));
        }
        let n = bytes.len() / 4;
        if cfg!(target_endian = "little") {
            let mut values = vec![0f32; n];
            // SAFETY: `values` owns 4n initialised bytes, `bytes` holds 4n, the two do not overlap,
            // and any bit pattern is a valid f32; little-endian bytes are the in-memory layout here.
            unsafe {
                std::ptr::copy_nonoverlapping(
                    bytes.as_ptr(),
                    values.as_mut_ptr().cast::<u8>(),
                    bytes.len(),
                );
            }
            Ok(values)
        } else {
            Ok(bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect())
        }
    }

    fn visit_byte_buf<E: de::Error>(self, bytes: Vec<u8>) -> Result<Vec<f32>, E> {
        self.visit_bytes(&bytes)
    }
}

#[cfg(test)]
mod tests {
    use serde::{Deserialize, Serialize};

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Holder(#[serde(with = "super")] Vec<f32>);

    #[test]
    fn values_survive_bit_for_bit_as_little_endian_bytes() {
        let values = Holder(vec![0.0, -1.5, f32::MIN_POSITIVE, f32::MAX, 1e-40]);
        let bytes = bincode::serialize(&values).unwrap();
        assert_eq!(
            bytes.len(),
            8 + 4 * 5,
            "a u64 byte count, then 4 bytes per value"
        );
        assert_eq!(bytes[..8], 20u64.to_le_bytes());
        assert_eq!(bytes[12..16], (-1.5f32).to_le_bytes());
        assert_eq!(bincode::deserialize::<Holder>(&bytes).unwrap(), values);
    }

    #[test]
    fn a_byte_count_that_is_not_a_multiple_of_four_is_refused() {
        let mut bytes = 3u64.to_le_bytes().to_vec();
        bytes.extend([1, 2, 3]);
        let err = bincode::deserialize::<Holder>(&bytes).unwrap_err();
        assert!(err.to_string().contains("not a multiple of 4"), "{err}");
    }
}
