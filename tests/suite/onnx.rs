//! The ONNX detector, segmenter and PointNav policy through a real ONNX Runtime on generated
//! models with known outputs (`tests/models/*.onnx`, from `scripts/make_test_models.py`), and
//! an episode recorded with all three that replays with no ONNX Runtime at all.
//!
//! ONNX Runtime comes from the `onnxruntime` wheel (`ORT_DYLIB_PATH`), which a plain
//! `cargo test` may not have: these tests are ignored by default, with that reason, so the
//! summary line says they did not run (never "passed" in 0.00 s). `.ci/run` installs the
//! runtime and runs them with `cargo test --test suite onnx:: -- --ignored`; run so, a test without
//! the runtime fails.

use crate::common;

use histnav::oracle::detector::Detector;
use histnav::oracle::frame::Frame;
use histnav::oracle::onnx::segmenter::{PIXEL_MEAN, PIXEL_STD};
use histnav::oracle::onnx::{OnnxDetector, OnnxPointNav, OnnxSegmenter};
use histnav::oracle::pointnav::{PointNavPolicy, PointNavRequest};
use histnav::oracle::segmenter::Segmenter;
use histnav::task::action::Action;
use histnav::task::Category;
use std::path::{Path, PathBuf};
use std::sync::Arc;

fn model(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/models").join(name)
}

/// Why these tests are ignored by default.
const NEEDS_ORT: &str = "needs ONNX Runtime (ORT_DYLIB_PATH); .ci/run installs it and runs these with --ignored";

/// ONNX Runtime is there: a test that runs (`--ignored`) without it fails, saying why.
fn require_runtime() {
    if let Err(e) = histnav::oracle::onnx::environment() {
        panic!("{NEEDS_ORT}: {e}");
    }
}

#[test]
#[ignore = "needs ONNX Runtime (ORT_DYLIB_PATH); .ci/run installs it and runs these with --ignored"]
fn yolo_detector_through_onnxruntime() {
    require_runtime();
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/models/yolo_test.onnx");
    let mut det = OnnxDetector::load(&model).expect("the test model loads");
    assert!(det.id().starts_with("onnx-detector/"));
    // A 128×64 frame: letterboxed into 64×64 with 16 px bars above and below. The test
    // model's tv row has the red channel of the letterboxed centre pixel as objectness, so
    // a pure red frame read as RGB in [0, 1] gives 0.9; blue (or red read as BGR) none.
    let coloured = |rgb: [u8; 3]| {
        let mut f = Frame::blank(128, 64);
        f.rgb = rgb.iter().copied().cycle().take(128 * 64 * 3).collect();
        f.invalidate();
        Arc::new(f)
    };
    let frame = Arc::new(Frame::blank(128, 64));
    let d = det.detect(&frame).unwrap();
    // Row 0 survives (couch → sofa); row 1 is its NMS duplicate; row 2 is a person (not a
    // target); row 3 is below the confidence threshold.
    assert_eq!(d.len(), 1, "{d:?}");
    assert_eq!(d[0].category, Category::Sofa);
    assert!((d[0].confidence - 0.9).abs() < 1e-6);
    assert_eq!(d[0].bbox, [44.0, 22.0, 84.0, 42.0]);
    // Deterministic: the same frame, the same answer.
    assert_eq!(det.detect(&frame).unwrap(), d);
    // The pixels reach the model in RGB order, scaled to [0, 1].
    let mut tv = |rgb: [u8; 3]| det.detect(&coloured(rgb)).unwrap().into_iter().find(|d| d.category == Category::TvMonitor);
    assert!((tv([255, 0, 0]).expect("red: the tv row fires").confidence - 0.9).abs() < 1e-5);
    assert!(tv([0, 0, 255]).is_none(), "blue has no red: a BGR swap would detect here");
    let half = tv([128, 0, 0]).expect("half red");
    assert!((half.confidence - 0.9 * 128.0 / 255.0).abs() < 1e-4, "not scaled by 1/255: {half:?}");
    // A missing model is a clear error, not a panic.
    let e = OnnxDetector::load(Path::new("/nonexistent/model.onnx")).err().expect("fails");
    assert!(e.to_string().contains("/nonexistent/model.onnx"), "{e}");
}

