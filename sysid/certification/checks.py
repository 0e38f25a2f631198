"""The independent checks of a certificate (numpy/scipy eigenvalues, never the SDP solver's word).

- ``lyapunov_max_eig = max eig(A^T P + P A) <= tolerance``;
- ``cover_min_eig = min eig(P - G^T G) >= -tolerance`` (``G``: :func:`cover_for`);
- ``P_min_eig > 0`` (and a Cholesky factorisation succeeds);
- ``symmetry_error = max |P - P^T| <= tolerance``;

``tolerance = rtol * max(1, max eig(P))`` (see :mod:`sysid.certification.certificates`).  Below the
certificates file, the families and the robust certificates, which all check with these.
"""

from __future__ import annotations

import numpy as np

from sysid.certification.geofence import Cylinder, Wall
from sysid.certification.lyapunov import cylinder_cover, wall_cover
from sysid.errors import InfeasibleSynthesis

DEFAULT_RTOL = 1e-7


def cover_for(C: np.ndarray, constraint) -> np.ndarray:
    """Cover matrix G of a :class:`Wall` (1, n) or :class:`Cylinder` (2, n)."""
    if isinstance(constraint, Wall):
        return wall_cover(C, constraint.c)
    if isinstance(constraint, Cylinder):
        return cylinder_cover(C)
    raise TypeError(f"not a constraint: {constraint!r}")


def check_values(A: np.ndarray, P: np.ndarray, G: np.ndarray, rtol: float = DEFAULT_RTOL) -> dict:
    """Check values of P for cover matrix G (no exception).

    Parameters
    ----------
    A : ndarray (n, n); P : ndarray (n, n); G : ndarray (k, n)

    Returns
    -------
    dict with lyapunov_max_eig, cover_min_eig, P_min_eig, symmetry_error, tolerance (floats)
    """
    from scipy.linalg import eigvalsh

    A = np.asarray(A, dtype=float)
    P = np.asarray(P, dtype=float)
    G = np.atleast_2d(np.asarray(G, dtype=float))
    Ps = 0.5 * (P + P.T)
    L = A.T @ Ps + Ps @ A
    eig_p = eigvalsh(Ps)
    return {
        "lyapunov_max_eig": float(np.max(eigvalsh(0.5 * (L + L.T)))),
        "cover_min_eig": float(np.min(eigvalsh(Ps - G.T @ G))),
        "P_min_eig": float(np.min(eig_p)),
        "symmetry_error": float(np.max(np.abs(P - P.T))),
        "tolerance": float(rtol * max(1.0, float(np.max(eig_p)))),
    }


def check_certificate(A, P, G, name: str = "constraint", rtol: float = DEFAULT_RTOL) -> dict:
    """Check values of P, raising :class:`InfeasibleSynthesis` if any check fails."""
    checks = check_values(A, P, G, rtol)
    failures = check_failures(checks)
    if not failures:
        try:
            np.linalg.cholesky(0.5 * (np.asarray(P) + np.asarray(P).T))
        except np.linalg.LinAlgError:
            failures.append("Cholesky factorisation of P failed")
    if failures:
        raise InfeasibleSynthesis(f"certificate '{name}' fails its check: " + "; ".join(failures))
    return checks


def check_failures(checks: dict) -> list[str]:
    """What fails in a certificate's check values (see :func:`check_values`); empty when it passes.

    Missing or non-numeric values fail.
    """
    try:
        tol = float(checks["tolerance"])
        values = {k: float(checks[k]) for k in ("lyapunov_max_eig", "cover_min_eig", "P_min_eig", "symmetry_error")}
    except (KeyError, TypeError, ValueError):
        return ["check values missing or not numbers"]
    checks = values
    failures = []
    if not checks["lyapunov_max_eig"] <= tol:
        failures.append(f"max eig(A^T P + P A) = {checks['lyapunov_max_eig']:.3g} > {tol:.3g}")
    if not checks["cover_min_eig"] >= -tol:
        failures.append(f"min eig(P - G^T G) = {checks['cover_min_eig']:.3g} < -{tol:.3g}")
    if not checks["P_min_eig"] > 0:
        failures.append(f"P not positive definite (min eig {checks['P_min_eig']:.3g})")
    if not checks["symmetry_error"] <= tol:
        failures.append(f"P not symmetric (max |P - P^T| = {checks['symmetry_error']:.3g})")
    return failures
