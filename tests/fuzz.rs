//! A fuzz harness on stable Rust (proptest, bounded for CI time): the reply parser, the
//! action-history checker, the episode-file parser and the trace reader take arbitrary
//! and mutated input without panicking, and without allocating beyond a bound per case
//! (a counting allocator measures each case's peak of live heap bytes above where it
//! started). Each property runs a fixed number of cases (printed, with the largest peak
//! seen), from a fixed seed so a failure reproduces.

use histnav::core::history::{check, ActionRecord, ActionRecordInput};
use histnav::eval::episodes::EpisodeSet;
use histnav::oracle::vlm::parse::{parse_scores, parse_verify};
use histnav::run::Meta;
use histnav::task::Action;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Live heap bytes and their peak, over every thread (the trace reader unpacks chunks on
/// rayon's threads): the tests take turns, whole ([`turn`]: their setup allocates too), so
/// a property's peak is its own.
struct Peak;
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);
static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Held for a whole test, from its first line.
fn turn() -> std::sync::MutexGuard<'static, ()> {
    TURN.lock().unwrap_or_else(|e| e.into_inner())
}

fn grew(n: usize) {
    let live = LIVE.fetch_add(n, Ordering::Relaxed) + n;
    PEAK.fetch_max(live, Ordering::Relaxed);
}

// SAFETY: forwards every call to the system allocator; only counts bytes.
unsafe impl GlobalAlloc for Peak {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        grew(l.size());
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        grew(l.size());
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if n >= l.size() {
            grew(n - l.size());
        } else {
            LIVE.fetch_sub(l.size() - n, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size(), Ordering::Relaxed);
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Peak = Peak;

/// `f`'s peak of live heap bytes above what was live when it started.
fn peak_of<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = LIVE.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let out = f();
    (out, PEAK.load(Ordering::Relaxed).saturating_sub(base))
}

fn runner(cases: u32) -> TestRunner {
    let config = Config { cases, failure_persistence: None, ..Config::default() };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]))
}

/// Runs `cases` cases of `strategy` through `test`, each allowed at most `bound(case)`
/// heap bytes above where it started, and says how many ran and the largest peak.
fn fuzz<S: Strategy>(
    name: &str,
    cases: u32,
    strategy: S,
    bound: impl Fn(&S::Value) -> usize,
    test: impl Fn(S::Value) -> Result<(), TestCaseError>,
) where
    S::Value: std::fmt::Debug + Clone,
{
    let most = std::cell::Cell::new(0usize);
    let mut r = runner(cases);
    r.run(&strategy, |v| {
        let limit = bound(&v);
        let (out, peak) = peak_of(|| test(v));
        most.set(most.get().max(peak));
        out?;
        prop_assert!(peak <= limit, "{name}: a case took {peak} heap bytes at its peak, over its bound of {limit}");
        Ok(())
    })
    .unwrap_or_else(|e| panic!("{name}: {e}"));
    eprintln!("fuzz {name}: {cases} cases, no panic, largest heap peak {} KiB", most.get() >> 10);
}

/// Replies built from the words and numbers a VLM writes, shuffled, and raw noise.
fn reply() -> impl Strategy<Value = String> {
    let word = prop_oneof![
        Just("Go forward".to_string()),
        Just("Turn left".to_string()),
        Just("Turn right".to_string()),
        Just("Go backward".to_string()),
        Just("yes".to_string()),
        Just("No".to_string()),
        Just("[Score]".to_string()),
        Just(":".to_string()),
        Just("\n".to_string()),
        Just("%".to_string()),
        Just("/10".to_string()),
        Just("**".to_string()),
        any::<f64>().prop_map(|x| x.to_string()),
        any::<i64>().prop_map(|x| x.to_string()),
        "\\PC{0,12}",
    ];
    prop_oneof![proptest::collection::vec(word, 0..40).prop_map(|w| w.join(" ")), any::<String>(), "\\PC{0,4000}"]
}

