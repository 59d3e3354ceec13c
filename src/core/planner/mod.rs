//! The planner: shortest paths over the obstacle map from the agent's cell, for the
//! navigator (which path to follow) and for exploration (which frontier is nearest, which
//! goal is reachable). Shortest paths from the agent's cell over the obstacle map,
//! restricted to the known area grown by a margin, with integer costs (5 straight, 7
//! diagonal — √2 to 1 %), a penalty for cells in the inflated margin (the agent may start
//! inside it, and narrow doorways pass through it) and obstacles impassable. Unexplored
//! cells are passable (optimistic planning; what is hidden is seen before it is reached).
//!
//! Dial's bucket queue keeps planning O(cells in the region) with no floating point and no
//! heap. The region is copied into a local grid with a one-cell obstacle border, so the
//! search needs no bounds tests; its buffers keep the largest region's size, so a plan
//! allocates nothing.
//!
//! The answers are those of the reference search: Dijkstra from the agent's cell, run
//! until every target the plan names (every frontier, the approach waypoints) is settled.
//! How much of the region is searched for them is the planner's own business:
//! - The search is lazy: it advances only as far as the questions asked of it need ("the
//!   nearest of these frontiers" stops once no other of them can cost less).
//! - It is aimed: the first question's targets key the search by cost + the octile
//!   distance to them (A*, a consistent lower bound), so a frontier across the known area
//!   is reached by searching toward it, not the whole disc of its distance around the
//!   agent. Costs of targets and the paths descending them are exact in any such order;
//!   a question about a cell that is not a target (whose answer is the reference's
//!   tentative cost where it stopped) turns the plan into the reference search, from the
//!   start again.
//! - A plan from the very inputs of the search under way — the agent turned in place, and
//!   nothing in the region's classes or the set of targets changed — goes on with that
//!   search instead of starting it again.
//!
//! Each is property-tested against the reference search run to its end (`tests.rs`).
//!
//! This file holds the plan (the region copied, the targets flagged, the reuse test) and
//! the questions (`cost_m`, `nearest`, `path_to`), which advance the search only as far
//! as their answers need; `search.rs` holds the two searches they advance, in their order.

use crate::core::grid::CellRect;
use crate::core::obstacle_map::{ObstacleMap, OBSTACLE};

mod search;
#[cfg(test)]
mod tests;

const STRAIGHT: u32 = 5;
const DIAGONAL: u32 = 7;
const INFLATED_PENALTY: u32 = 30;
const BUCKETS: usize = 64;
/// A move lands `STRAIGHT`, `DIAGONAL`, or either plus the penalty beyond the bucket being
/// emptied: within the ring of buckets (Dial's queue needs no move to reach past it), and
/// in four buckets distinct from each other and from it, as `advance` takes them. An
/// unnamed constant: the compiler evaluates it, so a cost that breaks this fails the build.
const _: () = {
    let w = [STRAIGHT, DIAGONAL, STRAIGHT + INFLATED_PENALTY, DIAGONAL + INFLATED_PENALTY];
    let mut a = 0;
    while a < w.len() {
        assert!((w[a] as usize) < BUCKETS, "a move reaches past the ring of buckets");
        assert!(!(w[a] as usize).is_multiple_of(BUCKETS), "a move stays in its bucket");
        let mut b = a + 1;
        while b < w.len() {
            assert!(w[a] as usize % BUCKETS != w[b] as usize % BUCKETS, "two moves share a bucket");
            b += 1;
        }
        a += 1;
    }
    // An aimed search's key (distance + lower bound) grows by a move's cost plus at most
    // its base cost: still within the ring.
    assert!(((DIAGONAL + INFLATED_PENALTY + DIAGONAL) as usize) < BUCKETS, "an aimed move reaches past the ring");
};

pub struct Planner {
    map_size: usize,
    /// The plan's region copied into a local grid with a one-cell border of obstacles, so
    /// the search needs no bounds test: per cell its class
    /// ([`FREE`](crate::core::obstacle_map::FREE),
    /// [`INFLATED`](crate::core::obstacle_map::INFLATED), [`OBSTACLE`]) in the low bits,
    /// and the flags [`TARGET_BIT`], [`SETTLED_BIT`] and [`QUERY_BIT`].
    cls: Vec<u8>,
    /// Distance in cost units per local cell; `u32::MAX` where the search did not reach.
    dist: Vec<u32>,
    /// Local grid width (region width + 2).
    stride: usize,
    buckets: Vec<Vec<u32>>,
    pub region: Option<CellRect>,
    pub start: Option<usize>,
    path: Vec<u32>,
    search: Search,
    /// How many distinct targets the plan flagged inside its region.
    targets_inside: usize,
    /// How the search orders its pops: aimed at the first question's targets, or by
    /// distance alone (the reference search).
    order: Order,
}

