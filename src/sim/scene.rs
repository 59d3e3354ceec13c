//! A generated house plus what is derived from it once: a room lookup grid and the
//! navigability grid (agent radius inflated) with geodesic distance fields.
//!
//! Geodesic distances are shortest paths on the 8-connected 5 cm navigability grid
//! (steps of 5 cm and 5√2 cm), which overestimates the true Euclidean-in-free-space
//! shortest path by at most ≈ 8 % on diagonal-free stretches and much less in practice;
//! they are used for SPL's ℓ and for distance-to-goal (docs/metrics.md).

use crate::sim::category::{ObjectClass, RoomType};
use crate::sim::house::{House, Rect};
use crate::task::Category;
pub const AGENT_RADIUS: f64 = 0.18;
pub const AGENT_HEIGHT: f64 = 0.88;
pub const NAV_CELL: f64 = 0.05;
pub const SUCCESS_RADIUS: f64 = 1.0;

pub struct Scene {
    pub house: House,
    room_grid: Vec<u8>,
    room_w: usize,
    room_h: usize,
    pub nav: NavGrid,
}

const ROOM_CELL: f64 = 0.1;

/// Not a cell of the room lookup grid ([`Scene::room_cell_lanes`] off the grid).
pub(crate) const NO_CELL: usize = usize::MAX;

/// A grid code's room type, Hallway where the code names none (`RoomType::from_code`'s
/// None), as a code: what [`Scene::room_code_at`] reads.
const ROOM_OR_HALLWAY: [u8; 256] = {
    let mut t = [RoomType::Hallway as u8; 256];
    let mut c = 0;
    while c < RoomType::ALL.len() {
        t[c] = RoomType::ALL[c] as u8;
        c += 1;
    }
    t
};

impl Scene {
    pub fn generate(seed: u64) -> Scene {
        Scene::new(House::generate(seed))
    }

    pub fn new(house: House) -> Scene {
        let room_w = (house.width / ROOM_CELL).ceil() as usize + 1;
        let room_h = (house.height / ROOM_CELL).ceil() as usize + 1;
        let mut room_grid = vec![u8::MAX; room_w * room_h];
        for j in 0..room_h {
            for i in 0..room_w {
                let (x, y) = ((i as f64 + 0.5) * ROOM_CELL, (j as f64 + 0.5) * ROOM_CELL);
                if let Some(r) = house.room_at(x, y) {
                    room_grid[j * room_w + i] = r.kind.code();
                }
            }
        }
        let nav = NavGrid::build(&house);
        Scene { house, room_grid, room_w, room_h, nav }
    }

    /// Room type at a floor point (O(1), 10 cm lookup grid).
    #[inline]
    pub fn room_type_at(&self, x: f64, y: f64) -> Option<RoomType> {
        RoomType::from_code(self.room_grid[self.room_cell(x, y)?])
    }

    /// [`Self::room_cell`], `NO_CELL` where it is None: the same cell, computed without a
    /// branch, a load or a saturating conversion, so that a loop over many points (the
    /// renderer's floor rows) compiles to vector instructions; [`Self::room_code_at`]
    /// reads the room there (test `the_branch_free_room_lookup_is_room_type_at`).
    #[inline(always)]
    pub(crate) fn room_cell_lanes(&self, x: f64, y: f64) -> usize {
        use crate::math::trunc_i64_lanes;
        // As `room_cell`: off the grid below zero, else the cell the truncations name.
        let (i, j) = (trunc_i64_lanes(x * (1.0 / ROOM_CELL)) as usize, trunc_i64_lanes(y * (1.0 / ROOM_CELL)) as usize);
        let on = !(x < 0.0 || y < 0.0) & (i < self.room_w) & (j < self.room_h);
        if on {
            j.wrapping_mul(self.room_w).wrapping_add(i)
        } else {
            NO_CELL
        }
    }

    /// The room type's code at a cell [`Self::room_cell_lanes`] gave, Hallway off the
    /// grid and where the grid names no room: `room_type_at(..).unwrap_or(Hallway)`.
    #[inline]
    pub(crate) fn room_code_at(&self, cell: usize) -> u8 {
        match self.room_grid.get(cell) {
            Some(&code) => ROOM_OR_HALLWAY[code as usize],
            None => RoomType::Hallway.code(),
        }
    }

