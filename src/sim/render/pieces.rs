//! Pass 2's pieces: the per-column pixels a row copies, the rows at which each column
//! starts its next piece, the columns drawn row by row, and the search that finds where a
//! piece ends. Data and the search only; what a piece is and how its pixel is shaded is
//! the renderer's (`mod.rs`).
//!
//! The promise: [`prefix_end`] (and [`prefix_end_near`], whatever its guess) returns the
//! end of the prefix of its rows on which its predicate holds, asking only about rows in
//! its range, whenever the predicate holds on a prefix (a piece's key is kept on a prefix
//! of its run's rows: the heights only fall);
//! [`Pieces`] hands each column back at the row it asked for, once.

/// Pass 2's pieces: down each column, the rows are cut into pieces — a stretch of a side
/// run with one (z cell, skirting) key, every pixel of which is the same (painted), or a
/// whole run drawn row by row: a plane or walked run, shaded pixel by pixel, or a side
/// run whose z cells span fewer than [`super::PIECE_ROWS`] rows, drawn with a memo of its last
/// cell. A row is drawn by copying the painted pixels of every column at once (a column
/// drawn row by row is drawn over the copy), so a wall pixel costs a share of three row
/// copies.
///
/// The per-column pixels are kept as rows (`rgb`, `depth`, `sem`) so that the copy is a
/// slice copy; a column whose piece ends at row v is on row v's due list (intrusive:
/// `head[v]` its first column, `link[u]` the column after u), so a row visits only the
/// columns that start a piece there; `shaded` lists the columns drawn row by row.
#[derive(Default)]
pub(super) struct Pieces {
    pub rgb: Vec<u8>,
    pub depth: Vec<f32>,
    pub sem: Vec<u32>,
    pub head: Vec<u32>,
    pub link: Vec<u32>,
    /// The columns drawn row by row, and each column's index in it (`NONE`: painted).
    pub shaded: Vec<u32>,
    pub at: Vec<u32>,
}

/// No column (the end of a list), no index.
pub(super) const NONE: u32 = u32::MAX;

impl Pieces {
    /// Every column due at row 0, none shaded, for a `w × h` frame.
    pub(super) fn reset(&mut self, w: usize, h: usize) {
        self.rgb.clear();
        self.rgb.resize(3 * w, 0);
        self.depth.clear();
        self.depth.resize(w, 0.0);
        self.sem.clear();
        self.sem.resize(w, 0);
        self.head.clear();
        self.head.resize(h + 1, NONE);
        self.link.clear();
        self.link.extend((1..=w as u32).map(|u| if u as usize == w { NONE } else { u }));
        if w > 0 {
            self.head[0] = 0;
        }
        self.shaded.clear();
        self.at.clear();
        self.at.resize(w, NONE);
    }

    /// Column `u` is due again at row `end` (not at all past the frame's last row).
    #[inline]
    pub(super) fn due(&mut self, u: usize, end: usize) {
        if end < self.head.len() - 1 {
            self.link[u] = self.head[end];
            self.head[end] = u as u32;
        }
    }

    /// Column `u` paints (`false`) or is drawn row by row (`true`) from this row on.
    #[inline]
    pub(super) fn set_shaded(&mut self, u: usize, shaded: bool) {
        match (self.at[u] != NONE, shaded) {
            (false, true) => {
                self.at[u] = self.shaded.len() as u32;
                self.shaded.push(u as u32);
            }
            (true, false) => {
                let i = self.at[u] as usize;
                self.shaded.swap_remove(i);
                if let Some(&moved) = self.shaded.get(i) {
                    self.at[moved as usize] = i as u32;
                }
                self.at[u] = NONE;
            }
            _ => {}
        }
    }
}

/// The end of the prefix of `a..b` on which `keeps` holds, given that it holds at `a` and
/// holds on a prefix: gallop (a + 1, a + 2, a + 4, …) to the first row that fails or
/// `b`, then bisect between it and the last row that held.
#[inline]
pub(super) fn prefix_end(a: usize, b: usize, keeps: impl Fn(usize) -> bool) -> usize {
    let (mut held, mut step) = (a, 1);
    let mut fails = b;
    while held + step < b {
        if keeps(held + step) {
            held += step;
            step *= 2;
        } else {
            fails = held + step;
            break;
        }
    }
    first_failing(held, fails, keeps)
}

/// [`prefix_end`] with a guess at the end: where the guess is right, two rows asked
/// (the row before it holds, the row at it fails); where it is not, the search goes on
/// from what the two rows said — bisecting before the guess, galloping after it. The
/// same end whatever the guess.
#[inline]
pub(super) fn prefix_end_near(a: usize, b: usize, guess: usize, keeps: impl Fn(usize) -> bool) -> usize {
    let g = guess.clamp(a + 1, b);
    if g - 1 > a && !keeps(g - 1) {
        return first_failing(a, g - 1, keeps);
    }
    if g == b || !keeps(g) {
        return g;
    }
    prefix_end(g, b, keeps)
}

/// The first row in `held + 1..=fails` where `keeps` fails, given that it holds at `held`
/// and fails at `fails` (or `fails` is the range's end), on a prefix: bisection.
#[inline]
fn first_failing(held: usize, mut fails: usize, keeps: impl Fn(usize) -> bool) -> usize {
    let mut lo = held + 1;
    while lo < fails {
        let mid = lo + (fails - lo) / 2;
        if keeps(mid) {
            lo = mid + 1;
        } else {
            fails = mid;
        }
    }
    lo
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::test_runner::TestCaseError;

    /// A predicate that holds on the prefix `a..end` of `a..b`: `search(a, b, keeps)` finds
    /// the end a row-by-row scan finds, and never asks about a row outside `a..b`.
    fn finds_the_scans_end(a: usize, b: usize, end: usize, search: impl Fn(&dyn Fn(usize) -> bool) -> usize) -> Result<(), TestCaseError> {
        let outside = std::cell::Cell::new(None);
        let keeps = |v: usize| {
            if !(a..b).contains(&v) {
                outside.set(Some(v));
            }
            v < end
        };
        let scan = (a + 1..b).find(|&v| !keeps(v)).unwrap_or(b);
        proptest::prop_assert_eq!(scan, end);
        proptest::prop_assert_eq!(search(&keeps), scan);
        proptest::prop_assert!(outside.get().is_none(), "asked about row {:?} outside {}..{}", outside.get(), a, b);
        Ok(())
    }

    proptest::proptest! {
        // Every prefix length, from 1 to the whole: the gallop and bisection.
        #[test]
        fn the_piece_search_ends_where_a_scan_of_the_rows_ends(a in 0usize..600, len in 1usize..600, held in 0usize..600) {
            let (b, end) = (a + len, a + 1 + held % len);
            finds_the_scans_end(a, b, end, |keeps| prefix_end(a, b, keeps))?;
        }

        // The same with a guess at the end: right, a row or more off either way (as the
        // renderer's may be), anywhere else, outside the range, or saturated.
        #[test]
        fn a_guessed_piece_search_ends_where_a_scan_of_the_rows_ends(
            a in 0usize..600,
            len in 1usize..600,
            held in 0usize..600,
            guess in proptest::prop_oneof![0usize..1300, proptest::strategy::Just(usize::MAX)],
            off in -3isize..4,
        ) {
            let (b, end) = (a + len, a + 1 + held % len);
            for g in [end.saturating_add_signed(off), guess] {
                finds_the_scans_end(a, b, end, |keeps| prefix_end_near(a, b, g, keeps))?;
            }
        }
    }
}
