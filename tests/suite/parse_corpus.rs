//! The VLM reply corpus: every parse rule, LLaVA-like replies, golden snapshots in
//! `golden/parse/`, and a property test that no input makes the parser panic.

use histnav::oracle::vlm::parse::{parse_scores, parse_verify, ParseStatus};
use proptest::prelude::*;
use std::path::Path;

fn corpus(dir: &str) -> Vec<(String, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/corpus").join(dir);
    let mut v: Vec<(String, String)> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "txt"))
        .map(|p| (p.file_stem().unwrap().to_string_lossy().to_string(), std::fs::read_to_string(&p).unwrap()))
        .collect();
    v.sort();
    v
}

/// The expected status and `go_forward` of every score reply, by the rules in
/// `src/oracle/vlm/parse.rs`.
const EXPECTED: &[(&str, ParseStatus, Option<f64>)] = {
    use ParseStatus::*;
    &[
        ("01_template", Ok, Some(0.8)),
        ("02_leading_dot", Ok, Some(0.8)),
        ("03_integers", Ok, Some(1.0)),
        ("04_percent", Ok, Some(0.7)),
        ("05_prose_around", Ok, Some(0.75)),
        ("06_missing_line", Partial, Some(0.6)),
        ("07_echo_placeholder", Unparseable, None),
        ("08_partial_placeholder", Partial, Some(0.7)),
        ("09_bold_markdown", Ok, Some(0.65)),
        ("10_reasoning_then_final", Ok, Some(0.7)),
        ("11_snake_case_one_line", Ok, Some(0.72)),
        ("12_refusal", Unparseable, None),
        ("13_ten_scale", Ok, Some(0.7)),
        ("14_negative", Ok, Some(0.9)),
        ("15_above_one", Ok, Some(1.0)),
        ("16_trailing_punct", Ok, Some(0.8)),
        ("17_brackets_parens", Ok, Some(0.8)),
        ("18_words_not_scores", Unparseable, None),
        ("19_move_variants", Ok, Some(0.6)),
        ("20_short_labels", Ok, Some(0.9)),
        ("21_go_back_turn_around", Ok, Some(0.3)),
        ("22_go_back", Ok, Some(0.4)),
        ("23_uppercase", Ok, Some(0.55)),
        ("24_bullets_unicode", Ok, Some(0.6)),
        ("25_en_dash", Ok, Some(0.6)),
        ("26_equals_hyphenated", Ok, Some(0.6)),
        ("27_json_like", Ok, Some(0.7)),
        ("28_numbered_list", Ok, Some(0.8)),
        ("29_table", Ok, Some(0.7)),
        ("30_empty", Unparseable, None),
        ("31_only_whitespace", Unparseable, None),
        ("32_scores_in_sentence", Ok, Some(0.6)),
        ("33_duplicate_last_wins", Ok, Some(0.9)),
        ("34_score_word_label", Unparseable, None),
        ("35_probability_prefix", Partial, None),
        ("36_crlf", Ok, Some(0.7)),
        ("37_code_fence", Ok, Some(0.6)),
        ("38_percent_over_100", Ok, Some(1.0)),
        ("39_long_decimals", Ok, Some(0.123456789)),
        ("40_no_space_colon", Ok, Some(0.8)),
        ("41_left_right_in_prose", Ok, Some(0.5)),
        ("42_single_score", Partial, None),
        ("43_asterisk_list", Ok, Some(0.45)),
        ("44_mixed_percent_decimal", Ok, Some(0.7)),
        ("45_label_without_value", Unparseable, None),
        ("46_unicode_noise", Ok, Some(0.8)),
        ("47_out_of_ten", Ok, Some(0.7)),
    ]
};

