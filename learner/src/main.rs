//! `wsc-learner`: part of the distributed WSC loop (DESIGN.md section 4), which is not built yet.
//!
//! The binary exists so that the workspace already has the shape of the architecture; running it says
//! plainly that there is nothing to run rather than pretending to work.

use std::process::ExitCode;

fn main() -> ExitCode {
    eprintln!(
        "wsc-learner: the distributed actor/replay/learner loop is not implemented in this version of wsc; \
         the offline phase (wsc envs, wsc dataset) is"
    );
    ExitCode::from(2)
}
