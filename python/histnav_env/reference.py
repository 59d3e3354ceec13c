"""A reference environment in numpy: a few rooms of its own, served over the protocol.

Not histnav's builtin houses and not a port of them: four layouts of two rectangular rooms
joined by an opening, walls and floors coloured by room, box-shaped objects, rendered by casting
one ray per column against the walls and the objects' footprints. It serves a semantic
image in histnav's encoding (docs/env-protocol.md), so histnav's simulated oracles run
against it. Run it as `python -m histnav_env.reference [--resolution 160x120]`.

Frames: world x east, y north, yaw counter-clockwise from east; the protocol's pose is
relative to the episode's start (x forward at the start, y left).
"""

import argparse
import math

import numpy as np

from .protocol import Env, camera, observation, pose, serve

# histnav's semantic encoding: kind << 24 | class << 16 | instance.
OBJECT, FLOOR, WALL = 1, 2, 3
CLASSES = {"chair": 0, "bed": 1, "plant": 2, "toilet": 3, "tv_monitor": 4, "sofa": 5, "table": 6}
ROOMS = {"living_room": 0, "kitchen": 1, "bedroom": 2, "bathroom": 3, "hallway": 4}
COLOURS = {"chair": (180, 60, 40), "bed": (70, 90, 200), "plant": (40, 160, 60), "toilet": (235, 235, 240),
           "tv_monitor": (20, 20, 25), "sofa": (140, 70, 120), "table": (120, 85, 50)}
ROOM_COLOURS = {"living_room": ((160, 120, 80), (225, 215, 190)), "bedroom": ((120, 100, 150), (200, 205, 225)),
                "kitchen": ((200, 200, 190), (235, 230, 200)), "bathroom": ((170, 200, 210), (240, 240, 245))}

FORWARD_M, TURN_DEG, RADIUS, SUCCESS_M, MAX_STEPS = 0.25, 30.0, 0.18, 1.0, 500

# Episode layouts: two rooms (x0, y0, x1, y1, kind), the opening between them, objects
# (class, x0, y0, x1, y1, height), the start, the target.
LAYOUTS = [
    {"rooms": [(0, 0, 5, 4, "living_room"), (5, 0, 9, 4, "bedroom")], "door": (5, 1.5, 5, 2.5),
     "objects": [("sofa", 0.3, 3.0, 2.3, 3.8, 0.85), ("table", 2.0, 1.5, 3.0, 2.1, 0.45),
                 ("bed", 7.0, 2.2, 8.7, 3.8, 0.55), ("plant", 8.3, 0.3, 8.7, 0.7, 1.0)]},
    {"rooms": [(0, 0, 4, 5, "kitchen"), (4, 0, 7, 5, "bathroom")], "door": (4, 3.5, 4, 4.5),
     "objects": [("chair", 1.5, 2.0, 2.0, 2.5, 0.9), ("table", 1.0, 2.6, 2.6, 3.4, 0.75),
                 ("toilet", 6.2, 0.3, 6.7, 1.0, 0.75), ("plant", 0.2, 4.4, 0.6, 4.8, 1.0)]},
]
LAYOUTS += [
    {"rooms": [(0, 0, 6, 5, "living_room"), (6, 0, 10, 5, "kitchen")], "door": (6, 2, 6, 3),
     "objects": [("tv_monitor", 0.2, 2.0, 0.5, 3.0, 1.0), ("sofa", 2.0, 4.1, 4.0, 4.8, 0.85),
                 ("chair", 7.0, 1.0, 7.5, 1.5, 0.9), ("table", 7.5, 2.5, 9.0, 3.5, 0.75), ("plant", 9.5, 4.5, 9.8, 4.8, 1.0)]},
    {"rooms": [(0, 0, 4, 4, "bedroom"), (4, 0, 6.5, 4, "bathroom")], "door": (4, 0.5, 4, 1.5),
     "objects": [("bed", 0.3, 2.5, 2.0, 3.8, 0.55), ("plant", 3.5, 3.5, 3.8, 3.8, 1.0),
                 ("toilet", 5.7, 3.0, 6.2, 3.7, 0.75), ("chair", 1.0, 0.3, 1.5, 0.8, 0.9)]},
]
TARGETS = ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")
# Hand-placed episodes first (CI records the first three), then STARTS_PER_TARGET seeded
# starts per target of every layout (`generated_episodes`).
EPISODES = [
    ("ref-living-bed", 0, (1.0, 1.0, 0.0), "bed"),
    ("ref-living-sofa", 0, (4.0, 0.8, math.pi / 2), "sofa"),
    ("ref-bedroom-plant", 0, (6.0, 3.0, math.pi), "plant"),
    ("ref-kitchen-toilet", 1, (1.0, 0.8, 0.0), "toilet"),
    ("ref-kitchen-chair", 1, (3.0, 4.4, -math.pi / 2), "chair"),
]
STARTS_PER_TARGET = 4


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


