"""erg.frames: the bundle frame (NED) and the transforms flight code needs."""

from __future__ import annotations

import numpy as np
import pytest

import erg
from erg import frames


@pytest.mark.parametrize("name", frames.frames())
def test_rotations_are_proper_and_match_the_ingest_side(name):
    from sysid.data.frames import rotation as ingest_rotation

    M = frames.rotation(name)
    assert np.allclose(M @ M.T, np.eye(3)) and np.isclose(np.linalg.det(M), 1.0)
    assert np.array_equal(M, ingest_rotation(name))  # the bundle frame is the frame ingest produces


def test_enu_walls_end_where_the_lab_put_them():
    """A point 1 m east and 2 m up in ENU is 1 m east (y) and 2 m up (z = -2) in the bundle frame."""
    p = frames.position_to_bundle("enu", [1.0, 0.0, 2.0])
    assert np.allclose(p, [0.0, 1.0, -2.0])
    x = frames.state_to_bundle("enu", [1.0, 0.0, 2.0], [0.0, 0.5, 0.0])
    assert np.allclose(x, [0.0, 1.0, -2.0, 0.5, 0.0, 0.0])
    assert np.allclose(frames.position_from_bundle("enu", p), [1.0, 0.0, 2.0])


def test_round_trip_and_unknown_frame(rng):
    P = rng.normal(size=(10, 3))
    for name in frames.frames():
        assert np.allclose(frames.position_from_bundle(name, frames.position_to_bundle(name, P)), P)
    with pytest.raises(ValueError, match="unknown frame"):
        frames.rotation("ecef")
    assert erg.frames.BUNDLE_FRAME == "ned"
