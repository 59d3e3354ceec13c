//! The README's two set-up commands share one build: `cargo run` (no dev-dependencies) and
//! `cargo test` (with them) resolve the same features for every crate both use, so a fresh
//! clone compiles those crates and histnav once (Cargo.toml, "Feature unification").
//! A new dev-dependency that turns on another feature of a shared crate fails here, naming
//! the crate and both feature sets; docs/performance.md, "Set-up time", has the figures.

use std::collections::BTreeMap;

/// `cargo tree` as (package → its features), with or without the dev-dependencies.
fn features(with_dev: bool) -> BTreeMap<String, String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut c = std::process::Command::new(cargo);
    c.current_dir(env!("CARGO_MANIFEST_DIR")).args(["tree", "--locked", "--offline", "--prefix", "none", "-f", "{p}|{f}"]);
    if !with_dev {
        c.args(["-e", "no-dev"]);
    }
    let o = c.output().expect("cargo runs");
    assert!(o.status.success(), "cargo tree failed: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .filter_map(|l| l.trim_end_matches(" (*)").split_once('|'))
        .map(|(p, f)| (p.trim().to_string(), f.trim().to_string()))
        .collect()
}

#[test]
fn cargo_run_and_cargo_test_resolve_the_same_features_for_every_shared_crate() {
    let (run, test) = (features(false), features(true));
    assert!(run.len() > 100 && run.keys().any(|k| k.starts_with("histnav ")), "{run:?}");
    let differ: Vec<String> = run
        .iter()
        .filter_map(|(p, f)| match test.get(p) {
            Some(t) if t == f => None,
            t => Some(format!("{p}: `cargo run` has [{f}], `cargo test` [{}]", t.map_or("absent", |t| t.as_str()))),
        })
        .collect();
    assert!(
        differ.is_empty(),
        "these crates would be compiled twice on a fresh clone; add the test side's features to Cargo.toml's \
         unification list:\n{}",
        differ.join("\n")
    );
}
