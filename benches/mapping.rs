//! Per-frame mapping cost on VLFM's own benchmark frames (../shared/bench/vlfm_frames),
//! side by side with VLFM's Python figures measured on the same frames and machine kind.
//!
//! Same input as VLFM's run: 166 depth frames, 640×480, HFOV 79°, camera 0.88 m, depth
//! 0.5–5.0 m, a 1000×1000 map at 5 cm, obstacles 0.61–0.88 m (VLFM's HM3D band), agent
//! radius 0.18 m, the frame's scalar `values[i]` as the forward score. One thread.
//!
//! Both clocks start at the depth each pipeline is given. VLFM's driver divides the PNG
//! codes by 65535 (Habitat's normalised depth, VLFM's input) before its clock starts; here
//! the codes become f32 metres with 0 for a hole (what the env protocol delivers to the
//! agent, `docs/env-protocol.md`) in a conversion that is timed on its own row and left
//! out of the total. VLFM's first stage fills the holes; histnav has none to run (a hole,
//! 0, lies outside every height band, and a column without a band pixel is free to the
//! camera's range, which is what filling a hole as "far" gives): the final maps' digest is
//! the same with the holes filled as far (checked when this was written: b34308a2…).
//!
//! Run: `cargo bench --bench mapping` (set HISTNAV_VLFM_FRAMES to read frames elsewhere).
#![allow(clippy::disallowed_methods, reason = "a bench measures time")]

use histnav::core::frontier::{FrontierConfig, Frontiers};
use histnav::core::grid::{ChangeLog, MapGeometry};
use histnav::core::obstacle_map::{ObstacleConfig, ObstacleMap};
use histnav::core::planner::Planner;
use histnav::core::value_map::{ValueMap, ValueMapConfig};
use histnav::math::Pose2;
use histnav::oracle::env::CameraSpec;
use histnav::oracle::frame::Frame;
use std::path::PathBuf;
use std::time::Instant;

/// A hole in the env protocol's depth (no reading).
const HOLE: f32 = 0.0;

/// A frame's PNG code as the env protocol's depth: Habitat-normalised depth to metres,
/// code 0 a [`HOLE`]. Both values computed and one selected: no branch, so a loop over a
/// frame vectorises.
#[inline]
fn metres(q: u16) -> f32 {
    let v = 0.5 + 4.5 * q as f32 / 65535.0;
    if q == 0 {
        HOLE
    } else {
        v
    }
}

fn frames_dir() -> PathBuf {
    std::env::var_os("HISTNAV_VLFM_FRAMES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/bench/vlfm_frames"))
}

