"""Every writer writes what a Flight of a real setup carries, and its reader (and the real library) reads it back.

Real setups: trajectory setpoints with a reference velocity (and acceleration)
fed forward, and a position-only mocap (no orientation at all).  Each writer must
then pick a type that holds them (CSV and Motive columns, ROS
``MultiDOFJointTrajectory`` references, ``PointStamped`` poses); flights without
them are written as before (``tests/sysid/data/test_sample_data.py`` checks that bit
for bit).
"""

from __future__ import annotations

import csv
import dataclasses
import json

import numpy as np
import pandas as pd
import pytest
from helpers.flights import make_flight
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from sysid.data import frames
from sysid.data.logs import motive, registry, rosmsg
from sysid.data import writers

FILES = {"mcap": "f.mcap", "mcap-json": "f_json.mcap", "bag1": "f.bag", "bag2": "f_bag2", "motive-csv": "f_motive.csv",
         "csv": "f.csv"}  # fmt: skip
PRECISION = {"motive-csv": 5e-7}  # 6 decimals; every other format is exact


def _variant(rng, *, orientation: bool, velocity: bool, acceleration: bool):
    f = make_flight(rng)
    m = f.ref_t_ns.size
    return dataclasses.replace(
        f,
        quaternion=f.quaternion if orientation else np.full_like(f.quaternion, np.nan),
        ref_velocity=rng.normal(0.0, 0.5, (m, 3)) if velocity else None,
        ref_acceleration=rng.normal(0.0, 2.0, (m, 3)) if acceleration else None,
    )


VARIANTS = {
    "position-only+velocity+acceleration": dict(orientation=False, velocity=True, acceleration=True),
    "pose+velocity": dict(orientation=True, velocity=True, acceleration=False),
    "position-only": dict(orientation=False, velocity=False, acceleration=False),
}


@pytest.fixture(scope="module", params=list(VARIANTS))
def written(request, tmp_path_factory):
    rng = np.random.default_rng(list(VARIANTS).index(request.param) + 10)
    flight = _variant(rng, **VARIANTS[request.param])
    d = tmp_path_factory.mktemp(request.param.replace("+", "_"))
    paths = {}
    for fmt, name in FILES.items():
        writers.write(fmt, flight, d / name)
        paths[fmt] = d / name
    return flight, paths


@pytest.mark.parametrize("fmt", list(FILES))
def test_reader_gets_back_position_orientation_and_reference_channels(written, fmt):
    flight, paths = written
    raw = registry.module(fmt).read(paths[fmt])
    tracked = np.all(np.isfinite(flight.position), axis=1)
    atol = PRECISION.get(fmt, 0.0)
    got = frames.position_to_paper(raw.frame, raw.pose.position)
    if fmt in ("csv", "motive-csv"):  # one row per frame, blank when occluded
        np.testing.assert_allclose(got[tracked], flight.position[tracked], rtol=0, atol=atol)
        assert np.isnan(got[~tracked]).all()
    else:  # occluded frames are not published
        np.testing.assert_allclose(got, flight.position[tracked], rtol=0, atol=atol)
    if flight.has_orientation:
        assert np.isfinite(raw.pose.quaternion[np.isfinite(raw.pose.position[:, 0])]).all()
    else:
        assert np.isnan(raw.pose.quaternion).all()
        assert raw.pose.type_name in ("csv", "motive-csv rigid body", rosmsg.POINT_STAMPED)
    ref = raw.reference
    assert ref.channels == ("position",) + ("velocity",) * (flight.ref_velocity is not None) + (
        ("acceleration",) * (flight.ref_acceleration is not None)
    )
    if fmt == "csv":  # held per row: the publications are its change points
        keep = np.searchsorted(flight.ref_t_ns - flight.t_ns[0], ref.t_ns, side="right") - 1
    else:
        keep = np.arange(flight.ref_t_ns.size)
    for name in ("position", "velocity", "acceleration"):
        want = getattr(flight, f"ref_{name}")
        if want is None:
            continue
        np.testing.assert_allclose(frames.position_to_paper(raw.frame, getattr(ref, name)), want[keep], rtol=0, atol=atol)


