//! The crate's layering, checked on its source (ARCHITECTURE.md, "Architecture invariants"):
//! - the pure modules (the controller core: control, estimate, mission, core; and clock,
//!   supervisor, model, geometry, types) do no I/O, start no threads and know nothing of tokio;
//!   they import neither the vision pipeline, nor the link, nor the daemon;
//! - vision and link never import the daemon.
//!
//! Comments are skipped; anything else counts, tests inside the files included. `config.rs` and
//! `gains.rs` still read their files (issue 11: file loading moves to the daemon) and are not in
//! the pure list yet.

use std::path::{Path, PathBuf};

const PURE: &[&str] = &["control", "estimate", "mission", "core.rs", "clock.rs", "supervisor.rs", "supervisor", "model", "geometry.rs", "types.rs"];
const IO: &[&str] = &["tokio", "std::net", "std::fs", "std::thread", "std::process", "std::io::Read", "File::"];

fn files(rel: &str) -> Vec<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("src").join(rel);
    if p.is_dir() {
        let mut v: Vec<PathBuf> = std::fs::read_dir(&p).unwrap().map(|e| e.unwrap().path()).filter(|f| f.extension().is_some_and(|x| x == "rs")).collect();
        v.sort();
        v
    } else {
        vec![p]
    }
}

/// (file, line number, line) of every non-comment line containing one of `needles`.
fn offending(rels: &[&str], needles: &[&str]) -> Vec<String> {
    let mut out = Vec::new();
    for rel in rels {
        for f in files(rel) {
            let text = std::fs::read_to_string(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            for (i, line) in text.lines().enumerate() {
                let code = line.trim_start();
                if code.starts_with("//") {
                    continue;
                }
                let code = code.split(" //").next().unwrap_or(code);
                if let Some(n) = needles.iter().find(|n| code.contains(*n)) {
                    out.push(format!("{}:{}: {n}: {}", f.strip_prefix(env!("CARGO_MANIFEST_DIR")).unwrap_or(&f).display(), i + 1, line.trim()));
                }
            }
        }
    }
    out
}

#[test]
fn the_pure_modules_do_no_io_and_import_no_outer_layer() {
    let mut needles: Vec<&str> = IO.to_vec();
    needles.extend(["crate::vision", "crate::link", "crate::daemon", "super::vision", "super::link", "super::daemon"]);
    let bad = offending(PURE, &needles);
    assert!(bad.is_empty(), "the pure modules reach out:\n{}", bad.join("\n"));
}

#[test]
fn vision_and_link_never_import_the_daemon() {
    let bad = offending(&["vision", "link"], &["crate::daemon", "super::daemon"]);
    assert!(bad.is_empty(), "back-edges to the daemon:\n{}", bad.join("\n"));
}

#[test]
fn the_check_sees_an_import() {
    // The checker itself: the daemon does import tokio and the link.
    assert!(!offending(&["daemon"], &["tokio"]).is_empty());
    assert!(!offending(&["daemon"], &["crate::link"]).is_empty());
}
