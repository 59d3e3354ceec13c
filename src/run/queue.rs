//! A work queue for jobs of very different sizes (replaying a folder of traces): the
//! largest first, taken one at a time from a shared counter by every worker (greedy
//! longest-first), so the longest jobs do not start last and leave a core idle at the end.
//! Outcomes come back in the jobs' own order.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Runs `job(i)` for every `i < sizes.len()` on `threads` workers, larger `sizes[i]`
/// first; returns the outcomes by `i`. A job that panicked (it should not) leaves `None`.
pub fn largest_first<T: Send>(sizes: &[u64], threads: usize, job: impl Fn(usize) -> T + Sync) -> Vec<Option<T>> {
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(sizes[i]));
    let next = AtomicUsize::new(0);
    let slots: Vec<Mutex<Option<T>>> = sizes.iter().map(|_| Mutex::new(None)).collect();
    let work = || {
        while let Some(&i) = order.get(next.fetch_add(1, Ordering::Relaxed)) {
            let outcome = job(i);
            if let Ok(mut slot) = slots[i].lock() {
                *slot = Some(outcome);
            }
        }
    };
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(work);
        }
    });
    slots.into_iter().map(|s| s.into_inner().ok().flatten()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outcomes_come_back_in_job_order_whatever_the_thread_count() {
        let sizes = [3, 50, 1, 7, 7, 0, 20];
        for threads in [1, 2, 5] {
            let out = largest_first(&sizes, threads, |i| i * 10);
            assert_eq!(out, (0..sizes.len()).map(|i| Some(i * 10)).collect::<Vec<_>>());
        }
    }

    #[test]
    fn one_worker_takes_the_largest_job_first() {
        let sizes = [3, 50, 1, 7];
        let taken = Mutex::new(Vec::new());
        largest_first(&sizes, 1, |i| taken.lock().unwrap().push(i));
        assert_eq!(taken.into_inner().unwrap(), vec![1, 3, 0, 2]);
    }
}