#[test]
fn the_reply_parser_takes_any_text() {
    let _turn = turn();
    // A reply is capped at the HTTP boundary (1 MiB by default); parsing one may take 1 MiB
    // plus 64 bytes per byte of reply.
    fuzz(
        "reply parser",
        3000,
        reply(),
        |t| (1 << 20) + 64 * t.len(),
        |text| {
            let s = parse_scores(&text);
            for v in [s.scores.go_forward, s.scores.go_backward, s.scores.turn_left, s.scores.turn_right].into_iter().flatten() {
                prop_assert!((0.0..=1.0).contains(&v), "score {v} from {text:?}");
            }
            let _ = parse_verify(&text);
            Ok(())
        },
    );
}

#[test]
fn the_history_checker_takes_any_history_and_any_json() {
    let _turn = turn();
    let action = prop_oneof![Just(Action::MoveForward), Just(Action::TurnLeft), Just(Action::TurnRight), Just(Action::Stop)];
    let record = (action, any::<bool>()).prop_map(|(action, collided)| ActionRecord { action, collided });
    fuzz(
        "history check",
        3000,
        proptest::collection::vec(record, 0..60),
        |h| (256 << 10) + 64 * h.len(),
        |h| {
            let c = check(&h);
            // The fallback is a successful forward move of the history, or none.
            prop_assert!(c.fallback.is_none() || h.iter().any(|r| r.action == Action::MoveForward && !r.collided));
            Ok(())
        },
    );
    fuzz(
        "history JSON",
        2000,
        "\\PC{0,200}",
        |t| (256 << 10) + 64 * t.len(),
        |text| {
            let _ = serde_json::from_str::<Vec<ActionRecordInput>>(&text);
            Ok(())
        },
    );
}

#[test]
fn the_episode_file_parser_takes_any_bytes() {
    let _turn = turn();
    let d = common::tmp("fuzz", "episodes");
    let valid = serde_json::to_vec(&histnav::eval::episodes::generate(2, 3)).unwrap();
    let f = d.join("set.json");
    let mutated = (proptest::collection::vec((0..valid.len(), any::<u8>()), 1..8), 0..=valid.len());
    // An episode file is capped (64 MiB by default); checking one builds each episode's
    // house: 8 MiB plus 64 bytes per byte of file.
    let file_bound = |len: usize| (8 << 20) + 64 * len;
    fuzz(
        "episode file (mutated)",
        300,
        mutated,
        |_| file_bound(valid.len()),
        |(flips, cut)| {
            let mut b = valid.clone();
            for (at, v) in flips {
                b[at] = v;
            }
            b.truncate(cut);
            std::fs::write(&f, &b).unwrap();
            let _ = EpisodeSet::from_arg(f.to_str().unwrap());
            Ok(())
        },
    );
    fuzz(
        "episode file (noise)",
        300,
        proptest::collection::vec(any::<u8>(), 0..600),
        |b| file_bound(b.len()),
        |b| {
            std::fs::write(&f, &b).unwrap();
            let _ = EpisodeSet::from_arg(f.to_str().unwrap());
            Ok(())
        },
    );
}

