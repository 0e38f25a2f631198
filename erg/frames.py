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

One call for flight code: :func:`to_bundle` (``x = to_bundle("enu", p, p_dot, bundle=b)``)
checks that the bundle states the frame this module converts into (``bundle.frame``, the
``frame`` section of bundle.json, schema 1.2) and returns ``[p; p_dot]`` in it;
:func:`from_bundle` turns the governor's reference back.

The bundle's ``frame`` section (built by :func:`bundle_frame`, checked by
:func:`check_bundle_frame`)::

    {"name": "ned", "axes": {"x": "north", "y": "east", "z": "down"}, "paper_frame": true,
     "convention": "...", "rule": "p_bundle = M p_source; p_dot_bundle = M p_dot_source",
     "sources": [{"frame": "enu", "matrix": M (3, 3), "datasets": [ids], "geofence": bool}],
     "unrecorded_datasets": [ids]}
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


NED_AXES = {"x": "north", "y": "east", "z": "down"}
"""The bundle frame's axes, as bundle.json states them."""

CONVENTION = ("the seed paper's frame: right-handed, x north (the arena's forward axis), y east, "
              "z down (gravity +z, altitude negative)")
RULE = "p_bundle = M p_source; p_dot_bundle = M p_dot_source"


def bundle_frame(datasets=(), geofence: str | None = None, unrecorded=()) -> dict:
    """The ``frame`` section of a bundle.

    Parameters
    ----------
    datasets : iterable of (dataset id, source frame name), the frames ingest converted from
    geofence : str or None, the frame the geofence file declared (None: written in ``ned``)
    unrecorded : iterable of dataset ids whose source frame is not known
    """
    by_frame: dict = {}
    for ident, name in datasets:
        rotation(name)
        by_frame.setdefault(name, {"datasets": [], "geofence": False})["datasets"].append(str(ident))
    if geofence is not None:
        rotation(geofence)
        by_frame.setdefault(geofence, {"datasets": [], "geofence": False})["geofence"] = True
    sources = [{"frame": name, "matrix": rotation(name).tolist(), "datasets": sorted(set(e["datasets"])),
                "geofence": e["geofence"]} for name, e in sorted(by_frame.items())]
    return {"name": BUNDLE_FRAME, "axes": dict(NED_AXES), "paper_frame": True, "convention": CONVENTION,
            "rule": RULE, "sources": sources, "unrecorded_datasets": sorted(set(map(str, unrecorded)))}


def check_bundle_frame(section) -> str:
    """Why a bundle's ``frame`` section is not one this runtime converts into ('' when it is)."""
    if not isinstance(section, dict):
        return "frame must be an object"
    if section.get("name") != BUNDLE_FRAME or section.get("axes") != NED_AXES:
        return (f"frame is {section.get('name')!r} with axes {section.get('axes')!r}; this runtime works in "
                f"{BUNDLE_FRAME!r} ({AXES[BUNDLE_FRAME]}) only")
    sources = section.get("sources")
    if not isinstance(sources, list):
        return "frame.sources must be a list"
    for i, src in enumerate(sources):
        name = src.get("frame") if isinstance(src, dict) else None
        if name not in _MATRICES:
            return f"frame.sources[{i}].frame {name!r} is not one of {', '.join(_MATRICES)}"
        try:
            M = np.array(src.get("matrix"), dtype=float)
        except (TypeError, ValueError):
            return f"frame.sources[{i}].matrix is not a numeric 3x3 array"
        if M.shape != (3, 3) or not np.array_equal(M, rotation(name)):
            return f"frame.sources[{i}].matrix is not the rotation of {name!r} ({_MATRICES[name]})"
    return ""


def _bundle_frame_name(bundle) -> str:
    section = getattr(bundle, "frame", None)
    name = section.get("name") if isinstance(section, dict) else None
    if name != BUNDLE_FRAME:
        raise ValueError(f"the bundle's frame is {name!r}; erg.frames converts into {BUNDLE_FRAME!r} only")
    return name


def to_bundle(frame: str, p, p_dot=None, *, bundle=None) -> np.ndarray:
    """Position (and velocity) in ``frame`` -> the bundle frame: ``[p; p_dot]`` (6,), or p (3,) alone.

    Parameters
    ----------
    frame : str, the source frame (``enu``, ``nwu``, ``motive-yup``, ``ned``)
    p : array (3,) [m]
    p_dot : array (3,) [m/s] or None
    bundle : erg.bundle.Bundle or None; if given, its stated frame must be the one converted into
    """
    if bundle is not None:
        _bundle_frame_name(bundle)
    M = rotation(frame)
    p = M @ np.asarray(p, dtype=float).reshape(3)
    if p_dot is None:
        return p
    return np.concatenate([p, M @ np.asarray(p_dot, dtype=float).reshape(3)])


def from_bundle(frame: str, v, *, bundle=None) -> np.ndarray:
    """A position (or velocity) (3,) in the bundle frame -> ``frame`` (e.g. the setpoint to publish)."""
    if bundle is not None:
        _bundle_frame_name(bundle)
    return rotation(frame).T @ np.asarray(v, dtype=float).reshape(3)


__all__ = ["NED_AXES", "bundle_frame", "check_bundle_frame", "to_bundle", "from_bundle", "BUNDLE_FRAME", "AXES", "rotation", "frames", "position_to_bundle", "position_from_bundle",
           "state_to_bundle"]