    /// The lookup grid's cell (its index in `room_grid`) holding a floor point, None off
    /// the grid.
    #[inline]
    fn room_cell(&self, x: f64, y: f64) -> Option<usize> {
        if x < 0.0 || y < 0.0 {
            return None;
        }
        // A multiply, not a division: this runs for every rendered pixel. The products are
        // ≥ 0 or NaN here, where `as i64` is `as usize` (both truncate, both take NaN to 0,
        // and a product past i64::MAX is past the grid either way) in fewer instructions:
        // x86-64 converts to a signed integer in one, to an unsigned one in several.
        let (i, j) = ((x * (1.0 / ROOM_CELL)) as i64 as usize, (y * (1.0 / ROOM_CELL)) as i64 as usize);
        // The index only on the grid: off it, `j * room_w` may overflow.
        (i < self.room_w && j < self.room_h).then(|| j * self.room_w + i)
    }

    /// [`Self::room_cell`] as first written, converting straight to `usize` (tests: what
    /// it is pinned to).
    #[cfg(test)]
    fn room_cell_reference(&self, x: f64, y: f64) -> Option<usize> {
        if x < 0.0 || y < 0.0 {
            return None;
        }
        let (i, j) = ((x * (1.0 / ROOM_CELL)) as usize, (y * (1.0 / ROOM_CELL)) as usize);
        if i >= self.room_w || j >= self.room_h {
            return None;
        }
        Some(j * self.room_w + i)
    }

    /// True when a disc of the agent's radius at (x, y) touches nothing.
    pub fn disc_free(&self, x: f64, y: f64) -> bool {
        self.house.blocking(AGENT_HEIGHT).all(|p| p.rect.distance(x, y) >= AGENT_RADIUS)
            && x > 0.0
            && y > 0.0
            && x < self.house.width
            && y < self.house.height
    }

    /// Footprints of every instance of the target category.
    pub fn goal_rects(&self, target: Category) -> Vec<Rect> {
        self.house.objects_of(ObjectClass::of(target)).map(|o| o.rect).collect()
    }

    /// Euclidean distance from a point to the nearest instance of the category.
    pub fn euclidean_to(&self, target: Category, x: f64, y: f64) -> f64 {
        self.goal_rects(target).iter().map(|r| r.distance(x, y)).fold(f64::INFINITY, f64::min)
    }

    /// Geodesic distance field to the success region of `target` (every free cell within
    /// 1.0 m of an instance's footprint).
    pub fn goal_field(&self, target: Category) -> DistanceField {
        self.nav.distance_field(&self.goal_cells(target))
    }

    /// The success region of `target`: the free cells within 1.0 m of an instance's
    /// footprint (the sources of [`Scene::goal_field`]).
    fn goal_cells(&self, target: Category) -> Vec<usize> {
        let rects = self.goal_rects(target);
        let nav = &self.nav;
        let within = |i: usize| {
            nav.free[i] && {
                let (x, y) = nav.center(i);
                rects.iter().any(|r| r.distance(x, y) <= SUCCESS_RADIUS)
            }
        };
        // A cell whose centre lies within the radius of a footprint lies in that
        // footprint's box grown by the radius and one more cell, so only those boxes are
        // tested (with the same test), not the whole house: the cells the scan of every
        // cell finds (test `the_success_region_is_the_scan_of_every_cell`), ascending.
        let mut cells = Vec::new();
        for r in &rects {
            let b = r.expand(SUCCESS_RADIUS + NAV_CELL);
            let row = cells_across(b.x0, b.x1, nav.x0, nav.w);
            for j in cells_across(b.y0, b.y1, nav.y0, nav.h) {
                cells.extend((j * nav.w + row.start..j * nav.w + row.end).filter(|&c| within(c)));
            }
        }
        cells.sort_unstable();
        cells.dedup();
        cells
    }
}

