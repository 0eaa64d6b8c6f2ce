//! TensorBoard event files holding scalar summaries, so that a wsc run's metrics can be watched
//! with `tensorboard --logdir`.
//!
//! Written by hand because no maintained crate does it: `tensorboard-rs` (last release 0.5.9, March
//! 2022) says of itself that it is not active and brings a generated protobuf crate of 16k lines, and
//! `tfrecord` pulls in protobuf code generation, all for three small messages and a record framing.
//! The format is TensorFlow's: TFRecord framing with CRC-32C (`record.rs`, `crc32c.rs`) around
//! protobuf `Event` messages (`event.rs`).
//!
//! ```
//! use wsc_tensorboard::{unix_time_now, EventWriter};
//!
//! # fn main() -> Result<(), wsc_tensorboard::TensorBoardError> {
//! # let dir = tempfile::tempdir().expect("temp dir");
//! let mut writer = EventWriter::create(&dir.path().join("tensorboard"))?;
//! writer.add_scalar("loss/critic", 100, 0.25, unix_time_now())?;
//! writer.add_scalars(100, unix_time_now(), &[("eval/success", 0.5), ("eval/distance", 0.12)])?;
//! writer.flush()?;
//! # Ok(())
//! # }
//! ```

mod crc32c;
mod error;
mod event;
mod record;
mod writer;

pub use error::TensorBoardError;
pub use writer::{unix_time_now, EventWriter};
