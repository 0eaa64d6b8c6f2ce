//! What this CPU offers for bfloat16, and the arithmetic chosen from it.
//!
//! Machines differ: Xeons with AMX or AVX512-BF16 run bf16 products several times faster than fp32;
//! CPUs with AVX-512 but neither (Skylake to Ice Lake Xeons) run oneDNN's bf16 kernels by converting to
//! fp32 and back, slower than fp32; CPUs with AVX2 only (many AMD EPYCs) have no oneDNN bf16 kernels at
//! all, so libtorch refuses bf16 convolutions and computes bf16 products in generic code, about ten
//! times slower than fp32. [`PrecisionChoice::Auto`], the default everywhere, takes bf16 only where it
//! is native. The answer comes from libtorch (`csrc/cpu_support.cpp`), so it is what its kernels do,
//! `ONEDNN_MAX_CPU_ISA` included.

use std::ffi::c_char;
use std::io::Write;
use std::sync::OnceLock;

use serde::Serialize;

use crate::compute::Precision;
use wsc_config::precision::PrecisionChoice;

extern "C" {
    fn wsc_bf16_support(
        onednn_bf16: *mut bool,
        avx512_bf16: *mut bool,
        amx_bf16: *mut bool,
    ) -> *mut c_char;
}

/// How bf16 arithmetic runs on this CPU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Bf16Support {
    /// bf16 dot products in hardware (AMX-BF16 or AVX512-BF16): faster than fp32.
    Native,
    /// oneDNN's bf16 kernels convert to fp32 and back (AVX-512 BW/VL/DQ or AVX-NE-CONVERT without
    /// bf16 dot products): correct, slower than fp32.
    Emulated,
    /// No oneDNN bf16 kernels (AVX2 only): bf16 convolutions are refused, bf16 products run in
    /// generic code about ten times slower than fp32.
    Missing,
}

/// What libtorch reported about this CPU's bf16, asked once per process.
#[derive(Debug, Clone, Copy)]
struct Bf16Probe {
    support: Bf16Support,
    avx512_bf16: bool,
    amx_bf16: bool,
}

impl Bf16Probe {
    fn of_this_cpu() -> Self {
        static PROBE: OnceLock<Bf16Probe> = OnceLock::new();
        *PROBE.get_or_init(|| {
            let (mut onednn, mut avx512_bf16, mut amx_bf16) = (false, false, false);
            // SAFETY: the entry point writes the three flags and returns null, or returns a strdup'd
            // message that we free.
            let error = unsafe { wsc_bf16_support(&mut onednn, &mut avx512_bf16, &mut amx_bf16) };
            if !error.is_null() {
                // SAFETY: as above, a C string from strdup.
                let message = unsafe { crate::native::take_string(error) };
                tracing::warn!(%message, "could not ask libtorch about bf16; taking it as missing");
                return Bf16Probe {
                    support: Bf16Support::Missing,
                    avx512_bf16: false,
                    amx_bf16: false,
                };
            }
            let support = match (onednn, avx512_bf16 || amx_bf16) {
                (false, _) => Bf16Support::Missing,
                (true, true) => Bf16Support::Native,
                (true, false) => Bf16Support::Emulated,
            };
            Bf16Probe {
                support,
                avx512_bf16,
                amx_bf16,
            }
        })
    }

    /// The support with, where native, the dot-product units libtorch reports: for the benchmark
    /// records, since the two native kinds differ several-fold in speed.
    fn describe(self) -> &'static str {
        match (self.support, self.amx_bf16, self.avx512_bf16) {
            (Bf16Support::Native, true, true) => "native bf16 (AMX-BF16 and AVX512-BF16)",
            (Bf16Support::Native, true, false) => "native bf16 (AMX-BF16)",
            (Bf16Support::Native, false, _) => "native bf16 (AVX512-BF16, no AMX)",
            (support, _, _) => support.describe(),
        }
    }
}

impl Bf16Support {
    /// This CPU's, asked of libtorch once per process.
    pub fn of_this_cpu() -> Self {
        Bf16Probe::of_this_cpu().support
    }

    fn describe(self) -> &'static str {
        match self {
            Bf16Support::Native => "native bf16 (AMX-BF16 or AVX512-BF16)",
            Bf16Support::Emulated => {
                "no bf16 dot products, only conversion to fp32 (AVX-512 or AVX-NE-CONVERT without AMX or AVX512-BF16)"
            }
            Bf16Support::Missing => {
                "no bf16 kernels in oneDNN (it needs AVX-512 BW/VL/DQ, AVX-NE-CONVERT, AVX512-BF16 or AMX)"
            }
        }
    }
}

