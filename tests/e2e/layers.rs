//! The crate graph's rules, checked so they stay (design.md, "Dependency direction"):
//! - a pure crate (geometry, clouds, IMU filters, registration, fusion, simulation, evaluation)
//!   depends on nothing but its allowlist: no device, socket, thread or async crate;
//! - its sources use no files, sockets, threads, processes or clocks;
//! - every crate depends only downward, on crates of a lower layer.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Layers, lowest first; a crate's normal dependencies must sit in lower layers.
const LAYERS: &[(&str, u32)] = &[
    ("maploc-geom", 0),
    ("maploc-cloud", 1),
    ("maploc-imu", 1),
    ("maploc-eval", 1),
    ("maploc-formats", 2),
    ("maploc-devices", 1),
    ("maploc-link", 1),
    ("maploc-rt", 4),
    ("openni2-sys", 0),
    ("maploc-register", 2),
    ("maploc-sim", 2),
    ("maploc-fusion", 3),
    ("maploc", 5),
    ("maploc-e2e", 5),
];

/// The pure crates and the external crates each may use (all of them numeric, data or error
/// crates). Adding a dependency to a pure crate means adding it here, in review.
const PURE: &[(&str, &[&str])] = &[
    ("maploc-geom", &["nalgebra", "serde"]),
    ("maploc-cloud", &["kiddo", "nalgebra", "serde", "thiserror"]),
    // toml: the calibration file is this crate's own format.
    ("maploc-imu", &["nalgebra", "serde", "thiserror", "toml"]),
    (
        "maploc-register",
        &["kiddo", "nalgebra", "serde", "thiserror"],
    ),
    ("maploc-fusion", &["nalgebra", "serde", "thiserror"]),
    (
        "maploc-sim",
        &[
            "nalgebra",
            "rand",
            "rand_chacha",
            "rand_distr",
            "serde",
            "thiserror",
        ],
    ),
    // plotters renders the SVG into a string; writing it is the binary's job.
    (
        "maploc-eval",
        &["nalgebra", "plotters", "serde", "thiserror"],
    ),
];

struct Package {
    name: String,
    manifest_dir: PathBuf,
    normal_deps: Vec<String>,
}

fn workspace_packages() -> Vec<Package> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let out = Command::new(env!("CARGO"))
        .args(["metadata", "--format-version", "1", "--no-deps"])
        .current_dir(root)
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("metadata is JSON");
    meta["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .map(|p| Package {
            name: p["name"].as_str().unwrap().to_owned(),
            manifest_dir: Path::new(p["manifest_path"].as_str().unwrap())
                .parent()
                .unwrap()
                .to_owned(),
            normal_deps: p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|d| d["kind"].is_null())
                .map(|d| d["name"].as_str().unwrap().to_owned())
                .collect(),
        })
        .collect()
}

fn layer(name: &str) -> Option<u32> {
    LAYERS.iter().find(|(n, _)| *n == name).map(|(_, l)| *l)
}

#[test]
fn every_workspace_crate_has_a_layer() {
    for p in workspace_packages() {
        assert!(
            layer(&p.name).is_some(),
            "{} has no layer in tests/e2e/layers.rs: place it in LAYERS (and PURE if it is one)",
            p.name
        );
    }
}

#[test]
fn crates_depend_only_downward() {
    let packages = workspace_packages();
    let ours: Vec<&str> = packages.iter().map(|p| p.name.as_str()).collect();
    for p in &packages {
        let Some(own) = layer(&p.name) else { continue };
        for d in p.normal_deps.iter().filter(|d| ours.contains(&d.as_str())) {
            let theirs = layer(d).unwrap_or(u32::MAX);
            assert!(
                theirs < own,
                "{} (layer {own}) depends on {d} (layer {theirs}): dependencies go downward only",
                p.name
            );
        }
    }
}

#[test]
fn pure_crates_depend_on_their_allowlist_only() {
    let packages = workspace_packages();
    let ours: Vec<&str> = packages.iter().map(|p| p.name.as_str()).collect();
    for (name, allowed) in PURE {
        let p = packages
            .iter()
            .find(|p| p.name == *name)
            .unwrap_or_else(|| panic!("pure crate {name} is not in the workspace"));
        for d in &p.normal_deps {
            assert!(
                ours.contains(&d.as_str()) || allowed.contains(&d.as_str()),
                "pure crate {name} depends on {d}: no device, socket, thread or I/O crate; \
                 if {d} is pure, add it to its allowlist in tests/e2e/layers.rs"
            );
        }
    }
}

/// The first forbidden use in a source text, as (line, what).
fn forbidden_use(text: &str) -> Option<(usize, &'static str)> {
    const WORDS: &[(&str, &str)] = &[
        ("std::fs", "files"),
        ("std::net", "sockets"),
        ("std::thread", "threads"),
        ("std::process", "processes"),
        ("Instant", "a clock"),
        ("SystemTime", "a clock"),
    ];
    for (i, line) in text.lines().enumerate() {
        let code = line.split("//").next().unwrap_or("");
        for (word, what) in WORDS {
            if contains_word(code, word) {
                return Some((i + 1, what));
            }
        }
        // `use std::{fs, thread};`
        if let Some(group) = code.split("std::{").nth(1) {
            for (word, what) in [("fs", "files"), ("net", "sockets"), ("thread", "threads")] {
                if contains_word(group, word) {
                    return Some((i + 1, what));
                }
            }
        }
    }
    None
}

fn contains_word(text: &str, word: &str) -> bool {
    text.match_indices(word).any(|(at, _)| {
        let before = text[..at].chars().next_back();
        let after = text[at + word.len()..].chars().next();
        let ident = |c: Option<char>| c.is_some_and(|c| c.is_alphanumeric() || c == '_');
        !ident(before) && !ident(after)
    })
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn pure_crate_sources_use_no_files_sockets_threads_or_clocks() {
    let packages = workspace_packages();
    let mut found = BTreeMap::new();
    for (name, _) in PURE {
        let p = packages.iter().find(|p| p.name == *name).unwrap();
        let mut files = Vec::new();
        rust_files(&p.manifest_dir.join("src"), &mut files);
        assert!(!files.is_empty(), "{name} has no sources under src/");
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap();
            if let Some((line, what)) = forbidden_use(&text) {
                found.insert(format!("{}:{line}", f.display()), what);
            }
        }
    }
    assert!(
        found.is_empty(),
        "pure crates use I/O, threads or clocks (move it to formats, devices or the binary): {found:?}"
    );
}

#[test]
fn the_scan_finds_what_it_forbids() {
    assert_eq!(
        forbidden_use("let t = std::time::Instant::now();"),
        Some((1, "a clock"))
    );
    assert_eq!(forbidden_use("x\nuse std::{fs, io};"), Some((2, "files")));
    assert_eq!(forbidden_use("std::thread::spawn(f)"), Some((1, "threads")));
    assert_eq!(
        forbidden_use("use std::net::UdpSocket;"),
        Some((1, "sockets"))
    );
    assert_eq!(
        forbidden_use("// std::fs in a comment is fine\nlet inst = 1;"),
        None
    );
    assert_eq!(forbidden_use("struct InstantView; let fsx = 2;"), None);
}
