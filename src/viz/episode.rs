//! The picture of an episode: the agent's maps over the house (or alone, for a world
//! without one), the path, start and end, the chosen frontier and waypoint, a legend for
//! every mark, a colour scale for the value map, and the outcome with its failure cause.
//!
//! One drawer serves `run --render` (the true path), `replay --render` (the path the
//! odometry reports: a trace does not hold the true pose) and every frame of an
//! animation ([`MapLayer`] draws the maps of one moment onto a canvas).

use crate::core::agent::{Agent, StepRecord};
use crate::eval::episodes::EpisodeSpec;
use crate::eval::results::EpisodeResult;
use crate::math::Pose2;
use crate::run::Artifacts;
use crate::sim::category::ObjectClass;
use crate::sim::Scene;
use crate::viz::VizError;
use crate::viz::{draw_house, lighten, Canvas, View};

/// Legend column width (pixels): every legend line is wrapped to fit.
pub const LEGEND_W: usize = 250;
/// Characters of 8×8 text that fit a legend line.
const LEGEND_CHARS: usize = (LEGEND_W - 20) / 8;

pub const PATH: [u8; 3] = [230, 60, 0];
pub const OBSTACLE: [u8; 3] = [200, 30, 30];
pub const FRONTIER: [u8; 3] = [0, 190, 220];
pub const CHOSEN: [u8; 3] = [255, 200, 0];
pub const WAYPOINT: [u8; 3] = [120, 0, 200];
pub const TARGET: [u8; 3] = [220, 0, 200];
pub const START: [u8; 3] = [0, 160, 0];

/// The value map's colour for a value in 0–1 (blue → yellow), and the tint's opacity.
pub fn value_color(v: f64) -> [u8; 3] {
    let v = v.clamp(0.0, 1.0);
    [(40.0 + 215.0 * v) as u8, (90.0 + 140.0 * v) as u8, (200.0 - 170.0 * v) as u8]
}
const VALUE_ALPHA: f64 = 0.45;

/// Splits `s` into lines of at most `n` characters, at spaces where it can.
pub fn wrap(s: &str, n: usize) -> Vec<String> {
    let mut out = Vec::new();
    let mut line = String::new();
    for word in s.split(' ') {
        let mut word = word.to_string();
        while word.chars().count() > n {
            if !line.is_empty() {
                out.push(std::mem::take(&mut line));
            }
            let head: String = word.chars().take(n).collect();
            word = word.chars().skip(n).collect();
            out.push(head);
        }
        if !line.is_empty() && line.chars().count() + 1 + word.chars().count() > n {
            out.push(std::mem::take(&mut line));
        }
        if !line.is_empty() {
            line.push(' ');
        }
        line.push_str(&word);
    }
    if !line.is_empty() {
        out.push(line);
    }
    out
}

/// Where the agent's start-relative map lies on a canvas.
#[derive(Clone, Copy)]
pub struct MapLayer {
    pub view: View,
    /// The agent's start in the canvas's world frame (the house's; the origin without one).
    pub start: Pose2,
}

impl MapLayer {
    fn px(&self, lx: f64, ly: f64) -> (i64, i64) {
        let p = self.start.compose(&Pose2::new(lx, ly, 0.0));
        self.view.px(p.x, p.y)
    }