/// The cells of one axis of the nav grid (`n` cells from `origin`) that the interval
/// [a, b] overlaps, clipped to the grid (empty when it lies outside).
fn cells_across(a: f64, b: f64, origin: f64, n: usize) -> std::ops::Range<usize> {
    (((a - origin) / NAV_CELL).floor().max(0.0) as usize)..((((b - origin) / NAV_CELL).ceil()) as usize).min(n)
}

/// Free cells for the agent's disc, on a 5 cm grid over the house.
pub struct NavGrid {
    pub x0: f64,
    pub y0: f64,
    pub w: usize,
    pub h: usize,
    pub free: Vec<bool>,
}

impl NavGrid {
    fn build(house: &House) -> NavGrid {
        let (x0, y0) = (-0.3, -0.3);
        let w = ((house.width + 0.6) / NAV_CELL).ceil() as usize;
        let h = ((house.height + 0.6) / NAV_CELL).ceil() as usize;
        let mut free = vec![false; w * h];
        for j in 0..h {
            for i in 0..w {
                let (x, y) = (x0 + (i as f64 + 0.5) * NAV_CELL, y0 + (j as f64 + 0.5) * NAV_CELL);
                free[j * w + i] = x > AGENT_RADIUS && y > AGENT_RADIUS && x < house.width - AGENT_RADIUS && y < house.height - AGENT_RADIUS;
            }
        }
        for p in house.blocking(AGENT_HEIGHT) {
            let r = p.rect.expand(AGENT_RADIUS);
            let cols = cells_across(r.x0, r.x1, x0, w);
            for j in cells_across(r.y0, r.y1, y0, h) {
                for i in cols.clone() {
                    let (x, y) = (x0 + (i as f64 + 0.5) * NAV_CELL, y0 + (j as f64 + 0.5) * NAV_CELL);
                    if p.rect.distance(x, y) < AGENT_RADIUS {
                        free[j * w + i] = false;
                    }
                }
            }
        }
        NavGrid { x0, y0, w, h, free }
    }

    pub fn center(&self, i: usize) -> (f64, f64) {
        (self.x0 + ((i % self.w) as f64 + 0.5) * NAV_CELL, self.y0 + ((i / self.w) as f64 + 0.5) * NAV_CELL)
    }

    pub fn cell(&self, x: f64, y: f64) -> Option<usize> {
        let i = ((x - self.x0) / NAV_CELL).floor();
        let j = ((y - self.y0) / NAV_CELL).floor();
        if i < 0.0 || j < 0.0 || i as usize >= self.w || j as usize >= self.h {
            return None;
        }
        Some(j as usize * self.w + i as usize)
    }

    /// Multi-source Dijkstra over free cells, 8-connected, no corner cutting.
    ///
    /// The queue is a ring of buckets of width W = half the shortest step: bucket b holds
    /// the cells whose tentative distance lies in [b·W, (b+1)·W). A step adds at least
    /// 2·W, so when the queue reaches bucket b nothing can still lower a distance in it
    /// (every cell that could is in bucket b or later, and adds a step), and the order in
    /// which a bucket is emptied cannot change a distance: each cell's distance is the
    /// least, over its neighbours, of the neighbour's distance plus the step — the fixed
    /// point a binary heap reaches too, bit for bit (test
    /// `bucketed_distances_are_the_binary_heaps`), with no O(log n) pop.
    pub fn distance_field(&self, sources: &[usize]) -> DistanceField {
        const RING: usize = 8;
        let mut dist = vec![f64::INFINITY; self.free.len()];
        let scale = 2.0 / NAV_CELL;
        let bucket = |d: f64| (d * scale) as usize;
        let mut ring: [Vec<u32>; RING] = Default::default();
        let mut pending = 0usize;
        for &s in sources {
            dist[s] = 0.0;
            ring[0].push(s as u32);
            pending += 1;
        }
        let mut b = 0usize;
        while pending > 0 {
            while let Some(c) = ring[b % RING].pop() {
                pending -= 1;
                let c = c as usize;
                let d = dist[c];
                // An entry left from before the cell's distance fell to an earlier bucket.
                if bucket(d) != b {
                    continue;
                }
                self.for_each_step(c, |n, step| {
                    let nd = d + step;
                    if nd < dist[n] {
                        dist[n] = nd;
                        // At most ⌈diag/W⌉ = 3 buckets ahead: the ring never wraps onto
                        // a bucket still in use.
                        ring[bucket(nd) % RING].push(n as u32);
                        pending += 1;
                    }
                });
            }
            b += 1;
        }
        DistanceField { dist }
    }

