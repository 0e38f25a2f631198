"""Coordinate frames and the named transforms into the paper's convention.

The pipeline works in the seed paper's frame: right-handed, z pointing DOWN
(gravity +z), i.e. north-east-down (``ned``).  Sources use other conventions:

``enu``        ROS REP-103 world frame (east, north, up)
``nwu``        north, west, up
``motive-yup`` OptiTrack Motive default (x, y up, z), right-handed
``ned``        the paper's frame itself (identity)

Each transform is a proper rotation ``M`` (det +1): ``p_paper = M p_src`` and,
for the body-to-world attitude, ``R_paper = M R_src M^T``.  There is no
translation, so reference velocities and accelerations rotate exactly like
positions (:func:`position_to_paper`).  A position-only stream has no attitude:
its all-NaN quaternions stay NaN without any rotation work.
"""

from __future__ import annotations

import numpy as np

FRAMES: dict[str, np.ndarray] = {
    "ned": np.eye(3),
    "enu": np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]),
    "nwu": np.diag([1.0, -1.0, -1.0]),
    "motive-yup": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
}


_BLOCK = 1 << 15
"""Rows rotated per block by :func:`_conjugate` (bounds its temporaries)."""


def rotation(frame: str) -> np.ndarray:
    """Matrix ``M`` (3, 3) mapping a vector in ``frame`` into the paper frame."""
    try:
        return FRAMES[frame]
    except KeyError:
        raise ValueError(f"unknown frame {frame!r}; expected one of {', '.join(FRAMES)}") from None


def _matrix_quaternion(M: np.ndarray) -> np.ndarray:
    """Unit quaternion [x, y, z, w] of the proper rotation ``M`` (3, 3)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(M).as_quat()


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions (..., 4) [x, y, z, w]."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def canonical(q: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) with ``w >= 0`` (the same rotations)."""
    q = np.asarray(q, dtype=float)
    return np.where(q[..., 3:4] < 0, -q, q)


def position_to_paper(frame: str, p: np.ndarray) -> np.ndarray:
    """Positions ``p`` (n, 3) in ``frame`` -> paper frame (n, 3).

    Records are rotated column by column with the matrix's non-zero entries (the
    named frames are signed permutations: copies and sign changes), not by BLAS (a
    large product wakes every BLAS thread, slow on a loaded machine); a NaN stays in
    the columns it feeds.
    """
    p = np.asarray(p, dtype=float)
    M = rotation(frame)
    if p.ndim != 2:
        return p @ M.T
    out = np.empty(p.shape, order="F")  # columns contiguous: written, and read downstream, as such
    columns = [p[:, j] for j in range(3)]
    for i in range(3):
        out[:, i] = _combine(M[i], columns)
    return out


def _combine(weights, columns) -> np.ndarray:
    """``sum_j weights[j] * columns[j]`` over the non-zero weights only, in index order (a new
    array): a matrix row applied to columns without BLAS, exactly a copy or a sign change for
    a row of a signed permutation."""
    terms = [(float(w), col) for w, col in zip(weights, columns) if w != 0.0]
    (w, col), *rest = terms
    out = col * w
    for w, col in rest:
        out += col * w
    return out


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
    """Quaternions of ``M R(q) M^T`` (w >= 0), NaN rows kept: q' = q_M q q_M^* / |q|.

    The conjugation is linear in ``q``: one (4, 4) matrix, applied column by column
    (only its non-zero entries: the named frames are signed permutations), so every
    row gets the same arithmetic whatever the block size (bit for bit).
    """
    q = np.asarray(q, dtype=float)
    shape = q.shape
    q = q.reshape(-1, 4) if q.ndim != 2 else q
    ok = np.isfinite(q).all(axis=1)
    everywhere = bool(ok.all())
    out = np.empty(q.shape, order="F") if everywhere else np.full(q.shape, np.nan, order="F")  # columns contiguous
    if everywhere or ok.any():  # position-only streams (all NaN) skip the rotation entirely
        qm = _matrix_quaternion(M)
        # row i: the image of the i-th basis quaternion; entries within 1e-12 of an integer are
        # that integer (products of sqrt(1/2) round: the named frames give exactly 0 and +-1)
        T = quat_multiply(quat_multiply(qm, np.eye(4)), qm * np.array([-1.0, -1.0, -1.0, 1.0]))
        T = np.where(np.abs(T - np.round(T)) < 1e-12, np.round(T), T)
        rows = None if everywhere else np.flatnonzero(ok)
        n = q.shape[0] if everywhere else rows.size
        for a in range(0, n, _BLOCK):
            pick = slice(a, a + _BLOCK) if everywhere else rows[a : a + _BLOCK]
            c = q[pick].T  # (4, b)
            scale = 1.0 / np.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2] + c[3] * c[3])
            cols = [_combine(T[:, j], c) * scale for j in range(4)]
            sign = np.where(cols[3] < 0, -1.0, 1.0)  # canonical: w >= 0
            block = np.empty((c.shape[1], 4))
            for j in range(4):
                np.multiply(cols[j], sign, out=block[:, j])
            out[pick] = block
    return out.reshape(shape)
