//! Typed configuration files. Each binary's config is a serde struct whose `Default` holds the
//! documented defaults; a file only names what it changes, and an unknown or mistyped key is an error
//! that names the file and the key instead of being ignored.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::Serialize;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("config file {path}: {reason}")]
    Parse { path: PathBuf, reason: String },
}

/// Reads `path` as TOML into `T`, or returns `T::default()` when there is no file.
pub fn load<T: DeserializeOwned + Default>(path: Option<&Path>) -> Result<T, ConfigError> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    toml::from_str(&text).map_err(|e| ConfigError::Parse {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// The sections a run configuration file may have: one per process kind that reads one, plus `[sac]`,
/// which the learner and the actors must agree on (the policy's shape).
pub const SECTIONS: [&str; 4] = ["sac", "replay", "learner", "actor"];

/// The top-level keys: `method`, which every process must agree on (see [`crate::method`]).
pub const TOP_LEVEL_KEYS: [&str; 1] = ["method"];

/// Reads section `[section]` of the run configuration file at `path` into `T` (defaults for whatever
/// the file leaves out, `T::default()` without a file). A section name outside [`SECTIONS`] is an
/// error, so a typo such as `[lerner]` cannot silently fall back to defaults.
pub fn load_section<T: DeserializeOwned + Default>(
    path: Option<&Path>,
    section: &str,
) -> Result<T, ConfigError> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let parse = |reason: String| ConfigError::Parse {
        path: path.to_path_buf(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let mut table: toml::Table = toml::from_str(&text).map_err(|e| parse(e.to_string()))?;
    let known = |k: &str| SECTIONS.contains(&k) || TOP_LEVEL_KEYS.contains(&k);
    if let Some(unknown) = table.keys().find(|k| !known(k)) {
        return Err(parse(format!(
            "unknown section [{unknown}]; a run configuration has the key `method` and the sections {}",
            SECTIONS.map(|s| format!("[{s}]")).join(", ")
        )));
    }
    match table.remove(section) {
        None => Ok(T::default()),
        Some(value) => value
            .try_into()
            .map_err(|e: toml::de::Error| parse(format!("in [{section}]: {e}"))),
    }
}

/// The effective configuration as TOML, for the run directory and `--print-config`.
pub fn to_toml<T: Serialize>(config: &T) -> String {
    toml::to_string_pretty(config).unwrap_or_else(|e| format!("# not representable as TOML: {e}\n"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Default, PartialEq, Deserialize, Serialize)]
    #[serde(default, deny_unknown_fields)]
    struct Example {
        batch: u32,
        name: String,
    }

    #[test]
    fn partial_files_keep_defaults_and_unknown_keys_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        std::fs::write(&p, "batch = 7\n").unwrap();
        let c: Example = load(Some(&p)).unwrap();
        assert_eq!(
            c,
            Example {
                batch: 7,
                name: String::new()
            }
        );
        std::fs::write(&p, "bacth = 7\n").unwrap();
        let err = load::<Example>(Some(&p)).unwrap_err().to_string();
        assert!(err.contains("bacth") && err.contains("c.toml"), "{err}");
        assert_eq!(load::<Example>(None).unwrap(), Example::default());
    }

    #[test]
    fn sections_are_read_and_misspelt_sections_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("run.toml");
        std::fs::write(&p, "[learner]\nbatch = 3\n[actor]\nname = \"x\"\n").unwrap();
        let l: Example = load_section(Some(&p), "learner").unwrap();
        assert_eq!(l.batch, 3);
        let r: Example = load_section(Some(&p), "replay").unwrap();
        assert_eq!(r, Example::default());
        std::fs::write(&p, "[lerner]\nbatch = 3\n").unwrap();
        let err = load_section::<Example>(Some(&p), "learner")
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown section [lerner]"), "{err}");
        std::fs::write(&p, "[eval]\ngoals = 3\n").unwrap();
        let err = load_section::<Example>(Some(&p), "learner")
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown section [eval]"), "{err}");
        std::fs::write(&p, "[learner]\nbatch = \"three\"\n").unwrap();
        let err = load_section::<Example>(Some(&p), "learner")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("in [learner]") && err.contains("batch"),
            "{err}"
        );
    }
}
