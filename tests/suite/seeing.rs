//! Seeing what happened: failure causes in results and tables, Foxglove exports validated
//! against Foxglove's own schemas, pictures and animations drawn from traces (nothing
//! re-run), and the HTML report as headless Chromium shows it.

use crate::common;
use common::{run, tmp};
use std::path::{Path, PathBuf};

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn ok(o: &std::process::Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(o.status.success(), "exit {:?}\n{}\n{err}", o.status.code(), String::from_utf8_lossy(&o.stdout));
    String::from_utf8_lossy(&o.stdout).to_string() + &err
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A small run of two policies, its results files and traces.
fn small_run(d: &Path) -> (PathBuf, PathBuf, String) {
    let (out, traces) = (d.join("r.json"), d.join("traces"));
    let o = run(&[
        "run",
        "--episodes",
        "builtin:6@2024",
        "--policy",
        "full,fbe",
        "--resolution",
        "160x120",
        "--threads",
        "2",
        "--out",
        out.to_str().unwrap(),
        "--record",
        traces.to_str().unwrap(),
    ]);
    let printed = ok(&o);
    (out, traces, printed)
}

#[test]
fn every_failed_episode_has_a_cause_from_the_environments_ground_truth_in_results_and_tables() {
    let d = tmp("seeing", "causes");
    std::fs::create_dir_all(d.join("traces")).unwrap();
    let (_, _, printed) = small_run(&d);
    assert!(printed.contains("failure cause"), "the run table counts causes:\n{printed}");
    let mut failures = 0;
    for policy in ["full", "fbe"] {
        let r = read_json(&d.join(format!("r.{policy}.json")));
        for e in r["episodes"].as_array().unwrap() {
            // The builtin world reports whether target pixels were ever in a frame.
            assert!(e["saw_target"].is_boolean(), "{e}");
            assert!(e["oscillating_steps"].is_u64(), "{e}");
            let cause = &e["failure_cause"];
            if e["success"] == true {
                assert!(cause.is_null(), "a success has no cause: {e}");
                // A success stopped by a target it detected: the target was in view.
                assert_eq!(e["saw_target"], true, "{e}");
            } else {
                failures += 1;
                let c = cause.as_str().unwrap_or_else(|| panic!("a failure without a cause: {e}"));
                // The rules of docs/metrics.md, checked from the episode's own fields.
                let stop = e["called_stop"] == true;
                match c {
                    "false_positive_stop" => assert!(stop && e["distance_to_goal"].as_f64().unwrap() > 1.0, "{e}"),
                    "stopped_near_target" => assert!(stop && e["distance_to_goal"].as_f64().unwrap() <= 1.0, "{e}"),
                    "timeout_never_saw_target" => assert!(!stop && e["saw_target"] == false, "{e}"),
                    "timeout_after_seeing_target" => assert!(!stop && e["saw_target"] == true, "{e}"),
                    "oscillation_timeout" => {
                        assert!(!stop && 2 * e["oscillating_steps"].as_u64().unwrap() >= e["steps"].as_u64().unwrap(), "{e}")
                    }
                    other => panic!("unexpected cause {other}: {e}"),
                }
                if stop {
                    assert!(e["taken_for"].is_string(), "a wrong stop names what it took for the target: {e}");
                }
            }
        }
    }
    assert!(failures > 0, "the set has failures to classify");
    // eval table: counts and shares per policy; the CSV's counts add up to the failures.
    let files = [d.join("r.full.json"), d.join("r.fbe.json")];
    let (a, b) = (files[0].to_str().unwrap(), files[1].to_str().unwrap());
    let md = ok(&run(&["eval", "table", a, b]));
    assert!(md.contains("| failure cause |") && md.contains("never saw target"), "{md}");
    let csv = ok(&run(&["eval", "table", a, b, "--causes", "--csv"]));
    let (mut causes, mut all) = (0, 0);
    for line in csv.lines().skip(1).filter(|l| l.contains(',')) {
        let f: Vec<&str> = line.split(',').collect();
        let n: usize = f[3].parse().unwrap();
        match f[2] {
            "all_failures" => all += n,
            "never_saw_target" => {}
            _ => causes += n,
        }
    }
    assert_eq!((causes, all), (failures, failures), "{csv}");
}

/// The official schemas: the workplace's copies when present, else the vendored ones
/// (which must then be the same bytes: checked where both exist).
fn schema(name: &str) -> serde_json::Value {
    let file = format!("{}.json", name.trim_start_matches("foxglove."));
    let vendored = repo().join("schemas/foxglove").join(&file);
    let shared = repo().join("../shared/foxglove-schemas").join(&file);
    if shared.exists() {
        assert_eq!(std::fs::read(&shared).unwrap(), std::fs::read(&vendored).unwrap(), "schemas/foxglove/{file} is Foxglove's, unchanged");
        return read_json(&shared);
    }
    read_json(&vendored)
}

#[test]
fn a_foxglove_export_holds_well_known_schemas_and_every_message_validates_against_them() {
    let d = tmp("seeing", "foxglove");
    let trace = repo().join("traces/builtin-2024-0005.full.mcap");
    let o = run(&["export", "foxglove", trace.to_str().unwrap(), "--out", d.to_str().unwrap(), "--map-stride", "10"]);
    ok(&o);
    let out = d.join("builtin-2024-0005.full.foxglove.mcap");
    let buf = std::fs::read(&out).unwrap();
    // One compiled schema per name (boon: draft 2020-12, the draft Foxglove's schemas name).
    let (mut schemas, mut compiled) = (boon::Schemas::new(), std::collections::BTreeMap::new());
    let mut per_topic: std::collections::BTreeMap<String, usize> = Default::default();
    let (mut last_time, mut first_time) = (0u64, u64::MAX);
    for m in mcap::MessageStream::new(&buf).unwrap() {
        let m = m.unwrap();
        let s = m.channel.schema.as_ref().expect("every channel has a schema");
        assert_eq!((s.encoding.as_str(), m.channel.message_encoding.as_str()), ("jsonschema", "json"), "{}", m.channel.topic);
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        let doc: serde_json::Value = if s.name.starts_with("foxglove.") {
            let official = schema(&s.name);
            // What the channel carries is the official document itself.
            assert_eq!(serde_json::from_slice::<serde_json::Value>(&s.data).unwrap(), official, "{}", s.name);
            official
        } else {
            let own: serde_json::Value = serde_json::from_slice(&s.data).unwrap();
            // Foxglove Studio refuses a union type (`["string", "null"]`: "Unsupported
            // type"), which made the whole channel unreadable there: one type each.
            assert!(union_types(&own).is_empty(), "{} has union types at {:?}", s.name, union_types(&own));
            own
        };
        let at = *compiled.entry(s.name.clone()).or_insert_with(|| {
            let url = format!("urn:histnav-test:{}", s.name);
            let mut c = boon::Compiler::new();
            c.add_resource(&url, doc.clone()).unwrap();
            c.compile(&url, &mut schemas).unwrap_or_else(|e| panic!("{} does not compile: {e}", s.name))
        });
        if let Err(e) = schemas.validate(&v, at) {
            panic!("{} on {} does not validate: {e}\n{v}", s.name, m.channel.topic);
        }
        // Every field of the type is there, not only what the schema allows to be missing.
        if s.name.starts_with("foxglove.") {
            for k in doc["properties"].as_object().unwrap().keys() {
                assert!(v.get(k).is_some(), "{} on {} lacks `{k}`", s.name, m.channel.topic);
            }
        }
        if m.channel.topic == "/camera/rgb" {
            // A PNG of the frame (was 8.6 MB of base64 raw pixels for a 345-step episode).
            use base64::Engine;
            let bytes = base64::engine::general_purpose::STANDARD.decode(v["data"].as_str().unwrap()).unwrap();
            assert_eq!(v["format"], "png");
            let mut r = png::Decoder::new(std::io::Cursor::new(bytes)).read_info().unwrap();
            let mut px = vec![0; r.output_buffer_size().unwrap()];
            let info = r.next_frame(&mut px).unwrap();
            assert_eq!((info.width, info.height), (160, 120));
        }
        if m.channel.topic == "/camera/depth" {
            // Millimetres as little-endian u16: every pixel of the builtin world has a
            // reading, within the camera's range.
            use base64::Engine;
            let bytes = base64::engine::general_purpose::STANDARD.decode(v["data"].as_str().unwrap()).unwrap();
            assert_eq!((v["encoding"].as_str(), v["step"].as_u64(), bytes.len()), (Some("16UC1"), Some(320), 2 * 160 * 120));
            let mm: Vec<u16> = bytes.chunks(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
            let (lo, hi) = (mm.iter().min().unwrap(), mm.iter().max().unwrap());
            assert!(*lo >= 100 && *hi <= 20_000, "depth outside 0.1–20 m: {lo}–{hi} mm");
        }
        if m.channel.topic == "/camera/calibration" {
            let k = v["K"].as_array().unwrap();
            assert!((k[0].as_f64().unwrap() - 160.0 / (2.0 * 39.5f64.to_radians().tan())).abs() < 1e-9 && k[2] == 80.0, "{v}");
        }
        // Log times at 0.5 s per step from the recording's time (whole seconds), never
        // going back.
        first_time = first_time.min(m.log_time);
        assert_eq!(m.log_time % 500_000_000, 0);
        assert!(m.log_time >= last_time);
        last_time = m.log_time;
        *per_topic.entry(m.channel.topic.clone()).or_default() += 1;
    }
    // 86 steps: an image, a pose and a transform each; maps every 10th step and the last.
    for (topic, n) in
        [("/camera/rgb", 86), ("/camera/depth", 86), ("/agent/pose", 86), ("/tf", 87), ("/map/value", 10), ("/map/frontiers", 10)]
    {
        assert_eq!(per_topic.get(topic).copied(), Some(n), "{topic}: {per_topic:?}");
    }
    assert!(per_topic["/vlm"] > 0 && per_topic["/camera/detections"] == 86, "{per_topic:?}");
    assert_eq!((per_topic["/vlm/log"], per_topic["/camera/calibration"]), (per_topic["/vlm"], 86), "{per_topic:?}");
    assert_eq!(last_time - first_time, 85 * 500_000_000, "the last step's time");
    assert!(first_time >= 1_600_000_000 * 1_000_000_000, "the clock starts at the recording's time, not the epoch");
    // The episode as MCAP metadata.
    let summary = mcap::Summary::read(&buf).unwrap().unwrap();
    let idx = summary.metadata_indexes.iter().find(|m| m.name == "histnav.episode").expect("episode metadata");
    let meta = mcap::read::metadata(&buf, idx).unwrap();
    // Every chunk spans messages of the episode: a viewer takes the recording's start from
    // the chunk index, and an empty chunk indexed at time 0 made Foxglove Studio show
    // 1970-01-01 as the start and a 499,334-hour timeline.
    for c in &summary.chunk_indexes {
        assert!(c.message_start_time >= first_time && c.message_end_time <= last_time, "a chunk indexed at {c:?}");
    }
    assert_eq!(summary.chunk_indexes.first().map(|c| c.message_start_time), Some(first_time));
    assert_eq!((meta.metadata["episode"].as_str(), meta.metadata["policy"].as_str()), ("builtin-2024-0005", "full"));
    assert!(meta.metadata.contains_key("outcome") && meta.metadata.contains_key("target"), "{:?}", meta.metadata);
}

/// Where a JSON schema gives a property more than one type.
fn union_types(v: &serde_json::Value) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(m) = v.as_object() {
        if m.get("type").is_some_and(|t| t.is_array()) {
            out.push(format!("{}", m["type"]));
        }
        for x in m.values() {
            out.extend(union_types(x));
        }
    }
    out
}

fn decode_png(p: &Path) -> (u32, u32, Vec<u8>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

#[test]
fn replay_draws_pictures_and_animations_from_traces_alone_with_every_label_inside() {
    let d = tmp("seeing", "render");
    // A builtin trace (the house underneath) and one recorded through the environment
    // protocol, as a live recording would be (no house: the agent's own map).
    let exec = d.join("exec");
    let sim = format!("exec:{} sim-server --episodes builtin:2@2024 --resolution 160x120", env!("CARGO_BIN_EXE_histnav"));
    ok(&run(&[
        "run",
        "--episodes",
        "builtin:2@2024",
        "--policy",
        "fbe",
        "--resolution",
        "160x120",
        "--sim",
        &sim,
        "--record",
        exec.to_str().unwrap(),
    ]));
    let pics = d.join("pics");
    let traces = [repo().join("traces/builtin-2024-0019.fbe.mcap"), exec.join("builtin-2024-0001.fbe.mcap")];
    let o = run(&[
        "replay",
        traces[0].to_str().unwrap(),
        traces[1].to_str().unwrap(),
        "--render",
        pics.to_str().unwrap(),
        "--animate",
        "--animate-stride",
        "3",
    ]);
    let printed = ok(&o);
    for stem in ["builtin-2024-0019.fbe", "builtin-2024-0001.fbe"] {
        let (w, h, px) = decode_png(&pics.join(format!("{stem}.png")));
        assert!(w > 300 && h > 300, "{stem}: {w}x{h}");
        assert!(px.chunks(3).collect::<std::collections::BTreeSet<_>>().len() > 10, "{stem}: a picture, not a blank");
        let f = std::fs::File::open(pics.join(format!("{stem}.gif"))).unwrap();
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::RGBA);
        let mut dec = opts.read_info(f).unwrap();
        let (gw, gh) = (dec.width(), dec.height());
        let mut frames = 0;
        while let Some(fr) = dec.read_next_frame().unwrap() {
            assert_eq!((fr.width, fr.height), (gw, gh));
            frames += 1;
        }
        assert!(printed.contains(&format!("{stem}.gif ({frames} frames)")), "{printed}");
        assert!(frames >= 2, "{stem}: {frames} frames");
    }
    // Library level: no text leaves a picture or a frame, for either world.
    for t in &traces {
        let trace = histnav::run::read_trace(t).unwrap();
        let r = histnav::viz::replayed::render_trace(
            &trace,
            &d,
            &histnav::viz::replayed::RenderOptions { animate: true, stride: 5, delay_cs: 10 },
        )
        .unwrap();
        assert!(r.text_inside, "{}: some text ran off the picture or a frame", t.display());
        assert!(r.result.failure_cause.is_some() || r.result.success);
    }
}

/// Debian's chromium, when installed (`.ci/run` installs it; a CI run without it fails).
fn chromium() -> Option<PathBuf> {
    for c in ["chromium", "chromium-browser", "google-chrome"] {
        for dir in std::env::var("PATH").unwrap_or_default().split(':') {
            let p = Path::new(dir).join(c);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    assert!(std::env::var_os("CI").is_none(), "CI must have chromium (apt-get install chromium)");
    None
}

#[test]
fn the_report_is_one_self_contained_page_that_headless_chromium_shows() {
    let d = tmp("seeing", "report");
    std::fs::create_dir_all(d.join("traces")).unwrap();
    let (_, traces, _) = small_run(&d);
    let out = d.join("report");
    let files = [d.join("r.full.json"), d.join("r.fbe.json")];
    ok(&run(&[
        "report",
        files[0].to_str().unwrap(),
        files[1].to_str().unwrap(),
        "--traces",
        traces.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    // No external URL: every src and href is a data URI or a file beside the page.
    for attr in ["src=\"", "href=\""] {
        for part in html.split(attr).skip(1) {
            let v = &part[..part.find('"').unwrap()];
            assert!(v.starts_with("data:image/png;base64,") || (v.starts_with("episodes/") && out.join(v).is_file()), "{attr}{v}");
        }
    }
    assert!(!html.contains("http://") && !html.contains("https://") && !html.contains("//cdn"));
    let Some(chrome) = chromium() else {
        eprintln!("chromium not installed: the page was checked without a browser");
        return;
    };
    let url = format!("file://{}", out.join("index.html").display());
    let profile = d.join("chrome-profile");
    let base = |extra: &[String]| {
        let mut c = std::process::Command::new(&chrome);
        c.args(["--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run"])
            .arg(format!("--user-data-dir={}", profile.display()))
            .args(extra)
            .arg(&url);
        c.output().unwrap()
    };
    let dom = base(&["--dump-dom".into()]);
    let dom_text = String::from_utf8_lossy(&dom.stdout);
    assert!(dom.status.success(), "{}", String::from_utf8_lossy(&dom.stderr));
    // The DOM after load: the tables, a row per episode, the charts as inline SVG.
    assert_eq!(dom_text.matches("<tr class=\"episode\">").count(), 12, "{dom_text}");
    for needle in ["id=\"summary\"", "id=\"causes\"", "Failure causes", "<svg role=\"img\"", "builtin-2024-0003", "false_positive_stop"] {
        assert!(dom_text.contains(needle), "the page shows {needle}");
    }
    let shot = d.join("shot.png");
    let o = base(&[format!("--screenshot={}", shot.display()), "--window-size=1200,1600".into(), "--hide-scrollbars".into()]);
    assert!(o.status.success() && shot.is_file(), "{}", String::from_utf8_lossy(&o.stderr));
    let (w, h, px) = decode_png(&shot);
    assert_eq!((w, h), (1200, 1600));
    let non_white = px.chunks(3).filter(|p| p.iter().any(|&c| c < 200)).count();
    let colours = px.chunks(3).collect::<std::collections::BTreeSet<_>>().len();
    assert!(non_white * 50 > px.len() / 3 && colours > 50, "a blank screenshot: {non_white} dark pixels, {colours} colours");
}

#[test]
fn the_report_shows_what_the_vlm_was_asked_and_answered_for_each_episode() {
    let d = tmp("seeing", "vlm-page");
    let (rec, out) = (d.join("rec"), d.join("r.json"));
    ok(&run(&[
        "run",
        "--episodes",
        "builtin:1@7",
        "--policy",
        "full",
        "--resolution",
        "64x48",
        "--record",
        rec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]));
    let rep = d.join("rep");
    ok(&run(&["report", out.to_str().unwrap(), "--traces", rec.to_str().unwrap(), "--no-animations", "--out", rep.to_str().unwrap()]));
    let page = std::fs::read_to_string(rep.join("episodes/builtin-7-0000.full.vlm.html")).unwrap();
    let trace = histnav::run::read_trace(&rec.join("builtin-7-0000.full.mcap")).unwrap();
    let first = &trace.steps.iter().find(|s| !s.vlm.is_empty()).unwrap().vlm[0];
    assert!(page.contains("<td class=\"l\">action_scores</td>") && page.contains("You are a robot navigating"), "the prompt as sent");
    assert!(page.contains(&first.reply.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")), "the reply as received");
    assert!(page.contains("go_forward"), "the parsed scores");
    let index = std::fs::read_to_string(rep.join("index.html")).unwrap();
    assert!(index.contains("episodes/builtin-7-0000.full.vlm.html"), "linked from the episode's row");
}
