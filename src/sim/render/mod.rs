//! The simulated pinhole RGB-D camera: a column ray caster over vertical prisms.
//!
//! Every image column is one horizontal direction, so the 2-D ray of a column is
//! intersected once with every prism (slab test) and the hits are sorted by distance
//! (pass 1, `Columns::cast`). A pixel of the column meets the first surface of that
//! short list along its own vertical slope `z(r) = h + r·w/n` (`walk`): a side face when
//! `z` at entry lies inside the prism's height range, a top (or bottom) face when the ray
//! crosses the prism's top (bottom) inside it; otherwise the floor or the ceiling.
//!
//! Most of a frame indoors is walls, and down a column the walk's outcome changes at a
//! few rows only: pass 1½ (`runs`) finds, per column, the runs of rows that meet one
//! side face, and those that meet the floor or ceiling without meeting a prism first,
//! exactly (by bisection over the walk's own comparisons). A pixel in a side run is not
//! walked — its face and distance are the run's — and its colour depends on its height
//! only through the texture's z cell (`Face`), so pass 2 cuts each side run into pieces,
//! stretches of rows with one z cell (and skirting), found by testing the rows' heights
//! at a guess from the face's rows per cell (galloping or bisecting on where the guess is
//! wrong), and shades one pixel per piece (`Pieces`); a far face, whose
//! cells span fewer rows than a search costs, is drawn row by row instead, repeating
//! its last pixel while the cell repeats. Pass 2 fills the frame row by row: the row is
//! first a copy of every column's current piece pixel (three slice copies), then the
//! columns drawn row by row are drawn over it — a far face's, a plane run's (not walked:
//! the distance is the plane's), and those elsewhere (prism tops and bottoms) walked and
//! shaded one by one. Where the CPU has AVX-512, a row's plane pixels are instead drawn
//! after the rest, each stretch of neighbouring plane columns at once in vector loops
//! (`plane_rows`; the same bytes). The shading model itself — material, texture, light —
//! is `shading`'s. The cost is O(columns × (prisms + hits · log rows)), a search and a
//! shading per piece, three slice copies per row, a test per far-face pixel and a shading
//! per z cell, floor and ceiling pixel. Figures in docs/performance.md.
//!
//! `reference::Reference` (tests only) is the renderer as it was before any of this —
//! one walk and one shading per pixel, with the shading model in one function — and the
//! tests pin this one to it, byte for byte.
//!
//! Outputs: RGB (shaded, deterministically textured by world position), z-depth clipped
//! to the camera's range as Habitat reports it, and the semantic image.

use crate::math::{cos, sin, Pose2};
use crate::oracle::env::CameraSpec;
use crate::oracle::frame::Frame;
use crate::sim::category::Semantic;
use crate::sim::house::CEILING_HEIGHT;
use crate::sim::scene::Scene;

mod column;
mod pieces;
mod plane_rows;
#[cfg(test)]
pub(crate) mod reference;
mod runs;
mod shading;

use column::{plane, plane_surface, walk, z_at, Hit, Rows, Surface};
use pieces::{prefix_end_near, Pieces, NONE};
use plane_rows::{PlaneRows, RowView};
use shading::{attenuation, colour, floor_int, shade, Face};

/// Reusable scratch buffers, so rendering allocates nothing per frame.
pub struct Renderer {
    /// [`PIECE_ROWS`] (the tests set it to 0 and ∞: every side run in pieces, every one
    /// row by row).
    piece_rows: f64,
    cols: Columns,
    rows: Rows,
    /// Pass 1½'s output: every column's runs, flattened; `run_starts[u]..` is column u.
    runs: Vec<runs::Run>,
    run_starts: Vec<usize>,
    events: Vec<usize>,
    cursors: Vec<Cursor>,
    pieces: Pieces,
    /// Pass 2's plane columns, drawn in stretches where the CPU has AVX-512.
    planes: PlaneRows,
}

impl Default for Renderer {
    fn default() -> Self {
        Renderer {
            piece_rows: PIECE_ROWS,
            cols: Columns::default(),
            rows: Rows::default(),
            runs: Vec::new(),
            run_starts: Vec::new(),
            events: Vec::new(),
            cursors: Vec::new(),
            pieces: Pieces::default(),
            planes: PlaneRows::default(),
        }
    }
}

