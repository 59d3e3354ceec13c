//! The `histnav` binary end to end: results, determinism, pictures, bad input, the
//! stdin tools.

use crate::common;

use common::{bin, run, with_stdin};
use std::path::PathBuf;
use std::process::Stdio;

fn tmp(name: &str) -> PathBuf {
    common::tmp("cli", name)
}

#[test]
fn fbe_run_succeeds_and_is_byte_identical_across_runs_and_threads() {
    let d = tmp("fbe");
    let a = d.join("a.json");
    let b = d.join("b.json");
    let render = d.join("pics");
    let common = ["run", "--sim", "builtin", "--episodes", "builtin:12@101", "--policy", "fbe", "--resolution", "160x120"];
    let o = run(&[&common[..], &["--out", a.to_str().unwrap(), "--threads", "2", "--render", render.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.contains("fbe") && table.contains("SPL"), "{table}");
    // Its stderr is no terminal here (as in a batch job): progress comes as plain lines.
    let progress = String::from_utf8_lossy(&o.stderr);
    assert!(progress.contains("fbe: 2/12 episodes") && progress.contains("fbe: 12/12 episodes"), "{progress}");
    let o = run(&[&common[..], &["--out", b.to_str().unwrap(), "--threads", "1"]].concat());
    assert!(o.status.success());
    let (ja, jb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert_eq!(ja, jb, "same arguments (and 1 vs 2 threads) must give byte-identical JSON");
    let v: serde_json::Value = serde_json::from_slice(&ja).unwrap();
    let s = &v["summary"];
    let (sr, spl) = (s["success_rate"].as_f64().unwrap(), s["spl"].as_f64().unwrap());
    assert!(0.0 <= spl && spl <= sr && sr <= 1.0, "spl {spl} sr {sr}");
    assert!(sr > 0.0, "some successes expected");
    assert_eq!(s["episodes"], 12);
    assert!(s["per_category"].as_object().unwrap().len() >= 2);
    let e0 = &v["episodes"][0];
    for k in ["id", "scene_seed", "target", "success", "spl", "steps", "path_length"] {
        assert!(!e0[k].is_null(), "episode field {k}");
    }
    assert!(v["config"]["camera"]["width"] == 160);
    // One picture per episode, real PNGs.
    let pics: Vec<_> = std::fs::read_dir(&render).unwrap().collect();
    assert_eq!(pics.len(), 12);
    let first = std::fs::read(pics[0].as_ref().unwrap().path()).unwrap();
    assert_eq!(&first[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn render_scene_writes_a_png() {
    let d = tmp("scene");
    let out = d.join("house.png");
    let o = run(&["render-scene", "--seed", "3", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert!(bytes.len() > 5000);
}

#[test]
fn episodes_prints_a_set() {
    let o = run(&["episodes", "builtin:3@7"]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["episodes"].as_array().unwrap().len(), 3);
    assert!(v["episodes"][0]["geodesic_distance"].as_f64().unwrap() >= 1.5);
    // The printed set reads back as an episode file and gives the same episodes.
    let d = tmp("eps");
    let f = d.join("set.json");
    std::fs::write(&f, &o.stdout).unwrap();
    let o2 = run(&["episodes", f.to_str().unwrap()]);
    assert!(o2.status.success(), "{}", String::from_utf8_lossy(&o2.stderr));
    let v2: serde_json::Value = serde_json::from_slice(&o2.stdout).unwrap();
    assert_eq!(v["episodes"], v2["episodes"]);
}

#[test]
fn bad_input_exits_2_with_a_clear_message() {
    let d = tmp("bad");
    let garbage = d.join("garbage.json");
    std::fs::write(&garbage, "{ not json").unwrap();
    let unknown = d.join("unknown.json");
    std::fs::write(&unknown, r#"[{"id":"a","scene_seed":1,"target":"couch","start":{"x":1.0,"y":1.0,"yaw":0.0}}]"#).unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["run", "--episodes", "builtin:x@y"], "builtin:N@SEED"),
        (vec!["run", "--episodes", "builtin:2@1", "--resolution", "0x5"], "width"),
        (vec!["run", "--episodes", garbage.to_str().unwrap()], "does not parse"),
        (vec!["run", "--episodes", unknown.to_str().unwrap()], "couch"),
        (vec!["run", "--episodes", "builtin:2@1", "--policy", "magic"], "unknown policy"),
        (vec!["run", "--episodes", "/nonexistent/x.json"], "cannot read"),
        (vec!["run", "--sim", "habitat"], "builtin"),
        (vec!["episodes", "builtin:5"], "builtin:N@SEED"),
        (vec!["render-scene", "--seed", "minus-one"], "invalid value"),
        (vec!["frobnicate"], "unrecognized"),
        (vec!["run", "--segmenter", "onnx:only-one.onnx"], "onnx:ENCODER,DECODER"),
        (vec!["run", "--pointnav", "ver"], "`geometric` or `onnx:PATH`"),
        (vec!["run", "--detector", "onnx:/nonexistent/y.onnx"], "no such file"),
        (vec!["replay", "traces", "--vlm", "http://127.0.0.1:9/v1"], "--mode fill"),
        (vec!["run", "--threads", "0"], "from 1 to 1024"),
        (vec!["run", "--episodes", "/dev/zero"], "not a regular file"),
        (vec!["run", "--out", "/nonexistent/dir/r.json"], "does not exist"),
        (vec!["run", "--threads", "100000"], "from 1 to 1024"),
        (vec!["run", "--vlm-model", "llava"], "it needs --vlm URL"),
        (vec!["run", "--vlm-temperature", "NaN"], "--vlm-temperature must be a finite number"),
        (
            vec!["run", "--vlm", "http://127.0.0.1:9/v1", "--vlm-model", "m", "--vlm-timeout-s", "inf"],
            "--vlm-timeout-s and --vlm-connect-timeout-s must be within",
        ),
        (vec!["replay", "traces", "--threads", "0"], "from 1 to 1024"),
    ];
    for (args, needle) in cases {
        let o = run(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: stderr lacks `{needle}`: {err}");
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
}

#[test]
fn inputs_are_bounded_and_ids_cannot_leave_their_directory() {
    let d = tmp("bounds");
    // Episode ids that would name files outside --record, and duplicates.
    let set = run(&["episodes", "builtin:2@7"]);
    let v: serde_json::Value = serde_json::from_slice(&set.stdout).unwrap();
    for (ids, needle) in
        [(["../../escape", "ok"], "it names files"), (["/abs/x", "ok"], "it names files"), (["same", "same"], "given twice")]
    {
        let mut v = v.clone();
        for (e, id) in v["episodes"].as_array_mut().unwrap().iter_mut().zip(ids) {
            e["id"] = id.into();
        }
        let f = d.join("set.json");
        std::fs::write(&f, v.to_string()).unwrap();
        let o = run(&["run", "--episodes", f.to_str().unwrap(), "--record", d.join("rec").to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{ids:?}");
        assert!(String::from_utf8_lossy(&o.stderr).contains(needle), "{ids:?}: {}", String::from_utf8_lossy(&o.stderr));
    }
    assert!(!d.join("rec").exists() && !d.parent().unwrap().join("escape.full.mcap").exists());
    // A prompt template past its cap; stdin past its cap.
    let p = d.join("prompts");
    std::fs::create_dir_all(&p).unwrap();
    std::fs::write(p.join("verify.txt"), "x".repeat(200_000)).unwrap();
    let o = run(&["run", "--prompts", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("larger than"), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--max-template-bytes raises it"), "{}", String::from_utf8_lossy(&o.stderr));
    let big = "- Go forward: 0.5\n".repeat(100_000);
    for verb in [["parse", "scores"], ["history", "check"]] {
        let o = with_stdin(&verb, &big);
        assert_eq!(o.status.code(), Some(2), "{verb:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("more than 1 MiB") && err.contains("--max-stdin-bytes"), "{verb:?}: {err}");
    }
}

#[test]
fn every_size_cap_is_an_option() {
    let d = tmp("caps");
    // Lowered: stdin, an episode file, a template, each refused past the cap given.
    let o = with_stdin(&["parse", "scores", "--max-stdin-bytes", "16"], "- Go forward: 0.5 and more words");
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("more than 16 bytes"), "{}", String::from_utf8_lossy(&o.stderr));
    let o = with_stdin(&["history", "check", "--max-stdin-bytes", "1K"], &format!("[{}\"turn_left\"]", "\"turn_left\",".repeat(100)));
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("more than 1 KiB"));
    let set = d.join("set.json");
    std::fs::write(&set, run(&["episodes", "builtin:2@5"]).stdout).unwrap();
    for verb in [vec!["episodes", set.to_str().unwrap()], vec!["run", "--episodes", set.to_str().unwrap()]] {
        let mut args = verb.clone();
        args.extend(["--max-episode-file-bytes", "100"]);
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{verb:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("larger than the 100 bytes cap (--max-episode-file-bytes raises it)"), "{verb:?}: {err}");
    }
    let p = d.join("prompts");
    std::fs::create_dir_all(&p).unwrap();
    std::fs::write(p.join("verify.txt"), "Is there a {target} inside the red box? Answer yes or no.\n").unwrap();
    let o = run(&["run", "--episodes", "builtin:1@5", "--max-steps", "3", "--prompts", p.to_str().unwrap(), "--max-template-bytes", "8"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("larger than the 8 bytes cap"));
    // Raised: what the default refuses is read.
    let big = "- Go forward: 0.5\n".repeat(70_000);
    let o = with_stdin(&["parse", "scores", "--max-stdin-bytes", "2M"], &big);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    // Sizes are bytes or K/M/G; nonsense and zero are usage errors.
    for bad in ["0", "1T", "-5", "lots", "99999999999G"] {
        let o = with_stdin(&["parse", "scores", "--max-stdin-bytes", bad], "x");
        assert_eq!(o.status.code(), Some(2), "{bad}");
    }
    for good in ["4096", "64K", "64KiB", "1MB", "1g"] {
        let o = with_stdin(&["parse", "scores", "--max-stdin-bytes", good], "- Go forward: 0.5");
        assert_eq!(o.status.code(), Some(0), "{good}: {}", String::from_utf8_lossy(&o.stderr));
    }
}

#[test]
fn preflight_refuses_a_dead_vlm_and_replacing_traces_before_any_episode() {
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let t = std::time::Instant::now();
    let o = run(&["run", "--episodes", "builtin:1@5", "--vlm", &format!("http://127.0.0.1:{port}/v1"), "--vlm-model", "m"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("connection refused") && err.contains("is the VLM server running"), "{err}");
    assert!(t.elapsed() < std::time::Duration::from_secs(5), "no retries before the first episode: {:?}", t.elapsed());
    // A second recording into the same directory would replace the first's traces.
    let d = tmp("record-twice");
    let rec = d.join("rec");
    let args = [
        "run",
        "--episodes",
        "builtin:2@5",
        "--policy",
        "fbe",
        "--resolution",
        "64x48",
        "--map-size",
        "400",
        "--record",
        rec.to_str().unwrap(),
    ];
    assert!(run(&args).status.success());
    let before: Vec<Vec<u8>> = {
        let mut f: Vec<_> = std::fs::read_dir(&rec).unwrap().map(|e| e.unwrap().path()).collect();
        f.sort();
        f.iter().map(|p| std::fs::read(p).unwrap()).collect()
    };
    let o = run(&args);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"), "{}", String::from_utf8_lossy(&o.stderr));
    let mut f: Vec<_> = std::fs::read_dir(&rec).unwrap().map(|e| e.unwrap().path()).collect();
    f.sort();
    assert_eq!(f.iter().map(|p| std::fs::read(p).unwrap()).collect::<Vec<_>>(), before, "nothing was touched");
    assert!(run(&[&args[..], &["--force"]].concat()).status.success());
    // Another policy into the same directory writes other files: no --force needed.
    let mut other = args.to_vec();
    other[4] = "full";
    assert!(run(&other).status.success());
}

#[test]
fn parse_tools_read_stdin() {
    let o = with_stdin(&["parse", "scores"], "- Go forward: 70%\n- Turn left: [Score]\n");
    assert_eq!(o.status.code(), Some(0));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["status"], "partial");
    assert_eq!(v["scores"]["go_forward"], 0.7);
    assert!(v["scores"]["turn_left"].is_null());
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 1);
    // A value on a stated 0–10 scale is scaled, not clamped.
    let o = with_stdin(&["parse", "scores"], "- Go forward: 7/10\n");
    assert_eq!(common::json(&o)["scores"]["go_forward"], 0.7);
    // Any reply exits 0, even binary garbage.
    let o = with_stdin(&["parse", "scores"], "\u{0}\u{1}garbage\u{7f}");
    assert_eq!(o.status.code(), Some(0));
    let o = with_stdin(&["parse", "verify"], "**No**, that is a bed.");
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), r#"{"answer":false}"#);
    let o = with_stdin(&["parse", "verify"], "hard to say");
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), r#"{"answer":null}"#);
}

#[test]
fn history_check_reads_stdin() {
    let o = with_stdin(&["history", "check"], r#"["move_forward","turn_left","turn_right","turn_left","turn_right"]"#);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["oscillating"], true);
    assert_eq!(v["fallback"], "move_forward");
    assert!(v["reason"].as_str().unwrap().contains("alternate"));
    let o = with_stdin(
        &["history", "check"],
        r#"[{"action":"move_forward","collided":true},"turn_left","turn_left","turn_left","turn_left","turn_left","turn_left","turn_left","turn_left",{"action":"move_forward","collided":true}]"#,
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["oscillating"], true);
    assert!(v["fallback"].is_null());
    let o = with_stdin(&["history", "check"], r#"["move_forward","turn_left"]"#);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["oscillating"], false);
    assert_eq!(v["fallback"], "move_forward");
    for bad in ["not json", r#"["fly"]"#, r#"["stop"]"#, r#"{"a":1}"#] {
        let o = with_stdin(&["history", "check"], bad);
        assert_eq!(o.status.code(), Some(2), "{bad}");
    }
}

#[test]
fn full_and_no_history_query_the_vlm_every_decision_step() {
    for policy in ["full", "no-history"] {
        let d = tmp(policy);
        let out = d.join("r.json");
        let o = bin()
            .args([
                "run",
                "--episodes",
                "builtin:10@5",
                "--policy",
                policy,
                "--vlm",
                "sim",
                "--resolution",
                "160x120",
                "--out",
                out.to_str().unwrap(),
            ])
            .env("RUST_LOG", "histnav=debug")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{policy}: {}", &err[err.len().saturating_sub(2000)..]);
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
        assert_eq!(v["summary"]["episodes"], 10);
        let replies = err.lines().filter(|l| l.contains("vlm action scores")).count();
        let queries: u64 = v["episodes"].as_array().unwrap().iter().map(|e| e["vlm_queries"].as_u64().unwrap()).sum();
        assert!(replies > 0 && replies as u64 <= queries, "{policy}: {replies} logged replies, {queries} queries");
        // Every step before goal navigation is a decision step with one VLM query.
        let steps = err.lines().filter(|l| l.contains(" step ") && (l.contains("Initialization") || l.contains("Exploration"))).count();
        assert!(replies >= steps, "{policy}: {replies} VLM replies for {steps} decision steps");
        assert!(err.contains("reply="), "replies are visible in the debug log");
    }
}

#[test]
fn a_closed_pipe_ends_output_quietly() {
    // `histnav episodes … | head -1`: the reader goes away; no panic message, no error.
    let mut child = bin().args(["episodes", "builtin:400@1"]).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let mut out = child.stdout.take().unwrap();
    let mut first = [0u8; 16];
    std::io::Read::read_exact(&mut out, &mut first).unwrap();
    drop(out);
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("panicked") && !err.contains("Broken pipe"), "{err}");
}

#[test]
fn ablation_switches_are_checked_recorded_and_named() {
    // A switch of a policy that has none, a skill outside [0, 1]: usage errors.
    for args in [
        vec!["run", "--episodes", "builtin:1@5", "--policy", "fbe", "--flip-flop", "on"],
        vec!["run", "--episodes", "builtin:1@5", "--vlm-skill", "1.5"],
        vec!["run", "--episodes", "builtin:1@5", "--verify-image", "circle"],
        vec!["run", "--episodes", "builtin:1@5,misplaced=3"],
    ] {
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
    }
    // Given, they are in the results' configuration and named in the table.
    let d = common::tmp("cli", "switches");
    let out = d.join("r.json");
    let o = run(&[
        "run",
        "--episodes",
        "builtin:1@5",
        "--resolution",
        "64x48",
        "--max-steps",
        "30",
        "--policy",
        "full",
        "--flip-flop",
        "on",
        "--paper-fallback",
        "off",
        "--verify-image",
        "crop",
        "--vlm-skill",
        "0.5",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let a = &r["config"]["agent"];
    assert_eq!(a["mechanisms"], serde_json::json!({"prompt_history": true, "paper_fallback": false, "flip_flop": true}));
    assert_eq!(a["verify_image"], "crop");
    assert_eq!(r["config"]["vlm"]["skill"], 0.5);
    let t = run(&["eval", "table", out.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&t.stdout).contains("| full-fallback+flip-flop |"), "{}", String::from_utf8_lossy(&t.stdout));
}

#[test]
fn an_edited_prompt_a_build_has_not_taken_in_is_named_on_every_run_and_replay() {
    // Was: `histnav replay traces` said "reproduced bit-exactly", exit 0, after
    // prompts/action_scores.txt was edited, with the built-in copy in use.
    let d = common::tmp("cli", "prompt-edit");
    std::fs::create_dir_all(d.join("prompts")).unwrap();
    let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(shipped.join("prompts/action_scores.txt")).unwrap();
    std::fs::write(d.join("prompts/action_scores.txt"), text + "Be brief.\n").unwrap();
    let traces = shipped.join("traces");
    for args in
        [vec!["replay", traces.to_str().unwrap()], vec!["run", "--episodes", "builtin:1@7", "--policy", "fbe", "--resolution", "64x48"]]
    {
        let o = common::bin().args(&args).current_dir(&d).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("WARNING: prompts/action_scores.txt differs from the prompt templates built into this histnav"),
            "{args:?}: {err}"
        );
        assert!(err.contains("--prompts prompts"), "{err}");
    }
    // With --prompts the edit is used, and nothing is said.
    let o = common::bin()
        .args(["run", "--episodes", "builtin:1@7", "--policy", "fbe", "--resolution", "64x48", "--prompts", "prompts"])
        .current_dir(&d)
        .output()
        .unwrap();
    assert!(!String::from_utf8_lossy(&o.stderr).contains("WARNING: prompts/"));
}

#[test]
fn the_unparseable_share_is_shown_and_a_high_one_is_warned_about() {
    // Was: 49 of 340 replies unparseable and the run table said nothing.
    let o = run(&[
        "run",
        "--episodes",
        "builtin:2@7",
        "--resolution",
        "64x48",
        "--policy",
        "full,fbe",
        "--vlm-malformed-rate",
        "0.5",
        "--warn-unparseable",
        "5",
    ]);
    let (out, err) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{err}");
    assert!(out.contains("VLM replies unparseable: full ") && out.contains("fbe — (asks none)"), "{out}");
    assert!(err.contains("WARNING: full: ") && err.contains("could not be parsed, over --warn-unparseable 5 %"), "{err}");
    assert!(!err.contains("WARNING: fbe:"), "{err}");
}
