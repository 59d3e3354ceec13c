"""Framing and messages of histnav's environment protocol, and the server loop.

Each message is a 4-byte little-endian length, then that many bytes of msgpack: a map
with named fields. Requests carry `op` (hello, episodes, reset, step, frames, close);
replies carry `type` (hello, episodes, observation, ready, bye, error). See
docs/env-protocol.md.
"""

import mmap
import struct
import sys
import traceback

import msgpack

PROTOCOL_VERSION = 2
MAX_MESSAGE_BYTES = 256 << 20
ACTIONS = ("move_forward", "turn_left", "turn_right", "stop")


class ProtocolError(Exception):
    """A stream that is not this protocol."""


def write_message(out, msg):
    body = msgpack.packb(msg, use_bin_type=True)
    if len(body) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"a message of {len(body)} bytes is over the limit")
    out.write(struct.pack("<I", len(body)))
    out.write(body)
    out.flush()


def _read_exact(inp, n):
    chunks, got = [], 0
    while got < n:
        b = inp.read(n - got)
        if not b:
            break
        chunks.append(b)
        got += len(b)
    return b"".join(chunks)


def read_message(inp):
    """The next message, or None at a clean end of the stream."""
    head = _read_exact(inp, 4)
    if not head:
        return None
    if len(head) < 4:
        raise ProtocolError("the stream ended inside a length prefix")
    (n,) = struct.unpack("<I", head)
    if n > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"a message of {n} bytes is over the limit")
    body = _read_exact(inp, n)
    if len(body) < n:
        raise ProtocolError(f"the stream ended inside a message ({len(body)} of {n} bytes)")
    return msgpack.unpackb(body, raw=False)


def camera(width, height, hfov_deg=79.0, height_m=0.88, min_depth=0.5, max_depth=5.0):
    return {"width": width, "height": height, "hfov_deg": hfov_deg, "height_m": height_m,
            "min_depth": min_depth, "max_depth": max_depth}


def pose(x, y, yaw):
    return {"x": float(x), "y": float(y), "yaw": float(yaw)}


def observation(step, rgb, depth, pose_, semantic=None, collided=False, done=False, measures=None, metrics=None):
    """An observation message from numpy arrays: rgb (H, W, 3) uint8, depth (H, W) metres,
    semantic (H, W) uint32 in histnav's encoding or None."""
    import numpy as np

    h, w = depth.shape
    msg = {
        "type": "observation",
        "step": int(step),
        "width": int(w),
        "height": int(h),
        "rgb": np.ascontiguousarray(rgb, dtype=np.uint8).tobytes(),
        "depth": np.ascontiguousarray(depth, dtype="<f4").tobytes(),
        "pose": pose_,
        "collided": bool(collided),
        "done": bool(done),
    }
    if semantic is not None:
        msg["semantic"] = np.ascontiguousarray(semantic, dtype="<u4").tobytes()
    if measures is not None:
        msg["measures"] = measures
    if metrics:
        msg["metrics"] = {k: float(v) for k, v in metrics.items()}
    return msg


class Env:
    """What an environment implements. Each method returns plain data (see the docs):

    - `hello()`: a dict with name, version, camera, depth_units ("metres"), actions,
      forward_step_m, turn_deg, success_distance_m (and optionally obstacle_band_m);
    - `episodes()`: a list of dicts with id (a string), target (a histnav category),
      start (x, y, yaw), geodesic_distance, and optionally extra (str → str);
    - `reset(episode_id)`: the first observation (`observation(...)`);
    - `step(action)`: the next one; with done=True and measures at the episode's end.
    """

    def hello(self):
        raise NotImplementedError

    def episodes(self):
        raise NotImplementedError

    def reset(self, episode_id):
        raise NotImplementedError

    def step(self, action):
        raise NotImplementedError


class SharedFrames:
    """The shared frames file the client offered (`frames`): each observation's pixels are
    written into it instead of the message. Layout for n = width * height: RGB at 0 (3n
    bytes), f32 depth at 3n (4n), u32 semantics at 7n (4n)."""

    def __init__(self, path, size):
        with open(path, "r+b") as f:
            f.seek(0, 2)
            if f.tell() < size:
                raise ValueError(f"the file holds {f.tell()} bytes, not {size}")
            self.map = mmap.mmap(f.fileno(), size)

    def move(self, msg):
        """Moves an observation's pixels into the file; the message says so (`shared`)."""
        n = int(msg["width"]) * int(msg["height"])
        rgb, depth, sem = msg.pop("rgb"), msg.pop("depth"), msg.pop("semantic", None)
        if len(rgb) != 3 * n or len(depth) != 4 * n or (sem is not None and len(sem) != 4 * n):
            raise ValueError("an observation whose pixel sizes do not match its width and height")
        if 11 * n > len(self.map):
            raise ValueError(f"a {msg['width']}x{msg['height']} frame does not fit the shared file")
        self.map[0:3 * n] = rgb
        self.map[3 * n:7 * n] = depth
        if sem is not None:
            self.map[7 * n:11 * n] = sem
        msg["rgb"], msg["depth"] = b"", b""
        msg["shared"] = {"semantic": sem is not None}
        return msg


def serve(env, inp=None, out=None, log=None):
    """Answers requests from `inp` on `out` until close or the end of the stream. An
    exception inside the env is an `error` reply (its text), never a dead server. Frames
    go through a shared file when the client offers one (`frames`)."""
    inp = inp if inp is not None else sys.stdin.buffer
    out = out if out is not None else sys.stdout.buffer
    log = log if log is not None else sys.stderr
    shared = None
    while True:
        try:
            req = read_message(inp)
        except ProtocolError as e:
            write_message(out, {"type": "error", "message": f"not protocol {PROTOCOL_VERSION}: {e}"})
            return
        if req is None:
            return
        op = req.get("op") if isinstance(req, dict) else None
        try:
            if op == "hello":
                if req.get("protocol") != PROTOCOL_VERSION:
                    reply = {"type": "error", "message": f"this env speaks protocol {PROTOCOL_VERSION}, the client {req.get('protocol')}"}
                else:
                    reply = dict(env.hello(), type="hello", protocol=PROTOCOL_VERSION, shared_frames=True)
            elif op == "frames":
                shared = SharedFrames(str(req["path"]), int(req["bytes"]))
                reply = {"type": "ready"}
            elif op == "episodes":
                reply = {"type": "episodes", "episodes": list(env.episodes())}
            elif op == "reset":
                reply = env.reset(str(req["episode_id"]))
            elif op == "step":
                if req.get("action") not in ACTIONS:
                    raise ValueError(f"unknown action {req.get('action')!r}")
                reply = env.step(req["action"])
            elif op == "close":
                write_message(out, dict({"type": "bye"}, **({"seq": req["seq"]} if "seq" in req else {})))
                return
            else:
                reply = {"type": "error", "message": f"unknown op {op!r}"}
            if shared is not None and isinstance(reply, dict) and reply.get("type") == "observation":
                reply = shared.move(reply)
        except Exception as e:  # the env's failure is the client's information
            traceback.print_exc(file=log)
            reply = {"type": "error", "message": f"{type(e).__name__}: {e}"}
        # Protocol 2: every reply echoes its request's seq, so the client pairs them.
        if isinstance(req, dict) and "seq" in req:
            reply = dict(reply, seq=req["seq"])
        write_message(out, reply)
