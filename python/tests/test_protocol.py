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


def test_errors_are_replies_with_text_and_the_server_goes_on():
    out, log = io.BytesIO(), io.StringIO()
    serve(ReferenceEnv(16, 12), requests({"op": "hello", "protocol": 99}, {"op": "step", "action": "move_forward"},
                                         {"op": "reset", "episode_id": "nope"}, {"op": "step", "action": "fly"},
                                         {"op": "dance"}, {"op": "close"}), out, log)
    version, early, missing, bad_action, bad_op, bye = replies(out)
    assert version["type"] == "error" and "protocol 1, the client 99" in version["message"]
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