#[test]
#[ignore = "needs ONNX Runtime (ORT_DYLIB_PATH); .ci/run installs it and runs these with --ignored"]
fn mobile_sam_segmenter_through_onnxruntime() {
    require_runtime();
    let mut seg = OnnxSegmenter::load(&model("sam_encoder_test.onnx"), &model("sam_decoder_test.onnx")).expect("the test models load");
    assert!(seg.id().starts_with("onnx-mobile-sam/"));
    // 128×64: left half (u < 64) grey 100, right half 200. Resized to 64×32 (scale 0.5),
    // padded to 64×64 below. The test encoder averages 16×16 blocks: a 3×4×4 embedding.
    let mut f = Frame::blank(128, 64);
    for v in 0..64 {
        for u in 0..128 {
            let g = if u < 64 { 100 } else { 200 };
            f.rgb[(v * 128 + u) * 3..(v * 128 + u) * 3 + 3].copy_from_slice(&[g, g, g]);
        }
    }
    let frame = Arc::new(f);
    let (shape, emb) = seg.encode(&frame).unwrap();
    assert_eq!(shape, vec![1, 3, 4, 4]);
    let norm = |g: f32, c: usize| (g - PIXEL_MEAN[c]) / PIXEL_STD[c];
    for c in 0..3 {
        for (row, expect) in [(0, true), (1, true), (2, false), (3, false)] {
            for col in 0..4 {
                let want = if !expect {
                    0.0
                } else if col < 2 {
                    norm(100.0, c)
                } else {
                    norm(200.0, c)
                };
                let got = emb[c * 16 + row * 4 + col];
                assert!((got - want).abs() < 1e-5, "channel {c} block ({row},{col}): {got} vs {want}");
            }
        }
    }
    // The box (20, 10)–(60, 30) is (10, 5)–(30, 15) in the resized frame; the test decoder
    // puts positive logits on the 4-px cells whose centres lie strictly inside it: columns
    // 3–6 and rows 1–3 of its 16×16 grid, which are frame columns 24–55 and rows 8–31.
    let mask = seg.segment(&frame, [20.0, 10.0, 60.0, 30.0]).unwrap();
    assert_eq!((mask.width, mask.height), (128, 64));
    for v in 0..64usize {
        for u in 0..128usize {
            let want = (24..=55).contains(&u) && (8..=31).contains(&v);
            assert_eq!(mask.bits[v * 128 + u] == 1, want, "pixel ({u}, {v})");
        }
    }
    assert_eq!(seg.segment(&frame, [20.0, 10.0, 60.0, 30.0]).unwrap(), mask, "deterministic");
    // Wrong files say what is wrong, never panic.
    let e = OnnxSegmenter::load(&model("sam_decoder_test.onnx"), &model("sam_encoder_test.onnx")).err().expect("swapped");
    assert!(e.to_string().contains("image"), "{e}");
    let e = OnnxSegmenter::load(&model("sam_encoder_test.onnx"), Path::new("/nonexistent/dec.onnx")).err().expect("missing");
    assert!(e.to_string().contains("/nonexistent/dec.onnx"), "{e}");
}

#[test]
#[ignore = "needs ONNX Runtime (ORT_DYLIB_PATH); .ci/run installs it and runs these with --ignored"]
fn pointnav_policy_through_onnxruntime() {
    require_runtime();
    let mut pn = OnnxPointNav::load(&model("pointnav_test.onnx")).expect("the test model loads");
    assert!(pn.id().starts_with("onnx-pointnav/"));
    // Depth 2.75 m everywhere normalises to 0.5 between 0.5 and 5 m.
    let mut f = Frame::blank(32, 24);
    f.depth.iter_mut().for_each(|d| *d = 2.75);
    let frame = Arc::new(f);
    // First step after a reset: zero state, previous action stop (0), mask 0.
    let req = PointNavRequest { frame: &frame, rho: 2.0, theta: 0.5, hidden: &[], prev_action: Action::Stop, not_done: false };
    let a = pn.act(&req).unwrap();
    // logits = [-5ρ + 1.5, 1 + 0.1·0.5, 4θ − 0.2, −4θ − 0.2]
    let want = [-8.5f32, 1.05, 1.8, -2.2];
    assert!(a.logits.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-5), "{:?}", a.logits);
    assert_eq!(a.action, Action::TurnLeft);
    assert_eq!(a.hidden, vec![0.5; 8]);
    // The state comes back in: mean 0.5 → +0.025 on turn_left; previous action turn_left
    // (2) → +0.02 on turn_right; mask 1 → +0.02 on forward, +1 on the state.
    let req = PointNavRequest { frame: &frame, rho: 2.0, theta: 0.0, hidden: &a.hidden, prev_action: Action::TurnLeft, not_done: true };
    let b = pn.act(&req).unwrap();
    let want = [-8.5f32, 1.07, -0.175, -0.18];
    assert!(b.logits.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-5), "{:?}", b.logits);
    assert_eq!(b.action, Action::MoveForward);
    assert_eq!(b.hidden, vec![1.75; 8]);
    // Near the goal the policy stops.
    let req = PointNavRequest { frame: &frame, rho: 0.05, theta: 0.0, hidden: &[], prev_action: Action::Stop, not_done: false };
    assert_eq!(pn.act(&req).unwrap().action, Action::Stop);
    // A state of the wrong size is an error, not a panic.
    let req = PointNavRequest { frame: &frame, rho: 1.0, theta: 0.0, hidden: &[0.0; 3], prev_action: Action::Stop, not_done: true };
    assert!(pn.act(&req).unwrap_err().to_string().contains("3 values"));
    let e = OnnxPointNav::load(&model("yolo_test.onnx")).err().expect("not a policy");
    assert!(e.to_string().contains("depth"), "{e}");
}

