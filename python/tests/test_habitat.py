"""The Habitat bridge's conversions, from Habitat's documented conventions."""

import math

import numpy as np
import pytest

from histnav_env import habitat as h


def test_depth_back_to_metres():
    d = np.array([[0.0, 0.5, 1.0]], np.float32)
    assert h.depth_to_metres(d).tolist() == [[0.5, 2.75, 5.0]]
    # (H, W, 1) as Habitat returns it, and unnormalised depth clipped.
    assert h.depth_to_metres(d[..., None]).shape == (1, 3)
    assert h.depth_to_metres(np.array([[0.1, 7.0]]), normalized=False).tolist() == [[0.5, 5.0]]


def test_gps_and_compass_to_histnav_pose():
    # One metre forward and half a metre to the right of the start, turned 30° left.
    p = h.gps_compass_to_pose([1.0, 0.5], [math.radians(30)])
    assert p == {"x": 1.0, "y": -0.5, "yaw": pytest.approx(math.radians(30))}
    assert h.gps_compass_to_pose([0, 0], [3 * math.pi / 2])["yaw"] == pytest.approx(-math.pi / 2)


def test_actions_map_to_habitat_sim_actions():
    assert [h.action_to_habitat(a) for a in ("stop", "move_forward", "turn_left", "turn_right")] == [0, 1, 2, 3]
    with pytest.raises(ValueError):
        h.action_to_habitat("look_up")


def test_start_rotation_and_position_in_histnav_world():
    s = math.sqrt(0.5)
    assert h.quaternion_to_yaw([0, 0, 0, 1]) == pytest.approx(0.0)
    # +90° about +Y (up) turns -Z forward towards -X: a left turn, yaw +90°.
    assert h.quaternion_to_yaw([0, s, 0, s]) == pytest.approx(math.pi / 2)
    assert h.quaternion_to_yaw([0, -s, 0, s]) == pytest.approx(-math.pi / 2)
    assert abs(h.quaternion_to_yaw([0, 1, 0, 0])) == pytest.approx(math.pi)
    # Forward (-Z) is histnav +x, right (+X) is histnav -y.
    assert h.world_to_histnav([2.0, 0.1, -3.0]) == (3.0, -2.0)


def test_the_papers_success_is_a_stop_within_a_metre():
    assert h.paper_success(True, 0.99) and not h.paper_success(True, 1.01) and not h.paper_success(False, 0.2)


def test_metrics_and_hello_carry_the_papers_settings():
    assert h.habitat_metrics({"success": 1.0, "spl": 0.4, "distance_to_goal": 0.05, "top_down_map": {}, "soft_spl": float("nan")}) == {
        "success": 1.0, "spl": 0.4, "distance_to_goal": 0.05}
    hello = h.hello()
    assert hello["camera"] == {"width": 640, "height": 480, "hfov_deg": 79.0, "height_m": 0.88, "min_depth": 0.5, "max_depth": 5.0}
    assert (hello["forward_step_m"], hello["turn_deg"], hello["obstacle_band_m"]) == (0.25, 30.0, [0.61, 0.88])


def test_an_episode_in_protocol_terms():
    class Ep:
        episode_id = "7"
        scene_id = "hm3d/val/00800-TEEsavR23oF/TEEsavR23oF.basis.glb"
        object_category = "tv_monitor"
        start_position = [1.0, 0.0, -2.0]
        start_rotation = [0, math.sqrt(0.5), 0, math.sqrt(0.5)]
        info = {"geodesic_distance": 4.2}

    e = h.episode_info(Ep())
    assert e["id"] == "TEEsavR23oF-7" and e["target"] == "tv_monitor" and e["geodesic_distance"] == 4.2
    assert e["start"] == {"x": 2.0, "y": -1.0, "yaw": pytest.approx(math.pi / 2)}
