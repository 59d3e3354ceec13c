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

/// Each trace file read and handed to `job` by the worker that takes it, the largest file
/// first ([`largest_first`]): the one loop behind `replay`, `report --traces` and
/// `export foxglove`. A file that cannot be read comes to `job` as its error.
pub fn each_trace<T: Send>(
    files: &[std::path::PathBuf],
    threads: usize,
    in_progress: usize,
    job: impl Fn(usize, Result<crate::run::Trace, crate::trace::TraceError>) -> T + Sync,
) -> Vec<Option<T>> {
    let sizes: Vec<u64> = files.iter().map(|f| std::fs::metadata(f).map(|m| m.len()).unwrap_or(0)).collect();
    largest_first(&sizes, threads, in_progress, |i| job(i, crate::run::read_trace(&files[i])))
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

    #[test]
    fn each_trace_hands_every_file_to_the_job_and_an_unreadable_one_as_its_error() {
        let d = std::env::temp_dir().join(format!("histnav-queue-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let files: Vec<_> = ["small", "large"]
            .iter()
            .enumerate()
            .map(|(k, n)| {
                let p = d.join(format!("{n}.mcap"));
                std::fs::write(&p, vec![b'x'; 10 + 1000 * k]).unwrap();
                p
            })
            .chain([d.join("missing.mcap")])
            .collect();
        let out = each_trace(&files, 2, 2, |i, t| (i, t.is_err()));
        assert_eq!(out, vec![Some((0, true)), Some((1, true)), Some((2, true))]);
        std::fs::remove_dir_all(&d).unwrap();
    }
}
