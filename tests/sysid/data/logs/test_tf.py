"""``/tf`` (tf2_msgs/TFMessage) with several child frames, and pose types read through a field path.

Fixtures are written by the project's own writers (``pose_type="TFMessage"``: child frames
``drone`` and ``wand`` of ``world``, ``drone/camera`` of ``drone``, and one ``/tf_static``
message) and read back with the real libraries (mcap-ros2-support, rosbags) as well.
"""

from __future__ import annotations

import numpy as np
import pytest

from sysid.errors import InputError, LogFormatError
from sysid.data.frames import position_from_paper
from sysid.data.logs import mcap_ros2, posefield, registry, rosmsg, tf
from sysid.data.logs.types import ChannelInfo
from sysid.data import writers
from helpers.mcap_flight import make_flight

TF_LOGS = {  # format: (file name, TF pose type option)
    "mcap": ("tf.mcap", rosmsg.TF_MESSAGE),
    "mcap-json": ("tf_json.mcap", rosmsg.TF_MESSAGE),
    "bag1": ("tf.bag", "TFMessage"),
    "bag2": ("tf_bag2", "TFMessage"),
}


@pytest.fixture(scope="module")
def flight():
    return make_flight(seed=4, duration=2.0)


@pytest.fixture(scope="module")
def logs(flight, tmp_path_factory):
    d = tmp_path_factory.mktemp("tf")
    out = {}
    for name, (file, pose_type) in TF_LOGS.items():
        writers.write(name, flight, d / file, pose_type=pose_type)
        out[name] = d / file
    return out


def _tracked(flight):
    return np.all(np.isfinite(flight.position), axis=1)


