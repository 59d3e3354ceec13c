//! Runs that survive being killed: the journal keeps every finished episode, `--resume`
//! finishes the run, and its results are the bytes an uninterrupted run writes — after a
//! SIGKILL (nothing to clean up) and after a SIGTERM (no new episode is started).

use crate::common;

use std::path::Path;
use std::time::{Duration, Instant};

const ARGS: [&str; 12] =
    ["run", "--episodes", "builtin:12@3", "--policy", "full", "--resolution", "96x72", "--map-size", "400", "--threads", "1", "--seed"];

fn args(out: &Path) -> Vec<String> {
    let mut v: Vec<String> = ARGS.iter().map(|s| s.to_string()).collect();
    v.extend(["0".into(), "--out".into(), out.display().to_string()]);
    v
}

/// Starts the run and waits until its journal holds `n` finished episodes.
fn start_and_wait(out: &Path, n: usize) -> std::process::Child {
    let child = common::bin().args(args(out)).stderr(std::process::Stdio::null()).stdout(std::process::Stdio::null()).spawn().unwrap();
    let journal = Path::new(&format!("{}.journal", out.display())).to_path_buf();
    let t = Instant::now();
    while std::fs::read_to_string(&journal).map_or(0, |s| s.lines().count().saturating_sub(1)) < n {
        assert!(t.elapsed() < Duration::from_secs(60), "the journal never reached {n} episodes");
        std::thread::sleep(Duration::from_millis(5));
    }
    child
}

#[test]
fn a_killed_run_resumes_to_the_same_bytes() {
    let d = common::tmp("resume", "kill");
    let whole = d.join("whole.json");
    let o = common::bin().args(args(&whole)).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!Path::new(&format!("{}.journal", whole.display())).exists(), "a finished run leaves no journal");
    let want = std::fs::read(&whole).unwrap();

    // SIGKILL after 3 episodes: no results file, a journal.
    let cut = d.join("cut.json");
    let mut child = start_and_wait(&cut, 3);
    child.kill().unwrap();
    let _ = child.wait();
    assert!(!cut.exists(), "the killed run wrote no results");
    let o = common::bin().args(args(&cut)).arg("--resume").output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("resuming, ") && err.contains("of 12 episodes finished already"), "{err}");
    assert_eq!(std::fs::read(&cut).unwrap(), want, "resumed results differ from the uninterrupted run's");

    // SIGTERM: the run stops taking episodes, says so, and exits 130; --resume finishes.
    #[cfg(unix)]
    {
        let term = d.join("term.json");
        let child = start_and_wait(&term, 2);
        // SAFETY: signalling our own child process.
        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(130));
        assert!(!term.exists());
        let o = common::bin().args(args(&term)).arg("--resume").output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(std::fs::read(&term).unwrap(), want);
    }

    // Recording: an episode the journal holds keeps its complete trace; the one cut off
    // mid-episode is recorded again; every trace then replays, and the results match.
    let rec = d.join("rec");
    let recorded = d.join("recorded.json");
    let mut with_record = args(&recorded);
    with_record.extend(["--record".into(), rec.display().to_string()]);
    let mut child = common::bin().args(&with_record).stderr(std::process::Stdio::null()).spawn().unwrap();
    let journal = d.join("recorded.json.journal");
    let t = Instant::now();
    while std::fs::read_to_string(&journal).map_or(0, |s| s.lines().count().saturating_sub(1)) < 2 {
        assert!(t.elapsed() < Duration::from_secs(60));
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    let _ = child.wait();
    let o = common::bin().args(&with_record).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "without --resume the traces there are not replaced");
    let o = common::bin().args(&with_record).arg("--resume").output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read(&recorded).unwrap(), want);
    let o = common::run(&["replay", rec.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stdout));
    assert_eq!(std::fs::read_dir(&rec).unwrap().count(), 12);

    // A journal of another run is refused, by name.
    let other = d.join("other.json");
    let mut child = start_and_wait(&other, 1);
    child.kill().unwrap();
    let _ = child.wait();
    let mut changed = args(&other);
    changed[11] = "--max-steps".into();
    changed[12] = "200".into();
    let o = common::bin().args(&changed).arg("--resume").output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("belongs to another run (the configuration differs: config.max_steps is 500 in the journal, 200 in this run)"),
        "{err}"
    );
}

#[test]
fn a_shard_never_resumes_from_another_shards_journal_nor_merges_with_its_episodes() {
    // Found by a hostile user: shard 1 --resume with shard 0's --out took shard 0's
    // journaled episodes as its own, and `eval merge` then counted them twice, exit 0.
    let d = common::tmp("resume", "shards");
    let shard = |out: &Path, s: &str| {
        let mut v = args(out);
        v[2] = "builtin:12@7".into();
        v[4] = "fbe".into();
        v.extend(["--shard".into(), s.into()]);
        v
    };
    let out = d.join("s.json");
    let mut child =
        common::bin().args(shard(&out, "0/2")).stderr(std::process::Stdio::null()).stdout(std::process::Stdio::null()).spawn().unwrap();
    let journal = d.join("s.json.journal");
    let t = Instant::now();
    while std::fs::read_to_string(&journal).map_or(0, |s| s.lines().count().saturating_sub(1)) < 3 {
        assert!(t.elapsed() < Duration::from_secs(60), "the journal never reached 3 episodes");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    let _ = child.wait();
    let o = common::bin().args(shard(&out, "1/2")).arg("--resume").output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("s.json.journal belongs to another run (the shard differs: the journal's is 0/2, this run's 1/2)"), "{err}");
    assert!(!out.exists(), "nothing was written");
    // The journal of shard 0 is still there, and resumes shard 0.
    let o = common::bin().args(shard(&out, "0/2")).arg("--resume").output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s0: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let ids: Vec<&str> = s0["results"]["episodes"].as_array().unwrap().iter().map(|e| e["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["builtin-7-0000", "builtin-7-0002", "builtin-7-0004", "builtin-7-0006", "builtin-7-0008", "builtin-7-0010"]);
}

#[test]
fn a_run_of_two_policies_killed_during_the_first_resumes_both_to_the_same_bytes() {
    let d = common::tmp("resume", "policies");
    let two = |out: &Path| {
        let mut v = args(out);
        v[4] = "full,fbe".into();
        v
    };
    let o = common::bin().args(two(&d.join("whole.json"))).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cut = d.join("cut.json");
    let mut child = common::bin().args(two(&cut)).stderr(std::process::Stdio::null()).stdout(std::process::Stdio::null()).spawn().unwrap();
    let journal = d.join("cut.full.json.journal");
    let t = Instant::now();
    while std::fs::read_to_string(&journal).map_or(0, |s| s.lines().count().saturating_sub(1)) < 2 {
        assert!(t.elapsed() < Duration::from_secs(60), "the first policy's journal never reached 2 episodes");
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    let _ = child.wait();
    assert!(!d.join("cut.fbe.json.journal").exists(), "killed before the second policy started");
    let o = common::bin().args(two(&cut)).arg("--resume").output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("full: resuming, ") && err.contains("fbe: resuming, not started before"), "{err}");
    for p in ["full", "fbe"] {
        assert_eq!(
            std::fs::read(d.join(format!("cut.{p}.json"))).unwrap(),
            std::fs::read(d.join(format!("whole.{p}.json"))).unwrap(),
            "{p}: resumed results differ from the uninterrupted run's"
        );
    }
    // With no journal of any policy, --resume is refused.
    let o = common::bin().args(two(&d.join("never.json"))).arg("--resume").output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--resume: no journal at"));
}
