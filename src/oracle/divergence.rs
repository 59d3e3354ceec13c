//! Divergences: where a replay stopped following its trace, and why — owned by the
//! boundary, since every divergence is something that crossed it differently (a request
//! the trace does not hold, an action it did not execute, a step whose state differs).

use crate::oracle::OracleKind;
use serde::{Deserialize, Serialize};

/// What diverged. Serialized as one word (`vlm`, `detector`, `segmenter`, `pointnav`,
/// `action`, `state_hash`, `length`), as traces' reports always named it.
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
}

impl DivergenceKind {
    pub fn as_str(self) -> &'static str {
        match self {
            DivergenceKind::Oracle(k) => k.as_str(),
            DivergenceKind::Episode(EpisodeDivergence::Action) => "action",
            DivergenceKind::Episode(EpisodeDivergence::StateHash) => "state_hash",
            DivergenceKind::Episode(EpisodeDivergence::Length) => "length",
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
            writeln!(f, "  field `{}` differs:", d.field)?;
            writeln!(f, "    recorded: {}", short(&d.recorded))?;
            writeln!(f, "    now:      {}", short(&d.now))?;
        }
        Ok(())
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
}
