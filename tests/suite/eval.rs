//! Sharded evaluation and comparison tables.

use crate::common;

use common::run;

#[test]
fn shards_merged_equal_the_unsharded_run() {
    let d = common::tmp("eval", "shards");
    let p = |n: &str| d.join(n).to_str().unwrap().to_string();
    let base = ["run", "--episodes", "builtin:5@3", "--policy", "fbe", "--resolution", "64x48", "--map-size", "400"];
    assert!(run(&[&base[..], &["--out", &p("all.json")]].concat()).status.success());
    assert!(run(&[&base[..], &["--out", &p("s0.json"), "--shard", "0/2"]].concat()).status.success());
    assert!(run(&[&base[..], &["--out", &p("s1.json"), "--shard", "1/2"]].concat()).status.success());
    let o = run(&["eval", "merge", &p("s1.json"), &p("s0.json"), "--out", &p("merged.json")]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read(p("all.json")).unwrap(),
        std::fs::read(p("merged.json")).unwrap(),
        "merged shards differ from the unsharded run"
    );
    // A missing shard, a duplicated one, a file that is not a shard, a bad shard spec.
    let o = run(&["eval", "merge", &p("s0.json"), "--out", &p("x.json")]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("shard 1/2 is missing"));
    let o = run(&["eval", "merge", &p("s0.json"), &p("s0.json"), "--out", &p("x.json")]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("given twice"));
    let o = run(&["eval", "merge", &p("all.json"), "--out", &p("x.json")]);
    assert_eq!(o.status.code(), Some(2));
    // Shard files edited by hand: a shard index past the count, positions that are not
    // the shard's, an episode dropped — each refused by name, never a panic.
    let s0: serde_json::Value = serde_json::from_slice(&std::fs::read(p("s0.json")).unwrap()).unwrap();
    for (what, edit) in [
        ("index", Box::new(|v: &mut serde_json::Value| v["shard"]["index"] = 7.into()) as Box<dyn Fn(&mut serde_json::Value)>),
        ("positions", Box::new(|v: &mut serde_json::Value| v["positions"][0] = 99.into())),
        ("episodes", Box::new(|v: &mut serde_json::Value| v["results"]["episodes"].as_array_mut().unwrap().truncate(1))),
    ] {
        let mut v = s0.clone();
        v.as_object_mut().unwrap().remove("checksum");
        edit(&mut v);
        // Edited: its checksum no longer matches.
        std::fs::write(p("tampered.json"), v.to_string()).unwrap();
        let o = run(&["eval", "merge", &p("tampered.json"), &p("s1.json"), "--out", &p("x.json")]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{what}: {err}");
        assert!(err.contains("tampered.json") && err.contains("carries no checksum"), "{what}: {err}");
        // Edited and sealed again (a tool that rewrites the file): what it says of itself
        // must still hold together.
        std::fs::write(p("tampered.json"), histnav::eval::sealed::seal(&v).unwrap()).unwrap();
        let o = run(&["eval", "merge", &p("tampered.json"), &p("s1.json"), "--out", &p("x.json")]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{what}: {err}");
        assert!(err.contains("was the file edited") && !err.contains("panicked"), "{what}: {err}");
    }
    // A result copied from the other shard, and a shard's episodes in reverse: each id at
    // the wrong position is named (were merged with exit 0).
    let s1: serde_json::Value = serde_json::from_slice(&std::fs::read(p("s1.json")).unwrap()).unwrap();
    let copied = |v: &mut serde_json::Value| v["results"]["episodes"][0] = s1["results"]["episodes"][0].clone();
    let reversed = |v: &mut serde_json::Value| v["results"]["episodes"].as_array_mut().unwrap().reverse();
    for (what, edit) in [("copied", &copied as &dyn Fn(&mut serde_json::Value)), ("reversed", &reversed)] {
        let mut v = s0.clone();
        v.as_object_mut().unwrap().remove("checksum");
        edit(&mut v);
        std::fs::write(p("tampered.json"), histnav::eval::sealed::seal(&v).unwrap()).unwrap();
        let o = run(&["eval", "merge", &p("tampered.json"), &p("s1.json"), "--out", &p("x.json")]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{what}: {err}");
        assert!(err.contains("tampered.json: position 0 holds episode"), "{what}: {err}");
    }
    // The merged file may not overwrite a shard.
    let o = run(&["eval", "merge", &p("s0.json"), &p("s1.json"), "--out", &p("s0.json")]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("is one of the command's inputs"));
    for bad in ["2/2", "x/3", "1/0"] {
        let o = run(&[&base[..], &["--shard", bad]].concat());
        assert_eq!(o.status.code(), Some(2), "{bad}");
    }
    // The comparison table: Markdown and CSV, with intervals around the mean.
    let o = run(&["eval", "table", &p("all.json"), &p("merged.json")]);
    let t = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && t.contains("SR [95% CI]") && t.lines().filter(|l| l.contains("| fbe | all |")).count() == 2, "{t}");
    let o = run(&["eval", "table", &p("all.json"), "--csv"]);
    let csv = String::from_utf8_lossy(&o.stdout);
    let row: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    let (sr, lo, hi): (f64, f64, f64) = (row[4].parse().unwrap(), row[5].parse().unwrap(), row[6].parse().unwrap());
    assert!(lo <= sr && sr <= hi && (0.0..=1.0).contains(&lo) && hi <= 1.0, "{csv}");
    // Charts.
    let o = run(&["eval", "plot", &p("all.json"), "--out", &p("plots")]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["metrics", "distance"] {
        let bytes = std::fs::read(d.join("plots").join(format!("{f}.png"))).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{f}");
        let svg = std::fs::read_to_string(d.join("plots").join(format!("{f}.svg"))).unwrap();
        assert!(svg.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\"") && svg.contains("<text"), "{f}.svg");
    }
}

/// Merged shards are the unsharded run's bytes: three shards of an odd-sized set (floats
/// read back exactly — serde_json's `float_roundtrip`), and more shards than episodes
/// (empty shards), each for two policies.
#[test]
fn merging_is_byte_exact_for_uneven_and_empty_shards() {
    let d = common::tmp("eval", "exact");
    let p = |n: &str| d.join(n).to_str().unwrap().to_string();
    for (set, shards) in [("builtin:7@1", 3usize), ("builtin:2@4", 4)] {
        let base = ["run", "--episodes", set, "--policy", "fbe,full", "--resolution", "64x48", "--map-size", "400", "--max-steps", "120"];
        assert!(run(&[&base[..], &["--out", &p("all.json")]].concat()).status.success());
        let mut files = Vec::new();
        for i in 0..shards {
            let out = p(&format!("s{i}.json"));
            let o = run(&[&base[..], &["--out", &out, "--shard", &format!("{i}/{shards}")]].concat());
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            files.push(out);
        }
        for policy in ["fbe", "full"] {
            let mut args = vec!["eval".to_string(), "merge".to_string()];
            args.extend(files.iter().rev().map(|f| f.replace(".json", &format!(".{policy}.json"))));
            args.extend(["--out".to_string(), p("merged.json")]);
            let o = run(&args.iter().map(String::as_str).collect::<Vec<_>>());
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            assert_eq!(
                std::fs::read(p(&format!("all.{policy}.json"))).unwrap(),
                std::fs::read(p("merged.json")).unwrap(),
                "{set} in {shards} shards, {policy}: merged differs from the unsharded run"
            );
        }
    }
}

#[test]
fn bootstrap_is_seeded_and_sensible() {
    use histnav::eval::table::bootstrap_ci;
    let xs: Vec<f64> = (0..50).map(|i| (i % 2) as f64).collect();
    let a = bootstrap_ci(&xs, 1000, 7);
    assert_eq!(a, bootstrap_ci(&xs, 1000, 7));
    assert!(a.0 < 0.5 && a.1 > 0.5 && a.0 > 0.25 && a.1 < 0.75, "{a:?}");
    assert_eq!(bootstrap_ci(&[1.0; 10], 200, 1), (1.0, 1.0));
}

#[test]
fn a_success_rate_interval_does_not_collapse_at_zero_or_one() {
    // Was `SR 1.000 [1.000, 1.000]` from 8 episodes (a percentile bootstrap).
    use histnav::eval::table::wilson_ci;
    let (lo, hi) = wilson_ci(8, 8);
    assert!((lo - 0.676).abs() < 0.001 && hi == 1.0, "{lo} {hi}");
    let (lo, hi) = wilson_ci(0, 8);
    assert!(lo == 0.0 && (hi - 0.324).abs() < 0.001, "{lo} {hi}");
    // 51 of 61 (the formula by hand: [0.7239, 0.9084]).
    let (lo, hi) = wilson_ci(51, 61);
    assert!((lo - 0.7239).abs() < 0.0005 && (hi - 0.9084).abs() < 0.0005, "{lo} {hi}");
    assert_eq!(wilson_ci(0, 0), (0.0, 0.0));
}

#[test]
fn paired_differences_compare_the_same_episodes() {
    use histnav::eval::table::paired_differences;
    let d = common::tmp("eval", "paired");
    let out = d.join("r.json");
    let o = run(&["run", "--episodes", "builtin:6@7", "--resolution", "64x48", "--policy", "full,fbe", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |p: &str| histnav::eval::results_file::read(&d.join(p), 1 << 20).unwrap().into_results();
    let (full, fbe) = (read("r.full.json"), read("r.fbe.json"));
    let runs = [("full".to_string(), &full), ("fbe".to_string(), &fbe)];
    let p = &paired_differences(&runs)[0];
    let want = (full.summary.success_rate - fbe.summary.success_rate, full.summary.spl - fbe.summary.spl);
    assert_eq!(p.n, 6);
    assert!((p.sr.0 - want.0).abs() < 1e-12 && (p.spl.0 - want.1).abs() < 1e-12, "{p:?} vs {want:?}");
    assert!(p.sr.1 .0 <= p.sr.0 && p.sr.0 <= p.sr.1 .1, "{p:?}");
    let o = run(&["eval", "table", d.join("r.full.json").to_str().unwrap(), d.join("r.fbe.json").to_str().unwrap()]);
    let t = String::from_utf8_lossy(&o.stdout);
    assert!(t.contains("| r.full − r.fbe | 6 |"), "{t}");
}
