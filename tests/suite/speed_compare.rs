//! `scripts/speed-compare.sh`, the side-by-side comparison docs/performance.md's figures
//! are made with: it must say when two builds behave differently (and fail), and print its
//! table when they do not. Binaries are passed as paths (the test's own build), so nothing
//! is compiled; a set of one episode and one round keeps it quick. The figures themselves
//! are never asserted.

use crate::common;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    common::tmp("speed-compare", name)
}

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/speed-compare.sh")
}

/// The script on `old` and `new` with a small set, its work under `work`.
fn compare(work: &Path, old: &str, new: &str, extra: &[(&str, &str)]) -> Output {
    let mut c = Command::new("bash");
    c.arg(script()).arg(old).arg(new);
    for (k, v) in [
        ("SPEED_WORK", work.to_str().unwrap()),
        ("SPEED_EPISODES", "builtin:1@2024"),
        ("SPEED_ROUNDS", "1"),
        ("SPEED_SAME_EPISODES", "builtin:1@2024"),
        ("SPEED_SAME_POLICIES", "full,fbe"),
        ("SPEED_COUNT_EPISODES", "none"),
    ] {
        c.env(k, v);
    }
    for (k, v) in extra {
        c.env(k, v);
    }
    c.output().expect("bash runs")
}

#[test]
fn the_same_build_twice_behaves_the_same_and_gets_its_table() {
    let d = tmp("same");
    let bin = env!("CARGO_BIN_EXE_histnav");
    let o = compare(&d, bin, bin, &[]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("results JSON byte for byte: full identical fbe identical"), "{out}");
    assert!(out.contains("| 1 |") && out.contains("| median |") && out.contains("| best |"), "{out}");
    assert!(out.contains("new / old:"), "{out}");
    // Everything it wrote is under the directory it was given.
    assert!(d.join("out/timed-old.json").is_file() && d.join("histnav-new").is_file());
}

#[test]
fn a_build_that_plays_differently_is_named_and_fails_the_comparison() {
    let d = tmp("differs");
    // The "new build": the same binary, but the full agent's runs get the simulated VLM's
    // skill at 0, so they go differently and FBE's do not.
    let wrapper = d.join("histnav-unskilled");
    let bin = env!("CARGO_BIN_EXE_histnav");
    let body = format!("#!/bin/sh\ncase \" $* \" in *\" full \"*) exec '{bin}' \"$@\" --vlm-skill 0 ;; esac\nexec '{bin}' \"$@\"\n");
    std::fs::write(&wrapper, body).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&wrapper, std::fs::Permissions::from_mode(0o755)).unwrap();
    let o = compare(&d, bin, wrapper.to_str().unwrap(), &[]);
    let (out, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert_eq!(o.status.code(), Some(1), "{out}\n{err}");
    assert!(out.contains("full DIFFERENT fbe identical"), "{out}");
    assert!(err.contains("behave differently"), "{err}");
}

#[test]
fn bad_settings_and_unknown_revisions_exit_2_saying_what_was_wrong() {
    let d = tmp("bad");
    let bin = env!("CARGO_BIN_EXE_histnav");
    let o = compare(&d, bin, bin, &[("SPEED_ROUNDS", "many")]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("SPEED_ROUNDS must be a positive whole number"));
    let o = compare(&d, "no-such-revision-anywhere", bin, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("neither a git revision nor an executable file"));
}
