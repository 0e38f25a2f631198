"""The bundle's frame and the transforms flight code needs to reach it (numpy only).

Every bundle works in the seed paper's frame, north-east-down (``ned``):
x points north (or the arena's "forward" axis), y east, z DOWN (gravity +z,
altitude negative).  Flight code whose estimates come in another convention
converts them with one call before :meth:`erg.Governor.step`, and converts
the governor's reference back before sending it::

    x = erg.frames.state_to_bundle("enu", p_enu, v_enu)     # [p; p_dot] in the bundle frame (6,)
    v = gov.step(x, erg.frames.position_to_bundle("enu", p_des_enu), dt)
    v_enu = erg.frames.position_from_bundle("enu", v)        # the setpoint to publish

Frames (each a proper rotation ``M``, det +1, ``p_bundle = M p_source``):

``ned``         the bundle frame itself (identity)
``enu``         ROS REP-103 world frame: x east, y north, z up
``nwu``         x north, y west, z up
``motive-yup``  OptiTrack Motive default: x, y up, z (right-handed)

Velocities transform like positions (the rotations are constant).
"""

from __future__ import annotations

import numpy as np

BUNDLE_FRAME = "ned"
"""Name of the frame every bundle's constraints, model and governor use."""

AXES = {
    "ned": "x north, y east, z down",
    "enu": "x east, y north, z up",
    "nwu": "x north, y west, z up",
    "motive-yup": "x, y up, z (OptiTrack Motive Y-up)",
}
"""What the axes of each named frame point to."""

_MATRICES = {
    "ned": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "enu": ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0)),
    "nwu": ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0)),
    "motive-yup": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)),
}


def rotation(frame: str) -> np.ndarray:
    """Matrix ``M`` (3, 3) with ``p_bundle = M p_frame`` (a fresh array)."""
    try:
        return np.array(_MATRICES[frame], dtype=float)
    except (KeyError, TypeError):
        raise ValueError(f"unknown frame {frame!r}; expected one of {', '.join(_MATRICES)}") from None


def frames() -> tuple[str, ...]:
    """Names of the frames this runtime converts."""
    return tuple(_MATRICES)


def position_to_bundle(frame: str, p) -> np.ndarray:
    """A position or velocity (..., 3) in ``frame`` -> the bundle frame (..., 3)."""
    return np.asarray(p, dtype=float) @ rotation(frame).T


def position_from_bundle(frame: str, p) -> np.ndarray:
    """A position or velocity (..., 3) in the bundle frame -> ``frame`` (..., 3)."""
    return np.asarray(p, dtype=float) @ rotation(frame)


def state_to_bundle(frame: str, p, p_dot) -> np.ndarray:
    """The governor's measured state ``x = [p; p_dot]`` (6,) from position and velocity in ``frame``."""
    M = rotation(frame)
    return np.concatenate([M @ np.asarray(p, dtype=float).reshape(3), M @ np.asarray(p_dot, dtype=float).reshape(3)])


__all__ = ["BUNDLE_FRAME", "AXES", "rotation", "frames", "position_to_bundle", "position_from_bundle",
           "state_to_bundle"]