    /// The moves out of free cell `c`: to each free 8-neighbour, with its length (one cell
    /// straight, √2 cells diagonal), no diagonal cutting the corner of a blocked cell.
    #[inline]
    fn for_each_step(&self, c: usize, mut step: impl FnMut(usize, f64)) {
        let diag = NAV_CELL * std::f64::consts::SQRT_2;
        let w = self.w;
        // A house's grid has far fewer than 2³² cells: a 32-bit division, several times
        // quicker than a 64-bit one on the machines of docs/performance.md.
        let (ci, cj) = match (u32::try_from(c), u32::try_from(w)) {
            (Ok(c32), Ok(w32)) => ((c32 % w32) as usize, (c32 / w32) as usize),
            _ => (c % w, c / w),
        };
        if ci >= 1 && cj >= 1 && ci + 1 < w && cj + 1 < self.h {
            // Inside the border every neighbour exists: the moves of the loop below, in
            // its order, without its bounds tests.
            let free = &self.free;
            let (e, west, s, n) = (c + 1, c - 1, c + w, c - w);
            for k in [e, west, s, n] {
                if free[k] {
                    step(k, NAV_CELL);
                }
            }
            // (1, 1), (1, −1), (−1, 1), (−1, −1): the target, then the two cells at its corner.
            for (k, a, b) in [(s + 1, e, s), (n + 1, e, n), (s - 1, west, s), (n - 1, west, n)] {
                if free[k] && free[a] && free[b] {
                    step(k, diag);
                }
            }
            return;
        }
        self.bounded_steps(ci, cj, step);
    }

    /// [`NavGrid::for_each_step`] for the cell in column `ci`, row `cj`, every neighbour
    /// tested against the grid's bounds (the border's cells; and, in tests, the reference
    /// for every cell).
    fn bounded_steps(&self, ci: usize, cj: usize, mut step: impl FnMut(usize, f64)) {
        let diag = NAV_CELL * std::f64::consts::SQRT_2;
        let (ci, cj) = (ci as isize, cj as isize);
        for (di, dj) in [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)] {
            let (ni, nj) = (ci + di, cj + dj);
            if ni < 0 || nj < 0 || ni as usize >= self.w || nj as usize >= self.h {
                continue;
            }
            let n = nj as usize * self.w + ni as usize;
            if !self.free[n] {
                continue;
            }
            if di != 0 && dj != 0 {
                let a = cj as usize * self.w + ni as usize;
                let b = nj as usize * self.w + ci as usize;
                if !self.free[a] || !self.free[b] {
                    continue;
                }
                step(n, diag);
            } else {
                step(n, NAV_CELL);
            }
        }
    }
}

/// Geodesic distances (metres) from a source set to every cell; ∞ where unreachable.
pub struct DistanceField {
    pub dist: Vec<f64>,
}