/// Pass 1's output: every column's 2-D ray and its sorted prism hits.
#[derive(Default)]
struct Columns {
    /// Every column's sorted hits, flattened; `starts[u]..starts[u + 1]` is column u.
    hits: Vec<Hit>,
    starts: Vec<usize>,
    /// Per column: the 2-D direction (dx, dy) and n = |(1, l)|.
    dirs: Vec<(f64, f64, f64)>,
    inv_n: Vec<f64>,
    /// Per prism, the lateral factors its footprint spans in this view ([`lateral_span`]).
    spans: Vec<(f64, f64)>,
}

impl Columns {
    /// Pass 1, per column: intersect its 2-D ray with every prism, sort the hits, drop
    /// those behind the first floor-to-ceiling prism.
    fn cast(&mut self, scene: &Scene, cam: &CameraSpec, pose: &Pose2) {
        let (s, c) = (sin(pose.yaw), cos(pose.yaw));
        self.spans.clear();
        self.spans.extend(scene.house.prisms.iter().map(|p| lateral_span(&p.rect, pose.x, pose.y, s, c)));
        self.cast_spans(scene, cam, pose, (s, c));
    }

    /// Pass 1 with the prisms' lateral spans already in `spans`; `(s, c)` is the heading's
    /// sine and cosine.
    fn cast_spans(&mut self, scene: &Scene, cam: &CameraSpec, pose: &Pose2, (s, c): (f64, f64)) {
        let f = cam.focal();
        let cx = cam.cx();
        self.hits.clear();
        self.starts.clear();
        self.dirs.clear();
        self.inv_n.clear();
        for u in 0..cam.width as usize {
            let l = (cx - (u as f64 + 0.5)) / f;
            let n = (1.0 + l * l).sqrt();
            let dx = (c - s * l) / n;
            let dy = (s + c * l) / n;
            self.dirs.push((dx, dy, n));
            self.inv_n.push(1.0 / n);
            let start = self.hits.len();
            self.starts.push(start);
            for (i, (p, &(lo, hi))) in scene.house.prisms.iter().zip(&self.spans).enumerate() {
                // A prism whose footprint lies wholly to one side of this column's ray is
                // not hit: skip its slab test (which would say so).
                if l < lo || l > hi {
                    continue;
                }
                if let Some((t_in, t_out, face)) = slab(pose.x, pose.y, dx, dy, &p.rect) {
                    self.hits.push(Hit { t_in, t_out, z0: p.z0, z1: p.z1, material: p.material, prism: i as u32, face });
                }
            }
            let col = &mut self.hits[start..];
            col.sort_unstable_by(|a, b| a.t_in.total_cmp(&b.t_in).then(a.prism.cmp(&b.prism)));
            // Nothing behind the first floor-to-ceiling prism can be seen.
            if let Some(k) = col.iter().position(|hh| hh.z0 <= 0.0 && hh.z1 >= CEILING_HEIGHT) {
                self.hits.truncate(start + k + 1);
            }
        }
        self.starts.push(self.hits.len());
    }
}

/// Pass 2's state for one column that only a new piece reads: where the column is in its
/// runs and, in a side run, the face with everything about it that does not depend on
/// the row.
///
/// A pixel on a prism's side face is at the face's entry distance `t_in` whatever its
/// row, so its hit point's x and y, the range attenuation, the face's material, light and
/// room, and the depth are the same for every row of the column that meets that face
/// ([`Face`]); only the height z changes, and the texture reads z only through its
/// lattice cell and the skirting. So the pixel is a function of (hit, z cell, skirting),
/// and the rows that keep the key keep the pixel: they are one piece ([`Pieces`]).
#[derive(Clone, Copy)]
struct Cursor {
    /// The next run's index in `runs`, and the row the current run ends at.
    next: usize,
    run_end: usize,
    /// The current run is a plane run; a side run drawn row by row (its z cells are
    /// shorter than [`PIECE_ROWS`] rows). In a side run, the face's state follows (stale
    /// in other runs).
    plane: bool,
    row_by_row: bool,
    face: Face,
    t_in: f64,
    /// Rows per z cell of a side run, f / (z_scale · t_in · (1/n)): a row's height step is
    /// t_in · (1/n) / f. Only a guess at where a piece ends (the search checks it).
    rows_per_cell: f64,
    /// The face's light times the range attenuation, the pixels' depth and semantics.
    lit: f64,
    depth: f32,
    sem: u32,
    /// A side run drawn row by row: the last pixel drawn (the memo), its z cell as the
    /// interval `lo ≤ z·z_scale < hi` (`lo` the cell index, `hi` = `lo + 1`: testing the
    /// interval is testing the cell without computing it; empty when invalid), and its
    /// skirting.
    lo: f64,
    hi: f64,
    skirting: bool,
    rgb: [u8; 3],
}

