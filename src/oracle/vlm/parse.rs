//! Parsing VLM replies: action scores (Listing 1's template) and yes/no verification.
//!
//! Rules (the contract of `histnav parse scores|verify`):
//!
//! - A score is the number that follows an action's label, after optional spaces and
//!   markup (`-` `*` `•` `–` `**` `:` `=` `[` `(`), anywhere in a line; several per line
//!   are allowed. A `-` directly before a digit is a minus sign, elsewhere it is markup.
//!   Extension: quotes, backticks and `|` also count as markup, so JSON-like replies
//!   (`"go forward": 0.7`) and Markdown tables (`| Go forward | 0.7 |`) parse.
//! - Labels are case-insensitive; `_` and `-` count as spaces. Variants: go/move forward,
//!   forward; go/move backward, go back, backward, turn around; turn/rotate right, right;
//!   turn/rotate left, left. The longest label at a position wins ("turn left" over "left").
//! - `0.7`, `.7`, `1`, `70%`, `70 %` (→ 0.70) are numbers; trailing `.` `,` `;` are
//!   punctuation. A value on a stated scale — `7/10`, `7 / 10`, `7 out of 10` (any
//!   positive whole denominator) — is divided by it (→ 0.70): LLaVA sometimes answers on
//!   a 0–10 scale, and clamping those to 1 would make every action certain. A value above
//!   1 that is neither a percentage nor on a scale clamps to 1, a negative one to 0, each
//!   with a warning (a percentage above 100, or 12/10, clamps too).
//! - The last occurrence of a label wins (the final answer follows the reasoning).
//! - Placeholders like `[Score]` and words like `high` are not scores.
//! - Status: `ok` = four scores, `partial` = one to three, `unparseable` = none.
//! - Verify: the first standalone word `yes` or `no` (case-insensitive, markup allowed)
//!   decides; none → null.
//!
//! The parser never panics, on any bytes (a property test feeds it random input).

use regex::Regex;
use serde::{Deserialize, Serialize};
use std::sync::OnceLock;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ParseStatus {
    Ok,
    Partial,
    Unparseable,
}

/// The four direction scores; `None` where the reply gave none.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Scores {
    pub go_forward: Option<f64>,
    pub go_backward: Option<f64>,
    pub turn_right: Option<f64>,
    pub turn_left: Option<f64>,
}

