//! The layer rules of docs/ARCHITECTURE.md, enforced on the source: every `crate::` path a
//! top-level module names must be one its row of the table allows (so there is no import
//! circle), and the agent core names no I/O, clock, thread, environment, hash-ordered
//! container or RNG. Unit tests (`#[cfg(test)]` items, and files that open with
//! `#![cfg(test)]`) may use any layer, as integration tests do.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The allowed imports, bottom-up: each layer may name the layers listed (and itself).
/// Keep in step with the table in docs/ARCHITECTURE.md (a test below compares them).
const LAYERS: &[(&str, &[&str])] = &[
    ("math", &[]),
    ("task", &["math"]),
    ("oracle", &["math", "task"]),
    ("core", &["math", "task", "oracle"]),
    ("sim", &["math", "task", "oracle"]),
    ("eval", &["math", "task", "oracle", "core", "sim"]),
    ("trace", &["math", "task", "oracle", "core"]),
    ("protocol", &["math", "task", "oracle"]),
    ("run", &["math", "task", "oracle", "core", "sim", "eval", "trace", "protocol"]),
    ("viz", &["math", "task", "oracle", "core", "sim", "eval", "run"]),
];

/// What the pure core may not name: I/O, clocks, threads, the process environment,
/// hash-ordered containers, OS or seeded randomness.
const CORE_FORBIDDEN: &[&str] = &[
    "std::fs",
    "std::io",
    "std::net",
    "std::time",
    "std::thread",
    "std::env",
    "std::process",
    "HashMap",
    "HashSet",
    "rand::",
    "rand_chacha",
    "getrandom",
];

/// The code of a source file: comments dropped (line comments, doc comments), and every
/// `#[cfg(test)]` item (a unit-test module, to its closing brace) left out.
fn code_of(text: &str) -> String {
    let mut out = String::new();
    // Inside a test item: the brace depth reached, once its first brace is seen.
    let mut skipping: Option<i64> = None;
    for line in text.lines() {
        let code = strip_comment(line);
        if skipping.is_none() && line.trim_start().starts_with("#[cfg(test)]") {
            skipping = Some(0);
            continue;
        }
        if let Some(depth) = skipping.as_mut() {
            let opened = code.contains('{');
            *depth += code.matches('{').count() as i64 - code.matches('}').count() as i64;
            if *depth <= 0 && (opened || code.trim_end().ends_with(';') || code.contains('}')) {
                skipping = None;
            }
            continue;
        }
        out.push_str(code);
        out.push('\n');
    }
    out
}

/// A line without its `//` comment (a `//` inside a string literal is kept).
fn strip_comment(line: &str) -> &str {
    let b = line.as_bytes();
    let mut in_str = false;
    let mut i = 0;
    while i < b.len() {
        match b[i] {
            b'\\' if in_str => i += 1,
            b'"' => in_str = !in_str,
            b'/' if !in_str && b.get(i + 1) == Some(&b'/') => return &line[..i],
            _ => {}
        }
        i += 1;
    }
    line
}

/// The top-level modules a piece of code names through `crate::` (`crate::a::…` and the
/// first names of `crate::{a, b::…}`).
fn crate_paths(code: &str) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    let mut rest = code;
    while let Some(i) = rest.find("crate::") {
        // `$crate::` in a macro and `histnav_crate::` are not ours.
        let before = rest[..i].chars().last();
        rest = &rest[i + "crate::".len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == '$') {
            continue;
        }
        if let Some(group) = rest.strip_prefix('{') {
            let end = group.find('}').unwrap_or(group.len());
            let mut depth = 0;
            let mut item = String::new();
            for c in group[..end].chars() {
                match c {
                    '{' => depth += 1,
                    '}' => depth -= 1,
                    ',' if depth == 0 => {
                        found.insert(first_name(&item));
                        item.clear();
                    }
                    _ => item.push(c),
                }
            }
            found.insert(first_name(&item));
        } else {
            found.insert(first_name(rest));
        }
    }
    found.remove("");
    found
}

fn first_name(s: &str) -> String {
    s.trim_start().chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect()
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let mut entries: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// Every violation in the library's sources (`src/`, the CLI aside): `file: message`.
fn violations(src: &Path) -> Vec<String> {
    let allowed: BTreeMap<&str, &[&str]> = LAYERS.iter().copied().collect();
    let mut out = Vec::new();
    for &(layer, _) in LAYERS {
        let mut files = Vec::new();
        let single = src.join(format!("{layer}.rs"));
        if single.is_file() {
            files.push(single);
        }
        rust_files(&src.join(layer), &mut files);
        assert!(!files.is_empty(), "layer {layer} has no source under {}", src.display());
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap();
            let shown = f.strip_prefix(src.parent().unwrap_or(src)).unwrap_or(&f).display().to_string();
            out.extend(check_file(layer, &allowed, &shown, &text));
        }
    }
    out
}

