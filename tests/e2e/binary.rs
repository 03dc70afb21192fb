//! The `maploc` binary is built and lists its subcommands.

use maploc_e2e::{maploc, stdout_ok};

#[test]
fn maploc_help_lists_subcommands() {
    let text = stdout_ok(&maploc(&["--help"]));
    for sub in [
        "demo",
        "replay",
        "bench",
        "simulate",
        "eval",
        "register",
        "map",
        "ahrs",
        "calibrate",
        "devices",
    ] {
        assert!(text.contains(sub), "`{sub}` missing from --help:\n{text}");
    }
}
