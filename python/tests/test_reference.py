"""The reference world: what it renders and how it moves."""

import math

import numpy as np

from histnav_env.reference import CLASSES, ReferenceEnv


def arrays(obs):
    h, w = obs["height"], obs["width"]
    rgb = np.frombuffer(obs["rgb"], np.uint8).reshape(h, w, 3)
    depth = np.frombuffer(obs["depth"], "<f4").reshape(h, w)
    sem = np.frombuffer(obs["semantic"], "<u4").reshape(h, w)
    return rgb, depth, sem


def test_frames_have_floor_walls_ceiling_and_depth_in_range():
    env = ReferenceEnv(64, 48)
    rgb, depth, sem = arrays(env.reset("ref-living-bed"))
    kinds = set(np.unique(sem >> 24).tolist())
    assert {2, 3, 5} <= kinds  # floor, wall, ceiling
    assert depth.min() >= 0.5 and depth.max() <= 5.0
    # Floor only below the horizon, ceiling only above it (objects and walls anywhere).
    assert (sem[-1] >> 24 == 2).mean() > 0.5 and (sem[0] >> 24 == 5).any()
    assert not (sem[:24] >> 24 == 2).any() and not (sem[24:] >> 24 == 5).any()
    # Closer floor rows are nearer.
    assert depth[-1].mean() < depth[30].mean()


def test_the_target_is_seen_with_its_class_code_when_faced():
    env = ReferenceEnv(64, 48)
    env.reset("ref-kitchen-chair")
    # Turn until the chair (class 0) is in view.
    seen = False
    for _ in range(12):
        _, _, sem = arrays(env.step("turn_left"))
        objs = sem[(sem >> 24) == 1]
        if ((objs >> 16) & 0xFF == CLASSES["chair"]).any():
            seen = True
            break
    assert seen


def test_moves_turns_collisions_and_the_relative_pose():
    env = ReferenceEnv(32, 24)
    env.reset("ref-living-sofa")  # facing north (+y) from (4.0, 0.8)
    o = env.step("move_forward")
    assert abs(o["pose"]["x"] - 0.25) < 1e-9 and abs(o["pose"]["y"]) < 1e-9 and not o["collided"]
    env.step("turn_right")
    env.step("turn_right")
    env.step("turn_right")  # facing east now
    for _ in range(8):
        o = env.step("move_forward")
    assert o["collided"], "the east wall stops the agent"
    assert abs(o["pose"]["yaw"] + math.pi / 2) < 1e-9
    o = env.step("stop")
    assert o["done"] and o["measures"]["steps"] == 13 and o["measures"]["called_stop"]


def test_the_measures_say_when_the_target_was_first_in_view():
    env = ReferenceEnv(64, 48)
    _, _, sem = arrays(env.reset("ref-kitchen-chair"))
    first = 0 if np.count_nonzero((sem >> 16) == ((1 << 8) | CLASSES["chair"])) >= max(1, 0.001 * sem.size) else None
    for k in range(12):
        _, _, sem = arrays(env.step("turn_left"))
        shown = np.count_nonzero((sem >> 16) == ((1 << 8) | CLASSES["chair"]))
        if first is None and shown >= max(1, 0.001 * sem.size):
            first = k + 1
    o = env.step("stop")
    assert first is not None and o["measures"]["target_first_seen"] == first
    # Never in view: reported as None (not left out: the env can tell).
    env.reset("ref-kitchen-chair")
    o = env.step("stop")
    assert "target_first_seen" in o["measures"]


def test_reset_sends_the_layout_as_a_top_down_map_in_the_episodes_frame():
    env = ReferenceEnv(32, 24)
    obs = env.reset("ref-living-sofa")
    t = obs["top_down"]
    assert t["width"] * t["height"] == len(t["cells"]) and t["cell_m"] == 0.1
    # The start (the frame's origin) is a free cell.
    i, j = int((0 - t["origin"][0]) / t["cell_m"]), int((0 - t["origin"][1]) / t["cell_m"])
    assert t["cells"][j * t["width"] + i] == 0
