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


def test_the_target_is_seen_when_one_pixel_in_a_thousand_shows_a_goal_instance():
    sem = np.zeros((40, 50, 1), np.uint32)  # 2000 pixels, Habitat's (H, W, 1)
    assert h.target_share(sem, {7}) == 0.0
    sem[0, 0, 0] = 7
    assert h.target_share(sem, {7}) == 0.0005
    seen = h.FirstSeen()
    assert seen.update(0, h.target_share(sem, {7})) is None  # 1 in 2000: not yet
    sem[0, 1, 0] = 9  # another goal instance of the same category counts too
    assert seen.update(3, h.target_share(sem, {7, 9})) == 3
    assert seen.update(5, 1.0) == 3  # the first step stays
    assert h.target_share(sem, set()) == 0.0


def test_goal_instance_ids_come_from_the_episodes_goals():
    class G:
        def __init__(self, oid):
            self.object_id = oid

    class Ep:
        goals = [G(12), G("40"), G(None)]

    assert h.goal_instance_ids(Ep()) == {12, 40}
    assert h.goal_instance_ids(object()) == set()


def _episodes(scenes, cats, per):
    return [{"id": f"{s}-{c}-{k}", "target": c, "extra": {"scene_id": s}} for s in scenes for c in cats for k in range(per)]


def test_a_stratified_sample_spreads_across_scenes_and_categories():
    scenes = [f"scene{i:02}" for i in range(20)]
    cats = ["bed", "chair", "plant", "sofa", "toilet", "tv_monitor"]
    eps = _episodes(scenes, cats, 5)
    s = h.stratified_sample(eps, 50, seed=3)
    assert len(s) == 50 and len({e["id"] for e in s}) == 50
    per_scene = {}
    per_cat = {}
    for e in s:
        per_scene[e["extra"]["scene_id"]] = per_scene.get(e["extra"]["scene_id"], 0) + 1
        per_cat[e["target"]] = per_cat.get(e["target"], 0) + 1
    # 50 over 20 scenes: every scene gives 2 or 3; 50 over 6 categories: 8 or 9 each.
    assert len(per_scene) == 20 and set(per_scene.values()) <= {2, 3}
    assert len(per_cat) == 6 and set(per_cat.values()) <= {8, 9}
    # `--first 50` of the same list is two scenes.
    assert len({e["extra"]["scene_id"] for e in eps[:50]}) == 2


def test_a_stratified_sample_is_the_same_for_a_seed_and_another_for_another():
    eps = _episodes([f"s{i}" for i in range(8)], ["bed", "chair", "sofa"], 4)
    a = [e["id"] for e in h.stratified_sample(eps, 10, seed=1)]
    assert a == [e["id"] for e in h.stratified_sample(list(reversed(eps)), 10, seed=1)]
    assert a != [e["id"] for e in h.stratified_sample(eps, 10, seed=2)]
    assert len(h.stratified_sample(eps, 1000, seed=1)) == len(eps)
    assert h.stratified_sample([], 5, seed=1) == []