impl Scores {
    pub fn count(&self) -> usize {
        [self.go_forward, self.go_backward, self.turn_right, self.turn_left].iter().filter(|s| s.is_some()).count()
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreParse {
    pub status: ParseStatus,
    pub scores: Scores,
    pub warnings: Vec<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct VerifyParse {
    pub answer: Option<bool>,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Slot {
    Forward,
    Backward,
    Right,
    Left,
}

impl Slot {
    fn name(self) -> &'static str {
        match self {
            Slot::Forward => "go_forward",
            Slot::Backward => "go_backward",
            Slot::Right => "turn_right",
            Slot::Left => "turn_left",
        }
    }
}

fn label_regex() -> &'static Regex {
    static RE: OnceLock<Regex> = OnceLock::new();
    RE.get_or_init(|| {
        let s = r"[\s_\-]+";
        // Alternatives are tried in order at each position: longer labels first.
        let pat = format!(
            r"(?i)\b(?:(?P<f>(?:go|move){s}forward|forward)|(?P<b>(?:go|move){s}backward|go{s}back|turn{s}around|backward)|(?P<r>(?:turn|rotate){s}right|right)|(?P<l>(?:turn|rotate){s}left|left))\b"
        );
        Regex::new(&pat).expect("label pattern is valid")
    })
}

fn verify_regex() -> &'static Regex {
    static RE: OnceLock<Regex> = OnceLock::new();
    RE.get_or_init(|| Regex::new(r"(?i)\b(yes|no)\b").expect("verify pattern is valid"))
}

enum Value {
    /// `scale`: the stated denominator (`7/10`, `7 out of 10`), if any.
    Number {
        v: f64,
        percent: bool,
        scale: Option<u32>,
        negative: bool,
    },
    Placeholder,
    NotANumber,
}

/// Reads the value after a label: markup, then a number with an optional `%`.
fn read_value(rest: &str) -> Value {
    let b = rest.as_bytes();
    let mut i = 0;
    let mut negative = false;
    let digit_at = |k: usize| k < b.len() && b[k].is_ascii_digit();
    // Skip spaces and markup; a '-' right before a digit (or ".digit") is a sign.
    loop {
        if i >= b.len() {
            return Value::NotANumber;
        }
        let c = rest[i..].chars().next().unwrap_or(' ');
        if c == '-' && (digit_at(i + 1) || (i + 2 < b.len() && b[i + 1] == b'.' && digit_at(i + 2))) {
            negative = true;
            i += 1;
            break;
        }
        if c.is_whitespace() || matches!(c, '-' | '*' | '•' | '–' | ':' | '=' | '[' | '(' | '"' | '\'' | '`' | '|') {
            i += c.len_utf8();
            continue;
        }
        break;
    }
    let start = i;
    while digit_at(i) {
        i += 1;
    }
    if i < b.len() && b[i] == b'.' && digit_at(i + 1) {
        i += 1;
        while digit_at(i) {
            i += 1;
        }
    }
    if i == start {
        // Not a number: a bracketed word is an echoed placeholder like `[Score]`.
        let prev_bracket = start > 0 && b[start - 1] == b'[';
        return if prev_bracket { Value::Placeholder } else { Value::NotANumber };
    }
    let Ok(v) = rest[start..i].parse::<f64>() else {
        return Value::NotANumber;
    };
    let mut j = i;
    while j < b.len() && (b[j] == b' ' || b[j] == b'\t') {
        j += 1;
    }
    let percent = j < b.len() && b[j] == b'%';
    let scale = if percent { None } else { read_scale(&rest[j..]) };
    Value::Number { v, percent, scale, negative }
}

/// The value a number stands for: a percentage over 100, a value on a stated scale over
/// its denominator, anything else as written.
fn fraction(v: f64, percent: bool, scale: Option<u32>) -> f64 {
    match (percent, scale) {
        (true, _) => v / 100.0,
        (false, Some(d)) => v / d as f64,
        (false, None) => v,
    }
}

/// A stated denominator right after a number: `/10`, `/ 10`, `out of 10` (case-insensitive).
fn read_scale(rest: &str) -> Option<u32> {
    let after = if let Some(r) = rest.strip_prefix('/') {
        r
    } else {
        let lower = rest.get(..6).map(str::to_ascii_lowercase)?;
        if lower != "out of" {
            return None;
        }
        &rest[6..]
    };
    let after = after.trim_start_matches([' ', '\t']);
    let digits = after.bytes().take_while(u8::is_ascii_digit).count();
    // `7/10.5` or `7/10th` is not a scale; `7/10.` and `7/10,` are (punctuation).
    let tail = after.as_bytes().get(digits).copied();
    if digits == 0
        || digits > 6
        || tail
            .is_some_and(|c| c.is_ascii_alphanumeric() || (c == b'.' && after.as_bytes().get(digits + 1).is_some_and(u8::is_ascii_digit)))
    {
        return None;
    }
    after[..digits].parse::<u32>().ok().filter(|&d| d > 0)
}

/// Parses an action-score reply. Never fails and never panics.
pub fn parse_scores(reply: &str) -> ScoreParse {
    let re = label_regex();
    let mut found: [Option<f64>; 4] = [None; 4];
    let mut times = [0u32; 4];
    let mut warnings = Vec::new();
    let mut placeholder = false;
    for line in reply.lines() {
        for caps in re.captures_iter(line) {
            let (slot, m) = if let Some(m) = caps.name("f") {
                (Slot::Forward, m)
            } else if let Some(m) = caps.name("b") {
                (Slot::Backward, m)
            } else if let Some(m) = caps.name("r") {
                (Slot::Right, m)
            } else if let Some(m) = caps.name("l") {
                (Slot::Left, m)
            } else {
                continue;
            };
            let k = slot as usize;
            match read_value(&line[m.end()..]) {
                Value::Number { v, percent, scale, negative } => {
                    let shown = match (percent, scale) {
                        (true, _) => format!("{}%", fmt_num(v)),
                        (false, Some(d)) => format!("{}/{d}", fmt_num(v)),
                        (false, None) => fmt_num(v),
                    };
                    let mut v = fraction(v, percent, scale);
                    if negative {
                        warnings.push(format!("{}: negative score -{shown} clamped to 0", slot.name()));
                        v = 0.0;
                    } else if v > 1.0 {
                        let what = match (percent, scale) {
                            (true, _) => "percentage above 100",
                            (false, Some(_)) => "score above its scale",
                            (false, None) => "score above 1",
                        };
                        warnings.push(format!("{}: {what} ({shown}) clamped to 1", slot.name()));
                        v = 1.0;
                    }
                    found[k] = Some(v);
                    times[k] += 1;
                }
                Value::Placeholder => placeholder = true,
                Value::NotANumber => {}
            }
        }
    }
    for (k, slot) in [Slot::Forward, Slot::Backward, Slot::Right, Slot::Left].into_iter().enumerate() {
        if times[k] > 1 {
            warnings.push(format!("{}: given {} times; the last one wins", slot.name(), times[k]));
        }
    }
    if placeholder {
        warnings.push("the reply echoes a placeholder such as [Score]".into());
    }
    let scores = Scores { go_forward: found[0], go_backward: found[1], turn_right: found[2], turn_left: found[3] };
    let status = match scores.count() {
        4 => ParseStatus::Ok,
        0 => ParseStatus::Unparseable,
        _ => ParseStatus::Partial,
    };
    if status != ParseStatus::Ok {
        for (k, slot) in [Slot::Forward, Slot::Backward, Slot::Right, Slot::Left].into_iter().enumerate() {
            if found[k].is_none() {
                warnings.push(format!("{}: no score found", slot.name()));
            }
        }
    }
    ScoreParse { status, scores, warnings }
}

fn fmt_num(v: f64) -> String {
    let s = format!("{v:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Parses a similarity reply (the `vlfm` baseline's one number): the first number in the
/// text, read like a score (`0.7`, `.7`, `70%`, `7/10`), clamped to [0, 1]; None when the
/// reply holds none.
pub fn parse_similarity(reply: &str) -> Option<f64> {
    let b = reply.as_bytes();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit() || (b[i] == b'.' && b.get(i + 1).is_some_and(u8::is_ascii_digit));
        // A digit inside a word ("LLaVA-1.6", "v2") is not the answer.
        let in_word = i > 0 && (b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'-' || b[i - 1] == b'.');
        if starts && !in_word {
            if let Value::Number { v, percent, scale, .. } = read_value(&reply[i..]) {
                return Some(fraction(v, percent, scale).clamp(0.0, 1.0));
            }
        }
        i += 1;
    }
    None
}

/// Parses a yes/no verification reply.
pub fn parse_verify(reply: &str) -> VerifyParse {
    let answer = verify_regex().find(reply).map(|m| m.as_str().eq_ignore_ascii_case("yes"));
    VerifyParse { answer }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(reply: &str) -> ScoreParse {
        parse_scores(reply)
    }

    #[test]
    fn the_template_itself() {
        let p = s("- Go forward: 0.8\n- Go backward: 0.1\n- Turn right: 0.35\n- Turn left: .2\n");
        assert_eq!(p.status, ParseStatus::Ok);
        assert_eq!(p.scores, Scores { go_forward: Some(0.8), go_backward: Some(0.1), turn_right: Some(0.35), turn_left: Some(0.2) });
        assert!(p.warnings.is_empty());
    }

    #[test]
    fn percentages_clamps_and_signs() {
        let p = s("Go forward: 70 %\nGo back: 7\nturn_right = -0.2\nTURN-LEFT: 150%");
        assert_eq!(p.scores.go_forward, Some(0.7));
        assert_eq!(p.scores.go_backward, Some(1.0));
        assert_eq!(p.scores.turn_right, Some(0.0));
        assert_eq!(p.scores.turn_left, Some(1.0));
        assert_eq!(p.warnings.len(), 3, "{:?}", p.warnings);
        // A dash with a space is markup, not a sign.
        assert_eq!(s("Go forward - 0.4").scores.go_forward, Some(0.4));
    }

    #[test]
    fn a_stated_scale_divides_the_value() {
        let p = s("- Go forward: 7/10\n- Go backward: 1 / 10\n- Turn right: 3 out of 10.\n- Turn left: 4/5");
        assert_eq!(p.status, ParseStatus::Ok);
        assert_eq!(p.scores, Scores { go_forward: Some(0.7), go_backward: Some(0.1), turn_right: Some(0.3), turn_left: Some(0.8) });
        assert!(p.warnings.is_empty(), "{:?}", p.warnings);
        // Above its scale clamps with a warning; a fraction or a word after `/` is no scale.
        let p = s("Go forward: 12/10\nGo backward: 7/10.5\nTurn left: 7/tenths\nTurn right: 0.5 Out Of 1");
        assert_eq!(p.scores.go_forward, Some(1.0));
        assert!(p.warnings.iter().any(|w| w.contains("above its scale (12/10)")), "{:?}", p.warnings);
        assert_eq!(p.scores.go_backward, Some(1.0));
        assert_eq!(p.scores.turn_left, Some(1.0));
        assert_eq!(p.scores.turn_right, Some(0.5));
        assert_eq!(s("Go forward: 7/0").scores.go_forward, Some(1.0), "a zero denominator is no scale");
    }

    #[test]
    fn placeholders_and_words_are_not_scores() {
        let p = s("- Go forward: [Score]\n- Turn left: high");
        assert_eq!(p.status, ParseStatus::Unparseable);
        assert!(p.warnings.iter().any(|w| w.contains("placeholder")));
    }

    #[test]
    fn last_occurrence_wins_and_several_per_line() {
        let p = s("At first go forward: 0.2, turn left: 0.9.\nFinal: go forward: 0.6; turn left: 0.1; right (0.3), backward [0.05]");
        assert_eq!(p.status, ParseStatus::Ok);
        assert_eq!(p.scores.go_forward, Some(0.6));
        assert_eq!(p.scores.turn_left, Some(0.1));
        assert_eq!(p.scores.turn_right, Some(0.3));
        assert_eq!(p.scores.go_backward, Some(0.05));
    }

    #[test]
    fn a_similarity_is_the_first_number() {
        assert_eq!(parse_similarity("0.62"), Some(0.62));
        assert_eq!(parse_similarity("I would say 7/10."), Some(0.7));
        assert_eq!(parse_similarity("About 40% — the room looks like a bedroom."), Some(0.4));
        assert_eq!(parse_similarity("LLaVA-1.6 says: .3"), Some(0.3));
        assert_eq!(parse_similarity("3"), Some(1.0));
        assert_eq!(parse_similarity("I cannot tell."), None);
    }

    #[test]
    fn verify_words() {
        assert_eq!(parse_verify("**Yes**, it is a couch.").answer, Some(true));
        assert_eq!(parse_verify("No. That is a bed; yes, I am sure.").answer, Some(false));
        assert_eq!(parse_verify("I cannot know; nothing is noted").answer, None);
    }
}
