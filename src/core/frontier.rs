//! Frontiers: boundaries between explored navigable space and unexplored space (§II-A).
//!
//! A frontier cell is explored, navigable (not an obstacle, not within the agent radius of
//! one) and has a 4-neighbour that is neither explored nor an obstacle. Frontier cells are
//! maintained incrementally — only the cells of the step's dirty rectangle are re-examined
//! — and kept in a sorted vector (its capacity is kept, so a step allocates nothing once
//! the set has reached its working size), so grouping them into 8-connected components costs
//! O(frontier cells), never O(map). Components smaller than `min_cells` are ignored. The
//! waypoint of a frontier is its midpoint: the member cell nearest the component's
//! centroid (ties → lower index), which lies on the frontier itself, like the arc-length
//! midpoint VLFM uses on an open boundary.

use crate::core::grid::{CellRect, MapGeometry};
use crate::core::obstacle_map::{ObstacleMap, FREE, OBSTACLE};
use serde::{Deserialize, Serialize};

/// Cells of a row compared with their flags at once before any is set (a slice comparison
/// of 32 bytes instead of 32 tests and branches).
const FLAG_CHUNK: usize = 32;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrontierConfig {
    pub min_cells: usize,
}

impl Default for FrontierConfig {
    fn default() -> Self {
        FrontierConfig { min_cells: 6 }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Frontier {
    /// The midpoint cell: the frontier's identity and waypoint.
    pub cell: u32,
    pub x: f64,
    pub y: f64,
    pub size: u32,
}

pub struct Frontiers {
    pub cfg: FrontierConfig,
    flag: Vec<u8>,
    /// The frontier cells, sorted ascending, no duplicates.
    cells: Vec<u32>,
    seen: Vec<u32>,
    stamp: u32,
    queue: Vec<u32>,
    members: Vec<u32>,
    /// One row segment's frontier test ([`Frontiers::update`]): room for a whole row from
    /// the start, so an update never allocates.
    row: Vec<u8>,
    pub list: Vec<Frontier>,
    /// Every rectangle an update tested, joined: where a flag or a visit stamp may have
    /// been written (a stamp goes only on flagged cells), so what [`Frontiers::clear`]
    /// clears.
    touched: Option<CellRect>,
}

impl Frontiers {
    pub fn new(geo: MapGeometry, cfg: FrontierConfig) -> Self {
        Frontiers {
            cfg,
            flag: vec![0; geo.cells()],
            cells: Vec::new(),
            seen: vec![0; geo.cells()],
            stamp: 0,
            queue: Vec::new(),
            members: Vec::new(),
            row: Vec::with_capacity(geo.size),
            list: Vec::new(),
            touched: None,
        }
    }

    /// Back to the frontiers [`Frontiers::new`] makes, the layers kept: the flags and
    /// visit stamps are zeroed where updates wrote them (test `a_cleared_map_is_a_new_one`
    /// in the agent).
    pub fn clear(&mut self, geo: MapGeometry) {
        if let Some(t) = self.touched.take() {
            t.fill(&mut self.flag, geo.size, 0);
            t.fill(&mut self.seen, geo.size, 0);
        }
        self.cells.clear();
        self.stamp = 0;
        self.queue.clear();
        self.members.clear();
        self.row.clear();
        self.list.clear();
    }

    /// Which state differs from `o`'s, if any (tests: cleared frontiers against new ones).
    #[cfg(test)]
    pub(crate) fn differs_from(&self, o: &Frontiers) -> Option<&'static str> {
        crate::core::grid::first_failed([
            ("flag", self.flag == o.flag),
            ("seen", self.seen == o.seen),
            ("cells", self.cells == o.cells),
            ("stamp", self.stamp == o.stamp),
            ("list", self.list == o.list),
            ("touched", self.touched == o.touched),
        ])
    }

    #[inline]
    pub fn is_frontier(&self, idx: usize) -> bool {
        self.flag[idx] != 0
    }

    pub fn frontier_cells(&self) -> impl Iterator<Item = u32> + '_ {
        self.cells.iter().copied()
    }