/// Below this many rows per z cell (estimated from the face's distance), a side run is
/// drawn row by row with a memo of the last cell instead of in pieces: a piece of one or
/// two rows costs more to find than its rows cost to test. Either way every pixel is the
/// one its row computes, so this only moves time.
const PIECE_ROWS: f64 = 3.0;

impl Default for Cursor {
    fn default() -> Self {
        let face = Face { sem: Semantic::Void, base: [0; 3], light: 0.0, amplitude: 0.0, along: 0, salt: 0, z_scale: 0.0, wall: false };
        Cursor {
            next: 0,
            run_end: 0,
            plane: false,
            row_by_row: false,
            face,
            t_in: 0.0,
            rows_per_cell: 0.0,
            lit: 0.0,
            depth: 0.0,
            sem: 0,
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
            skirting: false,
            rgb: [0; 3],
        }
    }
}

/// What pass 2 reads to start a column's next piece: the frame's passes 1 and 1½, and
/// the view.
struct Sheet<'a> {
    scene: &'a Scene,
    pose: &'a Pose2,
    cols: &'a Columns,
    rows: &'a Rows,
    runs: &'a [runs::Run],
    ch: f64,
    focal: f64,
    piece_rows: f64,
    /// The depth range the camera reports.
    lo: f32,
    hi: f32,
}

impl Sheet<'_> {
    /// Column `u`'s piece from row `v` on (its last one ended there): a new run when the
    /// run ended too, and in a side run, the stretch of rows from `v` whose height keeps
    /// row `v`'s z cell and skirting, its pixel shaded once. Returns the row the piece ends
    /// at and whether it is shaded row by row.
    ///
    /// The stretch is found by testing rows' heights as their own pixels would compute
    /// them (the very expressions), so every pixel of it is the one its row would draw.
    /// Down a side run the height only falls (the monotone rounding `runs` rests on; the
    /// face's entry distance is ≥ 0 and its z scale > 0), so the rows that keep the key
    /// are a prefix of the run's rest, found from a guess at its end (two rows tested
    /// where the guess is right; galloping or bisecting on where it is not).
    #[inline(always)]
    fn next_piece(&self, u: usize, v: usize, c: &mut Cursor, pieces: &mut Pieces) -> (usize, bool) {
        let inv_n = self.cols.inv_n[u];
        if v >= c.run_end {
            let run = self.runs[c.next];
            c.next += 1;
            c.run_end = run.end as usize;
            c.plane = run.meets == runs::Meets::Plane;
            c.row_by_row = false;
            match run.meets {
                runs::Meets::Side(at) => {
                    let (dx, dy, _) = self.cols.dirs[u];
                    let p = &self.cols.hits[self.cols.starts[u] + at as usize];
                    let (x, y) = (self.pose.x + dx * p.t_in, self.pose.y + dy * p.t_in);
                    c.face = Face::new(self.scene, Surface::Side(p.material, p.face), x, y, dx, dy);
                    c.t_in = p.t_in;
                    // As `shade` computes it: light · attenuation · texture, in that order.
                    c.lit = c.face.light * attenuation(p.t_in);
                    c.depth = ((p.t_in * inv_n) as f32).clamp(self.lo, self.hi);
                    c.sem = c.face.sem.encode();
                    // One z cell spans 1/z_scale m of height, and a row t_in·(1/n)/f.
                    let cell_span = c.face.z_scale * p.t_in * inv_n;
                    if self.focal < self.piece_rows * cell_span {
                        (c.row_by_row, c.lo, c.hi) = (true, f64::INFINITY, f64::NEG_INFINITY);
                        return (c.run_end, true);
                    }
                    c.rows_per_cell = self.focal / cell_span;
                }
                runs::Meets::Plane | runs::Meets::Walk => return (c.run_end, true),
            }
        }
        // A side run: the row's height picks the texture's z cell.
        let (face, t_in, ch, wv) = (&c.face, c.t_in, self.ch, &self.rows.wv[..c.run_end]);
        let height = |v: usize| z_at(ch, wv[v] * inv_n, t_in);
        let pz = height(v);
        let skirting = face.wall && pz < 0.1;
        let q = pz * face.z_scale;
        let cell = floor_int(q);
        let b = (c.lit * face.tex(cell, pz)) as f32;
        // Testing the interval `lo ≤ q < hi` is testing the cell without computing it.
        let (lo, hi) = (cell as f64, cell as f64 + 1.0);
        let keeps = |v: usize| {
            let pz = height(v);
            let q = pz * face.z_scale;
            q >= lo && q < hi && (face.wall && pz < 0.1) == skirting
        };
        // The height falls by 1/rows_per_cell cells a row, so it leaves the cell after
        // (q − lo) · rows_per_cell rows: the guess (the skirting's edge, or rounding, may
        // end the piece elsewhere; the search then finds where).
        let guess = v.saturating_add(((q - lo) * c.rows_per_cell) as usize).saturating_add(1);
        let end = prefix_end_near(v, c.run_end, guess, keeps);
        pieces.rgb[3 * u..3 * u + 3].copy_from_slice(&colour(face.base, b));
        pieces.depth[u] = c.depth;
        pieces.sem[u] = c.sem;
        (end, false)
    }
}

