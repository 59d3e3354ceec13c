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
- Target first seen: with a semantic sensor (HM3D v0.2 ships semantics), a frame shows
  the target when at least 1 in 1000 of its pixels carry one of the episode's goal
  objects' instance ids (`goals[i].object_id`), the protocol's `target_first_seen` rule.
"""

import math
import random
from collections import defaultdict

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


# docs/env-protocol.md: the target is in a frame when >= 1 in 1000 of its pixels show it.
TARGET_SEEN_SHARE = 1e-3


def target_share(semantic, goal_ids):
    """The share of a semantic image's pixels (instance ids, (H, W) or (H, W, 1)) that
    belong to one of the goal objects' instances."""
    sem = np.asarray(semantic)
    if sem.ndim == 3:
        sem = sem[..., 0]
    if sem.size == 0 or not goal_ids:
        return 0.0
    return float(np.isin(sem, np.asarray(sorted(int(g) for g in goal_ids), dtype=np.int64)).mean())


class FirstSeen:
    """The step at which the target was first in a frame (None: not yet)."""

    def __init__(self):
        self.step = None

    def update(self, step, share):
        if self.step is None and share >= TARGET_SEEN_SHARE:
            self.step = step
        return self.step


def goal_instance_ids(ep):
    """The semantic instance ids of an ObjectNav episode's goal objects (those that have one)."""
    out = set()
    for g in getattr(ep, "goals", None) or []:
        oid = getattr(g, "object_id", None)
        try:
            out.add(int(oid))
        except (TypeError, ValueError):
            pass
    return out


def stratified_sample(episodes, n, seed):
    """A seeded sample of `n` protocol episodes spread across scenes and categories.

    The paper evaluates "50 episodes, selected from the full validation set" without listing
    them; `--first 50` of val is one or two scenes. This draws round by round: the scenes
    in a seeded order, each scene giving one episode per round, of the category drawn least
    so far among those the scene still has (ties by name); within a (scene, category) the
    episodes are in a seeded order. The same (episodes, n, seed) always gives the same
    sample, in the order drawn; n >= len(episodes) gives them all."""
    rng = random.Random(seed)
    by_scene = defaultdict(lambda: defaultdict(list))
    for e in sorted(episodes, key=lambda e: e["id"]):
        by_scene[e.get("extra", {}).get("scene_id", e["id"])][e["target"]].append(e)
    for cats in by_scene.values():
        for eps in cats.values():
            rng.shuffle(eps)
    scenes = sorted(by_scene)
    rng.shuffle(scenes)
    taken, drawn = [], defaultdict(int)
    while len(taken) < n and any(any(c.values()) for c in by_scene.values()):
        for s in scenes:
            cats = [c for c, eps in by_scene[s].items() if eps]
            if not cats or len(taken) >= n:
                continue
            c = min(cats, key=lambda c: (drawn[c], c))
            taken.append(by_scene[s][c].pop(0))
            drawn[c] += 1
    return taken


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

    def __init__(self, config_path, split="val", first=None, sample=None, seed=0, semantics=True):
        import habitat  # noqa: F401 - only on a machine with habitat-sim
        from habitat.config import read_write
        from habitat.config.default_structured_configs import HabitatSimSemanticSensorConfig

        cfg = habitat.get_config(config_path, overrides=[f"habitat.dataset.split={split}"])
        self.semantics = semantics
        if semantics:
            # A semantic camera exactly where the RGB one is, so that "the target is in the
            # frame" means in the frame the agent saw. It needs a scene dataset with
            # semantics (HM3D v0.2's hm3d_annotated_basis config, which objectnav_hm3d_v2
            # names); without them pass --semantics off.
            with read_write(cfg):
                sensors = cfg.habitat.simulator.agents.main_agent.sim_sensors
                rgb = sensors.rgb_sensor
                sensors.semantic_sensor = HabitatSimSemanticSensorConfig(
                    width=rgb.width, height=rgb.height, hfov=rgb.hfov, position=list(rgb.position))
        self.env = habitat.Env(config=cfg)
        self.cfg = cfg
        eps = list(self.env.episodes)
        if first is not None:
            eps = eps[:first]
        infos = {episode_info(e)["id"]: e for e in eps}
        if sample is not None:
            infos = {i["id"]: infos[i["id"]] for i in stratified_sample([episode_info(e) for e in eps], sample, seed)}
        self.by_id = infos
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
        if self.semantics:
            self.first_seen.update(step, target_share(obs["semantic"], self.goal_ids))
        measures = metrics = None
        if done:
            m = self.env.get_metrics()
            metrics = habitat_metrics(m)
            euclid = self.euclid()
            measures = {"success": paper_success(self.stopped, euclid), "called_stop": self.stopped, "steps": step,
                        "path_length": float(self.path), "geodesic_start": float(self.geodesic_start),
                        "distance_to_goal": float(m.get("distance_to_goal", float("nan"))), "euclidean_to_goal": float(euclid)}
            # Without semantics the key stays out (the env cannot tell), and histnav calls a
            # timeout plain `timeout` (docs/metrics.md).
            if self.semantics:
                measures["target_first_seen"] = self.first_seen.step
        return observation(step, obs["rgb"][..., :3], depth, p, semantic=None, done=done, measures=measures, metrics=metrics)

    def euclid(self):
        pos = self.env.sim.get_agent_state().position
        goals = [g.position for g in self.env.current_episode.goals]
        return min(math.dist((pos[0], pos[2]), (g[0], g[2])) for g in goals) if goals else float("inf")

    def reset(self, episode_id):
        self.env.current_episode = self.by_id[episode_id]
        obs = self.env.reset()
        self.steps, self.stopped, self.path = 0, False, 0.0
        self.goal_ids, self.first_seen = goal_instance_ids(self.env.current_episode), FirstSeen()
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
    p.add_argument("--sample", type=int, metavar="N",
                   help="a seeded sample of N episodes spread across scenes and categories (docs/habitat.md)")
    p.add_argument("--seed", type=int, default=0, help="the seed of --sample (default 0)")
    p.add_argument("--semantics", choices=("on", "off"), default="on",
                   help="a semantic camera for target_first_seen (needs a scene dataset with semantics; default on)")
    a = p.parse_args(argv)
    if a.sample is not None and a.sample < 1:
        p.error("--sample must be at least 1")
    serve(HabitatEnv(a.config, a.split, a.first, a.sample, a.seed, a.semantics == "on"))


if __name__ == "__main__":  # pragma: no cover
    main()
