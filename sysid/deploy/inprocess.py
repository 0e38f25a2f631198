"""In-process certified bundles: an :class:`erg.bundle.Bundle` from a continuous model and a geofence.

For tests, studies and scenarios that need a bundle without the file pipeline
(``sysid synthesize`` + ``sysid bundle``).  Certificates are Lyapunov matrices from
the closed-form ``lyapunov`` objective of :mod:`sysid.certification.lyapunov` (``A^T P0 + P0 A = -I``,
scaled to cover each constraint), not its SDPs: valid, cheaper, more conservative.
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import scipy.linalg

from erg.bundle import Bundle, Certificate, Cylinder, Wall

PAPER_ERG = {"kappa": 2.0, "eta": 0.05, "zeta": 0.5, "delta": 0.4}
"""ERG parameters of the paper's experiments (eta is not given there; 5 cm)."""

PAPER_WALL = Wall("wall", np.array([1.0, 1.0, 0.0]), 1.0)
PAPER_CYLINDER = Cylinder("pipe", np.array([-0.6, 0.6]), 0.045)


def lyapunov_certificate(A, C, normals) -> np.ndarray:
    """``P = s P0`` with ``A^T P0 + P0 A = -I`` and the smallest ``s`` with ``P >= g g^T`` for every ``g``.

    Parameters
    ----------
    A : array (n, n), Hurwitz
    C : array (3, n), position output
    normals : array (k, 3), position-space directions to cover (unit vectors);
        a wall has its unit normal, a vertical cylinder the horizontal axes
        (covering both covers every horizontal unit normal, as ``P >= C_xy^T C_xy``)

    Returns
    -------
    P : ndarray (n, n)
    """
    from sysid.certification.lyapunov import SynthesisOptions, synthesize

    G = np.asarray(normals, dtype=float).reshape(-1, 3) @ np.asarray(C, dtype=float)  # (k, n)
    return synthesize(np.asarray(A, dtype=float), G, SynthesisOptions(objective="lyapunov"))


def certified_bundle(A, B, C, D, walls=(PAPER_WALL,), cylinders=(), *, P=None, dt=1.0 / 120.0,
                     erg=None, estimator=None) -> Bundle:
    """An in-process :class:`erg.bundle.Bundle` for a continuous model and a geofence.

    State map ``S = I``, ``offset = 0``, equilibrium ``x_bar(v) = -A^-1 B v``.

    Parameters
    ----------
    A, B, C, D : arrays (n, n), (n, 3), (3, n), (3, 3), continuous model with
        ``C = [I3 0]`` on a state ``[p; ~p_dot]``
    walls, cylinders : sequences of :class:`erg.bundle.Wall` / :class:`erg.bundle.Cylinder`
    P : sequence of (n, n) or None, certificates (walls first); default
        :func:`lyapunov_certificate` per constraint
    dt : float, discretisation period [s]
    erg : dict with kappa, eta, zeta, delta (default :data:`PAPER_ERG`)
    estimator : dict, KF settings (default the paper's R = 1e-6, Q = 0.01 at 120 Hz)

    Returns
    -------
    Bundle
    """
    A, B, C, D = (np.asarray(M, dtype=float) for M in (A, B, C, D))
    n = A.shape[0]
    walls, cylinders = tuple(walls), tuple(cylinders)
    if P is None:
        P = [lyapunov_certificate(A, C, np.asarray(w.c, float) / np.linalg.norm(w.c)) for w in walls]
        P += [lyapunov_certificate(A, C, np.eye(3)[:2]) for _ in cylinders]
    P = [np.asarray(p, dtype=float) for p in P]
    certs = tuple(
        Certificate(c.name, kind, p, {"source": "sysid.closedloop.governed.certified_bundle"})
        for c, kind, p in zip(list(walls) + list(cylinders),
                              ["wall"] * len(walls) + ["cylinder"] * len(cylinders), P)
    )
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((3, n + 3))]]) * dt)
    erg = dict(PAPER_ERG if erg is None else erg)
    estimator = estimator or {"kind": "constant-velocity-kf", "rate_hz": 120.0,
                              "R": (1e-6 * np.eye(3)).tolist(), "Q": (0.01 * np.eye(3)).tolist()}
    digest = hashlib.sha256(np.concatenate([A.ravel(), B.ravel()] + [p.ravel() for p in P]).tobytes())
    return Bundle(
        schema_version="1.0.0", bundle_id=digest.hexdigest(), A=A, B=B, C=C, D=D, dt=float(dt),
        Ad=M[:n, :n], Bd=M[:n, n:], S=np.eye(n, 6) if n == 6 else _state_map(n), offset=np.zeros(6),
        E=-np.linalg.solve(A, B), e0=np.zeros(n), walls=walls, cylinders=cylinders,
        certificates=certs, kappa=float(erg["kappa"]), eta=float(erg["eta"]),
        zeta=float(erg["zeta"]), delta=float(erg["delta"]), estimator=estimator, raw={},
    )


def with_geofence(bundle: Bundle, walls=(), cylinders=(), P=None) -> Bundle:
    """The same model and ERG parameters with another geofence (Lyapunov certificates by default).

    Works for any model order and state map (``P`` acts on the bundle's model state).
    """
    A, C = np.asarray(bundle.A, dtype=float), np.asarray(bundle.C, dtype=float)
    walls, cylinders = tuple(walls), tuple(cylinders)
    if P is None:
        P = [lyapunov_certificate(A, C, np.asarray(w.c, float) / np.linalg.norm(w.c)) for w in walls]
        P += [lyapunov_certificate(A, C, np.eye(3)[:2]) for _ in cylinders]
    kinds = ["wall"] * len(walls) + ["cylinder"] * len(cylinders)
    certs = tuple(Certificate(c.name, k, np.asarray(p, dtype=float), {"source": "sysid.closedloop.governed.with_geofence"})
                  for c, k, p in zip(list(walls) + list(cylinders), kinds, P))
    return dataclasses.replace(bundle, walls=walls, cylinders=cylinders, certificates=certs)


def _state_map(n: int) -> np.ndarray:
    raise ValueError(f"certified_bundle needs a 6-state [p; p_dot] model, got n = {n}")
