//! CPU time of this process's threads, grouped by thread name. A thread starts with its creator's name,
//! so the OpenMP workers that libtorch starts from a thread named `learner` are named `learner` too,
//! and the CPU a service spends on all its compute threads can be told apart from the other services
//! in the same process. Read from `/proc/self/task/*/schedstat` (nanoseconds on a CPU).

use std::path::Path;
use std::time::Duration;

/// CPU time so far of the live threads whose name is one of `names`.
pub fn cpu_time(names: &[&str]) -> std::io::Result<Duration> {
    let mut nanos: u64 = 0;
    for task in std::fs::read_dir("/proc/self/task")? {
        let task = task?.path();
        // A thread may end between the listing and the reads; it no longer counts.
        let Ok(name) = std::fs::read_to_string(task.join("comm")) else {
            continue;
        };
        if !names.contains(&name.trim_end()) {
            continue;
        }
        if let Some(on_cpu) = on_cpu_nanos(&task) {
            nanos += on_cpu;
        }
    }
    Ok(Duration::from_nanos(nanos))
}

/// The first field of a task's schedstat: time spent running, in nanoseconds.
fn on_cpu_nanos(task: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(task.join("schedstat")).ok()?;
    text.split_whitespace().next()?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_busy_named_thread_is_counted_and_others_are_not() {
        let busy = std::thread::Builder::new()
            .name("cpu-test-busy".into())
            .spawn(|| {
                let start = std::time::Instant::now();
                let mut x = 0u64;
                while start.elapsed() < Duration::from_millis(300) {
                    x = std::hint::black_box(x.wrapping_mul(31).wrapping_add(7));
                }
                // Still alive when measured.
                let measured = cpu_time(&["cpu-test-busy"]).unwrap();
                let other = cpu_time(&["cpu-test-none"]).unwrap();
                (measured, other, x)
            })
            .unwrap();
        let (measured, other, _) = busy.join().unwrap();
        // The thread spun for 300 ms of wall-clock; on a loaded machine it ran for less.
        assert!(measured >= Duration::from_millis(50), "{measured:?}");
        assert!(measured <= Duration::from_millis(400), "{measured:?}");
        assert_eq!(other, Duration::ZERO);
    }
}