    /// Obstacles, explored area tinted by the value map, frontier cells, the chosen
    /// frontier and the waypoint of `last`, and the agent's pose.
    pub fn draw(&self, c: &mut Canvas, agent: &Agent, last: Option<&StepRecord>) {
        let geo = agent.map.geo;
        let cell_px = (geo.cell_m * self.view.scale).ceil().max(1.0) as i64;
        if let Some(k) = agent.map.known {
            for j in k.j0..=k.j1 {
                for i in k.i0..=k.i1 {
                    let idx = j * geo.size + i;
                    let (lx, ly) = geo.center_ij(i, j);
                    let (px, py) = self.px(lx, ly);
                    if agent.map.is_obstacle(idx) {
                        c.rect(px, py, px + cell_px - 1, py + cell_px - 1, OBSTACLE);
                    } else if agent.frontiers.is_frontier(idx) {
                        c.rect(px, py, px + cell_px - 1, py + cell_px - 1, FRONTIER);
                    } else if agent.map.is_explored(idx) {
                        let tint = value_color(agent.values.value(idx) as f64);
                        for dy in 0..cell_px {
                            for dx in 0..cell_px {
                                c.blend(px + dx, py + dy, tint, VALUE_ALPHA);
                            }
                        }
                    }
                }
            }
        }
        if let Some(rec) = last {
            if let Some(f) = rec.frontier {
                let (lx, ly) = geo.center(f as usize);
                let (px, py) = self.px(lx, ly);
                c.outline(px - 6, py - 6, px + 6, py + 6, CHOSEN, 3);
            }
            if let Some([gx, gy]) = rec.goal {
                let (px, py) = self.px(gx, gy);
                c.disc(px, py, 4, WAYPOINT);
            }
        }
        let p = agent.pose();
        let (ax, ay) = self.px(p.x, p.y);
        let (hx, hy) = self.px(p.x + 0.35 * crate::math::cos(p.yaw), p.y + 0.35 * crate::math::sin(p.yaw));
        c.disc(ax, ay, 4, [0, 0, 0]);
        c.line(ax, ay, hx, hy, [0, 0, 0], 2);
    }
}

/// The canvas an episode is drawn on: the house, dimmed, when the world has one; else a
/// plain area around what the agent mapped. Returns the canvas, the layer and the width
/// left of the legend column.
pub fn base(
    scene: Option<&Scene>,
    top_down: Option<&crate::oracle::env::TopDown>,
    agent: &Agent,
    start: Pose2,
    scale: f64,
    path: &[Pose2],
) -> (Canvas, MapLayer, usize) {
    match scene {
        Some(scene) => {
            let (mut c, view) = draw_house(&scene.house, scale, LEGEND_W);
            let house_w = c.w - LEGEND_W;
            for y in 0..c.h {
                for x in 0..house_w {
                    c.blend(x as i64, y as i64, [255, 255, 255], 0.45);
                }
            }
            (c, MapLayer { view, start }, house_w)
        }
        None => {
            // The agent's frame: the bounds of what it mapped and where it went.
            let geo = agent.map.geo;
            let (mut x0, mut y0, mut x1, mut y1) = (-1.0f64, -1.0f64, 1.0f64, 1.0f64);
            if let Some(k) = agent.map.known {
                let (a, b) = geo.center_ij(k.i0, k.j0);
                let (cx, cy) = geo.center_ij(k.i1, k.j1);
                x0 = x0.min(a.min(cx));
                x1 = x1.max(a.max(cx));
                y0 = y0.min(b.min(cy));
                y1 = y1.max(b.max(cy));
            }
            for p in path {
                x0 = x0.min(p.x);
                x1 = x1.max(p.x);
                y0 = y0.min(p.y);
                y1 = y1.max(p.y);
            }
            if let Some(t) = top_down {
                x0 = x0.min(t.origin[0]);
                y0 = y0.min(t.origin[1]);
                x1 = x1.max(t.origin[0] + t.width as f64 * t.cell_m);
                y1 = y1.max(t.origin[1] + t.height as f64 * t.cell_m);
            }
            // A picture is bounded whatever the poses say: a path that spans more than
            // MAX_PICTURE_SIDE pixels at this scale is drawn at a smaller one.
            let span = (x1 - x0 + 0.6).max(y1 - y0 + 0.6);
            let scale = if span * scale > MAX_PICTURE_SIDE { MAX_PICTURE_SIDE / span } else { scale };
            let view = View { scale, ox: x0 - 0.3, oy: y0 - 0.3, height_m: y1 - y0 + 0.6, margin: 30.0 };
            let map_w = ((x1 - x0 + 0.6) * scale + 60.0) as usize;
            let h = ((y1 - y0 + 0.6) * scale + 60.0) as usize;
            let mut c = Canvas::new(map_w + LEGEND_W, h, [245, 245, 245]);
            // The env's own map of the world, when it sent one: occupied cells grey, free
            // white, under the agent's map.
            if let Some(t) = top_down {
                for j in 0..t.height as usize {
                    for i in 0..t.width as usize {
                        let colour = match t.cells[j * t.width as usize + i] {
                            0 => [255, 255, 255],
                            1 => [150, 150, 150],
                            _ => continue,
                        };
                        let (ax, ay) = (t.origin[0] + i as f64 * t.cell_m, t.origin[1] + j as f64 * t.cell_m);
                        let (px0, py1) = view.px(ax, ay);
                        let (px1, py0) = view.px(ax + t.cell_m, ay + t.cell_m);
                        c.rect(px0, py0, px1.max(px0 + 1), py1.max(py0 + 1), colour);
                    }
                }
            }
            let note = if top_down.is_some() {
                "no house: the env's own map (grey: occupied) under the agent's"
            } else {
                "no house: the agent's own map"
            };
            if Canvas::text_width(note, 1) + 20 <= map_w as i64 {
                c.text(10, 10, note, [90, 90, 90], 1);
            }
            (c, MapLayer { view, start: Pose2::default() }, map_w)
        }
    }
}

