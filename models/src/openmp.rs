//! How libtorch's OpenMP worker threads wait between parallel regions.
//!
//! libtorch's CPU kernels run on GNU OpenMP, whose idle workers spin for a while before they sleep
//! (`OMP_WAIT_POLICY` unset). In a process alone that saves a wake-up per region; beside another
//! process doing the same (the replay's online VAE beside the learner, on the same cores) each one's
//! spinning workers take the cores the other's workers wait for, and both crawl. Measured on a 2-core
//! AVX2 EPYC (bench/RESULTS.md, "Two torch processes on two cores"): a SAC update and a VAE batch run
//! together took 160 and 236 ms with spinning workers, 69 and 134 ms with sleeping ones, against about
//! 36 and 79 ms each alone.
//!
//! The policy is read once, when libgomp is loaded with the binary, so setting the variable from
//! `main` is too late: [`wait_passively`] re-executes the process with it instead.

use std::ffi::OsString;

/// The variable GNU OpenMP reads its wait policy from.
pub const WAIT_POLICY: &str = "OMP_WAIT_POLICY";

/// Marks a process that [`wait_passively`] re-executed, so that it can tell its own setting from the
/// user's (and keep it from programs it starts, such as a PyTorch baseline).
const SET_BY_WSC: &str = "WSC_OMP_WAIT_POLICY_SET";

/// Makes this process's OpenMP workers sleep while idle: when `OMP_WAIT_POLICY` is unset, replaces the
/// process (same pid, same arguments) by itself with `OMP_WAIT_POLICY=PASSIVE`; when it is set to
/// anything, that is the user's choice and nothing happens. Call it first thing in `main`, before
/// threads exist. Returns only when no re-execution was needed or it failed (the error says why; the
/// process then goes on with spinning workers).
pub fn wait_passively() -> std::io::Result<()> {
    if std::env::var_os(WAIT_POLICY).is_some() {
        return Ok(());
    }
    #[cfg(unix)]
    {
        use std::os::unix::process::CommandExt;
        let exe = std::env::current_exe()?;
        let mut args = std::env::args_os();
        let arg0 = args.next().unwrap_or_else(|| OsString::from(&exe));
        // `exec` returns only on failure.
        Err(std::process::Command::new(exe)
            .arg0(arg0)
            .args(args)
            .env(WAIT_POLICY, "PASSIVE")
            .env(SET_BY_WSC, "1")
            .exec())
    }
    #[cfg(not(unix))]
    {
        Ok(())
    }
}

/// Logs why [`wait_passively`] could not restart the process, when it could not; call it once logging
/// is set up.
pub fn warn_if_still_spinning(restart: std::io::Result<()>) {
    if let Err(e) = restart {
        tracing::warn!(
            "could not restart with sleeping OpenMP workers ({e}); they spin while idle"
        );
    }
}

/// The wait policy in force, for the start-up log: the variable's value, or "spin, then sleep" when
/// unset (libgomp's default).
pub fn wait_policy() -> String {
    match std::env::var(WAIT_POLICY) {
        Ok(v) if std::env::var_os(SET_BY_WSC).is_some() => format!("{v} (wsc's default)"),
        Ok(v) => v,
        Err(_) => "unset: spin, then sleep".into(),
    }
}

/// Threads in libtorch's intra-op pool (the OpenMP team a kernel splits its work over).
pub fn intra_op_threads() -> i32 {
    tch::get_num_threads()
}

/// The team libtorch starts a process with: `OMP_NUM_THREADS` when it names a count, else the CPUs
/// this process may run on. Unlike [`intra_op_threads`] it does not change when something in the
/// process has set the pool's size, so a choice between one thread and every core still sees every
/// core when an earlier service in the same process (a benchmark's previous round) chose one.
pub fn default_intra_op_threads() -> i32 {
    let from_env = std::env::var("OMP_NUM_THREADS")
        .ok()
        .and_then(|v| v.split(',').next()?.trim().parse::<i32>().ok())
        .filter(|&n| n > 0);
    from_env.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map_or(1, |n| i32::try_from(n.get()).unwrap_or(i32::MAX))
    })
}

/// Undoes [`wait_passively`]'s setting for a program this process starts, so it runs with the
/// defaults its own users have; a policy the user set is left as it is.
pub fn restore_for_child(command: &mut std::process::Command) {
    if std::env::var_os(SET_BY_WSC).is_some() {
        command.env_remove(WAIT_POLICY).env_remove(SET_BY_WSC);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The test binary re-executes itself through `wait_passively` and reports the policy its
    /// child process sees.
    #[test]
    fn a_process_without_a_policy_comes_back_passive_and_a_set_one_is_kept() {
        if std::env::var_os("WSC_OPENMP_TEST_CHILD").is_some() {
            return;
        }
        let exe = std::env::current_exe().unwrap();
        let probe = |policy: Option<&str>| {
            let mut c = std::process::Command::new(&exe);
            c.args([
                "--exact",
                "openmp::tests::child_reports_its_policy",
                "--nocapture",
                "--include-ignored",
            ])
            .env("WSC_OPENMP_TEST_CHILD", "1")
            .env_remove(SET_BY_WSC);
            match policy {
                Some(p) => c.env(WAIT_POLICY, p),
                None => c.env_remove(WAIT_POLICY),
            };
            let out = c.output().unwrap();
            assert!(out.status.success(), "{out:?}");
            let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
            stdout
                .lines()
                .find_map(|l| l.strip_prefix("policy="))
                .unwrap_or_else(|| panic!("no policy line in {stdout}"))
                .to_string()
        };
        assert_eq!(probe(None), "PASSIVE (wsc's default)");
        assert_eq!(probe(Some("ACTIVE")), "ACTIVE");
    }

    #[test]
    fn the_default_team_does_not_follow_the_pool_size_set_since() {
        let cores = std::thread::available_parallelism().unwrap().get();
        let want = match std::env::var("OMP_NUM_THREADS") {
            Ok(v) => v.split(',').next().unwrap().trim().parse().unwrap(),
            Err(_) => cores as i32,
        };
        let before = tch::get_num_threads();
        tch::set_num_threads(1);
        assert_eq!(default_intra_op_threads(), want);
        tch::set_num_threads(before);
    }

    #[test]
    #[ignore = "run by a_process_without_a_policy_comes_back_passive_and_a_set_one_is_kept"]
    fn child_reports_its_policy() {
        if std::env::var_os("WSC_OPENMP_TEST_CHILD").is_none() {
            return;
        }
        wait_passively().unwrap();
        println!("policy={}", wait_policy());
    }
}