/// The order of a plan's pops. Every answer about a target is its exact planned cost (or
/// the path descending those exact costs), whatever the order: a search keyed by any
/// consistent lower bound settles each cell at its exact cost, as Dijkstra's does. The
/// answers about other cells are the reference search's tentative costs where it stopped
/// (the last target settled), which only that search's own order gives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Order {
    /// Nothing asked yet: the queue holds the start at distance 0, as the reference's does.
    Unaimed,
    /// A*: keyed by distance + [`Aim::lower_bound`] to the targets of the first question
    /// (a frontier far across the known area is reached by searching toward it, not the
    /// whole disc of its distance around the agent).
    Aimed(Aim),
    /// Dijkstra by distance alone, from the start again: what a question about a cell
    /// that is not a target needs.
    Reference,
}

/// The box (local cells, inclusive) around the cells a search is aimed at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Aim {
    i0: i32,
    j0: i32,
    i1: i32,
    j1: i32,
}

impl Aim {
    /// A lower bound on the planned cost from local cell (i, j) to any cell of the box: the
    /// octile distance to it in cost units (5 per straight, 7 per diagonal cell — a move
    /// costs at least that, and obstacles only add). It changes by at most a move's base
    /// cost from one cell to its neighbour, so it is consistent, and it is 0 on the box.
    #[inline]
    fn lower_bound(&self, i: i32, j: i32) -> u32 {
        let dx = (self.i0 - i).max(i - self.i1).max(0) as u32;
        let dy = (self.j0 - j).max(j - self.j1).max(0) as u32;
        STRAIGHT * dx.max(dy) + (DIAGONAL - STRAIGHT) * dx.min(dy)
    }
}

/// Where a paused search stands; resuming continues the exact sequence of pops an
/// uninterrupted search makes.
#[derive(Debug, Clone, Copy, Default)]
struct Search {
    /// The distance of the bucket being emptied.
    d: u32,
    /// Queue entries not yet popped (stale ones included).
    pending: usize,
    /// Targets not yet settled, plus one when a target lies outside the region.
    remaining: usize,
    remaining_outside: usize,
    /// Every target in the region is settled: the search is over (it stops there, as an
    /// eager search would, so cells beyond keep tentative costs).
    finished: bool,
}

impl Search {
    fn over(&self) -> bool {
        self.finished || self.pending == 0
    }
}

/// When [`Planner::advance`] pauses (besides the search being over).
#[derive(Debug, Clone, Copy)]
enum Until {
    /// After expanding the first settled cell that carries [`QUERY_BIT`].
    Query,
    /// Once every cell at distance ≤ the bound is settled.
    Past(u32),
    /// Only when the search is over.
    Over,
}

const CLASS: u8 = 0x0f;
const TARGET_BIT: u8 = 0x80;
const SETTLED_BIT: u8 = 0x40;
const QUERY_BIT: u8 = 0x20;
const UNREACHED: u32 = u32::MAX;

impl Planner {
    pub fn new(cells: usize) -> Self {
        let map_size = (cells as f64).sqrt().round() as usize;
        // Room for the largest region (the whole map plus its border) up front, so a plan
        // never reallocates; pages the search never touches are never made resident.
        let most = (map_size + 2) * (map_size + 2);
        Planner {
            map_size,
            cls: Vec::with_capacity(most),
            dist: Vec::with_capacity(most),
            stride: 0,
            // A bucket holds the cells of one tentative distance (a level set of the
            // wavefront), a ring no longer than the region's perimeter on open ground:
            // reserved so a growing explored area does not grow them step after step.
            buckets: (0..BUCKETS).map(|_| Vec::with_capacity(4 * (map_size + 2))).collect(),
            region: None,
            start: None,
            path: Vec::new(),
            search: Search { finished: true, ..Search::default() },
            targets_inside: 0,
            order: Order::Unaimed,
        }
    }

