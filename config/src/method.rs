//! The methods this build can train. The method itself, `method = "wsc"` (the default), `"her"`,
//! `"rig"`, `"skewfit"`, `"skewfit-pred"` or `"skewfit-dr"`, is the wire protocol's `SampleKind`: every process of a run must agree on it.

pub use wsc_proto::messages::SampleKind as Method;

/// The methods this build can train.
pub const SUPPORTED: [Method; 6] = [
    Method::Wsc,
    Method::Her,
    Method::Rig,
    Method::SkewFit,
    Method::SkewFitPred,
    Method::SkewFitDr,
];

/// A method this build cannot train.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("method {method} is not implemented; the supported methods are {}", SUPPORTED.map(Method::name).join(", "))]
pub struct UnsupportedMethod {
    pub method: Method,
}

/// `Ok` for a method this build trains.
pub fn check(method: Method) -> Result<(), UnsupportedMethod> {
    if SUPPORTED.contains(&method) {
        Ok(())
    } else {
        Err(UnsupportedMethod { method })
    }
}
