//! Golden snapshots (in `golden/`): value-map fusion with exact bits, oscillation and
//! fallback sequences, and one summary per shipped trace. Review changes with
//! `cargo insta review`; re-record traces with `scripts/record-traces.sh` or
//! `histnav replay traces --mode fill --out DIR`.

use histnav::core::history::{check, ActionRecord};
use histnav::core::value_map::{confidence, fuse};
use histnav::run::read_trace;
use histnav::run::replay::replay_trace;
use histnav::task::action::Action;
use serde_json::json;
use std::path::Path;

fn settings(dir: &str) -> insta::Settings {
    let mut s = insta::Settings::clone_current();
    s.set_snapshot_path(format!("../../golden/{dir}"));
    s.set_prepend_module_to_snapshot(false);
    s
}

#[test]
fn value_map_fusion() {
    let fov = 79f32.to_radians();
    let cases: Vec<(&str, f32, f32, f32, f32)> = vec![
        ("empty cell takes the observation", 0.0, 0.0, 0.8, 0.6),
        ("equal confidence averages", 0.2, 0.5, 0.8, 0.5),
        ("higher confidence pulls toward it", 0.2, 0.25, 0.8, 0.75),
        ("lower confidence moves little", 0.9, 0.9, 0.1, 0.1),
        ("zero new confidence changes nothing", 0.4, 0.2, 0.9, 0.0),
        ("eq1 on axis at 2 m", 0.3, 0.4, 0.7, confidence(2.0, 0.0, fov, 0.2)),
        ("eq1 at the cone edge", 0.3, 0.4, 0.7, confidence(1.0, fov / 2.0 - 0.01, fov, 0.2)),
        ("eq1 half way off axis at 4 m", 0.5, 0.1, 1.0, confidence(4.0, fov / 4.0, fov, 0.2)),
    ];
    let rows: Vec<_> = cases
        .iter()
        .map(|&(name, vp, cp, vc, cc)| {
            let (v, c) = fuse(vp, cp, vc, cc);
            json!({
                "case": name,
                "prev": [format!("{vp:.4}"), format!("{cp:.4}")],
                "curr": [format!("{vc:.4}"), format!("{cc:.6}")],
                "new_value": format!("{v:.6}"), "new_conf": format!("{c:.6}"),
                "bits": [format!("{:08x}", v.to_bits()), format!("{:08x}", c.to_bits()), format!("{:08x}", cc.to_bits())],
            })
        })
        .collect();
    settings("value_map").bind(|| insta::assert_yaml_snapshot!("fusion", rows));
}

#[test]
fn oscillation_sequences() {
    use Action::*;
    let f = |a: Action| ActionRecord { action: a, collided: false };
    let c = |a: Action| ActionRecord { action: a, collided: true };
    let cases: Vec<(&str, Vec<ActionRecord>)> = vec![
        ("empty", vec![]),
        ("straight", vec![f(MoveForward); 5]),
        ("three alternations", vec![f(MoveForward), f(TurnLeft), f(TurnRight), f(TurnLeft)]),
        ("four alternations", vec![f(MoveForward), f(TurnLeft), f(TurnRight), f(TurnLeft), f(TurnRight)]),
        ("six alternations, no forward ever", vec![f(TurnRight), f(TurnLeft), f(TurnRight), f(TurnLeft), f(TurnRight), f(TurnLeft)]),
        ("spin in place (initial turn)", vec![f(TurnLeft); 12]),
        ("stuck against a wall", [vec![f(MoveForward)], vec![c(MoveForward); 10]].concat()),
        ("collided then turning", [vec![c(MoveForward)], vec![f(TurnLeft); 9]].concat()),
        ("recovered", [vec![f(TurnLeft); 9], vec![f(MoveForward)]].concat()),
    ];
    let rows: Vec<_> = cases
        .iter()
        .map(|(name, h)| {
            let seq: Vec<String> = h.iter().map(|r| format!("{}{}", r.action.as_str(), if r.collided { "!" } else { "" })).collect();
            json!({"case": name, "history": seq.join(" "), "check": check(h)})
        })
        .collect();
    settings("history").bind(|| insta::assert_yaml_snapshot!("oscillation", rows));
}

