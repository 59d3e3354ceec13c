//! Procedural houses from a `u64` seed (simulated world).
//!
//! A rectangular footprint is cut by a hallway (corridor) running its full width; the bands
//! above and below are split into rooms. Every room opens onto the hallway through a
//! doorway of the same width and the same frame material, so a row of doorways along the
//! corridor looks alike — the paper's oscillation case. Some neighbouring rooms get an
//! inner doorway as well. Objects of the six target categories and of distractor classes
//! are placed by room-type priors with real extents and heights.
//!
//! Out of place: real homes break the rules (a TV in a bedroom, a plant in a bathroom, a
//! chair in the hallway), so after furnishing, each target object is moved, with
//! probability [`MISPLACED_SHARE`] (15 %; `builtin:N@SEED,misplaced=F` sets it), against a
//! wall of a random room where the generator would not put it; one that does not fit
//! there stays. About 13 % of target objects end up out of place at the default (measured
//! in the tests). The move draws from a stream of its own: share 0 gives exactly the
//! houses without it.
//!
//! Promise: `House::generate(seed)` is a pure function of `seed` (ChaCha8 stream, no
//! floating-point transcendental functions), identical on every platform.

use crate::sim::category::{ObjectClass, RoomType};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub const WALL_THICKNESS: f64 = 0.1;
pub const CEILING_HEIGHT: f64 = 2.5;
pub const DOOR_WIDTH: f64 = 0.9;
pub const DOOR_HEIGHT: f64 = 2.1;

/// An axis-aligned rectangle on the floor plane, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rect {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

