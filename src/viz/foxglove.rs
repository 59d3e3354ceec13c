//! `histnav export foxglove`: a trace replayed (no model) into an MCAP that Foxglove and
//! Lichtblick display — Foxglove's well-known schemas in JSON encoding.
//!
//! Frames: `map` is the agent's start frame (x forward at the start, y left, z up; the
//! odometry's), `base_link` the agent (on the floor), `camera` the optical frame of its
//! RGB-D camera (z forward, x right, y down, at the camera height). Log times run at
//! [`STEP_PERIOD_NS`] per step from when the trace was recorded (its file's time): a step
//! is 0.25 m or 30° — half a second for a robot at 0.5 m/s — so an episode spans minutes,
//! as it would on a robot, not the nanoseconds of the trace's step-number times.
//!
//! Topics (schema): `/tf` (foxglove.FrameTransform, map→base_link every step,
//! base_link→camera at the start), `/camera/rgb` (foxglove.CompressedImage, PNG:
//! lossless), `/camera/calibration` (foxglove.CameraCalibration: the pinhole, so the 3D
//! panel projects images and depth), `/camera/depth` (foxglove.RawImage, `16UC1` millimetres: half of `32FC1`'s bytes, and what depth cameras send), `/camera/detections` (foxglove.ImageAnnotations: the box the
//! agent pursued, with its label), `/agent/pose` (foxglove.PoseInFrame), `/agent/path`
//! (foxglove.PosesInFrame), `/map/obstacles` and `/map/value` (foxglove.Grid, the known
//! part of the map at 10 cm), `/map/frontiers` (foxglove.SceneUpdate: frontier cells, the
//! chosen frontier, the waypoint), `/vlm` (histnav.VlmExchange: the prompt, reply, parse
//! status and scores of each query) and `/vlm/log` (foxglove.Log: the same as log lines);
//! MCAP metadata `histnav.episode` names the episode, target, policy, outcome and cause. Maps, path and frontiers go out every `map_stride`
//! steps and at the last step (they are the large messages).
//!
//! The schema documents written are Foxglove's own (vendored unchanged in
//! `schemas/foxglove/`, MIT); tests validate every exported message against them.

use crate::core::agent::{Agent, StepRecord};
use crate::run::replay::replay_trace_observed;
use crate::run::Trace;
use crate::viz::VizError;
use base64::Engine;
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Log time per step: 0.5 s.
pub const STEP_PERIOD_NS: u64 = 500_000_000;

/// The Foxglove schemas an export uses, by name, with their JSON Schema documents.
pub const SCHEMAS: [(&str, &str); 11] = [
    ("foxglove.FrameTransform", include_str!("../../schemas/foxglove/FrameTransform.json")),
    ("foxglove.RawImage", include_str!("../../schemas/foxglove/RawImage.json")),
    ("foxglove.CompressedImage", include_str!("../../schemas/foxglove/CompressedImage.json")),
    ("foxglove.CameraCalibration", include_str!("../../schemas/foxglove/CameraCalibration.json")),
    ("foxglove.Log", include_str!("../../schemas/foxglove/Log.json")),
    ("foxglove.ImageAnnotations", include_str!("../../schemas/foxglove/ImageAnnotations.json")),
    ("foxglove.PoseInFrame", include_str!("../../schemas/foxglove/PoseInFrame.json")),
    ("foxglove.PosesInFrame", include_str!("../../schemas/foxglove/PosesInFrame.json")),
    ("foxglove.Grid", include_str!("../../schemas/foxglove/Grid.json")),
    ("foxglove.SceneUpdate", include_str!("../../schemas/foxglove/SceneUpdate.json")),
    ("histnav.VlmExchange", VLM_SCHEMA),
];

/// Our own channel's schema: one VLM query of a step. Every property has one type and an
/// absent value is left out (not `null`): Foxglove Studio turns a JSON schema into its
/// message definitions and refuses a union such as `["string", "null"]` ("Unsupported
/// type"), so a nullable field made the whole channel unreadable there.
pub const VLM_SCHEMA: &str = r#"{
  "title": "histnav.VlmExchange",
  "description": "One VLM query of a step: the prompt as sent, the reply, how it parsed, the scores",
  "type": "object",
  "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}},
    "step": {"type": "integer", "minimum": 0},
    "task": {"type": "string"},
    "prompt": {"type": "string"},
    "reply": {"type": "string"},
    "status": {"type": "string"},
    "scores": {"type": "object", "properties": {"go_forward": {"type": "number"}, "go_backward": {"type": "number"}, "turn_right": {"type": "number"}, "turn_left": {"type": "number"}}},
    "answer": {"type": "boolean"},
    "error": {"type": "string"}
  },
  "required": ["step", "task", "prompt", "reply"]
}"#;