impl Renderer {
    pub fn new() -> Self {
        Self::default()
    }

    /// The renderer with side runs cut into pieces at `piece_rows` rows per z cell and
    /// more (tests: every frame is the same whatever the threshold).
    #[cfg(test)]
    fn with_piece_rows(piece_rows: f64) -> Self {
        Renderer { piece_rows, ..Self::default() }
    }

    /// Renders the view from `pose` (world frame; camera at `cam.height_m`) into `out`.
    pub fn render(&mut self, scene: &Scene, cam: &CameraSpec, pose: &Pose2, out: &mut Frame) {
        let (w, h) = (cam.width as usize, cam.height as usize);
        assert_eq!(out.width as usize * out.height as usize, w * h, "frame size must match the camera");
        out.invalidate();
        let ch = cam.height_m;
        let semantic = out.semantic.get_or_insert_with(|| vec![0; w * h]);
        let Renderer { piece_rows, cols, rows, runs, run_starts, events, cursors, pieces, planes } = self;
        // Pass 1, per column: the ray's hits.
        cols.cast(scene, cam, pose);
        rows.fill(h, cam.focal(), cam.cy());
        // Pass 1½, per column: the runs of rows on one side face.
        runs.clear();
        run_starts.clear();
        for u in 0..w {
            run_starts.push(runs.len());
            let hits = &cols.hits[cols.starts[u]..cols.starts[u + 1]];
            runs::column(hits, ch, cols.dirs[u].2, cols.inv_n[u], rows, events, runs);
        }
        cursors.clear();
        cursors.extend(run_starts.iter().map(|&next| Cursor { next, ..Cursor::default() }));
        pieces.reset(w, h);
        let sheet = Sheet {
            scene,
            pose,
            cols,
            rows,
            runs,
            ch,
            focal: cam.focal(),
            piece_rows: *piece_rows,
            lo: cam.min_depth as f32,
            hi: cam.max_depth as f32,
        };
        let (lo, hi) = (sheet.lo, sheet.hi);
        let in_stretches = planes.in_stretches();
        if in_stretches {
            planes.start_frame(&cols.dirs);
        }
        // Pass 2, row-major (the order the buffers are laid out in).
        for v in 0..h {
            // The columns whose piece ends here start their next one.
            let mut u = std::mem::replace(&mut pieces.head[v], NONE);
            while u != NONE {
                let at = u as usize;
                u = pieces.link[at];
                let (end, shaded) = sheet.next_piece(at, v, &mut cursors[at], pieces);
                pieces.set_shaded(at, shaded);
                if in_stretches {
                    planes.set(at, shaded && cursors[at].plane);
                }
                pieces.due(at, end);
            }
            let (wv, inv_wv) = (rows.wv[v], rows.inv_wv[v]);
            let row = v * w;
            let (rgb_row, depth_row, sem_row) =
                (&mut out.rgb[3 * row..3 * (row + w)], &mut out.depth[row..row + w], &mut semantic[row..row + w]);
            rgb_row.copy_from_slice(&pieces.rgb);
            depth_row.copy_from_slice(&pieces.depth);
            sem_row.copy_from_slice(&pieces.sem);
            // The columns drawn row by row, over what the copy put there: a far face with
            // its memo; a plane run, the floor or the ceiling at the plane's distance, as
            // the walk ends when it meets no prism first (or, where the CPU has the
            // vector instructions, drawn after them with the row's other plane columns in
            // stretches, `plane_rows`); else walked, a prism's top or bottom, or any.
            for &u in &pieces.shaded {
                let u = u as usize;
                let ((dx, dy, n), inv_n) = (cols.dirs[u], cols.inv_n[u]);
                let k = wv * inv_n;
                let c = &mut cursors[u];
                if c.row_by_row {
                    // A side run row by row: the height picks the memo or the texture of a
                    // new cell.
                    let pz = z_at(ch, k, c.t_in);
                    let q = pz * c.face.z_scale;
                    let skirting = c.face.wall && pz < 0.1;
                    if !(q >= c.lo && q < c.hi && c.skirting == skirting) {
                        let cell = floor_int(q);
                        let b = (c.lit * c.face.tex(cell, pz)) as f32;
                        c.rgb = colour(c.face.base, b);
                        (c.lo, c.hi, c.skirting) = (cell as f64, cell as f64 + 1.0, skirting);
                    }
                    depth_row[u] = c.depth;
                    sem_row[u] = c.sem;
                    rgb_row[3 * u..3 * u + 3].copy_from_slice(&c.rgb);
                    continue;
                }
                let (r, surf) = if c.plane {
                    if in_stretches {
                        continue;
                    }
                    (plane(ch, k, n, inv_wv), plane_surface(k))
                } else {
                    let (r, surf, _) = walk(&cols.hits[cols.starts[u]..cols.starts[u + 1]], ch, k, n, inv_wv);
                    (r, surf)
                };
                let r = if r.is_finite() { r } else { 1e3 };
                let pz = ch + k * r;
                let (s, shaded) = shade(scene, surf, pose.x + dx * r, pose.y + dy * r, pz, dx, dy, r);
                depth_row[u] = ((r * inv_n) as f32).clamp(lo, hi);
                sem_row[u] = s.encode();
                rgb_row[3 * u..3 * u + 3].copy_from_slice(&shaded);
            }
            if in_stretches {
                let view = RowView { scene, px: pose.x, py: pose.y, ch, wv, inv_wv, lo, hi, inv_n: &cols.inv_n };
                planes.draw(&view, rgb_row, depth_row, sem_row);
            }
        }
    }
}

