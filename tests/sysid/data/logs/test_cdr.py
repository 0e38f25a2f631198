"""Bulk CDR encode/decode against mcap-ros2-support's own (per-message) codec."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic

from sysid.data.logs import cdr, rosmsg


def _peer(type_name):
    text = rosmsg.MSG_DEFINITIONS[type_name]
    return serialize_dynamic(type_name, text)[type_name], generate_dynamic(type_name, text)[type_name]


def _as_dict(type_name, sec, nsec, frame, child, v):
    header = {"stamp": {"sec": int(sec), "nanosec": int(nsec)}, "frame_id": frame}
    xyz = lambda a: {"x": a[0], "y": a[1], "z": a[2]}  # noqa: E731
    quat = lambda a: {"x": a[0], "y": a[1], "z": a[2], "w": a[3]}  # noqa: E731
    if type_name == rosmsg.POSE_STAMPED:
        return {"header": header, "pose": {"position": xyz(v[0:3]), "orientation": quat(v[3:7])}}
    if type_name == rosmsg.POINT_STAMPED:
        return {"header": header, "point": xyz(v[0:3])}
    if type_name == rosmsg.VECTOR3_STAMPED:
        return {"header": header, "vector": xyz(v[0:3])}
    if type_name == rosmsg.TRANSFORM_STAMPED:
        return {
            "header": header,
            "child_frame_id": child,
            "transform": {"translation": xyz(v[0:3]), "rotation": quat(v[3:7])},
        }
    return {
        "header": header,
        "child_frame_id": child,
        "pose": {"pose": {"position": xyz(v[0:3]), "orientation": quat(v[3:7])}, "covariance": list(v[7:43])},
        "twist": {"twist": {"linear": xyz(v[43:46]), "angular": xyz(v[46:49])}, "covariance": list(v[49:85])},
    }


def _random_frame(rng):
    n = int(rng.integers(0, 12))
    return "".join(rng.choice(list("abcdefghij_/"), size=n))


@pytest.mark.parametrize("type_name", sorted(cdr.LAYOUTS))
def test_bulk_decode_matches_peer_encoder(type_name, rng):
    encode_peer, _ = _peer(type_name)
    layout = cdr.LAYOUTS[type_name]
    n = 60
    sec = rng.integers(0, 2**31 - 1, n)
    nsec = rng.integers(0, 10**9, n)
    v = rng.normal(size=(n, layout.n_doubles)) * 10.0 ** rng.integers(-6, 6, size=(n, 1))
    frames = [_random_frame(rng) for _ in range(n)]
    children = [_random_frame(rng) for _ in range(n)]
    raw = [encode_peer(_as_dict(type_name, sec[i], nsec[i], frames[i], children[i], v[i])) for i in range(n)]
    # group by length as the reader does; every row must decode exactly
    lengths = np.array([len(r) for r in raw])
    for length in np.unique(lengths):
        idx = np.flatnonzero(lengths == length)
        rows = np.frombuffer(b"".join(raw[i] for i in idx), np.uint8).reshape(idx.size, length)
        out = cdr.decode(type_name, rows)
        assert out.ok.all()
        np.testing.assert_array_equal(out.stamp_ns, sec[idx] * 10**9 + nsec[idx])
        np.testing.assert_array_equal(out.values, v[idx, : layout.n_read])
        assert set(out.frame_ids) == {frames[i] for i in idx}


@pytest.mark.parametrize("type_name", sorted(cdr.LAYOUTS))
def test_bulk_encode_is_read_by_peer_decoder(type_name, rng):
    _, decode_peer = _peer(type_name)
    layout = cdr.LAYOUTS[type_name]
    n = 20
    stamp = rng.integers(0, 2**31 - 1, n) * 10**9 + rng.integers(0, 10**9, n)
    v = rng.normal(size=(n, layout.n_doubles))
    rows = cdr.encode(type_name, stamp, v, frame_id="world", child_frame_id="drone")
    for i in range(n):
        msg = decode_peer(rows[i].tobytes())
        assert msg.header.frame_id == "world"
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamp[i]
        expected = _as_dict(type_name, 0, 0, "world", "drone", v[i])
        if type_name == rosmsg.POSE_STAMPED:
            got = [msg.pose.position.x, msg.pose.position.y, msg.pose.position.z, msg.pose.orientation.w]
            want = [v[i, 0], v[i, 1], v[i, 2], v[i, 6]]
        elif type_name == rosmsg.POINT_STAMPED:
            got, want = [msg.point.x, msg.point.y, msg.point.z], list(v[i, :3])
        elif type_name == rosmsg.VECTOR3_STAMPED:
            got, want = [msg.vector.x, msg.vector.y, msg.vector.z], list(v[i, :3])
        elif type_name == rosmsg.TRANSFORM_STAMPED:
            assert msg.child_frame_id == "drone"
            got = [msg.transform.translation.z, msg.transform.rotation.x, msg.transform.rotation.w]
            want = [v[i, 2], v[i, 3], v[i, 6]]
        else:
            assert msg.child_frame_id == "drone"
            got = [msg.pose.pose.position.x, msg.pose.pose.orientation.w, msg.twist.twist.angular.z]
            got += list(msg.pose.covariance) + list(msg.twist.covariance)
            want = [v[i, 0], v[i, 6], v[i, 48]] + list(v[i, 7:43]) + list(v[i, 49:85])
        assert expected["header"]["frame_id"] == "world"
        assert got == want


def test_rows_off_the_layout_are_left_for_the_generic_decoder(rng):
    stamp = np.arange(4, dtype=np.int64) * 10**9
    v = rng.normal(size=(4, 7))
    rows = cdr.encode(rosmsg.POSE_STAMPED, stamp, v, frame_id="world")
    rows[1, 1] = 0  # big-endian encapsulation
    rows[2, 8 + 4] = 200  # frame_id length no longer fits the message
    rows[3, 8 + 4 + 4 + 5] = ord("x")  # missing NUL terminator
    out = cdr.decode(rosmsg.POSE_STAMPED, rows)
    assert out.ok.tolist() == [True, False, False, False]
    np.testing.assert_array_equal(out.values[0], v[0])
    assert np.isnan(out.values[1:]).all()


def test_negative_and_fractional_stamps_round_trip():
    stamp = np.array([-1, 0, 1, 1_700_000_000_123_456_789], dtype=np.int64)
    rows = cdr.encode(rosmsg.POINT_STAMPED, stamp, np.zeros((4, 3)))
    np.testing.assert_array_equal(cdr.decode("geometry_msgs/PointStamped", rows).stamp_ns, stamp)


def test_cdr_writer_string_message_matches_peer():
    _, decode_peer = _peer(rosmsg.STRING)
    raw = cdr.CdrWriter().string("mode=position").getvalue()
    assert decode_peer(raw).data == "mode=position"


def test_encode_rejects_wrong_shape():
    with pytest.raises(ValueError, match=r"values must have shape \(2, 7\)"):
        cdr.encode(rosmsg.POSE_STAMPED, np.zeros(2, np.int64), np.zeros((2, 3)))


def test_batch_writes_the_bytes_of_the_per_message_writer(rng):
    n = 5
    t = np.array([1_700_000_000_123_456_789, 0, -3, 2**31 * 10**9 - 1, 7])
    p, q = rng.normal(size=(n, 3)), rng.normal(size=(n, 4))
    k = np.arange(n)
    batch = (cdr.CdrBatch(n).int8(-2).stamp(t).string("world").uint32(k).string("drone/camera")
             .float64(p, 0.5, q[:, 0]).int32(-k).float64(q).getvalue())
    one = [cdr.CdrWriter().int8(-2).stamp(t[i]).string("world").uint32(i).string("drone/camera")
           .float64(*p[i], 0.5, q[i, 0]).int32(-i).float64(*q[i]).getvalue() for i in range(n)]
    assert batch == one
    with pytest.raises(ValueError, match=r"must have shape \(5,\)"):
        cdr.CdrBatch(n).float64(np.zeros(4))
    with pytest.raises(struct.error, match="out of its range"):
        cdr.CdrBatch(n).uint32(k - 1).rows()


VARIABLE_TYPES = (rosmsg.TF_MESSAGE, rosmsg.POSE_ARRAY, rosmsg.POSE_WITH_COVARIANCE_STAMPED, rosmsg.NAMED_POSE_ARRAY,
                  rosmsg.RIGID_BODIES, rosmsg.MULTI_DOF_TRAJECTORY)


@pytest.mark.parametrize("type_name", VARIABLE_TYPES)
@pytest.mark.parametrize("extra_bodies", [True, False])
def test_writers_variable_layout_messages_are_the_peer_codecs(type_name, extra_bodies, rng):
    """The MCAP writer's batches of variable-layout messages: mcap-ros2-support decodes each to the values
    written, and its encoder gives back the same bytes."""
    from sysid.data.writers import mcap_ros2

    n = 6
    t = 1_700_000_000_000_000_000 + np.arange(n) * 8_333_333 - 5
    p, v, a = rng.normal(size=(3, n, 3))
    q = rng.normal(size=(n, 4))
    encode, decode = _peer(type_name)
    msgs = mcap_ros2._cdr_encode(type_name, t, p, q, v, a, "enu", extra_bodies)
    assert len(msgs) == n
    for k, raw in enumerate(msgs):
        m = decode(raw)
        assert encode(m) == raw
        header = m.transforms[0].header if type_name == rosmsg.TF_MESSAGE else m.header
        assert header.stamp.sec * 10**9 + header.stamp.nanosec == t[k]
        if type_name == rosmsg.TF_MESSAGE:
            got = m.transforms[0].transform.translation
            assert len(m.transforms) == (3 if extra_bodies else 1)
        elif type_name == rosmsg.MULTI_DOF_TRAJECTORY:
            point = m.points[0]
            got = point.transforms[0].translation
            assert [point.velocities[0].linear.x, point.accelerations[0].linear.z] == [v[k, 0], a[k, 2]]
        elif type_name == rosmsg.POSE_WITH_COVARIANCE_STAMPED:
            got = m.pose.pose.position
        elif type_name == rosmsg.RIGID_BODIES:
            got = m.rigidbodies[0].pose.position
            assert m.frame_number == k
        else:
            got = m.poses[0].position if type_name == rosmsg.POSE_ARRAY else m.poses[0].pose.position
        assert [got.x, got.y, got.z] == list(p[k])
