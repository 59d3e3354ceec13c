#!/usr/bin/env python3
"""Times VLFM's own mapping code on ../shared/bench/vlfm_frames, per stage, one thread:
the VLFM side of target 3's side-by-side figure (docs/performance.md, sessions 28-29).
Run it beside `cargo bench --bench mapping`, alternating, on one machine.

This script calls VLFM's code; it contains none of it, and histnav does not ship it.
Set-up (once; a network to GitHub and PyPI, not needed by histnav itself):

    mkdir vlfm-side && cd vlfm-side
    git clone https://github.com/bdaiinstitute/vlfm && git -C vlfm checkout 584ed56
    git clone https://github.com/naokiyokoyama/frontier_exploration \
        && git -C frontier_exploration checkout 8523aa8
    git clone https://github.com/naokiyokoyama/depth_camera_filtering \
        && git -C depth_camera_filtering checkout 39d6e2f
    python3.11 -m venv venv
    venv/bin/pip install numpy==1.26.4 opencv-python-headless==4.5.5.64 numba==0.60.0

Then, from histnav's checkout:

    VLFM_SIDE=path/to/vlfm-side path/to/vlfm-side/venv/bin/python scripts/vlfm-mapping-time.py

Per frame, as vlfm_mapping.md's method: `filter_depth` on the normalised depth (the PNG
codes / 65535, computed before the clock starts), `ObstacleMap.update_map`,
`ValueMap.update_map` with the frame's ITM score, `ValueMap.sort_waypoints(frontiers, 0.5)`,
with VLFM's HM3D parameters from vlfm_reference/reference.json. One untimed pass (numba
compiles), then ROUNDS timed passes (3), each printing its median ms per stage; then the
final state, which must be vlfm_mapping.md's (1402 obstacle cells, 26689 explored, one
frontier near (3.89, -3.46) m), and whether the final maps equal vlfm_reference's
maps_165.npz cell for cell.

Environment: VLFM_SIDE (the set-up directory above; required), VLFM_FRAMES
(../shared/bench/vlfm_frames), VLFM_REFERENCE (../shared/bench/vlfm_reference/reference.json),
ROUNDS (3). Exit status 2 for a missing directory or file.
"""
import json
import os
import sys
import time

# One thread, as the histnav bench: set before numpy, numba and OpenCV start theirs.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

HERE = os.path.dirname(os.path.abspath(__file__))
SHARED = os.path.join(HERE, "..", "..", "shared", "bench")


def need(path, what):
    if not os.path.exists(path):
        print(f"vlfm-mapping-time: {what} not found at {path} (see this script's set-up)", file=sys.stderr)
        sys.exit(2)
    return path


side = os.environ.get("VLFM_SIDE")
if not side:
    print("vlfm-mapping-time: set VLFM_SIDE to the directory with VLFM's checkouts (see the set-up above)", file=sys.stderr)
    sys.exit(2)
for repo in ("vlfm", "frontier_exploration", "depth_camera_filtering"):
    sys.path.insert(0, need(os.path.join(side, repo), f"the {repo} checkout"))
frames = need(os.environ.get("VLFM_FRAMES", os.path.join(SHARED, "vlfm_frames")), "the frames")
reference = need(os.environ.get("VLFM_REFERENCE", os.path.join(SHARED, "vlfm_reference", "reference.json")), "reference.json")

import numpy as np  # noqa: E402
import cv2  # noqa: E402

cv2.setNumThreads(1)
from depth_camera_filtering import filter_depth  # noqa: E402
from vlfm.mapping.obstacle_map import ObstacleMap  # noqa: E402
from vlfm.mapping.value_map import ValueMap  # noqa: E402
from vlfm.utils.geometry_utils import xyz_yaw_to_tf_matrix  # noqa: E402

ref = json.load(open(reference))
poses = json.load(open(need(os.path.join(frames, "poses.json"), "poses.json")))
cam, prm = ref["camera"], ref["params"]
fx = ref["fx"]
fov = np.deg2rad(cam["hfov_deg"])
# VLFM's input, Habitat's normalised depth: made before any clock starts.
depths = []
for i in range(len(poses["xy_yaw"])):
    png = need(os.path.join(frames, f"depth_{i:03d}.png"), f"frame {i}")
    depths.append(cv2.imread(png, cv2.IMREAD_UNCHANGED).astype(np.float32) / 65535.0)


def run():
    om = ObstacleMap(
        min_height=prm["min_obstacle_height"],
        max_height=prm["max_obstacle_height"],
        area_thresh=prm["obstacle_map_area_threshold"],
        agent_radius=prm["agent_radius"],
        hole_area_thresh=prm["hole_area_thresh"],
        size=prm["map_size"],
    )
    vm = ValueMap(value_channels=1, use_max_confidence=False, size=prm["map_size"])
    t = {k: [] for k in ("fill", "obstacle", "value", "scoring", "total")}
    for i, (x, y, yaw) in enumerate(poses["xy_yaw"]):
        t0 = time.perf_counter()
        d = filter_depth(depths[i].copy(), blur_type=None)
        t1 = time.perf_counter()
        tf = xyz_yaw_to_tf_matrix(np.array([x, y, cam["height_m"]]), yaw)
        om.update_map(d, tf, cam["min_depth"], cam["max_depth"], fx, fx, fov)
        t2 = time.perf_counter()
        vm.update_map(np.array([ref["itm_values"][i]]), d, tf, cam["min_depth"], cam["max_depth"], fov)
        t3 = time.perf_counter()
        if len(om.frontiers) > 0:
            vm.sort_waypoints(om.frontiers, 0.5)
        t4 = time.perf_counter()
        for k, a, b in (("fill", t0, t1), ("obstacle", t1, t2), ("value", t2, t3), ("scoring", t3, t4), ("total", t0, t4)):
            t[k].append((b - a) * 1e3)
    return om, vm, t


om, vm, _ = run()  # numba compiles; the caches warm
rounds = int(os.environ.get("ROUNDS", "3"))
for r in range(rounds):
    om, vm, t = run()
    print(f"round {r + 1}: " + ", ".join(f"{k} {np.median(v):.2f} ms" for k, v in t.items()), flush=True)

print("final:", int(om._map.sum()), "obstacle cells,", int(om.explored_area.sum()), "explored cells,",
      len(om.frontiers), "frontiers", om.frontiers.tolist())
# The final maps against the reference's (vlfm_reference/maps_165.npz, made by the same code).
last = np.load(need(os.path.join(os.path.dirname(reference), "maps_165.npz"), "maps_165.npz"))
ours = {"obstacle": om._map, "explored": om.explored_area, "value": vm._value_map[..., 0], "confidence": vm._map}
same = {k: bool(np.array_equal(np.asarray(v).astype(last[k].dtype), last[k])) for k, v in ours.items()}
print("final maps equal to vlfm_reference/maps_165.npz:", same)