/// Legend lines: a swatch (or none) and its text, drawn down the legend column from `y`;
/// returns the y below the last.
pub fn legend(c: &mut Canvas, x: i64, mut y: i64, items: &[(Option<[u8; 3]>, String)]) -> i64 {
    for (swatch, text) in items {
        let lines = wrap(text, LEGEND_CHARS - if swatch.is_some() { 3 } else { 0 });
        let tx = if let Some(col) = swatch {
            c.rect(x, y, x + 12, y + 8, *col);
            x + 20
        } else {
            x
        };
        for l in lines {
            c.text(tx, y, &l, [0, 0, 0], 1);
            y += 12;
        }
        y += 2;
    }
    y
}

/// The value map's colour scale: a bar from 0 to 1 with its ends labelled.
pub fn value_scale(c: &mut Canvas, x: i64, y: i64) -> i64 {
    c.text(x, y, "value map (explored cells)", [0, 0, 0], 1);
    let (w, y) = (160i64, y + 12);
    for k in 0..w {
        let col = lighten_over_white(value_color(k as f64 / (w - 1) as f64));
        c.line(x + k, y, x + k, y + 10, col, 1);
    }
    c.outline(x, y, x + w - 1, y + 10, [0, 0, 0], 1);
    c.text(x, y + 14, "0", [0, 0, 0], 1);
    c.text(x + w / 2 - 12, y + 14, "0.5", [0, 0, 0], 1);
    c.text(x + w - 8, y + 14, "1", [0, 0, 0], 1);
    y + 28
}

/// A tint as it shows over the (dimmed, near-white) house.
fn lighten_over_white(c: [u8; 3]) -> [u8; 3] {
    lighten(c, 1.0 - VALUE_ALPHA)
}

/// The outcome in words, with its failure cause and what a wrong stop took for the target.
pub fn outcome_lines(spec: &EpisodeSpec, r: &EpisodeResult) -> Vec<(Option<[u8; 3]>, String)> {
    let mut v = vec![
        (None, r.id.clone()),
        (None, format!("target {} / {}", spec.target, r.policy)),
        (
            None,
            if r.success { format!("SUCCESS in {} steps, SPL {:.2}", r.steps, r.spl) } else { format!("FAILURE after {} steps", r.steps) },
        ),
        (None, format!("path {:.1} m, distance to goal {:.2} m", r.path_length, r.distance_to_goal)),
    ];
    let cause = r.cause();
    if let Some(c) = cause {
        v.push((None, format!("cause: {} ({c})", c.in_words())));
    }
    if let Some(t) = &r.taken_for {
        v.push((None, format!("taken for the target: {t}")));
    }
    if let Some(e) = &r.env_error {
        v.push((None, format!("env error: {e}")));
    }
    v
}

/// The largest side, in pixels, of the map part of a picture drawn without a house.
pub const MAX_PICTURE_SIDE: f64 = 4000.0;