#[test]
fn the_trace_reader_takes_any_bytes_and_any_damage() {
    let _turn = turn();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("traces/builtin-2024-0019.fbe.mcap");
    let valid = std::fs::read(&path).unwrap();
    let n = valid.len();
    // Where each chunk's stated unpacked size lies (after the record's opcode and length,
    // and the chunk's start and end times), and what the chunks really unpack to.
    let (mut size_fields, mut unpacked) = (Vec::new(), 0usize);
    for r in histnav::trace::chunks::Records::file(&valid).unwrap() {
        let r = r.unwrap();
        if r.op == mcap::records::op::CHUNK {
            let c = histnav::trace::chunks::Chunk::parse(r).unwrap();
            size_fields.push(r.offset + 1 + 8 + 16);
            unpacked += c.header.uncompressed_size as usize;
        }
    }
    // What a read may hold: the file twice (the case's copy and the read's), everything
    // unpacked twice (kept frames, a recovery's copy), and 32 MiB for the buffers in flight.
    let bound = 2 * n + 2 * unpacked + (32 << 20);
    eprintln!("trace {n} bytes, {} chunks unpacking to {unpacked} bytes: heap bound per case {} KiB", size_fields.len(), bound >> 10);
    let damage = (proptest::collection::vec((0..n, any::<u8>()), 0..6), 0..=n, any::<bool>());
    let d = common::tmp("fuzz", "trace");
    let copy = d.join("recovered.mcap");
    // A damaged size field asks for up to 1 GiB: the reader may believe it only as far as
    // the compressed bytes can hold.
    let sizes = (0..size_fields.len(), prop_oneof![0u64..(1 << 30), (1u64 << 30) - (1 << 20)..=(1 << 30)]);
    fuzz(
        "trace reader (a chunk's stated size damaged)",
        60,
        sizes,
        |_| bound,
        |(chunk, size)| {
            let mut b = valid.clone();
            let at = size_fields[chunk];
            b[at..at + 8].copy_from_slice(&size.to_le_bytes());
            if let Ok(t) = histnav::trace::reader::parse_trace_with::<Meta>("sized.mcap", b, histnav::trace::reader::ReadOptions::salvage())
            {
                let _ = histnav::trace::inspect::recover(&t, &copy);
            }
            Ok(())
        },
    );
    fuzz(
        "trace reader (mutated shipped trace)",
        250,
        damage,
        |_| bound,
        |(flips, cut, replay)| {
            let mut b = valid.clone();
            for (at, v) in flips {
                b[at] = v;
            }
            b.truncate(cut);
            if let Ok(t) = histnav::trace::reader::parse_trace::<Meta>("fuzzed.mcap", b.clone()) {
                let _ = histnav::trace::inspect::report(&t);
                if replay && t.is_complete() {
                    let _ = histnav::run::replay::replay_trace(&t, None);
                }
            }
            // A recovery reads on past damage and writes what it can.
            if let Ok(t) =
                histnav::trace::reader::parse_trace_with::<Meta>("fuzzed.mcap", b, histnav::trace::reader::ReadOptions::salvage())
            {
                let _ = histnav::trace::inspect::recover(&t, &copy);
            }
            Ok(())
        },
    );
    fuzz(
        "trace reader (noise after the magic)",
        500,
        proptest::collection::vec(any::<u8>(), 0..2000),
        |v| (1 << 20) + 64 * v.len(),
        |noise| {
            let mut b = mcap::MAGIC.to_vec();
            b.extend(noise);
            let _ = histnav::trace::reader::parse_trace::<Meta>("noise.mcap", b);
            Ok(())
        },
    );
}

/// A run whose results are made up (the journal and the merge check the files, not the
/// agent): `n` episodes of builtin:n@7, each result's numbers distinct per position.
struct MadeUpRun {
    cfg: histnav::eval::config::RunConfig,
    set: EpisodeSet,
    results: Vec<histnav::eval::results::EpisodeResult>,
}

fn made_up_run(n: usize, seed: u64) -> MadeUpRun {
    use histnav::core::agent::Policy;
    let cfg = histnav::eval::config::RunConfig::new(Policy::Fbe, Default::default(), &Default::default(), seed);
    let set = histnav::eval::episodes::generate(n, 7);
    let results = set
        .episodes
        .iter()
        .enumerate()
        .map(|(i, spec)| {
            let mut r = histnav::eval::results::EpisodeResult::env_failure(spec, Policy::Fbe, String::new());
            r.env_error = None;
            r.failure_cause = None;
            r.success = i % 2 == 0;
            r.called_stop = r.success;
            r.spl = 1.0 / (i as f64 + 3.0) + seed as f64 * 1e-3;
            r.soft_spl = r.spl.sqrt();
            r.steps = 40 + 7 * i as u32;
            r.path_length = 0.25 * r.steps as f64;
            r.final_hash = format!("{:064x}", i * 977 + seed as usize);
            r
        })
        .collect();
    MadeUpRun { cfg, set, results }
}