#[test]
fn score_corpus_follows_the_rules() {
    let replies = corpus("replies");
    assert!(replies.len() >= 40, "the corpus must hold at least 40 replies");
    assert_eq!(replies.len(), EXPECTED.len(), "every corpus reply has an expectation");
    for ((name, text), (ename, status, fwd)) in replies.iter().zip(EXPECTED) {
        assert_eq!(name, ename);
        let p = parse_scores(text);
        assert_eq!(p.status, *status, "{name}: {p:?}");
        assert_eq!(p.scores.go_forward, *fwd, "{name}: {p:?}");
    }
}

#[test]
fn specific_rules_on_the_corpus() {
    let get = |n: &str| {
        let (_, t) = corpus("replies").into_iter().find(|(k, _)| k == n).unwrap();
        parse_scores(&t)
    };
    let p = get("04_percent");
    assert_eq!(p.scores.turn_right, Some(0.2));
    let p = get("14_negative");
    assert_eq!(p.scores.go_backward, Some(0.0));
    assert!(p.warnings.iter().any(|w| w.contains("negative")));
    assert!(get("15_above_one").warnings.iter().any(|w| w.contains("above 1")));
    assert!(get("33_duplicate_last_wins").warnings.iter().any(|w| w.contains("last one wins")));
    assert_eq!(get("21_go_back_turn_around").scores.go_backward, Some(0.6));
    assert_eq!(get("35_probability_prefix").scores.turn_left, Some(0.3));
    assert_eq!(get("42_single_score").scores.turn_left, Some(0.9));
    assert_eq!(get("41_left_right_in_prose").scores.turn_left, Some(0.6));
    assert!(get("07_echo_placeholder").warnings.iter().any(|w| w.contains("placeholder")));
}

#[test]
fn verify_corpus() {
    let want = [Some(true), Some(false), Some(true), Some(true), None, Some(false), None, Some(false), None, Some(true)];
    let replies = corpus("verify");
    assert_eq!(replies.len(), want.len());
    for ((name, text), w) in replies.iter().zip(want) {
        assert_eq!(parse_verify(text).answer, w, "{name}");
    }
}

#[test]
fn golden_parse_snapshots() {
    let mut settings = insta::Settings::clone_current();
    settings.set_snapshot_path("../../golden/parse");
    settings.set_prepend_module_to_snapshot(false);
    settings.bind(|| {
        insta::glob!("../corpus/replies", "*.txt", |path| {
            let text = std::fs::read_to_string(path).unwrap();
            insta::assert_json_snapshot!("scores", parse_scores(&text));
        });
        insta::glob!("../corpus/verify", "*.txt", |path| {
            let text = std::fs::read_to_string(path).unwrap();
            insta::assert_json_snapshot!("verify", parse_verify(&text));
        });
    });
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]
    #[test]
    fn never_panics_on_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let text = String::from_utf8_lossy(&bytes);
        let p = parse_scores(&text);
        let n = p.scores.count();
        prop_assert_eq!(p.status == ParseStatus::Ok, n == 4);
        prop_assert_eq!(p.status == ParseStatus::Unparseable, n == 0);
        for v in [p.scores.go_forward, p.scores.go_backward, p.scores.turn_right, p.scores.turn_left].into_iter().flatten() {
            prop_assert!((0.0..=1.0).contains(&v));
        }
        let _ = parse_verify(&text);
    }

    #[test]
    fn never_panics_on_label_soup(parts in proptest::collection::vec(prop_oneof![
        Just("go forward".to_string()), Just("turn left".to_string()), Just("right".to_string()),
        Just(":".to_string()), Just("-".to_string()), Just("%".to_string()), Just("[".to_string()),
        Just("•".to_string()), Just("–".to_string()), Just(" ".to_string()), Just("\n".to_string()),
        Just(".".to_string()), "[0-9]{1,3}".prop_map(|s| s), Just("yes".to_string()), Just("no".to_string()),
    ], 0..60)) {
        let text = parts.concat();
        let p = parse_scores(&text);
        prop_assert!(p.scores.count() <= 4);
        let _ = parse_verify(&text);
    }
}