def test_real_libraries_read_the_written_tree(logs, flight):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    children = set()
    n = 0
    with open(logs["mcap"], "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _, _, msg in reader.iter_decoded_messages(topics=["/tf"]):
            children |= {(t.header.frame_id, t.child_frame_id) for t in msg.transforms}
            n += 1
    assert n == int(_tracked(flight).sum())
    assert children == {("world", "drone"), ("world", "wand"), ("drone", "drone/camera")}
    for bag in (logs["bag1"], logs["bag2"]):
        with AnyReader([bag]) as reader:
            static = [c for c in reader.connections if c.topic == "/tf_static"]
            (conn, _, raw), = list(reader.messages(connections=static))
            msg = reader.deserialize(raw, conn.msgtype)
            assert [(t.header.frame_id, t.child_frame_id) for t in msg.transforms] == [("drone", "drone/imu")]


@pytest.mark.parametrize("fmt", list(TF_LOGS))
def test_list_shows_every_child_frame_with_its_parent_count_and_rate(logs, flight, fmt):
    mod = registry.module(fmt)
    rows = {c.name: c for c in mod.list_channels(logs[fmt])}
    n = int(_tracked(flight).sum())
    for child, parent in (("drone", "world"), ("wand", "world"), ("drone/camera", "drone")):
        row = rows[f"/tf[{child}]"]
        assert (row.type_name, row.count) == (f"child of {parent}", n)
        assert row.rate_hz == pytest.approx(120.0, rel=0.02)
    assert rows["/tf_static[drone/imu]"].count == 1
    assert not any(c.role == "pose" for c in rows.values())  # two bodies under world: none picked
    picked = [c.name for c in mod.list_channels(logs[fmt], child_frame="wand") if c.role == "pose"]
    assert picked == ["/tf[wand]"]


@pytest.mark.parametrize("fmt", list(TF_LOGS))
def test_child_frame_picks_the_body_and_the_parent_is_recorded(logs, flight, fmt):
    mod = registry.module(fmt)
    with pytest.raises(LogFormatError) as err:
        mod.read(logs[fmt])
    assert str(err.value) == (
        f"{logs[fmt]}: TF topic '/tf' carries several bodies (drone (parent world), wand (parent world)); "
        "pass child_frame=NAME"
    )
    raw = mod.read(logs[fmt], child_frame="drone")
    tracked = _tracked(flight)
    assert (raw.pose.source, raw.pose.parent_frame, raw.pose.child_frame) == ("/tf", "world", "drone")
    np.testing.assert_array_equal(raw.pose.t_ns, flight.t_ns[tracked])
    np.testing.assert_allclose(raw.pose.position, position_from_paper("enu", flight.position[tracked]), atol=1e-12)
    wand = mod.read(logs[fmt], child_frame="wand")
    np.testing.assert_allclose(wand.pose.position, np.tile(position_from_paper("enu", [[0.5, -0.5, 0.0]]), (tracked.sum(), 1)))


def test_a_single_body_is_picked_and_a_static_transform_is_not(flight, tmp_path):
    path = tmp_path / "one.mcap"
    writers.write("mcap", flight, path, pose_type=rosmsg.TF_MESSAGE, extra_bodies=False)
    raw = mcap_ros2.read(path)
    assert raw.pose.child_frame == "drone" and raw.pose.type_name == rosmsg.TF_MESSAGE
    rows = {c.name: c.role for c in mcap_ros2.list_channels(path)}
    assert rows["/tf[drone]"] == "pose" and rows["/tf"] == "" and rows["/tf_static[drone/imu]"] == ""


def test_tf_gives_way_to_a_pose_topic_and_child_frame_errors(logs, flight, tmp_path):
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(logs["mcap"], child_frame="quad")
    assert str(err.value) == (
        f"{logs['mcap']}: child frame 'quad' given by child_frame is not on '/tf' (child frames: "
        "drone (parent world), drone/camera (parent drone), wand (parent world))"
    )
    plain = tmp_path / "plain.mcap"
    writers.write("mcap", flight, plain)
    with pytest.raises(LogFormatError, match="child_frame 'drone' given, but the log has no TF topic"):
        mcap_ros2.read(plain, child_frame="drone")
    chans = [ChannelInfo("/tf", rosmsg.TF_MESSAGE, 10, 100.0), ChannelInfo("/pose", rosmsg.POSE_STAMPED, 10, 100.0),
             ChannelInfo("/ref", rosmsg.POINT_STAMPED, 2, 1.0)]  # fmt: skip
    assert rosmsg.pick_channels("f", chans) == ("/pose", "/ref")
    assert rosmsg.pick_channels("f", chans, child_frame="drone") == ("/tf", "/ref")


def test_pose_field_paths_select_by_index_and_by_name():
    msgs = [
        {"header": {"stamp": {"sec": 1, "nanosec": 5}}, "poses": [
            {"name": "cf1", "pose": {"position": {"x": 1, "y": 2, "z": 3},
                                     "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}},
            {"name": "cf2", "pose": {"position": {"x": 4, "y": 5, "z": 6},
                                     "orientation": {"x": 0, "y": 0, "z": 1, "w": 0}}}]},
        {"header": {"stamp": {"sec": 2, "nanosec": 0}}, "poses": [
            {"name": "cf2", "pose": {"position": {"x": 7, "y": 8, "z": 9},
                                     "orientation": {"x": 0, "y": 0, "z": 1, "w": 0}}}]},
    ]  # fmt: skip
    log = np.array([10, 20], dtype=np.int64)
    rows = posefield.extract("f.mcap", "/poses", "my_msgs/Bodies", msgs, log, pose_field="poses[name=cf1].pose")
    np.testing.assert_array_equal(rows.position[0], [1, 2, 3])
    assert np.isnan(rows.position[1]).all()  # cf1 not tracked in the second frame: a missing frame
    np.testing.assert_array_equal(rows.stamp_ns, [1_000_000_005, 2_000_000_000])
    rows = posefield.extract("f.mcap", "/poses", "my_msgs/Bodies", msgs, log, pose_field="poses.0.pose.position")
    np.testing.assert_array_equal(rows.position, [[1, 2, 3], [7, 8, 9]])
    assert not rows.orientation and np.isnan(rows.quaternion).all()
    with pytest.raises(LogFormatError) as err:
        posefield.extract("f.mcap", "/poses", "my_msgs/Bodies", msgs, log)
    assert str(err.value) == (
        "f.mcap: topic '/poses' has type my_msgs/msg/Bodies, whose pose field is unknown; "
        "pass pose_field=PATH (e.g. pose, poses.0, poses[name=BODY].pose)"
    )
    with pytest.raises(LogFormatError, match="message 0 has no pose at 'poses.0.name'"):
        posefield.extract("f.mcap", "/poses", "my_msgs/Bodies", msgs, log, pose_field="poses.0.name")
    with pytest.raises(LogFormatError) as err:
        posefield.extract("f.mcap", "/p", rosmsg.POSE_ARRAY, msgs, log)
    assert str(err.value).endswith("holds up to 2 poses per message; pass pose_field=poses.K (K = 0..1) to pick the body")


def test_pose_field_needs_its_topic_and_works_on_any_embedded_type(flight, tmp_path):
    path = tmp_path / "named.mcap"
    writers.write("mcap", flight, path, pose_type=rosmsg.NAMED_POSE_ARRAY)
    with pytest.raises(InputError) as err:
        mcap_ros2.read(path, pose_field="poses.0.pose")
    assert str(err.value) == "pose_field: needs pose_topic naming the topic it applies to"
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(path)
    assert str(err.value) == (
        f"{path}: ambiguous body on topic '/mocap/drone/pose': drone, wand; pass rigid_body=NAME "
        "(or pose_field='poses[name=NAME].pose')"
    )
    a = mcap_ros2.read(path, rigid_body="wand")
    b = mcap_ros2.read(path, pose_topic="/mocap/drone/pose", pose_field="poses.1.pose")
    np.testing.assert_array_equal(a.pose.position, b.pose.position)
    assert (a.pose.field, b.pose.field) == ("poses[name=wand].pose", "poses.1.pose")
    with pytest.raises(LogFormatError, match="message 0 has no pose at 'data'"):
        mcap_ros2.read(path, pose_topic="/status", pose_field="data")


def test_tf_split_groups_transforms_by_child():
    msgs = [{"transforms": [
        {"header": {"stamp": {"sec": 0, "nanosec": k}, "frame_id": "/world"}, "child_frame_id": "cf",
         "transform": {"translation": {"x": k, "y": 0, "z": 1}, "rotation": {"x": 0, "y": 0, "z": 0, "w": 1}}}]}
        for k in range(3)]  # fmt: skip
    frames = tf.split("f", "/tf", msgs, np.arange(3, dtype=np.int64))
    assert list(frames) == ["cf"] and frames["cf"].parents == ("world",)  # leading slashes (ROS 1 style) dropped
    np.testing.assert_array_equal(frames["cf"].position[:, 0], [0, 1, 2])
    with pytest.raises(LogFormatError, match="TF message 0 is malformed"):
        tf.split("f", "/tf", [{"transforms": [{"header": {}}]}], np.zeros(1, np.int64))
