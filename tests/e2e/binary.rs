//! The `maploc` binary is built and answers `--help`.

use std::process::Command;

#[test]
fn maploc_help_lists_subcommands() {
    let out = Command::new(env!("CARGO"))
        .args(["run", "-q", "-p", "maploc", "--", "--help"])
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("Usage"), "{text}");
}
