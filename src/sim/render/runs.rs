//! Pass 1½: where, down each column, the walk meets a side face — as runs of rows, found
//! exactly, without walking every pixel.
//!
//! The promise: for every row of a run that meets `Side(at)`, [`walk`] at that row
//! returns the side face of the column's hit `at`; of a run that meets `Plane`, the floor
//! or the ceiling (as the row looks down or not) at the distance [`plane`] gives; a run
//! that meets `Walk` promises nothing (pass 2 walks its rows one by one). A side face lies
//! at its entry distance whatever the row, so a side run needs no walk at all, only the
//! height of its rows; a plane run needs the plane's distance only.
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
//! the same: one walk at the first row decides the interval. Two shortcuts find the same
//! rows with less work: a comparison that holds the same at both ends of a sign's rows is
//! constant over them (two evaluations, no bisection), and the reach of a prism's top is
//! not bisected looking up, nor that of its bottom looking down (the walk never tests
//! them there; their rows would only split intervals the merge joins again). The tests pin
//! the runs to those of every comparison bisected in full, the result to the reference
//! renderer, byte for byte, and to the walk, row for row.

use super::column::{plane, reach, walk, z_at, Hit, Rows, Surface};

/// A run of rows down one column: rows from the previous run's `end` (0 for the first)
/// up to `end`, exclusive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Run {
    pub end: u32,
    pub meets: Meets,
}

/// What every row of a run meets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Meets {
    /// The side face of the column's hit `at`.
    Side(u32),
    /// The floor looking down, the ceiling otherwise: the walk meets no prism first.
    Plane,
    /// Anything: a prism's top or bottom, or rows whose walks differ.
    Walk,
}

/// The first row in `a + 1..b` where `pred` differs from `pred(a)`, or `b` when none:
/// `pred` is monotone over `a..b`, so bisection finds it. A predicate that holds the same
/// at both ends is constant between them, so its answer is `b` after two evaluations
/// instead of a bisection (many of a column's comparisons do not change in a sign's rows:
/// a wall's bottom is not met looking up). `FULL` (the tests' reference): bisect always,
/// as first written; the row found is the same.
fn change<const FULL: bool>(a: usize, b: usize, pred: impl Fn(usize) -> bool) -> usize {
    let first = pred(a);
    let (mut lo, mut hi) = (a + 1, b);
    if !FULL {
        if pred(b - 1) == first {
            return b;
        }
        // The change is at b − 1 at the latest.
        hi = b - 1;
    }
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
    column_by::<false>(hits, ch, n, inv_n, rows, events, out);
}