/// Depth in metres as `16UC1`: little-endian millimetres, 0 where there is no reading (the
/// encoding's "invalid"; beyond 65.535 m is clamped there). Viewing loses nothing a
/// picture shows: the trace keeps the f32 metres.
fn depth_mm_le(depth: &[f32]) -> Vec<u8> {
    depth
        .iter()
        .flat_map(|&d| {
            let mm = if d.is_finite() && d > 0.0 { (d as f64 * 1000.0).round().min(65535.0) as u16 } else { 0 };
            mm.to_le_bytes()
        })
        .collect()
}

/// `v` with every `null` member of an object left out, at any depth (see [`VLM_SCHEMA`]).
fn without_nulls(v: Value) -> Value {
    match v {
        Value::Object(m) => Value::Object(m.into_iter().filter(|(_, x)| !x.is_null()).map(|(k, x)| (k, without_nulls(x))).collect()),
        Value::Array(a) => Value::Array(a.into_iter().map(without_nulls).collect()),
        other => other,
    }
}

/// The topics, with their schema names.
pub const TOPICS: [(&str, &str); 12] = [
    ("/tf", "foxglove.FrameTransform"),
    ("/camera/rgb", "foxglove.CompressedImage"),
    ("/camera/calibration", "foxglove.CameraCalibration"),
    ("/camera/depth", "foxglove.RawImage"),
    ("/camera/detections", "foxglove.ImageAnnotations"),
    ("/agent/pose", "foxglove.PoseInFrame"),
    ("/agent/path", "foxglove.PosesInFrame"),
    ("/map/obstacles", "foxglove.Grid"),
    ("/map/value", "foxglove.Grid"),
    ("/map/frontiers", "foxglove.SceneUpdate"),
    ("/vlm", "histnav.VlmExchange"),
    ("/vlm/log", "foxglove.Log"),
];

#[derive(Debug, Clone, Copy)]
pub struct ExportOptions {
    /// Maps, path and frontiers every N steps (and at the last).
    pub map_stride: u32,
    /// Where the export's clock starts, ns since the epoch (None: when the trace was
    /// recorded, [`recording_start_ns`]).
    pub start_ns: Option<u64>,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions { map_stride: 5, start_ns: None }
    }
}

/// What an export wrote.
#[derive(Debug, Clone)]
pub struct Exported {
    pub path: PathBuf,
    pub messages: u64,
    pub steps: u32,
}

/// The log time of a step: the export's start (the recording's time) plus
/// [`STEP_PERIOD_NS`] a step.
fn log_time(start_ns: u64, step: u32) -> u64 {
    start_ns + step as u64 * STEP_PERIOD_NS
}

fn time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

/// Where an export's clock starts: when the trace was recorded — its file's modification
/// time, in whole seconds (the trace keeps no wall time: its messages' times are step
/// numbers, so that recordings are byte-identical). The epoch when the file system does
/// not say.
pub fn recording_start_ns(trace_path: &Path) -> u64 {
    std::fs::metadata(trace_path)
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map_or(0, |d| d.as_secs() * 1_000_000_000)
}

/// A frame's RGB as PNG (lossless; about a tenth of the raw bytes for a rendered frame).
fn png(width: u32, height: u32, rgb: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Fast);
    // Encoding into memory fails only on an impossible size; the image is then empty.
    if let Ok(mut w) = enc.write_header() {
        let _ = w.write_image_data(rgb);
    }
    out
}

fn b64(bytes: &[u8]) -> String {
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

fn quat(q: &UnitQuaternion<f64>) -> Value {
    json!({"x": q.i, "y": q.j, "z": q.k, "w": q.w})
}

fn pose_json(t: &Translation3<f64>, q: &UnitQuaternion<f64>) -> Value {
    json!({"position": {"x": t.x, "y": t.y, "z": t.z}, "orientation": quat(q)})
}

fn yaw_quat(yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
}

/// The camera's optical frame in base_link: z forward (base x), x right (−base y), y down.
fn optical() -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    )))
}

fn color(c: [u8; 3], a: f64) -> Value {
    json!({"r": c[0] as f64 / 255.0, "g": c[1] as f64 / 255.0, "b": c[2] as f64 / 255.0, "a": a})
}

