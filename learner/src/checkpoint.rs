//! The learner checkpoint: every network, target, optimiser state and the temperature (safetensors),
//! `state.json` with the counters and the shapes, and a `MANIFEST.json` with each file's size and
//! CRC-32, in one folder per checkpoint under `checkpoints/` of the learner's output directory.
//! `checkpoint` is a symbolic link to the newest; a new checkpoint is written and fsynced under a
//! temporary name, renamed into place, and the link replaced by one atomic rename, so a crash at any
//! instant leaves a complete checkpoint to resume from. The newest two are kept: at start the newest
//! whose files match its manifest is restored, and a damaged one is reported by name. A restore under
//! other shapes or SAC settings fails with the difference.

use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use wsc_config::sac::SacConfig;
use wsc_models::compute::Precision;
use wsc_models::sac::Sac;
use wsc_node::durable::{self, Manifest};
use wsc_node::method::Method;

/// The link to the newest checkpoint (what `wsc eval` and a restart read).
pub const DIR: &str = "checkpoint";
/// The folder of checkpoint generations.
const GENERATIONS: &str = "checkpoints";
/// Generations kept: the newest, and the one before in case the newest is found damaged.
const KEEP: usize = 2;
/// The policy weights inside the checkpoint (what `wsc eval` loads).
pub const POLICY_FILE: &str = "policy.safetensors";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct State {
    pub updates: u64,
    /// The last version published.
    pub version: u64,
    pub env_steps: u64,
    pub task: String,
    /// Absent in checkpoints written before RIG existed, which were all WSC.
    #[serde(default)]
    pub method: Method,
    pub input_dim: i64,
    pub action_dim: i64,
    pub sac: SacConfig,
    /// What `sac.precision` resolved to on this CPU in the session that wrote the checkpoint. Absent
    /// in checkpoints written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub precision: Option<Precision>,
}

pub fn path(out: &Path) -> PathBuf {
    out.join(DIR)
}

pub fn write(out: &Path, sac: &mut Sac, state: &State) -> anyhow::Result<()> {
    let generations = out.join(GENERATIONS);
    fs::create_dir_all(&generations)?;
    adopt_a_plain_folder(out)?;
    let mut existing = list_generations(&generations)?;
    let next = existing.last().map_or(1, |g| g + 1);
    let name = generation_name(next);
    for entry in fs::read_dir(&generations)?.flatten() {
        if entry.file_name().to_string_lossy().ends_with(".partial") {
            let _ = fs::remove_dir_all(entry.path());
        }
    }
    let partial = generations.join(format!("{name}.partial"));
    let written = (|| -> anyhow::Result<()> {
        fs::create_dir_all(&partial)?;
        sac.save(&partial)?;
        fs::write(
            partial.join("state.json"),
            serde_json::to_vec_pretty(state)?,
        )?;
        Manifest::seal(&partial)?;
        Ok(())
    })();
    if let Err(e) = written {
        // A full disk: free what the attempt took; the last good checkpoint stays.
        let _ = fs::remove_dir_all(&partial);
        return Err(e);
    }
    fs::rename(&partial, generations.join(&name))?;
    durable::sync_dir(&generations)?;
    let link = out.join(format!("{DIR}.new"));
    let _ = fs::remove_file(&link);
    std::os::unix::fs::symlink(Path::new(GENERATIONS).join(&name), &link)?;
    fs::rename(&link, path(out))?;
    durable::sync_dir(out)?;
    existing.push(next);
    for old in &existing[..existing.len().saturating_sub(KEEP)] {
        let _ = fs::remove_dir_all(generations.join(generation_name(*old)));
    }
    Ok(())
}

fn generation_name(n: u64) -> String {
    format!("{n:08}")
}

/// The generation numbers under `generations`, ascending.
fn list_generations(generations: &Path) -> anyhow::Result<Vec<u64>> {
    let mut found: Vec<u64> = fs::read_dir(generations)?
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse().ok())
        .collect();
    found.sort_unstable();
    Ok(found)
}