/// The shipped traces, in file order.
fn shipped() -> Vec<std::path::PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("traces");
    let mut files: Vec<_> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|x| x == "mcap")).collect();
    files.sort();
    files
}

fn action_word(a: Action) -> &'static str {
    match a {
        Action::MoveForward => "forward",
        Action::TurnLeft => "left",
        Action::TurnRight => "right",
        Action::Stop => "STOP",
    }
}

/// A trace as a reviewer reads it: the outcome, then one line per step — phase, action,
/// frontier, and what the VLM said (scores rounded, verifications), any fallback and the
/// detection — so a behaviour change shows as a few changed lines in the snapshot diff.
fn review_text(t: &histnav::run::Trace, r: &histnav::eval::results::EpisodeResult, final_hash: &str) -> String {
    use std::fmt::Write;
    let h = &t.header;
    let mut o = String::new();
    let _ = writeln!(o, "episode {} · policy {} · target {}", h.episode.id, h.config.agent.policy, h.episode.target);
    let outcome = if r.success { format!("success in {} steps", r.steps) } else { format!("failure at {} steps", r.steps) };
    let _ = writeln!(
        o,
        "outcome {outcome} · stop called {} · SPL {:.4} · SoftSPL {:.4} · DTG {:.3} m · path {:.3} m",
        r.called_stop, r.spl, r.soft_spl, r.distance_to_goal, r.path_length
    );
    let _ = writeln!(
        o,
        "counts  vlm queries {} (ok {}, partial {}, unparseable {}) · rejected {} · fallbacks {} · collisions {}",
        r.vlm_queries, r.vlm_parse.ok, r.vlm_parse.partial, r.vlm_parse.unparseable, r.verifications_rejected, r.fallbacks, r.collisions
    );
    let _ = writeln!(o, "final   {final_hash}");
    let _ = writeln!(o, "step phase        action  frontier  notes");
    for s in &t.steps {
        let phase = format!("{:?}", s.phase).to_lowercase();
        let frontier = s.frontier.map(|f| f.to_string()).unwrap_or_else(|| "-".into());
        let mut notes = Vec::new();
        if s.collided {
            notes.push("collided".to_string());
        }
        for x in &s.vlm {
            if let Some(e) = &x.error {
                notes.push(format!("{} failed: {e}", x.task));
            } else if let Some(sc) = &x.scores {
                let v = |x: Option<f64>| x.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into());
                let status = x.status.map(|st| format!("{st:?}").to_lowercase()).unwrap_or_default();
                notes.push(format!(
                    "scores F {} L {} R {} B {} ({status})",
                    v(sc.go_forward),
                    v(sc.turn_left),
                    v(sc.turn_right),
                    v(sc.go_backward)
                ));
            } else {
                let verdict = match x.answer {
                    Some(true) => "yes",
                    Some(false) => "NO",
                    None => "unsure",
                };
                notes.push(format!("verify {verdict}"));
            }
        }
        if let Some(d) = &s.detection {
            notes.push(format!("sees {} {:.2}", d.category, d.confidence));
        }
        if let Some(f) = &s.fallback {
            notes.push(format!("FALLBACK {} (replaced {})", f.rule, action_word(f.replaced)));
        }
        let _ = writeln!(o, "{:>4} {phase:<13} {:<7} {frontier:<9} {}", s.step, action_word(s.action), notes.join(" · ")).map(|_| ());
    }
    o.lines().map(str::trim_end).collect::<Vec<_>>().join("\n") + "\n"
}