/// The known part of a map at twice the cell size, rows of `cols` cells.
struct PooledMaps {
    /// The corner of the first cell, in the map frame.
    ox: f64,
    oy: f64,
    cols: usize,
    /// Obstacle occupancy per cell: 0 unknown, 50 explored, 100 obstacle.
    occ: Vec<u8>,
    /// The mean value of a cell's explored cells.
    val: Vec<f32>,
}

/// The agent's obstacle and value maps pooled 2 × 2 over their known part.
fn pooled_maps(agent: &Agent) -> Option<PooledMaps> {
    let k = agent.map.known?;
    let geo = agent.map.geo;
    let (cols, rows) = ((k.i1 - k.i0) / 2 + 1, (k.j1 - k.j0) / 2 + 1);
    let (mut occ, mut val) = (vec![0u8; cols * rows], vec![0f32; cols * rows]);
    for r in 0..rows {
        for c in 0..cols {
            let (mut o, mut v, mut n) = (0u8, 0f32, 0u32);
            for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (i, j) = (k.i0 + 2 * c + di, k.j0 + 2 * r + dj);
                if i > k.i1 || j > k.j1 {
                    continue;
                }
                let idx = j * geo.size + i;
                if agent.map.is_obstacle(idx) {
                    o = 100;
                } else if agent.map.is_explored(idx) {
                    o = o.max(50);
                    v += agent.values.value(idx);
                    n += 1;
                }
            }
            occ[r * cols + c] = o;
            val[r * cols + c] = if n > 0 { v / n as f32 } else { 0.0 };
        }
    }
    let (x0, y0) = geo.center_ij(k.i0, k.j0);
    Some(PooledMaps { ox: x0 - geo.cell_m / 2.0, oy: y0 - geo.cell_m / 2.0, cols, occ, val })
}