/// One random change of a text's bytes or lines.
#[derive(Debug, Clone)]
enum Mutation {
    FlipBit(usize, u8),
    SwapLines(usize, usize),
    DropLine(usize),
    RepeatLine(usize),
    /// A line of another run's file appended (that run: another seed).
    ForeignLine(usize),
    /// A number in the text replaced by another.
    EditNumber(usize, u32),
    /// `true` ↔ `false` at the k-th occurrence.
    Toggle(usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(a, b)| Mutation::FlipBit(a, b)),
        (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::SwapLines(a, b)),
        any::<usize>().prop_map(Mutation::DropLine),
        any::<usize>().prop_map(Mutation::RepeatLine),
        any::<usize>().prop_map(Mutation::ForeignLine),
        (any::<usize>(), 0u32..10).prop_map(|(a, d)| Mutation::EditNumber(a, d)),
        any::<usize>().prop_map(Mutation::Toggle),
    ]
}

fn mutate(text: &str, foreign: &str, m: &Mutation) -> Vec<u8> {
    let lines: Vec<&str> = text.split_inclusive('\n').collect();
    let foreign: Vec<&str> = foreign.split_inclusive('\n').collect();
    let mut bytes = text.as_bytes().to_vec();
    match *m {
        Mutation::FlipBit(at, bit) => {
            let i = at % bytes.len();
            bytes[i] ^= 1 << bit;
        }
        Mutation::SwapLines(a, b) => {
            let mut l = lines.clone();
            l.swap(a % lines.len(), b % lines.len());
            bytes = l.concat().into_bytes();
        }
        Mutation::DropLine(a) => {
            let mut l = lines.clone();
            l.remove(a % lines.len());
            bytes = l.concat().into_bytes();
        }
        Mutation::RepeatLine(a) => {
            let mut l = lines.clone();
            let k = a % lines.len();
            l.insert(k, lines[k]);
            bytes = l.concat().into_bytes();
        }
        Mutation::ForeignLine(a) => {
            bytes.extend_from_slice(foreign[a % foreign.len()].as_bytes());
        }
        Mutation::EditNumber(a, d) => {
            let digits: Vec<usize> = bytes.iter().enumerate().filter(|(_, b)| b.is_ascii_digit()).map(|(i, _)| i).collect();
            let i = digits[a % digits.len()];
            bytes[i] = b'0' + ((bytes[i] - b'0') as u32 + 1 + d % 9) as u8 % 10;
        }
        Mutation::Toggle(a) => {
            let s = String::from_utf8(bytes.clone()).unwrap();
            let at: Vec<(usize, &str)> = s.match_indices("true").chain(s.match_indices("false")).collect();
            if !at.is_empty() {
                let (i, w) = at[a % at.len()];
                bytes = format!("{}{}{}", &s[..i], if w == "true" { "false" } else { "true" }, &s[i + w.len()..]).into_bytes();
            }
        }
    }
    bytes
}

#[test]
fn a_mutated_journal_is_refused_or_resumes_to_the_uninterrupted_runs_results() {
    use histnav::eval::fingerprint::RunIdentity;
    use histnav::run::journal::{Journal, MAX_JOURNAL_BYTES};
    let _turn = turn();
    let d = common::tmp("fuzz", "journal");
    let run = made_up_run(6, 0);
    let identity = RunIdentity::new(&run.cfg, &run.set, None);
    let write_journal = |path: &std::path::Path, r: &MadeUpRun, id: &RunIdentity, upto: usize| {
        let j = Journal::create(path, &r.cfg, &r.set.source, id).unwrap();
        for (i, res) in r.results.iter().enumerate().take(upto) {
            j.append(i, res).unwrap();
        }
    };
    let good = d.join("good.journal");
    write_journal(&good, &run, &identity, 4);
    let text = std::fs::read_to_string(&good).unwrap();
    // Another run (--seed 5) over the same set: its lines must never be taken for this one's.
    let other = made_up_run(6, 5);
    let other_path = d.join("other.journal");
    write_journal(&other_path, &other, &RunIdentity::new(&other.cfg, &other.set, None), 6);
    let foreign = std::fs::read_to_string(&other_path).unwrap();
    let path = d.join("mutated.journal");
    let refused = std::cell::Cell::new(0u32);
    fuzz(
        "journal",
        250,
        mutation(),
        |_| 8 << 20,
        |m| {
            std::fs::write(&path, mutate(&text, &foreign, &m)).unwrap();
            match Journal::resume(&path, &run.cfg, &run.set.source, &identity, MAX_JOURNAL_BYTES) {
                Err(_) => refused.set(refused.get() + 1),
                Ok(j) => {
                    // Accepted: every episode it holds is exactly the uninterrupted run's, so the
                    // resumed run (which runs the others again) writes the same bytes.
                    for (i, want) in run.results.iter().enumerate() {
                        if let Some(got) = j.done(i) {
                            prop_assert_eq!(got, want, "{:?} changed episode {} and was accepted", m, i);
                        }
                    }
                }
            }
            Ok(())
        },
    );
    assert!(refused.get() > 100, "the mutations were mostly refused ({} of 250)", refused.get());
}

