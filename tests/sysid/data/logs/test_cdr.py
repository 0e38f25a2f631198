"""Bulk CDR encode/decode against mcap-ros2-support's own (per-message) codec."""

from __future__ import annotations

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
