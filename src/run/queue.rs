//! A work queue for jobs of very different sizes (replaying a folder of traces): the
//! largest first, taken one at a time from a shared counter by every worker (greedy
//! longest-first), so the longest jobs do not start last and leave a core idle at the end.
//! Outcomes come back in the jobs' own order.

/// Runs `job(i)` for every `i < sizes.len()`, larger `sizes[i]` first, at most `threads`
/// of them computing at once and `in_progress` of them in progress (more than `threads`
/// only helps jobs that wait on a live server: [`crate::run::sched`]); returns the
/// outcomes by `i`.
pub fn largest_first<T: Send>(sizes: &[u64], threads: usize, in_progress: usize, job: impl Fn(usize) -> T + Sync) -> Vec<Option<T>> {
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(sizes[i]));
    let slots = crate::run::sched::CpuSlots::new(threads);
    crate::run::sched::run_in_order(sizes.len(), &order, in_progress.max(threads), &slots, job)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    #[test]
    fn outcomes_come_back_in_job_order_whatever_the_thread_count() {
        let sizes = [3, 50, 1, 7, 7, 0, 20];
        for threads in [1, 2, 5] {
            let out = largest_first(&sizes, threads, threads, |i| i * 10);
            assert_eq!(out, (0..sizes.len()).map(|i| Some(i * 10)).collect::<Vec<_>>());
        }
    }

    #[test]
    fn one_worker_takes_the_largest_job_first() {
        let sizes = [3, 50, 1, 7];
        let taken = Mutex::new(Vec::new());
        largest_first(&sizes, 1, 1, |i| taken.lock().unwrap().push(i));
        assert_eq!(taken.into_inner().unwrap(), vec![1, 3, 0, 2]);
    }
}
