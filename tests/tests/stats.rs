//! The stats watcher against hostile records on a real zenoh network: records that do not decode, that
//! are of another schema version, or that claim a role or id other than their key's are counted and
//! dropped, and never replace what was seen.

use std::time::Duration;

use wsc_node::network::{Mode, NetworkArgs};
use wsc_node::stats::StatsWatcher;
use wsc_proto::stats::{ActorStats, ReplayStats, RoleStats, StatsRecord};
use wsc_proto::topics::{Role, Topics};
use wsc_tests::{free_port, wait_until, Process};
use zenoh::Wait;

#[test]
fn forged_malformed_and_foreign_records_are_counted_and_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut router = Process::spawn(
        "router",
        "wsc",
        &[
            "router".into(),
            "--insecure".into(),
            "--listen".into(),
            endpoint.clone(),
        ],
        dir.path(),
    );
    wait_until("the router", Duration::from_secs(20), || {
        std::net::TcpStream::connect(("127.0.0.1", port)).ok()
    });
    let topics = Topics::new("hostile").unwrap();
    let reader = NetworkArgs::insecure_client_of(&endpoint)
        .open(Mode::Client)
        .unwrap();
    let watcher = StatsWatcher::subscribe(&reader, Some(&topics)).unwrap();
    let writer = NetworkArgs::insecure_client_of(&endpoint)
        .open(Mode::Client)
        .unwrap();
    let put = |key: String, bytes: Vec<u8>| writer.put(key, bytes).wait().unwrap();
    let replay_key = topics.stats(Role::Replay, "replay").unwrap();
    let good = StatsRecord::new(
        "replay",
        1.0,
        RoleStats::Replay(ReplayStats {
            stored_transitions: 7,
            ..Default::default()
        }),
    );
    // Subscriptions take a moment to reach the router: repeat the good record until it is seen.
    wait_until("the good record", Duration::from_secs(20), || {
        put(replay_key.clone(), good.to_json());
        std::thread::sleep(Duration::from_millis(50));
        watcher.latest(Role::Replay, "replay")
    });

    // An actor's record on the replay's key, a replay record claiming another id, garbage, and a record
    // of another schema version.
    let actor = StatsRecord::new("replay", 2.0, RoleStats::Actor(ActorStats::default()));
    let mut other_id = good.clone();
    other_id.id = "impostor".into();
    let mut old_schema: serde_json::Value = serde_json::from_slice(&good.to_json()).unwrap();
    old_schema["schema_version"] = 1.into();
    old_schema["values"]["stored_transitions"] = 99.into();
    put(replay_key.clone(), actor.to_json());
    put(replay_key.clone(), other_id.to_json());
    put(replay_key.clone(), b"{ not json".to_vec());
    put(replay_key.clone(), old_schema.to_string().into_bytes());
    wait_until("four dropped records", Duration::from_secs(20), || {
        (watcher.bad_records() >= 4).then_some(())
    });
    assert_eq!(watcher.bad_records(), 4);
    let seen = watcher.latest(Role::Replay, "replay").unwrap();
    assert_eq!(seen, good, "a dropped record replaced the good one");
    assert!(watcher.latest(Role::Actor, "replay").is_none());
    assert!(watcher.latest(Role::Replay, "impostor").is_none());
    drop(watcher);
    wsc_node::network::close(reader);
    wsc_node::network::close(writer);
    router.terminate(Duration::from_secs(10));
}
