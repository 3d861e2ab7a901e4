//! Scratch folders for the end-to-end tests of the command line (included with `#[path]`).
//!
//! They live under cargo's `target/tmp` (`CARGO_TARGET_TMPDIR`), not in the system's temporary
//! folder: a run leaves nothing behind outside the build directory, `cargo clean` removes them,
//! and the next run of the same test binary starts from an empty folder of the same name.

use std::path::PathBuf;

/// `target/tmp/<test binary>-<tag>`, removed if a previous run left it; not created (some
/// commands under test create their `--out` folder themselves).
pub fn scratch_path(tag: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("{}-{tag}", env!("CARGO_CRATE_NAME")));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// [`scratch_path`], created empty.
#[allow(dead_code)]
pub fn scratch_dir(tag: &str) -> PathBuf {
    let d = scratch_path(tag);
    std::fs::create_dir_all(&d)
        .unwrap_or_else(|e| panic!("cannot create the scratch folder {}: {e}", d.display()));
    d
}
