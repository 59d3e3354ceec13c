//! Pass 1½: where, down each column, the walk meets a side face — as runs of rows, found
//! exactly, without walking every pixel.
//!
//! The promise: for every row of a run with `side = Some(at)`, [`walk`] at that row
//! returns the side face of the column's hit `at`; a run with `side = None` promises
//! nothing (pass 2 walks its rows one by one). A side face lies at its entry distance
//! whatever the row, so a side run needs no walk at all, only the height of its rows.
//!
//! Why it is exact. Down a column the row's slope `k` only decreases, and every quantity
//! the walk compares is a monotone function of the row within each sign of `k` — the
//! height at a hit's entry `ch + k·t_in` (non-increasing), and each `reach(z) =
//! (z − ch)·n·(1/w)` (the reciprocal of the row's `w` does not decrease while `w` keeps
//! its sign) — because rounding is monotone: if `a ≤ b` then `fl(a ∘ c) ≤ fl(b ∘ c)` for
//! the operations used. So each comparison the walk makes is true on a prefix or a suffix
//! of the rows of one sign, and its change row is found by bisection, evaluating the very
//! expressions the walk evaluates ([`z_at`], [`reach`], [`plane`]). Between two
//! consecutive change rows every comparison, hence the walk's whole path and outcome, is
//! the same: one walk at the first row decides the interval. The tests pin the result to
//! the reference renderer, byte for byte, and to the walk, row for row.

use super::column::{plane, reach, walk, z_at, Hit, Rows, Surface};

/// A run of rows down one column: rows from the previous run's `end` (0 for the first)
/// up to `end`, exclusive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Run {
    pub end: u32,
    /// `Some(at)`: every row meets the side face of the column's hit `at`.
    pub side: Option<u32>,
}

/// The first row in `a + 1..b` where `pred` differs from `pred(a)`, or `b` when none:
/// `pred` is monotone over `a..b`, so bisection finds it.
fn change(a: usize, b: usize, pred: impl Fn(usize) -> bool) -> usize {
    let first = pred(a);
    let (mut lo, mut hi) = (a + 1, b);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if pred(mid) != first {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    lo
}

/// The first row in `0..h` where `pred` holds, for `pred` false then true down the rows.
fn first_row(h: usize, pred: impl Fn(usize) -> bool) -> usize {
    let (mut lo, mut hi) = (0, h);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if pred(mid) {
            hi = mid;
        } else {
            lo = mid + 1;
        }
    }
    lo
}

/// Appends one column's runs to `out` (their ends increase to the number of rows).
///
/// `rows` holds the values pass 2 reads, `n` and `inv_n` are the column's; `events` is
/// scratch.
pub(super) fn column(hits: &[Hit], ch: f64, n: f64, inv_n: f64, rows: &Rows, events: &mut Vec<usize>, out: &mut Vec<Run>) {
    let Rows { wv, inv_wv } = rows;
    let h = wv.len();
    let k = |v: usize| wv[v] * inv_n;
    // The rows looking up (k > 0), level (k = 0: at most one, where nothing depends on
    // the row) and down (k < 0).
    let up_end = first_row(h, |v| k(v) <= 0.0);
    let level_end = first_row(h, |v| k(v) < 0.0);
    events.clear();
    events.extend([0, up_end, level_end, h]);
    for (a, b) in [(0, up_end), (level_end, h)] {
        if a >= b {
            continue;
        }
        for p in hits {
            let z_in = |v: usize| z_at(ch, k(v), p.t_in);
            // Every comparison the walk makes at this hit (its negations change at the
            // same rows).
            events.push(change(a, b, |v| p.t_in >= plane(ch, k(v), n, inv_wv[v])));
            events.push(change(a, b, |v| z_in(v) >= p.z0));
            events.push(change(a, b, |v| z_in(v) <= p.z1));
            events.push(change(a, b, |v| reach(p.z1, ch, n, inv_wv[v]) <= p.t_out));
            events.push(change(a, b, |v| reach(p.z0, ch, n, inv_wv[v]) <= p.t_out));
        }
    }
    events.sort_unstable();
    events.dedup();
    for pair in events.windows(2) {
        let (v, end) = (pair[0], pair[1]);
        if v == end {
            continue;
        }
        let (_, surf, at) = walk(hits, ch, k(v), n, inv_wv[v]);
        let side = matches!(surf, Surface::Side(..)).then_some(at as u32);
        match out.last_mut() {
            // Runs of one column are contiguous in `out`; merge only within the column.
            Some(last) if last.side == side && v != 0 => last.end = end as u32,
            _ => out.push(Run { end: end as u32, side }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::Columns;
    use super::*;
    use crate::math::Pose2;
    use crate::oracle::env::CameraSpec;
    use crate::sim::scene::Scene;

    #[test]
    fn every_row_of_a_side_run_walks_to_that_side_and_the_runs_cover_the_column() {
        let mut checked = 0usize;
        for seed in [1u64, 5, 11] {
            let scene = Scene::generate(seed);
            for (w, h) in [(64, 48), (31, 17), (8, 101)] {
                let cam = CameraSpec::with_resolution(w, h);
                let (f, cy, ch) = (cam.focal(), cam.cy(), cam.height_m);
                let mut rows = Rows::default();
                rows.fill(h as usize, f, cy);
                let Rows { wv, inv_wv } = &rows;
                for i in 0..30 {
                    let t = i as f64 / 30.0;
                    let pose = Pose2::new(0.5 + t * (scene.house.width - 1.0), 0.5 + (1.0 - t) * (scene.house.height - 1.0), t * 6.2);
                    let mut cols = Columns::default();
                    cols.cast(&scene, &cam, &pose);
                    for u in 0..w as usize {
                        let hits = &cols.hits[cols.starts[u]..cols.starts[u + 1]];
                        let (n, inv_n) = (cols.dirs[u].2, cols.inv_n[u]);
                        let (mut events, mut runs) = (Vec::new(), Vec::new());
                        column(hits, ch, n, inv_n, &rows, &mut events, &mut runs);
                        assert_eq!(runs.last().map(|r| r.end as usize), Some(h as usize), "the runs end at the last row");
                        let mut v = 0usize;
                        for run in &runs {
                            assert!(run.end as usize > v, "runs are non-empty and increasing: {runs:?}");
                            for row in v..run.end as usize {
                                let (_, surf, at) = walk(hits, ch, wv[row] * inv_n, n, inv_wv[row]);
                                if let Some(side) = run.side {
                                    assert!(matches!(surf, Surface::Side(..)) && at == side as usize, "house {seed}, {w}×{h}, {pose:?}, column {u}, row {row}: the run says side {side}, the walk says otherwise");
                                    checked += 1;
                                }
                            }
                            v = run.end as usize;
                        }
                    }
                }
            }
        }
        assert!(checked > 10_000, "side runs were checked ({checked} rows)");
    }

    #[test]
    fn bisection_finds_the_change_row_of_a_monotone_predicate() {
        for a in 0..6 {
            for b in a + 1..12 {
                for t in 0..=12 {
                    let expect = if t > a && t < b { t } else { b };
                    assert_eq!(change(a, b, |v| v >= t), if t <= a { b } else { expect }, "a {a} b {b} t {t}");
                    assert_eq!(change(a, b, |v| v < t), if t <= a { b } else { expect });
                }
            }
        }
        assert_eq!(first_row(10, |v| v >= 4), 4);
        assert_eq!(first_row(10, |_| false), 10);
        assert_eq!(first_row(0, |_| true), 0);
    }
}