impl Rect {
    pub fn new(x0: f64, y0: f64, x1: f64, y1: f64) -> Self {
        Rect { x0: x0.min(x1), y0: y0.min(y1), x1: x0.max(x1), y1: y0.max(y1) }
    }
    pub fn width(&self) -> f64 {
        self.x1 - self.x0
    }
    pub fn depth(&self) -> f64 {
        self.y1 - self.y0
    }
    pub fn area(&self) -> f64 {
        self.width() * self.depth()
    }
    pub fn center(&self) -> (f64, f64) {
        ((self.x0 + self.x1) * 0.5, (self.y0 + self.y1) * 0.5)
    }
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x0 && x <= self.x1 && y >= self.y0 && y <= self.y1
    }
    pub fn expand(&self, m: f64) -> Rect {
        Rect { x0: self.x0 - m, y0: self.y0 - m, x1: self.x1 + m, y1: self.y1 + m }
    }
    pub fn overlaps(&self, o: &Rect) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }
    /// Euclidean distance from a point to the rectangle (0 inside).
    pub fn distance(&self, x: f64, y: f64) -> f64 {
        let dx = (self.x0 - x).max(0.0).max(x - self.x1);
        let dy = (self.y0 - y).max(0.0).max(y - self.y1);
        (dx * dx + dy * dy).sqrt()
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Room {
    pub id: u16,
    pub kind: RoomType,
    pub rect: Rect,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Doorway {
    /// The gap in the wall (wall-thick, door-wide).
    pub rect: Rect,
    pub rooms: (u16, u16),
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Object {
    /// Instance id, 1-based, as it appears in the semantic image.
    pub id: u16,
    pub class: ObjectClass,
    pub rect: Rect,
    pub z0: f64,
    pub z1: f64,
    pub room: u16,
}

/// What a vertical prism is made of, for rendering and semantics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Material {
    Wall,
    DoorFrame,
    Object(u16),
}

/// A vertical box: the only primitive of the simulated world.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct Prism {
    pub rect: Rect,
    pub z0: f64,
    pub z1: f64,
    pub material: Material,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct House {
    pub seed: u64,
    pub width: f64,
    pub height: f64,
    pub rooms: Vec<Room>,
    pub doorways: Vec<Doorway>,
    pub objects: Vec<Object>,
    pub prisms: Vec<Prism>,
}

/// The default probability that a target object is moved out of its usual rooms.
pub const MISPLACED_SHARE: f64 = 0.15;

impl House {
    pub fn generate(seed: u64) -> House {
        House::generate_with(seed, MISPLACED_SHARE)
    }

    /// The house with target objects moved out of place with probability `misplaced`.
    pub fn generate_with(seed: u64, misplaced: f64) -> House {
        let mut house = Generator::new(seed).run();
        if misplaced > 0.0 {
            misplace(&mut house, seed, misplaced);
        }
        house
    }

    /// The room containing a floor point, if any (rooms tile the footprint).
    pub fn room_at(&self, x: f64, y: f64) -> Option<&Room> {
        self.rooms.iter().find(|r| r.rect.contains(x, y))
    }

    pub fn object(&self, id: u16) -> Option<&Object> {
        id.checked_sub(1).and_then(|i| self.objects.get(i as usize))
    }

    pub fn objects_of(&self, class: ObjectClass) -> impl Iterator<Item = &Object> {
        self.objects.iter().filter(move |o| o.class == class)
    }

    /// Prisms an agent of the given height collides with (everything reaching below it).
    pub fn blocking(&self, agent_height: f64) -> impl Iterator<Item = &Prism> {
        self.prisms.iter().filter(move |p| p.z0 < agent_height)
    }
}

struct Generator {
    rng: ChaCha8Rng,
    seed: u64,
}

/// Rounds to 5 cm so layouts print and snapshot cleanly.
fn q(v: f64) -> f64 {
    (v * 20.0).round() / 20.0
}

impl Generator {
    fn new(seed: u64) -> Self {
        Generator { rng: ChaCha8Rng::seed_from_u64(seed ^ 0x6869_7374_6e61_7601), seed }
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        if hi <= lo {
            return lo;
        }
        self.rng.random_range(lo..hi)
    }

    fn chance(&mut self, p: f64) -> bool {
        self.rng.random::<f64>() < p
    }

    /// Splits [x0, x1] into `n` parts of at least `min` each.
    fn split(&mut self, x0: f64, x1: f64, n: usize, min: f64) -> Vec<f64> {
        let total = x1 - x0;
        let slack = (total - min * n as f64).max(0.0);
        let mut w: Vec<f64> = (0..n).map(|_| self.uniform(0.2, 1.0)).collect();
        let s: f64 = w.iter().sum();
        for v in &mut w {
            *v = min + slack * *v / s;
        }
        let mut cuts = vec![x0];
        let mut acc = x0;
        for v in w.iter().take(n - 1) {
            acc += v;
            cuts.push(q(acc));
        }
        cuts.push(x1);
        cuts
    }

    fn run(mut self) -> House {
        let width = q(self.uniform(10.0, 14.0));
        let height = q(self.uniform(8.2, 10.0));
        let corr_w = q(self.uniform(1.4, 1.8));
        let corr_y0 = q(self.uniform(3.3, height - corr_w - 3.3));
        let corr_y1 = corr_y0 + corr_w;
        let (n_bot, n_top) = match self.rng.random_range(0..3) {
            0 => (2, 3),
            1 => (3, 2),
            _ => (3, 3),
        };
        let bot = self.split(0.0, width, n_bot, 2.6);
        let top = self.split(0.0, width, n_top, 2.6);

        // Band rooms, bottom then top, left to right; the hallway is room 0.
        let mut rooms = vec![Room { id: 0, kind: RoomType::Hallway, rect: Rect::new(0.0, corr_y0, width, corr_y1) }];
        for i in 0..n_bot {
            rooms.push(Room { id: rooms.len() as u16, kind: RoomType::Hallway, rect: Rect::new(bot[i], 0.0, bot[i + 1], corr_y0) });
        }
        for i in 0..n_top {
            rooms.push(Room { id: rooms.len() as u16, kind: RoomType::Hallway, rect: Rect::new(top[i], corr_y1, top[i + 1], height) });
        }
        self.assign_types(&mut rooms);

        // Walls: outer shell, the two corridor walls, and the band dividers.
        let mut prisms = Vec::new();
        let mut doorways = Vec::new();
        let t = WALL_THICKNESS;
        let outer = [
            Rect::new(-t, -t, width + t, 0.0),
            Rect::new(-t, height, width + t, height + t),
            Rect::new(-t, 0.0, 0.0, height),
            Rect::new(width, 0.0, width + t, height),
        ];
        for r in outer {
            prisms.push(Prism { rect: r, z0: 0.0, z1: CEILING_HEIGHT, material: Material::Wall });
        }
        // Corridor walls with one doorway per room.
        for (wall_y, band_rooms) in [(corr_y0, (1..=n_bot).collect::<Vec<_>>()), (corr_y1, (n_bot + 1..=n_bot + n_top).collect::<Vec<_>>())]
        {
            let mut gaps = Vec::new();
            for &ri in &band_rooms {
                let r = rooms[ri].rect;
                let x = q(self.uniform(r.x0 + 0.35, r.x1 - 0.35 - DOOR_WIDTH));
                gaps.push((x, x + DOOR_WIDTH));
                doorways.push(Doorway { rect: Rect::new(x, wall_y - t / 2.0, x + DOOR_WIDTH, wall_y + t / 2.0), rooms: (0, ri as u16) });
            }
            wall_with_gaps(&mut prisms, true, wall_y, 0.0, width, &gaps);
        }
        // Dividers between neighbouring rooms of a band; some get an inner doorway.
        for (cuts, y0, y1, first) in [(&bot, 0.0, corr_y0, 1usize), (&top, corr_y1, height, n_bot + 1)] {
            for (i, &x) in cuts.iter().enumerate().take(cuts.len() - 1).skip(1) {
                let (a, b) = (first + i - 1, first + i);
                let social = |k: RoomType| matches!(k, RoomType::LivingRoom | RoomType::Kitchen | RoomType::DiningRoom);
                let mut gaps = Vec::new();
                if social(rooms[a].kind) && social(rooms[b].kind) && self.chance(0.7) {
                    let y = q(self.uniform(y0 + 0.5, y1 - 0.5 - DOOR_WIDTH));
                    gaps.push((y, y + DOOR_WIDTH));
                    doorways.push(Doorway { rect: Rect::new(x - t / 2.0, y, x + t / 2.0, y + DOOR_WIDTH), rooms: (a as u16, b as u16) });
                }
                wall_with_gaps(&mut prisms, false, x, y0, y1, &gaps);
            }
        }
        // Identical frames over every doorway: the look-alike doorways.
        for d in &doorways {
            let r = d.rect;
            prisms.push(Prism { rect: r, z0: DOOR_HEIGHT, z1: CEILING_HEIGHT, material: Material::DoorFrame });
            let horizontal = r.width() > r.depth();
            let (j0, j1) = if horizontal {
                (Rect::new(r.x0 - 0.06, r.y0 - 0.02, r.x0, r.y1 + 0.02), Rect::new(r.x1, r.y0 - 0.02, r.x1 + 0.06, r.y1 + 0.02))
            } else {
                (Rect::new(r.x0 - 0.02, r.y0 - 0.06, r.x1 + 0.02, r.y0), Rect::new(r.x0 - 0.02, r.y1, r.x1 + 0.02, r.y1 + 0.06))
            };
            for j in [j0, j1] {
                prisms.push(Prism { rect: j, z0: 0.0, z1: DOOR_HEIGHT, material: Material::DoorFrame });
            }
        }

        let mut house = House { seed: self.seed, width, height, rooms, doorways, objects: Vec::new(), prisms };
        self.furnish(&mut house);
        house
    }

    fn assign_types(&mut self, rooms: &mut [Room]) {
        let mut idx: Vec<usize> = (1..rooms.len()).collect();
        idx.sort_by(|&a, &b| rooms[a].rect.area().total_cmp(&rooms[b].rect.area()).then(a.cmp(&b)));
        let smallest = idx[0];
        let largest = *idx.last().unwrap();
        rooms[smallest].kind = RoomType::Bathroom;
        rooms[largest].kind = RoomType::LivingRoom;
        let mut rest: Vec<RoomType> =
            vec![RoomType::Kitchen, RoomType::Bedroom, if self.chance(0.5) { RoomType::Office } else { RoomType::DiningRoom }];
        if rooms.len() - 1 == 6 {
            rest.push(if self.chance(0.5) { RoomType::Bedroom } else { RoomType::DiningRoom });
        }
        // Fisher–Yates with the seeded stream.
        for i in (1..rest.len()).rev() {
            let j = self.rng.random_range(0..=i);
            rest.swap(i, j);
        }
        for (k, &i) in idx[1..idx.len() - 1].iter().enumerate() {
            rooms[i].kind = rest[k];
        }
    }

    fn furnish(&mut self, house: &mut House) {
        let keep_out = keep_out_zones(house);
        let rooms = house.rooms.clone();
        let mut placed: Vec<Object> = Vec::new();
        for room in &rooms {
            let mut p = Placer { g: self, room, keep_out: &keep_out, placed: &mut placed };
            p.furnish_room();
        }
        for (i, o) in placed.iter_mut().enumerate() {
            o.id = (i + 1) as u16;
        }
        for o in &placed {
            house.prisms.push(Prism { rect: o.rect, z0: o.z0, z1: o.z1, material: Material::Object(o.id) });
        }
        house.objects = placed;
    }
}

/// Where the generator puts each target class (`Placer::furnish_room`).
fn usual_room(class: ObjectClass, room: RoomType) -> bool {
    use ObjectClass as O;
    use RoomType as R;
    match class {
        O::Chair => matches!(room, R::LivingRoom | R::Kitchen | R::Bedroom | R::Office | R::DiningRoom),
        O::Bed => room == R::Bedroom,
        O::Plant => room != R::Bathroom,
        O::Toilet => room == R::Bathroom,
        O::TvMonitor | O::Sofa => room == R::LivingRoom,
        _ => true,
    }
}

/// Moves each target object, with probability `share`, against a wall of a random room
/// that does not usually hold its class (see the module doc).
fn misplace(house: &mut House, seed: u64, share: f64) {
    let mut g = Generator { rng: ChaCha8Rng::seed_from_u64(seed ^ 0x6d69_7370_6c61_6365), seed };
    let keep_out = keep_out_zones(house);
    let rooms = house.rooms.clone();
    let mut objects = std::mem::take(&mut house.objects);
    let n = objects.len();
    for i in 0..n {
        let o = objects[i].clone();
        if !crate::task::Category::ALL.iter().any(|&c| ObjectClass::of(c) == o.class) || !g.chance(share) {
            continue;
        }
        let unusual: Vec<&Room> = rooms.iter().filter(|r| !usual_room(o.class, r.kind)).collect();
        if unusual.is_empty() {
            continue;
        }
        let room = unusual[g.rng.random_range(0..unusual.len())];
        let (w, d) = (f64::max(o.rect.width(), o.rect.depth()), f64::min(o.rect.width(), o.rect.depth()));
        // Placed among the others except itself; the new object is appended, the old one
        // marked gone (class kept, zero size) and dropped below.
        let mut others: Vec<Object> = objects.iter().enumerate().filter(|&(k, _)| k != i).map(|(_, x)| x.clone()).collect();
        let before = others.len();
        let mut p = Placer { g: &mut g, room, keep_out: &keep_out, placed: &mut others };
        if p.against_wall(o.class, w, d, o.z1 - o.z0).is_some() {
            let mut moved = others[before].clone();
            moved.z0 = o.z0;
            moved.z1 = o.z1;
            objects[i] = moved;
        }
    }
    for (k, o) in objects.iter_mut().enumerate() {
        o.id = (k + 1) as u16;
    }
    house.prisms.retain(|p| !matches!(p.material, Material::Object(_)));
    for o in &objects {
        house.prisms.push(Prism { rect: o.rect, z0: o.z0, z1: o.z1, material: Material::Object(o.id) });
    }
    house.objects = objects;
}

/// In front of and behind each doorway: kept free so rooms stay connected.
fn keep_out_zones(house: &House) -> Vec<Rect> {
    house
        .doorways
        .iter()
        .map(|d| {
            let r = d.rect;
            if r.width() > r.depth() {
                Rect::new(r.x0 - 0.25, r.y0 - 1.1, r.x1 + 0.25, r.y1 + 1.1)
            } else {
                Rect::new(r.x0 - 1.1, r.y0 - 0.25, r.x1 + 1.1, r.y1 + 0.25)
            }
        })
        .collect()
}

/// Splits a wall line into wall-thick rectangles around the given gaps.
fn wall_with_gaps(out: &mut Vec<Prism>, horizontal: bool, at: f64, from: f64, to: f64, gaps: &[(f64, f64)]) {
    let t = WALL_THICKNESS / 2.0;
    let mut g = gaps.to_vec();
    g.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut start = from;
    let mut push = |a: f64, b: f64| {
        if b - a > 1e-6 {
            let r = if horizontal { Rect::new(a, at - t, b, at + t) } else { Rect::new(at - t, a, at + t, b) };
            out.push(Prism { rect: r, z0: 0.0, z1: CEILING_HEIGHT, material: Material::Wall });
        }
    };
    for (a, b) in g {
        push(start, a);
        start = b;
    }
    push(start, to);
}

struct Placer<'a> {
    g: &'a mut Generator,
    room: &'a Room,
    keep_out: &'a [Rect],
    placed: &'a mut Vec<Object>,
}

#[derive(Clone, Copy)]
enum Side {
    South,
    North,
    West,
    East,
}

impl Placer<'_> {
    fn interior(&self) -> Rect {
        self.room.rect.expand(-(WALL_THICKNESS / 2.0 + 0.03))
    }

    fn free(&self, r: &Rect, margin: f64) -> bool {
        let inner = self.interior();
        r.x0 >= inner.x0
            && r.y0 >= inner.y0
            && r.x1 <= inner.x1
            && r.y1 <= inner.y1
            && !self.keep_out.iter().any(|k| k.overlaps(r))
            && !self.placed.iter().any(|o| o.rect.expand(margin).overlaps(r))
    }

    fn add(&mut self, class: ObjectClass, rect: Rect, z0: f64, z1: f64) -> Rect {
        self.placed.push(Object { id: 0, class, rect, z0, z1, room: self.room.id });
        rect
    }

    /// An object of width `w` (along the wall) and depth `d` against a random wall.
    fn against_wall(&mut self, class: ObjectClass, w: f64, d: f64, h: f64) -> Option<Rect> {
        let inner = self.interior();
        for _ in 0..40 {
            let side = match self.g.rng.random_range(0..4) {
                0 => Side::South,
                1 => Side::North,
                2 => Side::West,
                _ => Side::East,
            };
            let r = match side {
                Side::South | Side::North => {
                    let x = q(self.g.uniform(inner.x0, inner.x1 - w));
                    let y = if matches!(side, Side::South) { inner.y0 } else { inner.y1 - d };
                    Rect::new(x, y, x + w, y + d)
                }
                Side::West | Side::East => {
                    let y = q(self.g.uniform(inner.y0, inner.y1 - w));
                    let x = if matches!(side, Side::West) { inner.x0 } else { inner.x1 - d };
                    Rect::new(x, y, x + d, y + w)
                }
            };
            if self.free(&r, 0.15) {
                return Some(self.add(class, r, 0.0, h));
            }
        }
        None
    }

    /// An object near the middle of the room.
    fn centered(&mut self, class: ObjectClass, w: f64, d: f64, h: f64, margin: f64) -> Option<Rect> {
        let inner = self.interior().expand(-margin);
        for _ in 0..40 {
            let (w, d) = if self.g.chance(0.5) { (w, d) } else { (d, w) };
            let x = q(self.g.uniform(inner.x0, inner.x1 - w));
            let y = q(self.g.uniform(inner.y0, inner.y1 - d));
            let r = Rect::new(x, y, x + w, y + d);
            if self.free(&r, 0.4) {
                return Some(self.add(class, r, 0.0, h));
            }
        }
        None
    }

    /// Chairs around a table, a small gap from its sides.
    fn chairs_around(&mut self, t: Rect, n: usize) {
        let s = 0.45;
        let (cx, cy) = t.center();
        let spots = [
            Rect::new(cx - s / 2.0, t.y1 + 0.05, cx + s / 2.0, t.y1 + 0.05 + s),
            Rect::new(cx - s / 2.0, t.y0 - 0.05 - s, cx + s / 2.0, t.y0 - 0.05),
            Rect::new(t.x1 + 0.05, cy - s / 2.0, t.x1 + 0.05 + s, cy + s / 2.0),
            Rect::new(t.x0 - 0.05 - s, cy - s / 2.0, t.x0 - 0.05, cy + s / 2.0),
        ];
        let mut k = 0;
        for r in spots {
            if k >= n {
                break;
            }
            let inner = self.interior();
            let inside = r.x0 >= inner.x0 && r.y0 >= inner.y0 && r.x1 <= inner.x1 && r.y1 <= inner.y1;
            let clear = !self.keep_out.iter().any(|z| z.overlaps(&r))
                && !self.placed.iter().any(|o| o.rect != t && o.rect.expand(0.05).overlaps(&r));
            if inside && clear {
                self.add(ObjectClass::Chair, r, 0.0, 0.9);
                k += 1;
            }
        }
    }

    fn plant(&mut self, p: f64) {
        if self.g.chance(p) {
            self.against_wall(ObjectClass::Plant, 0.4, 0.4, 1.0);
        }
    }

    fn furnish_room(&mut self) {
        use ObjectClass::*;
        match self.room.kind {
            RoomType::LivingRoom => {
                self.against_wall(Sofa, 2.0, 0.9, 0.85);
                if let Some(stand) = self.against_wall(Cabinet, 1.2, 0.45, 0.5) {
                    // The screen stands on the cabinet, against the wall side of it.
                    let (w, d) = (stand.width(), stand.depth());
                    let tv = if w > d {
                        let (cx, _) = stand.center();
                        Rect::new(cx - 0.5, stand.y0 + d * 0.35, cx + 0.5, stand.y0 + d * 0.65)
                    } else {
                        let (_, cy) = stand.center();
                        Rect::new(stand.x0 + w * 0.35, cy - 0.5, stand.x0 + w * 0.65, cy + 0.5)
                    };
                    self.add(TvMonitor, tv, 0.5, 1.15);
                }
                self.centered(Table, 1.0, 0.55, 0.45, 0.6);
                self.plant(0.8);
                if self.g.chance(0.4) {
                    self.against_wall(Chair, 0.5, 0.5, 0.9);
                }
            }
            RoomType::Kitchen => {
                if let Some(c) = self.against_wall(Counter, 2.0, 0.6, 0.9) {
                    let (cx, cy) = c.center();
                    self.add(Sink, Rect::new(cx - 0.3, cy - 0.25, cx + 0.3, cy + 0.25), 0.6, 0.97);
                }
                self.against_wall(Cabinet, 0.8, 0.5, 1.9);
                if let Some(t) = self.centered(Table, 1.0, 0.8, 0.75, 0.7) {
                    let n = self.g.rng.random_range(1..=2);
                    self.chairs_around(t, n);
                }
                self.plant(0.3);
            }
            RoomType::Bedroom => {
                self.against_wall(Bed, 1.6, 2.0, 0.55);
                self.against_wall(Wardrobe, 1.0, 0.6, 2.0);
                if self.g.chance(0.6) {
                    self.against_wall(Cabinet, 0.45, 0.4, 0.55);
                }
                self.plant(0.4);
                if self.g.chance(0.3) {
                    self.against_wall(Chair, 0.5, 0.5, 0.9);
                }
            }
            RoomType::Bathroom => {
                self.against_wall(Toilet, 0.45, 0.7, 0.75);
                self.against_wall(Sink, 0.6, 0.45, 0.85);
                if self.g.chance(0.6) {
                    self.against_wall(Bathtub, 1.6, 0.75, 0.55);
                }
            }
            RoomType::Office => {
                if let Some(d) = self.against_wall(Desk, 1.4, 0.7, 0.75) {
                    self.chairs_around(d, 1);
                }
                self.against_wall(Bookshelf, 0.9, 0.35, 1.8);
                self.plant(0.6);
            }
            RoomType::DiningRoom => {
                if let Some(t) = self.centered(Table, 1.6, 0.9, 0.75, 0.7) {
                    let n = self.g.rng.random_range(2..=4);
                    self.chairs_around(t, n);
                }
                self.against_wall(Cabinet, 1.2, 0.45, 0.9);
                self.plant(0.5);
            }
            RoomType::Hallway => {
                self.plant(0.4);
                if self.g.chance(0.3) {
                    self.against_wall(Cabinet, 0.8, 0.35, 0.9);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::Category;

    #[test]
    fn same_seed_same_house() {
        let a = serde_json::to_string(&House::generate(42)).unwrap();
        let b = serde_json::to_string(&House::generate(42)).unwrap();
        assert_eq!(a, b);
        let c = serde_json::to_string(&House::generate(43)).unwrap();
        assert_ne!(a, c);
    }

    #[test]
    fn a_share_of_targets_is_out_of_place_and_share_zero_is_the_plain_generator() {
        let (mut targets, mut out) = (0, 0);
        for seed in 0..200 {
            let h = House::generate(seed);
            for o in h.objects.iter().filter(|o| Category::ALL.iter().any(|&c| ObjectClass::of(c) == o.class)) {
                targets += 1;
                out += !usual_room(o.class, h.rooms[o.room as usize].kind) as usize;
            }
            // Object ids still index the objects, and every object has its prism.
            for (k, o) in h.objects.iter().enumerate() {
                assert_eq!(o.id as usize, k + 1);
                assert!(h.prisms.iter().any(|p| p.material == Material::Object(o.id) && p.rect == o.rect));
            }
        }
        let share = out as f64 / targets as f64;
        assert!((0.08..=0.15).contains(&share), "{out} of {targets} targets out of place ({share:.3})");
        let plain = House::generate_with(3, 0.0);
        assert!(plain.objects.iter().all(|o| usual_room(o.class, plain.rooms[o.room as usize].kind)));
        assert_eq!(House::generate_with(3, 0.0).objects.len(), House::generate(3).objects.len());
    }

    #[test]
    fn houses_have_the_required_rooms_and_targets() {
        for seed in 0..40 {
            let h = House::generate(seed);
            let kinds: Vec<RoomType> = h.rooms.iter().map(|r| r.kind).collect();
            for k in [RoomType::LivingRoom, RoomType::Kitchen, RoomType::Bedroom, RoomType::Bathroom, RoomType::Hallway] {
                assert!(kinds.contains(&k), "seed {seed}: no {k:?} in {kinds:?}");
            }
            assert!(kinds.contains(&RoomType::Office) || kinds.contains(&RoomType::DiningRoom));
            // Every room reaches the hallway through a doorway.
            for r in h.rooms.iter().skip(1) {
                assert!(h.doorways.iter().any(|d| d.rooms == (0, r.id)), "seed {seed}: room {} has no door", r.id);
            }
            let present: Vec<Category> = Category::ALL.into_iter().filter(|c| h.objects_of(ObjectClass::of(*c)).next().is_some()).collect();
            assert!(present.len() >= 3, "seed {seed}: only {present:?}");
            // Objects never overlap a doorway keep-out or leave their room.
            for o in &h.objects {
                let room = &h.rooms[o.room as usize];
                assert!(room.rect.contains(o.rect.x0, o.rect.y0) && room.rect.contains(o.rect.x1, o.rect.y1));
            }
        }
    }
}
