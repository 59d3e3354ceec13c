//! Results files, both directions: what `run --out` and `eval merge` write, and what
//! `eval table`, `eval plot`, `eval merge` and `report` read back. One place owns the
//! format, so a file histnav writes is a file every verb reads.
//!
//! A results file is a [`RunResults`] (or, from `run --shard I/N`, a [`ShardResults`]
//! wrapping one), sealed ([`crate::eval::sealed`]): its checksum is checked on every read,
//! so an edited or damaged file is refused by name instead of read as numbers. Reads are
//! bounded ([`MAX_RESULTS_FILE_BYTES`], an option raises it) and take only regular files
//! (a FIFO or `/dev/zero` is refused before it is opened).

use crate::eval::fingerprint::RunIdentity;
use crate::eval::results::RunResults;
use crate::eval::sealed::{self, SealError};
use crate::eval::shard_results::ShardResults;
use std::path::Path;

/// Results files larger than this are refused by default (a 10 000-episode run writes
/// about 15 MB; `--max-results-file-bytes` sets another cap).
pub const MAX_RESULTS_FILE_BYTES: u64 = 256 << 20;

/// What a results file holds.
#[derive(Debug, Clone, PartialEq)]
pub enum ResultsFile {
    /// A whole run's results.
    Run(RunResults),
    /// One shard's (`run --shard I/N`).
    Shard(ShardResults),
}

impl ResultsFile {
    /// The run's results (a shard's own episodes, for a shard file).
    pub fn results(&self) -> &RunResults {
        match self {
            ResultsFile::Run(r) => r,
            ResultsFile::Shard(s) => &s.results,
        }
    }
    /// What a run writes for `results`: a shard's wrapped with where its episodes belong
    /// (so `eval merge` can join them), a whole run's as they are.
    pub fn of_run(identity: &RunIdentity, results: RunResults) -> ResultsFile {
        match identity.shard {
            None => ResultsFile::Run(results),
            Some(_) => ResultsFile::Shard(ShardResults::new(identity, results).expect("a shard's identity wraps its results")),
        }
    }
    pub fn into_results(self) -> RunResults {
        match self {
            ResultsFile::Run(r) => r,
            ResultsFile::Shard(s) => s.results,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ResultsFileError {
    #[error("cannot read results file {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("{path} is not a results file of `histnav run`: {reason}")]
    NotResults { path: String, reason: String },
    #[error("results file {path}: {source}")]
    Seal { path: String, source: SealError },
    #[error("cannot write {path}: {source}")]
    Write { path: String, source: std::io::Error },
}

/// Reads and checks a results file: sealed, and a run's or a shard's results.
pub fn read(path: &Path, cap: u64) -> Result<ResultsFile, ResultsFileError> {
    let shown = path.display().to_string();
    let text = crate::eval::episodes::read_capped(path, cap, "--max-results-file-bytes")
        .map_err(|source| ResultsFileError::Read { path: shown.clone(), source })?;
    let value = sealed::open(&text).map_err(|source| match source {
        SealError::NotJson(_) | SealError::NotAnObject => ResultsFileError::NotResults { path: shown.clone(), reason: source.to_string() },
        source => ResultsFileError::Seal { path: shown.clone(), source },
    })?;
    let not = |e: serde_json::Error| ResultsFileError::NotResults { path: shown.clone(), reason: e.to_string() };
    let file = if value.get("shard").is_some() {
        ResultsFile::Shard(serde_json::from_value(value).map_err(not)?)
    } else {
        ResultsFile::Run(serde_json::from_value(value).map_err(not)?)
    };
    // Ids become file names (pictures, traces): one that could leave a directory is no
    // id histnav wrote.
    for e in &file.results().episodes {
        if let Some(why) = crate::eval::episodes::id_problem(&e.id) {
            return Err(ResultsFileError::NotResults { path: shown, reason: format!("episode id {:?}: {why}", e.id) });
        }
    }
    Ok(file)
}

/// The sealed text of a results file.
pub fn to_text(file: &ResultsFile) -> Result<String, serde_json::Error> {
    match file {
        ResultsFile::Run(r) => sealed::seal(r),
        ResultsFile::Shard(s) => sealed::seal(s),
    }
}

/// Writes a results file (whole: to a temporary file beside it, then renamed, so a file
/// that is there is never half a file).
pub fn write(path: &Path, file: &ResultsFile) -> Result<(), ResultsFileError> {
    let shown = path.display().to_string();
    let text = to_text(file).map_err(|e| ResultsFileError::Write { path: shown.clone(), source: std::io::Error::other(e) })?;
    write_whole(path, text.as_bytes()).map_err(|source| ResultsFileError::Write { path: shown, source })
}

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename.
pub fn write_whole(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let name = path.file_name().ok_or_else(|| std::io::Error::new(std::io::ErrorKind::InvalidInput, "no file name"))?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".{}.tmp", std::process::id()));
    let tmp = path.with_file_name(tmp_name);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_data()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// A path as the file system resolves it, whether or not the file is there yet (its
/// directory resolved, its name kept): how an output is compared with the inputs it must
/// not replace.
pub fn resolved(path: &Path) -> Option<std::path::PathBuf> {
    if let Ok(p) = std::fs::canonicalize(path) {
        return Some(p);
    }
    let name = path.file_name()?;
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::canonicalize(dir).ok().map(|d| d.join(name))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::metrics::summarize;

    fn results() -> RunResults {
        let cfg = crate::eval::config::RunConfig::new(crate::core::agent::Policy::Fbe, Default::default(), &Default::default(), 0);
        RunResults { fingerprint: Some("f".repeat(64)), summary: summarize(&[]), episodes: vec![], config: cfg, episode_set: "s".into() }
    }

    #[test]
    fn a_written_results_file_reads_back_and_an_edited_one_is_refused() {
        let d = std::env::temp_dir().join(format!("histnav-results-file-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("r.json");
        write(&p, &ResultsFile::Run(results())).unwrap();
        assert_eq!(read(&p, 1 << 20).unwrap(), ResultsFile::Run(results()));
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::write(&p, text.replace("\"seed\": 0", "\"seed\": 1")).unwrap();
        let e = read(&p, 1 << 20).unwrap_err().to_string();
        assert!(e.contains("r.json") && e.contains("checksum does not match"), "{e}");
        assert!(read(&p, 10).unwrap_err().to_string().contains("--max-results-file-bytes"));
        assert!(read(&d, 1 << 20).unwrap_err().to_string().contains("not a regular file"));
        assert!(read(Path::new("/dev/zero"), 1 << 20).unwrap_err().to_string().contains("not a regular file"));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_results_file_whose_ids_could_leave_a_directory_is_refused() {
        // Was: `report --pictures` copied `../../payload.<policy>.png` from outside its folder.
        let d = std::env::temp_dir().join(format!("histnav-results-ids-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let spec = crate::eval::episodes::generate(1, 7).episodes.remove(0);
        let mut e = crate::eval::results::EpisodeResult::env_failure(&spec, crate::core::agent::Policy::Fbe, "x".into());
        e.id = "../../payload".into();
        let mut r = results();
        r.episodes.push(e);
        let p = d.join("r.json");
        write(&p, &ResultsFile::Run(r)).unwrap();
        let err = read(&p, 1 << 20).unwrap_err().to_string();
        assert!(err.contains("episode id \"../../payload\"") && err.contains("r.json"), "{err}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
