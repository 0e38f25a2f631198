"""MCAP logs with JSON messages: writer, reader, and the peer library reading them."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers.mcap_flight import make_flight
from mcap.reader import make_reader
from mcap.writer import Writer

from sysid.data import frames
from sysid.errors import LogFormatError
from sysid.data.logs import mcap_json, mcap_ros2, registry, rosmsg
from sysid.data.logs import mcap as logs_mcap  # not the mcap package
from sysid.data import writers
from sysid.data.writers import mcap_json as mcap_json_writer


@pytest.fixture(scope="module")
def flight():
    return make_flight(seed=7)


def _ok(flight):
    return np.all(np.isfinite(flight.position), axis=1)


@pytest.mark.parametrize(
    "pose_type", [rosmsg.POSE_STAMPED, rosmsg.TRANSFORM_STAMPED, rosmsg.ODOMETRY, rosmsg.RIGID_BODIES]
)
def test_round_trip(tmp_path, flight, pose_type):
    path = tmp_path / "f.mcap"
    writers.write("mcap-json", flight, path, pose_type=pose_type, ref_type=rosmsg.POSE_STAMPED)
    assert registry.detect(path) == "mcap-json"
    log = mcap_json.read(path, rigid_body="drone" if pose_type == rosmsg.RIGID_BODIES else None)
    ok = _ok(flight)
    assert log.format == "mcap-json" and log.frame == "enu" and log.warnings == ()
    assert log.pose.type_name == pose_type
    np.testing.assert_array_equal(log.pose.t_ns, flight.t_ns[ok])
    np.testing.assert_array_equal(frames.position_to_paper("enu", log.pose.position), flight.position[ok])
    np.testing.assert_allclose(frames.quaternion_to_paper("enu", log.pose.quaternion), flight.quaternion[ok], atol=1e-12)
    np.testing.assert_array_equal(frames.position_to_paper("enu", log.reference.position), flight.ref_position)


def test_same_flight_same_raw_log_as_cdr(tmp_path, flight):
    writers.write("mcap-json", flight, tmp_path / "j.mcap")
    writers.write("mcap", flight, tmp_path / "c.mcap")
    a, b = mcap_json.read(tmp_path / "j.mcap"), mcap_ros2.read(tmp_path / "c.mcap")
    for x, y in ((a.pose.t_ns, b.pose.t_ns), (a.pose.position, b.pose.position), (a.pose.quaternion, b.pose.quaternion),
                 (a.reference.t_ns, b.reference.t_ns), (a.reference.position, b.reference.position)):
        np.testing.assert_array_equal(x, y)


def test_peer_library_reads_json_messages(tmp_path, flight):
    path = tmp_path / "f.mcap"
    writers.write("mcap-json", flight, path)
    ok = _ok(flight)
    with open(path, "rb") as fh:
        got = []
        for schema, channel, message in make_reader(fh).iter_messages(topics=["/mocap/drone/pose"]):
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            assert schema.name == rosmsg.POSE_STAMPED
            assert json.loads(schema.data)["title"] == rosmsg.POSE_STAMPED
            m = json.loads(message.data)
            got.append([m["pose"]["position"][c] for c in "xyz"])
    np.testing.assert_array_equal(np.array(got), frames.position_from_paper("enu", flight.position[ok]))


def test_deterministic(tmp_path, flight):
    writers.write("mcap-json", flight, tmp_path / "a.mcap")
    writers.write("mcap-json", flight, tmp_path / "b.mcap")
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_list_channels(tmp_path, flight):
    path = tmp_path / "f.mcap"
    writers.write("mcap-json", flight, path)
    got = [(c.name, c.type_name, c.role) for c in mcap_json.list_channels(path)]
    assert got == [
        ("/mocap/drone/pose", rosmsg.POSE_STAMPED, "pose"),
        ("/reference", rosmsg.POINT_STAMPED, "reference"),
        ("/status", rosmsg.STRING, ""),
    ]


def _handmade(path, pose_payloads):
    """A JSON MCAP with the given raw pose messages and one valid reference."""
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        sid = w.register_schema(rosmsg.POSE_STAMPED, "jsonschema", mcap_json_writer.schema_text(rosmsg.POSE_STAMPED))
        rid = w.register_schema(rosmsg.POINT_STAMPED, "jsonschema", mcap_json_writer.schema_text(rosmsg.POINT_STAMPED))
        pc = w.register_channel("/pose", "json", sid)
        rc = w.register_channel("/ref", "json", rid)
        ref = {"header": {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": "w"}, "point": {"x": 0, "y": 0, "z": 1}}
        w.add_message(rc, 1, json.dumps(ref).encode(), 1)
        for k, payload in enumerate(pose_payloads):
            w.add_message(pc, 10 + k, payload, 10 + k)
        w.finish()
    return path


def test_invalid_json_message(tmp_path):
    good = {"header": {"stamp": {"sec": 1, "nanosec": 5}, "frame_id": "w"},
            "pose": {"position": {"x": 1, "y": 2, "z": 3}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}
    path = _handmade(tmp_path / "bad.mcap", [json.dumps(good).encode(), b'{"header": '])
    with pytest.raises(LogFormatError) as err:
        mcap_json.read(path)
    assert str(err.value).startswith(f"{path}: topic '/pose': message 1 is not valid JSON (")


def test_json_message_missing_a_field(tmp_path):
    path = _handmade(tmp_path / "bad.mcap", [b'{"header": {"stamp": {"sec": 1, "nanosec": 0}}, "pose": {}}'])
    with pytest.raises(LogFormatError) as err:
        mcap_json.read(path)
    assert str(err.value) == (
        f"{path}: topic '/pose': a JSON message lacks a geometry_msgs/msg/PoseStamped field (KeyError('position'))"
    )


def test_handmade_file_reads(tmp_path):
    good = {"header": {"stamp": {"sec": 1, "nanosec": 5}, "frame_id": "w"},
            "pose": {"position": {"x": 1, "y": 2, "z": 3}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}
    path = _handmade(tmp_path / "ok.mcap", [json.dumps(good).encode()] * 3)
    log = mcap_json.read(path)
    np.testing.assert_array_equal(log.pose.t_ns, [1_000_000_005] * 3)
    np.testing.assert_array_equal(log.pose.position, [[1, 2, 3]] * 3)
    np.testing.assert_array_equal(log.reference.position, [[0, 0, 1]])


def test_reference_of_another_type_by_field_path(tmp_path):
    path = tmp_path / "goal.mcap"
    good = {"header": {"stamp": {"sec": 1, "nanosec": 5}, "frame_id": "w"},
            "pose": {"position": {"x": 1, "y": 2, "z": 3}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        pc = w.register_channel("/pose", "json", w.register_schema(rosmsg.POSE_STAMPED, "jsonschema", b"{}"))
        gc = w.register_channel("/goal", "json", w.register_schema("custom/msg/Goal", "jsonschema", b"{}"))
        w.add_message(pc, 10, json.dumps(good).encode(), 10)
        w.add_message(gc, 11, json.dumps({"header": {"stamp": {"sec": 3, "nanosec": 0}}, "goal": {"x": 4, "y": 5, "z": 6}}).encode(), 11)
        w.finish()
    log = mcap_json.read(path, ref_topic="/goal", ref_field="goal")
    np.testing.assert_array_equal(log.reference.position, [[4, 5, 6]])
    np.testing.assert_array_equal(log.reference.t_ns, [3_000_000_000])
    assert log.warnings == ()


def _pose_json(rng, k, frame="cf2_world", key_order=("position", "orientation"), extra=None):
    p = rng.normal(size=3) * 10.0 ** rng.integers(-9, 9, size=3)
    pose = {"position": dict(zip("xyz", map(float, p))), "orientation": {"x": 0, "y": -0.0, "z": 1e-300, "w": 1.0}}
    msg = {"header": {"stamp": {"sec": 1_700_000_000 + k, "nanosec": int(rng.integers(0, 10**9))}, "frame_id": frame},
           "pose": {name: pose[name] for name in key_order}}
    if extra is not None:
        msg["extra"] = extra
    return msg


def test_bulk_numbers_equal_json_loads(rng):
    msgs = [_pose_json(rng, k, extra={"ok": True, "note": None, "tag": "v2e5"}) for k in range(300)]
    raw = [json.dumps(m).encode() for m in msgs]
    paths = [("header", "stamp", "sec"), ("header", "stamp", "nanosec"), ("pose", "position", "x"),
             ("pose", "position", "z"), ("pose", "orientation", "z")]
    got = logs_mcap.bulk_numbers(raw, paths)
    want = [[m["header"]["stamp"]["sec"], m["header"]["stamp"]["nanosec"], m["pose"]["position"]["x"],
             m["pose"]["position"]["z"], m["pose"]["orientation"]["z"]] for m in msgs]
    np.testing.assert_array_equal(got, np.array(want, dtype=float))


def test_bulk_numbers_refuse_what_they_cannot_prove(rng):
    paths = [("pose", "position", "x")]
    base = [json.dumps(_pose_json(rng, k)).encode() for k in range(10)]
    swapped = base[:5] + [json.dumps(_pose_json(rng, 5, key_order=("orientation", "position"))).encode()]
    other_frame = base[:5] + [json.dumps(_pose_json(rng, 5, frame="map")).encode()]
    escaped = base[:5] + [json.dumps(_pose_json(rng, 5, frame='cf"2')).encode()]
    longer = base[:5] + [json.dumps(_pose_json(rng, 5, extra=[1, 2])).encode()]
    assert logs_mcap.bulk_numbers(base, paths) is not None
    for raw in (swapped, other_frame, escaped, longer):
        assert logs_mcap.bulk_numbers(raw, paths) is None
    assert logs_mcap.bulk_numbers(base, [("pose", "nope")]) is None


def test_mixed_layouts_fall_back_to_per_message_parsing(tmp_path, rng):
    msgs = [_pose_json(rng, k, key_order=("position", "orientation") if k % 2 else ("orientation", "position"))
            for k in range(6)]
    path = _handmade(tmp_path / "mixed.mcap", [json.dumps(m).encode() for m in msgs])
    log = mcap_json.read(path)
    np.testing.assert_array_equal(log.pose.position, [[m["pose"]["position"][c] for c in "xyz"] for m in msgs])
