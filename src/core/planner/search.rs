//! The planner's search, apart from the questions that drive it ([`super`]): the
//! reference search (Dijkstra over Dial's buckets, in order of cost) and the aimed one
//! (A* over the same buckets, keyed by cost + the aim's lower bound), each paused and
//! resumed between pops; the aim set by the first question, the restart as the reference
//! search, and what the search's key says of a cell not settled yet.

use super::{
    Aim, Order, Planner, Search, Until, BUCKETS, CLASS, DIAGONAL, INFLATED_PENALTY, QUERY_BIT, SETTLED_BIT, STRAIGHT, TARGET_BIT, UNREACHED,
};
use crate::core::obstacle_map::{FREE, OBSTACLE};

impl Planner {
    /// The local cell's grid coordinates.
    #[inline]
    pub(super) fn coords(&self, l: usize) -> (i32, i32) {
        ((l % self.stride) as i32, (l / self.stride) as i32)
    }

    /// Aims a search not yet begun at the box around `cells` (map indices in the region):
    /// the start moves to the bucket of its key. An aimed or reference search stays as it
    /// is (its answers are exact either way; only how far it searches differs).
    pub(super) fn aim_at(&mut self, cells: &[u32]) {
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
    pub(super) fn restart_as_reference(&mut self) {
        match self.order {
            Order::Reference => {}
            Order::Unaimed => self.order = Order::Reference,
            Order::Aimed(_) => {
                for c in &mut self.cls {
                    *c &= CLASS | TARGET_BIT;
                }
                self.dist.fill(UNREACHED);
                let s0 = self.local(self.start.expect("a plan exists")).expect("the start lies in its region");
                self.begin_search(s0, self.search.remaining_outside);
                self.order = Order::Reference;
            }
        }
    }

    /// Whether the search can settle nothing more that a question may ask of it: the
    /// reference search ends once every target is settled, an aimed one when its queue is
    /// empty (past the last target it still settles the cells a path's descent compares).
    pub(super) fn exhausted(&self) -> bool {
        match self.order {
            Order::Reference => self.search.over(),
            _ => self.search.pending == 0,
        }
    }

    /// Advances the search, in its order, until `until` (an unaimed search aims at nothing
    /// first: it is then the reference search).
    pub(super) fn advance_in_order(&mut self, until: Until) {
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
    pub(super) fn advance_aimed(&mut self, aim: Aim, until: Until) {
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
                // A cell's cost only falls, and its key with it: the entry of its least
                // cost is popped first, and the others find it settled.
                if cls[c] & SETTLED_BIT != 0 {
                    continue;
                }
                let (i, j) = ((c % stride) as i32, (c / stride) as i32);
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
    pub(super) fn least_cost(&self, l: usize) -> u32 {
        if self.cls[l] & SETTLED_BIT != 0 {
            return self.dist[l];
        }
        if self.cls[l] & CLASS == OBSTACLE || self.search.pending == 0 {
            return UNREACHED;
        }
        self.search.d.saturating_sub(self.aim_bound(l))
    }

    /// Dijkstra over Dial's buckets, from where the search stands until `until` or its
    /// end. Pausing happens only between pops, so the pops are the same in the same order
    /// however often the search pauses.
    pub(super) fn advance(&mut self, until: Until) {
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
    pub(super) fn advance_reference(&mut self, until: Until) {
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

    /// The aim's lower bound at local cell `l` (0 in the reference order).
    pub(super) fn aim_bound(&self, l: usize) -> u32 {
        match self.order {
            Order::Aimed(aim) => {
                let (i, j) = self.coords(l);
                aim.lower_bound(i, j)
            }
            _ => 0,
        }
    }
}