    /// Re-examines the cells in `rect` (the step's dirty area grown by one cell) and
    /// recomputes the frontier list.
    ///
    /// A row at a time: the test of every cell of a row segment is computed at once
    /// (`frontier_row`, branch-free over bytes, which the compiler vectorises) and
    /// compared with the flags; only the cells whose answer changed touch the set. The
    /// flags and set it leaves are those of testing each cell on its own
    /// (`a_row_at_a_time_is_the_cell_by_cell_update`).
    pub fn update(&mut self, map: &ObstacleMap, rect: CellRect) {
        let rect = rect.grow(1, map.geo.size);
        self.touched = Some(self.touched.map_or(rect, |t| t.union(&rect)));
        let n = map.geo.size;
        let (explored, class) = (map.explored_layer(), map.classes());
        // Cells on the map's border are never frontiers (they lack a neighbour): their
        // flags stay 0, so only the inside of the rectangle is tested.
        let (i0, i1) = (rect.i0.max(1), rect.i1.min(n.saturating_sub(2)));
        let rows = rect.j0.max(1)..=rect.j1.min(n.saturating_sub(2));
        for j in rows.filter(|_| i0 <= i1) {
            let row = j * n;
            let mut seg = std::mem::take(&mut self.row);
            seg.clear();
            seg.resize(i1 - i0 + 1, 0);
            frontier_row(explored, class, n, row + i0, &mut seg);
            // Most of a row keeps its flags: a chunk equal to the flags it would set (both
            // are 0 or 1 per cell) changes nothing, so only the cells of chunks that
            // differ go through `set_flag` (in the same order as cell by cell).
            for (c, new) in seg.chunks(FLAG_CHUNK).enumerate() {
                let at = row + i0 + c * FLAG_CHUNK;
                if new != &self.flag[at..at + new.len()] {
                    for (k, &f) in new.iter().enumerate() {
                        self.set_flag(at + k, f != 0);
                    }
                }
            }
            self.row = seg;
        }
        self.group(map.geo);
    }

    /// Sets a cell's flag and, when it changes, the set: the flag says whether the cell is
    /// in the set, so the search finds (remove) or misses (insert) it as expected.
    fn set_flag(&mut self, idx: usize, f: bool) {
        if f == (self.flag[idx] != 0) {
            return;
        }
        self.flag[idx] = f as u8;
        match (f, self.cells.binary_search(&(idx as u32))) {
            (true, Err(at)) => self.cells.insert(at, idx as u32),
            (false, Ok(at)) => {
                self.cells.remove(at);
            }
            _ => {}
        }
    }

    fn group(&mut self, geo: MapGeometry) {
        self.list.clear();
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.seen.iter_mut().for_each(|s| *s = 0);
            self.stamp = 1;
        }
        let n = geo.size as i64;
        // Split borrows: walk the sorted set while filling the scratch buffers, no copy.
        let Frontiers { cfg, flag, cells, seen, stamp, queue, members, list, .. } = self;
        let stamp = *stamp;
        for &start in cells.iter() {
            if seen[start as usize] == stamp {
                continue;
            }
            queue.clear();
            members.clear();
            queue.push(start);
            seen[start as usize] = stamp;
            while let Some(c) = queue.pop() {
                members.push(c);
                let (ci, cj) = (c as i64 % n, c as i64 / n);
                for dj in -1..=1 {
                    for di in -1..=1 {
                        let (ni, nj) = (ci + di, cj + dj);
                        if (di == 0 && dj == 0) || ni < 0 || nj < 0 || ni >= n || nj >= n {
                            continue;
                        }
                        let k = (nj * n + ni) as usize;
                        if flag[k] != 0 && seen[k] != stamp {
                            seen[k] = stamp;
                            queue.push(k as u32);
                        }
                    }
                }
            }
            if members.len() < cfg.min_cells {
                continue;
            }
            // Integer centroid arithmetic: exact and order-independent.
            let (mut si, mut sj) = (0i64, 0i64);
            for &m in members.iter() {
                si += m as i64 % n;
                sj += m as i64 / n;
            }
            let k = members.len() as i64;
            let best = *members
                .iter()
                .min_by_key(|&&m| {
                    let (mi, mj) = (m as i64 % n, m as i64 / n);
                    let (di, dj) = (mi * k - si, mj * k - sj);
                    (di * di + dj * dj, m)
                })
                .expect("component is not empty");
            let (x, y) = geo.center(best as usize);
            list.push(Frontier { cell: best, x, y, size: members.len() as u32 });
        }
        self.list.sort_by_key(|f| f.cell);
    }
}