def _decoded_ros(paths, fmt):
    """(pose type, reference type, first reference message) as the real libraries read them."""
    if fmt in ("mcap", "mcap-json"):
        with open(paths[fmt], "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            types = {ch.topic: reader.get_summary().schemas[ch.schema_id].name for ch in reader.get_summary().channels.values()}
            if fmt == "mcap":
                first = next(m for _, ch, _, m in reader.iter_decoded_messages(topics=["/reference"]))
            else:
                first = json.loads(next(m for _, ch, m in reader.iter_messages(topics=["/reference"])).data)
        return types["/mocap/drone/pose"], types["/reference"], first
    from rosbags.highlevel import AnyReader

    with AnyReader([paths[fmt]]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        conn = next(c for c in reader.connections if c.topic == "/reference")
        _, _, data = next(reader.messages(connections=[conn]))
        first = reader.deserialize(data, conn.msgtype)
    return types["/mocap/drone/pose"], types["/reference"], first


def _get(msg, *path):
    for p in path:
        msg = msg[p] if isinstance(msg, (dict, list)) else getattr(msg, p) if isinstance(p, str) else msg[p]
    return msg


@pytest.mark.parametrize("fmt", ["mcap", "mcap-json", "bag1", "bag2"])
def test_ros_formats_use_types_that_carry_the_channels(written, fmt):
    flight, paths = written
    pose_type, ref_type, first = _decoded_ros(paths, fmt)
    assert rosmsg.normalize_type(pose_type) == (rosmsg.POSE_STAMPED if flight.has_orientation else rosmsg.POINT_STAMPED)
    if flight.ref_velocity is None:
        assert rosmsg.normalize_type(ref_type) == rosmsg.POINT_STAMPED
        return
    assert rosmsg.normalize_type(ref_type) == rosmsg.MULTI_DOF_TRAJECTORY
    point = _get(first, "points", 0)
    want_v = frames.position_from_paper("enu", flight.ref_velocity[:1])[0]
    v = _get(point, "velocities", 0, "linear")
    np.testing.assert_array_equal([_get(v, "x"), _get(v, "y"), _get(v, "z")], want_v)
    p = _get(point, "transforms", 0, "translation")
    np.testing.assert_array_equal([_get(p, "x"), _get(p, "y"), _get(p, "z")],
                                  frames.position_from_paper("enu", flight.ref_position[:1])[0])  # fmt: skip
    assert len(_get(point, "accelerations")) == (flight.ref_acceleration is not None)


def test_csv_columns_as_pandas_reads_them(written):
    flight, paths = written
    table = pd.read_csv(paths["csv"])
    want = ["t", "px", "py", "pz"] + ["qx", "qy", "qz", "qw"] * flight.has_orientation + ["ref_x", "ref_y", "ref_z"]
    want += ["ref_vx", "ref_vy", "ref_vz"] * (flight.ref_velocity is not None)
    want += ["ref_ax", "ref_ay", "ref_az"] * (flight.ref_acceleration is not None)
    assert list(table.columns) == want


def test_motive_export_has_rotation_columns_only_with_an_orientation(written):
    flight, paths = written
    with open(paths["motive-csv"], newline="") as fh:
        rows = list(csv.reader(fh))
    header = next(r for r in rows if r and r[0] == "Frame")
    kinds = rows[rows.index(header) - 1]
    assert kinds.count("Rotation") == 4 * flight.has_orientation
    assert kinds.count("Position") == 3 and len(header) == 2 + 3 + 4 * flight.has_orientation
    side = pd.read_csv(motive.reference_path(paths["motive-csv"]))
    assert ("ref_vx" in side.columns) == (flight.ref_velocity is not None)
    assert ("ref_ax" in side.columns) == (flight.ref_acceleration is not None)
    assert len(side) == flight.ref_t_ns.size


def test_pose_type_with_orientation_refused_for_a_position_only_flight(tmp_path):
    flight = _variant(np.random.default_rng(0), orientation=False, velocity=False, acceleration=False)
    with pytest.raises(ValueError, match="carries an orientation, the flight has none"):
        writers.write("mcap", flight, tmp_path / "f.mcap", pose_type=rosmsg.POSE_STAMPED)
    from sysid.errors import InputError

    with pytest.raises(InputError, match="carries an orientation, the flight has none"):
        writers.write("bag1", flight, tmp_path / "f.bag", pose_type="TransformStamped")
    writers.write("bag1", flight, tmp_path / "v.bag", pose_type="Vector3Stamped")
    raw = registry.module("bag1").read(tmp_path / "v.bag")
    assert raw.pose.type_name == rosmsg.VECTOR3_STAMPED and np.isnan(raw.pose.quaternion).all()


@pytest.mark.parametrize("fmt, option", [("mcap", rosmsg.VECTOR3_STAMPED), ("mcap-json", rosmsg.VECTOR3_STAMPED),
                                         ("bag1", "Vector3Stamped"), ("bag2", "Vector3Stamped")])  # fmt: skip
def test_vector3_stamped_pose_in_every_ros_format(fmt, option, tmp_path):
    flight = _variant(np.random.default_rng(4), orientation=False, velocity=True, acceleration=False)
    path = tmp_path / FILES[fmt]
    writers.write(fmt, flight, path, pose_type=option)
    raw = registry.module(fmt).read(path)
    assert raw.pose.type_name == rosmsg.VECTOR3_STAMPED and np.isnan(raw.pose.quaternion).all()
    tracked = np.all(np.isfinite(flight.position), axis=1)
    np.testing.assert_array_equal(frames.position_to_paper(raw.frame, raw.pose.position), flight.position[tracked])
    assert raw.reference.channels == ("position", "velocity")