fn load_png16(path: &std::path::Path) -> (u32, u32, Vec<u16>) {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    let px = buf[..info.buffer_size()].chunks_exact(2).map(|b| u16::from_be_bytes([b[0], b[1]])).collect();
    (info.width, info.height, px)
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn main() {
    let dir = frames_dir();
    let Ok(poses) = std::fs::read_to_string(dir.join("poses.json")) else {
        eprintln!("mapping bench: no frames at {} (set HISTNAV_VLFM_FRAMES); skipped", dir.display());
        return;
    };
    let poses: serde_json::Value = serde_json::from_str(&poses).unwrap();
    let xy: Vec<[f64; 3]> = serde_json::from_value(poses["xy_yaw"].clone()).unwrap();
    let values: Vec<f64> = serde_json::from_value(poses["values"].clone()).unwrap();
    let raw: Vec<Vec<u16>> = (0..xy.len()).map(|i| load_png16(&dir.join(format!("depth_{i:03}.png"))).2).collect();
    let cam = CameraSpec::default();
    let geo = MapGeometry { size: 1000, cell_m: 0.05 };
    let ocfg = ObstacleConfig { min_obstacle_height: 0.61, max_obstacle_height: 0.88, agent_radius: 0.18 };
    let fov = 79f32.to_radians();
    // The input conversion first (timed, not in the total), then the pipeline's stages.
    let stages = [
        "input: PNG codes to f32 metres, holes 0 (not in the total)",
        "obstacle map + explored cone",
        "frontier update",
        "value map (cone, Eq. 1-3)",
        "frontier scoring",
    ];
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); stages.len() + 1];
    let passes = 5;
    let mut last = None;
    for _pass in 0..passes {
        let mut map = ObstacleMap::new(geo, ocfg);
        let mut fr = Frontiers::new(geo, FrontierConfig::default());
        let mut vm = ValueMap::new(geo, ValueMapConfig::default());
        let mut log = ChangeLog::default();
        let mut frame = Frame::blank(cam.width, cam.height);
        let mut scores = Vec::new();
        for (i, q) in raw.iter().enumerate() {
            let pose = Pose2::new(xy[i][0], xy[i][1], xy[i][2]);
            let t0 = Instant::now();
            for (d, &q) in frame.depth.iter_mut().zip(q) {
                *d = metres(q);
            }
            let t1 = Instant::now();
            map.update(&frame, &cam, &pose, &mut log);
            let t2 = Instant::now();
            fr.update(&map, map.dirty.unwrap());
            let t3 = Instant::now();
            vm.project_cone(&map.cone, fov, values[i] as f32, &mut log);
            let t4 = Instant::now();
            scores.clear();
            scores.extend(fr.list.iter().map(|f| vm.value_around(f.x, f.y)));
            let t5 = Instant::now();
            log.clear();
            let ts = [t0, t1, t2, t3, t4, t5];
            for k in 0..stages.len() {
                times[k].push((ts[k + 1] - ts[k]).as_secs_f64() * 1e3);
            }
            times[stages.len()].push((t5 - t1).as_secs_f64() * 1e3);
        }
        last = Some((map, fr, vm, pose_of(&xy)));
    }
    // VLFM's medians from ../shared/bench/vlfm_mapping.md (measured on the Zen 3 machine
    // kind; docs/performance.md has VLFM timed beside this bench on other machines).
    // VLFM's stage beside each of the pipeline's (None: inside VLFM's obstacle stage).
    let vlfm = [Some(28.6), None, Some(24.0), Some(0.37)];
    println!("# mapping per frame, {} frames × {passes} passes, 640×480, 1000×1000 map, one thread", raw.len());
    println!("| stage | histnav ms (median) | VLFM ms (median, shared/bench) | ratio |");
    println!("|---|---|---|---|");
    println!("| {} | {:.3} | – (before VLFM's clock too) | – |", stages[0], median(&mut times[0]));
    println!("| depth hole filling | none (a hole is outside every band) | 18 | – |");
    for (k, v) in (1..).zip(vlfm) {
        let m = median(&mut times[k]);
        match v {
            Some(v) => println!("| {} | {m:.3} | {v} | {:.0}× |", stages[k], v / m),
            None => println!("| {} | {m:.3} | – | (in VLFM's obstacle stage) |", stages[k]),
        }
    }
    let total = median(&mut times[stages.len()]);
    println!("| **total** | **{total:.3}** | **≈ 70 (70–74)** | **{:.0}×** |", 70.0 / total);
    let (map, fr, vm, pose) = last.unwrap();
    println!();
    println!("final state: {} obstacle cells, {} explored cells, {} frontiers", map.obstacle_cells, map.explored_cells, fr.list.len());
    for f in &fr.list {
        println!("  frontier midpoint ({:.2}, {:.2}) m, {} cells", f.x, f.y, f.size);
    }
    println!("final maps' sha256 (obstacle classes, explored, value, confidence): {}", digest(&map, &vm, geo.cells()));
    // Planning on the final map from the last pose, to every frontier.
    let mut planner = Planner::new(geo.cells());
    let start = geo.cell(pose.x, pose.y).unwrap();
    let targets: Vec<u32> = fr.list.iter().map(|f| f.cell).collect();
    let mut pt = Vec::new();
    for _ in 0..20 {
        let t = Instant::now();
        planner.plan(&map, start, 12, &targets);
        planner.finish();
        pt.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mut full = Vec::new();
    for _ in 0..20 {
        let t = Instant::now();
        planner.plan(&map, start, 12, &[]);
        planner.finish();
        full.push(t.elapsed().as_secs_f64() * 1e3);
    }
    println!(
        "planning on the final map: {:.3} ms to every frontier, {:.3} ms whole known region (median of 20)",
        median(&mut pt),
        median(&mut full)
    );
    println!();
    println!("# scaling: mapping ms per frame (median; first and last third of the sequence)");
    println!("| map | resolution | all frames | first third | last third |");
    println!("|---|---|---|---|---|");
    for (size, step) in [(500, 1), (1000, 1), (2000, 1), (1000, 2), (1000, 4)] {
        let (all, first, last) = scaling_run(&raw, &xy, &values, size, step);
        println!("| {size}² | {}×{} | {all:.3} | {first:.3} | {last:.3} |", 640 / step, 480 / step);
    }
}

