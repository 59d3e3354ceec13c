//! "The same command with today's code": a trace's configuration rebuilt from the options
//! it was recorded with over today's defaults, and today's prompts — and what differs
//! from what the trace recorded, field by field and line by line.

use crate::core::prompt::{Prompts, Template};
use crate::eval::config::RunConfig;
use crate::oracle::{Divergence, DivergenceKind, EpisodeDivergence, FieldDiff};
use crate::run::Trace;
use serde_json::Value;
use std::sync::Arc;

/// What a replay checks a trace against.
#[derive(Debug, Clone)]
pub struct Basis {
    pub cfg: RunConfig,
    pub prompts: Arc<Prompts>,
    /// Why this is not today's rebuild (a trace recorded without its options), if so.
    pub note: Option<String>,
}

/// Which configuration and prompts a replay uses.
#[derive(Debug, Clone, Default)]
pub enum Replaying {
    /// Today's: the recorded options over today's defaults, with `prompts` (`--prompts
    /// DIR`), else the recorded `--prompts DIR` read again, else the prompts the binary
    /// carries. The default.
    #[default]
    Today,
    /// `--prompts DIR` read now, otherwise as `Today`.
    TodayWith(Arc<Prompts>),
    /// `--as-recorded`: the trace's own configuration and prompts (auditing an old trace),
    /// or these prompts.
    AsRecorded(Option<Arc<Prompts>>),
}

impl Replaying {
    /// The configuration and prompts to check `t` against.
    pub fn basis(&self, t: &Trace) -> Basis {
        let recorded = || Arc::new(t.header.prompts.clone());
        let today_prompts = |given: Option<&Arc<Prompts>>| -> (Arc<Prompts>, Option<String>) {
            if let Some(p) = given {
                return (p.clone(), None);
            }
            match t.header.options.as_ref().and_then(|o| o.prompts_dir.as_deref()) {
                None => (Arc::new(Prompts::default()), None),
                Some(dir) => match crate::run::prompts::load(std::path::Path::new(dir)) {
                    Ok(p) => (Arc::new(p), None),
                    Err(e) => (
                        recorded(),
                        Some(format!("recorded with --prompts {dir}, which cannot be read now ({e}): its recorded templates are used")),
                    ),
                },
            }
        };
        match self {
            Replaying::AsRecorded(p) => {
                Basis { cfg: t.header.config.clone(), prompts: p.clone().unwrap_or_else(recorded), note: Some("as recorded".into()) }
            }
            Replaying::Today | Replaying::TodayWith(_) => {
                let given = match self {
                    Replaying::TodayWith(p) => Some(p),
                    _ => None,
                };
                let Some(options) = &t.header.options else {
                    let prompts = given.cloned().unwrap_or_else(recorded);
                    let note = "recorded before traces kept their options: replayed with its recorded configuration".to_string();
                    return Basis { cfg: t.header.config.clone(), prompts, note: Some(note) };
                };
                let (prompts, note) = today_prompts(given);
                Basis { cfg: options.config(t.header.config.agent.policy, &prompts), prompts, note }
            }
        }
    }
}

/// What differs between the recorded configuration and prompts and `basis`: a
/// divergence at step 0 naming every changed configuration field
/// (`config.agent.value_map.lambda: recorded 0.2, now 0.25`) and, for a changed prompt,
/// its first differing line with context. None when nothing does.
pub fn changes(t: &Trace, basis: &Basis) -> Option<Box<Divergence>> {
    let id = t.header.episode.id.clone();
    let mut fields = Vec::new();
    let (rec, now) =
        (serde_json::to_value(&t.header.config).unwrap_or(Value::Null), serde_json::to_value(&basis.cfg).unwrap_or(Value::Null));
    crate::oracle::key::leaf_diff("config", &rec, &now, &mut fields);
    // The templates' hashes follow the templates, which are compared line by line below.
    fields.retain(|f| !f.field.starts_with("config.prompt_sha256"));
    let kind = if !fields.is_empty() { EpisodeDivergence::Config } else { EpisodeDivergence::Prompt };
    // Only the templates this trace's policy renders: an fbe trace asks no VLM, a vlfm
    // trace only the similarity question (an edit elsewhere changes nothing it does).
    let used = t.header.config.agent.policy.templates();
    for (a, b) in t.header.prompts.all().into_iter().zip(basis.prompts.all()) {
        if a.text != b.text && used.contains(&a.name.as_str()) {
            fields.push(prompt_diff(a, b));
        }
    }
    if fields.is_empty() {
        return None;
    }
    Some(Box::new(Divergence {
        episode: id,
        step: 0,
        kind: DivergenceKind::Episode(kind),
        recorded: Value::from("the configuration and prompts the trace was recorded with"),
        now: Value::from("today's, from the recorded options over today's defaults"),
        differing_fields: fields,
    }))
}

/// A changed template: its first differing line, with a line of context either side.
fn prompt_diff(a: &Template, b: &Template) -> FieldDiff {
    let (la, lb): (Vec<&str>, Vec<&str>) = (a.text.lines().collect(), b.text.lines().collect());
    let first = (0..la.len().max(lb.len())).find(|&i| la.get(i) != lb.get(i)).unwrap_or(0);
    let context = |lines: &[&str]| {
        let from = first.saturating_sub(1);
        let to = (first + 2).min(lines.len());
        let shown: Vec<String> = (from..to).map(|i| format!("{}{}: {}", if i == first { "> " } else { "  " }, i + 1, lines[i])).collect();
        if shown.is_empty() {
            Value::from(format!("(no line {})", first + 1))
        } else {
            Value::from(shown.join("\n"))
        }
    };
    FieldDiff { field: format!("prompts/{}.txt, line {}", a.name, first + 1), recorded: context(&la), now: context(&lb) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_changed_prompt_names_its_first_differing_line() {
        let a = Template::new("action_scores", "one\ntwo\nthree\nfour\n");
        let b = Template::new("action_scores", "one\ntwo\nTHREE\nfour\n");
        let d = prompt_diff(&a, &b);
        assert_eq!(d.field, "prompts/action_scores.txt, line 3");
        assert_eq!(d.recorded, Value::from("  2: two\n> 3: three\n  4: four"));
        assert_eq!(d.now, Value::from("  2: two\n> 3: THREE\n  4: four"));
    }
}
