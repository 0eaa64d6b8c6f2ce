//! Every binary of the architecture exists; the ones whose work is not built yet say so and fail,
//! rather than pretending to run.

use std::process::Command;

use wsc_tests::workspace_binary;

#[test]
fn loop_binaries_refuse_plainly_until_they_are_built() {
    for name in ["wsc-actor", "wsc-replay", "wsc-learner"] {
        let out = Command::new(workspace_binary(name)).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{name}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("not implemented"), "{name}: {err}");
    }
}

#[test]
fn wsc_answers_help() {
    let out = Command::new(workspace_binary("wsc"))
        .arg("--help")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for command in ["envs", "dataset", "bench"] {
        assert!(text.contains(command), "{text}");
    }
}