/// A `checkpoint` that is a plain folder (written before generations existed) becomes generation 0,
/// so that the link can replace it.
fn adopt_a_plain_folder(out: &Path) -> anyhow::Result<()> {
    let dir = path(out);
    let is_plain = fs::symlink_metadata(&dir).is_ok_and(|m| m.is_dir());
    if is_plain {
        let target = out.join(GENERATIONS).join(generation_name(0));
        fs::rename(&dir, &target)?;
        durable::sync_dir(out)?;
    }
    Ok(())
}

/// The checkpoint folders to try, best first: the one `checkpoint` points at, then the other
/// generations, newest first (a plain `checkpoint` folder is the only candidate when there are none).
fn candidates(out: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    let dir = path(out);
    if dir.join("state.json").exists() {
        found.push(fs::canonicalize(&dir).unwrap_or(dir));
    }
    let generations = out.join(GENERATIONS);
    if let Ok(numbers) = list_generations(&generations) {
        for n in numbers.into_iter().rev() {
            let p = generations.join(generation_name(n));
            let p = fs::canonicalize(&p).unwrap_or(p);
            if !found.contains(&p) {
                found.push(p);
            }
        }
    }
    found
}

/// The newest intact checkpoint folder: its manifest matches its files (a folder from before
/// manifests existed is taken as it is). Damaged ones are reported and skipped.
fn intact(out: &Path) -> anyhow::Result<Option<PathBuf>> {
    let mut damaged = Vec::new();
    let plain = fs::symlink_metadata(path(out)).is_ok_and(|m| m.is_dir());
    for dir in candidates(out) {
        let from_before_manifests =
            plain || dir.file_name() == Some(std::ffi::OsStr::new(&generation_name(0)));
        if from_before_manifests && !dir.join(durable::MANIFEST).exists() {
            return Ok(Some(dir));
        }
        match Manifest::verify(&dir) {
            Ok(_) => {
                if !damaged.is_empty() {
                    tracing::error!(
                        "skipped damaged checkpoints ({}); resuming from {}",
                        damaged.join("; "),
                        dir.display()
                    );
                }
                return Ok(Some(dir));
            }
            Err(e) => damaged.push(e.to_string()),
        }
    }
    if damaged.is_empty() {
        Ok(None)
    } else {
        anyhow::bail!(
            "every checkpoint in {} is damaged: {}; move them away to start fresh",
            out.display(),
            damaged.join("; ")
        )
    }
}

/// The saved state, if `out` has a checkpoint.
pub fn read_state(out: &Path) -> anyhow::Result<Option<State>> {
    read_state_in(&path(out))
}

fn read_state_in(dir: &Path) -> anyhow::Result<Option<State>> {
    let p = dir.join("state.json");
    if !p.exists() {
        return Ok(None);
    }
    let text = fs::read_to_string(&p)?;
    Ok(Some(
        serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?,
    ))
}