/// The CPU's model name (`/proc/cpuinfo`), for messages and for the records next to every figure.
pub fn model_name() -> String {
    name_in(&cpuinfo())
}

/// This machine's `/proc/cpuinfo`, empty where there is none (the names then say "unknown CPU").
fn cpuinfo() -> String {
    std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default()
}

fn name_in(cpuinfo: &str) -> String {
    cpuinfo_field(cpuinfo, "model name").unwrap_or_else(|| "unknown CPU".to_owned())
}

/// The model name with its family, model and stepping: virtual machines often report a bare
/// "AMD EPYC", which names no generation.
fn model_with_family(cpuinfo: &str) -> String {
    let name = name_in(cpuinfo);
    match (
        cpuinfo_field(cpuinfo, "cpu family"),
        cpuinfo_field(cpuinfo, "model"),
        cpuinfo_field(cpuinfo, "stepping"),
    ) {
        (Some(family), Some(model), Some(stepping)) => {
            format!("{name} (family {family} model {model} stepping {stepping})")
        }
        _ => name,
    }
}

/// The first value of `key` in `/proc/cpuinfo` text (the key exactly, so `model` is not `model name`).
fn cpuinfo_field(cpuinfo: &str, key: &str) -> Option<String> {
    cpuinfo.lines().find_map(|line| {
        let (k, v) = line.split_once(':')?;
        (k.trim() == key).then(|| v.trim().to_owned())
    })
}

/// One line naming the CPU, its bf16 support and the vector paths the kernels took, printed beside every
/// benchmark figure.
pub fn summary() -> String {
    let probe = Bf16Probe::of_this_cpu();
    format!(
        "CPU: {}; {}; wsc's Adam kernel: {}",
        model_with_family(&cpuinfo()),
        probe.describe(),
        crate::adam::vector_path()
    )
}

/// What bf16 would be used for: convolutions need oneDNN's bf16 kernels, products only run slowly
/// without them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bf16Work {
    /// Dense-layer products only (the SAC networks).
    Products,
    /// Convolutions through oneDNN (the rank-pairing model).
    Convolutions,
}