/// Draws a finished episode (see the module doc).
pub fn draw_episode(spec: &EpisodeSpec, result: &EpisodeResult, art: &Artifacts) -> Result<Canvas, VizError> {
    let (mut c, layer, map_w) = base(art.scene.as_deref(), art.top_down.as_deref(), &art.agent, art.start, 50.0, &art.true_path);
    layer.draw(&mut c, &art.agent, art.last.as_ref());
    if let Some(scene) = &art.scene {
        for o in scene.house.objects_of(ObjectClass::of(spec.target)) {
            let (x0, y0) = layer.view.px(o.rect.x0, o.rect.y1);
            let (x1, y1) = layer.view.px(o.rect.x1, o.rect.y0);
            c.outline(x0 - 3, y0 - 3, x1 + 3, y1 + 3, TARGET, 3);
        }
    }
    // The path is in the canvas's world frame (true poses, or odometry composed with the
    // start).
    for w in art.true_path.windows(2) {
        let (a, b) = (layer.view.px(w[0].x, w[0].y), layer.view.px(w[1].x, w[1].y));
        c.line(a.0, a.1, b.0, b.1, PATH, 3);
    }
    let start = art.true_path.first().copied().unwrap_or(layer.start);
    let (sx, sy) = layer.view.px(start.x, start.y);
    c.disc(sx, sy, 6, START);
    let (hx, hy) = layer.view.px(start.x + 0.4 * crate::math::cos(start.yaw), start.y + 0.4 * crate::math::sin(start.yaw));
    c.line(sx, sy, hx, hy, [0, 120, 0], 3);
    if let Some(end) = art.true_path.last() {
        let (ex, ey) = layer.view.px(end.x, end.y);
        c.line(ex - 6, ey - 6, ex + 6, ey + 6, [0, 0, 0], 3);
        c.line(ex - 6, ey + 6, ex + 6, ey - 6, [0, 0, 0], 3);
    }
    if let Some(scene) = &art.scene {
        room_labels(&mut c, &scene.house, &layer.view, map_w);
    }
    // The legend is drawn in a column of its own and set beside the map (the canvas grows
    // when the legend is the taller).
    let mut col = Canvas::new(LEGEND_W, 4000, [250, 250, 250]);
    let (lx, mut y) = (10i64, 12i64);
    if let Some(scene) = &art.scene {
        y = legend(&mut col, lx, y, &[(None, format!("house seed {} (builtin, simulated)", scene.house.seed))]);
        y += 6;
    }
    y = legend(&mut col, lx, y, &outcome_lines(spec, result)) + 8;
    let path_name = if art.path_is_odometry { "path (odometry, from the trace)" } else { "path (true poses)" };
    let mut keys = vec![
        (Some(START), "start (line: heading)".to_string()),
        (Some([0, 0, 0]), if result.called_stop { "x: where stop was called" } else { "x: where the episode ended" }.to_string()),
        (Some(PATH), path_name.to_string()),
        (Some(OBSTACLE), "obstacles (agent's map)".to_string()),
        (Some(FRONTIER), "frontiers".to_string()),
        (Some(CHOSEN), "chosen frontier (last step)".to_string()),
        (Some(WAYPOINT), "waypoint (last step)".to_string()),
    ];
    if art.scene.is_some() {
        keys.push((Some(TARGET), "target instances (ground truth)".to_string()));
    }
    y = legend(&mut col, lx, y, &keys) + 6;
    y = value_scale(&mut col, lx, y) + 6;
    if art.scene.is_some() {
        y = crate::viz::house_legend(&mut col, lx, y);
    }
    c.paste_column(&col, map_w, y as usize + 8, [250, 250, 250]);
    Ok(c)
}

/// Room names, on a white backing so no overlay hides them.
pub fn room_labels(c: &mut Canvas, house: &crate::sim::house::House, v: &View, max_x: usize) {
    for r in &house.rooms {
        let (cx, cy) = r.rect.center();
        let (px, py) = v.px(cx, cy);
        let name = r.kind.as_str().replace('_', " ");
        let w = Canvas::text_width(&name, 1);
        let x = (px - w / 2).clamp(2, (max_x as i64 - w - 2).max(2));
        c.rect(x - 2, py - 6, x + w + 1, py + 5, [255, 255, 255]);
        c.text(x, py - 4, &name, [40, 40, 40], 1);
    }
}

/// A house alone (`render-scene`): the house, its room names, its seed and its legend.
pub fn house_picture(house: &crate::sim::house::House, scale: f64) -> Canvas {
    let (mut c, v) = draw_house(house, scale, LEGEND_W);
    let map_w = c.w - LEGEND_W;
    room_labels(&mut c, house, &v, map_w);
    let mut col = Canvas::new(LEGEND_W, 2000, [250, 250, 250]);
    let y = legend(&mut col, 10, 12, &[(None, format!("house seed {} (builtin, simulated)", house.seed))]);
    let y = crate::viz::house_legend(&mut col, 10, y + 6);
    c.paste_column(&col, map_w, y as usize + 8, [250, 250, 250]);
    c
}
