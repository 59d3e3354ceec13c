//! Helpers the integration tests share: the binary, fresh temporary directories, and a
//! loopback HTTP server. Each test crate uses some of them, so the rest are dead code there.
#![allow(dead_code)]

pub mod server;

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Output, Stdio};

/// The `histnav` binary Cargo built for the tests.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_histnav"))
}

/// A fresh, empty directory for one test (`suite` and `name` keep tests apart; the
/// process id keeps concurrent runs apart).
pub fn tmp(suite: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("histnav-{suite}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs the binary with `args`.
pub fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("the binary runs")
}

/// Runs the binary with `args`, `input` on its standard input.
pub fn with_stdin(args: &[&str], input: &str) -> Output {
    let mut child = bin().args(args).stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    // A child that stops reading (an input past its cap) closes the pipe: not a test error.
    let _ = child.stdin.take().unwrap().write_all(input.as_bytes());
    child.wait_with_output().unwrap()
}

/// The standard output as JSON (a test failure naming the output when it is not).
pub fn json(o: &Output) -> serde_json::Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&o.stdout)))
}

/// Where `needle` occurs in what a trace file holds, decoded: every message's payload
/// (decompressed from its chunk), every attachment, every metadata record. The raw file
/// bytes are zstd chunks, so a scan of them cannot find a secret; this can.
pub fn found_in_trace(path: &std::path::Path, needle: &str) -> Vec<String> {
    let buf = std::fs::read(path).unwrap();
    let n = needle.as_bytes();
    let has = |b: &[u8]| b.windows(n.len()).any(|w| w == n);
    let mut found = Vec::new();
    for m in mcap::MessageStream::new(&buf).unwrap() {
        let m = m.unwrap();
        if has(&m.data) {
            found.push(format!("message {} on {}", m.sequence, m.channel.topic));
        }
    }
    let summary = mcap::Summary::read(&buf).unwrap().expect("a summary");
    for a in &summary.attachment_indexes {
        let att = mcap::read::attachment(&buf, a).unwrap();
        if has(&att.data) || att.name.contains(needle) {
            found.push(format!("attachment {}", att.name));
        }
    }
    for md in &summary.metadata_indexes {
        let meta = mcap::read::metadata(&buf, md).unwrap();
        if meta.metadata.iter().any(|(k, v)| k.contains(needle) || v.contains(needle)) {
            found.push(format!("metadata {}", meta.name));
        }
    }
    found
}