/// The frontier test for the `out.len()` cells from `start` on (one row, none on the
/// map's border): explored, free for the agent's disc, and a 4-neighbour neither explored
/// nor an obstacle — as 0 or 1 per cell. Written over whole slices with `&` and `|`, not
/// `&&`, so there is no branch per cell and the compiler vectorises the loop (the update
/// went from 682 M to 445 M instructions on a 1,079-step run: docs/performance.md).
#[inline]
fn frontier_row(explored: &[u8], class: &[u8], n: usize, start: usize, out: &mut [u8]) {
    let w = out.len();
    let (e, c) = (&explored[start..start + w], &class[start..start + w]);
    let (el, cl) = (&explored[start - 1..start - 1 + w], &class[start - 1..start - 1 + w]);
    let (er, cr) = (&explored[start + 1..start + 1 + w], &class[start + 1..start + 1 + w]);
    let (eu, cu) = (&explored[start - n..start - n + w], &class[start - n..start - n + w]);
    let (ed, cd) = (&explored[start + n..start + n + w], &class[start + n..start + n + w]);
    let open = |e: u8, c: u8| (e == 0) & (c != OBSTACLE);
    for k in 0..w {
        let inside = (e[k] != 0) & (c[k] == FREE);
        let edge = open(el[k], cl[k]) | open(er[k], cr[k]) | open(eu[k], cu[k]) | open(ed[k], cd[k]);
        out[k] = (inside & edge) as u8;
    }
}

/// A reachable frontier as the ranking sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    pub cell: u32,
    /// Value around the midpoint (None for the geometry-only FBE baseline).
    pub value: Option<f32>,
    /// Planned (geodesic) cost from the agent, metres.
    pub cost: f64,
}

/// A frontier's value bucket for [`rank`]: higher is better; all equal without values.
pub fn value_key(value: Option<f32>, tie: f32) -> i64 {
    value.map_or(0, |v| (v as f64 / tie.max(1e-6) as f64).floor() as i64)
}

/// The index of the best frontier (§II-B): highest value, where values within `tie` of
/// each other tie (values are compared in buckets of width `tie`, so the order is a total
/// order) and a tie goes to the geodesic-nearer one, then to the lower cell index. Without
/// values (FBE) it is simply the nearest frontier. The reference order: the agent reaches
/// the same choice lazily, a value bucket at a time, with [`Planner::nearest`] (checked
/// step by step on real episodes by `the_lazy_choice_is_the_reference_ranking`).
///
/// [`Planner::nearest`]: crate::core::planner::Planner::nearest
pub fn rank(c: &[Candidate], tie: f32) -> Option<usize> {
    let key = |x: &Candidate| value_key(x.value, tie);
    (0..c.len()).min_by(|&a, &b| key(&c[b]).cmp(&key(&c[a])).then(c[a].cost.total_cmp(&c[b].cost)).then(c[a].cell.cmp(&c[b].cell)))
}

#[cfg(test)]
mod tests {
    #[test]
    fn ranking() {
        use super::{rank, Candidate};
        let c = |cell, value, cost| Candidate { cell, value, cost };
        // The higher value wins even when farther.
        assert_eq!(rank(&[c(1, Some(0.3), 1.0), c(2, Some(0.9), 8.0)], 0.02), Some(1));
        // Values in the same 0.02 bucket tie: the nearer one wins.
        assert_eq!(rank(&[c(1, Some(0.905), 5.0), c(2, Some(0.915), 2.0)], 0.02), Some(1));
        // Full ties go to the lower cell index.
        assert_eq!(rank(&[c(9, Some(0.5), 2.0), c(3, Some(0.5), 2.0)], 0.02), Some(1));
        // FBE: nearest.
        assert_eq!(rank(&[c(1, None, 3.0), c(2, None, 1.5), c(3, None, 2.0)], 0.02), Some(1));
        assert_eq!(rank(&[], 0.02), None);
    }

    use super::*;
    use crate::core::grid::ChangeLog;
    use crate::core::obstacle_map::ObstacleConfig;

    /// The frontier test for one cell as first written: the reference [`frontier_row`] is
    /// pinned to.
    fn classify(map: &ObstacleMap, i: usize, j: usize) -> bool {
        let n = map.geo.size;
        let idx = j * n + i;
        if !map.is_explored(idx) || !map.is_navigable(idx) || i == 0 || j == 0 || i + 1 >= n || j + 1 >= n {
            return false;
        }
        [idx - 1, idx + 1, idx - n, idx + n].iter().any(|&k| !map.is_explored(k) && !map.is_obstacle(k))
    }