/// The interval of lateral factors `l` (a column's: its ray runs along forward + l·left,
/// so l = left / forward at every point of it) at which a ray from (ox, oy), heading
/// (cos, sin) = (c, s), can meet the rectangle `r`: the corners' factors, widened by a
/// relative 1e-9, when every corner lies ahead of the camera by more than a millimetre (a
/// convex footprint ahead spans the angles between its corners); nothing when every corner
/// lies that far behind (a ray only goes forward); every factor otherwise (the camera
/// beside or inside the footprint). Outside the interval, [`slab`] finds no hit (test
/// `a_ray_beside_a_lateral_span_misses_the_rectangle`), so the test is skipped there.
#[inline]
fn lateral_span(r: &crate::sim::house::Rect, ox: f64, oy: f64, s: f64, c: f64) -> (f64, f64) {
    const AHEAD: f64 = 1e-3;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut ahead, mut behind) = (0, 0);
    for (x, y) in [(r.x0, r.y0), (r.x1, r.y0), (r.x0, r.y1), (r.x1, r.y1)] {
        let (px, py) = (x - ox, y - oy);
        let forward = px * c + py * s;
        if forward > AHEAD {
            let l = (py * c - px * s) / forward;
            (lo, hi) = (lo.min(l), hi.max(l));
            ahead += 1;
        } else if forward < -AHEAD {
            behind += 1;
        }
    }
    match (ahead, behind) {
        (4, _) => (lo - 1e-9 * (1.0 + lo.abs()), hi + 1e-9 * (1.0 + hi.abs())),
        (_, 4) => (f64::INFINITY, f64::NEG_INFINITY),
        _ => (f64::NEG_INFINITY, f64::INFINITY),
    }
}

