//! Record/replay end to end: bit-exact replay, deterministic recordings, divergence
//! reports, damaged traces, and secrets.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_histnav"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("histnav-trace-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(args: &[&str]) -> Output {
    bin().args(args).env("HISTNAV_API_KEY", "sk-histnav-test-secret-42").output().unwrap()
}

fn record(dir: &Path, out: &Path) -> Output {
    run(&[
        "run",
        "--episodes",
        "builtin:3@101",
        "--policy",
        "full",
        "--resolution",
        "96x72",
        "--map-size",
        "400",
        "--record",
        dir.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
}

fn json(o: &Output) -> serde_json::Value {
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&o.stdout)))
}

#[test]
fn record_replay_is_bit_exact_and_deterministic() {
    let d = tmp("rr");
    let (a, b) = (d.join("a"), d.join("b"));
    let o = record(&a, &d.join("run.json"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let files: Vec<_> = std::fs::read_dir(&a).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 3);
    // Replay: exit 0, the same summary as the recording run.
    let r1 = run(&["replay", a.to_str().unwrap(), "--json", "--threads", "1"]);
    assert_eq!(r1.status.code(), Some(0), "{}", String::from_utf8_lossy(&r1.stderr));
    let rec: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("run.json")).unwrap()).unwrap();
    let rep = json(&r1);
    assert_eq!(rep["summary"], rec["summary"], "replayed summary differs from the recorded run");
    assert!(rep["divergences"].as_array().unwrap().is_empty());
    for (e, r) in rep["episodes"].as_array().unwrap().iter().zip(rec["episodes"].as_array().unwrap()) {
        assert_eq!(e["final_hash"], r["final_hash"]);
        assert_eq!(e["final_hash"], e["recorded_hash"]);
        assert_eq!(e["reproduced"], true);
    }
    // Twice, and with 2 threads: identical bytes.
    let r2 = run(&["replay", a.to_str().unwrap(), "--json", "--threads", "2"]);
    assert_eq!(r1.stdout, r2.stdout);
    let r3 = run(&["replay", a.to_str().unwrap(), "--json", "--threads", "2"]);
    assert_eq!(r2.stdout, r3.stdout);
    // Recording again gives identical files (simulated oracles: no timing in the bytes).
    let o = record(&b, &d.join("run2.json"));
    assert!(o.status.success());
    for f in &files {
        let other = b.join(f.file_name().unwrap());
        assert_eq!(std::fs::read(f).unwrap(), std::fs::read(&other).unwrap(), "{} differs between recordings", f.display());
    }
    // The API key in the environment never reaches a trace.
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        assert!(
            !bytes.windows(26).any(|w| w == b"sk-histnav-test-secret-42".as_slice() || w.starts_with(b"sk-histnav-test-secret")),
            "secret found in {}",
            f.display()
        );
    }
    // inspect names what is inside.
    let o = run(&["inspect", files[0].to_str().unwrap()]);
    let s = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    for needle in ["complete", "/histnav/oracle", "rgb_u8", "histnav-simulated-vlm/1", "bytes/step", "result"] {
        assert!(s.contains(needle), "inspect lacks {needle}: {s}");
    }
    // diff: identical files have no difference; different episodes do.
    let o = run(&["diff", files[0].to_str().unwrap(), b.join(files[0].file_name().unwrap()).to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
    let o = run(&["diff", files[0].to_str().unwrap(), files[1].to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stdout).contains("first difference at step 0"));
}

#[test]
fn a_changed_prompt_is_a_divergence_naming_the_prompt() {
    let d = tmp("prompt");
    let a = d.join("t");
    assert!(record(&a, &d.join("r.json")).status.success());
    let p = d.join("prompts");
    std::fs::create_dir_all(&p).unwrap();
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("prompts/action_scores.txt")).unwrap();
    std::fs::write(p.join("action_scores.txt"), text.replace("in search of", "looking for")).unwrap();
    let o = run(&["replay", a.to_str().unwrap(), "--prompts", p.to_str().unwrap(), "--json"]);
    assert_eq!(o.status.code(), Some(1));
    let v = json(&o);
    let d0 = &v["divergences"][0];
    assert_eq!(d0["kind"], "vlm");
    assert_eq!(d0["step"], 0);
    let fields: Vec<&str> = d0["differing_fields"].as_array().unwrap().iter().map(|f| f["field"].as_str().unwrap()).collect();
    assert_eq!(fields, vec!["prompt", "template_sha256"]);
    // The text report says the same in words.
    let o = run(&["replay", a.to_str().unwrap(), "--prompts", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stdout).contains("field `prompt` differs"));
    // Fill mode re-records with the new prompt: the new trace then replays cleanly with it.
    let filled = d.join("filled");
    let o = run(&["replay", a.to_str().unwrap(), "--prompts", p.to_str().unwrap(), "--mode", "fill", "--out", filled.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("answered live"));
    let o = run(&["replay", filled.to_str().unwrap(), "--prompts", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
}

#[test]
fn damaged_traces_are_reported_never_passed() {
    let d = tmp("damage");
    let a = d.join("t");
    assert!(record(&a, &d.join("r.json")).status.success());
    let f = std::fs::read_dir(&a).unwrap().map(|e| e.unwrap().path()).min().unwrap();
    let bytes = std::fs::read(&f).unwrap();
    // Cut at 60 %.
    let cut = d.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let o = run(&["replay", cut.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(matches!(o.status.code(), Some(1) | Some(2)), "{err}");
    assert!(err.contains("partial") && !err.contains("panicked"), "{err}");
    // inspect says partial and recovers the complete steps into a valid file.
    let rec = d.join("recovered.mcap");
    let o = run(&["inspect", cut.to_str().unwrap(), "--recover", rec.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("PARTIAL"));
    assert!(String::from_utf8_lossy(&o.stderr).contains("recovered"));
    let o = run(&["inspect", rec.to_str().unwrap()]);
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("PARTIAL"), "a recovered trace never claims to be complete");
    // A flipped byte inside a chunk fails its CRC.
    let mut flipped = bytes.clone();
    let at = bytes.len() / 3;
    flipped[at] ^= 0xff;
    let fl = d.join("flipped.mcap");
    std::fs::write(&fl, &flipped).unwrap();
    let o = run(&["replay", fl.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("CRC") || err.contains("corrupt"), "{err}");
    // Every cut point: no panic, never a silent pass.
    for k in 1..40 {
        let n = bytes.len() * k / 40;
        let p = d.join(format!("cut{k}.mcap"));
        std::fs::write(&p, &bytes[..n]).unwrap();
        let t = histnav::trace::reader::read_trace(&p);
        if let Ok(t) = t {
            assert!(!t.is_complete(), "a cut at {n} bytes claims to be complete");
            assert!(histnav::trace::replay::replay_trace(&t, None).is_err());
        }
    }
    // Not a trace at all.
    let junk = d.join("junk.mcap");
    std::fs::write(&junk, b"definitely not mcap").unwrap();
    let o = run(&["replay", junk.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!String::from_utf8_lossy(&o.stderr).contains("panicked"));
}

#[test]
fn shipped_traces_replay_bit_exactly() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("traces");
    let o = run(&["replay", dir.to_str().unwrap(), "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    let v = json(&o);
    let eps = v["episodes"].as_array().unwrap();
    assert_eq!(eps.len(), 6);
    assert!(eps.iter().any(|e| e["success"] == true) && eps.iter().any(|e| e["success"] == false));
}

#[test]
fn streamed_frames_replay_and_recover_like_kept_ones() {
    use histnav::trace::reader::{read_trace, read_trace_with_budget, FrameCursor};
    let d = tmp("stream");
    let a = d.join("t");
    assert!(record(&a, &d.join("r.json")).status.success());
    let f = std::fs::read_dir(&a).unwrap().map(|e| e.unwrap().path()).min().unwrap();
    let kept = read_trace(&f).unwrap();
    let streamed = read_trace_with_budget(&f, 0).unwrap();
    assert!(!kept.streams_frames(), "a small trace keeps its frames");
    assert!(streamed.streams_frames(), "budget 0 streams every frame");
    assert_eq!(kept.blobs.len(), streamed.blobs.len());
    // The same bytes either way, in order and out of order (the cursor rereads the file).
    // It holds only frames that recur later (a full initial turn ends where it began, so
    // its first frames come back) plus the ones just read.
    let (mut ck, mut cs) = (FrameCursor::new(&kept, true).unwrap(), FrameCursor::new(&streamed, true).unwrap());
    let mut most_held = 0;
    for o in &kept.observations {
        for id in [Some(&o.rgb), Some(&o.depth), o.semantic.as_ref()].into_iter().flatten() {
            assert_eq!(ck.fetch(id, o.step).unwrap(), cs.fetch(id, o.step).unwrap(), "blob {id} at step {}", o.step);
            most_held = most_held.max(cs.held());
        }
    }
    let mut uses = std::collections::BTreeMap::new();
    for o in &kept.observations {
        for id in [Some(&o.rgb), Some(&o.depth), o.semantic.as_ref()].into_iter().flatten() {
            *uses.entry(id.clone()).or_insert(0) += 1;
        }
    }
    let recurring = uses.values().filter(|&&n| n > 1).count();
    assert!(recurring > 0, "the initial turn repeats its first frames");
    assert!(most_held <= recurring + 3, "held {most_held} frames, {recurring} recur");
    let first = &kept.observations[0];
    let mut again = FrameCursor::new(&streamed, false).unwrap();
    let last = kept.observations.last().unwrap();
    let late = again.fetch(&last.depth, last.step).unwrap();
    assert_eq!(again.fetch(&first.rgb, 0).unwrap(), FrameCursor::new(&kept, false).unwrap().fetch(&first.rgb, 0).unwrap());
    assert_eq!(late.len(), last.width as usize * last.height as usize * 4);
    assert!(again.fetch("0000", 0).is_err(), "an unknown blob is an error, not a panic");
    // Replay reproduces from streamed frames.
    let rk = histnav::trace::replay::replay_trace(&kept, None).unwrap();
    let rs = histnav::trace::replay::replay_trace(&streamed, None).unwrap();
    assert!(rk.reproduced && rs.reproduced);
    assert_eq!(rk.final_hash, rs.final_hash);
    // A recovered copy holds the same blobs either way.
    let (ok, os) = (d.join("kept.mcap"), d.join("streamed.mcap"));
    histnav::trace::inspect::recover(&kept, &ok).unwrap();
    histnav::trace::inspect::recover(&streamed, &os).unwrap();
    let (tk, ts) = (read_trace(&ok).unwrap(), read_trace(&os).unwrap());
    assert_eq!(tk.blobs.keys().collect::<Vec<_>>(), ts.blobs.keys().collect::<Vec<_>>());
    assert_eq!(tk.blobs.len(), kept.blobs.len());
}
