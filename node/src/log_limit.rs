//! Bad input from the network is logged, but a flood of it must not flood the log: a [`LogLimit`] lets
//! a burst of lines through in each window, then counts what it holds back and says how many when the
//! window ends. What was dropped is counted in the stats regardless.

use std::time::{Duration, Instant};

/// Lines let through per window.
pub const BURST: u32 = 10;
/// The window.
pub const WINDOW: Duration = Duration::from_secs(10);

#[derive(Debug)]
pub struct LogLimit {
    what: &'static str,
    window_start: Option<Instant>,
    logged: u32,
    held_back: u64,
}

/// What to do with one line.
#[derive(Debug, PartialEq, Eq)]
pub enum Decision {
    /// Log it; `held_back` lines of the window before were not.
    Log {
        held_back: u64,
    },
    Hold,
}

impl LogLimit {
    /// A limit for lines about `what` ("bad episodes", "bad sample requests").
    pub const fn new(what: &'static str) -> Self {
        Self {
            what,
            window_start: None,
            logged: 0,
            held_back: 0,
        }
    }

    /// Whether a line at `now` is logged.
    pub fn decide(&mut self, now: Instant) -> Decision {
        let expired = self
            .window_start
            .is_none_or(|start| now.duration_since(start) >= WINDOW);
        if expired {
            self.window_start = Some(now);
            self.logged = 0;
        }
        if self.logged < BURST {
            self.logged += 1;
            let held_back = std::mem::take(&mut self.held_back);
            Decision::Log { held_back }
        } else {
            self.held_back += 1;
            Decision::Hold
        }
    }

    /// Logs `line` as a warning unless this window's burst is spent.
    pub fn warn(&mut self, line: std::fmt::Arguments<'_>) {
        if let Decision::Log { held_back } = self.decide(Instant::now()) {
            if held_back > 0 {
                tracing::warn!(
                    "{held_back} more {} were not logged in the last window (counted in the stats)",
                    self.what
                );
            }
            tracing::warn!("{line}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flood_logs_one_burst_per_window_and_then_says_what_it_held_back() {
        let mut limit = LogLimit::new("bad episodes");
        let t0 = Instant::now();
        let logged = (0..1000)
            .filter(|i| {
                let at = t0 + Duration::from_millis(*i);
                matches!(limit.decide(at), Decision::Log { .. })
            })
            .count();
        assert_eq!(logged, BURST as usize, "one burst in the first second");
        assert_eq!(
            limit.decide(t0 + WINDOW + Duration::from_secs(1)),
            Decision::Log {
                held_back: 1000 - BURST as u64
            }
        );
        assert_eq!(
            limit.decide(t0 + WINDOW + Duration::from_secs(2)),
            Decision::Log { held_back: 0 }
        );
    }
}
