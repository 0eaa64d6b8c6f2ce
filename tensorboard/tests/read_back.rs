//! Event files read back by TensorBoard's own Python reader (the `tensorboard` package in the venv
//! that `deploy/setup` makes), which checks both CRCs of every record and parses the events with
//! protobuf: an independent check of the framing, the hand-written encoding and the file naming.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;
use wsc_tensorboard::{unix_time_now, EventWriter};

/// Prints, as JSON, every record of every event file in `argv[1]` (in name order) as TensorBoard's
/// record reader and protobuf see it, and the scalars TensorBoard's `EventAccumulator` collects from
/// the directory. Floats are printed as bit patterns so that the comparison is exact. The record
/// reader raises on a CRC mismatch or a truncated record, which fails the script.
const READER: &str = r#"
import json, os, struct, sys
from tensorboard.compat import tf
from tensorboard.compat.proto import event_pb2
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

assert tf.__version__ == "stub", "expected TensorBoard's own reader, not TensorFlow's"
f64 = lambda x: struct.unpack("<Q", struct.pack("<d", x))[0]
f32 = lambda x: struct.unpack("<I", struct.pack("<f", x))[0]
logdir = sys.argv[1]
files = []
for name in sorted(os.listdir(logdir)):
    reader = tf.pywrap_tensorflow.PyRecordReader_New(os.path.join(logdir, name))
    events = []
    while True:
        try:
            reader.GetNext()
        except tf.errors.OutOfRangeError:
            break
        record = reader.record()
        event = event_pb2.Event.FromString(record)
        events.append({
            "wall_time": f64(event.wall_time),
            "step": event.step,
            "file_version": event.file_version,
            "has_summary": event.HasField("summary"),
            "values": [[v.tag, v.WhichOneof("value"), f32(v.simple_value)] for v in event.summary.value],
            "reencodes_identically": event.SerializeToString() == record,
        })
    files.append({"name": name, "events": events})
accumulator = EventAccumulator(logdir)
accumulator.Reload()
scalars = {
    tag: [[s.step, f32(s.value), f64(s.wall_time)] for s in accumulator.Scalars(tag)]
    for tag in accumulator.Tags()["scalars"]
}
print(json.dumps({"files": files, "scalars": scalars}))
"#;

fn run_reader(logdir: &Path) -> Output {
    let python = std::env::var("WSC_PYTHON").unwrap_or_else(|_| {
        panic!("WSC_PYTHON is not set: run deploy/setup, which writes it into .cargo/config.toml")
    });
    Command::new(&python)
        .arg("-c")
        .arg(READER)
        .arg(logdir)
        .output()
        .unwrap_or_else(|error| panic!("cannot run {python}: {error}"))
}

fn read_back(logdir: &Path) -> Value {
    let output = run_reader(logdir);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "TensorBoard's reader failed ({}); is tensorboard installed (deploy/setup)?\n{stderr}",
        output.status
    );
    serde_json::from_slice(&output.stdout).unwrap_or_else(|error| {
        panic!(
            "reader printed no JSON ({error}):\n{}",
            String::from_utf8_lossy(&output.stdout)
        )
    })
}

