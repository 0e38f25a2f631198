"""The speed of a moving obstacle the governor can outrun: a derived bound (offline analysis).

The governor puts a moving cylinder (maximum speed ``s`` [m/s], position fixes at
most ``tau`` [s] apart) in force with its radius grown by ``s tau``
(:mod:`erg.updates`).  Between two applied fixes the obstacle stays inside the
grown disk and the static guarantee holds (``docs/governor.md``).  A fix is applied
only if the state satisfies it; it does so as long as the reference retreats at
least as fast as the obstacle approaches.  This module bounds that retreat speed
for the worst pursuit: the obstacle heads straight at the drone at speed ``s``
and the pilot's request pulls the reference back towards it (attraction ``a``,
1 = full).

Steady pursuit along a horizontal unit direction ``n`` on the linear model.  The
equilibrium position must move at ``s``, so the reference moves at ``u = s / g``
(``g``: smallest horizontal DC gain).  The state then lags its equilibrium by the
ramp error ``e = A^-1 E u n``, at the level ``V_ss = u^2 n^T E^T A^-T P A^-1 E n``,
whose extent along ``n`` is ``L = sqrt(q V_ss) = l u`` (``q = max_n n_x^T P^-1 n_x``).
With the reference at distance ``phi`` from the grown disk (its equilibrium at
``g phi``), the threshold is at least ``Gamma = (g phi)^2 / q`` and the governor moves
the reference at ``kappa (Gamma - V_ss) (w(phi) - a)``, ``w = (zeta - phi) / (zeta - delta)``
the repulsion weight.  Pursuit at speed ``s`` is sustainable, and every fix (a jump
of at most ``s tau``) admissible, when some ``phi`` in ``(0, zeta)`` gives

    kappa ((g phi)^2 / q - V_ss) (w(phi) - a) >= u    and    (g phi - s tau)^2 / q >= V_ss.

:func:`speed_bound` returns the largest such ``s`` (bisection); on the seed paper's
appendix model the first condition binds up to ``tau`` of about 1 s (0.111 m/s), the
second beyond (0.056 m/s at 5 s).  It is a steady-state
argument: it ignores the transient while the pursuit builds up (which the study
measures) and assumes the retreat is not blocked by another constraint (an obstacle
that pins the drone against a wall wins at any speed).
"""

from __future__ import annotations

import numpy as np


def pursuit_constants(bundle, P) -> dict:
    """``g``, ``q`` and ``l`` of the module docstring for a bundle and a cylinder certificate ``P`` (n, n)."""
    A = np.asarray(bundle.A, dtype=float)
    C = np.asarray(bundle.C, dtype=float)
    E = np.asarray(bundle.E, dtype=float)
    P = np.asarray(P, dtype=float)
    G = (C @ E)[:2, :2]
    g = float(np.min(np.linalg.eigvalsh(0.5 * (G + G.T))))
    q = float(np.max(np.linalg.eigvalsh(C[:2] @ np.linalg.solve(P, C[:2].T))))
    R = np.linalg.solve(A, E[:, :2])
    lag = float(np.max(np.linalg.eigvalsh(R.T @ P @ R)))
    return {"g": g, "q": q, "l": float(np.sqrt(q * lag))}


def sustainable(s, tau, consts, kappa, zeta, delta, attraction=1.0, grid=400) -> bool:
    """Whether pursuit at speed ``s`` [m/s] with fixes ``tau`` [s] apart meets both conditions for some ``phi``."""
    g, q, lag = consts["g"], consts["q"], consts["l"]
    u = s / g
    V = (lag * u) ** 2 / q
    phi = np.linspace(zeta / grid, zeta, grid, endpoint=False)
    w = (zeta - phi) / (zeta - delta)
    h = g * phi
    speed = kappa * (h * h / q - V) * (w - attraction)
    fix = (h - s * tau) >= 0.0
    jump = np.where(fix, (h - s * tau) ** 2 / q, -np.inf) >= V
    return bool(np.any((speed >= u) & jump))


def speed_bound(bundle, P, tau, attraction=1.0) -> float:
    """Largest obstacle speed [m/s] the governor outruns in steady pursuit (module docstring)."""
    consts = pursuit_constants(bundle, P)
    k, z, d = float(bundle.kappa), float(bundle.zeta), float(bundle.delta)
    lo, hi = 0.0, 10.0
    if not sustainable(1e-9, tau, consts, k, z, d, attraction):
        return 0.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if sustainable(mid, tau, consts, k, z, d, attraction):
            lo = mid
        else:
            hi = mid
    return lo