class World:
    """One layout: wall segments and object boxes, and what the camera sees."""

    def __init__(self, layout):
        self.layout = layout
        self.rooms = layout["rooms"]
        dx0, dy0, dx1, dy1 = layout["door"]
        segs = []
        for (x0, y0, x1, y1, kind) in self.rooms:
            for (a, b) in [((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))]:
                segs.extend(self._cut(a, b, (dx0, dy0), (dx1, dy1), kind))
        self.segments = segs
        self.objects = [(cls, x0, y0, x1, y1, h, i + 1) for i, (cls, x0, y0, x1, y1, h) in enumerate(layout["objects"])]

    @staticmethod
    def _cut(a, b, d0, d1, kind):
        """A wall from a to b with the doorway (on x = d0[0]) left open."""
        (ax, ay), (bx, by) = a, b
        if ax == bx == d0[0]:
            lo, hi = sorted((ay, by))
            out = []
            if d0[1] > lo:
                out.append(((ax, lo), (ax, d0[1]), kind))
            if d1[1] < hi:
                out.append(((ax, d1[1]), (ax, hi), kind))
            return out
        return [((ax, ay), (bx, by), kind)]

    def room_at(self, x, y):
        for (x0, y0, x1, y1, kind) in self.rooms:
            if x0 <= x <= x1 and y0 <= y <= y1:
                return kind
        return self.rooms[0][4]

    def free(self, x, y):
        inside = any(x0 + RADIUS <= x <= x1 - RADIUS and y0 + RADIUS <= y <= y1 - RADIUS for (x0, y0, x1, y1, _) in self.rooms)
        dx0, dy0, dx1, dy1 = self.layout["door"]
        in_door = abs(x - dx0) < 0.6 and dy0 + RADIUS <= y <= dy1 - RADIUS
        hits = any(x0 - RADIUS < x < x1 + RADIUS and y0 - RADIUS < y < y1 + RADIUS for (_, x0, y0, x1, y1, _, _) in self.objects)
        return (inside or in_door) and not hits

    def render(self, x, y, yaw, w, h, hfov_deg=79.0, cam_h=0.88, max_depth=5.0, ray_depth=False):
        """RGB (h, w, 3), z-depth (h, w) and semantics (h, w) from the pose.

        A column's ray at angle a off the optical axis meets a surface at distance t along
        the ray; its z-depth (what the protocol sends) is t·cos(a), and row v sees height
        cam_h − (v / f)·z. The floor at row v lies at z-depth cam_h·f / v, t = z / cos(a)
        along the ray. `ray_depth` is the bug this env once had (the floor's z-depth taken
        as the ray distance, walls tested by ray distance): kept for `--bug ray-depth`."""
        f = w / (2 * math.tan(math.radians(hfov_deg) / 2))
        u = np.arange(w) + 0.5 - w / 2
        v = np.arange(h) + 0.5 - h / 2
        ang = yaw - np.arctan(u / f)  # column angles (u to the right = clockwise)
        dxs, dys = np.cos(ang), np.sin(ang)
        cosoff = np.cos(ang - yaw)
        # Candidate surfaces per column: (distance along the ray, top, colour, code).
        surf = []
        for (a, b, kind) in self.segments:
            t = _ray_segment(x, y, dxs, dys, a, b)
            surf.append((t, np.full(w, 2.5), ROOM_COLOURS[kind][1], (WALL << 24) | (ROOMS[kind] << 16)))
        for (cls, x0, y0, x1, y1, top, inst) in self.objects:
            t = np.minimum.reduce([_ray_segment(x, y, dxs, dys, p, q) for p, q in
                                   [((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))]])
            surf.append((t, np.full(w, top), COLOURS[cls], (OBJECT << 24) | (CLASSES[cls] << 16) | inst))
        rgb = np.zeros((h, w, 3), np.uint8)
        depth = np.full((h, w), np.inf, np.float32)
        sem = np.zeros((h, w), np.uint32)
        # Height of the ray of row v at distance t: cam_h - v / f * t (v down positive).
        order = np.argsort(np.stack([s[0] for s in surf]), axis=0)
        ts = np.stack([s[0] for s in surf])
        tops = np.stack([s[1] for s in surf])
        for rank in range(len(surf) - 1, -1, -1):  # far to near: nearer surfaces overwrite
            k = order[rank]
            t = ts[k, np.arange(w)]
            top = tops[k, np.arange(w)]
            along = t if ray_depth else t * cosoff  # the bug tested heights by ray distance
            z = cam_h - (v[:, None] / f) * along[None, :]
            seen = np.isfinite(t)[None, :] & (z >= 0) & (z <= top[None, :])
            zd = (t * cosoff)[None, :].repeat(h, 0)
            for kk in np.unique(k):
                cols = k == kk
                m = seen & cols[None, :]
                rgb[m] = surf[kk][2]
                sem[m] = surf[kk][3]
                depth[m] = zd[m]
        # Floor and ceiling where nothing stands: below / above the horizon.
        rows = v[:, None].repeat(w, 1)
        empty = ~np.isfinite(depth)
        z_floor = np.where(rows > 0, cam_h * f / np.maximum(rows, 1e-6), np.inf)
        floor = empty & (rows > 0)
        t_floor = z_floor if ray_depth else z_floor / cosoff[None, :]
        fx = x + dxs[None, :] * t_floor
        fy = y + dys[None, :] * t_floor
        for (x0, y0, x1, y1, kind) in self.rooms:
            m = floor & (fx >= x0) & (fx <= x1) & (fy >= y0) & (fy <= y1)
            rgb[m] = ROOM_COLOURS[kind][0]
            sem[m] = (FLOOR << 24) | (ROOMS[kind] << 16)
        depth[floor] = (t_floor * cosoff[None, :])[floor]  # z-depth (the bug: z·cos(a))
        ceiling = empty & (rows <= 0)
        rgb[ceiling] = (235, 235, 230)
        sem[ceiling] = 5 << 24
        depth[ceiling] = max_depth
        depth = np.clip(np.nan_to_num(depth, posinf=max_depth), 0.5, max_depth).astype(np.float32)
        return rgb, depth, sem


