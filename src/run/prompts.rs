//! Prompt templates read from a directory (`--prompts DIR`): the file-reading half of
//! [`crate::core::prompt`], which renders them.

use crate::core::prompt::{Prompts, Template};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum PromptError {
    #[error("cannot read prompt template {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("prompt directory {0} holds none of action_scores.txt, verify.txt, similarity.txt")]
    Empty(String),
}

/// A template larger than this is refused by default (ours are about 1 KB; every request
/// carries one; `--max-template-bytes` sets another cap).
pub const MAX_TEMPLATE_BYTES: u64 = 64 << 10;

/// Loads `action_scores.txt`, `verify.txt` and `similarity.txt` from `dir`; a missing file
/// keeps the embedded default.
pub fn load(dir: &Path) -> Result<Prompts, PromptError> {
    load_capped(dir, MAX_TEMPLATE_BYTES)
}

/// [`load`] with templates of at most `cap` bytes each.
pub fn load_capped(dir: &Path, cap: u64) -> Result<Prompts, PromptError> {
    let mut p = Prompts::default();
    let mut found = false;
    for (name, slot) in [("action_scores", &mut p.action_scores), ("verify", &mut p.verify), ("similarity", &mut p.similarity)] {
        let path = dir.join(format!("{name}.txt"));
        match crate::eval::episodes::read_capped(&path, cap, "--max-template-bytes") {
            Ok(text) => {
                *slot = Template::new(name, &text);
                found = true;
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => return Err(PromptError::Read { path: path.display().to_string(), source }),
        }
    }
    if !found {
        return Err(PromptError::Empty(dir.display().to_string()));
    }
    Ok(p)
}

/// Where an edited copy of the built-in templates would be: `prompts/` in the working
/// directory, and the `prompts/` of the source tree this binary was built from.
fn edited_copies() -> Vec<std::path::PathBuf> {
    let mut dirs = vec![std::path::PathBuf::from("prompts"), Path::new(env!("CARGO_MANIFEST_DIR")).join("prompts")];
    let mut seen = std::collections::BTreeSet::new();
    dirs.retain(|d| std::fs::canonicalize(d).is_ok_and(|c| seen.insert(c)));
    dirs
}

/// When templates histnav did not load (no `--prompts`) sit in a `prompts/` folder that
/// differs from the copy built into this binary — an edit a rebuild has not taken in —
/// the warning to print: which files, and the two ways to use them. A run or replay with
/// the built-in copy while the edit sits there would otherwise say "reproduced" about
/// prompts nobody is looking at.
pub fn unbuilt_edits() -> Option<String> {
    let builtin = Prompts::default();
    let mut changed = Vec::new();
    for dir in edited_copies() {
        for t in builtin.all() {
            let path = dir.join(format!("{}.txt", t.name));
            if let Ok(text) = crate::eval::episodes::read_capped(&path, MAX_TEMPLATE_BYTES, "--max-template-bytes") {
                if text != t.text {
                    changed.push(path.display().to_string());
                }
            }
        }
    }
    let first = changed.first()?.clone();
    let dir = Path::new(&first).parent().map(|p| p.display().to_string()).unwrap_or_else(|| "prompts".into());
    Some(format!(
        "WARNING: {} differ{} from the prompt templates built into this histnav, which this command uses: rebuild (cargo build, or cargo install --locked --path .) to use the edit, or pass --prompts {dir}",
        changed.join(", "),
        if changed.len() == 1 { "s" } else { "" }
    ))
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_shipped_templates_are_the_built_in_ones() {
        // The source tree's prompts/ is what was built in: no warning from a clean tree.
        assert_eq!(super::unbuilt_edits(), None);
    }
}