/// Mapping cost (obstacle map + frontiers + value map + scoring) per frame for one map size
/// and one resolution (frames subsampled from 640×480 with the intrinsics scaled to match).
fn scaling_run(raw: &[Vec<u16>], xy: &[[f64; 3]], values: &[f64], size: usize, step: usize) -> (f64, f64, f64) {
    let cam = CameraSpec::with_resolution(640 / step as u32, 480 / step as u32);
    let geo = MapGeometry { size, cell_m: 0.05 };
    let ocfg = ObstacleConfig { min_obstacle_height: 0.61, max_obstacle_height: 0.88, agent_radius: 0.18 };
    let mut map = ObstacleMap::new(geo, ocfg);
    let mut fr = Frontiers::new(geo, FrontierConfig::default());
    let mut vm = ValueMap::new(geo, ValueMapConfig::default());
    let mut log = ChangeLog::default();
    let mut frame = Frame::blank(cam.width, cam.height);
    let mut per_frame = Vec::new();
    for (i, q) in raw.iter().enumerate() {
        for v in 0..cam.height as usize {
            for u in 0..cam.width as usize {
                frame.depth[v * cam.width as usize + u] = metres(q[(v * step) * 640 + u * step]);
            }
        }
        let pose = Pose2::new(xy[i][0], xy[i][1], xy[i][2]);
        let t = Instant::now();
        map.update(&frame, &cam, &pose, &mut log);
        fr.update(&map, map.dirty.unwrap());
        vm.project_cone(&map.cone, 79f32.to_radians(), values[i] as f32, &mut log);
        let s: f32 = fr.list.iter().map(|f| vm.value_around(f.x, f.y)).sum();
        std::hint::black_box(s);
        log.clear();
        per_frame.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let n = per_frame.len();
    let (first, last) = (per_frame[..n / 3].to_vec(), per_frame[2 * n / 3..].to_vec());
    let med = |mut v: Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    (med(per_frame), med(first), med(last))
}

fn pose_of(xy: &[[f64; 3]]) -> Pose2 {
    let l = xy.last().unwrap();
    Pose2::new(l[0], l[1], l[2])
}

/// The final maps, cell by cell, in one digest: a change to the bench's input or to the
/// pipeline that moves any cell shows here, not only in the counts above.
fn digest(map: &ObstacleMap, vm: &ValueMap, cells: usize) -> String {
    use sha2::Digest;
    let mut h = sha2::Sha256::new();
    h.update(map.classes());
    h.update(map.explored_layer());
    for i in 0..cells {
        h.update(vm.value(i).to_bits().to_le_bytes());
        h.update(vm.conf(i).to_bits().to_le_bytes());
    }
    h.finalize().iter().take(8).map(|b| format!("{b:02x}")).collect()
}