/// The messages of one step, by topic, in the order they are written.
fn step_messages(
    trace: &Trace,
    rec: &StepRecord,
    agent: &Agent,
    frame: &crate::oracle::frame::Frame,
    path: &[(f64, f64, f64)],
    maps: bool,
    start_ns: u64,
) -> Vec<(&'static str, Value)> {
    let t = time(log_time(start_ns, rec.step));
    let p = agent.pose();
    let mut out = Vec::new();
    let base = yaw_quat(p.yaw);
    out.push((
        "/tf",
        json!({"timestamp": t, "parent_frame_id": "map", "child_frame_id": "base_link",
               "translation": {"x": p.x, "y": p.y, "z": 0.0}, "rotation": quat(&base)}),
    ));
    if rec.step == 0 {
        let h = trace.header.config.camera.height_m;
        out.push((
            "/tf",
            json!({"timestamp": t, "parent_frame_id": "base_link", "child_frame_id": "camera",
                   "translation": {"x": 0.0, "y": 0.0, "z": h}, "rotation": quat(&optical())}),
        ));
    }
    let (w, h) = (frame.width, frame.height);
    out.push(("/camera/rgb", json!({"timestamp": t, "frame_id": "camera", "format": "png", "data": b64(&png(w, h, &frame.rgb))})));
    // The pinhole the agent's maps assume (docs/env-protocol.md): with it the 3D panel
    // projects the image and turns the depth image into a point cloud.
    let cam = trace.header.config.camera;
    let (f, cx, cy) = (cam.focal(), cam.cx(), cam.cy());
    out.push((
        "/camera/calibration",
        json!({"timestamp": t, "frame_id": "camera", "width": w, "height": h, "distortion_model": "plumb_bob",
               "D": [0.0, 0.0, 0.0, 0.0, 0.0], "K": [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
               "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], "P": [f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0]}),
    ));
    out.push((
        "/camera/depth",
        json!({"timestamp": t, "frame_id": "camera", "width": w, "height": h, "encoding": "16UC1", "step": 2 * w,
               "data": b64(&depth_mm_le(&frame.depth))}),
    ));
    let (points, texts) = match &rec.detection {
        Some(d) => {
            let [x0, y0, x1, y1] = d.bbox.map(|v| v as f64);
            let corners: Vec<Value> = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)].iter().map(|(x, y)| json!({"x": x, "y": y})).collect();
            (
                vec![
                    json!({"timestamp": t, "type": 2, "points": corners, "outline_color": color([255, 230, 0], 1.0), "outline_colors": [],
                            "fill_color": color([0, 0, 0], 0.0), "thickness": 2.0}),
                ],
                vec![
                    json!({"timestamp": t, "position": {"x": x0, "y": (y0 - 2.0).max(0.0)}, "text": format!("{} {:.2}", d.category, d.confidence),
                            "font_size": 12.0, "text_color": color([255, 230, 0], 1.0), "background_color": color([0, 0, 0], 0.7)}),
                ],
            )
        }
        None => (Vec::new(), Vec::new()),
    };
    out.push(("/camera/detections", json!({"circles": [], "points": points, "texts": texts})));
    out.push(("/agent/pose", json!({"timestamp": t, "frame_id": "map", "pose": pose_json(&Translation3::new(p.x, p.y, 0.0), &base)})));
    if maps {
        let poses: Vec<Value> = path.iter().map(|&(x, y, yaw)| pose_json(&Translation3::new(x, y, 0.0), &yaw_quat(yaw))).collect();
        out.push(("/agent/path", json!({"timestamp": t, "frame_id": "map", "poses": poses})));
        if let Some(PooledMaps { ox, oy, cols, occ, val }) = pooled_maps(agent) {
            let cell = 2.0 * agent.map.geo.cell_m;
            let origin = pose_json(&Translation3::new(ox, oy, 0.0), &UnitQuaternion::identity());
            out.push((
                "/map/obstacles",
                json!({"timestamp": t, "frame_id": "map", "pose": origin, "column_count": cols, "cell_size": {"x": cell, "y": cell},
                       "row_stride": cols, "cell_stride": 1, "fields": [{"name": "occupancy", "offset": 0, "type": 1}], "data": b64(&occ)}),
            ));
            out.push((
                "/map/value",
                json!({"timestamp": t, "frame_id": "map", "pose": origin, "column_count": cols, "cell_size": {"x": cell, "y": cell},
                       "row_stride": 4 * cols, "cell_stride": 4, "fields": [{"name": "value", "offset": 0, "type": 7}],
                       "data": b64(bytemuck::cast_slice::<f32, u8>(&val))}),
            ));
        }
        let geo = agent.map.geo;
        let identity = quat(&UnitQuaternion::identity());
        let cubes: Vec<Value> = agent
            .frontiers
            .frontier_cells()
            .map(|i| {
                let (x, y) = geo.center(i as usize);
                json!({"pose": {"position": {"x": x, "y": y, "z": 0.02}, "orientation": identity}, "size": {"x": geo.cell_m, "y": geo.cell_m, "z": 0.04},
                       "color": color(crate::viz::episode::FRONTIER, 0.9)})
            })
            .collect();
        let mut spheres = Vec::new();
        if let Some(f) = rec.frontier {
            let (x, y) = geo.center(f as usize);
            spheres.push(
                json!({"pose": {"position": {"x": x, "y": y, "z": 0.1}, "orientation": identity}, "size": {"x": 0.3, "y": 0.3, "z": 0.3},
                                "color": color(crate::viz::episode::CHOSEN, 1.0)}),
            );
        }
        if let Some([x, y]) = rec.goal {
            spheres.push(
                json!({"pose": {"position": {"x": x, "y": y, "z": 0.1}, "orientation": identity}, "size": {"x": 0.2, "y": 0.2, "z": 0.2},
                                "color": color(crate::viz::episode::WAYPOINT, 1.0)}),
            );
        }
        let entity = |id: &str, cubes: Vec<Value>, spheres: Vec<Value>| {
            json!({"timestamp": t, "frame_id": "map", "id": id, "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false, "metadata": [],
                   "arrows": [], "cubes": cubes, "spheres": spheres, "cylinders": [], "lines": [], "triangles": [], "texts": [], "models": []})
        };
        out.push((
            "/map/frontiers",
            json!({"deletions": [], "entities": [entity("frontiers", cubes, Vec::new()), entity("chosen", Vec::new(), spheres)]}),
        ));
    }
    // The step's VLM queries: the prompt as the trace's request fields hold it.
    let prompts = crate::viz::vlm_prompts(trace, rec.step);
    for (k, x) in rec.vlm.iter().enumerate() {
        out.push((
            "/vlm",
            without_nulls(
                json!({"timestamp": t, "step": rec.step, "task": x.task, "prompt": prompts.get(k).copied().unwrap_or(""), "reply": x.reply,
                   "status": x.status, "scores": x.scores, "answer": x.answer, "error": x.error}),
            ),
        ));
        // The same as a log line, which Foxglove's Log panel shows and filters.
        let (level, said) = match &x.error {
            Some(e) => (3, format!("failed: {e}")),
            None => (2, x.reply.replace('\n', " ")),
        };
        out.push((
            "/vlm/log",
            json!({"timestamp": t, "level": level, "message": format!("step {} {}: {said}", rec.step, x.task), "name": "vlm", "file": "", "line": 0}),
        ));
    }
    out
}

/// Replays `trace` and writes `<id>.<policy>.foxglove.mcap` into `dir`.
pub fn export_trace(trace: &Trace, dir: &Path, opts: &ExportOptions) -> Result<Exported, VizError> {
    let spec = &trace.header.episode;
    let stem = crate::run::set::trace_file_name(&spec.id, trace.header.config.agent.policy);
    let path = dir.join(stem.replace(".mcap", ".foxglove.mcap"));
    let encoding = |e: mcap::McapError| VizError::Encode { path: path.clone(), reason: e.to_string() };
    let file = std::fs::File::create(&path).map_err(|source| VizError::File { path: path.clone(), source })?;
    let mut w = mcap::WriteOptions::new().profile("").create(BufWriter::new(file)).map_err(encoding)?;
    let mut schema_ids = BTreeMap::new();
    for (name, doc) in SCHEMAS {
        schema_ids.insert(name, w.add_schema(name, "jsonschema", doc.as_bytes()).map_err(encoding)?);
    }
    let mut channels = BTreeMap::new();
    for (topic, schema) in TOPICS.iter() {
        channels.insert(*topic, (w.add_channel(schema_ids[schema], topic, "json", &BTreeMap::new()).map_err(encoding)?, 0u32));
    }
    let start_ns = opts.start_ns.unwrap_or_else(|| recording_start_ns(Path::new(&trace.path)));
    let total = trace.steps.len() as u32;
    let stride = opts.map_stride.max(1);
    let mut path_so_far = Vec::new();
    let mut failure: Option<mcap::McapError> = None;
    let mut messages = 0u64;
    let (outcome, _) = replay_trace_observed(trace, None, &mut |rec, view| {
        if failure.is_some() {
            return;
        }
        let p = view.agent.pose();
        path_so_far.push((p.x, p.y, p.yaw));
        let maps = rec.step % stride == 0 || rec.step + 1 >= total;
        for (topic, msg) in step_messages(trace, rec, view.agent, &view.observation.frame, &path_so_far, maps, start_ns) {
            let (id, seq) = channels.get_mut(topic).expect("every topic has a channel");
            *seq += 1;
            let log_time = log_time(start_ns, rec.step);
            let header = mcap::records::MessageHeader { channel_id: *id, sequence: *seq, log_time, publish_time: log_time };
            let bytes = serde_json::to_vec(&msg).unwrap_or_default();
            if let Err(e) = w.write_to_known_channel(&header, &bytes) {
                failure = Some(e);
                return;
            }
            messages += 1;
        }
    })?;
    if let Some(e) = failure {
        return Err(encoding(e));
    }
    if let Some(d) = outcome.divergence {
        let _ = w.finish();
        let _ = std::fs::remove_file(&path);
        return Err(VizError::Diverged { trace: trace.path.clone(), step: d.step, kind: d.kind.to_string(), then: "; nothing exported" });
    }
    // What the native trace says of the episode, as MCAP metadata (Foxglove lists it).
    // Written after the messages: writing a metadata record closes the open chunk, and
    // one closed before any message holds only schemas and channels, indexed as spanning
    // time 0 — a viewer then starts the recording at 1970 (seen in Foxglove Studio).
    let mut meta = BTreeMap::new();
    meta.insert("episode".to_string(), spec.id.clone());
    meta.insert("target".to_string(), spec.target.to_string());
    meta.insert("policy".to_string(), trace.header.config.agent.policy.to_string());
    meta.insert("sim".to_string(), trace.header.config.sim.clone());
    if let Some(r) = trace.footer.as_ref().and_then(|f| f.result.as_ref()) {
        meta.insert("outcome".to_string(), if r.success { "success".into() } else { "failure".into() });
        meta.insert("steps".to_string(), r.steps.to_string());
        meta.insert("spl".to_string(), format!("{:.3}", r.spl));
        if let Some(c) = r.cause() {
            meta.insert("failure_cause".to_string(), c.as_str().to_string());
        }
    }
    w.write_metadata(&mcap::records::Metadata { name: "histnav.episode".into(), metadata: meta }).map_err(encoding)?;
    w.finish().map_err(encoding)?;
    Ok(Exported { path, messages, steps: outcome.steps })
}
