"""The Habitat bridge: habitat-lab's ObjectNav task behind histnav's environment protocol.

Everything but the last inch is a pure function here, tested with cases computed from
Habitat's documented conventions (python/tests/test_habitat.py). The glue that calls
habitat-lab (`HabitatEnv`, `main`) is **not run here**: habitat-sim has no wheel for this
machine's Python and HM3D's scenes are not available; docs/habitat.md says how to run it
on a GPU machine.

Conventions (Habitat → histnav):
- Habitat's world and agent frames: +Y up, -Z forward, +X right (right-handed). histnav's
  2-D frame: x forward, y left, yaw counter-clockwise seen from above — the frame VLFM uses.
- GPS (`EpisodicGPSSensor`, dimensionality 2) is the position relative to the episode's
  start in the start's frame as [forward, right] = [-z, x]; histnav's pose is
  x = gps[0], y = -gps[1].
- Compass (`EpisodicCompassSensor`) is the heading relative to the start, counter-clockwise
  positive: histnav's yaw is the compass angle, wrapped to (-pi, pi].
- Depth with `normalize_depth: true` is d_n = (d - min_depth) / (max_depth - min_depth)
  after clipping to [min_depth, max_depth]: metres = min_depth + d_n (max - min).
- Actions: stop 0, move_forward 1, turn_left 2, turn_right 3 (HabitatSimActions).
- Success: Habitat's ObjectNav success is a stop within `success_distance` (0.1 m) of the
  goal's *view points* by geodesic distance; the paper (and histnav's builtin world) use
  1 m Euclidean to the object. Both are reported: Habitat's `success`/`spl` in
  `env_metrics`, histnav's from the measures (Euclidean to the nearest goal position).
"""

import math

import numpy as np

from .protocol import Env, camera, observation, pose

HABITAT_ACTIONS = {"stop": 0, "move_forward": 1, "turn_left": 2, "turn_right": 3}

# HM3D ObjectNav categories (v1 and v2 use these six) → histnav's.
CATEGORIES = {"chair": "chair", "bed": "bed", "plant": "plant", "toilet": "toilet", "tv_monitor": "tv_monitor", "sofa": "sofa"}

# The paper's settings, as in habitat-lab's objectnav_hm3d configs.
HM3D = {"width": 640, "height": 480, "hfov_deg": 79.0, "camera_height_m": 0.88, "min_depth": 0.5, "max_depth": 5.0,
        "forward_step_m": 0.25, "turn_deg": 30.0, "max_steps": 500, "success_distance_m": 0.1}
# VLFM's obstacle band for HM3D (metres above the floor).
OBSTACLE_BAND_M = [0.61, 0.88]


def wrap(a):
    """An angle in (-pi, pi]."""
    a = math.fmod(a + math.pi, 2 * math.pi)
    if a <= 0:
        a += 2 * math.pi
    return a - math.pi


def depth_to_metres(depth, min_depth=0.5, max_depth=5.0, normalized=True):
    """Habitat's depth image (H, W) or (H, W, 1) as float32 metres."""
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim == 3:
        d = d[..., 0]
    if normalized:
        d = min_depth + d * (max_depth - min_depth)
    return np.clip(d, min_depth, max_depth).astype(np.float32)


def gps_compass_to_pose(gps, compass):
    """Habitat's episodic GPS [forward, right] and compass (radians, CCW) → histnav's
    (x forward, y left, yaw CCW) relative to the start."""
    c = float(np.asarray(compass).reshape(-1)[0])
    g = np.asarray(gps, dtype=np.float64).reshape(-1)
    return pose(g[0], -g[1], wrap(c))


def action_to_habitat(action):
    if action not in HABITAT_ACTIONS:
        raise ValueError(f"histnav action {action!r} has no Habitat counterpart")
    return HABITAT_ACTIONS[action]


def quaternion_to_yaw(q):
    """A Habitat rotation quaternion [x, y, z, w] → histnav yaw: the heading of the agent's
    forward axis (-Z) seen from above, counter-clockwise from the world's -Z."""
    x, y, z, w = (float(v) for v in q)
    # The rotated forward vector f = R(q) (0, 0, -1).
    fx = -(2 * (x * z + w * y))
    fz = -(1 - 2 * (x * x + y * y))
    return wrap(math.atan2(-fx, -fz))


def world_to_histnav(position):
    """A Habitat world position [x, y, z] → histnav's world (x = -z, y = -x)."""
    px, _, pz = (float(v) for v in position)
    return -pz, -px


PAPER_SUCCESS_M = 1.0


def paper_success(called_stop, euclidean_to_goal):
    """The paper's success: stop called within 1 m (Euclidean) of the goal object's
    position; Habitat's own (0.1 m geodesic to a view point) is reported beside it."""
    return bool(called_stop and euclidean_to_goal <= PAPER_SUCCESS_M)


def habitat_metrics(metrics):
    """The numbers of Habitat's `get_metrics()` that results report (floats only)."""
    out = {}
    for k in ("success", "spl", "soft_spl", "distance_to_goal"):
        v = metrics.get(k)
        if isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(float(v)):
            out[k] = float(v)
    return out


