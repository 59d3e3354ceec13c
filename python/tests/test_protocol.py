"""The protocol's framing and server loop, in memory."""

import io
import struct

import msgpack
import pytest

from histnav_env.protocol import PROTOCOL_VERSION, ProtocolError, read_message, serve, write_message
from histnav_env.reference import ReferenceEnv


def requests(*msgs):
    buf = io.BytesIO()
    for m in msgs:
        write_message(buf, m)
    buf.seek(0)
    return buf


def replies(out):
    out.seek(0)
    got = []
    while True:
        m = read_message(out)
        if m is None:
            return got
        got.append(m)


def test_framing_round_trips_and_refuses_broken_streams():
    buf = requests({"op": "reset", "episode_id": "e"}, {"op": "close"})
    assert read_message(buf) == {"op": "reset", "episode_id": "e"}
    assert read_message(buf) == {"op": "close"}
    assert read_message(buf) is None
    with pytest.raises(ProtocolError, match="inside a message"):
        read_message(io.BytesIO(struct.pack("<I", 10) + b"abc"))
    with pytest.raises(ProtocolError, match="over the limit"):
        read_message(io.BytesIO(b"\xff\xff\xff\xff"))
    # The length is little-endian and counts the msgpack body only.
    raw = requests({"op": "episodes"}).getvalue()
    assert struct.unpack("<I", raw[:4])[0] == len(raw) - 4
    assert msgpack.unpackb(raw[4:]) == {"op": "episodes"}


def test_a_session_hello_episodes_reset_step_close():
    out = io.BytesIO()
    env = ReferenceEnv(32, 24)
    serve(env, requests({"op": "hello", "protocol": PROTOCOL_VERSION}, {"op": "episodes"},
                        {"op": "reset", "episode_id": "ref-living-bed"}, {"op": "step", "action": "turn_left"},
                        {"op": "step", "action": "stop"}, {"op": "close"}), out, io.StringIO())
    hello, eps, first, turned, stopped, bye = replies(out)
    assert hello["type"] == "hello" and hello["protocol"] == PROTOCOL_VERSION and hello["camera"]["width"] == 32
    assert [e["id"] for e in eps["episodes"]][0] == "ref-living-bed"
    assert first["type"] == "observation" and first["step"] == 0 and not first["done"]
    assert len(first["rgb"]) == 32 * 24 * 3 and len(first["depth"]) == 32 * 24 * 4 and len(first["semantic"]) == 32 * 24 * 4
    assert turned["step"] == 1 and abs(turned["pose"]["yaw"] - 0.5235987755982988) < 1e-9
    assert stopped["done"] and stopped["measures"]["called_stop"] and stopped["measures"]["steps"] == 2
    assert set(stopped["metrics"]) == {"success", "spl", "distance_to_goal"}
    assert bye == {"type": "bye"}


def test_frames_go_through_the_shared_file_when_the_client_offers_one(tmp_path):
    w, h = 32, 24
    n = w * h
    path = tmp_path / "frames"
    path.write_bytes(b"\0" * (11 * n))
    session = lambda *extra: requests({"op": "hello", "protocol": PROTOCOL_VERSION}, *extra,
                                      {"op": "reset", "episode_id": "ref-living-bed"}, {"op": "close"})
    # Without the offer, the pixels are in the message.
    out = io.BytesIO()
    serve(ReferenceEnv(w, h), session(), out, io.StringIO())
    hello, plain, _ = replies(out)
    assert hello["shared_frames"] is True and "shared" not in plain
    # With it, in the file, laid out RGB, depth, semantics; the message keeps the rest.
    out = io.BytesIO()
    serve(ReferenceEnv(w, h), session({"op": "frames", "path": str(path), "bytes": 11 * n}), out, io.StringIO())
    _, ready, obs, _ = replies(out)
    assert ready == {"type": "ready"}
    assert obs["shared"] == {"semantic": True} and obs["rgb"] == b"" and obs["depth"] == b"" and "semantic" not in obs
    data = path.read_bytes()
    assert data[:3 * n] == plain["rgb"] and data[3 * n:7 * n] == plain["depth"] and data[7 * n:] == plain["semantic"]
    assert {k: v for k, v in obs.items() if k not in ("rgb", "depth", "shared")} == \
        {k: v for k, v in plain.items() if k not in ("rgb", "depth", "semantic")}
    # A file too small is an error reply, and the frames stay in the messages.
    small = tmp_path / "small"
    small.write_bytes(b"\0" * 10)
    out = io.BytesIO()
    serve(ReferenceEnv(w, h), session({"op": "frames", "path": str(small), "bytes": 11 * n}), out, io.StringIO())
    _, refused, obs, _ = replies(out)
    assert refused["type"] == "error" and "not" in refused["message"] and len(obs["rgb"]) == 3 * n


def test_errors_are_replies_with_text_and_the_server_goes_on():
    out, log = io.BytesIO(), io.StringIO()
    serve(ReferenceEnv(16, 12), requests({"op": "hello", "protocol": 99}, {"op": "step", "action": "move_forward"},
                                         {"op": "reset", "episode_id": "nope"}, {"op": "step", "action": "fly"},
                                         {"op": "dance"}, {"op": "close"}), out, log)
    version, early, missing, bad_action, bad_op, bye = replies(out)
    assert version["type"] == "error" and f"protocol {PROTOCOL_VERSION}, the client 99" in version["message"]
    assert early["type"] == "error" and "before reset" in early["message"]
    assert missing["type"] == "error" and "nope" in missing["message"]
    assert bad_action["type"] == "error" and "fly" in bad_action["message"]
    assert bad_op["type"] == "error" and "dance" in bad_op["message"]
    assert bye["type"] == "bye"
    assert "KeyError" in log.getvalue()  # the env's traceback went to the log (stderr)


def test_garbage_input_is_answered_once_and_ends_the_session():
    out = io.BytesIO()
    serve(ReferenceEnv(16, 12), io.BytesIO(b"\xff\xff\xff\xffgarbage"), out, io.StringIO())
    (reply,) = replies(out)
    assert reply["type"] == "error" and "over the limit" in reply["message"]


def test_every_reply_echoes_its_requests_seq():
    out, log = io.BytesIO(), io.StringIO()
    serve(ReferenceEnv(16, 12), requests({"op": "hello", "protocol": PROTOCOL_VERSION, "seq": 0},
                                         {"op": "step", "action": "move_forward", "seq": 1},
                                         {"op": "episodes", "seq": 2}, {"op": "close", "seq": 3}), out, log)
    assert [r.get("seq") for r in replies(out)] == [0, 1, 2, 3]