/// [`column()`], or with `FULL` as first written (the tests' reference): every comparison's
/// change row found by a full bisection, those the walk never makes in a sign's rows
/// included. Such a row only splits rows whose walks agree, which the merge joins again,
/// so the runs are the same.
fn column_by<const FULL: bool>(hits: &[Hit], ch: f64, n: f64, inv_n: f64, rows: &Rows, events: &mut Vec<usize>, out: &mut Vec<Run>) {
    let Rows { wv, inv_wv } = rows;
    let h = wv.len();
    let k = |v: usize| wv[v] * inv_n;
    // The rows looking up (k > 0), level (k = 0: at most one, where nothing depends on
    // the row) and down (k < 0).
    let up_end = first_row(h, |v| k(v) <= 0.0);
    let level_end = first_row(h, |v| k(v) < 0.0);
    events.clear();
    events.extend([0, up_end, level_end, h]);
    for (a, b, up) in [(0, up_end, true), (level_end, h, false)] {
        if a >= b {
            continue;
        }
        for p in hits {
            let z_in = |v: usize| z_at(ch, k(v), p.t_in);
            // Every comparison the walk makes at this hit (its negations change at the
            // same rows): looking up it may test where the ray reaches the prism's bottom,
            // looking down where it reaches its top, never the other.
            events.push(change::<FULL>(a, b, |v| p.t_in >= plane(ch, k(v), n, inv_wv[v])));
            events.push(change::<FULL>(a, b, |v| z_in(v) >= p.z0));
            events.push(change::<FULL>(a, b, |v| z_in(v) <= p.z1));
            if FULL || !up {
                events.push(change::<FULL>(a, b, |v| reach(p.z1, ch, n, inv_wv[v]) <= p.t_out));
            }
            if FULL || up {
                events.push(change::<FULL>(a, b, |v| reach(p.z0, ch, n, inv_wv[v]) <= p.t_out));
            }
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
        let meets = match surf {
            Surface::Side(..) => Meets::Side(at as u32),
            Surface::Floor | Surface::Ceiling => Meets::Plane,
            Surface::Top(_) | Surface::Bottom(_) => Meets::Walk,
        };
        match out.last_mut() {
            // Runs of one column are contiguous in `out`; merge only within the column.
            Some(last) if last.meets == meets && v != 0 => last.end = end as u32,
            _ => out.push(Run { end: end as u32, meets }),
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

    /// Where a column is, for a test's message.
    #[derive(Debug)]
    #[allow(dead_code, reason = "read through Debug only")]
    struct At {
        house: u64,
        size: (u32, u32),
        pose: Pose2,
        column: usize,
    }

    /// One column of a frame, as pass 1½ reads it.
    struct Column<'a> {
        hits: &'a [Hit],
        ch: f64,
        n: f64,
        inv_n: f64,
        rows: &'a Rows,
    }

    /// Calls `check` with every column of the frames from 30 poses along each house's
    /// diagonal (headings all round), in the houses `seeds`, at the camera sizes `sizes`.
    fn each_column(seeds: &[u64], sizes: &[(u32, u32)], mut check: impl FnMut(&Column, &At)) {
        for &house in seeds {
            let scene = Scene::generate(house);
            for &(w, h) in sizes {
                let cam = CameraSpec::with_resolution(w, h);
                let mut rows = Rows::default();
                rows.fill(h as usize, cam.focal(), cam.cy());
                for i in 0..30 {
                    let t = i as f64 / 30.0;
                    let pose = Pose2::new(0.5 + t * (scene.house.width - 1.0), 0.5 + (1.0 - t) * (scene.house.height - 1.0), t * 6.2);
                    let mut cols = Columns::default();
                    cols.cast(&scene, &cam, &pose);
                    for u in 0..w as usize {
                        let hits = &cols.hits[cols.starts[u]..cols.starts[u + 1]];
                        let column = Column { hits, ch: cam.height_m, n: cols.dirs[u].2, inv_n: cols.inv_n[u], rows: &rows };
                        check(&column, &At { house, size: (w, h), pose, column: u });
                    }
                }
            }
        }
    }

    #[test]
    fn every_row_of_a_side_or_plane_run_walks_to_it_and_the_runs_cover_the_column() {
        let (mut checked_sides, mut checked_planes) = (0usize, 0usize);
        each_column(&[1, 5, 11], &[(64, 48), (31, 17), (8, 101)], |c, at| {
            let Rows { wv, inv_wv } = c.rows;
            let (mut events, mut runs) = (Vec::new(), Vec::new());
            column(c.hits, c.ch, c.n, c.inv_n, c.rows, &mut events, &mut runs);
            assert_eq!(runs.last().map(|r| r.end as usize), Some(wv.len()), "the runs end at the last row");
            let mut v = 0usize;
            for run in &runs {
                assert!(run.end as usize > v, "runs are non-empty and increasing: {runs:?}");
                for row in v..run.end as usize {
                    let k = wv[row] * c.inv_n;
                    let (r, surf, hit) = walk(c.hits, c.ch, k, c.n, inv_wv[row]);
                    match run.meets {
                        Meets::Side(side) => {
                            assert!(
                                matches!(surf, Surface::Side(..)) && hit == side as usize,
                                "{at:?}, row {row}: the run says side {side}, the walk says otherwise"
                            );
                            checked_sides += 1;
                        }
                        Meets::Plane => {
                            let level = if k < 0.0 { matches!(surf, Surface::Floor) } else { matches!(surf, Surface::Ceiling) };
                            assert!(
                                level && r.to_bits() == plane(c.ch, k, c.n, inv_wv[row]).to_bits(),
                                "{at:?}, row {row}: the run says the plane, the walk says otherwise"
                            );
                            checked_planes += 1;
                        }
                        Meets::Walk => {}
                    }
                }
                v = run.end as usize;
            }
        });
        assert!(checked_sides > 10_000, "side runs were checked ({checked_sides} rows)");
        assert!(checked_planes > 1_000, "plane runs were checked ({checked_planes} rows)");
    }

    #[test]
    fn the_runs_are_those_of_every_comparison_bisected_in_full() {
        // The runs with the constant comparisons cut short and the ones the walk never
        // makes in a sign's rows left out, against every comparison bisected over every
        // row (pass 1½ as first written): the same runs, column for column, in four houses
        // at poses along their diagonals, at the shipped resolutions and odd ones (a level
        // row).
        let (mut columns, mut differing_events) = (0usize, 0usize);
        each_column(&[0, 3, 7, 2024], &[(640, 480), (160, 120), (33, 17), (8, 101)], |c, at| {
            let (mut events, mut runs, mut full_events, mut full_runs) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            column_by::<false>(c.hits, c.ch, c.n, c.inv_n, c.rows, &mut events, &mut runs);
            column_by::<true>(c.hits, c.ch, c.n, c.inv_n, c.rows, &mut full_events, &mut full_runs);
            assert_eq!(runs, full_runs, "{at:?}");
            columns += 1;
            differing_events += (events != full_events) as usize;
        });
        // The shortcut did leave change rows out (so the merge was exercised).
        assert!(differing_events > columns / 4, "{differing_events} of {columns} columns found fewer change rows");
    }

    #[test]
    fn bisection_finds_the_change_row_of_a_monotone_predicate() {
        for a in 0..6 {
            for b in a + 1..12 {
                for t in 0..=12 {
                    let expect = if t > a && t < b { t } else { b };
                    let want = if t <= a { b } else { expect };
                    assert_eq!(change::<false>(a, b, |v| v >= t), want, "a {a} b {b} t {t}");
                    assert_eq!(change::<false>(a, b, |v| v < t), want);
                    assert_eq!(change::<true>(a, b, |v| v >= t), want, "full bisection: a {a} b {b} t {t}");
                    assert_eq!(change::<true>(a, b, |v| v < t), want);
                }
            }
        }
        assert_eq!(first_row(10, |v| v >= 4), 4);
        assert_eq!(first_row(10, |_| false), 10);
        assert_eq!(first_row(0, |_| true), 0);
    }
}
