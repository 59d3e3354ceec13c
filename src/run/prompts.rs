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
