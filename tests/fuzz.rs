//! A fuzz harness on stable Rust (proptest, bounded for CI time): the reply parser, the
//! action-history checker, the episode-file parser and the trace reader take arbitrary
//! and mutated input without panicking. Each property runs a fixed number of cases
//! (printed), from a fixed seed so a failure reproduces.

use histnav::core::history::{check, ActionRecord, ActionRecordInput};
use histnav::eval::episodes::EpisodeSet;
use histnav::oracle::vlm::parse::{parse_scores, parse_verify};
use histnav::run::Meta;
use histnav::task::Action;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

mod common;

fn runner(cases: u32) -> TestRunner {
    let config = Config { cases, failure_persistence: None, ..Config::default() };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]))
}

/// Runs `cases` cases of `strategy` through `test`, and says how many ran.
fn fuzz<S: Strategy>(name: &str, cases: u32, strategy: S, test: impl Fn(S::Value) -> Result<(), TestCaseError>)
where
    S::Value: std::fmt::Debug,
{
    let mut r = runner(cases);
    r.run(&strategy, test).unwrap_or_else(|e| panic!("{name}: {e}"));
    eprintln!("fuzz {name}: {cases} cases, no panic");
}

/// Replies built from the words and numbers a VLM writes, shuffled, and raw noise.
fn reply() -> impl Strategy<Value = String> {
    let word = prop_oneof![
        Just("Go forward".to_string()),
        Just("Turn left".to_string()),
        Just("Turn right".to_string()),
        Just("Go backward".to_string()),
        Just("yes".to_string()),
        Just("No".to_string()),
        Just("[Score]".to_string()),
        Just(":".to_string()),
        Just("\n".to_string()),
        Just("%".to_string()),
        Just("/10".to_string()),
        Just("**".to_string()),
        any::<f64>().prop_map(|x| x.to_string()),
        any::<i64>().prop_map(|x| x.to_string()),
        "\\PC{0,12}",
    ];
    prop_oneof![proptest::collection::vec(word, 0..40).prop_map(|w| w.join(" ")), any::<String>(), "\\PC{0,4000}"]
}

#[test]
fn the_reply_parser_takes_any_text() {
    fuzz("reply parser", 3000, reply(), |text| {
        let s = parse_scores(&text);
        for v in [s.scores.go_forward, s.scores.go_backward, s.scores.turn_left, s.scores.turn_right].into_iter().flatten() {
            prop_assert!((0.0..=1.0).contains(&v), "score {v} from {text:?}");
        }
        let _ = parse_verify(&text);
        Ok(())
    });
}

#[test]
fn the_history_checker_takes_any_history_and_any_json() {
    let action = prop_oneof![Just(Action::MoveForward), Just(Action::TurnLeft), Just(Action::TurnRight), Just(Action::Stop)];
    let record = (action, any::<bool>()).prop_map(|(action, collided)| ActionRecord { action, collided });
    fuzz("history check", 3000, proptest::collection::vec(record, 0..60), |h| {
        let c = check(&h);
        // The fallback is a successful forward move of the history, or none.
        prop_assert!(c.fallback.is_none() || h.iter().any(|r| r.action == Action::MoveForward && !r.collided));
        Ok(())
    });
    fuzz("history JSON", 2000, "\\PC{0,200}", |text| {
        let _ = serde_json::from_str::<Vec<ActionRecordInput>>(&text);
        Ok(())
    });
}

#[test]
fn the_episode_file_parser_takes_any_bytes() {
    let d = common::tmp("fuzz", "episodes");
    let valid = serde_json::to_vec(&histnav::eval::episodes::generate(2, 3)).unwrap();
    let f = d.join("set.json");
    let mutated = (proptest::collection::vec((0..valid.len(), any::<u8>()), 1..8), 0..=valid.len());
    fuzz("episode file (mutated)", 300, mutated, |(flips, cut)| {
        let mut b = valid.clone();
        for (at, v) in flips {
            b[at] = v;
        }
        b.truncate(cut);
        std::fs::write(&f, &b).unwrap();
        let _ = EpisodeSet::from_arg(f.to_str().unwrap());
        Ok(())
    });
    fuzz("episode file (noise)", 300, proptest::collection::vec(any::<u8>(), 0..600), |b| {
        std::fs::write(&f, &b).unwrap();
        let _ = EpisodeSet::from_arg(f.to_str().unwrap());
        Ok(())
    });
}

#[test]
fn the_trace_reader_takes_any_bytes_and_any_damage() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("traces/builtin-2024-0019.fbe.mcap");
    let valid = std::fs::read(&path).unwrap();
    let n = valid.len();
    let damage = (proptest::collection::vec((0..n, any::<u8>()), 0..6), 0..=n, any::<bool>());
    fuzz("trace reader (mutated shipped trace)", 250, damage, |(flips, cut, replay)| {
        let mut b = valid.clone();
        for (at, v) in flips {
            b[at] = v;
        }
        b.truncate(cut);
        if let Ok(t) = histnav::trace::reader::parse_trace::<Meta>("fuzzed.mcap", b) {
            let _ = histnav::trace::inspect::report(&t);
            if replay && t.is_complete() {
                let _ = histnav::run::replay::replay_trace(&t, None);
            }
        }
        Ok(())
    });
    fuzz("trace reader (noise after the magic)", 500, proptest::collection::vec(any::<u8>(), 0..2000), |noise| {
        let mut b = mcap::MAGIC.to_vec();
        b.extend(noise);
        let _ = histnav::trace::reader::parse_trace::<Meta>("noise.mcap", b);
        Ok(())
    });
}