    /// Back to the planner [`Planner::new`] makes, its buffers' capacity kept: no plan,
    /// no start, no path (a plan rewrites its grids before it reads them).
    pub fn clear(&mut self) {
        self.cls.clear();
        self.dist.clear();
        self.stride = 0;
        for b in &mut self.buckets {
            b.clear();
        }
        self.region = None;
        self.start = None;
        self.path.clear();
        self.search = Search { finished: true, ..Search::default() };
        self.targets_inside = 0;
        self.order = Order::Unaimed;
    }

    /// Which state differs from `o`'s, if any (tests: a cleared planner against a new one).
    #[cfg(test)]
    pub(crate) fn differs_from(&self, o: &Planner) -> Option<&'static str> {
        let (a, b) = (&self.search, &o.search);
        crate::core::grid::first_failed([
            ("grids", self.cls == o.cls && self.dist == o.dist && self.stride == o.stride),
            ("buckets", self.buckets == o.buckets),
            ("region", self.region == o.region && self.start == o.start && self.targets_inside == o.targets_inside),
            ("order", self.order == o.order),
            ("path", self.path == o.path),
            (
                "search",
                (a.d, a.pending, a.remaining, a.remaining_outside, a.finished)
                    == (b.d, b.pending, b.remaining, b.remaining_outside, b.finished),
            ),
        ])
    }

    /// The local index of a map cell, when it lies in the plan's region.
    #[inline]
    fn local(&self, idx: usize) -> Option<usize> {
        let r = self.region?;
        let (i, j) = (idx % self.map_size, idx / self.map_size);
        (i >= r.i0 && i <= r.i1 && j >= r.j0 && j <= r.j1).then(|| (j - r.j0 + 1) * self.stride + (i - r.i0 + 1))
    }

    /// The map cell of a local index inside the region.
    #[inline]
    fn global(&self, l: usize) -> usize {
        let r = self.region.expect("a plan exists");
        (r.j0 + l / self.stride - 1) * self.map_size + r.i0 + l % self.stride - 1
    }

    /// Starts a plan from `start` over the known area + margin. The search runs lazily:
    /// each question ([`Planner::cost_m`], [`Planner::nearest`], [`Planner::path_to`])
    /// advances it only as far as its answer needs, and the answer is the one a search run
    /// to its end gives. That end: with `targets`, once every target cell is settled (their
    /// costs and paths are then exact; other cells may hold tentative costs); without, the
    /// whole region. [`Planner::finish`] runs it to that end at once.
    pub fn plan(&mut self, map: &ObstacleMap, start: usize, margin: usize, targets: &[u32]) {
        let n = map.geo.size;
        let (si, sj) = (start % n, start / n);
        let base = map.known.unwrap_or(CellRect { i0: si, j0: sj, i1: si, j1: sj });
        let region = base.union(&CellRect { i0: si, j0: sj, i1: si, j1: sj }).grow(margin, n);
        if self.map_size == n && self.same_inputs(map, region, start, targets) {
            // The search from these inputs is the one under way: it goes on from where
            // it stands (every answer is the finished search's either way).
            return;
        }
        self.map_size = n;
        self.region = Some(region);
        self.start = Some(start);
        let (rw, rh) = (region.i1 - region.i0 + 1, region.j1 - region.j0 + 1);
        let stride = rw + 2;
        self.stride = stride;
        let cells = stride * (rh + 2);
        // Fill the local grid (capacity is kept between plans: no allocation once the
        // largest region has been seen).
        self.cls.clear();
        self.cls.resize(cells, OBSTACLE);
        self.dist.clear();
        self.dist.resize(cells, UNREACHED);
        let class = map.classes();
        for j in 0..rh {
            let src = (region.j0 + j) * n + region.i0;
            let dst = (j + 1) * stride + 1;
            self.cls[dst..dst + rw].copy_from_slice(&class[src..src + rw]);
        }
        // Targets outside the region are never settled: the search then covers it all.
        let mut remaining = 0usize;
        let mut outside = false;
        for &t in targets {
            match self.local(t as usize) {
                Some(l) if self.cls[l] & TARGET_BIT == 0 => {
                    self.cls[l] |= TARGET_BIT;
                    remaining += 1;
                }
                Some(_) => {}
                None => outside = true,
            }
        }
        self.targets_inside = remaining;
        self.begin_search((sj - region.j0 + 1) * stride + (si - region.i0 + 1), outside as usize);
    }

    /// The queue holding the start alone at distance 0, nothing asked yet: what a plan
    /// begins its search with, once its grids hold the region with its targets flagged
    /// and no cell reached.
    fn begin_search(&mut self, s0: usize, remaining_outside: usize) {
        for b in &mut self.buckets {
            b.clear();
        }
        self.dist[s0] = 0;
        self.buckets[0].push(s0 as u32);
        let remaining = self.targets_inside + remaining_outside;
        self.search = Search { d: 0, pending: 1, remaining, remaining_outside, finished: false };
        self.order = Order::Unaimed;
    }

    /// Whether a plan from these inputs is the search under way: the same region and start,
    /// the region's classes as they were copied, and the same targets (as a set: the search
    /// reads a target's flag, not the list's order or repeats). A new plan from such inputs
    /// would build exactly the grids and the queue this search began with, so the agent
    /// turning in place on a map that did not change goes on with its search instead.
    fn same_inputs(&mut self, map: &ObstacleMap, region: CellRect, start: usize, targets: &[u32]) -> bool {
        if self.region != Some(region) || self.start != Some(start) {
            return false;
        }
        let (n, stride) = (map.geo.size, self.stride);
        let (rw, rh) = (region.i1 - region.i0 + 1, region.j1 - region.j0 + 1);
        let class = map.classes();
        // The class bits of the local grid are the copy (a search writes only flags). A
        // row's differences or-ed together, not a test per cell: the loop vectorises.
        let same_classes = (0..rh).all(|j| {
            let src = (region.j0 + j) * n + region.i0;
            let dst = (j + 1) * stride + 1;
            self.cls[dst..dst + rw].iter().zip(&class[src..src + rw]).fold(0u8, |d, (&l, &m)| d | ((l & CLASS) ^ m)) == 0
        });
        if !same_classes {
            return false;
        }
        // Every target flagged, and as many distinct ones inside as the plan flagged (each
        // counted once through the query flag, which no search leaves set), and one outside
        // exactly when the plan had one.
        let (mut inside, mut outside, mut flagged) = (0usize, false, true);
        for &t in targets {
            match self.local(t as usize) {
                Some(l) if self.cls[l] & TARGET_BIT == 0 => flagged = false,
                Some(l) if self.cls[l] & QUERY_BIT == 0 => {
                    self.cls[l] |= QUERY_BIT;
                    inside += 1;
                }
                Some(_) => {}
                None => outside = true,
            }
        }
        self.mark(targets, false);
        flagged && inside == self.targets_inside && outside as usize == self.search.remaining_outside
    }

    /// Runs the search to its end (see [`Planner::plan`]): the reference search's, since
    /// its end is what the costs of cells other than targets are read from.
    pub fn finish(&mut self) {
        self.restart_as_reference();
        self.advance(Until::Over);
    }

    /// Advances the search until local cell `l` has the cost the finished reference
    /// search gives it: a target until it is settled (its exact cost, in any order), any
    /// other cell until the reference search is over.
    fn resolve(&mut self, l: usize) {
        // (An aimed search may have settled a cell the reference leaves tentative.)
        if self.cls[l] & TARGET_BIT == 0 {
            self.restart_as_reference();
        }
        if self.cls[l] & SETTLED_BIT != 0 {
            return;
        }
        self.aim_at(&[self.global(l) as u32]);
        if self.exhausted() {
            return;
        }
        if self.cls[l] & TARGET_BIT != 0 {
            self.cls[l] |= QUERY_BIT;
            self.advance_in_order(Until::Query);
            self.cls[l] &= !QUERY_BIT;
        } else {
            self.advance(Until::Over);
        }
    }

    /// Planned cost to a cell, in metres-equivalent (cost units / 5 × cell size).
    pub fn cost_m(&mut self, idx: usize, cell_m: f64) -> Option<f64> {
        let l = self.local(idx)?;
        self.resolve(l);
        (self.dist[l] != UNREACHED).then(|| self.dist[l] as f64 / STRAIGHT as f64 * cell_m)
    }

    /// The reachable cell of `cells` with the least planned cost (ties → lower map index),
    /// or None when none is reachable: what ranking every cell by [`Planner::cost_m`]
    /// gives, found by searching only until the nearest of them is settled and no other
    /// can cost as little.
    pub fn nearest(&mut self, cells: &[u32]) -> Option<u32> {
        if cells.is_empty() {
            return None;
        }
        let mut all_targets = true;
        for &c in cells {
            match self.local(c as usize) {
                Some(l) if self.cls[l] & TARGET_BIT != 0 => {}
                _ => all_targets = false,
            }
        }
        if !all_targets {
            // Only targets are settled early; rank the finished search's costs instead.
            self.finish();
            let key = |p: &Planner, c: u32| p.local(c as usize).map(|l| p.dist[l]).filter(|&d| d != UNREACHED);
            return cells.iter().copied().filter_map(|c| key(self, c).map(|d| (d, c))).min().map(|(_, c)| c);
        }
        fn locals<'a>(p: &'a Planner, cells: &'a [u32]) -> impl Iterator<Item = usize> + 'a {
            cells.iter().filter_map(|&c| p.local(c as usize))
        }
        self.aim_at(cells);
        let least_settled = |p: &Planner| locals(p, cells).filter(|&l| p.cls[l] & SETTLED_BIT != 0).map(|l| p.dist[l]).min();
        if least_settled(self).is_none() && !self.exhausted() {
            self.mark(cells, true);
            self.advance_in_order(Until::Query);
            self.mark(cells, false);
        }
        let bound = least_settled(self)?;
        // Every cell of the group not settled must cost more than the least settled one:
        // the search goes on until its key says so (in the reference order, past the
        // bound; aimed, past the bound plus the cell's lower bound).
        let past = locals(self, cells)
            .filter(|&l| self.cls[l] & SETTLED_BIT == 0 && self.least_cost(l) <= bound)
            .map(|l| bound + self.aim_bound(l))
            .max();
        if let Some(past) = past {
            self.advance_in_order(Until::Past(past));
        }
        let least = least_settled(self)?;
        cells
            .iter()
            .copied()
            .filter(|&c| self.local(c as usize).is_some_and(|l| self.cls[l] & SETTLED_BIT != 0 && self.dist[l] == least))
            .min()
    }

    fn mark(&mut self, cells: &[u32], on: bool) {
        for &c in cells {
            if let Some(l) = self.local(c as usize) {
                if on {
                    self.cls[l] |= QUERY_BIT;
                } else {
                    self.cls[l] &= !QUERY_BIT;
                }
            }
        }
    }

    /// The path from the start to `goal` (start first), by steepest descent of the
    /// distance field; empty when unreachable. Each step goes to the neighbour of least
    /// cost (ties → lower map index): in the reference search, every cost below the
    /// goal's is exact where it stops; an aimed one goes on until each step's neighbours
    /// not settled are known to cost more than the one taken.
    pub fn path_to(&mut self, goal: usize) -> &[u32] {
        self.path.clear();
        let Some(mut c) = self.local(goal) else {
            return &self.path;
        };
        self.resolve(c);
        if self.dist[c] == UNREACHED {
            return &self.path;
        }
        self.path.push(self.global(c) as u32);
        let stride = self.stride;
        while self.dist[c] > 0 {
            // Neighbours in row-major order, so ties go to the lower map index, as the
            // local grid keeps the map's order.
            let around = [c - stride - 1, c - stride, c - stride + 1, c - 1, c + 1, c + stride - 1, c + stride, c + stride + 1];
            let mut best = c;
            if let Order::Aimed(_) = self.order {
                loop {
                    best = c;
                    for k in around {
                        if self.cls[k] & SETTLED_BIT != 0 && (self.dist[k], k) < (self.dist[best], best) {
                            best = k;
                        }
                    }
                    // A neighbour not settled could still cost less (or as much, at a lower
                    // index): search on until its cost + bound is known to be above.
                    let (v, b) = (self.dist[best], best);
                    let past = around
                        .iter()
                        .filter(|&&k| self.cls[k] & SETTLED_BIT == 0)
                        .filter(|&&k| {
                            let least = self.least_cost(k);
                            least < v || (least == v && k < b)
                        })
                        .map(|&k| v + self.aim_bound(k))
                        .max();
                    match past {
                        Some(past) => self.advance_in_order(Until::Past(past)),
                        None => break,
                    }
                }
            } else {
                for k in around {
                    if (self.dist[k], k) < (self.dist[best], best) {
                        best = k;
                    }
                }
            }
            if best == c {
                break;
            }
            c = best;
            self.path.push(self.global(c) as u32);
        }
        self.path.reverse();
        &self.path
    }
}
