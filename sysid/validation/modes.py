"""Poles and zeros per axis: which modes make up each axis's response, and that channel's zeros.

A mode (eigenvalue of A) belongs to axis ``j`` when it shows in the channel
position reference ``j`` -> position ``j``: its residue ``(C v)_j (w^T B)_j``
(``v``, ``w^T`` right and left eigenvectors) is not zero (at least ``tol`` of
the largest on that channel).  Its weight, the residue over ``|lambda|`` (its
share of the DC response, continuous time), says whether it is dominant.  The zeros of axis ``j`` are the invariant zeros of
the channel's minimal part (its modes only), so the other axes' modes do not
appear as spurious pole-zero pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg


@dataclass(frozen=True)
class AxisModes:
    """Poles and zeros of one axis channel (continuous [1/s] or discrete [-]) and its mode weights."""

    axis: str
    poles: np.ndarray
    zeros: np.ndarray
    weights: np.ndarray  # per pole, relative share of the channel's response (max 1)


def _weights(lam, R, continuous: bool):
    scale = np.abs(lam) if continuous else np.abs(1.0 - lam)
    scale = np.where(scale > 1e-12, scale, 1e-12)
    w = np.abs(R) / scale
    return w / w.max() if w.max() > 0 else w


def _zeros(lam, b, c, d) -> np.ndarray:
    """Invariant zeros of the diagonal (modal) SISO system (diag(lam), b, c, d)."""
    n = lam.size
    if n == 0:
        return np.zeros(0, complex)
    M = np.zeros((n + 1, n + 1), complex)
    M[:n, :n] = np.diag(lam)
    M[:n, n] = b
    M[n, :n] = c
    M[n, n] = d
    N = np.zeros_like(M)
    N[:n, :n] = np.eye(n)
    z = linalg.eigvals(M, N)
    z = z[np.isfinite(z)]
    return z[np.abs(z) < 1e8]


def axis_modes(A, B, C, D, axes, columns=None, *, continuous: bool = True, tol: float = 1e-8) -> list[AxisModes] | None:
    """Per axis, its poles, zeros and mode weights; None when A is not diagonalisable enough to tell.

    Parameters
    ----------
    A, B, C, D : ndarrays of one realisation;  axes : names of the outputs
    columns : list of int, the position-reference input of each axis (default 0..p-1)
    continuous : bool, the matrices are continuous time (weights by 1/|s|; else 1/|1 - z|)
    tol : float, smallest residue (relative to the channel's largest) of a mode that belongs to the
        axis: modes of the other axes of a decoupled model have none (round-off); a fast, weak mode in
        series with the axis (an actuator lag) has a small one and belongs
    """
    A, B, C, D = (np.asarray(M, float) for M in (A, B, C, D))
    columns = list(range(C.shape[0])) if columns is None else list(columns)
    lam, V = linalg.eig(A)
    if np.linalg.cond(V) > 1e10:
        return None
    W = np.linalg.solve(V, np.eye(A.shape[0]))  # rows: left eigenvectors
    CV, WB = C @ V, W @ B
    out = []
    for j, name in enumerate(axes):
        c = columns[j]
        R = CV[j] * WB[:, c]
        w = _weights(lam, R, continuous)
        keep = np.abs(R) >= tol * max(np.abs(R).max(), 1e-300)
        zeros = _zeros(lam[keep], WB[keep, c], CV[j, keep], D[j, c])
        out.append(AxisModes(name, lam[keep], zeros, w[keep]))
    return out


def dominant_span(modes: list[AxisModes], share: float = 0.05, continuous: bool = True) -> float:
    """Radius [1/s] around the origin (continuous) framing the modes that carry at least ``share`` of
    some axis's response; faster modes are left out of the view (and listed)."""
    r = [abs(p) for m in modes for p, w in zip(m.poles, m.weights) if w >= share]
    return max(r) if r else max((abs(p) for m in modes for p in m.poles), default=1.0)