/// Every shipped trace replays, and its step-by-step summary is the reviewed one. Every
/// trace is checked before the test fails, and the failure names each that changed.
#[test]
fn shipped_trace_summaries() {
    let mut problems = Vec::new();
    for f in shipped() {
        let name = f.file_stem().unwrap().to_string_lossy().to_string();
        let t = read_trace(&f).unwrap();
        let o = replay_trace(&t, None).unwrap();
        if let Some(d) = &o.divergence {
            problems.push(format!("{name}: does not replay — {d}"));
            continue;
        }
        let text = review_text(&t, o.result.as_ref().unwrap(), &o.final_hash);
        let checked = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            settings("traces").bind(|| insta::assert_snapshot!(name.clone(), text));
        }));
        if checked.is_err() {
            problems.push(format!("{name}: its summary changed (see golden/traces/{name}.snap.new)"));
        }
    }
    assert!(problems.is_empty(), "{} of the shipped traces changed:\n{}", problems.len(), problems.join("\n"));
}

/// The shipped set holds at least one episode of each mechanism the snapshots claim to
/// cover, so a re-recording that loses one fails here.
#[test]
fn shipped_traces_cover_every_mechanism() {
    let mut seen: std::collections::BTreeMap<&str, Vec<String>> = std::collections::BTreeMap::new();
    for f in shipped() {
        let t = read_trace(&f).unwrap();
        let name = f.file_stem().unwrap().to_string_lossy().to_string();
        let mut mark = |what: &'static str| {
            let v = seen.entry(what).or_default();
            if !v.contains(&name) {
                v.push(name.clone());
            }
        };
        for s in &t.steps {
            match s.fallback.as_ref().map(|f| f.rule.as_str()) {
                Some("action_history") => mark("the paper's action-history fallback"),
                Some("frontier_flip_flop") => mark("the flip-flop commitment"),
                _ => {}
            }
            for x in &s.vlm {
                if x.task == "verify" && x.answer == Some(false) {
                    mark("a rejected verification");
                }
                if x.status == Some(histnav::oracle::vlm::parse::ParseStatus::Unparseable) {
                    mark("an unparseable reply");
                }
                if x.task == "similarity" && x.scores.is_some_and(|s| s.go_forward.is_some()) {
                    mark("a VLFM similarity score");
                }
            }
        }
        if let Some(r) = t.footer.as_ref().and_then(|f| f.result.as_ref()) {
            if r.called_stop && !r.success {
                mark("a wrong stop");
            }
        }
    }
    let want = [
        "the paper's action-history fallback",
        "the flip-flop commitment",
        "a rejected verification",
        "an unparseable reply",
        "a wrong stop",
        "a VLFM similarity score",
    ];
    let missing: Vec<&str> = want.iter().copied().filter(|w| !seen.contains_key(w)).collect();
    assert!(missing.is_empty(), "the shipped traces no longer cover: {missing:?} (covered: {seen:?})");
}

#[test]
fn the_shipped_prompts_as_the_vlm_reads_them() {
    // Every template rendered as a request carries it: a prompt edit shows here, as a
    // snapshot diff to review, before anything else fails.
    use histnav::core::history::ActionHistory;
    use histnav::core::prompt::Prompts;
    use histnav::task::Category;
    let p = Prompts::default();
    let mut h = ActionHistory::default();
    for (a, moved) in [(Action::TurnLeft, false), (Action::MoveForward, true), (Action::MoveForward, false)] {
        h.push(a, moved);
    }
    let text = format!(
        "== action_scores (with history) ==\n{}\n== action_scores (no history) ==\n{}\n== verify ==\n{}\n== similarity ==\n{}",
        p.render_action_scores(Category::TvMonitor, Some((&h, 10))),
        p.render_action_scores(Category::TvMonitor, None),
        p.verify.render(Category::TvMonitor, None),
        p.similarity.render(Category::TvMonitor, None)
    );
    settings("prompts").bind(|| insta::assert_snapshot!("rendered", text));
}