/// 2-D ray/rectangle slab test: entry and exit distance along the ray, and the entry face.
#[inline]
fn slab(ox: f64, oy: f64, dx: f64, dy: f64, r: &crate::sim::house::Rect) -> Option<(f64, f64, u8)> {
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut face = 0u8;
    for (axis, o, d, lo, hi) in [(0u8, ox, dx, r.x0, r.x1), (1u8, oy, dy, r.y0, r.y1)] {
        if d.abs() < 1e-12 {
            if o < lo || o > hi {
                return None;
            }
        } else {
            let inv = 1.0 / d;
            let (mut a, mut b) = ((lo - o) * inv, (hi - o) * inv);
            if a > b {
                std::mem::swap(&mut a, &mut b);
            }
            if a > t0 {
                t0 = a;
                face = axis;
            }
            t1 = t1.min(b);
        }
    }
    if t1 < t0 || t1 <= 0.0 {
        return None;
    }
    Some((t0.max(0.0), t1, face))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Poses spread over the house (inside and outside rooms, against walls, every
    /// heading), from a fixed sequence.
    fn poses(scene: &Scene, n: usize) -> Vec<Pose2> {
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n).map(|_| Pose2::new(next() * scene.house.width, next() * scene.house.height, (next() - 0.5) * 7.0)).collect()
    }

    /// Draws the view from `pose` with both renderers and asserts the frames are the same
    /// byte for byte (RGB, depth bits, semantics); `at` names the case.
    fn draws_the_reference_frame(
        fast: &mut Renderer,
        slow: &mut reference::Reference,
        scene: &Scene,
        cam: &CameraSpec,
        pose: &Pose2,
        at: &str,
    ) {
        let (w, h) = (cam.width, cam.height);
        let (mut a, mut b) = (Frame::blank(w, h), Frame::blank(w, h));
        fast.render(scene, cam, pose, &mut a);
        slow.render(scene, cam, pose, &mut b);
        assert!(a.rgb == b.rgb, "RGB differs: {at}");
        assert!(a.depth.iter().map(|d| d.to_bits()).eq(b.depth.iter().map(|d| d.to_bits())), "depth differs: {at}");
        assert!(a.semantic == b.semantic, "semantics differ: {at}");
    }

    #[test]
    fn the_memoised_renderer_draws_the_reference_frames_byte_for_byte() {
        let (mut fast, mut slow) = (Renderer::new(), reference::Reference::default());
        for seed in [0u64, 3, 7, 2024] {
            let scene = Scene::generate(seed);
            for (w, h) in [(640, 480), (160, 120), (33, 17)] {
                let cam = CameraSpec::with_resolution(w, h);
                let n = if w == 640 { 6 } else { 40 };
                // And from outside the house, looking away from it and along it: columns
                // with no prism at all, so an odd height's level row meets no surface (at the
                // small sizes: the reference is slow).
                let outside = [Pose2::new(-3.0, -3.0, -2.4), Pose2::new(-1.0, scene.house.height / 2.0, 3.0), Pose2::new(-0.5, -0.5, 0.8)];
                for pose in poses(&scene, n).into_iter().chain(outside.into_iter().filter(|_| w != 640)) {
                    draws_the_reference_frame(&mut fast, &mut slow, &scene, &cam, &pose, &format!("house {seed}, {w}×{h}, pose {pose:?}"));
                }
            }
        }
    }

    #[test]
    fn side_runs_in_pieces_or_row_by_row_draw_the_same_frames() {
        // The threshold only moves time: every side run in pieces (0), every one row by
        // row (∞), and the default, each against the reference.
        let mut slow = reference::Reference::default();
        for piece_rows in [0.0, f64::INFINITY, PIECE_ROWS] {
            let mut fast = Renderer::with_piece_rows(piece_rows);
            for seed in [3u64, 2024] {
                let scene = Scene::generate(seed);
                for (w, h) in [(640, 480), (160, 120), (33, 17)] {
                    let cam = CameraSpec::with_resolution(w, h);
                    for pose in poses(&scene, if w == 640 { 2 } else { 12 }) {
                        let at = format!("piece rows {piece_rows}, house {seed}, {w}×{h}, pose {pose:?}");
                        draws_the_reference_frame(&mut fast, &mut slow, &scene, &cam, &pose, &at);
                    }
                }
            }
        }
    }

    #[test]
    fn the_plane_drawn_in_stretches_or_one_by_one_draws_the_reference_frames() {
        // Every way this CPU draws the plane's pixels: one by one, and in stretches by the
        // loops as compiled for the baseline CPU and (where it has it) for AVX-512.
        let mut slow = reference::Reference::default();
        for isa in plane_rows::Isa::available() {
            let mut fast = Renderer { planes: PlaneRows::with_isa(isa), ..Renderer::default() };
            for seed in [0u64, 2024] {
                let scene = Scene::generate(seed);
                for (w, h) in [(640, 480), (160, 120), (33, 17)] {
                    let cam = CameraSpec::with_resolution(w, h);
                    let outside = [Pose2::new(-3.0, -3.0, -2.4), Pose2::new(-1.0, scene.house.height / 2.0, 3.0)];
                    for pose in poses(&scene, if w == 640 { 2 } else { 12 }).into_iter().chain(outside.into_iter().filter(|_| w != 640)) {
                        let at = format!("{isa:?}, house {seed}, {w}×{h}, pose {pose:?}");
                        draws_the_reference_frame(&mut fast, &mut slow, &scene, &cam, &pose, &at);
                    }
                }
            }
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        // Frames of any size from anywhere (inside the house, outside it, looking along a
        // wall), drawn with the plane in stretches, are the frames drawn one pixel at a
        // time, byte for byte.
        #[test]
        fn frames_with_the_plane_in_stretches_are_the_frames_drawn_one_pixel_at_a_time(
            seed in 0u64..40,
            (w, h) in (1u32..96, 1u32..72),
            (fx, fy, yaw) in (-0.3f64..1.3, -0.3f64..1.3, -7.0f64..7.0),
        ) {
            let scene = Scene::generate(seed);
            let cam = CameraSpec::with_resolution(w, h);
            let pose = Pose2::new(fx * scene.house.width, fy * scene.house.height, yaw);
            let mut one = Renderer { planes: PlaneRows::with_isa(plane_rows::Isa::OneByOne), ..Renderer::default() };
            let mut expected = Frame::blank(w, h);
            one.render(&scene, &cam, &pose, &mut expected);
            for isa in plane_rows::Isa::available() {
                let mut r = Renderer { planes: PlaneRows::with_isa(isa), ..Renderer::default() };
                let mut got = Frame::blank(w, h);
                r.render(&scene, &cam, &pose, &mut got);
                proptest::prop_assert!(got.rgb == expected.rgb, "RGB differs: {:?}", isa);
                proptest::prop_assert!(got.depth.iter().map(|d| d.to_bits()).eq(expected.depth.iter().map(|d| d.to_bits())), "depth differs: {:?}", isa);
                proptest::prop_assert!(got.semantic == expected.semantic, "semantics differ: {:?}", isa);
            }
        }

    }

    #[test]
    fn a_frame_drawn_over_another_is_the_frame_drawn_afresh() {
        // The builtin env renders into buffers it reuses: every pixel of the RGB, depth
        // and semantic images must be written, whatever the buffer held.
        let scene = Scene::generate(5);
        let mut r = Renderer::new();
        for (w, h) in [(160, 120), (33, 17)] {
            let cam = CameraSpec::with_resolution(w, h);
            let mut reused = Frame::blank(w, h);
            reused.rgb.fill(0xa5);
            reused.depth.fill(f32::NAN);
            reused.semantic.as_mut().unwrap().fill(0xdead_beef);
            for pose in poses(&scene, 12) {
                let mut fresh = Frame::blank(w, h);
                r.render(&scene, &cam, &pose, &mut fresh);
                r.render(&scene, &cam, &pose, &mut reused);
                assert!(fresh.rgb == reused.rgb, "RGB differs: {w}×{h}, {pose:?}");
                assert!(
                    fresh.depth.iter().map(|d| d.to_bits()).eq(reused.depth.iter().map(|d| d.to_bits())),
                    "depth differs: {w}×{h}, {pose:?}"
                );
                assert!(fresh.semantic == reused.semantic, "semantics differ: {w}×{h}, {pose:?}");
            }
        }
    }

    #[test]
    fn skipping_the_prisms_beside_a_column_keeps_every_hit() {
        // Pass 1's hits, column by column, with the lateral spans and with every prism
        // tested (spans over all factors), in houses at poses everywhere.
        for seed in [0u64, 3, 7, 2024] {
            let scene = Scene::generate(seed);
            for (w, h) in [(640, 480), (160, 120), (33, 17)] {
                let cam = CameraSpec::with_resolution(w, h);
                for pose in poses(&scene, 60) {
                    let (mut culled, mut every) = (Columns::default(), Columns::default());
                    culled.cast(&scene, &cam, &pose);
                    every.spans = vec![(f64::NEG_INFINITY, f64::INFINITY); scene.house.prisms.len()];
                    every.cast_spans(&scene, &cam, &pose, (sin(pose.yaw), cos(pose.yaw)));
                    let key =
                        |c: &Columns| c.hits.iter().map(|x| (x.prism, x.t_in.to_bits(), x.t_out.to_bits(), x.face)).collect::<Vec<_>>();
                    assert!(culled.starts == every.starts && key(&culled) == key(&every), "house {seed}, {w}×{h}, {pose:?}");
                }
            }
        }
    }

    proptest::proptest! {
        // Random footprints, camera poses and columns (near, far, beside, inside, behind):
        // where a column's lateral factor lies outside the footprint's span, the slab test
        // finds no hit.
        #[test]
        fn a_ray_beside_a_lateral_span_misses_the_rectangle(
            x0 in -5.0f64..5.0, y0 in -5.0f64..5.0, w in 0.01f64..4.0, h in 0.01f64..4.0,
            ox in -6.0f64..6.0, oy in -6.0f64..6.0, yaw in -7.0f64..7.0, l in -3.0f64..3.0,
        ) {
            let r = crate::sim::house::Rect { x0, y0, x1: x0 + w, y1: y0 + h };
            let (s, c) = (sin(yaw), cos(yaw));
            let (lo, hi) = lateral_span(&r, ox, oy, s, c);
            let n = (1.0 + l * l).sqrt();
            let (dx, dy) = ((c - s * l) / n, (s + c * l) / n);
            if l < lo || l > hi {
                proptest::prop_assert!(slab(ox, oy, dx, dy, &r).is_none(), "span ({}, {}), l {}", lo, hi, l);
            }
        }

        // Rays aimed at a corner of the footprint, then a hair beside it: the span holds
        // every ray that hits.
        #[test]
        fn a_ray_that_hits_lies_in_the_span(
            x0 in -5.0f64..5.0, y0 in -5.0f64..5.0, w in 0.01f64..4.0, h in 0.01f64..4.0,
            ox in -6.0f64..6.0, oy in -6.0f64..6.0, yaw in -7.0f64..7.0, corner in 0usize..4, nudge in -1e-7f64..1e-7,
        ) {
            let r = crate::sim::house::Rect { x0, y0, x1: x0 + w, y1: y0 + h };
            let (s, c) = (sin(yaw), cos(yaw));
            let (lo, hi) = lateral_span(&r, ox, oy, s, c);
            let (x, y) = [(r.x0, r.y0), (r.x1, r.y0), (r.x0, r.y1), (r.x1, r.y1)][corner];
            let (px, py) = (x - ox, y - oy);
            let forward = px * c + py * s;
            proptest::prop_assume!(forward > 1e-6);
            let l = (py * c - px * s) / forward + nudge;
            let n = (1.0 + l * l).sqrt();
            let (dx, dy) = ((c - s * l) / n, (s + c * l) / n);
            if slab(ox, oy, dx, dy, &r).is_some() {
                proptest::prop_assert!(l >= lo && l <= hi, "span ({}, {}), l {}", lo, hi, l);
            }
        }
    }
}
