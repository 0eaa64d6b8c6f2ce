//! `wsc monitor` and the stats topics, read by our monitor and by the official Python zenoh client.

use std::process::Command;
use std::time::Duration;

use wsc_tests::{free_port, wait_until, workspace_binary, Process};

#[test]
fn stats_are_json_that_the_monitor_and_python_zenoh_read() {
    let dir = tempfile::tempdir().unwrap();
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let logs = dir.path();
    let mut router = Process::spawn(
        "router",
        "wsc",
        &[
            "router".into(),
            "--insecure".into(),
            "--listen".into(),
            endpoint.clone(),
        ],
        logs,
    );
    let port: u16 = endpoint.rsplit(':').next().unwrap().parse().unwrap();
    wait_until("the router", Duration::from_secs(20), || {
        std::net::TcpStream::connect(("127.0.0.1", port)).ok()
    });
    let offline = dir.path().join("run.toml");
    std::fs::write(&offline, "[vae]\nonline = false\n").unwrap();
    let mut replay = Process::spawn(
        "replay",
        "wsc-replay",
        &[
            "--run".into(),
            "mon".into(),
            "--connect".into(),
            endpoint.clone(),
            "--insecure".into(),
            "--state-dir".into(),
            dir.path().join("state").to_str().unwrap().into(),
            // Only its stats are read: no VAE to train.
            "--config".into(),
            offline.to_str().unwrap().into(),
        ],
        logs,
    );

    // The official Python client reads a record as plain JSON.
    let python = std::env::var("WSC_PYTHON").expect("WSC_PYTHON is set by deploy/setup");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/python/read_stats.py");
    let out = Command::new(python)
        .args([script, &endpoint, "mon", "replay", "30"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python zenoh reader failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(line["key"], "wsc/mon/stats/replay/replay");
    assert_eq!(line["record"]["role"], "replay");
    assert_eq!(
        line["record"]["protocol_version"],
        wsc_proto::PROTOCOL_VERSION
    );
    let record: wsc_proto::stats::StatsRecord =
        serde_json::from_value(line["record"].clone()).unwrap();
    assert_eq!(record.replay().map(|r| r.stored_transitions), Some(0));

    // `wsc monitor --once` shows the live replay with its limiter state.
    let out = Command::new(workspace_binary("wsc"))
        .args([
            "monitor",
            "--run",
            "mon",
            "--once",
            "--insecure",
            "--connect",
            &endpoint,
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let row = text
        .lines()
        .find(|l| l.contains("replay"))
        .unwrap_or_else(|| panic!("no replay row:\n{text}"));
    assert!(
        row.contains("yes") && row.contains("samples wait"),
        "{text}"
    );

    // After the replay stops, its token is gone and the monitor says so.
    assert!(replay.terminate(Duration::from_secs(20)).success());
    let out = Command::new(workspace_binary("wsc"))
        .args([
            "monitor",
            "--run",
            "mon",
            "--once",
            "--window",
            "0.5",
            "--insecure",
            "--connect",
            &endpoint,
        ])
        .output()
        .unwrap();
    assert!(!out.status.success(), "nothing is alive any more");
    assert!(String::from_utf8_lossy(&out.stderr).contains("no stats and no live process"));
    assert!(router.terminate(Duration::from_secs(20)).success());
}