    /// The update as first written: every cell of the rectangle tested on its own.
    fn update_cell_by_cell(f: &mut Frontiers, map: &ObstacleMap, rect: CellRect) {
        let rect = rect.grow(1, map.geo.size);
        for j in rect.j0..=rect.j1 {
            for i in rect.i0..=rect.i1 {
                f.set_flag(j * map.geo.size + i, classify(map, i, j));
            }
        }
        f.group(map.geo);
    }

    proptest::proptest! {
        // Random maps (explored discs and short walls, reaching the map's border), each
        // change followed by an update over a random rectangle or the whole map: the row
        // pass (which sets only the cells of chunks that differ from their flags, rows of
        // one chunk and of two) leaves the flags, the set and the frontier list the
        // per-cell pass leaves.
        #[test]
        fn a_row_at_a_time_is_the_cell_by_cell_update(
            ops in proptest::collection::vec((0u8..4, -1.6f64..1.6, -1.6f64..1.6, 0.05f64..0.7), 1..14),
            rects in proptest::collection::vec((0usize..40, 0usize..40, 0usize..40, 0usize..40, proptest::bool::ANY), 14),
        ) {
            let geo = MapGeometry { size: 40, cell_m: 0.08 };
            let mut m = ObstacleMap::new(geo, ObstacleConfig::default());
            let mut log = ChangeLog::default();
            let (mut rows, mut cells) = (Frontiers::new(geo, FrontierConfig::default()), Frontiers::new(geo, FrontierConfig::default()));
            for (&(kind, x, y, r), &(a, b, c, d, whole)) in ops.iter().zip(&rects) {
                if kind < 3 {
                    m.mark_free_disc(x, y, r, &mut log);
                } else {
                    // A short wall, horizontal or vertical by the radius drawn.
                    for k in 0..6 {
                        let (wx, wy) = if r < 0.35 { (x + k as f64 * 0.08, y) } else { (x, y + k as f64 * 0.08) };
                        if let Some(idx) = geo.cell(wx, wy) {
                            m.add_obstacle(idx, &mut log);
                        }
                    }
                }
                let rect = if whole {
                    CellRect { i0: 0, j0: 0, i1: 39, j1: 39 }
                } else {
                    CellRect { i0: a.min(b), j0: c.min(d), i1: a.max(b), j1: c.max(d) }
                };
                rows.update(&m, rect);
                update_cell_by_cell(&mut cells, &m, rect);
                proptest::prop_assert_eq!(&rows.flag, &cells.flag);
                proptest::prop_assert_eq!(&rows.cells, &cells.cells);
                proptest::prop_assert_eq!(&rows.list, &cells.list);
            }
        }
    }

    #[test]
    fn an_explored_disc_has_one_ring_frontier() {
        let geo = MapGeometry { size: 100, cell_m: 0.05 };
        let mut m = ObstacleMap::new(geo, ObstacleConfig::default());
        let mut log = ChangeLog::default();
        m.mark_free_disc(0.0, 0.0, 1.0, &mut log);
        let mut f = Frontiers::new(geo, FrontierConfig::default());
        f.update(&m, m.known.unwrap());
        assert_eq!(f.list.len(), 1);
        let fr = &f.list[0];
        // The midpoint lies on the ring, about 1 m from the centre.
        let r = (fr.x * fr.x + fr.y * fr.y).sqrt();
        assert!((r - 1.0).abs() < 0.1, "midpoint at radius {r}");
    }

    #[test]
    fn walls_close_frontiers() {
        let geo = MapGeometry { size: 100, cell_m: 0.05 };
        let mut m = ObstacleMap::new(geo, ObstacleConfig::default());
        let mut log = ChangeLog::default();
        m.mark_free_disc(0.0, 0.0, 1.0, &mut log);
        // A ring of obstacles just outside the explored disc closes everything.
        for k in 0..720 {
            let a = k as f64 * std::f64::consts::TAU / 720.0;
            for r in [1.05, 1.1] {
                if let Some(idx) = geo.cell(r * crate::math::cos(a), r * crate::math::sin(a)) {
                    m.add_obstacle(idx, &mut log);
                }
            }
        }
        let mut f = Frontiers::new(geo, FrontierConfig::default());
        f.update(&m, m.known.unwrap());
        assert!(f.list.is_empty(), "{:?}", f.list);
    }
}
