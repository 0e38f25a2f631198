"""Coordinate frames and the named transforms into the paper's convention.

The pipeline works in the seed paper's frame: right-handed, z pointing DOWN
(gravity +z), i.e. north-east-down (``ned``).  Sources use other conventions:

``enu``        ROS REP-103 world frame (east, north, up)
``nwu``        north, west, up
``motive-yup`` OptiTrack Motive default (x, y up, z), right-handed
``ned``        the paper's frame itself (identity)

Each transform is a proper rotation ``M`` (det +1): ``p_paper = M p_src`` and,
for the body-to-world attitude, ``R_paper = M R_src M^T``.
"""

from __future__ import annotations

import numpy as np

FRAMES: dict[str, np.ndarray] = {
    "ned": np.eye(3),
    "enu": np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),
    "nwu": np.diag([1.0, -1.0, -1.0]),
    "motive-yup": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
}


def rotation(frame: str) -> np.ndarray:
    """Matrix ``M`` (3, 3) mapping a vector in ``frame`` into the paper frame."""
    try:
        return FRAMES[frame]
    except KeyError:
        raise ValueError(f"unknown frame {frame!r}; expected one of {', '.join(FRAMES)}") from None


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _matrix_to_quat(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    flat = R.reshape(-1, 3, 3)
    q = Rotation.from_matrix(flat).as_quat()  # x, y, z, w
    q = np.where(q[:, 3:4] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def position_to_paper(frame: str, p: np.ndarray) -> np.ndarray:
    """Positions ``p`` (n, 3) in ``frame`` -> paper frame (n, 3)."""
    return np.asarray(p, dtype=float) @ rotation(frame).T


def position_from_paper(frame: str, p: np.ndarray) -> np.ndarray:
    """Positions ``p`` (n, 3) in the paper frame -> ``frame`` (n, 3)."""
    return np.asarray(p, dtype=float) @ rotation(frame)


def quaternion_to_paper(frame: str, q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``q`` (n, 4) [x, y, z, w] in ``frame`` -> paper frame.

    Rows holding NaN (missing frames) stay NaN.
    """
    return _conjugate(rotation(frame), q)


def quaternion_from_paper(frame: str, q: np.ndarray) -> np.ndarray:
    """Inverse of :func:`quaternion_to_paper`."""
    return _conjugate(rotation(frame).T, q)


def _conjugate(M: np.ndarray, q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    out = np.full_like(q, np.nan)
    ok = np.all(np.isfinite(q), axis=-1)
    if np.any(ok):
        qn = q[ok] / np.linalg.norm(q[ok], axis=-1, keepdims=True)
        R = M @ _quat_to_matrix(qn) @ M.T
        out[ok] = _matrix_to_quat(R)
    return out
