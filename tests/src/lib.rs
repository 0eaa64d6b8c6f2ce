//! Helpers for the end-to-end tests in `tests/tests/`, which run the workspace's real binaries.
//!
//! Cargo only hands a package the paths of its *own* binaries, so these tests find the others next to
//! the test executable (`target/<profile>/`). `deploy/test` builds every binary before testing.

use std::path::PathBuf;

/// Path of a workspace binary in the same target profile as this test.
pub fn workspace_binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test> -> target/<profile>/<name>
    let profile_dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("test lives in target/<profile>/deps");
    let path = profile_dir.join(name);
    assert!(
        path.exists(),
        "{} is not built; run `cargo build --workspace --bins` (deploy/test does)",
        path.display()
    );
    path
}
