//! Divergences: where a replay stopped following its trace, and why — owned by the
//! boundary, since every divergence is something that crossed it differently (a request
//! the trace does not hold, an action it did not execute, a step whose state differs).

use crate::oracle::OracleKind;
use serde::{Deserialize, Serialize};

/// What diverged. Serialized as one word (`vlm`, `detector`, `segmenter`, `pointnav`,
/// `action`, `state_hash`, `length`, `config`, `prompt`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum DivergenceKind {
    /// An oracle was asked a request the trace does not hold.
    Oracle(OracleKind),
    /// The episode itself went another way.
    Episode(EpisodeDivergence),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeDivergence {
    /// The agent chose another action than the one recorded.
    Action,
    /// Same answers, different decision or state (the step's hash link differs).
    StateHash,
    /// The trace ends, or goes on, where the episode does not.
    Length,
    /// Today's configuration (the recorded options over today's defaults) is not the
    /// recorded one.
    Config,
    /// Today's prompt templates are not the recorded ones.
    Prompt,
}

impl DivergenceKind {
    pub fn as_str(self) -> &'static str {
        match self {
            DivergenceKind::Oracle(k) => k.as_str(),
            DivergenceKind::Episode(EpisodeDivergence::Action) => "action",
            DivergenceKind::Episode(EpisodeDivergence::StateHash) => "state_hash",
            DivergenceKind::Episode(EpisodeDivergence::Length) => "length",
            DivergenceKind::Episode(EpisodeDivergence::Config) => "config",
            DivergenceKind::Episode(EpisodeDivergence::Prompt) => "prompt",
        }
    }
}

impl std::fmt::Display for DivergenceKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Where replay stopped following the trace, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Divergence {
    pub episode: String,
    pub step: u32,
    pub kind: DivergenceKind,
    pub recorded: serde_json::Value,
    pub now: serde_json::Value,
    /// Field-by-field differences between the closest recorded request (or step) and now.
    pub differing_fields: Vec<FieldDiff>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FieldDiff {
    pub field: String,
    pub recorded: serde_json::Value,
    pub now: serde_json::Value,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "divergence in episode {} at step {} ({}):", self.episode, self.step, self.kind)?;
        if self.differing_fields.is_empty() {
            writeln!(f, "  recorded: {}", short(&self.recorded))?;
            writeln!(f, "  now:      {}", short(&self.now))?;
        }
        for d in &self.differing_fields {
            let (r, n) = match (&d.recorded, &d.now) {
                // Two long texts (a prompt): the part around where they first differ.
                (serde_json::Value::String(a), serde_json::Value::String(b)) if a.len().max(b.len()) > 120 => around_difference(a, b),
                _ => (shown(&d.recorded), shown(&d.now)),
            };
            if r.len() + n.len() <= 80 && !r.contains('\n') && !n.contains('\n') {
                writeln!(f, "  {}: recorded {r}, now {n}", d.field)?;
                continue;
            }
            writeln!(f, "  field `{}` differs:", d.field)?;
            for (side, text) in [("recorded", r), ("now     ", n)] {
                let mut lines = text.lines();
                writeln!(f, "    {side}: {}", lines.next().unwrap_or(""))?;
                for l in lines {
                    writeln!(f, "              {l}")?;
                }
            }
        }
        Ok(())
    }
}

/// A value as a report shows it: text as it is (a prompt's lines keep their breaks), the
/// rest as JSON; either cut at 300 characters.
fn shown(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) if s.contains('\n') => cut(s),
        _ => short(v),
    }
}

/// Two texts shown from a little before their first difference: `…` stands for the
/// common beginning left out, and each side runs on for a while after it.
fn around_difference(a: &str, b: &str) -> (String, String) {
    let (ca, cb): (Vec<char>, Vec<char>) = (a.chars().collect(), b.chars().collect());
    let first = ca.iter().zip(&cb).position(|(x, y)| x != y).unwrap_or(ca.len().min(cb.len()));
    let from = first.saturating_sub(60);
    let snip = |c: &[char]| {
        let to = (first + 120).min(c.len());
        let body: String = c[from.min(c.len())..to].iter().collect();
        format!("{}{body}{}", if from > 0 { "…" } else { "" }, if to < c.len() { "…" } else { "" })
    };
    (format!("{:?}", snip(&ca)), format!("{:?}", snip(&cb)))
}

fn cut(s: &str) -> String {
    if s.chars().count() > 300 {
        format!("{}… ({} chars)", s.chars().take(300).collect::<String>(), s.len())
    } else {
        s.to_string()
    }
}

fn short(v: &serde_json::Value) -> String {
    let s = v.to_string();
    if s.chars().count() > 300 {
        format!("{}… ({} chars)", s.chars().take(300).collect::<String>(), s.len())
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn divergence_kinds_serialize_as_the_words_reports_always_used() {
        let words: Vec<String> = [
            DivergenceKind::Oracle(OracleKind::Vlm),
            DivergenceKind::Oracle(OracleKind::PointNav),
            DivergenceKind::Episode(EpisodeDivergence::Action),
            DivergenceKind::Episode(EpisodeDivergence::StateHash),
            DivergenceKind::Episode(EpisodeDivergence::Length),
        ]
        .iter()
        .map(|k| {
            let v = serde_json::to_value(k).unwrap();
            assert_eq!(serde_json::from_value::<DivergenceKind>(v.clone()).unwrap(), *k, "round trip");
            assert_eq!(v.as_str(), Some(k.as_str()), "serialized as its word");
            k.to_string()
        })
        .collect();
        assert_eq!(words, ["vlm", "pointnav", "action", "state_hash", "length"]);
    }

    #[test]
    fn a_long_text_is_shown_where_it_first_differs() {
        let base = "You are a robot in search of a couch. ".repeat(20);
        let changed = format!("{base}Think step by step. Go forward.");
        let (r, n) = around_difference(&format!("{base}Go forward."), &changed);
        assert!(r.starts_with("\"…") && r.contains("Go forward."), "{r}");
        assert!(n.contains("Think step by step"), "{n}");
        // The whole report names the field and shows the change, well inside 300 characters.
        let d = Divergence {
            episode: "e".into(),
            step: 3,
            kind: DivergenceKind::Oracle(OracleKind::Vlm),
            recorded: serde_json::Value::Null,
            now: serde_json::Value::Null,
            differing_fields: vec![FieldDiff {
                field: "prompt".into(),
                recorded: format!("{base}Go forward.").into(),
                now: changed.into(),
            }],
        };
        let text = d.to_string();
        assert!(text.contains("field `prompt` differs") && text.contains("Think step by step"), "{text}");
    }
}
