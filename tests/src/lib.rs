//! Helpers for the end-to-end tests in `tests/tests/`, which run the workspace's real binaries.
//!
//! Cargo only hands a package the paths of its *own* binaries, so these tests find the others next to
//! the test executable (`target/<profile>/`). `deploy/test` builds every binary before testing.
//!
//! * [`Process`]: a spawned binary with its log file, SIGTERM/SIGKILL and bounded waits.
//! * [`StatsWatch`]: a real zenoh client that collects every process's stats records.
//! * [`free_port`] and [`wait_until`]: loopback ports and polling with a deadline and a reason.

use std::collections::HashMap;
use std::fs;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use wsc_proto::stats::StatsRecord;
use zenoh::{Session, Wait};

/// Path of a workspace binary in the same target profile as this test.
pub fn workspace_binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let profile_dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("test lives in target/<profile>/deps");
    let path = profile_dir.join(name);
    assert!(
        path.exists(),
        "{} is not built; run `cargo build --workspace --bins` (deploy/test does)",
        path.display()
    );
    path
}

/// A port the OS just handed out on 127.0.0.1 (zenoh's own tests do the same).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("binding an ephemeral port")
}

/// Polls `check` until it returns `Some` or `timeout` passes; panics naming `what`.
pub fn wait_until<T>(what: &str, timeout: Duration, mut check: impl FnMut() -> Option<T>) -> T {
    let end = Instant::now() + timeout;
    loop {
        if let Some(v) = check() {
            return v;
        }
        assert!(
            Instant::now() < end,
            "timed out after {timeout:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// A running binary whose stdout and stderr go to `<log_dir>/<name>.log`.
pub struct Process {
    pub name: String,
    pub log: PathBuf,
    child: Child,
}

impl Process {
    pub fn spawn(name: &str, binary: &str, args: &[String], log_dir: &Path) -> Self {
        Self::spawn_in(None, name, binary, args, log_dir)
    }

    /// Like [`Process::spawn`], inside network namespace `namespace` (`ip netns exec`) when given.
    pub fn spawn_in(
        namespace: Option<&str>,
        name: &str,
        binary: &str,
        args: &[String],
        log_dir: &Path,
    ) -> Self {
        let log = log_dir.join(format!("{name}.log"));
        let out = fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)
            .expect("log file");
        let mut command = match namespace {
            Some(ns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", ns]).arg(workspace_binary(binary));
                c
            }
            None => Command::new(workspace_binary(binary)),
        };
        let child = command
            .args(args)
            .stdin(Stdio::null())
            .stdout(out.try_clone().expect("log file"))
            .stderr(out)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {binary}: {e}"));
        Self {
            name: name.to_string(),
            log,
            child,
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    pub fn log_text(&self) -> String {
        fs::read_to_string(&self.log).unwrap_or_default()
    }

    pub fn signal(&self, signal: &str) {
        let status = Command::new("kill")
            .args([format!("-{signal}"), self.pid().to_string()])
            .status()
            .expect("running kill");
        assert!(status.success(), "kill -{signal} {} failed", self.name);
    }

    /// SIGTERM, then waits at most `timeout` for the exit status.
    pub fn terminate(&mut self, timeout: Duration) -> ExitStatus {
        self.signal("TERM");
        self.wait(timeout)
    }

    pub fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let end = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().expect("waiting for a child") {
                return status;
            }
            if Instant::now() >= end {
                let _ = self.child.kill();
                panic!(
                    "{} did not exit within {timeout:?}; its log:\n{}",
                    self.name,
                    self.log_text()
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        // A failing test must not leave processes behind.
        self.kill();
    }
}

/// Runs `wsc ARGS`, panicking with its stderr if it fails.
pub fn wsc(args: &[&str]) {
    let out = Command::new(workspace_binary("wsc"))
        .args(args)
        .output()
        .expect("running wsc");
    assert!(
        out.status.success(),
        "wsc {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Small but real phase-1 outputs: a push1 dataset, a briefly trained encoder and VAE.
pub struct Phase1 {
    pub disentangle: PathBuf,
    pub vae: PathBuf,
    pub goals: PathBuf,
}

impl Phase1 {
    pub fn make(root: &Path) -> Self {
        let data = root.join("data");
        let disentangle = root.join("disentangle");
        let vae = root.join("vae");
        let s = |p: &Path| p.to_str().expect("UTF-8 temp path").to_string();
        wsc(&[
            "dataset",
            "--env",
            "push1",
            "--images",
            "32",
            "--pairs",
            "64",
            "--out",
            &s(&data),
        ]);
        wsc(&[
            "disentangle",
            "--data",
            &s(&data),
            "--out",
            &s(&disentangle),
            "--iters",
            "2",
            "--eval-every",
            "2",
        ]);
        wsc(&[
            "vae",
            "--data",
            &s(&data),
            "--out",
            &s(&vae),
            "--epochs",
            "1",
            "--batches-per-epoch",
            "2",
            "--latents",
            "16",
        ]);
        Self {
            disentangle,
            vae,
            goals: data.join("eval.npz"),
        }
    }

    /// The actor flags that point at these outputs.
    pub fn actor_args(&self) -> Vec<String> {
        let s = |p: &Path| p.to_str().expect("UTF-8 temp path").to_string();
        vec![
            "--disentangle".into(),
            s(&self.disentangle),
            "--vae".into(),
            s(&self.vae),
            "--goals".into(),
            s(&self.goals),
        ]
    }
}

/// Latest stats record per `<role>/<id>` of one run, collected by a zenoh client.
pub struct StatsWatch {
    pub session: Session,
    latest: Arc<Mutex<HashMap<String, StatsRecord>>>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl StatsWatch {
    pub fn connect(endpoint: &str, run: &str) -> Self {
        let session = wsc_node::network::NetworkArgs::client_of(endpoint)
            .open("client")
            .expect("test client session");
        let latest = Arc::new(Mutex::new(HashMap::new()));
        let sink = latest.clone();
        let key = wsc_proto::topics::Topics::new(run).unwrap().all_stats();
        let subscriber = session
            .declare_subscriber(key)
            .callback(move |sample| {
                if let Ok(r) = StatsRecord::from_json(&sample.payload().to_bytes()) {
                    sink.lock()
                        .unwrap()
                        .insert(format!("{}/{}", r.role, r.id), r);
                }
            })
            .wait()
            .expect("stats subscriber");
        Self {
            session,
            latest,
            _subscriber: subscriber,
        }
    }

    /// The latest value `key` of process `who` ("replay/replay", "actor/actor-0", ...).
    pub fn value(&self, who: &str, key: &str) -> Option<f64> {
        self.latest
            .lock()
            .unwrap()
            .get(who)
            .and_then(|r| r.values.get(key).copied())
    }

    /// Waits until `who` reports `key >= at_least`; returns the value.
    pub fn wait_for(&self, who: &str, key: &str, at_least: f64, timeout: Duration) -> f64 {
        wait_until(
            &format!("{who} to report {key} >= {at_least}"),
            timeout,
            || self.value(who, key).filter(|&v| v >= at_least),
        )
    }

    pub fn forget(&self, who: &str) {
        self.latest.lock().unwrap().remove(who);
    }
}
