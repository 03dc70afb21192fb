//! Shared helpers for the end-to-end tests: fixtures, and running the `maploc` binary as a
//! user would.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

/// Path of a file under `tests/fixtures/`.
pub fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(rel)
}

/// The `maploc` binary of this build profile, built once per test process (one `cargo build`
/// instead of a `cargo run` per invocation, which serialises on cargo's lock).
pub fn maploc_binary() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        // The test executable is target/<profile>/deps/e2e-<hash>; the binary is
        // target/<profile>/maploc.
        let exe = std::env::current_exe().expect("test executable path");
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>");
        let mut build = Command::new(env!("CARGO"));
        build.args(["build", "-q", "-p", "maploc"]);
        if cfg!(feature = "hil") {
            // The hardware tests drive the real devices.
            build.args(["--features", "hil"]);
        }
        if profile_dir.file_name().is_some_and(|n| n == "release") {
            build.arg("--release");
        }
        let status = build.status().expect("cargo runs");
        assert!(status.success(), "cargo build -p maploc failed");
        profile_dir.join(format!("maploc{}", std::env::consts::EXE_SUFFIX))
    })
}

/// Runs `maploc ARGS...` and returns what it printed.
pub fn maploc(args: &[&str]) -> Output {
    Command::new(maploc_binary())
        .args(args)
        .output()
        .expect("maploc runs")
}

/// Asserts the run succeeded (showing both streams when not) and returns its stdout.
pub fn stdout_ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "status {:?}\nstdout: {}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Asserts the run failed and returns its stderr.
pub fn stderr_failed(out: &Output) -> String {
    assert!(
        !out.status.success(),
        "expected a failure; stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}