def _ray_segment(x, y, dxs, dys, a, b):
    """Distance along each ray (x, y) + t (dx, dy) to the segment a–b (inf: a miss)."""
    (ax, ay), (bx, by) = a, b
    ex, ey = bx - ax, by - ay
    den = dxs * ey - dys * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((ax - x) * ey - (ay - y) * ex) / den
        s = ((ax - x) * dys - (ay - y) * dxs) / den
    ok = (np.abs(den) > 1e-12) & (t > 1e-6) & (s >= 0) & (s <= 1)
    return np.where(ok, t, np.inf)


# Deliberate mistakes a bridge can make, for `histnav env check` to catch (`--bug NAME`).
BUGS = {
    "ray-depth": "depth and heights from the distance along the ray, not z-depth (this env's old bug)",
    "yaw-flip": "the reported yaw's sign flipped (clockwise positive)",
    "forward-0.5": "move_forward moves 0.5 m while the hello declares 0.25 m",
    "hfov-90": "the hello declares an HFOV of 90° while frames are rendered at 79°",
    "camera-height": "frames rendered from 1.18 m while the hello declares 0.88 m",
    "depth-mm": "depth in millimetres, declared as metres",
}


def generated_episodes(worlds, seed=2024):
    """STARTS_PER_TARGET starts per target class of every layout, drawn from a seeded
    stream: a free position at least 1.5 m beyond the success distance, any heading."""
    import random
    rng = random.Random(seed)
    out = []
    for li, world in enumerate(worlds):
        targets = sorted({o[0] for o in world.objects if o[0] in TARGETS})
        xs = [r[0] for r in world.rooms] + [r[2] for r in world.rooms]
        ys = [r[1] for r in world.rooms] + [r[3] for r in world.rooms]
        for target in targets:
            for k in range(STARTS_PER_TARGET):
                for _ in range(10000):
                    x, y = rng.uniform(min(xs), max(xs)), rng.uniform(min(ys), max(ys))
                    if world.free(x, y) and goal_distance(world, target, x, y) >= SUCCESS_M + 1.5:
                        break
                yaw = rng.uniform(-math.pi, math.pi)
                out.append((f"ref-{li}-{target}-{k}", li, (round(x, 3), round(y, 3), round(yaw, 4)), target))
    return out


