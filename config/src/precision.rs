//! The arithmetic a user asks for: a run file's `precision` and the `--precision` flags. Which
//! arithmetic that becomes depends on the CPU each process runs on, so the choice is resolved there
//! (`wsc_models::cpu`), not here.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PrecisionChoice {
    /// bf16 where the CPU has native bf16, fp32 elsewhere.
    #[default]
    Auto,
    #[serde(alias = "F32")]
    F32,
    #[serde(alias = "Bf16")]
    Bf16,
}

impl fmt::Display for PrecisionChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            PrecisionChoice::Auto => "auto",
            PrecisionChoice::F32 => "f32",
            PrecisionChoice::Bf16 => "bf16",
        })
    }
}

/// A precision name that is none of `auto`, `f32` (or `fp32`) and `bf16`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown precision {0:?}: expected auto, f32 or bf16")]
pub struct UnknownPrecision(pub String);

impl FromStr for PrecisionChoice {
    type Err = UnknownPrecision;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "auto" => Ok(PrecisionChoice::Auto),
            "f32" | "fp32" => Ok(PrecisionChoice::F32),
            "bf16" => Ok(PrecisionChoice::Bf16),
            _ => Err(UnknownPrecision(s.to_owned())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choices_parse_from_flags_and_run_files() {
        for (text, choice) in [
            ("auto", PrecisionChoice::Auto),
            ("f32", PrecisionChoice::F32),
            ("FP32", PrecisionChoice::F32),
            ("bf16", PrecisionChoice::Bf16),
        ] {
            assert_eq!(text.parse::<PrecisionChoice>(), Ok(choice));
            assert_eq!(choice.to_string().parse::<PrecisionChoice>(), Ok(choice));
        }
        let err = "fp16".parse::<PrecisionChoice>().unwrap_err();
        assert!(err.to_string().contains("\"fp16\""), "{err}");
        #[derive(Deserialize)]
        struct Section {
            precision: PrecisionChoice,
        }
        let parsed: Section = serde_json::from_str(r#"{"precision": "bf16"}"#).unwrap();
        assert_eq!(parsed.precision, PrecisionChoice::Bf16);
    }
}