fn check_file(layer: &str, allowed: &BTreeMap<&str, &[&str]>, shown: &str, text: &str) -> Vec<String> {
    // A file that is a test module as a whole (`#![cfg(test)]` first) is test code.
    if text.lines().map(str::trim).find(|l| !l.is_empty()).is_some_and(|l| l.starts_with("#![cfg(test)]")) {
        return Vec::new();
    }
    let code = code_of(text);
    let mut out = Vec::new();
    for name in crate_paths(&code) {
        if name == layer {
            continue;
        }
        match allowed.get(name.as_str()) {
            None => out.push(format!("{shown}: names crate::{name}, which is no layer of the table")),
            Some(_) if !allowed[layer].contains(&name.as_str()) => {
                out.push(format!("{shown}: layer `{layer}` imports `{name}`, which the table does not allow"))
            }
            Some(_) => {}
        }
    }
    if layer == "core" {
        for word in CORE_FORBIDDEN {
            if code.contains(word) {
                out.push(format!("{shown}: the pure core names `{word}`"));
            }
        }
    }
    out
}

#[test]
fn every_import_is_one_the_layer_table_allows() {
    let v = violations(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    assert!(v.is_empty(), "layer rules broken ({}):\n{}", v.len(), v.join("\n"));
}

#[test]
fn the_table_allows_no_circle() {
    // Each layer may import only layers listed above it in the table.
    for (i, (layer, deps)) in LAYERS.iter().enumerate() {
        for d in *deps {
            let j = LAYERS.iter().position(|(l, _)| l == d).unwrap_or_else(|| panic!("{layer}: unknown layer {d}"));
            assert!(j < i, "{layer} may import {d}, which is not below it");
        }
    }
}

#[test]
fn the_architecture_document_shows_the_same_table() {
    let doc = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/ARCHITECTURE.md")).unwrap();
    for (layer, deps) in LAYERS {
        let row = doc.lines().find(|l| l.starts_with(&format!("| `{layer}` |"))).unwrap_or_else(|| panic!("no row for `{layer}`"));
        let cell = row.split('|').nth(3).unwrap_or("").trim();
        let listed: Vec<&str> = if cell == "—" { Vec::new() } else { cell.split(',').map(|s| s.trim().trim_matches('`')).collect() };
        assert_eq!(listed, deps.to_vec(), "docs/ARCHITECTURE.md's row for `{layer}`: {row}");
    }
}

#[test]
fn a_planted_violation_is_caught() {
    let allowed: BTreeMap<&str, &[&str]> = LAYERS.iter().copied().collect();
    // The boundary reaching up into the agent, the format into the drivers (grouped),
    // and a clock in the core: each reported.
    let up = check_file("oracle", &allowed, "oracle/x.rs", "use crate::core::agent::Policy;\n");
    assert_eq!(up, ["oracle/x.rs: layer `oracle` imports `core`, which the table does not allow"]);
    let grouped = check_file("trace", &allowed, "trace/x.rs", "use crate::{oracle::key, run::Meta};\n");
    assert_eq!(grouped, ["trace/x.rs: layer `trace` imports `run`, which the table does not allow"]);
    let clock = check_file("core", &allowed, "core/x.rs", "fn f() { let t = std::time::Instant::now(); }\n");
    assert_eq!(clock, ["core/x.rs: the pure core names `std::time`"]);
    let map = check_file("core", &allowed, "core/x.rs", "use std::collections::HashMap;\n");
    assert_eq!(map, ["core/x.rs: the pure core names `HashMap`"]);
    // Comments, strings with `//` and unit tests do not count — but code after a test
    // module does.
    let fine = "// crate::run is mentioned here\nlet u = \"http://x\"; // crate::eval\n#[cfg(test)]\nmod tests {\n    use crate::run::drive;\n    fn f() { let _ = 1; }\n}\n";
    assert!(check_file("core", &allowed, "core/x.rs", fine).is_empty());
    let after = format!("{fine}fn g() {{ let _ = std::time::Instant::now(); }}\n");
    assert_eq!(check_file("core", &allowed, "core/x.rs", &after), ["core/x.rs: the pure core names `std::time`"]);
}