/// One scalar event as written: wall time, step, and (tag, value) pairs.
type Written = (f64, i64, Vec<(&'static str, f64)>);

/// An event as TensorBoard should read it back: values as `f32`, non-finite ones left out, and no
/// event where none is left.
type Stored = (f64, i64, Vec<(&'static str, f32)>);

fn as_stored(written: &[Written]) -> Vec<Stored> {
    written
        .iter()
        .map(|(wall_time, step, scalars)| {
            let finite = scalars
                .iter()
                .map(|&(tag, value)| (tag, value as f32))
                .filter(|(_, value)| value.is_finite())
                .collect::<Vec<_>>();
            (*wall_time, *step, finite)
        })
        .filter(|(_, _, scalars)| !scalars.is_empty())
        .collect()
}

fn write_file(logdir: &Path, events: &[Written], flush: bool) -> f64 {
    let before = unix_time_now();
    let mut writer = EventWriter::create(logdir).expect("create event file");
    for (wall_time, step, scalars) in events {
        if let [(tag, value)] = scalars.as_slice() {
            writer
                .add_scalar(tag, *step, *value, *wall_time)
                .expect("add_scalar");
        } else {
            writer
                .add_scalars(*step, *wall_time, scalars)
                .expect("add_scalars");
        }
    }
    if flush {
        writer.flush().expect("flush");
    }
    before
}

#[test]
fn tensorboard_reads_back_every_scalar_of_a_resumed_run() {
    let dir = tempfile::tempdir().expect("temp dir");
    let logdir = dir.path().join("tensorboard");
    let t0 = 1_700_000_000.125;
    let mut first: Vec<Written> = Vec::new();
    for step in 0..5i64 {
        let t = t0 + step as f64;
        first.push((t, step, vec![("loss/critic", 1.0 / (step as f64 + 1.0))]));
        first.push((
            t + 0.5,
            step,
            vec![
                ("eval/success", step as f64 * 0.1),
                ("eval/distance", -(step as f64) * 1e-3),
                ("eval/nan", f64::NAN),
                ("zero", 0.0),
            ],
        ));
    }
    let second: Vec<Written> = vec![
        (
            t0 + 10.0,
            5,
            vec![("loss/critic", 0.01), ("eval/success", 1.0)],
        ),
        (t0 + 11.0, 1 << 40, vec![("loss/critic", 1e30)]),
        (t0 + 12.0, 1 << 41, vec![("loss/critic", f64::INFINITY)]), // left out entirely
    ];
    // The first writer is dropped without flush(), as an interrupted run's would be.
    let first_created = write_file(&logdir, &first, false);
    let second_created = write_file(&logdir, &second, true);
    let done = unix_time_now();

    let read = read_back(&logdir);
    let files = read["files"].as_array().expect("files");
    assert_eq!(files.len(), 2, "one file per writer: {files:?}");

    let mut expected_scalars: BTreeMap<&str, Vec<Value>> = BTreeMap::new();
    for (file, (written, created, next)) in files.iter().zip([
        (&first, first_created, second_created),
        (&second, second_created, done),
    ]) {
        let events = file["events"].as_array().expect("events");
        let header = &events[0];
        assert_eq!(header["file_version"], "brain.Event:2", "{header}");
        let header_time = f64::from_bits(header["wall_time"].as_u64().expect("wall_time"));
        assert!(
            (created..=next).contains(&header_time),
            "header wall time {header_time}"
        );
        assert_eq!(header["has_summary"], false);

        let kept = as_stored(written);
        assert_eq!(events.len(), 1 + kept.len(), "events of {}", file["name"]);
        for (event, (wall_time, step, scalars)) in events[1..].iter().zip(&kept) {
            let values: Vec<Value> = scalars
                .iter()
                .map(|&(tag, value)| serde_json::json!([tag, "simple_value", value.to_bits()]))
                .collect();
            let expected = serde_json::json!({
                "wall_time": wall_time.to_bits(),
                "step": step,
                "file_version": "",
                "has_summary": true,
                "values": values,
                "reencodes_identically": true,
            });
            assert_eq!(event, &expected, "in {}", file["name"]);
            for &(tag, value) in scalars {
                let point = serde_json::json!([step, value.to_bits(), wall_time.to_bits()]);
                expected_scalars.entry(tag).or_default().push(point);
            }
        }
        assert_eq!(header["reencodes_identically"], true);
    }
    let expected_scalars = serde_json::to_value(expected_scalars).expect("json");
    assert_eq!(
        read["scalars"], expected_scalars,
        "EventAccumulator's scalars"
    );
    assert!(read["scalars"].get("eval/nan").is_none());
}

#[test]
fn tensorboard_rejects_a_record_whose_crc_is_wrong() {
    // Guards the test above: it passing means the CRCs were checked, not ignored.
    let dir = tempfile::tempdir().expect("temp dir");
    write_file(dir.path(), &[(1.0, 1, vec![("x", 2.0)])], true);
    let path = fs::read_dir(dir.path())
        .expect("read dir")
        .next()
        .expect("one file")
        .expect("dir entry")
        .path();
    let mut bytes = fs::read(&path).expect("read event file");
    let last = bytes.len() - 5; // the last byte of the last record's data
    bytes[last] ^= 1;
    fs::write(&path, bytes).expect("write event file");

    let output = run_reader(dir.path());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success(), "corrupt file read without error");
    assert!(stderr.contains("failed event crc32 check"), "{stderr}");
}
