//! histnav's `vlfm` value map against what VLFM's own mapping code computes on the same
//! frames, poses and scores (`../shared/bench/vlfm_reference/`, made by running VLFM's
//! unmodified code; its README says how). Read when `../shared` is there; skipped, saying
//! so, otherwise.

use histnav::core::frontier::{FrontierConfig, Frontiers};
use histnav::core::grid::{ChangeLog, MapGeometry};
use histnav::core::obstacle_map::{ObstacleConfig, ObstacleMap};
use histnav::core::value_map::{ValueMap, ValueMapConfig};
use histnav::math::Pose2;
use histnav::oracle::env::CameraSpec;
use histnav::oracle::frame::Frame;
use std::path::PathBuf;

fn bench_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/bench")
}

fn load_png16(path: &std::path::Path) -> Vec<u16> {
    let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size().unwrap()];
    let info = r.next_frame(&mut buf).unwrap();
    buf[..info.buffer_size()].chunks_exact(2).map(|b| u16::from_be_bytes([b[0], b[1]])).collect()
}

/// Agreement at one checkpoint.
#[derive(Debug, Default)]
pub struct Agreement {
    /// Lattice points both maps call seen, and |value difference| over them.
    pub points: usize,
    pub value_mean_abs: f64,
    pub value_max_abs: f64,
    pub conf_mean_abs: f64,
    /// VLFM's frontier points, and |value difference| of their values by VLFM's rule.
    pub frontiers: usize,
    pub frontier_max_abs: f64,
    /// Frontier points one map has seen around and the other not.
    pub frontiers_unseen: usize,
}

/// Feeds the reference frames through histnav's mapping and `vlfm` value map, comparing at
/// every checkpoint: the `vlfm` policy's own projection, or a `planted` rule (of the cell's
/// angle, the field of view and the cell's confidence so far) for the confidence fused. Frontier values by VLFM's rule ([`ValueMap::vlfm_waypoint_value`]).
fn compare(planted: Option<&dyn Fn(f32, f32, f32) -> f32>) -> Option<Vec<(usize, Agreement)>> {
    let dir = bench_dir();
    let reference = std::fs::read_to_string(dir.join("vlfm_reference/reference.json")).ok()?;
    let reference: serde_json::Value = serde_json::from_str(&reference).unwrap();
    let poses: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("vlfm_frames/poses.json")).unwrap()).unwrap();
    let xy: Vec<[f64; 3]> = serde_json::from_value(poses["xy_yaw"].clone()).unwrap();
    let itm: Vec<f32> = serde_json::from_value(reference["itm_values"].clone()).unwrap();
    let cam = CameraSpec::default();
    let geo = MapGeometry { size: 1000, cell_m: 0.05 };
    let ocfg = ObstacleConfig { min_obstacle_height: 0.61, max_obstacle_height: 0.88, agent_radius: 0.18 };
    let fov = 79f32.to_radians();
    let mut map = ObstacleMap::new(geo, ocfg);
    let mut fr = Frontiers::new(geo, FrontierConfig::default());
    let mut vm = ValueMap::new(geo, ValueMapConfig::default());
    let mut log = ChangeLog::default();
    let mut frame = Frame::blank(cam.width, cam.height);
    let checkpoints = reference["checkpoints"].as_array().unwrap();
    let mut out = Vec::new();
    for (i, p) in xy.iter().enumerate() {
        let q = load_png16(&dir.join(format!("vlfm_frames/depth_{i:03}.png")));
        let far = cam.max_depth as f32;
        for (d, &q) in frame.depth.iter_mut().zip(&q) {
            *d = if q == 0 { far } else { 0.5 + 4.5 * q as f32 / 65535.0 };
        }
        frame.invalidate();
        let pose = Pose2::new(p[0], p[1], p[2]);
        map.update(&frame, &cam, &pose, &mut log);
        fr.update(&map, map.dirty.unwrap());
        match planted {
            None => vm.project_cone_vlfm(&map.cone, fov, itm[i], &mut log),
            Some(rule) => vm.project_cone_with(&map.cone, itm[i], |angle, now| rule(angle, fov, now), &mut log),
        }
        log.clear();
        let Some(c) = checkpoints.iter().find(|c| c["frame"].as_u64() == Some(i as u64)) else { continue };
        let mut a = Agreement::default();
        let lattice: Vec<[f64; 2]> = serde_json::from_value(c["lattice_xy"].clone()).unwrap();
        let values: Vec<f64> = serde_json::from_value(c["lattice_value"].clone()).unwrap();
        let confs: Vec<f64> = serde_json::from_value(c["lattice_confidence"].clone()).unwrap();
        for ((pt, v), cf) in lattice.iter().zip(&values).zip(&confs) {
            let Some(idx) = geo.cell(pt[0], pt[1]) else { continue };
            if vm.conf(idx) <= 0.0 || *cf <= 0.0 {
                continue;
            }
            let dv = (vm.value(idx) as f64 - v).abs();
            a.points += 1;
            a.value_mean_abs += dv;
            a.value_max_abs = a.value_max_abs.max(dv);
            a.conf_mean_abs += (vm.conf(idx) as f64 - cf).abs();
        }
        if a.points > 0 {
            a.value_mean_abs /= a.points as f64;
            a.conf_mean_abs /= a.points as f64;
        }
        let fxy: Vec<[f64; 2]> = serde_json::from_value(c["sorted_frontiers_xy"].clone()).unwrap();
        let fval: Vec<f64> = serde_json::from_value(c["sorted_values"].clone()).unwrap();
        for (pt, v) in fxy.iter().zip(&fval) {
            a.frontiers += 1;
            let ours = vm.vlfm_waypoint_value(pt[0], pt[1], histnav::core::value_map::VLFM_WAYPOINT_RADIUS_M) as f64;
            if (ours < 0.0) != (*v < 0.0) {
                a.frontiers_unseen += 1;
            } else {
                a.frontier_max_abs = a.frontier_max_abs.max((ours - v).abs());
            }
        }
        out.push((i, a));
    }
    Some(out)
}

