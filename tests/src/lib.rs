//! Helpers for the end-to-end tests in `tests/tests/`, which run the workspace's real binaries.
//!
//! Cargo only hands a package the paths of its *own* binaries, so these tests find the others next to
//! the test executable (`target/<profile>/`). `deploy/test` builds every binary before testing.
//!
//! * [`Process`]: a spawned binary with its log file, SIGTERM/SIGKILL and bounded waits.
//! * [`StatsWatch`]: a real zenoh client that reads every process's typed stats, with typed waits.
//! * [`tensorboard_scalars`]: what TensorBoard's own reader finds in a run folder.
//! * [`free_port`] and [`wait_until`]: loopback ports and polling with a deadline and a reason.

use std::fs;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use wsc_node::network::Mode;
use wsc_node::stats::StatsWatcher;
use wsc_proto::stats::{ActorStats, LearnerStats, ReplayStats};
use wsc_proto::topics::Role;
use zenoh::Session;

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
            &PHASE1_VAE_LATENTS.to_string(),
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

/// The latent size of [`Phase1::make`]'s VAE.
pub const PHASE1_VAE_LATENTS: u32 = 16;

/// The latest stats of every process of one run, seen by a zenoh client of the test's router.
pub struct StatsWatch {
    pub session: Session,
    watcher: StatsWatcher,
}

impl StatsWatch {
    /// A plain-TCP client of `endpoint`.
    pub fn connect(endpoint: &str, run: &str) -> Self {
        Self::connect_with(
            &wsc_node::network::NetworkArgs::insecure_client_of(endpoint),
            run,
        )
    }

    /// A client with `network`'s endpoint and credentials.
    pub fn connect_with(network: &wsc_node::network::NetworkArgs, run: &str) -> Self {
        let session = network.open(Mode::Client).expect("test client session");
        let topics = wsc_proto::topics::Topics::new(run).unwrap();
        let watcher = StatsWatcher::subscribe(&session, Some(&topics)).expect("stats watcher");
        Self { session, watcher }
    }

    /// The replay's latest stats (id `replay`).
    pub fn replay(&self) -> Option<ReplayStats> {
        self.watcher
            .latest(Role::Replay, "replay")?
            .replay()
            .cloned()
    }

    /// The learner's latest stats (id `learner`).
    pub fn learner(&self) -> Option<LearnerStats> {
        self.watcher
            .latest(Role::Learner, "learner")?
            .learner()
            .cloned()
    }

    /// Actor `id`'s latest stats.
    pub fn actor(&self, id: &str) -> Option<ActorStats> {
        self.watcher.latest(Role::Actor, id)?.actor().cloned()
    }

    /// Waits until the replay's stats satisfy `done`; returns them.
    pub fn wait_replay(&self, what: &str, done: impl Fn(&ReplayStats) -> bool) -> ReplayStats {
        wait_until(&format!("the replay to report {what}"), STATS_WAIT, || {
            self.replay().filter(&done)
        })
    }

    /// Waits until the learner's stats satisfy `done`; returns them.
    pub fn wait_learner(&self, what: &str, done: impl Fn(&LearnerStats) -> bool) -> LearnerStats {
        wait_until(&format!("the learner to report {what}"), STATS_WAIT, || {
            self.learner().filter(&done)
        })
    }

    /// Waits until actor `id`'s stats satisfy `done`; returns them.
    pub fn wait_actor(
        &self,
        id: &str,
        what: &str,
        done: impl Fn(&ActorStats) -> bool,
    ) -> ActorStats {
        wait_until(&format!("actor {id} to report {what}"), STATS_WAIT, || {
            self.actor(id).filter(&done)
        })
    }

    /// Forgets `role`/`id`, so that what is read next was sent after this call.
    pub fn forget(&self, role: Role, id: &str) {
        self.watcher.forget(role, id);
    }
}

/// How long a test waits for a process to report something, start-up (libtorch, MuJoCo, the first
/// batches) included.
pub const STATS_WAIT: Duration = Duration::from_secs(120);

/// What TensorBoard itself reads under `logdir` (`tests/python/tensorboard_scalars.py`, with the
/// `tensorboard` package deploy/setup installs): run -> tag -> [step, value] points.
pub fn tensorboard_scalars(logdir: &Path) -> serde_json::Value {
    let python = std::env::var("WSC_PYTHON").expect("WSC_PYTHON is set by deploy/setup");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/python/tensorboard_scalars.py");
    let out = Command::new(python)
        .arg(script)
        .arg(logdir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "TensorBoard's reader failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The steps of `tag` in TensorBoard run `run` of a [`tensorboard_scalars`] answer.
pub fn steps(scalars: &serde_json::Value, run: &str, tag: &str) -> Vec<u64> {
    scalars[run][tag]
        .as_array()
        .unwrap_or_else(|| panic!("no {run}/{tag} in {scalars}"))
        .iter()
        .map(|p| p[0].as_u64().unwrap())
        .collect()
}
