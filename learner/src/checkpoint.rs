//! The learner checkpoint: `checkpoint/` in the learner's output directory holds every network,
//! target, optimiser state and the temperature (safetensors), and `state.json` with the counters and
//! the shapes. It is written to `checkpoint.partial/` and swapped in, so a crash mid-write keeps the
//! previous one, and a restore under other shapes or SAC settings fails with the difference.

use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use wsc_config::sac::SacConfig;
use wsc_models::compute::Precision;
use wsc_models::sac::Sac;
use wsc_node::method::Method;

pub const DIR: &str = "checkpoint";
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
    let dir = path(out);
    let partial = out.join(format!("{DIR}.partial"));
    let old = out.join(format!("{DIR}.old"));
    let _ = fs::remove_dir_all(&partial);
    fs::create_dir_all(&partial)?;
    sac.save(&partial)?;
    fs::write(
        partial.join("state.json"),
        serde_json::to_vec_pretty(state)?,
    )?;
    let _ = fs::remove_dir_all(&old);
    if dir.exists() {
        fs::rename(&dir, &old)?;
    }
    fs::rename(&partial, &dir)?;
    let _ = fs::remove_dir_all(&old);
    Ok(())
}

/// The saved state, if `out` has a checkpoint.
pub fn read_state(out: &Path) -> anyhow::Result<Option<State>> {
    let p = path(out).join("state.json");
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
    let Some(saved) = read_state(out)? else {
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
    sac.load(&path(out), saved.updates)?;
    Ok(Some(saved))
}
