//! Record/replay end to end: bit-exact replay, deterministic recordings, divergence
//! reports, damaged traces, and secrets.

use crate::common;

use common::{bin, json};
use std::path::{Path, PathBuf};
use std::process::Output;

fn tmp(name: &str) -> PathBuf {
    common::tmp("trace", name)
}

/// The binary with an API key in its environment (a recording must never keep it).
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

#[test]
fn record_replay_is_bit_exact_and_deterministic() {
    let d = tmp("rr");
    let (a, b) = (d.join("a"), d.join("b"));
    let o = record(&a, &d.join("run.json"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let files: Vec<_> = std::fs::read_dir(&a).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 3);
    // No oracle was asked the same question twice in an episode, though frames recur (the
    // initial turn ends where it began) and the detector looks at every one: the memo
    // answers the repeats.
    let mut recurring = 0;
    for f in &files {
        let t = histnav::run::read_trace(f).unwrap();
        let mut keys = std::collections::BTreeSet::new();
        for m in t.oracles.iter().filter(|m| m.response.is_some()) {
            assert!(keys.insert(&m.key), "{}: {} asked twice at step {}", f.display(), m.oracle, m.step);
        }
        let mut frames = std::collections::BTreeSet::new();
        recurring += t.observations.iter().filter(|o| !frames.insert(&o.rgb)).count();
    }
    assert!(recurring > 0, "no frame recurs: the test shows nothing");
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
    // The key in the environment is in no message, attachment or metadata record (decoded;
    // the simulated VLM never sends it — tests/suite/http_vlm.rs checks a live server echoing it).
    for f in &files {
        assert_eq!(common::found_in_trace(f, "sk-histnav-test-secret-42"), Vec::<String>::new(), "secret found in {}", f.display());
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
    // A difference is an answer, not an error.
    assert!(!String::from_utf8_lossy(&o.stderr).contains("error"), "{}", String::from_utf8_lossy(&o.stderr));
    // Two folders are paired by file name; the changed subfield is named by its path.
    let o = run(&["diff", a.to_str().unwrap(), b.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
    let c = tmp("diff-folders");
    for f in &files[..2] {
        std::fs::copy(f, c.join(f.file_name().unwrap())).unwrap();
    }
    std::fs::copy(&files[1], c.join(files[0].file_name().unwrap())).unwrap();
    let o = run(&["diff", a.to_str().unwrap(), c.to_str().unwrap(), "--json"]);
    assert_eq!(o.status.code(), Some(1));
    let v = json(&o);
    assert_eq!(v["pairs"].as_array().unwrap().len(), 2);
    assert_eq!(v["only_in_a"].as_array().unwrap().len(), files.len() - 2);
    let rows = v["pairs"][0]["rows"].as_array().unwrap();
    assert!(rows.iter().any(|r| r[0] == "episode.id"), "{rows:?}");
    assert!(v["pairs"][1]["rows"].is_null(), "the second pair is the same file");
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
    assert_eq!(d0["kind"], "prompt");
    assert_eq!(d0["step"], 0);
    let fields: Vec<&str> = d0["differing_fields"].as_array().unwrap().iter().map(|f| f["field"].as_str().unwrap()).collect();
    assert_eq!(fields.len(), 1, "{fields:?}");
    assert!(fields[0].starts_with("prompts/action_scores.txt, line "), "{fields:?}");
    assert!(d0["differing_fields"][0]["now"].as_str().unwrap().contains("looking for"));
    // The text report shows the changed line, names the file, and the review the outcome.
    let o = run(&["replay", a.to_str().unwrap(), "--prompts", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("field `prompts/action_scores.txt, line") && text.contains("looking for"), "{text}");
    assert!(text.contains("diverged at step 0 (prompt: prompts/action_scores.txt, line"), "{text}");
    assert!(text.contains(".full.mcap") && text.contains(" → "), "{text}");
    // --as-recorded with today's templates: the first request that carries the prompt is
    // where the replay parts, naming the prompt.
    let o = run(&["replay", a.to_str().unwrap(), "--prompts", p.to_str().unwrap(), "--as-recorded", "--json"]);
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(json(&o)["divergences"][0]["kind"], "prompt");
    let t = histnav::run::read_trace(&std::fs::read_dir(&a).unwrap().map(|e| e.unwrap().path()).min().unwrap()).unwrap();
    let changed = std::sync::Arc::new(histnav::run::prompts::load(&p).unwrap());
    let vlm = histnav::run::replay::replay_trace(&t, Some(changed)).unwrap().divergence.unwrap();
    let fields: Vec<&str> = vlm.differing_fields.iter().map(|f| f.field.as_str()).collect();
    assert_eq!((vlm.kind.to_string().as_str(), fields), ("vlm", vec!["prompt", "template_sha256"]));
    // Fill mode re-records with the new prompt: the new trace then replays cleanly with it.
    let filled = d.join("filled");
    let o = run(&["replay", a.to_str().unwrap(), "--prompts", p.to_str().unwrap(), "--mode", "fill", "--out", filled.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(said.contains("requests answered by the oracles"), "{said}");
    // Named per oracle (a VLM server's log counts only its own): "427 (vlm 270, detector
    // 154, segmenter 3)", the parts adding up to the total.
    let counts = said.split(": ").nth(1).unwrap();
    let total: u32 = counts.split(' ').next().unwrap().parse().unwrap();
    let inside = counts.split_once('(').and_then(|(_, r)| r.split_once(')')).map(|(i, _)| i).unwrap();
    let parts: Vec<(&str, u32)> = inside.split(", ").map(|p| p.split_once(' ').map(|(k, n)| (k, n.parse().unwrap())).unwrap()).collect();
    assert!(parts.iter().any(|(k, n)| *k == "vlm" && *n > 0), "{said}");
    assert_eq!(parts.iter().map(|p| p.1).sum::<u32>(), total, "{said}");
    let o = run(&["replay", filled.to_str().unwrap(), "--prompts", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
}

#[test]
fn a_changed_default_is_a_divergence_naming_the_field_and_the_episode_goes_on() {
    let d = tmp("default");
    let a = d.join("t");
    assert!(record(&a, &d.join("r.json")).status.success());
    let f = std::fs::read_dir(&a).unwrap().map(|e| e.unwrap().path()).min().unwrap();
    // As if the trace had been recorded when λ defaulted to 0.3 (its recorded options do
    // not name λ, so today's default, 0.2, applies now).
    let edited = d.join("edited");
    std::fs::create_dir_all(&edited).unwrap();
    let g = edited.join(f.file_name().unwrap());
    assert!(rewrite_with(&f, &g, |schema, data| {
        if !schema.starts_with("histnav.EpisodeHeader") {
            return false;
        }
        let mut h: histnav::run::Header = rmp_serde::from_slice(data).unwrap();
        assert_eq!(h.config.agent.value_map.lambda, 0.2);
        assert!(h.options.as_ref().is_some_and(|o| o.lambda.is_none()), "{:?}", h.options);
        h.config.agent.value_map.lambda = 0.3;
        *data = rmp_serde::to_vec_named(&h).unwrap();
        true
    }));
    let o = run(&["replay", edited.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("config.agent.value_map.lambda: recorded 0.3, now 0.2"), "{text}");
    // The review says what became of the episode with today's code, and the table keeps it.
    assert!(text.contains("diverged at step 0 (config: config.agent.value_map.lambda)"), "{text}");
    assert!(text.contains("1 diverged episodes are in the table with today's outcome"), "{text}");
    let v = json(&run(&["replay", edited.to_str().unwrap(), "--json"]));
    assert!(v["episodes"][0]["continued"]["steps"].as_u64().is_some(), "{v}");
    // The untouched trace reproduces, today and as recorded.
    for how in [None, Some("--as-recorded")] {
        let mut args = vec!["replay", a.to_str().unwrap()];
        args.extend(how);
        let o = run(&args);
        assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
    }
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
    assert_eq!(o.status.code(), Some(2), "a partial trace is reported with exit 2");
    let o = run(&["inspect", rec.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stdout).contains("PARTIAL"), "a recovered trace never claims to be complete");
    // --recover never overwrites the trace it reads, by its own name or through a link.
    let before = std::fs::read(&rec).unwrap();
    let link = d.join("link.mcap");
    #[cfg(unix)]
    std::os::unix::fs::symlink(&rec, &link).unwrap();
    for out in [&rec, &link] {
        let o = run(&["inspect", rec.to_str().unwrap(), "--recover", out.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(String::from_utf8_lossy(&o.stderr).contains("is the trace being read"));
    }
    assert_eq!(std::fs::read(&rec).unwrap(), before);
    // Fill mode refuses a partial trace unless told.
    let o = run(&["replay", cut.to_str().unwrap(), "--mode", "fill", "--out", d.join("filled").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--fill-partial"), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!d.join("filled").join(cut.file_name().unwrap()).exists());
    // A flipped byte in the summary section (indexes, statistics) fails the footer's CRC:
    // damaged, as the official reader says, never "complete".
    let summary_start = u64::from_le_bytes(bytes[bytes.len() - 8 - 20..bytes.len() - 8 - 12].try_into().unwrap()) as usize;
    let mut summary = bytes.clone();
    summary[summary_start + 12] ^= 0x01;
    let sm = d.join("summary.mcap");
    std::fs::write(&sm, &summary).unwrap();
    let o = run(&["inspect", sm.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(2), "{text}");
    assert!(text.contains("PARTIAL") && text.contains("summary section fails its CRC"), "{text}");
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
        let t = histnav::run::read_trace(&p);
        if let Ok(t) = t {
            assert!(!t.is_complete(), "a cut at {n} bytes claims to be complete");
            assert!(histnav::run::replay::replay_trace(&t, None).is_err());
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
    assert_eq!(eps.len(), 8);
    assert!(eps.iter().any(|e| e["success"] == true) && eps.iter().any(|e| e["success"] == false));
    // Recorded with their options, they replay against today's configuration (no note).
    assert!(eps.iter().all(|e| e["reproduced"] == true && e["basis"].is_null()), "{v}");
}

/// The ids of every RGB, depth and semantic frame of every observation.
fn frames_of(t: &histnav::run::Trace) -> Vec<String> {
    t.observations.iter().flat_map(|o| [Some(o.rgb.clone()), Some(o.depth.clone()), o.semantic.clone()]).flatten().collect()
}

#[test]
fn frames_stream_from_chunks_of_their_own() {
    use histnav::run::{read_trace, read_trace_verified, read_trace_with};
    use histnav::trace::reader::{FrameCursor, ReadOptions};
    let d = tmp("stream");
    let a = d.join("t");
    assert!(record(&a, &d.join("r.json")).status.success());
    let f = std::fs::read_dir(&a).unwrap().map(|e| e.unwrap().path()).min().unwrap();
    // A replay read leaves every frame in the file (chunks of their own, left packed);
    // a verified read unpacks and hashes everything, and keeps a small trace's frames.
    let streamed = read_trace(&f).unwrap();
    let kept = read_trace_verified(&f).unwrap();
    assert_eq!(streamed.format_version(), 2);
    assert!(streamed.is_complete() && kept.is_complete());
    assert!(streamed.streams_frames() && !kept.streams_frames());
    let frames = frames_of(&kept);
    assert!(frames.iter().all(|id| !streamed.blobs.contains_key(id)), "a replay read unpacked a frame chunk");
    assert!(frames.iter().all(|id| kept.blobs.contains_key(id)));
    assert_eq!(streamed.channel_counts, kept.channel_counts, "packed chunks are counted from their index");
    assert_eq!(kept.blobs.len() - streamed.blobs.len(), frames.iter().collect::<std::collections::BTreeSet<_>>().len());
    // The same bytes either way, in order and in reverse; in order each frame chunk is
    // unpacked about once (a frame that recurs — the initial turn ends where it began —
    // sends the cursor back to its chunk).
    let (mut ck, mut cs) = (FrameCursor::new(&kept, true).unwrap(), FrameCursor::new(&streamed, true).unwrap());
    for id in &frames {
        assert_eq!(ck.fetch(id).unwrap(), cs.fetch(id).unwrap(), "frame {id}");
    }
    let mut rgbd = FrameCursor::new(&kept, false).unwrap();
    for o in &kept.observations {
        rgbd.fetch(&o.rgb).unwrap();
        rgbd.fetch(&o.depth).unwrap();
    }
    assert_eq!(rgbd.unpacked(), 0, "kept RGB and depth frames need no unpacking (semantic frames are never kept)");
    let in_order = cs.unpacked();
    assert!(in_order > 0 && in_order < frames.len() / 2, "{in_order} unpackings for {} frames", frames.len());
    let mut back = FrameCursor::new(&streamed, false).unwrap();
    for o in kept.observations.iter().rev() {
        assert_eq!(back.fetch(&o.depth).unwrap(), ck.fetch(&o.depth).unwrap());
    }
    assert!(back.fetch("0000").is_err(), "an unknown blob is an error, not a panic");
    // Budget 0 streams a verified read's frames too.
    let verified_streamed = read_trace_with(&f, ReadOptions { frame_budget: 0, ..ReadOptions::verified() }).unwrap();
    assert!(verified_streamed.streams_frames());
    let mut vs = FrameCursor::new(&verified_streamed, true).unwrap();
    assert!(frames.iter().all(|id| vs.fetch(id).unwrap() == ck.fetch(id).unwrap()));
    // Replay reproduces from streamed frames as from kept ones.
    let rk = histnav::run::replay::replay_trace(&kept, None).unwrap();
    let rs = histnav::run::replay::replay_trace(&streamed, None).unwrap();
    assert!(rk.reproduced && rs.reproduced);
    assert_eq!(rk.final_hash, rs.final_hash);
    // A recovered copy holds the same blobs either way.
    let (ok, os) = (d.join("kept.mcap"), d.join("streamed.mcap"));
    histnav::trace::inspect::recover(&kept, &ok).unwrap();
    histnav::trace::inspect::recover(&streamed, &os).unwrap();
    let (tk, ts) = (read_trace_verified(&ok).unwrap(), read_trace_verified(&os).unwrap());
    assert_eq!(tk.blobs.keys().collect::<Vec<_>>(), ts.blobs.keys().collect::<Vec<_>>());
    assert_eq!(tk.blobs.len(), kept.blobs.len());
}

#[test]
fn version_1_traces_still_replay() {
    use histnav::run::{read_trace, read_trace_with};
    use histnav::trace::reader::ReadOptions;
    // Recorded before format 2 (frames among the answer blobs, mixed chunks, no recorded
    // image hashes); a format-2 trace of the same policy is traces/builtin-2024-0019.fbe.mcap.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let v1 = root.join("tests/fixtures/v1/builtin-2024-0010.fbe.mcap");
    let t = read_trace(&v1).unwrap();
    assert_eq!(t.format_version(), 1);
    assert!(t.observations.iter().all(|o| o.image_sha256.is_none()));
    assert!(!t.streams_frames(), "a small version-1 trace keeps its frames");
    let streamed = read_trace_with(&v1, ReadOptions { frame_budget: 0, ..ReadOptions::default() }).unwrap();
    assert!(streamed.streams_frames());
    let now = read_trace(&root.join("traces/builtin-2024-0019.fbe.mcap")).unwrap();
    assert_eq!(now.format_version(), histnav::trace::FORMAT_VERSION);
    let outcomes: Vec<_> = [&t, &streamed, &now].iter().map(|t| histnav::run::replay::replay_trace(t, None).unwrap()).collect();
    assert!(outcomes.iter().all(|o| o.reproduced), "{:?}", outcomes.iter().map(|o| &o.divergence).collect::<Vec<_>>());
    // Read whole or streamed, the version-1 trace replays to the same end. (Its episode is
    // not re-recorded today: the builtin houses have changed since.)
    assert_eq!(outcomes[0].final_hash, outcomes[1].final_hash, "the two reads of one trace differ");
    let o = run(&["inspect", v1.to_str().unwrap()]);
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("complete"));
}

/// Copies a trace message by message (the mcap crate's own layout, CRCs recomputed),
/// letting `edit` change one message (given its schema name and payload): a file that is
/// well-formed but not what was recorded.
fn rewrite_with(src: &Path, dst: &Path, mut edit: impl FnMut(&str, &mut Vec<u8>) -> bool) -> bool {
    let buf = std::fs::read(src).unwrap();
    let out = std::io::BufWriter::new(std::fs::File::create(dst).unwrap());
    let mut w = mcap::WriteOptions::new().compression(Some(mcap::Compression::Zstd)).create(out).unwrap();
    let mut edited = false;
    for m in mcap::MessageStream::new(&buf).unwrap() {
        let mut m = m.unwrap();
        let schema = m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
        let mut data = m.data.to_vec();
        if !edited && edit(&schema, &mut data) {
            edited = true;
            m.data = std::borrow::Cow::Owned(data);
        }
        w.write(&m).unwrap();
    }
    w.finish().unwrap();
    edited
}

/// [`rewrite_with`] editing one blob.
fn rewrite(src: &Path, dst: &Path, mut edit: impl FnMut(&mut histnav::trace::schema::BlobMsg) -> bool) -> bool {
    rewrite_with(src, dst, |schema, data| {
        if !schema.starts_with("histnav.Blob") {
            return false;
        }
        let mut b: histnav::trace::schema::BlobMsg = rmp_serde::from_slice(data).unwrap();
        let hit = edit(&mut b);
        if hit {
            *data = rmp_serde::to_vec_named(&b).unwrap();
        }
        hit
    })
}

#[test]
fn blobs_that_do_not_hash_to_their_id_are_found() {
    use histnav::run::replay::replay_trace;
    use histnav::run::{read_trace, read_trace_verified};
    let d = tmp("tamper");
    let a = d.join("t");
    assert!(record(&a, &d.join("r.json")).status.success());
    let f = std::fs::read_dir(&a).unwrap().map(|e| e.unwrap().path()).min().unwrap();
    assert!(replay_trace(&read_trace(&f).unwrap(), None).unwrap().reproduced);
    // An observation naming a blob id shorter than `diff` shows: a difference, no panic.
    let short = d.join("short.mcap");
    assert!(rewrite_with(&f, &short, |schema, data| schema.starts_with("histnav.Observation") && {
        let mut o: histnav::trace::schema::ObservationMsg = rmp_serde::from_slice(data).unwrap();
        o.rgb = "ab".into();
        *data = rmp_serde::to_vec_named(&o).unwrap();
        true
    }));
    let o = run(&["diff", f.to_str().unwrap(), short.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("rgb ab "), "{}", String::from_utf8_lossy(&o.stdout));
    // A changed answer (a VLM reply): every read hashes answers, so replay refuses it.
    let reply = d.join("reply.mcap");
    assert!(rewrite(&f, &reply, |b| b.kind == "vlm_reply_utf8" && {
        b.bytes = b"Scores: 9.9, 9.9, 9.9".to_vec();
        true
    }));
    let t = read_trace(&reply).unwrap();
    assert!(t.damage.as_ref().map(|d| d.to_string()).is_some_and(|d| d.contains("does not hash to its id")), "{:?}", t.damage);
    let o = run(&["replay", reply.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    // A changed depth frame: a replay read does not hash frames, but the per-step state
    // hash commits to the maps the frame built, so the replay diverges by name.
    let depth = d.join("depth.mcap");
    assert!(rewrite(&f, &depth, |b| b.kind == "depth_f32le" && {
        b.bytes.iter_mut().for_each(|x| *x = 0);
        true
    }));
    let out = replay_trace(&read_trace(&depth).unwrap(), None).unwrap();
    assert!(!out.reproduced);
    assert_eq!(out.divergence.map(|d| d.kind.to_string()).as_deref(), Some("state_hash"));
    // A changed RGB frame: nothing a replay uses differs (its request keys take the
    // recorded image hash), so it reproduces; a verified read — `histnav inspect` — finds
    // both the frame and the recorded image hash that no longer matches it.
    let rgb = d.join("rgb.mcap");
    assert!(rewrite(&f, &rgb, |b| b.kind == "rgb_u8" && {
        b.bytes[0] ^= 1;
        true
    }));
    assert!(replay_trace(&read_trace(&rgb).unwrap(), None).unwrap().reproduced);
    let v = read_trace_verified(&rgb).unwrap();
    assert!(v.damage.as_ref().map(|d| d.to_string()).is_some_and(|d| d.contains("does not hash to its id")), "{:?}", v.damage);
    let o = run(&["inspect", rgb.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("PARTIAL"), "{}", String::from_utf8_lossy(&o.stdout));
    assert_eq!(o.status.code(), Some(2), "a trace that fails verification exits 2");
    // A recorded image hash that is not its frame's: the replay's request keys then miss
    // (a divergence naming the image), and a verified read names the observation.
    let image = d.join("image.mcap");
    assert!(rewrite_with(&f, &image, |schema, data| schema.starts_with("histnav.Observation") && {
        let mut o: histnav::trace::schema::ObservationMsg = rmp_serde::from_slice(data).unwrap();
        o.image_sha256 = Some("00".repeat(32));
        *data = rmp_serde::to_vec_named(&o).unwrap();
        true
    }));
    let out = replay_trace(&read_trace(&image).unwrap(), None).unwrap();
    let div = out.divergence.expect("a wrong image hash cannot replay");
    assert!(div.differing_fields.iter().any(|f| f.field.contains("image")), "{div}");
    let v = read_trace_verified(&image).unwrap();
    assert!(v.damage.as_ref().map(|d| d.to_string()).is_some_and(|d| d.contains("image hash")), "{:?}", v.damage);
}

/// A shipped trace's chunks: where each one's compressed bytes lie, and the topics it holds.
fn chunk_map(bytes: &[u8]) -> Vec<(std::ops::Range<usize>, Vec<String>)> {
    use histnav::trace::chunks::{self, Chunk, Records};
    use mcap::records::op;
    let (mut chunks, mut topics, mut in_summary) = (Vec::new(), std::collections::BTreeMap::new(), false);
    for r in Records::file(bytes).unwrap() {
        let r = r.unwrap();
        match r.op {
            op::CHUNK => {
                let c = Chunk::parse(r).unwrap();
                let at = c.compressed.as_ptr() as usize - bytes.as_ptr() as usize;
                chunks.push((at..at + c.compressed.len(), Vec::new()));
            }
            op::MESSAGE_INDEX if !in_summary => {
                if let (Some(c), Some((id, _))) = (chunks.last_mut(), chunks::message_index(r)) {
                    c.1.push(id);
                }
            }
            op::DATA_END => in_summary = true,
            op::CHANNEL if in_summary => {
                let (id, topic) = chunks::channel(r).unwrap();
                topics.insert(id, topic);
            }
            _ => {}
        }
    }
    chunks.into_iter().map(|(range, ids)| (range, ids.iter().map(|id| topics[id].clone()).collect())).collect()
}

#[test]
fn recovery_reads_past_a_damaged_chunk_and_keeps_a_readable_footers_result() {
    let d = tmp("salvage");
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("traces/builtin-2024-0005.full.mcap");
    let bytes = std::fs::read(&src).unwrap();
    let original = histnav::run::read_trace_verified(&src).unwrap();
    let n = original.steps.len();
    let chunks = chunk_map(&bytes);
    let damaged = |range: &std::ops::Range<usize>, name: &str| {
        let mut b = bytes.clone();
        b[(range.start + range.end) / 2] ^= 0x5a;
        let p = d.join(format!("{name}.mcap"));
        std::fs::write(&p, &b).unwrap();
        let out = d.join(format!("{name}.recovered.mcap"));
        let o = run(&["inspect", p.to_str().unwrap(), "--recover", out.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "a damaged trace is reported with exit 2");
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(!err.contains("panicked"), "{err}");
        (out, err)
    };
    // One flipped byte in a chunk of semantic frames: every step is recovered (only the
    // semantic frames of that chunk are lost), with the footer's result, and the copy's
    // steps are the original's, hash for hash.
    let (semantic, _) = chunks.iter().find(|(_, t)| t.iter().all(|t| t == "/histnav/frame/semantic")).expect("a semantic chunk");
    let (out, err) = damaged(semantic, "semantic");
    assert!(err.contains(&format!("recovered {n} of {n} steps")), "{err}");
    assert!(err.contains(&format!("1 of {} chunks damaged", chunks.len())) && err.contains("semantic frames were lost"), "{err}");
    assert!(err.contains("the footer's result is kept"), "{err}");
    let copy = histnav::run::read_trace_verified(&out).unwrap();
    assert!(copy.damage.is_none() && !copy.is_complete(), "a valid file that says it is a recovered copy");
    let hashes = |t: &histnav::run::Trace| t.steps.iter().map(|s| s.hash.clone()).collect::<Vec<_>>();
    assert_eq!(hashes(&copy), hashes(&original));
    let (f, g) = (copy.footer.as_ref().unwrap(), original.footer.as_ref().unwrap());
    assert_eq!(serde_json::to_value(&f.result).unwrap(), serde_json::to_value(&g.result).unwrap());
    assert!(f.result.is_some() && f.error.as_deref().unwrap().contains("the result is the original recording's"));
    // …and it replays: the fill of a partial trace serves every step from the copy and
    // reaches the original's final hash without asking an oracle.
    let filled = d.join("filled");
    let o = run(&["replay", out.to_str().unwrap(), "--mode", "fill", "--fill-partial", "--out", filled.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains(" 0 requests answered by the oracles"), "{}", String::from_utf8_lossy(&o.stderr));
    // One flipped byte in a chunk of RGB and depth frames: the copy ends before the first
    // step whose frame was in it, and says so.
    let mid = chunks.iter().filter(|(_, t)| t.iter().any(|t| t == "/histnav/frame/rgb")).nth(3).expect("a fourth frame chunk");
    let (out, err) = damaged(&mid.0, "frames");
    let copy = histnav::run::read_trace_verified(&out).unwrap();
    assert!(!copy.steps.is_empty() && copy.steps.len() < n, "{err}");
    assert!(err.contains("a frame of step") && err.contains("was lost"), "{err}");
    assert_eq!(hashes(&copy)[..], hashes(&original)[..copy.steps.len()]);
    // Every chunk damaged in turn: a valid copy, a prefix of the original's steps with
    // every oracle exchange and action of those steps, never a panic.
    let upto = |t: &histnav::run::Trace, k: usize| {
        let last = t.steps.get(k.wrapping_sub(1)).map_or(-1, |s| s.step as i64);
        let o: Vec<_> = t.oracles.iter().filter(|m| (m.step as i64) <= last).map(|m| serde_json::to_value(m).unwrap()).collect();
        let a: Vec<_> = t.actions.iter().filter(|m| (m.step as i64) <= last).map(|m| serde_json::to_value(m).unwrap()).collect();
        (o, a)
    };
    for (i, (range, _)) in chunks.iter().enumerate() {
        let (out, err) = damaged(range, &format!("chunk{i}"));
        if let Ok(copy) = histnav::run::read_trace_verified(&out) {
            assert!(copy.damage.is_none(), "chunk {i}: {err}");
            assert_eq!(hashes(&copy)[..], hashes(&original)[..copy.steps.len()], "chunk {i}");
            assert!(
                upto(&copy, copy.steps.len()) == upto(&original, copy.steps.len()),
                "chunk {i}: an exchange of a recovered step is missing"
            );
        } else {
            assert!(i == 0, "only the header's chunk can leave nothing to recover: chunk {i}: {err}");
        }
    }
    // Our writer ends chunks between steps, so a lost chunk takes whole steps; a step that
    // lost only some of its messages (a gap in one topic's sequence numbers) is left out.
    let mut holed = histnav::run::read_trace_with(&src, histnav::trace::reader::ReadOptions::salvage()).unwrap();
    let j = holed.oracles.len() / 2;
    let k = holed.oracles[j].step;
    holed.oracles.remove(j);
    holed.salvage.as_mut().unwrap().unbroken.insert("/histnav/oracle".into(), j);
    let out = d.join("holed.recovered.mcap");
    let r = histnav::trace::inspect::recover(&holed, &out).unwrap();
    let copy = histnav::run::read_trace_verified(&out).unwrap();
    assert!(r.steps <= k as usize && r.steps > 0, "{r:?}, the hole at step {k}");
    assert!(upto(&copy, r.steps) == upto(&original, r.steps), "{r:?}");
    assert!(r.stopped.unwrap().contains("lost in a damaged chunk"));
}

#[test]
fn a_trace_whose_id_could_leave_a_directory_is_refused_by_every_verb() {
    // Found by a hostile user: a header id `../../../../ESCAPED` (the official writer takes
    // any string) made inspect call the trace complete and export/replay --render write
    // outside their folders.
    let d = tmp("escape");
    let shipped = first_shipped_trace();
    let t = histnav::run::read_trace(&shipped).unwrap();
    let mut header = t.header.clone();
    header.episode.id = "../../ESCAPED".into();
    let bad = d.join("inner").join("bad.mcap");
    std::fs::create_dir_all(bad.parent().unwrap()).unwrap();
    let w = histnav::trace::writer::TraceWriter::create(&bad, &header).unwrap();
    w.finish(t.footer.as_ref().unwrap()).unwrap();
    for args in [
        vec!["inspect", bad.to_str().unwrap()],
        vec!["replay", bad.to_str().unwrap(), "--render", d.join("inner/pics").to_str().unwrap()],
        vec!["export", "foxglove", bad.to_str().unwrap(), "--out", d.join("inner/fox").to_str().unwrap()],
    ] {
        let o = run(&args);
        let err = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("episode id \"../../ESCAPED\""), "{args:?}: {err}");
    }
    assert!(!d.join("ESCAPED.full.png").exists() && !d.parent().unwrap().join("ESCAPED.full.foxglove.mcap").exists());
}

#[cfg(target_os = "linux")]
#[test]
fn a_full_disk_says_so() {
    // Was "I/O error from writing, or reading a compression stream". /dev/full answers
    // every write with ENOSPC.
    let shipped = first_shipped_trace();
    let t = histnav::run::read_trace(&shipped).unwrap();
    let full = Path::new("/dev/full");
    let e = match histnav::trace::writer::TraceWriter::create(full, &t.header) {
        Err(e) => e,
        Ok(w) => w.finish(t.footer.as_ref().unwrap()).unwrap_err(),
    };
    assert!(e.to_string().contains("no space left on device"), "{e}");
}

#[test]
fn only_a_regular_file_is_read_as_a_trace() {
    // Was: /dev/zero read until out of memory, a FIFO blocked.
    for verb in [&["inspect"][..], &["replay"], &["export", "foxglove", "--out", "/tmp/histnav-never"]] {
        let mut args = verb.to_vec();
        args.insert(if verb[0] == "export" { 2 } else { 1 }, "/dev/zero");
        let o = run(&args);
        let err = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("not a regular file"), "{args:?}: {err}");
    }
}

#[test]
fn diff_refuses_a_damaged_trace_as_inspect_does() {
    // Was "no difference … identical", exit 0, where inspect said PARTIAL.
    let d = tmp("diff-damaged");
    let shipped = first_shipped_trace();
    let bytes = std::fs::read(&shipped).unwrap();
    let cut = d.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let o = run(&["inspect", cut.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    for (a, b) in [(&cut, &cut), (&shipped, &cut)] {
        let o = run(&["diff", a.to_str().unwrap(), b.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains("cut.mcap") && err.contains("diff compares whole traces"), "{err}");
    }
}

#[test]
fn a_prompt_edit_diverges_only_the_traces_whose_policy_renders_that_template() {
    // Was: every fbe trace (which asks no VLM) and every vlfm trace (similarity.txt only)
    // was flagged as diverged at step 0 when action_scores.txt changed.
    let d = tmp("prompt-scope");
    let p = d.join("p");
    std::fs::create_dir_all(&p).unwrap();
    for f in ["action_scores.txt", "verify.txt", "similarity.txt"] {
        std::fs::copy(Path::new("prompts").join(f), p.join(f)).unwrap();
    }
    let text = std::fs::read_to_string(p.join("action_scores.txt")).unwrap();
    std::fs::write(p.join("action_scores.txt"), text.replace("Maintain forward progress", "Keep moving")).unwrap();
    for (trace, code) in [("builtin-2024-0019.fbe.mcap", 0), ("builtin-2024-0019.vlfm.mcap", 0), ("builtin-2024-0019.full.mcap", 1)] {
        let o = run(&["replay", &format!("traces/{trace}"), "--prompts", p.to_str().unwrap()]);
        let out = String::from_utf8_lossy(&o.stdout);
        assert_eq!(o.status.code(), Some(code), "{trace}: {out}");
        if code == 1 {
            assert!(out.contains("diverged at step 0 (prompt: prompts/action_scores.txt, line 7)"), "{out}");
        }
    }
}

/// The first shipped trace, by name.
fn first_shipped_trace() -> PathBuf {
    std::fs::read_dir("traces").unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|x| x == "mcap")).min().unwrap()
}