impl From<Precision> for PrecisionChoice {
    fn from(precision: Precision) -> Self {
        match precision {
            Precision::F32 => PrecisionChoice::F32,
            Precision::Bf16 => PrecisionChoice::Bf16,
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PrecisionError {
    #[error(
        "{setting} asks for bf16 convolutions, but this CPU ({cpu}) has {}: drop {setting} or use auto or f32",
        Bf16Support::Missing.describe()
    )]
    Bf16Unavailable { setting: &'static str, cpu: String },
}

/// Resolves a [`PrecisionChoice`] for this CPU.
pub trait ResolvePrecision {
    /// The arithmetic to run `work` in on this CPU, logged with the reason. `setting` names what the
    /// user set (a flag or a run-file key), for the messages.
    ///
    /// An explicit bf16 without native support warns that it is emulated and slow; bf16 convolutions
    /// where oneDNN has no bf16 kernels are refused, since libtorch would abort mid-run.
    fn resolve(self, work: Bf16Work, setting: &'static str) -> Result<Precision, PrecisionError>;
}

impl ResolvePrecision for PrecisionChoice {
    fn resolve(self, work: Bf16Work, setting: &'static str) -> Result<Precision, PrecisionError> {
        resolve_on(self, Bf16Support::of_this_cpu(), work, setting)
    }
}

fn resolve_on(
    choice: PrecisionChoice,
    support: Bf16Support,
    work: Bf16Work,
    setting: &'static str,
) -> Result<Precision, PrecisionError> {
    let cpu = model_name();
    let precision = match (choice, support) {
        (PrecisionChoice::F32, _) => Precision::F32,
        (PrecisionChoice::Auto, Bf16Support::Native) => Precision::Bf16,
        (PrecisionChoice::Auto, _) => Precision::F32,
        (PrecisionChoice::Bf16, Bf16Support::Missing) if work == Bf16Work::Convolutions => {
            return Err(PrecisionError::Bf16Unavailable { setting, cpu });
        }
        (PrecisionChoice::Bf16, Bf16Support::Native) => Precision::Bf16,
        (PrecisionChoice::Bf16, _) => {
            tracing::warn!(
                %cpu,
                "{setting}: this CPU has {}, so bf16 is emulated and slower than fp32; \
                 auto or f32 would be faster",
                support.describe()
            );
            Precision::Bf16
        }
    };
    tracing::info!(
        requested = %choice,
        chosen = ?precision,
        %cpu,
        bf16 = support.describe(),
        "arithmetic precision"
    );
    Ok(precision)
}

/// For tests of bf16 convolutions: whether they can run here. Where they cannot, says so on the
/// terminal (past the test harness's capture, so that the skip is seen) and the test should return.
pub fn bf16_convolutions_or_skip(test: &str) -> bool {
    let support = Bf16Support::of_this_cpu();
    if support != Bf16Support::Missing {
        return true;
    }
    let _ = writeln!(
        std::io::stderr(),
        "skipped: {test} (bf16 convolutions; this CPU, {}, has {})",
        model_name(),
        support.describe()
    );
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_takes_bf16_only_where_it_is_native() {
        for (support, expected) in [
            (Bf16Support::Native, Precision::Bf16),
            (Bf16Support::Emulated, Precision::F32),
            (Bf16Support::Missing, Precision::F32),
        ] {
            for work in [Bf16Work::Products, Bf16Work::Convolutions] {
                let got = resolve_on(PrecisionChoice::Auto, support, work, "--precision");
                assert_eq!(got, Ok(expected), "{support:?} {work:?}");
            }
        }
    }

    #[test]
    fn explicit_bf16_runs_where_it_can_and_is_refused_for_convolutions_without_kernels() {
        let bf16 = |support, work| resolve_on(PrecisionChoice::Bf16, support, work, "--bf16");
        assert_eq!(
            bf16(Bf16Support::Emulated, Bf16Work::Convolutions),
            Ok(Precision::Bf16)
        );
        assert_eq!(
            bf16(Bf16Support::Missing, Bf16Work::Products),
            Ok(Precision::Bf16)
        );
        let error = bf16(Bf16Support::Missing, Bf16Work::Convolutions).unwrap_err();
        let message = error.to_string();
        assert!(
            message.starts_with("--bf16 asks for bf16 convolutions"),
            "{message}"
        );
        assert!(message.contains("drop --bf16"), "{message}");
        assert!(!message.contains('\n'), "{message}");
    }

    #[test]
    fn the_record_names_family_model_and_stepping() {
        let cpuinfo = "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 26\nmodel\t\t: 2\n\
                       model name\t: AMD EPYC\nstepping\t: 1\n\nprocessor\t: 1\nmodel\t\t: 9\n";
        assert_eq!(
            model_with_family(cpuinfo),
            "AMD EPYC (family 26 model 2 stepping 1)"
        );
        assert_eq!(model_with_family("model name\t: X\n"), "X");
    }

    #[test]
    fn explicit_f32_is_f32_everywhere() {
        for support in [
            Bf16Support::Native,
            Bf16Support::Emulated,
            Bf16Support::Missing,
        ] {
            let got = resolve_on(PrecisionChoice::F32, support, Bf16Work::Convolutions, "x");
            assert_eq!(got, Ok(Precision::F32));
        }
    }

    #[test]
    fn libtorch_answers_for_this_cpu() {
        // Whatever the CPU, the answer must agree with libtorch's own list of what it detected.
        let support = Bf16Support::of_this_cpu();
        let capabilities = capabilities();
        let native = capabilities
            .iter()
            .any(|c| c == "avx512_bf16" || c == "amx_bf16");
        let avx512bw = capabilities.iter().any(|c| c == "avx512_bw");
        eprintln!(
            "{}: {support:?}; libtorch sees {capabilities:?}",
            model_name()
        );
        match support {
            Bf16Support::Native => assert!(native),
            // oneDNN converts with AVX-512 BW (or AVX-NE-CONVERT, which libtorch does not list).
            Bf16Support::Emulated => assert!(!native, "{capabilities:?}"),
            // Only where the CPU lacks AVX-512 BW, or oneDNN was capped below it.
            Bf16Support::Missing => assert!(
                !avx512bw || std::env::var_os("ONEDNN_MAX_CPU_ISA").is_some(),
                "{capabilities:?}"
            ),
        }
    }

    fn capabilities() -> Vec<String> {
        extern "C" {
            fn wsc_cpu_capabilities() -> *mut c_char;
        }
        // SAFETY: the entry point returns a strdup'd C string, which take_string frees.
        let names = unsafe { crate::native::take_string(wsc_cpu_capabilities()) };
        names.split(',').map(str::to_owned).collect()
    }
}
