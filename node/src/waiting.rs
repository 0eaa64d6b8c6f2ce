//! No wait is silent: a [`WaitLog`] says what a process waits for once the wait has lasted a second
//! (short, routine waits such as a rate-limiter pause stay quiet) and again every `every` while it lasts.

use std::time::{Duration, Instant};

pub struct WaitLog {
    what: String,
    started: Instant,
    last: Option<Instant>,
    every: Duration,
}

impl WaitLog {
    pub fn new(what: impl Into<String>, every: Duration) -> Self {
        Self {
            what: what.into(),
            started: Instant::now(),
            last: None,
            every,
        }
    }

    /// How long a wait lasts before its first line.
    pub const GRACE: Duration = Duration::from_secs(1);

    /// Logs "waiting for ..." if the wait has passed [`WaitLog::GRACE`] and the last line is older
    /// than `every`; `detail` says why.
    pub fn tick(&mut self, detail: &str) {
        if self.started.elapsed() >= Self::GRACE
            && self.last.is_none_or(|t| t.elapsed() >= self.every)
        {
            tracing::info!(
                "waiting for {} ({:.0} s so far){}{}",
                self.what,
                self.started.elapsed().as_secs_f64(),
                if detail.is_empty() { "" } else { ": " },
                detail
            );
            self.last = Some(Instant::now());
        }
    }

    pub fn waited(&self) -> Duration {
        self.started.elapsed()
    }

    /// Resets the clock after the awaited thing arrived.
    pub fn reset(&mut self) {
        self.started = Instant::now();
        self.last = None;
    }
}
