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
    s.set_snapshot_path(format!("../golden/{dir}"));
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

#[test]
fn shipped_trace_summaries() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("traces");
    let mut files: Vec<_> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|x| x == "mcap")).collect();
    files.sort();
    assert_eq!(files.len(), 6, "six shipped traces");
    for f in files {
        let t = read_trace(&f).unwrap();
        let o = replay_trace(&t, None).unwrap();
        assert!(o.reproduced, "{}: {:?}", f.display(), o.divergence);
        let r = o.result.unwrap();
        let letters: String = t
            .actions
            .iter()
            .map(|a| match a.action {
                Action::MoveForward => 'F',
                Action::TurnLeft => 'L',
                Action::TurnRight => 'R',
                Action::Stop => 'S',
            })
            .collect();
        let summary = json!({
            "episode": r.id, "policy": r.policy, "target": r.target,
            "actions": letters, "steps": r.steps, "final_hash": o.final_hash,
            "success": r.success, "spl": format!("{:.4}", r.spl), "soft_spl": format!("{:.4}", r.soft_spl),
            "distance_to_goal": format!("{:.3}", r.distance_to_goal), "path_length": format!("{:.3}", r.path_length),
            "fallbacks": r.fallbacks, "verifications_rejected": r.verifications_rejected, "vlm_queries": r.vlm_queries,
        });
        let name = f.file_stem().unwrap().to_string_lossy().to_string();
        settings("traces").bind(|| insta::assert_yaml_snapshot!(name, summary));
    }
}
