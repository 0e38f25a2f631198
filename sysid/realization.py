"""Realisations of a linear model: sampling, basis changes, constraints, stability.

Everything here is a pure function of matrices.  Conventions: discrete models
``x[k+1] = A x[k] + B u[k]``, ``y[k] = C x[k] + D u[k]``; continuous models
``x' = A x + B u``, ``y = C x + D u``; ``dt`` is the sample period [s].
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from .errors import IdentificationError


def c2d_zoh(A, B, dt):
    """Zero-order-hold discretisation.

    Parameters
    ----------
    A : ndarray (n, n), continuous state matrix [1/s]
    B : ndarray (n, m), continuous input matrix
    dt : float, sample period [s]

    Returns
    -------
    Ad : ndarray (n, n), Bd : ndarray (n, m)
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = sla.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def d2c_zoh(Ad, Bd, dt, *, source="model"):
    """Exact inverse of zero-order hold via the logarithm of the augmented matrix.

    ``logm([[Ad, Bd], [0, I]]) / dt = [[A, B], [0, 0]]``.  A discrete eigenvalue
    on the closed negative real axis (or at 0) has no real logarithm: the model
    cannot come from sampling any real continuous system and is refused.

    Parameters
    ----------
    Ad : ndarray (n, n), Bd : ndarray (n, m), dt : float [s]
    source : str, named in the error message

    Returns
    -------
    A : ndarray (n, n) [1/s], B : ndarray (n, m)

    Raises
    ------
    IdentificationError
        When an eigenvalue of ``Ad`` is real and <= 0 (no real logarithm).
    """
    Ad = np.asarray(Ad, float)
    Bd = np.asarray(Bd, float)
    n, m = Bd.shape
    lam = np.linalg.eigvals(Ad)
    bad = [z for z in lam if abs(z.imag) <= 1e-9 * max(1.0, abs(z)) and z.real <= 0]
    if bad:
        raise IdentificationError(
            source,
            f"discrete eigenvalue {bad[0].real:.6g} has no real logarithm "
            "(on the negative real axis or zero): no continuous model samples to it by zero-order hold",
        )
    M = np.eye(n + m)
    M[:n, :n] = Ad
    M[:n, n:] = Bd
    L = sla.logm(M)
    if np.iscomplexobj(L):
        if np.max(np.abs(L.imag)) > 1e-8 * max(1.0, np.max(np.abs(L.real))):
            raise IdentificationError(source, "matrix logarithm of the sampled model is not real")
        L = L.real
    L = L / dt
    return L[:n, :n], L[:n, n:]