impl DistanceField {
    /// Distance at a world point: its own cell, or the nearest free cell within 15 cm
    /// (plus the offset) when the point sits in the inflated margin.
    pub fn at(&self, nav: &NavGrid, x: f64, y: f64) -> f64 {
        let Some(c) = nav.cell(x, y) else {
            return f64::INFINITY;
        };
        if self.dist[c].is_finite() {
            return self.dist[c];
        }
        let (ci, cj) = ((c % nav.w) as isize, (c / nav.w) as isize);
        let mut best = f64::INFINITY;
        for dj in -3..=3isize {
            for di in -3..=3isize {
                let (ni, nj) = (ci + di, cj + dj);
                if ni < 0 || nj < 0 || ni as usize >= nav.w || nj as usize >= nav.h {
                    continue;
                }
                let n = nj as usize * nav.w + ni as usize;
                let (nx, ny) = nav.center(n);
                let off = ((nx - x) * (nx - x) + (ny - y) * (ny - y)).sqrt();
                best = best.min(self.dist[n] + off);
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::cmp::Reverse;
    use std::collections::BinaryHeap;

    proptest! {
        // The room cell found through `i64` is the one found straight through `usize` at
        // every point:
        // inside and outside the house, on the lookup grid's lines, past it, at ±0, NaN,
        // infinities and values past i64::MAX and u64::MAX.
        #[test]
        fn the_room_cell_is_the_reference_cell_everywhere(
            seed in 0u64..6,
            points in proptest::collection::vec((-2.0f64..25.0, -2.0f64..25.0), 1..64),
            k in 0usize..300,
        ) {
            let scene = Scene::generate(seed);
            for (x, y) in points_and_edges(&scene, points, k) {
                prop_assert_eq!(scene.room_cell(x, y), scene.room_cell_reference(x, y), "at ({}, {})", x, y);
            }
        }

        // The same points: the renderer's floor rows read the room without a branch.
        #[test]
        fn the_branch_free_room_lookup_is_room_type_at(
            seed in 0u64..6,
            points in proptest::collection::vec((-2.0f64..25.0, -2.0f64..25.0), 1..64),
            k in 0usize..300,
        ) {
            let scene = Scene::generate(seed);
            for (x, y) in points_and_edges(&scene, points, k) {
                let room = scene.room_type_at(x, y).unwrap_or(RoomType::Hallway);
                let cell = scene.room_cell_lanes(x, y);
                prop_assert_eq!(cell, scene.room_cell(x, y).unwrap_or(NO_CELL), "at ({}, {})", x, y);
                prop_assert_eq!(scene.room_code_at(cell), room.code(), "at ({}, {})", x, y);
            }
        }
    }

    /// `points`, and every edge a room lookup has: the special values (±0, NaN,
    /// infinities, values past i64::MAX and u64::MAX) on either axis, the grid line `k`,
    /// the floats either side of it and a hair below it (whose product falls just short of
    /// the line's integer), and the house's far corner.
    fn points_and_edges(scene: &Scene, points: Vec<(f64, f64)>, k: usize) -> Vec<(f64, f64)> {
        let special = [0.0, -0.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e19, 2e19, 1e300, f64::MAX, f64::MIN_POSITIVE, -1e-300];
        let on_line = (k as f64) * ROOM_CELL;
        let mut all = points;
        all.extend(special.iter().flat_map(|&s| [(s, 1.0), (1.0, s), (s, s)]));
        let below = f64::from_bits(on_line.to_bits().saturating_sub(1));
        let above = f64::from_bits(on_line.to_bits() + 1);
        let hair = (k as f64 - 1e-9) * ROOM_CELL;
        for v in [on_line, below, above, hair] {
            all.extend([(v, v), (v, 3.0), (3.0, v)]);
        }
        all.push((scene.house.width, scene.house.height));
        all
    }

    /// A distance ordered by `total_cmp` in every comparison: the heap's `<=` (`PartialOrd`)
    /// and its `cmp` (`Ord`) must agree, which a derived `PartialOrd` on an `f64` would not
    /// for −0 and +0 (equal there, ordered by `total_cmp`).
    #[derive(Clone, Copy)]
    struct Ord64(f64);
    impl PartialEq for Ord64 {
        fn eq(&self, o: &Self) -> bool {
            self.cmp(o).is_eq()
        }
    }
    impl Eq for Ord64 {}
    impl PartialOrd for Ord64 {
        fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
            Some(self.cmp(o))
        }
    }
    impl Ord for Ord64 {
        fn cmp(&self, o: &Self) -> std::cmp::Ordering {
            self.0.total_cmp(&o.0)
        }
    }

    /// The field as it was computed before the bucket ring: Dijkstra over a binary heap
    /// (the reference the ring is pinned to).
    fn distance_field_by_heap(nav: &NavGrid, sources: &[usize]) -> Vec<f64> {
        let mut dist = vec![f64::INFINITY; nav.free.len()];
        let mut heap = BinaryHeap::new();
        for &s in sources {
            dist[s] = 0.0;
            heap.push(Reverse((Ord64(0.0), s)));
        }
        while let Some(Reverse((Ord64(d), c))) = heap.pop() {
            if d > dist[c] {
                continue;
            }
            // The moves are the field's own; what the test pins is the queue.
            nav.for_each_step(c, |n, step| {
                let nd = d + step;
                if nd < dist[n] {
                    dist[n] = nd;
                    heap.push(Reverse((Ord64(nd), n)));
                }
            });
        }
        dist
    }

    /// A `w`×`h` grid with about `blocked` % of its cells blocked, from `seed`.
    fn random_grid(w: usize, h: usize, blocked: u32, seed: u64) -> NavGrid {
        let mut state = seed | 1;
        let mut free = vec![false; w * h];
        for f in free.iter_mut() {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            *f = (state % 100) as u32 >= blocked;
        }
        NavGrid { x0: 0.0, y0: 0.0, w, h, free }
    }

    proptest! {
        // Every free cell of random grids (its border's free cells too): the moves the
        // unchecked inside path makes are the bounds-tested loop's, in its order.
        #[test]
        fn the_inside_moves_are_the_bounds_tested_moves(w in 1usize..40, h in 1usize..40, blocked in 0u32..70, seed in any::<u64>()) {
            let nav = random_grid(w, h, blocked, seed);
            for c in (0..w * h).filter(|&c| nav.free[c]) {
                let (mut fast, mut slow) = (Vec::new(), Vec::new());
                nav.for_each_step(c, |n, d| fast.push((n, d.to_bits())));
                nav.bounded_steps(c % w, c / w, |n, d| slow.push((n, d.to_bits())));
                prop_assert_eq!(fast, slow, "cell {} of {}×{}", c, w, h);
            }
        }

        // Random grids (open, cluttered, walled into parts) and source sets: every cell's
        // distance, unreachable ones included, is the heap's to the bit.
        #[test]
        fn bucketed_distances_are_the_binary_heaps(
            w in 2usize..60,
            h in 2usize..60,
            blocked in 0u32..70,
            seed in any::<u64>(),
            sources in proptest::collection::vec(any::<usize>(), 1..6),
        ) {
            let nav = random_grid(w, h, blocked, seed);
            let sources: Vec<usize> = sources.iter().map(|s| s % (w * h)).filter(|&s| nav.free[s]).collect();
            let want = distance_field_by_heap(&nav, &sources);
            let got = nav.distance_field(&sources).dist;
            prop_assert!(want.iter().zip(&got).all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }

    #[test]
    fn the_success_region_is_the_scan_of_every_cell() {
        // Houses as generated, and with every object out of its usual room.
        let misplaced = crate::eval::episodes::generate_with(4, 5, Some(1.0)).episodes.into_iter().map(|e| (e.scene_seed, e.scene()));
        for (seed, scene) in [0u64, 3, 7, 2024, 99].into_iter().map(|s| (s, Scene::generate(s))).chain(misplaced) {
            for target in Category::ALL {
                let rects = scene.goal_rects(target);
                let nav = &scene.nav;
                let want: Vec<usize> = (0..nav.free.len())
                    .filter(|&i| {
                        let (x, y) = nav.center(i);
                        nav.free[i] && rects.iter().any(|r| r.distance(x, y) <= SUCCESS_RADIUS)
                    })
                    .collect();
                assert_eq!(scene.goal_cells(target), want, "house {seed}, {target:?}");
            }
        }
    }

    #[test]
    fn every_builtin_goal_field_is_the_binary_heaps() {
        for seed in [0u64, 3, 2024] {
            let scene = Scene::generate(seed);
            for target in Category::ALL {
                let want = distance_field_by_heap(&scene.nav, &scene.goal_cells(target));
                let got = scene.goal_field(target).dist;
                assert!(want.iter().zip(&got).all(|(a, b)| a.to_bits() == b.to_bits()), "house {seed}, {target:?}");
            }
        }
    }
}