#[test]
fn a_mutated_shard_file_is_refused_or_merges_to_the_unsharded_runs_bytes() {
    use histnav::eval::fingerprint::RunIdentity;
    use histnav::eval::metrics::summarize;
    use histnav::eval::results::{metrics_of, RunResults};
    use histnav::eval::results_file::{read, to_text, ResultsFile};
    use histnav::eval::shard::Shard;
    use histnav::eval::shard_results::{merge, ShardResults};
    let _turn = turn();
    let d = common::tmp("fuzz", "shard");
    let results_of = |r: &MadeUpRun, eps: Vec<histnav::eval::results::EpisodeResult>| {
        let items: Vec<_> = eps.iter().map(|e| (e.target, metrics_of(e))).collect();
        RunResults {
            fingerprint: None,
            summary: summarize(&items),
            episodes: eps,
            config: r.cfg.clone(),
            episode_set: r.set.source.clone(),
        }
    };
    let shard_text = |r: &MadeUpRun, index: usize| {
        let id = RunIdentity::new(&r.cfg, &r.set, Some(Shard { index, count: 2 }));
        let eps = id.positions.iter().map(|&p| r.results[p].clone()).collect();
        to_text(&ResultsFile::Shard(ShardResults::new(&id, results_of(r, eps)).unwrap())).unwrap()
    };
    let run = made_up_run(6, 0);
    let mut whole = results_of(&run, run.results.clone());
    whole.fingerprint = Some(RunIdentity::new(&run.cfg, &run.set, None).run);
    let want = to_text(&ResultsFile::Run(whole)).unwrap();
    let (s0, s1) = (shard_text(&run, 0), shard_text(&run, 1));
    let foreign = shard_text(&made_up_run(6, 5), 0);
    let (p0, p1) = (d.join("s0.json"), d.join("s1.json"));
    std::fs::write(&p1, &s1).unwrap();
    let load = |p: &std::path::Path| match read(p, 1 << 20) {
        Ok(ResultsFile::Shard(s)) => Some((p.display().to_string(), s)),
        _ => None,
    };
    std::fs::write(&p0, &s0).unwrap();
    let clean = merge(&[load(&p0).unwrap(), load(&p1).unwrap()]).unwrap();
    assert_eq!(to_text(&ResultsFile::Run(clean)).unwrap(), want, "the clean shards merge to the unsharded bytes");
    let refused = std::cell::Cell::new(0u32);
    fuzz(
        "shard file",
        250,
        mutation(),
        |_| 8 << 20,
        |m| {
            std::fs::write(&p0, mutate(&s0, &foreign, &m)).unwrap();
            let merged = load(&p0).and_then(|a| merge(&[a, load(&p1).unwrap()]).ok());
            match merged {
                None => refused.set(refused.get() + 1),
                Some(r) => prop_assert_eq!(to_text(&ResultsFile::Run(r)).unwrap(), want.clone(), "{:?} was merged into other numbers", m),
            }
            Ok(())
        },
    );
    assert!(refused.get() > 100, "the mutations were mostly refused ({} of 250)", refused.get());
    // Whole files of another run or another shard, and results moved between shards.
    std::fs::write(&p0, &foreign).unwrap();
    let e = merge(&[load(&p0).unwrap(), load(&p1).unwrap()]).unwrap_err().to_string();
    assert!(e.contains("another run"), "{e}");
}