/// Restores `sac` from `out`'s checkpoint after checking it was written for the same shapes.
pub fn restore(out: &Path, sac: &mut Sac, expected: &State) -> anyhow::Result<Option<State>> {
    let Some(dir) = intact(out)? else {
        return Ok(None);
    };
    let Some(saved) = read_state_in(&dir)? else {
        return Ok(None);
    };
    let mut differences = Vec::new();
    if saved.task != expected.task {
        differences.push(format!("task {} vs {}", saved.task, expected.task));
    }
    if saved.method != expected.method {
        differences.push(format!("method {} vs {}", saved.method, expected.method));
    }
    if (saved.input_dim, saved.action_dim) != (expected.input_dim, expected.action_dim) {
        differences.push(format!(
            "input/action dims {}/{} vs {}/{}",
            saved.input_dim, saved.action_dim, expected.input_dim, expected.action_dim
        ));
    }
    // The arithmetic may change between sessions (auto resolves per CPU): the weights are fp32.
    let without_precision = |sac: &SacConfig| SacConfig {
        precision: Default::default(),
        ..sac.clone()
    };
    if without_precision(&saved.sac) != without_precision(&expected.sac) {
        differences.push(format!("sac {:?} vs {:?}", saved.sac, expected.sac));
    }
    if !differences.is_empty() {
        anyhow::bail!(
            "the checkpoint in {} was written under another configuration ({}); start with the \
             configuration it was written with, or use another output directory",
            path(out).display(),
            differences.join("; ")
        );
    }
    sac.load(&dir, saved.updates)?;
    Ok(Some(saved))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sac() -> Sac {
        let config = SacConfig {
            hidden: vec![8, 8],
            ..SacConfig::default()
        };
        Sac::new(6, 2, config, 0).unwrap()
    }

    fn state(updates: u64) -> State {
        State {
            updates,
            version: updates,
            env_steps: 10 * updates,
            task: "push1".into(),
            method: Method::Wsc,
            input_dim: 6,
            action_dim: 2,
            sac: SacConfig {
                hidden: vec![8, 8],
                ..SacConfig::default()
            },
            precision: None,
        }
    }

    #[test]
    fn the_newest_intact_generation_is_restored_and_two_are_kept() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path();
        let mut s = sac();
        for updates in 1..=3 {
            write(out, &mut s, &state(updates)).unwrap();
        }
        assert_eq!(
            list_generations(&out.join(GENERATIONS)).unwrap(),
            vec![2, 3]
        );
        assert!(fs::symlink_metadata(path(out)).unwrap().is_symlink());
        assert_eq!(read_state(out).unwrap().unwrap().updates, 3);
        let restored = restore(out, &mut sac(), &state(0)).unwrap().unwrap();
        assert_eq!(restored.updates, 3);

        // The newest one's policy file damaged: the one before is restored, the newest named.
        let newest = out.join(GENERATIONS).join(generation_name(3));
        let policy = newest.join(POLICY_FILE);
        let mut bytes = fs::read(&policy).unwrap();
        let at = bytes.len() - 10;
        bytes[at] ^= 0xff;
        fs::write(&policy, &bytes).unwrap();
        let restored = restore(out, &mut sac(), &state(0)).unwrap().unwrap();
        assert_eq!(restored.updates, 2);

        // Both damaged: an error, never a silent fresh start.
        fs::remove_file(
            out.join(GENERATIONS)
                .join(generation_name(2))
                .join("state.json"),
        )
        .unwrap();
        let err = restore(out, &mut sac(), &state(0)).unwrap_err().to_string();
        assert!(
            err.contains("every checkpoint") && err.contains(POLICY_FILE),
            "{err}"
        );
    }

    #[test]
    fn a_crash_before_the_link_moves_resumes_from_the_newest_complete_folder() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path();
        let mut s = sac();
        write(out, &mut s, &state(1)).unwrap();
        write(out, &mut s, &state(2)).unwrap();
        // As after a crash between renaming generation 3 into place and moving the link, with a
        // half-written generation 4 beside it.
        let generations = out.join(GENERATIONS);
        let three = generations.join(generation_name(3));
        fs::create_dir_all(&three).unwrap();
        for entry in fs::read_dir(generations.join(generation_name(2))).unwrap() {
            let entry = entry.unwrap();
            fs::copy(entry.path(), three.join(entry.file_name())).unwrap();
        }
        fs::create_dir_all(generations.join("00000004.partial")).unwrap();
        assert_eq!(read_state(out).unwrap().unwrap().updates, 2, "the link");
        let restored = restore(out, &mut sac(), &state(0)).unwrap().unwrap();
        assert_eq!(
            restored.updates, 2,
            "generation 2 is what the link names, and intact"
        );
        // The next write moves past both and tidies the partial folder.
        write(out, &mut s, &state(5)).unwrap();
        assert_eq!(list_generations(&generations).unwrap(), vec![3, 4]);
        assert!(!generations.join("00000004.partial").exists());
        assert_eq!(read_state(out).unwrap().unwrap().updates, 5);
    }

    #[test]
    fn a_checkpoint_folder_from_before_generations_is_adopted() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path();
        let mut s = sac();
        let plain = path(out);
        fs::create_dir_all(&plain).unwrap();
        s.save(&plain).unwrap();
        fs::write(
            plain.join("state.json"),
            serde_json::to_vec(&state(7)).unwrap(),
        )
        .unwrap();
        assert_eq!(
            restore(out, &mut sac(), &state(0))
                .unwrap()
                .unwrap()
                .updates,
            7
        );
        write(out, &mut s, &state(8)).unwrap();
        assert_eq!(
            list_generations(&out.join(GENERATIONS)).unwrap(),
            vec![0, 1]
        );
        assert_eq!(
            restore(out, &mut sac(), &state(0))
                .unwrap()
                .unwrap()
                .updates,
            8
        );
    }
}