#[test]
#[ignore = "needs ONNX Runtime (ORT_DYLIB_PATH); .ci/run installs it and runs these with --ignored"]
fn an_episode_recorded_with_onnx_models_replays_without_onnxruntime() {
    require_runtime();
    let d = common::tmp("onnx", "episode");
    let m = |n: &str| model(n).display().to_string();
    let record = d.join("rec");
    // Two episodes: the first of builtin:30@3 and its first sofa episode, where the test
    // detector's couch is verified, so the segmenter runs too (asserted below).
    let mut set = histnav::eval::episodes::generate(30, 3);
    let sofa = set.episodes.iter().find(|e| e.target == Category::Sofa).expect("a sofa episode").clone();
    set.episodes = vec![set.episodes[0].clone(), sofa];
    let episodes = d.join("episodes.json");
    std::fs::write(&episodes, serde_json::to_string(&set).unwrap()).unwrap();
    let o = common::bin()
        .args(["run", "--episodes", episodes.to_str().unwrap(), "--resolution", "64x48", "--map-size", "300", "--max-steps", "60"])
        .args(["--threads", "2"])
        .args(["--detector", &format!("onnx:{}", m("yolo_test.onnx"))])
        .args(["--segmenter", &format!("onnx:{},{}", m("sam_encoder_test.onnx"), m("sam_decoder_test.onnx"))])
        .args(["--pointnav", &format!("onnx:{}", m("pointnav_test.onnx"))])
        .args(["--record", record.to_str().unwrap(), "--out", d.join("run.json").to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let run: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("run.json")).unwrap()).unwrap();
    // The trace holds policy answers (the learned navigator really drove the agent).
    let inspect = common::bin().args(["inspect", "--json"]).arg(&record).output().unwrap();
    let text = String::from_utf8_lossy(&inspect.stdout);
    for oracle in ["\"pointnav\"", "\"segmenter\"", "onnx-detector/", "onnx-mobile-sam/", "onnx-pointnav/"] {
        assert!(
            text.contains(oracle),
            "no {oracle} in the traces (if the agent changed, pick an episode where the couch is verified): {text}"
        );
    }
    // A file that is not the model the flag names is a usage error before any episode.
    let o =
        common::bin().args(["run", "--episodes", "builtin:1@1", "--pointnav", &format!("onnx:{}", m("yolo_test.onnx"))]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no tensor input `depth`"), "{}", String::from_utf8_lossy(&o.stderr));
    // Replay with no ONNX Runtime anywhere: every answer comes from the traces.
    let o = common::bin().env_remove("ORT_DYLIB_PATH").args(["replay", "--json"]).arg(&record).output().unwrap();
    assert_eq!(o.status.code(), Some(0), "{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    let rep: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rep["summary"], run["summary"]);
    assert!(rep["episodes"].as_array().unwrap().iter().all(|e| e["reproduced"] == true));
}

#[test]
#[ignore = "needs ONNX Runtime (ORT_DYLIB_PATH); .ci/run installs it and runs these with --ignored"]
fn models_load_once_per_worker_thread_and_their_options_are_honoured() {
    require_runtime();
    let d = common::tmp("onnx", "once");
    let m = |n: &str| model(n).display().to_string();
    let run = |threads: &str, extra: &[&str], out: &str| {
        common::bin()
            .env("RUST_LOG", "histnav::oracle::onnx=debug")
            .args([
                "run",
                "--episodes",
                "builtin:3@3",
                "--resolution",
                "64x48",
                "--map-size",
                "300",
                "--max-steps",
                "30",
                "--threads",
                threads,
            ])
            .args(["--detector", &format!("onnx:{}", m("yolo_test.onnx"))])
            .args(["--segmenter", &format!("onnx:{},{}", m("sam_encoder_test.onnx"), m("sam_decoder_test.onnx"))])
            .args(["--pointnav", &format!("onnx:{}", m("pointnav_test.onnx"))])
            .args(extra)
            .args(["--out", d.join(out).to_str().unwrap()])
            .output()
            .unwrap()
    };
    // One worker thread: each of the four model files loaded once (the check before the
    // first episode), not once per episode.
    let o = run("1", &[], "one.json");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert_eq!(err.matches("loaded an ONNX model").count(), 4, "{err}");
    // Two worker threads: at most two of each, and the same results.
    let o = run("2", &[], "two.json");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!((4..=8).contains(&err.matches("loaded an ONNX model").count()), "{err}");
    let summary = |f: &str| serde_json::from_slice::<serde_json::Value>(&std::fs::read(d.join(f)).unwrap()).unwrap()["episodes"].clone();
    assert_eq!(summary("one.json"), summary("two.json"));
    // Intra-op threads are the sessions' option.
    let o = run("1", &["--onnx-threads", "2"], "intra.json");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success() && err.contains("threads=2"), "{err}");
    // CUDA on a CPU-only ONNX Runtime is a usage error naming what is missing.
    let o = run("1", &["--onnx-provider", "cuda"], "cuda.json");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("CUDA execution provider is not available") && err.contains("onnxruntime-gpu"), "{err}");
    let o = run("1", &["--onnx-threads", "0"], "zero.json");
    assert_eq!(o.status.code(), Some(2));
}