def goal_distance(world, target, x, y):
    """Euclidean distance to the nearest footprint of a `target` object."""
    d = [max(x0 - x, 0, x - x1) ** 2 + max(y0 - y, 0, y - y1) ** 2 for (cls, x0, y0, x1, y1, _, _) in world.objects if cls == target]
    return math.sqrt(min(d)) if d else float("inf")


class ReferenceEnv(Env):
    def __init__(self, width=160, height=120, bug=None):
        if bug is not None and bug not in BUGS:
            raise ValueError(f"unknown bug {bug!r}: one of {', '.join(BUGS)}")
        self.w, self.h = width, height
        self.bug = bug
        self.worlds = [World(l) for l in LAYOUTS]
        self.all_episodes = EPISODES + generated_episodes(self.worlds)
        self.ep = None

    def hello(self):
        cam = camera(self.w, self.h, hfov_deg=90.0 if self.bug == "hfov-90" else 79.0)
        name = "histnav-env reference (simulated)" + (f" with bug {self.bug}" if self.bug else "")
        return {"name": name, "version": "0.2.0", "camera": cam,
                "depth_units": "metres", "actions": ["move_forward", "turn_left", "turn_right", "stop"],
                "forward_step_m": FORWARD_M, "turn_deg": TURN_DEG, "success_distance_m": SUCCESS_M}

    def _goal_distance(self, world, target, x, y):
        return goal_distance(world, target, x, y)

    def episodes(self):
        out = []
        for (eid, li, (x, y, yaw), target) in self.all_episodes:
            d = self._goal_distance(self.worlds[li], target, x, y)
            out.append({"id": eid, "target": target, "start": pose(x, y, yaw), "geodesic_distance": round(max(d - SUCCESS_M, 0), 3),
                        "extra": {"layout": str(li)}})
        return out

    def top_down(self, cell_m=0.1):
        """The layout as an occupancy grid in the episode's frame (the poses' frame: x forward
        at the start, y left), for histnav's pictures: 0 free, 1 occupied (walls, objects,
        outside the rooms)."""
        sx, sy, syaw = self.start
        w = self.world
        xs = [r[0] for r in w.rooms] + [r[2] for r in w.rooms]
        ys = [r[1] for r in w.rooms] + [r[3] for r in w.rooms]
        c, s = math.cos(-syaw), math.sin(-syaw)
        corners = [(c * (x - sx) - s * (y - sy), s * (x - sx) + c * (y - sy)) for x in (min(xs), max(xs)) for y in (min(ys), max(ys))]
        ox, oy = min(p[0] for p in corners) - 0.3, min(p[1] for p in corners) - 0.3
        nx = int(math.ceil((max(p[0] for p in corners) + 0.3 - ox) / cell_m))
        ny = int(math.ceil((max(p[1] for p in corners) + 0.3 - oy) / cell_m))
        i, j = np.meshgrid(np.arange(nx), np.arange(ny))
        ex, ey = ox + (i + 0.5) * cell_m, oy + (j + 0.5) * cell_m  # cell centres, episode frame
        cw, sw = math.cos(syaw), math.sin(syaw)
        wx, wy = sx + cw * ex - sw * ey, sy + sw * ex + cw * ey  # the same points in the world
        inside = np.zeros(ex.shape, bool)
        for (x0, y0, x1, y1, _) in w.rooms:
            inside |= (wx >= x0) & (wx <= x1) & (wy >= y0) & (wy <= y1)
        dx0, dy0, dx1, dy1 = w.layout["door"]
        wall = (np.abs(wx - dx0) < cell_m / 2) & ~((wy >= dy0) & (wy <= dy1))
        thing = np.zeros(ex.shape, bool)
        for (_, x0, y0, x1, y1, _, _) in w.objects:
            thing |= (wx >= x0) & (wx <= x1) & (wy >= y0) & (wy <= y1)
        occupied = ~inside | wall | thing
        return {"cell_m": cell_m, "origin": [ox, oy], "width": int(nx), "height": int(ny),
                "cells": occupied.astype(np.uint8).tobytes()}

    def reset(self, episode_id):
        match = [e for e in self.all_episodes if e[0] == episode_id]
        if not match:
            raise KeyError(f"no episode {episode_id!r}")
        eid, li, (x, y, yaw), target = match[0]
        self.world = self.worlds[li]
        self.target = target
        self.start = (x, y, yaw)
        self.pose = [x, y, yaw]
        self.steps, self.path, self.stopped = 0, 0.0, False
        self.first_seen = None
        self.geodesic_start = max(self._goal_distance(self.world, target, x, y) - SUCCESS_M, 0)
        self.ep = eid
        msg = self._observe(False, False)
        msg["top_down"] = self.top_down()
        return msg

    def step(self, action):
        if self.ep is None:
            raise RuntimeError("step before reset")
        collided = False
        if action == "move_forward":
            x, y, yaw = self.pose
            step = 0.5 if self.bug == "forward-0.5" else FORWARD_M
            nx, ny = x + step * math.cos(yaw), y + step * math.sin(yaw)
            if self.world.free(nx, ny):
                self.pose[0], self.pose[1] = nx, ny
                self.path += step
            else:
                collided = True
        elif action == "turn_left":
            self.pose[2] = wrap(self.pose[2] + math.radians(TURN_DEG))
        elif action == "turn_right":
            self.pose[2] = wrap(self.pose[2] - math.radians(TURN_DEG))
        elif action == "stop":
            self.stopped = True
        self.steps += 1
        done = self.stopped or self.steps >= MAX_STEPS
        return self._observe(collided, done)

    def _observe(self, collided, done):
        x, y, yaw = self.pose
        cam_h = 1.18 if self.bug == "camera-height" else 0.88
        rgb, depth, sem = self.world.render(x, y, yaw, self.w, self.h, cam_h=cam_h, ray_depth=self.bug == "ray-depth")
        if self.bug == "depth-mm":
            depth = depth * 1000.0
        if self.first_seen is None:
            # Ground truth for histnav's failure causes: target pixels in the frame, at
            # least one in a thousand (docs/metrics.md).
            shown = int(np.count_nonzero((sem >> 16) == ((OBJECT << 8) | CLASSES[self.target])))
            if shown > 0 and shown >= 0.001 * sem.size:
                self.first_seen = self.steps
        sx, sy, syaw = self.start
        c, s = math.cos(-syaw), math.sin(-syaw)
        rel_yaw = wrap(yaw - syaw)
        rel = pose(c * (x - sx) - s * (y - sy), s * (x - sx) + c * (y - sy), -rel_yaw if self.bug == "yaw-flip" else rel_yaw)
        measures = metrics = None
        if done:
            dist = self._goal_distance(self.world, self.target, x, y)
            success = self.stopped and dist <= SUCCESS_M
            dtg = max(dist - SUCCESS_M, 0.0)
            measures = {"success": bool(success), "called_stop": bool(self.stopped), "steps": self.steps, "path_length": self.path,
                        "geodesic_start": self.geodesic_start, "distance_to_goal": dtg, "euclidean_to_goal": dist,
                        "target_first_seen": self.first_seen}
            spl = (self.geodesic_start / max(self.path, self.geodesic_start, 1e-9)) if success else 0.0
            metrics = {"success": float(success), "spl": spl, "distance_to_goal": dtg}
        return observation(self.steps, rgb, depth, rel, semantic=sem, collided=collided, done=done, measures=measures, metrics=metrics)


def main(argv=None):
    p = argparse.ArgumentParser(description="histnav's reference environment (a simulated room world in numpy) on stdin/stdout")
    p.add_argument("--resolution", default="160x120", help="camera WxH (HFOV 79 degrees, camera 0.88 m)")
    p.add_argument("--bug", choices=sorted(BUGS), help="a deliberate mistake, for `histnav env check` to catch: "
                   + "; ".join(f"{k}: {v}" for k, v in BUGS.items()))
    a = p.parse_args(argv)
    try:
        w, h = (int(v) for v in a.resolution.lower().split("x"))
    except ValueError:
        p.error(f"--resolution {a.resolution!r}: give WxH, e.g. 160x120")
    serve(ReferenceEnv(w, h, bug=a.bug))


if __name__ == "__main__":
    main()
