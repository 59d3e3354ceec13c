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
//! Each is property-tested against the reference search run to its end.

use crate::core::grid::CellRect;
use crate::core::obstacle_map::{ObstacleMap, FREE, OBSTACLE};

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
    /// the search needs no bounds test: per cell its class ([`FREE`], [`INFLATED`],
    /// [`OBSTACLE`]) in the low bits, and the flags [`TARGET_BIT`], [`SETTLED_BIT`] and
    /// [`QUERY_BIT`].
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
        let remaining_outside = outside as usize;
        self.targets_inside = remaining;
        for b in &mut self.buckets {
            b.clear();
        }
        let s0 = (sj - region.j0 + 1) * stride + (si - region.i0 + 1);
        self.dist[s0] = 0;
        self.buckets[0].push(s0 as u32);
        self.search = Search { d: 0, pending: 1, remaining: remaining + remaining_outside, remaining_outside, finished: false };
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

    /// The local cell's grid coordinates.
    #[inline]
    fn coords(&self, l: usize) -> (i32, i32) {
        ((l % self.stride) as i32, (l / self.stride) as i32)
    }

    /// Aims a search not yet begun at the box around `cells` (map indices in the region):
    /// the start moves to the bucket of its key. An aimed or reference search stays as it
    /// is (its answers are exact either way; only how far it searches differs).
    fn aim_at(&mut self, cells: &[u32]) {
        if self.order != Order::Unaimed {
            return;
        }
        let mut aim: Option<Aim> = None;
        for l in cells.iter().filter_map(|&c| self.local(c as usize)) {
            let (i, j) = self.coords(l);
            aim = Some(match aim {
                None => Aim { i0: i, j0: j, i1: i, j1: j },
                Some(a) => Aim { i0: a.i0.min(i), j0: a.j0.min(j), i1: a.i1.max(i), j1: a.j1.max(j) },
            });
        }
        let Some(aim) = aim else { return };
        let s0 = self.buckets[0].pop().expect("an unaimed search holds the start alone");
        let (i, j) = self.coords(s0 as usize);
        let key = aim.lower_bound(i, j);
        self.buckets[key as usize % BUCKETS].push(s0);
        self.search.d = key;
        self.order = Order::Aimed(aim);
    }

    /// Turns the plan's search into the reference search, from the start again unless it
    /// is one already: the grids back to what the plan built, the start alone in the queue.
    fn restart_as_reference(&mut self) {
        match self.order {
            Order::Reference => {}
            Order::Unaimed => self.order = Order::Reference,
            Order::Aimed(_) => {
                for c in &mut self.cls {
                    *c &= CLASS | TARGET_BIT;
                }
                self.dist.fill(UNREACHED);
                for b in &mut self.buckets {
                    b.clear();
                }
                let s0 = self.local(self.start.expect("a plan exists")).expect("the start lies in its region");
                self.dist[s0] = 0;
                self.buckets[0].push(s0 as u32);
                let Search { remaining_outside, .. } = self.search;
                let remaining = self.targets_inside + remaining_outside;
                self.search = Search { d: 0, pending: 1, remaining, remaining_outside, finished: false };
                self.order = Order::Reference;
            }
        }
    }

    /// Whether the search can settle nothing more that a question may ask of it: the
    /// reference search ends once every target is settled, an aimed one when its queue is
    /// empty (past the last target it still settles the cells a path's descent compares).
    fn exhausted(&self) -> bool {
        match self.order {
            Order::Reference => self.search.over(),
            _ => self.search.pending == 0,
        }
    }

    /// Advances the search, in its order, until `until` (an unaimed search aims at nothing
    /// first: it is then the reference search).
    fn advance_in_order(&mut self, until: Until) {
        match self.order {
            Order::Aimed(aim) => self.advance_aimed(aim, until),
            Order::Unaimed | Order::Reference => {
                self.order = Order::Reference;
                self.advance(until);
            }
        }
    }

    /// A* over Dial's buckets keyed by distance + the aim's lower bound, from where the
    /// search stands until `until` or its queue is empty. With a consistent bound every
    /// cell is settled at its exact cost, and once the bucket of key `d` is reached every
    /// cell whose cost + bound is below `d` is settled: what the questions' answers rest
    /// on. The same moves, costs and corner rule as [`Self::advance`].
    fn advance_aimed(&mut self, aim: Aim, until: Until) {
        let Planner { cls, dist, buckets, stride, search, .. } = self;
        let stride = *stride;
        let cls = &mut cls[..];
        let dist = &mut dist[..cls.len()];
        let Search { mut d, mut pending, .. } = *search;
        macro_rules! relax {
            ($k:expr, $c:expr, $i:expr, $j:expr, $g:expr) => {{
                let k: usize = $k;
                let c: u8 = $c;
                if c != OBSTACLE {
                    let nd = $g + if c != FREE { INFLATED_PENALTY } else { 0 };
                    if nd < dist[k] {
                        dist[k] = nd;
                        buckets[(nd + aim.lower_bound($i, $j)) as usize % BUCKETS].push(k as u32);
                        pending += 1;
                    }
                }
            }};
        }
        'search: while pending > 0 {
            if let Until::Past(bound) = until {
                if d > bound {
                    break;
                }
            }
            let slot = d as usize % BUCKETS;
            while let Some(c) = buckets[slot].pop() {
                pending -= 1;
                let c = c as usize;
                let (i, j) = ((c % stride) as i32, (c / stride) as i32);
                // A cell's cost only falls, and its key with it: the entry of its least
                // cost is popped first, and the others find it settled.
                if cls[c] & SETTLED_BIT != 0 {
                    continue;
                }
                cls[c] |= SETTLED_BIT;
                let (g, flags) = (dist[c], cls[c]);
                let (e, w, s, no) = (c + 1, c - 1, c + stride, c - stride);
                let (ce, cw, cs, cn) = (cls[e] & CLASS, cls[w] & CLASS, cls[s] & CLASS, cls[no] & CLASS);
                let (be, bw, bs, bn) = (ce == OBSTACLE, cw == OBSTACLE, cs == OBSTACLE, cn == OBSTACLE);
                relax!(e, ce, i + 1, j, g + STRAIGHT);
                relax!(w, cw, i - 1, j, g + STRAIGHT);
                relax!(s, cs, i, j + 1, g + STRAIGHT);
                relax!(no, cn, i, j - 1, g + STRAIGHT);
                if !(be || bs) {
                    relax!(s + 1, cls[s + 1] & CLASS, i + 1, j + 1, g + DIAGONAL);
                }
                if !(be || bn) {
                    relax!(no + 1, cls[no + 1] & CLASS, i + 1, j - 1, g + DIAGONAL);
                }
                if !(bw || bs) {
                    relax!(s - 1, cls[s - 1] & CLASS, i - 1, j + 1, g + DIAGONAL);
                }
                if !(bw || bn) {
                    relax!(no - 1, cls[no - 1] & CLASS, i - 1, j - 1, g + DIAGONAL);
                }
                if flags & QUERY_BIT != 0 && matches!(until, Until::Query) {
                    break 'search;
                }
            }
            d += 1;
        }
        search.d = d;
        search.pending = pending;
    }

    /// A lower bound on local cell `l`'s exact cost, from where the search stands: its
    /// cost when settled; otherwise what the search's key says of every cell not settled
    /// yet (cost + bound ≥ the key being emptied), or nothing below unreachable when the
    /// queue is empty; obstacles are never reached.
    fn least_cost(&self, l: usize) -> u32 {
        if self.cls[l] & SETTLED_BIT != 0 {
            return self.dist[l];
        }
        if self.cls[l] & CLASS == OBSTACLE || self.search.pending == 0 {
            return UNREACHED;
        }
        let Order::Aimed(aim) = self.order else { return self.search.d };
        let (i, j) = self.coords(l);
        self.search.d.saturating_sub(aim.lower_bound(i, j))
    }

    /// Dijkstra over Dial's buckets, from where the search stands until `until` or its
    /// end. Pausing happens only between pops, so the pops are the same in the same order
    /// however often the search pauses.
    fn advance(&mut self, until: Until) {
        let Planner { cls, dist, buckets, stride, search, .. } = self;
        let stride = *stride;
        // One length for both grids, so that a cell's class being in bounds proves its
        // distance is too (one bounds check per neighbour, not two).
        let cls = &mut cls[..];
        let dist = &mut dist[..cls.len()];
        let Search { mut d, mut pending, mut remaining, remaining_outside, mut finished } = *search;
        // Relaxes the move from the cell being expanded (at distance `d`) to `k` at step
        // cost `w`: obstacles (and the border) are impassable, the inflated margin costs
        // extra. `free` and `inflated` are the buckets of distance d + w and
        // d + w + INFLATED_PENALTY.
        // `$c` is `k`'s class, when the caller has it already (a cell's class never
        // changes during a search: only its flags do).
        macro_rules! relax {
            ($k:expr, $w:expr, $free:expr, $inflated:expr) => {{
                let k: usize = $k;
                relax!(k, cls[k] & CLASS, $w, $free, $inflated)
            }};
            ($k:expr, $c:expr, $w:expr, $free:expr, $inflated:expr) => {{
                let k: usize = $k;
                let c: u8 = $c;
                if c != OBSTACLE {
                    let (nd, bucket) = if c != FREE { (d + $w + INFLATED_PENALTY, &mut *$inflated) } else { (d + $w, &mut *$free) };
                    if nd < dist[k] {
                        dist[k] = nd;
                        bucket.push(k as u32);
                        pending += 1;
                    }
                }
            }};
        }
        'search: while !finished && pending > 0 {
            if let Until::Past(bound) = until {
                if d > bound {
                    break;
                }
            }
            // The bucket being emptied and the four a move from it can fill (distance d
            // plus a straight or diagonal step, with or without the penalty), taken once
            // per distance instead of indexed per move: the same pushes into the same
            // buckets in the same order.
            let at = |w: u32| (d + w) as usize % BUCKETS;
            let [current, straight, diagonal, straight_inflated, diagonal_inflated] = buckets
                .get_disjoint_mut([
                    d as usize % BUCKETS,
                    at(STRAIGHT),
                    at(DIAGONAL),
                    at(STRAIGHT + INFLATED_PENALTY),
                    at(DIAGONAL + INFLATED_PENALTY),
                ])
                .expect("the five buckets are distinct (checked at compile time, beside BUCKETS)");
            while let Some(c) = current.pop() {
                pending -= 1;
                let c = c as usize;
                if dist[c] != d {
                    continue;
                }
                cls[c] |= SETTLED_BIT;
                let flags = cls[c];
                if remaining > remaining_outside && flags & TARGET_BIT != 0 {
                    remaining -= 1;
                    if remaining == 0 {
                        finished = true;
                        break 'search;
                    }
                }
                // The moves in a fixed order (it decides which of equal-distance cells is
                // expanded first); a diagonal move may not cut an obstacle's corner.
                let (e, w, s, no) = (c + 1, c - 1, c + stride, c - stride);
                // The four straight neighbours' classes read once, for both the corner
                // test and their moves (a push between could, for all the compiler
                // knows, have written them).
                let (ce, cw, cs, cn) = (cls[e] & CLASS, cls[w] & CLASS, cls[s] & CLASS, cls[no] & CLASS);
                let (be, bw, bs, bn) = (ce == OBSTACLE, cw == OBSTACLE, cs == OBSTACLE, cn == OBSTACLE);
                relax!(e, ce, STRAIGHT, straight, straight_inflated);
                relax!(w, cw, STRAIGHT, straight, straight_inflated);
                relax!(s, cs, STRAIGHT, straight, straight_inflated);
                relax!(no, cn, STRAIGHT, straight, straight_inflated);
                if !(be || bs) {
                    relax!(s + 1, DIAGONAL, diagonal, diagonal_inflated);
                }
                if !(be || bn) {
                    relax!(no + 1, DIAGONAL, diagonal, diagonal_inflated);
                }
                if !(bw || bs) {
                    relax!(s - 1, DIAGONAL, diagonal, diagonal_inflated);
                }
                if !(bw || bn) {
                    relax!(no - 1, DIAGONAL, diagonal, diagonal_inflated);
                }
                if flags & QUERY_BIT != 0 && matches!(until, Until::Query) {
                    break 'search;
                }
            }
            d += 1;
        }
        *search = Search { d, pending, remaining, remaining_outside, finished };
    }

    /// [`Self::advance`] as first written, each move's bucket indexed where it is pushed
    /// (tests: what the per-distance buckets are pinned to).
    #[cfg(test)]
    fn advance_reference(&mut self, until: Until) {
        let Planner { cls, dist, buckets, stride, search, .. } = self;
        let stride = *stride;
        let Search { mut d, mut pending, mut remaining, remaining_outside, mut finished } = *search;
        macro_rules! relax {
            ($k:expr, $w:expr) => {{
                let k: usize = $k;
                let c = cls[k] & CLASS;
                if c != OBSTACLE {
                    let nd = d + $w + if c != FREE { INFLATED_PENALTY } else { 0 };
                    if nd < dist[k] {
                        dist[k] = nd;
                        buckets[nd as usize % BUCKETS].push(k as u32);
                        pending += 1;
                    }
                }
            }};
        }
        'search: while !finished && pending > 0 {
            if let Until::Past(bound) = until {
                if d > bound {
                    break;
                }
            }
            let slot = d as usize % BUCKETS;
            while let Some(c) = buckets[slot].pop() {
                pending -= 1;
                let c = c as usize;
                if dist[c] != d {
                    continue;
                }
                cls[c] |= SETTLED_BIT;
                let flags = cls[c];
                if remaining > remaining_outside && flags & TARGET_BIT != 0 {
                    remaining -= 1;
                    if remaining == 0 {
                        finished = true;
                        break 'search;
                    }
                }
                let (e, w, s, no) = (c + 1, c - 1, c + stride, c - stride);
                let blocked = |k: usize| cls[k] & CLASS == OBSTACLE;
                let (be, bw, bs, bn) = (blocked(e), blocked(w), blocked(s), blocked(no));
                relax!(e, STRAIGHT);
                relax!(w, STRAIGHT);
                relax!(s, STRAIGHT);
                relax!(no, STRAIGHT);
                if !(be || bs) {
                    relax!(s + 1, DIAGONAL);
                }
                if !(be || bn) {
                    relax!(no + 1, DIAGONAL);
                }
                if !(bw || bs) {
                    relax!(s - 1, DIAGONAL);
                }
                if !(bw || bn) {
                    relax!(no - 1, DIAGONAL);
                }
                if flags & QUERY_BIT != 0 && matches!(until, Until::Query) {
                    break 'search;
                }
            }
            d += 1;
        }
        *search = Search { d, pending, remaining, remaining_outside, finished };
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

    /// The aim's lower bound at local cell `l` (0 in the reference order).
    fn aim_bound(&self, l: usize) -> u32 {
        match self.order {
            Order::Aimed(aim) => {
                let (i, j) = self.coords(l);
                aim.lower_bound(i, j)
            }
            _ => 0,
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::grid::{ChangeLog, MapGeometry};
    use crate::core::obstacle_map::ObstacleConfig;
    use proptest::prelude::*;

    fn map(obstacles: &[(usize, usize)]) -> ObstacleMap {
        let geo = MapGeometry { size: 48, cell_m: 0.05 };
        let mut m = ObstacleMap::new(geo, ObstacleConfig::default());
        let mut log = ChangeLog::default();
        m.mark_free_disc(0.0, 0.0, 0.8, &mut log);
        for &(i, j) in obstacles {
            m.add_obstacle(j * geo.size + i, &mut log);
        }
        m
    }

    proptest! {
        // A lazily advanced search answers every question as the search run to its end
        // does: costs of targets and of other cells, the nearest of a group, paths.
        #[test]
        fn lazy_answers_equal_finished_ones(
            obstacles in proptest::collection::vec((8usize..40, 8usize..40), 0..120),
            targets in proptest::collection::vec((6usize..42, 6usize..42), 1..12),
            groups in proptest::collection::vec(proptest::collection::vec(0usize..12, 1..5), 1..4),
            probe in (0usize..48, 0usize..48),
        ) {
            let m = map(&obstacles);
            let n = m.geo.size;
            let start = m.geo.cell(0.0, 0.0).unwrap();
            let targets: Vec<u32> = targets.iter().map(|&(i, j)| (j * n + i) as u32).collect();
            let mut eager = Planner::new(m.geo.cells());
            eager.plan(&m, start, 3, &targets);
            eager.finish();
            let mut lazy = Planner::new(m.geo.cells());
            lazy.plan(&m, start, 3, &targets);
            for g in &groups {
                let cells: Vec<u32> = g.iter().map(|&k| targets[k % targets.len()]).collect();
                let want = cells.iter().copied().filter_map(|c| eager.cost_m(c as usize, 1.0).map(|d| (d, c))).min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))).map(|x| x.1);
                prop_assert_eq!(lazy.nearest(&cells), want);
                if let Some(c) = want {
                    prop_assert_eq!(lazy.path_to(c as usize).to_vec(), eager.path_to(c as usize).to_vec());
                }
            }
            for &t in &targets {
                prop_assert_eq!(lazy.cost_m(t as usize, 0.05), eager.cost_m(t as usize, 0.05));
            }
            let p = probe.1 * n + probe.0;
            prop_assert_eq!(lazy.cost_m(p, 0.05), eager.cost_m(p, 0.05));
            prop_assert_eq!(lazy.path_to(p).to_vec(), eager.path_to(p).to_vec());
            // A group with a cell that is not a target is ranked on the finished search.
            let mixed = [targets[0], p as u32];
            let want = mixed.iter().copied().filter_map(|c| eager.cost_m(c as usize, 1.0).map(|d| (d, c))).min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))).map(|x| x.1);
            let mut fresh = Planner::new(m.geo.cells());
            fresh.plan(&m, start, 3, &targets);
            prop_assert_eq!(fresh.nearest(&mixed), want);
        }
    }

    proptest! {
        // The search takes each distance's buckets once and pushes into them as the
        // reference indexes them per move: after every pause (at a distance, at a queried
        // cell, at its end) both hold the same grids, the same queue entries in the same
        // order and the same search state, over maps with obstacles and their inflated
        // margins (the penalised moves) and targets settled or not.
        #[test]
        fn the_search_pauses_where_the_reference_search_pauses_in_the_same_state(
            obstacles in proptest::collection::vec((8usize..40, 8usize..40), 0..160),
            targets in proptest::collection::vec((2usize..46, 2usize..46), 0..10),
            pauses in proptest::collection::vec((0u8..3, 0u32..400, 2usize..46, 2usize..46), 1..6),
            margin in 0usize..6,
        ) {
            let m = map(&obstacles);
            let n = m.geo.size;
            let start = m.geo.cell(0.0, 0.0).unwrap();
            let targets: Vec<u32> = targets.iter().map(|&(i, j)| (j * n + i) as u32).collect();
            let (mut a, mut b) = (Planner::new(m.geo.cells()), Planner::new(m.geo.cells()));
            a.plan(&m, start, margin, &targets);
            b.plan(&m, start, margin, &targets);
            for &(kind, bound, i, j) in &pauses {
                let until = match kind {
                    0 => Until::Past(bound),
                    1 => Until::Query,
                    _ => Until::Over,
                };
                // A queried cell: a target or any cell of the region.
                let q = if targets.is_empty() || bound % 2 == 0 { (j * n + i) as u32 } else { targets[bound as usize % targets.len()] };
                a.mark(&[q], true);
                b.mark(&[q], true);
                a.advance(until);
                b.advance_reference(until);
                a.mark(&[q], false);
                b.mark(&[q], false);
                prop_assert_eq!(a.differs_from(&b), None, "after {:?}", until);
            }
        }
    }

    /// The answers a planner gives to a round of questions: the nearest of each group,
    /// every target's cost, and a probe cell's cost and path.
    fn answers(p: &mut Planner, targets: &[u32], groups: &[Vec<usize>], probe: usize) -> Vec<String> {
        let mut out = Vec::new();
        for g in groups.iter().filter(|_| !targets.is_empty()) {
            let cells: Vec<u32> = g.iter().map(|&k| targets[k % targets.len()]).collect();
            let near = p.nearest(&cells);
            out.push(format!("nearest {near:?}"));
            if let Some(c) = near {
                out.push(format!("path {:?}", p.path_to(c as usize)));
            }
        }
        for &t in targets {
            out.push(format!("cost {t} {:?}", p.cost_m(t as usize, 0.05)));
        }
        out.push(format!("probe {:?} {:?}", p.cost_m(probe, 0.05), p.path_to(probe)));
        out
    }

    /// The inputs a search depends on, as the tests see them: the region, the start, the
    /// region's classes and the set of targets inside it, and whether one lies outside.
    type Inputs = (Option<CellRect>, Option<usize>, Vec<u8>, std::collections::BTreeSet<usize>, bool);

    fn inputs(fresh: &Planner, m: &ObstacleMap, targets: &[u32]) -> Inputs {
        let r = fresh.region.unwrap();
        let n = m.geo.size;
        let classes = (r.j0..=r.j1).flat_map(|j| m.classes()[j * n + r.i0..=j * n + r.i1].to_vec()).collect();
        let inside = targets.iter().filter_map(|&t| fresh.local(t as usize)).collect();
        let outside = targets.iter().any(|&t| fresh.local(t as usize).is_none());
        (fresh.region, fresh.start, classes, inside, outside)
    }

    proptest! {
        // One planner through a sequence of plans holds, after each round of questions,
        // the state of a new planner asked the same questions since its search began, and
        // gives the same answers: a plan from the inputs of the search under way (an
        // unchanged map and start, the targets the same set in any order or with repeats)
        // goes on with it, and any change — an obstacle, the start, a target more or fewer,
        // one outside — starts a new search.
        #[test]
        fn a_plan_from_the_same_inputs_goes_on_with_the_search_under_way(
            obstacles in proptest::collection::vec((8usize..40, 8usize..40), 0..80),
            targets in proptest::collection::vec((2usize..46, 2usize..46), 1..8),
            plans in proptest::collection::vec((0u8..6, 6usize..42, 6usize..42), 1..7),
            groups in proptest::collection::vec(proptest::collection::vec(0usize..8, 1..4), 0..3),
            questions in 0usize..3,
        ) {
            let mut m = map(&obstacles);
            let n = m.geo.size;
            let mut log = ChangeLog::default();
            let mut start = m.geo.cell(0.0, 0.0).unwrap();
            let mut targets: Vec<u32> = targets.iter().map(|&(i, j)| (j * n + i) as u32).collect();
            let mut kept = Planner::new(m.geo.cells());
            // The inputs of the search under way, and the probes asked of it so far.
            let mut under_way: Option<Inputs> = None;
            let mut asked: Vec<(Vec<u32>, usize)> = Vec::new();
            for (round, &(change, i, j)) in plans.iter().enumerate() {
                match change {
                    0 | 1 => {}
                    2 => m.add_obstacle(j * n + i, &mut log),
                    3 => start = m.geo.cell(0.05 * (i as f64 - 24.0) / 8.0, 0.05 * (j as f64 - 24.0) / 8.0).unwrap(),
                    4 => {
                        targets.reverse();
                        targets.push(targets[0]);
                    }
                    _ => {
                        if i % 2 == 0 && targets.len() > 1 {
                            targets.pop();
                        } else {
                            targets.push((j * n + i) as u32);
                        }
                    }
                }
                kept.plan(&m, start, 3, &targets);
                let mut fresh = Planner::new(m.geo.cells());
                fresh.plan(&m, start, 3, &targets);
                let now = inputs(&fresh, &m, &targets);
                if under_way.as_ref() != Some(&now) {
                    (under_way, asked) = (Some(now), Vec::new());
                }
                // Some rounds ask nothing, so the next plan may meet a search not begun.
                let probe = j * n + i;
                if (round + questions) % 3 != 0 {
                    asked.push((targets.clone(), probe));
                    prop_assert_eq!(answers(&mut kept, &targets, &groups, probe), answers(&mut fresh, &targets, &groups, probe), "round {}", round);
                }
                // The new planner asked what the search under way was asked, round by round
                // (each round's questions are about its own list of targets).
                let mut replay = Planner::new(m.geo.cells());
                replay.plan(&m, start, 3, &targets);
                for (t, p) in &asked {
                    answers(&mut replay, t, &groups, *p);
                }
                // (The last path is an answer's buffer, not the search: not compared.)
                (kept.path, replay.path) = (Vec::new(), Vec::new());
                prop_assert_eq!(kept.differs_from(&replay), None, "round {}", round);
            }
        }
    }

    /// A map with walls: runs of obstacle cells across the known disc, so that paths bend
    /// round them and an aimed search meets dead ends on its way (with the inflated margin
    /// along each wall, the moves that cost extra).
    fn walled(walls: &[(usize, usize, usize, bool)]) -> ObstacleMap {
        let mut m = map(&[]);
        let n = m.geo.size;
        let mut log = ChangeLog::default();
        for &(i, j, len, across) in walls {
            for k in 0..len {
                let (i, j) = if across { (i + k, j) } else { (i, j + k) };
                if i < n && j < n {
                    m.add_obstacle(j * n + i, &mut log);
                }
            }
        }
        m
    }

    proptest! {
        // A search aimed at the first question's targets gives every answer the reference
        // search gives, whatever is asked after, in any order: the nearest of a group, a
        // target's cost and path (exact costs, searched only toward them), and a cell that
        // is not a target (the reference search, from the start again) — over walled maps,
        // from any start, targets inside the region or out.
        #[test]
        fn an_aimed_search_answers_every_question_as_the_reference_search(
            walls in proptest::collection::vec((6usize..42, 6usize..42, 1usize..30, any::<bool>()), 0..7),
            start in (14usize..34, 14usize..34),
            targets in proptest::collection::vec((2usize..46, 2usize..46), 1..10),
            questions in proptest::collection::vec((0u8..5, proptest::collection::vec(0usize..10, 1..4), (0usize..48, 0usize..48)), 1..8),
            margin in 0usize..5,
        ) {
            let m = walled(&walls);
            let n = m.geo.size;
            let start = start.1 * n + start.0;
            let targets: Vec<u32> = targets.iter().map(|&(i, j)| (j * n + i) as u32).collect();
            let mut reference = Planner::new(m.geo.cells());
            reference.plan(&m, start, margin, &targets);
            reference.finish();
            let mut aimed = Planner::new(m.geo.cells());
            aimed.plan(&m, start, margin, &targets);
            for (q, (kind, group, (i, j))) in questions.iter().enumerate() {
                let cells: Vec<u32> = group.iter().map(|&k| targets[k % targets.len()]).collect();
                let (t, cell) = (cells[0] as usize, j * n + i);
                match kind {
                    0 => prop_assert_eq!(aimed.nearest(&cells), reference.nearest(&cells), "question {}", q),
                    1 => prop_assert_eq!(aimed.cost_m(t, 0.05), reference.cost_m(t, 0.05), "question {}", q),
                    2 => prop_assert_eq!(aimed.path_to(t).to_vec(), reference.path_to(t).to_vec(), "question {}", q),
                    3 => prop_assert_eq!(aimed.cost_m(cell, 0.05), reference.cost_m(cell, 0.05), "question {}", q),
                    _ => prop_assert_eq!(aimed.path_to(cell).to_vec(), reference.path_to(cell).to_vec(), "question {}", q),
                }
            }
            // And every target's path at the end, whatever the questions left behind.
            for &t in &targets {
                prop_assert_eq!(aimed.path_to(t as usize).to_vec(), reference.path_to(t as usize).to_vec());
            }
        }
    }

    #[test]
    fn an_aimed_path_breaks_a_tie_with_a_neighbour_not_yet_settled_as_the_reference_does() {
        // Found by the property test above: on the descent from the target, a neighbour
        // the aimed search has not settled costs exactly as much as the settled one taken,
        // at a lower index. Its key says only "no less", so the search must go on until it
        // is settled, and the descent then takes it, as the reference's does.
        let m = walled(&[(19, 19, 1, false)]);
        let n = m.geo.size;
        let (start, target) = (22 * n + 27, 16 * n + 11);
        let mut reference = Planner::new(m.geo.cells());
        reference.plan(&m, start, 0, &[target as u32]);
        reference.finish();
        let mut aimed = Planner::new(m.geo.cells());
        aimed.plan(&m, start, 0, &[target as u32]);
        assert_eq!(aimed.cost_m(target, 0.05), reference.cost_m(target, 0.05));
        assert_eq!(aimed.path_to(target), reference.path_to(target));
    }

    #[test]
    fn a_question_about_one_target_searches_only_toward_it() {
        let m = map(&[]);
        let n = m.geo.size;
        let start = m.geo.cell(0.0, 0.0).unwrap();
        let near = start + 2;
        let far = start + 14 * n;
        let mut p = Planner::new(m.geo.cells());
        p.plan(&m, start, 3, &[near as u32, far as u32]);
        assert_eq!(p.nearest(&[]), None);
        assert_eq!((p.search.d, p.order), (0, Order::Unaimed), "an empty question searches nothing");
        assert_eq!(p.nearest(&[near as u32]), Some(near as u32));
        assert!(matches!(p.order, Order::Aimed(_)), "the first question aims the search");
        // On open ground the cells whose cost + lower bound is the near target's cost are
        // the three on the straight line to it (Dijkstra's would be every cell within 2).
        let settled = p.cls.iter().filter(|&&c| c & SETTLED_BIT != 0).count();
        assert_eq!(settled, 3, "only the straight line to the near target is settled");
        assert_eq!(p.cls[p.local(far).unwrap()] & SETTLED_BIT, 0, "the far target is not settled yet");
        assert_eq!(p.cost_m(far, 0.05), Some(14.0 * 0.05));
        assert!(matches!(p.order, Order::Aimed(_)), "a question about another target goes on with the aimed search");
        // A cell that is not a target is answered by the reference search, from the start.
        assert!(p.cost_m(start + 3 * n, 0.05).is_some());
        assert_eq!(p.order, Order::Reference);
    }
}