def hello(width=HM3D["width"], height=HM3D["height"], version="unknown"):
    return {"name": "habitat-lab ObjectNav (HM3D)", "version": version,
            "camera": camera(width, height, HM3D["hfov_deg"], HM3D["camera_height_m"], HM3D["min_depth"], HM3D["max_depth"]),
            "depth_units": "metres", "actions": list(HABITAT_ACTIONS), "forward_step_m": HM3D["forward_step_m"],
            "turn_deg": HM3D["turn_deg"], "success_distance_m": HM3D["success_distance_m"], "obstacle_band_m": OBSTACLE_BAND_M}


def episode_info(ep):
    """One habitat ObjectNav episode (object with episode_id, scene_id, object_category,
    start_position, start_rotation, info) → the protocol's episode."""
    x, y = world_to_histnav(ep.start_position)
    info = getattr(ep, "info", None) or {}
    return {"id": f"{str(ep.scene_id).split('/')[-1].split('.')[0]}-{ep.episode_id}",
            "target": CATEGORIES.get(ep.object_category, ep.object_category),
            "start": pose(x, y, quaternion_to_yaw(ep.start_rotation)),
            "geodesic_distance": float(info.get("geodesic_distance", 0.0)),
            "extra": {"scene_id": str(ep.scene_id), "episode_id": str(ep.episode_id)}}


class HabitatEnv(Env):  # pragma: no cover - not run here (needs habitat-sim and HM3D)
    """The glue: habitat-lab's ObjectNav env. NOT RUN HERE."""

    def __init__(self, config_path, split="val", first=None):
        import habitat  # noqa: F401 - only on a machine with habitat-sim

        cfg = habitat.get_config(config_path, overrides=[f"habitat.dataset.split={split}"])
        self.env = habitat.Env(config=cfg)
        self.cfg = cfg
        eps = list(self.env.episodes)
        self.by_id = {episode_info(e)["id"]: e for e in (eps if first is None else eps[:first])}
        self.version = getattr(habitat, "__version__", "unknown")

    def hello(self):
        s = self.cfg.habitat.simulator.agents.main_agent.sim_sensors.rgb_sensor
        return hello(s.width, s.height, self.version)

    def episodes(self):
        return [episode_info(e) for e in self.by_id.values()]

    def _observe(self, obs, step, done):
        d = self.cfg.habitat.simulator.agents.main_agent.sim_sensors.depth_sensor
        depth = depth_to_metres(obs["depth"], d.min_depth, d.max_depth, d.normalize_depth)
        p = gps_compass_to_pose(obs["gps"], obs["compass"])
        measures = metrics = None
        if done:
            m = self.env.get_metrics()
            metrics = habitat_metrics(m)
            euclid = self.euclid()
            # No `target_first_seen`: this glue configures no semantic sensor, so it cannot
            # say whether target pixels were in a frame; histnav then reports the cause of
            # a timeout as plain `timeout` (docs/metrics.md).
            measures = {"success": paper_success(self.stopped, euclid), "called_stop": self.stopped, "steps": step,
                        "path_length": float(self.path), "geodesic_start": float(self.geodesic_start),
                        "distance_to_goal": float(m.get("distance_to_goal", float("nan"))), "euclidean_to_goal": float(euclid)}
        return observation(step, obs["rgb"][..., :3], depth, p, semantic=None, done=done, measures=measures, metrics=metrics)

    def euclid(self):
        pos = self.env.sim.get_agent_state().position
        goals = [g.position for g in self.env.current_episode.goals]
        return min(math.dist((pos[0], pos[2]), (g[0], g[2])) for g in goals) if goals else float("inf")

    def reset(self, episode_id):
        self.env.current_episode = self.by_id[episode_id]
        obs = self.env.reset()
        self.steps, self.stopped, self.path = 0, False, 0.0
        self.last = self.env.sim.get_agent_state().position
        self.geodesic_start = (self.env.current_episode.info or {}).get("geodesic_distance", 0.0)
        return self._observe(obs, 0, False)

    def step(self, action):
        obs = self.env.step(action_to_habitat(action))
        self.steps += 1
        self.stopped = self.stopped or action == "stop"
        now = self.env.sim.get_agent_state().position
        self.path += math.dist((now[0], now[2]), (self.last[0], self.last[2]))
        self.last = now
        done = self.env.episode_over or self.steps >= HM3D["max_steps"]
        return self._observe(obs, self.steps, done)


def main(argv=None):  # pragma: no cover - not run here
    import argparse

    from .protocol import serve

    p = argparse.ArgumentParser(description="habitat-lab ObjectNav behind histnav's environment protocol (needs habitat-sim, HM3D)")
    p.add_argument("--config", default="benchmark/nav/objectnav/objectnav_hm3d.yaml",
                   help="habitat-lab config (objectnav_hm3d.yaml is HM3D v1, objectnav_hm3d_v2.yaml v2)")
    p.add_argument("--split", default="val")
    p.add_argument("--first", type=int, help="only the first N episodes")
    a = p.parse_args(argv)
    serve(HabitatEnv(a.config, a.split, a.first))


if __name__ == "__main__":  # pragma: no cover
    main()
