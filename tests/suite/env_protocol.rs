//! The environment protocol end to end: `histnav sim-server` behind `--sim exec:` gives the
//! in-process run's results; a trace recorded through an env replays with no env; an env
//! that fails says so, and its episode's trace is kept.

use crate::common;
use common::{json, run, tmp};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_histnav")
}

fn server(set: &str, res: &str) -> String {
    format!("exec:{} sim-server --episodes {set} --resolution {res}", bin())
}

fn read(p: &std::path::Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

#[test]
fn the_builtin_world_over_the_protocol_gives_the_in_process_results() {
    let d = tmp("envp", "same");
    let a = d.join("inproc.json");
    let set = "builtin:3@2024";
    let base = ["run", "--episodes", set, "--policy", "full,fbe", "--resolution", "160x120", "--threads", "2", "--out"];
    let o = run(&[&base[..], &[a.to_str().unwrap()]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sim = server(set, "160x120");
    // Frames through the shared file (the default) and inside the messages.
    for (frames, stem) in [("shared", "exec"), ("pipe", "piped")] {
        let out = d.join(format!("{stem}.json"));
        let o = common::bin()
            .args([&base[..], &[out.to_str().unwrap(), "--sim", &sim, "--env-frames", frames]].concat())
            .env("RUST_LOG", "histnav::run::exec=debug")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{err}");
        assert_eq!(err.contains("sends frames through a shared file"), frames == "shared", "{frames}: {err}");
        // An env process serves one episode after another: at most one per worker thread
        // and policy (2 × 2 here) for the 6 episodes.
        if frames == "shared" {
            let started = err.matches("sends frames through a shared file").count();
            assert!((2..=4).contains(&started), "{started} env processes for 6 episodes on 2 threads");
        }
        // Each file's name is gone once its env has it.
        for line in err.lines().filter(|l| l.contains("sends frames through a shared file")) {
            let path = line.rsplit(", ").next().unwrap().trim_end_matches(')');
            assert!(path.contains("histnav-frames-") && !std::path::Path::new(path).exists(), "{line}");
        }
        for policy in ["full", "fbe"] {
            let (mut x, mut y) = (read(&d.join(format!("inproc.{policy}.json"))), read(&d.join(format!("{stem}.{policy}.json"))));
            assert_eq!(x["config"]["sim"], "builtin (simulated)");
            assert!(y["config"]["sim"].as_str().unwrap().starts_with("histnav-builtin (simulated)"), "{}", y["config"]["sim"]);
            // The sim's name is part of the run's fingerprint, and so of the file's checksum.
            for f in ["checksum", "fingerprint"] {
                assert!(x[f] != y[f], "{f}");
                x[f] = serde_json::Value::Null;
                y[f] = serde_json::Value::Null;
            }
            x["config"]["sim"] = serde_json::Value::Null;
            y["config"]["sim"] = serde_json::Value::Null;
            // Same episodes, actions and final state hashes: the whole results file.
            assert_eq!(x, y, "{policy}, frames {frames}");
        }
    }
}

#[test]
fn the_envs_own_episodes_and_a_trace_that_replays_with_no_env() {
    let d = tmp("envp", "sim-episodes");
    let rec = d.join("traces");
    std::fs::create_dir_all(&rec).unwrap();
    let out = d.join("r.json");
    let sim = server("builtin:3@5", "64x48");
    let o = run(&[
        "run",
        "--sim",
        &sim,
        "--episodes",
        "sim:2",
        "--policy",
        "full",
        "--record",
        rec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = read(&out);
    let ids: Vec<&str> = r["episodes"].as_array().unwrap().iter().map(|e| e["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["builtin-5-0000", "builtin-5-0001"]);
    assert!(r["episode_set"].as_str().unwrap().starts_with("sim:2 (histnav-builtin"));
    // The env is gone: the replay needs none.
    let o = run(&["replay", rec.to_str().unwrap(), "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let v = json(&o);
    let replayed: Vec<&str> = v["episodes"].as_array().unwrap().iter().map(|e| e["final_hash"].as_str().unwrap()).collect();
    let recorded: Vec<&str> = r["episodes"].as_array().unwrap().iter().map(|e| e["final_hash"].as_str().unwrap()).collect();
    assert_eq!(replayed, recorded);
}

#[test]
fn an_env_that_fails_is_named_with_what_it_did() {
    for (sim, extra, says) in [
        ("exec:sh -c 'exit 3'", None, "closed its stdout instead of answering hello"),
        ("exec:sleep 30", Some("1"), "no answer to hello within 1 s"),
        ("exec:sh -c 'printf xxxxxxxx; sleep 5'", None, "a malformed reply to hello"),
        ("exec:/nonexistent/env", None, "cannot start `/nonexistent/env`"),
        ("exec:", None, "give the command that starts the env"),
        ("exec:'unbalanced", None, "unbalanced quotes"),
    ] {
        let mut args = vec!["run", "--sim", sim, "--episodes", "sim"];
        if let Some(t) = extra {
            args.extend(["--env-timeout-s", t]);
        }
        let started = std::time::Instant::now();
        let o = run(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{sim}: {err}");
        assert!(err.contains(says), "{sim}: {err}");
        if sim.contains("exit 3") {
            assert!(err.contains("it exited: exit status: 3"), "{err}");
        }
        assert!(started.elapsed().as_secs() < 10, "{sim} took {:?}", started.elapsed());
    }
    let o = run(&["run", "--episodes", "sim"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("needs --sim exec"));
}

#[test]
fn an_env_that_dies_mid_episode_fails_that_episode_and_keeps_its_trace() {
    let d = tmp("envp", "dies");
    let rec = d.join("traces");
    std::fs::create_dir_all(&rec).unwrap();
    // The server's replies are cut after about six 64×48 observations (frames in the
    // messages: `--env-frames pipe`); the shell keeps the pipe open, so the client sees a
    // reply cut short or none at all (the timeout).
    let sim = format!("exec:sh -c '{} sim-server --episodes builtin:2@5 --resolution 64x48 | dd bs=1 count=200000 status=none'", bin());
    let out = d.join("r.json");
    let args = [
        "run",
        "--sim",
        &sim,
        "--episodes",
        "builtin:2@5",
        "--resolution",
        "64x48",
        "--policy",
        "fbe",
        "--record",
        rec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--env-timeout-s",
        "2",
        "--env-frames",
        "pipe",
    ];
    // Default: the run stops with the cause.
    let o = run(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("sim-server")
            && ["malformed reply", "closed its stdout", "no answer to step within 2 s"].iter().any(|m| err.contains(m)),
        "{err}"
    );
    // --on-env-error skip: each episode is a failure with its cause, the run finishes.
    let o = run(&[&args[..], &["--on-env-error", "skip", "--force"]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = read(&out);
    let eps = r["episodes"].as_array().unwrap();
    assert_eq!(eps.len(), 2);
    // The first episode outlives the cut; the second (4 steps) ends before it.
    assert_eq!(eps[0]["success"], false);
    assert!(eps[0]["env_error"].as_str().is_some_and(|m| m.contains("sim-server")), "{}", eps[0]);
    assert!(eps[1]["env_error"].is_null(), "{}", eps[1]);
    // Every step the env answered is in the trace, which says it is incomplete.
    let trace = rec.join("builtin-5-0000.fbe.mcap");
    let o = run(&["inspect", trace.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("PARTIAL") || text.contains("incomplete"), "{text}");
}

/// An episode a canned env lists: `id`, a bed, at the origin.
fn listed(id: &str) -> histnav::protocol::EpisodeInfo {
    histnav::protocol::EpisodeInfo {
        id: id.into(),
        target: histnav::task::Category::Bed,
        start: histnav::protocol::PoseMsg { x: 0.0, y: 0.0, yaw: 0.0 },
        geodesic_distance: 1.0,
        extra: Default::default(),
    }
}

/// Replies, framed as an env writes them and numbered as the requests of one session are
/// (0, 1, 2, …), into the file `f`.
fn write_replies(f: &std::path::Path, replies: &[histnav::protocol::Reply]) {
    let mut buf = Vec::new();
    for (k, r) in replies.iter().enumerate() {
        histnav::protocol::write_message(&mut buf, &histnav::protocol::messages::Numbered { seq: Some(k as u64), body: r }).unwrap();
    }
    std::fs::write(f, buf).unwrap();
}

/// An env that answers with canned replies whatever it is asked (`cat` of a file).
fn canned(d: &std::path::Path, replies: &[histnav::protocol::Reply]) -> String {
    let f = d.join("replies.bin");
    write_replies(&f, replies);
    format!("exec:cat {}", f.display())
}

fn hello(protocol: u32) -> histnav::protocol::Reply {
    hello_with(protocol, false)
}

fn hello_with(protocol: u32, shared_frames: bool) -> histnav::protocol::Reply {
    histnav::protocol::Reply::Hello(histnav::protocol::Hello {
        protocol,
        name: "canned".into(),
        version: "0".into(),
        camera: histnav::oracle::env::CameraSpec::with_resolution(32, 24),
        depth_units: "metres".into(),
        actions: vec![],
        forward_step_m: 0.25,
        turn_deg: 30.0,
        success_distance_m: 1.0,
        obstacle_band_m: None,
        shared_frames,
    })
}

#[test]
fn another_protocol_version_and_ids_that_cannot_name_files_are_refused() {
    use histnav::protocol::Reply;
    let d = tmp("envp", "canned");
    let o = run(&["run", "--sim", &canned(&d, &[hello(1)]), "--episodes", "sim"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("it speaks protocol 1, histnav 2"), "{err}");
    for (ids, says) in [(vec!["../../outside"], "cannot name a file"), (vec!["a", "a"], "twice")] {
        let sim = canned(&d, &[hello(2), Reply::Episodes { episodes: ids.iter().map(|i| listed(i)).collect() }]);
        let o = run(&["run", "--sim", &sim, "--episodes", "sim", "--record", d.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(says), "{err}");
    }
    assert!(!d.parent().unwrap().join("outside.full.mcap").exists());
}

#[test]
fn an_env_that_claims_shared_frames_it_was_never_given_is_named() {
    use histnav::protocol::{ObservationMsg, PoseMsg, Reply};
    let d = tmp("envp", "shared");
    let write = |name: &str, replies: &[Reply]| write_replies(&d.join(name), replies);
    let ep = listed("e1");
    let obs = |shared| ObservationMsg {
        step: 0,
        width: 32,
        height: 24,
        rgb: Vec::new(),
        depth: Vec::new(),
        pose: PoseMsg { x: 0.0, y: 0.0, yaw: 0.0 },
        semantic: Vec::new(),
        collided: false,
        done: false,
        measures: None,
        metrics: Default::default(),
        shared,
        top_down: None,
    };
    // The session before the episode (what the env is, its episodes: one probe) reads `probe.bin`,
    // the episode's reads `episode.bin`: the env refuses the file, then sends an
    // observation "in" it.
    write("probe.bin", &[hello_with(2, true), Reply::Episodes { episodes: vec![ep] }]);
    let shared = Some(histnav::protocol::shared::SharedFrames { semantic: false });
    write(
        "episode.bin",
        &[hello_with(2, true), Reply::Error { message: "no shared memory here".into() }, Reply::Observation(Box::new(obs(shared)))],
    );
    let dir = d.display();
    let sim = format!(
        "exec:sh -c 'n=$(cat {dir}/sessions 2>/dev/null || echo 0); echo $((n + 1)) > {dir}/sessions; if [ $n -ge 1 ]; then cat {dir}/episode.bin; else cat {dir}/probe.bin; fi'"
    );
    let o = run(&["run", "--sim", &sim, "--episodes", "sim"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && !err.contains("panicked"), "{err}");
    assert!(err.contains("an observation in a shared frames file it was never given"), "{err}");
    // Answering `frames` with anything but ready or an error is named too.
    std::fs::remove_file(d.join("sessions")).unwrap();
    write("episode.bin", &[hello_with(2, true), Reply::Observation(Box::new(obs(None)))]);
    let o = run(&["run", "--sim", &sim, "--episodes", "sim"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("answered frames with an observation"), "{err}");
}

/// A canned env in two sessions: the probe (hello, episodes) and then one episode whose
/// replies are `episode` (after its hello).
fn two_sessions(d: &std::path::Path, hello_reply: histnav::protocol::Reply, episode: &[histnav::protocol::Reply]) -> String {
    use histnav::protocol::Reply;
    let write = |name: &str, replies: &[Reply]| write_replies(&d.join(name), replies);
    let ep = listed("e1");
    write("probe.bin", &[hello_reply.clone(), Reply::Episodes { episodes: vec![ep] }]);
    let mut replies = vec![hello_reply];
    replies.extend_from_slice(episode);
    write("episode.bin", &replies);
    let _ = std::fs::remove_file(d.join("sessions"));
    let dir = d.display();
    format!(
        "exec:sh -c 'n=$(cat {dir}/sessions 2>/dev/null || echo 0); echo $((n + 1)) > {dir}/sessions; if [ $n -ge 1 ]; then cat {dir}/episode.bin; else cat {dir}/probe.bin; fi'"
    )
}

/// A 32×24 observation (or `w`×`h`) at `step`, its pixels in the message.
fn observation(step: u32, w: u32, h: u32) -> histnav::protocol::ObservationMsg {
    let n = (w * h) as usize;
    histnav::protocol::ObservationMsg {
        step,
        width: w,
        height: h,
        rgb: vec![128; 3 * n],
        depth: [2.0f32].repeat(n).iter().flat_map(|d| d.to_le_bytes()).collect(),
        pose: histnav::protocol::PoseMsg { x: 0.0, y: 0.0, yaw: 0.0 },
        // The simulated detector reads the world's semantics of the pixels.
        semantic: vec![0; 4 * n],
        collided: false,
        done: false,
        measures: None,
        metrics: Default::default(),
        shared: None,
        top_down: None,
    }
}

fn measures(distance: f64) -> histnav::oracle::env::EpisodeMeasures {
    histnav::oracle::env::EpisodeMeasures {
        success: false,
        called_stop: false,
        steps: 1,
        path_length: 0.0,
        geodesic_start: 1.0,
        distance_to_goal: distance,
        euclidean_to_goal: 1.0,
        target_first_seen: None,
    }
}

#[test]
fn a_hostile_env_is_refused_by_name_never_a_panic_and_never_a_null_in_the_results() {
    use histnav::protocol::Reply;
    let d = tmp("envp", "hostile");
    let out = d.join("r.json");
    let go = |sim: &str| {
        let o = run(&["run", "--sim", sim, "--episodes", "sim", "--policy", "fbe", "--out", out.to_str().unwrap()]);
        (o.status.code(), String::from_utf8_lossy(&o.stderr).to_string())
    };
    // A camera of width 0 (was accepted), and an HFOV of 180°.
    let mut bad = hello(2);
    if let Reply::Hello(h) = &mut bad {
        h.camera.width = 0;
    }
    let (code, err) = go(&two_sessions(&d, bad, &[]));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("its hello declares a camera histnav cannot use: 0×24 pixels"), "{err}");
    let mut bad = hello(2);
    if let Reply::Hello(h) = &mut bad {
        h.camera.hfov_deg = 180.0;
    }
    let (code, err) = go(&two_sessions(&d, bad, &[]));
    assert!(code == Some(2) && err.contains("an HFOV of 180°"), "{err}");
    // 5000×5000 (through shared frames it took 930 MB and exit 0).
    let mut bad = hello_with(2, true);
    if let Reply::Hello(h) = &mut bad {
        (h.camera.width, h.camera.height) = (5000, 5000);
    }
    let (code, err) = go(&two_sessions(&d, bad, &[]));
    assert!(code == Some(2) && err.contains("5000×5000 pixels (each side 1–4096)"), "{err}");
    // A listing over its cap is refused before it is decoded (10⁶ episodes took 1.9 GB).
    let o = run(&["run", "--sim", &two_sessions(&d, hello(2), &[]), "--episodes", "sim", "--max-env-listing-bytes", "16"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.code() == Some(2) && err.contains("over the 16 bytes cap (--max-env-listing-bytes raises it)"), "{err}");
    // Frames of another size than the hello's camera: was a panic in the obstacle map.
    let (code, err) = go(&two_sessions(&d, hello(2), &[Reply::Observation(Box::new(observation(0, 80, 60)))]));
    assert!(code == Some(1) && !err.contains("panicked"), "{err}");
    assert!(err.contains("an observation of 80×60 from an env whose hello declared a 32×24 camera"), "{err}");
    // A pose far outside any building: was recorded, then aborted every picture.
    let mut far = observation(0, 32, 24);
    far.pose.x = 1e12;
    let (code, err) = go(&two_sessions(&d, hello(2), &[Reply::Observation(Box::new(far))]));
    assert!(code == Some(1) && err.contains("more than 10000 m from the episode's start"), "{err}");
    // Measures with a NaN distance: were written as `null`, which no verb could read back.
    let mut end = observation(1, 32, 24);
    end.done = true;
    end.measures = Some(measures(f64::NAN));
    let (code, err) =
        go(&two_sessions(&d, hello(2), &[Reply::Observation(Box::new(observation(0, 32, 24))), Reply::Observation(Box::new(end.clone()))]));
    assert!(code == Some(1) && err.contains("measures that cannot be a result: `distance_to_goal` is NaN"), "{err}");
    assert!(!out.exists());
    // An env that ends the episode at its own step limit: a timeout with its measures
    // (was "the episode is over", an error).
    end.measures = Some(measures(0.75));
    let (code, err) =
        go(&two_sessions(&d, hello(2), &[Reply::Observation(Box::new(observation(0, 32, 24))), Reply::Observation(Box::new(end))]));
    assert_eq!(code, Some(0), "{err}");
    let r = read(&out);
    let e = &r["episodes"][0];
    assert_eq!(
        (e["steps"].as_u64(), e["distance_to_goal"].as_f64(), e["failure_cause"].as_str()),
        (Some(1), Some(0.75), Some("timeout")),
        "{e}"
    );
    let o = run(&["eval", "table", out.to_str().unwrap()]);
    assert!(o.status.success(), "every verb reads what run wrote: {}", String::from_utf8_lossy(&o.stderr));
    // One extra reply (to reset): every later reply would answer the request before it,
    // and the run reported complete. Each reply is paired with its request by seq now.
    let first = Reply::Observation(Box::new(observation(0, 32, 24)));
    let sim = two_sessions(&d, hello(2), &[]);
    let mut buf = Vec::new();
    for (seq, r) in [(0, hello(2)), (1, first.clone()), (1, first.clone()), (2, first)] {
        histnav::protocol::write_message(&mut buf, &histnav::protocol::messages::Numbered { seq: Some(seq), body: r }).unwrap();
    }
    std::fs::write(d.join("episode.bin"), buf).unwrap();
    let (code, err) = go(&sim);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("a reply to request #1 while #2 (step) was asked"), "{err}");
}

#[cfg(unix)]
#[test]
fn ending_an_env_ends_what_it_started() {
    // Was: an env killed on its timeout left its children running.
    let d = tmp("envp", "group");
    let probe = two_sessions(&d, hello(2), &[]);
    let _ = probe;
    let dir = d.display();
    let sim = format!("exec:sh -c 'sleep 300 & echo $! > {dir}/child; cat {dir}/probe.bin; sleep 300'");
    let o = run(&["run", "--sim", &sim, "--episodes", "sim", "--env-timeout-s", "1"]);
    assert!(!o.status.success());
    let pid: i32 = std::fs::read_to_string(d.join("child")).unwrap().trim().parse().unwrap();
    let t = std::time::Instant::now();
    // SAFETY: signal 0 only asks whether the process is there.
    while unsafe { libc::kill(pid, 0) } == 0 {
        assert!(t.elapsed() < std::time::Duration::from_secs(10), "the env's child {pid} is still running");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

#[test]
fn env_check_passes_the_builtin_world_in_process_and_over_the_protocol() {
    // --resolution is the builtin world's; an exec env's camera is its hello's.
    for (sim, extra) in
        [("builtin".to_string(), Some("--resolution=96x72")), (format!("exec:{} sim-server --resolution 96x72", bin()), None)]
    {
        let args: Vec<&str> = ["env", "check", "--sim", &sim].into_iter().chain(extra).collect();
        let o = run(&args);
        let out = String::from_utf8_lossy(&o.stdout);
        assert_eq!(o.status.code(), Some(0), "{sim}: {out}{}", String::from_utf8_lossy(&o.stderr));
        assert!(out.contains("verdict: every check holds (9 checks)") && out.contains("PASS  floor across the image"), "{out}");
    }
    // An env that cannot be probed is exit 2, named.
    let o = run(&["env", "check", "--sim", "exec:/nonexistent/env"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot start `/nonexistent/env`"));
    let o = run(&["env", "check", "--sim", "builtin", "--json"]);
    let v = json(&o);
    assert_eq!(v["checks"].as_array().unwrap().len(), 9, "{v}");
}

#[test]
fn an_envs_top_down_map_is_checked_kept_in_the_trace_and_drawn() {
    use histnav::protocol::Reply;
    let d = tmp("envp", "topdown");
    let map = |cells: Vec<u8>| histnav::oracle::env::TopDown { cell_m: 0.1, origin: [-1.0, -1.0], width: 20, height: 10, cells };
    let mut first = observation(0, 32, 24);
    first.top_down = Some(map(vec![9; 7]));
    let out = d.join("r.json");
    let go = |first: &histnav::protocol::ObservationMsg, extra: &[&str]| {
        let mut end = observation(1, 32, 24);
        end.done = true;
        end.measures = Some(measures(0.75));
        let sim = two_sessions(&d, hello(2), &[Reply::Observation(Box::new(first.clone())), Reply::Observation(Box::new(end))]);
        let mut args = vec!["run", "--sim", sim.as_str(), "--episodes", "sim", "--policy", "fbe", "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        let o = run(&args);
        (o.status.code(), String::from_utf8_lossy(&o.stderr).to_string())
    };
    let (code, err) = go(&first, &[]);
    assert!(code == Some(1) && err.contains("a top-down map that cannot be drawn: 7 cells for 20×10"), "{err}");
    let cells: Vec<u8> = (0..200).map(|k| (k % 7 == 0) as u8).collect();
    first.top_down = Some(map(cells.clone()));
    let rec = d.join("rec");
    let (code, err) = go(&first, &["--record", rec.to_str().unwrap(), "--render", d.join("pics").to_str().unwrap()]);
    assert_eq!(code, Some(0), "{err}");
    let t = histnav::run::read_trace(&rec.join("e1.fbe.mcap")).unwrap();
    assert_eq!(t.footer.unwrap().top_down, Some(map(cells)), "the trace keeps the env's map for replay --render");
    assert!(d.join("pics/e1.fbe.png").is_file());
}

#[test]
fn a_stop_because_no_frontier_was_left_is_exploration_exhausted_not_a_false_positive() {
    // Was: an agent that turned 12 times and stopped at its start in an empty room (no
    // frontier left) was labelled false_positive_stop.
    use histnav::protocol::Reply;
    let d = tmp("envp", "exhausted");
    // A round room 1 m across: depth 1 m every way; the poses turn as the agent does.
    let mut replies = Vec::new();
    for k in 0..14u32 {
        let mut o = observation(k, 32, 24);
        o.depth = [1.0f32].repeat(32 * 24).iter().flat_map(|d| d.to_le_bytes()).collect();
        o.pose.yaw = histnav::math::wrap_angle((k.min(12) as f64 * 30.0).to_radians());
        if k == 13 {
            o.done = true;
            o.measures = Some(histnav::oracle::env::EpisodeMeasures { called_stop: true, steps: 13, ..measures(3.0) });
        }
        replies.push(Reply::Observation(Box::new(o)));
    }
    let out = d.join("r.json");
    let o = run(&[
        "run",
        "--sim",
        &two_sessions(&d, hello(2), &replies),
        "--episodes",
        "sim",
        "--policy",
        "fbe",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let e = &read(&out)["episodes"][0];
    assert_eq!((e["steps"].as_u64(), e["called_stop"].as_bool()), (Some(13), Some(true)), "{e}");
    assert_eq!(e["failure_cause"], "exploration_exhausted", "{e}");
    assert_eq!(e["exploration_exhausted"], true, "{e}");
}
