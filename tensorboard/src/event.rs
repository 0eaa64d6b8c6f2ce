//! The `Event` protobuf messages that hold scalars, encoded by hand.
//!
//! Only three messages of TensorFlow's `event.proto` and `summary.proto` are needed, so a few lines of
//! wire format replace protobuf code generation:
//!
//! ```text
//! message Event   { double wall_time = 1; int64 step = 2; string file_version = 3; Summary summary = 5; }
//! message Summary { repeated Value value = 1; }
//! message Value   { string tag = 1; oneof value { float simple_value = 2; ... } }
//! ```
//!
//! Fields are written in field-number order and proto3 defaults are left out, which is the encoding
//! protobuf itself produces, so TensorBoard's parser re-encodes our bytes to the same bytes. The one
//! exception is `simple_value`: it is a member of a `oneof`, where presence is what tells the reader
//! the value is a scalar, so it is written even when it is 0.

/// The version string TensorBoard expects in the first event of a file.
pub const FILE_VERSION: &str = "brain.Event:2";

/// Wire types of the protobuf encoding.
const VARINT: u8 = 0;
const FIXED64: u8 = 1;
const LENGTH_DELIMITED: u8 = 2;
const FIXED32: u8 = 5;

/// The first record of an event file: when it was opened and which event format it holds.
pub fn file_version_event(wall_time: f64) -> Vec<u8> {
    let mut event = Vec::new();
    put_wall_time(&mut event, wall_time);
    put_bytes(&mut event, 3, FILE_VERSION.as_bytes());
    event
}

/// An event holding one summary with a scalar per `(tag, value)`.
pub fn scalars_event(wall_time: f64, step: i64, scalars: &[(&str, f32)]) -> Vec<u8> {
    let mut summary = Vec::new();
    let mut value = Vec::new();
    for &(tag, simple_value) in scalars {
        value.clear();
        if !tag.is_empty() {
            put_bytes(&mut value, 1, tag.as_bytes());
        }
        put_key(&mut value, 2, FIXED32);
        value.extend_from_slice(&simple_value.to_le_bytes());
        put_bytes(&mut summary, 1, &value);
    }
    let mut event = Vec::new();
    put_wall_time(&mut event, wall_time);
    if step != 0 {
        put_key(&mut event, 2, VARINT);
        // int64 is encoded as the two's complement u64, so a negative step takes ten bytes.
        put_varint(&mut event, step as u64);
    }
    put_bytes(&mut event, 5, &summary);
    event
}

fn put_wall_time(out: &mut Vec<u8>, wall_time: f64) {
    if wall_time.to_bits() != 0 {
        put_key(out, 1, FIXED64);
        out.extend_from_slice(&wall_time.to_le_bytes());
    }
}

fn put_key(out: &mut Vec<u8>, field: u32, wire_type: u8) {
    put_varint(out, u64::from(field << 3 | u32::from(wire_type)));
}

fn put_bytes(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    put_key(out, field, LENGTH_DELIMITED);
    put_varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

fn put_varint(out: &mut Vec<u8>, mut value: u64) {
    while value >= 0x80 {
        out.push((value as u8 & 0x7F) | 0x80);
        value >>= 7;
    }
    out.push(value as u8);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_version_event_bytes() {
        // 1.5 is 0x3FF8_0000_0000_0000 as a double.
        let mut expected = vec![0x09, 0, 0, 0, 0, 0, 0, 0xF8, 0x3F, 0x1A, 13];
        expected.extend_from_slice(b"brain.Event:2");
        assert_eq!(file_version_event(1.5), expected);
    }

    #[test]
    fn scalars_event_bytes() {
        // 2.0f32 is 0x4000_0000 and -0.5f32 is 0xBF00_0000.
        let value_a = [0x0A, 1, b'a', 0x15, 0, 0, 0, 0x40];
        let value_bc = [0x0A, 2, b'b', b'c', 0x15, 0, 0, 0, 0xBF];
        let mut expected = vec![0x09, 0, 0, 0, 0, 0, 0, 0xF8, 0x3F]; // wall_time 1.5
        expected.extend_from_slice(&[0x10, 0xAC, 0x02]); // step 300
        expected.extend_from_slice(&[0x2A, 2 + 8 + 2 + 9, 0x0A, 8]); // summary, first value
        expected.extend_from_slice(&value_a);
        expected.extend_from_slice(&[0x0A, 9]);
        expected.extend_from_slice(&value_bc);
        assert_eq!(
            scalars_event(1.5, 300, &[("a", 2.0), ("bc", -0.5)]),
            expected
        );
    }

    #[test]
    fn zero_step_time_and_empty_tag_are_left_out_but_zero_value_is_kept() {
        let expected = [0x2A, 7, 0x0A, 5, 0x15, 0, 0, 0, 0];
        assert_eq!(scalars_event(0.0, 0, &[("", 0.0)]), expected);
    }

    #[test]
    fn negative_step_is_a_ten_byte_varint() {
        let event = scalars_event(0.0, -1, &[]);
        let mut expected = vec![0x10];
        expected.extend_from_slice(&[0xFF; 9]);
        expected.extend_from_slice(&[0x01, 0x2A, 0]);
        assert_eq!(event, expected);
    }
}
