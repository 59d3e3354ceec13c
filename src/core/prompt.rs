//! Prompt templates and their rendering, on the agent's side of the boundary: plain text
//! in `prompts/`, embedded in the binary as defaults and overridable with `--prompts DIR`
//! (read by [`crate::run::prompts`]; the core reads no file). A template's sha256 (of its exact bytes) is part of
//! every request made with it, so editing a prompt changes every request key.
//!
//! Syntax: `{target}` is the target's prompt name (the paper's "couch" for `sofa`),
//! `{history}` the last N actions, oldest first, comma separated. Lines between `{#history}`
//! and `{/history}` are kept only when the policy uses history (the `no-history` ablation
//! drops them). Nothing else is special.

use crate::core::history::ActionHistory;
use crate::math::sha256_hex;
use crate::task::Category;
use serde::{Deserialize, Serialize};

pub const ACTION_SCORES_DEFAULT: &str = include_str!("../../prompts/action_scores.txt");
pub const VERIFY_DEFAULT: &str = include_str!("../../prompts/verify.txt");
pub const SIMILARITY_DEFAULT: &str = include_str!("../../prompts/similarity.txt");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Template {
    pub name: String,
    pub text: String,
    pub sha256: String,
}

impl Template {
    pub fn new(name: &str, text: &str) -> Self {
        Template { name: name.into(), text: text.into(), sha256: sha256_hex(text.as_bytes()) }
    }

    /// Renders the template. `history = None` drops the `{#history}` block.
    pub fn render(&self, target: Category, history: Option<&str>) -> String {
        let mut out = String::with_capacity(self.text.len() + 64);
        let mut in_block = false;
        for line in self.text.split_inclusive('\n') {
            let t = line.trim();
            if t == "{#history}" {
                in_block = true;
                continue;
            }
            if t == "{/history}" {
                in_block = false;
                continue;
            }
            if in_block && history.is_none() {
                continue;
            }
            out.push_str(line);
        }
        out.replace("{target}", target.prompt_name()).replace("{history}", history.unwrap_or(""))
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Prompts {
    pub action_scores: Template,
    pub verify: Template,
    /// The `vlfm` baseline's one question per frame: how well VLFM's caption ("Seems like
    /// there is a {target} ahead.") describes the view (absent in older traces).
    #[serde(default = "default_similarity")]
    pub similarity: Template,
}

fn default_similarity() -> Template {
    Template::new("similarity", SIMILARITY_DEFAULT)
}

impl Default for Prompts {
    fn default() -> Self {
        Prompts {
            action_scores: Template::new("action_scores", ACTION_SCORES_DEFAULT),
            verify: Template::new("verify", VERIFY_DEFAULT),
            similarity: default_similarity(),
        }
    }
}

impl Prompts {
    /// The templates, in the order traces attach them.
    pub fn all(&self) -> [&Template; 3] {
        [&self.action_scores, &self.verify, &self.similarity]
    }

    pub fn render_action_scores(&self, target: Category, history: Option<(&ActionHistory, usize)>) -> String {
        let h = history.map(|(h, n)| h.render(n));
        self.action_scores.render(target, h.as_deref())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::action::Action;

    #[test]
    fn the_history_block_renders_or_drops_whole_whatever_the_templates_say() {
        // The shipped templates' wording is a golden snapshot (golden/prompts, reviewed
        // like any other); this pins only the rendering rules, on a template of its own.
        let t = Template::new("t", "Find a {target}.\n{#history}\nYou did: {history}\n{/history}\nThen act.\n");
        assert_eq!(t.render(Category::Sofa, Some("a, b")), "Find a couch.\nYou did: a, b\nThen act.\n");
        assert_eq!(t.render(Category::Sofa, None), "Find a couch.\nThen act.\n");
        let p = Prompts::default();
        let mut h = ActionHistory::default();
        h.push(Action::TurnLeft, false);
        h.push(Action::MoveForward, true);
        let with = p.render_action_scores(Category::Sofa, Some((&h, 10)));
        let without = p.render_action_scores(Category::Sofa, None);
        assert!(with.contains("turn_left, move_forward") && !without.contains("turn_left"));
        assert!(!with.contains('{') && !without.contains('{'), "every placeholder is filled");
    }
}