/// The tolerances, and what they allow (docs/results.md, "Against VLFM's own code").
/// The two maps share the cell size and the origin but not the obstacle pipeline (VLFM's
/// OpenCV contours and hole filling against histnav's height band), so cells at the edge
/// of what was seen differ; the means say how well the rest agrees.
const VALUE_MEAN: f64 = 0.003;
const VALUE_MAX: f64 = 0.1;
const CONF_MEAN: f64 = 0.05;
const FRONTIER: f64 = 0.015;

/// The checkpoints where the figures lie outside the tolerances, in words.
fn outside(found: &[(usize, Agreement)]) -> Vec<String> {
    let mut out = Vec::new();
    // A frontier point that one map has seen around and the other not (VLFM's −1) is a
    // difference of the grids' edges; at most one is allowed over the whole sequence.
    let unseen: usize = found.iter().map(|(_, a)| a.frontiers_unseen).sum();
    if unseen > 1 {
        out.push(format!("{unseen} frontier points seen around by one map only"));
    }
    for (i, a) in found {
        if a.points < 500
            || a.value_mean_abs > VALUE_MEAN
            || a.value_max_abs > VALUE_MAX
            || a.conf_mean_abs > CONF_MEAN
            || a.frontier_max_abs > FRONTIER
        {
            out.push(format!("after frame {i}: {a:?}"));
        }
    }
    out
}

#[test]
fn the_vlfm_value_map_agrees_with_vlfms_own_code_on_its_frames() {
    let Some(found) = compare(None) else {
        eprintln!("skipped: no ../shared/bench/vlfm_reference (VLFM's own maps) beside the repository");
        return;
    };
    for (i, a) in &found {
        eprintln!("after frame {i}: {a:?}");
    }
    assert_eq!(found.len(), 12, "every checkpoint compared");
    let bad = outside(&found);
    assert!(bad.is_empty(), "histnav's vlfm value map differs from VLFM's code: {bad:#?}");
    // The rules the comparison must see: without VLFM's decision threshold (every new
    // confidence fused), or with the confidence's floor gone (a plain cos²), it fails.
    use histnav::core::value_map::vlfm_confidence;
    let fused_always = |a: f32, fov: f32, _: f32| vlfm_confidence(a, fov);
    assert!(!outside(&compare(Some(&fused_always)).unwrap()).is_empty(), "the decision threshold went unseen");
    let no_floor = |a: f32, fov: f32, now: f32| {
        let c = ((vlfm_confidence(a, fov) - 0.25) / 0.75).max(0.0);
        if c < histnav::core::value_map::VLFM_DECISION_THRESHOLD && c < now {
            0.0
        } else {
            c
        }
    };
    assert!(!outside(&compare(Some(&no_floor)).unwrap()).is_empty(), "the confidence's floor went unseen");
}
