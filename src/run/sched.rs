//! The episode scheduler: more episodes in progress than CPU threads.
//!
//! A live run keeps up to `--vlm-concurrency` VLM requests in flight, and since an
//! episode asks one question at a time, that takes as many episodes in progress. Only
//! `--threads` of them may compute at once: each episode runs on its own OS thread, which
//! computes only while it holds one of `--threads` [`CpuSlots`]; an oracle that waits on
//! something outside this process (a server's reply, a retry's back-off) gives the slot
//! back for the wait ([`waiting`]) and takes one again before it goes on. A waiting
//! episode therefore holds its maps and a parked thread (its stack, touched pages only),
//! never a CPU slot. The slots and the wait are `crate::oracle::wait`'s (the oracle layer's:
//! the live client there waits in them).
//!
//! Why threads and slots, not async tasks: the agent core is synchronous by design — a
//! pure function of what crossed the oracle traits, one `step` at a time. Making the
//! oracle traits `async` would colour every layer between the agent and the wire (memo,
//! replay, record, the agent's own step) and put an executor inside the deterministic
//! core, to save what a parked thread costs. An explicit scheduler outside the core gives
//! the same resource behaviour — at most `--threads` episodes computing, up to
//! `--vlm-concurrency` requests in flight — and changes no code the traces pin down.
//!
//! Scheduling decides only *when* an episode computes, never what: an episode's inputs
//! are its spec, its seeds (from the episode id) and its oracles' answers, none of which
//! depend on which thread or slot ran it, so results and traces are the same for any
//! thread count and any concurrency (tests/suite/http_vlm.rs).

pub use crate::oracle::wait::{holds_slot, waiting, CpuSlots};
use std::sync::{Arc, Mutex};

/// More CPU threads than this is a mistake, not a machine.
pub const MAX_THREADS: usize = 1024;

/// How many jobs to keep in progress on `threads` CPU threads: as many as a live VLM may
/// have requests in flight (a job asks one question at a time), never fewer than the
/// threads. Without a live VLM nothing waits, so it is `threads`.
pub fn in_progress(threads: usize, live_vlm: Option<&crate::oracle::vlm::http::HttpVlmConfig>) -> usize {
    threads.max(live_vlm.map_or(0, |h| h.concurrency)).max(1)
}

/// Runs `job(i)` for every `i < n` on `workers` threads sharing `slots`, taking the jobs in
/// order; returns the outcomes by `i`. Each job holds a slot while it runs, except inside
/// [`waiting`].
pub fn run_jobs<T: Send>(n: usize, workers: usize, slots: &Arc<CpuSlots>, job: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let order: Vec<usize> = (0..n).collect();
    // Every job ran (a panicking job would have ended the scope by panicking).
    run_in_order(n, &order, workers, slots, job).into_iter().map(|o| o.expect("every job ran")).collect()
}

/// [`run_jobs`] over the jobs `order` names (each `< n`), taken in that order; the
/// outcomes by job index (`None` for an index `order` does not name).
pub fn run_in_order<T: Send>(
    n: usize,
    order: &[usize],
    workers: usize,
    slots: &Arc<CpuSlots>,
    job: impl Fn(usize) -> T + Sync,
) -> Vec<Option<T>> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let out: Vec<Mutex<Option<T>>> = (0..n).map(|_| Mutex::new(None)).collect();
    std::thread::scope(|s| {
        for _ in 0..workers.clamp(1, order.len().max(1)) {
            s.spawn(|| {
                while let Some(&i) = order.get(next.fetch_add(1, Ordering::Relaxed)) {
                    let r = slots.run(|| job(i));
                    *out[i].lock().unwrap_or_else(|p| p.into_inner()) = Some(r);
                }
            });
        }
    });
    out.into_iter().map(|m| m.into_inner().unwrap_or_else(|p| p.into_inner())).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::time::Duration;

    fn peak<'a>(now: &'a AtomicUsize, peak: &'a AtomicUsize) -> impl Drop + 'a {
        let n = now.fetch_add(1, Ordering::SeqCst) + 1;
        peak.fetch_max(n, Ordering::SeqCst);
        struct Leave<'a>(&'a AtomicUsize);
        impl Drop for Leave<'_> {
            fn drop(&mut self) {
                self.0.fetch_sub(1, Ordering::SeqCst);
            }
        }
        Leave(now)
    }

    #[test]
    fn at_most_n_jobs_compute_at_once_while_more_than_n_wait() {
        let slots = CpuSlots::new(2);
        let (computing, computing_peak) = (AtomicUsize::new(0), AtomicUsize::new(0));
        let (waiting_now, waiting_peak) = (AtomicUsize::new(0), AtomicUsize::new(0));
        let out = run_jobs(8, 8, &slots, |i| {
            for _ in 0..3 {
                {
                    let _c = peak(&computing, &computing_peak);
                    assert!(holds_slot());
                    std::thread::sleep(Duration::from_millis(2));
                }
                waiting(|| {
                    assert!(!holds_slot(), "a wait holds no slot");
                    let _w = peak(&waiting_now, &waiting_peak);
                    std::thread::sleep(Duration::from_millis(40));
                });
            }
            i * 10
        });
        assert_eq!(out, (0..8).map(|i| i * 10).collect::<Vec<_>>(), "outcomes in job order");
        assert!(computing_peak.load(Ordering::SeqCst) <= 2, "more than 2 jobs computed at once");
        assert!(waiting_peak.load(Ordering::SeqCst) > 2, "the waits did not overlap beyond the slot count");
    }

    #[test]
    fn outside_a_slot_waiting_just_runs_and_a_slot_survives_a_panicking_wait() {
        assert_eq!(waiting(|| 7), 7);
        assert!(!holds_slot());
        let slots = CpuSlots::new(1);
        let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| slots.run(|| waiting(|| panic!("planted")))));
        assert!(caught.is_err());
        assert!(!holds_slot(), "the unwinding released the thread's slot");
        // The one slot is free again: this would wait forever otherwise.
        assert_eq!(slots.run(|| 3), 3);
    }
}
