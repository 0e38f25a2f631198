"""Threshold values Gamma and Lyapunov values V of every geofence constraint.

For a reference ``v`` [m] the model's equilibrium is ``x_bar(v) = E v + e0``
(model state) and its position ``p_bar(v) = C x_bar(v) + offset[:3]`` [m].  Each
constraint ``i`` carries a Lyapunov matrix ``P_i`` (n, n) of the model, and

    V_i(x, v) = (x_model - x_bar(v))^T P_i (x_model - x_bar(v)),
    x_model   = S (x - offset),           x = [p; p_dot] measured.

``Gamma_i(v)`` is the largest level such that ``{V_i <= Gamma_i}`` lies inside
constraint ``i`` (with ``C @ S = [I3 0]``, the position of a model state is
``C x_model + offset[:3]``):

- wall ``c . p + d >= 0`` (eq. 9, normal normalised): with ``c_hat = c / ||c||``,
  ``d_hat = d / ||c||``, ``c_x = C^T c_hat``, ``s = c_hat . p_bar + d_hat``,
  ``Gamma = s |s| / (c_x^T P^-1 c_x)``: positive only for an equilibrium strictly
  inside (``s > 0``), and ``<= 0`` for one on or outside the wall.
- vertical cylinder (centre ``o`` (2,), radius ``r``), admissible outside: the
  tangent half-space through the boundary point closest to ``p_bar`` in the
  horizontal plane, ``p_tilde = o + r n``, ``n = (p_bar_xy - o) / ||p_bar_xy - o||``
  (outward unit normal), ``n_x = C^T [n; 0]``:
  ``Gamma = h |h| / (n_x^T P^-1 n_x)`` with ``h = n . (p_bar - p_tilde) =
  ||p_bar_xy - o|| - r``.  The half-space excludes the (convex) cylinder, so the
  level set avoids it.  (The seed paper's eqs. 11-12, as its code uses them, take
  the far-side point and overestimate Gamma.)

The side condition of the proof: a level set ``{V_i <= Gamma_i}`` lies inside
constraint ``i`` only when the equilibrium is strictly admissible (``s > 0``,
``h > 0``).  ``max(s, 0)^2`` would give ``Gamma = 0`` to an inadmissible
equilibrium, and a state sitting exactly at it (``V = 0``) would pass
``Gamma - V >= 0`` while outside.  Hence the signed square (``Gamma <= 0`` there),
and every user of the margins (:class:`erg.Governor`, :mod:`erg.updates`, the C
runtime) counts a constraint as satisfied only when ``Gamma_i - V_i > 0``
(strictly), which implies ``Gamma_i > 0``.

:class:`Margins` precomputes every per-constraint quantity at construction.
``Gamma`` depends on ``v`` only through the affine image ``z = affine(v)`` (wall
distances and cylinder offsets of ``p_bar(v)``): :meth:`Margins.gamma_affine`
evaluates it with a handful of numpy operations, :meth:`Margins.margins_along` with
the same operations on Python floats in one pass (faster for the small geofences of
flight, where numpy's per-call overhead dominates).  The scalar functions
:func:`wall_gamma`, :func:`cylinder_gamma` and :func:`lyapunov_value` state the same
equations one constraint at a time.
"""

from __future__ import annotations

import math

import numpy as np

_TINY = 1e-300
SCALAR_MAX = 32
"""Up to this many constraints, :meth:`Margins.margins_along` loops over Python floats (faster than
numpy's per-call overhead on tiny arrays); beyond it, it uses the vectorised :meth:`Margins.gamma_affine`."""


def wall_gamma(p_bar, c, d, P, C) -> float:
    """Gamma of one wall ``c . p + d >= 0`` at equilibrium position ``p_bar`` (eq. 9, corrected).

    Parameters
    ----------
    p_bar : array (3,), equilibrium position [m]
    c : array (3,), wall normal (any length, pointing into the admissible side)
    d : float, wall offset [m * ||c||]
    P : array (n, n), Lyapunov matrix of the constraint
    C : array (3, n), position output of the model state

    Returns
    -------
    float, threshold level (``<= 0`` when ``p_bar`` is not strictly admissible)
    """
    c = np.asarray(c, dtype=float)
    norm = np.linalg.norm(c)
    c_hat, d_hat = c / norm, float(d) / norm
    s = float(c_hat @ np.asarray(p_bar, dtype=float) + d_hat)
    c_x = np.asarray(C, dtype=float).T @ c_hat
    return s * abs(s) / float(c_x @ np.linalg.solve(P, c_x))


def cylinder_gamma(p_bar, center, radius, P, C) -> float:
    """Gamma of one vertical cylinder (admissible outside) at equilibrium position ``p_bar``.

    Parameters
    ----------
    p_bar : array (3,), equilibrium position [m]
    center : array (2,), horizontal centre [m]
    radius : float, [m]
    P : array (n, n), Lyapunov matrix of the constraint
    C : array (3, n), position output of the model state

    Returns
    -------
    float, threshold level (``<= 0`` when ``p_bar`` is on or inside the cylinder)
    """
    w = np.asarray(p_bar, dtype=float)[:2] - np.asarray(center, dtype=float)
    dist = float(np.hypot(w[0], w[1]))
    if dist == 0.0:
        return -0.0  # on the axis: no normal, and certainly not admissible
    n = np.array([w[0] / dist, w[1] / dist, 0.0])
    n_x = np.asarray(C, dtype=float).T @ n
    h = dist - float(radius)
    return h * abs(h) / float(n_x @ np.linalg.solve(P, n_x))


def lyapunov_value(x_model, x_bar, P) -> float:
    """``V = (x_model - x_bar)^T P (x_model - x_bar)`` (eq. 8)."""
    e = np.asarray(x_model, dtype=float) - np.asarray(x_bar, dtype=float)
    return float(e @ np.asarray(P, dtype=float) @ e)


class Margins:
    """Vectorised Gamma_i(v), V_i(x, v) and physical distances for a whole geofence.

    Constraint order: walls first, then cylinders (the bundle's certificate order).

    Parameters
    ----------
    C : array (3, n), position output of the model state
    E : array (n, 3), e0 : array (n,), equilibrium map ``x_bar(v) = E v + e0``
    offset : array (6,), measurement offset (``p = C x_model + offset[:3]``)
    walls : sequence of (c (3,), d) pairs, admissible ``c . p + d >= 0``
    cylinders : sequence of (center (2,), radius) pairs, admissible outside
    P : sequence of arrays (n, n), one Lyapunov matrix per constraint, walls first
    names : sequence of str, one per constraint

    Attributes
    ----------
    n_constraints, n_walls, n_cylinders : int
    names : tuple of str
    """

    def __init__(self, C, E, e0, offset, walls, cylinders, P, names=None):
        C = np.asarray(C, dtype=float)
        E = np.asarray(E, dtype=float)
        e0 = np.asarray(e0, dtype=float).reshape(-1)
        offset = np.asarray(offset, dtype=float).reshape(6)
        n = C.shape[1]
        walls, cylinders = list(walls), list(cylinders)
        self.n_walls, self.n_cylinders = len(walls), len(cylinders)
        m = self.n_walls + self.n_cylinders
        self.n_constraints = m
        P = np.array([np.asarray(p, dtype=float) for p in P]).reshape(m, n, n)
        if names is None:
            names = [f"wall{i}" for i in range(self.n_walls)] + [f"cylinder{i}" for i in range(self.n_cylinders)]
        self.names = tuple(str(s) for s in names)
        if len(self.names) != m:
            raise ValueError(f"Margins: {len(self.names)} names for {m} constraints")

        G = C @ E  # (3, 3): position of the equilibrium per unit reference
        g0 = C @ e0 + offset[:3]
        cpc = np.array([C @ np.linalg.inv(p) @ C.T for p in P]).reshape(m, 3, 3)

        c = np.array([np.asarray(w[0], dtype=float).reshape(3) for w in walls]).reshape(-1, 3)
        d = np.array([float(w[1]) for w in walls])
        norms = np.linalg.norm(c, axis=1)
        if np.any(norms <= 0):
            raise ValueError("Margins: a wall normal c is zero")
        c_hat = c / norms[:, None]
        d_hat = d / norms
        centers = np.array([np.asarray(cy[0], dtype=float).reshape(2) for cy in cylinders]).reshape(-1, 2)
        radii = np.array([float(cy[1]) for cy in cylinders])

        mw, mc = self.n_walls, self.n_cylinders
        self.c_hat, self.d_hat = c_hat, d_hat
        self.centers, self.radii = centers, radii
        self.G, self.g0 = G, g0
        self.E, self.e0 = E, e0
        self.P = P
        self._Pf = P.reshape(m, n * n).copy()
        # walls: s = c_hat . p_bar + d_hat, denominator c_hat^T (C P^-1 C^T) c_hat
        self.inv_q_wall = 1.0 / np.einsum("ki,kij,kj->k", c_hat, cpc[:mw], c_hat)
        # cylinders: horizontal block M of C P^-1 C^T; n^T M n = w^T M w / ||w||^2
        Mc = cpc[mw:, :2, :2]
        self.m00, self.m11 = Mc[:, 0, 0].copy(), Mc[:, 1, 1].copy()
        self.m01x2 = 2.0 * Mc[:, 0, 1]
        # One affine map v -> [s (mw); w_x (mc); w_y (mc)]
        H = np.vstack([c_hat @ G, np.repeat(G[:1], mc, axis=0), np.repeat(G[1:2], mc, axis=0)])
        h0 = np.concatenate([c_hat @ g0 + d_hat, g0[0] - centers[:, 0], g0[1] - centers[:, 1]])
        self._H, self._h0 = H, h0
        self._Hp = np.vstack([c_hat, np.repeat(np.eye(3)[:1], mc, 0), np.repeat(np.eye(3)[1:2], mc, 0)])
        self._hp = np.concatenate([d_hat, -centers[:, 0], -centers[:, 1]])
        self._wall_list = self.inv_q_wall.tolist()
        self._cyl_list = list(zip(radii.tolist(), self.m00.tolist(), self.m11.tolist(), self.m01x2.tolist()))

    def equilibrium_position(self, v) -> np.ndarray:
        """``p_bar(v) = C x_bar(v) + offset[:3]`` (3,) [m]."""
        return self.G @ np.asarray(v, dtype=float) + self.g0

    def gamma(self, v) -> np.ndarray:
        """Thresholds ``Gamma_i(v)`` (m,) of every constraint for reference ``v`` (3,) [m]."""
        return self.gamma_affine(self._H @ v + self._h0)

    def affine(self, v) -> np.ndarray:
        """The affine image ``z = [s (walls); w_x (cylinders); w_y (cylinders)]`` of ``v`` (3,).

        ``s`` is the signed distance of ``p_bar(v)`` to each wall [m], ``w`` the
        horizontal offset of ``p_bar(v)`` from each cylinder axis [m];
        :meth:`gamma_affine` maps it to ``Gamma``.
        """
        return self._H @ v + self._h0

    def gamma_affine(self, z) -> np.ndarray:
        """``Gamma_i`` (m,) from ``z = affine(v)`` (see :meth:`affine`)."""
        mw, mc = self.n_walls, self.n_cylinders
        if not mc:
            return z * np.abs(z) * self.inv_q_wall
        q = z[mw:]
        qq = q * q
        sx, sy = qq[:mc], qq[mc:]
        d2 = sx + sy
        h = np.sqrt(d2) - self.radii
        wmw = self.m00 * sx + self.m11 * sy + self.m01x2 * (q[:mc] * q[mc:])
        gc = (h * np.abs(h)) * d2 / np.maximum(wmw, _TINY)
        if not mw:
            return gc
        s = z[:mw]
        return np.concatenate((s * np.abs(s) * self.inv_q_wall, gc))

    def margins_along(self, z, dz, t, V) -> tuple:
        """``Gamma_i`` at ``affine = z + t dz`` and ``Gamma_i - V_i``, both as lists.

        ``z``, ``dz`` : lists (of :meth:`affine` at ``v`` and of its change per unit step along
        a direction), ``t`` : float, ``V`` : list (m,) of ``V_i``.  The operations of
        :meth:`gamma_affine`, in the same order, on Python floats (IEEE doubles: the same
        values), one pass over the constraints; vectorised beyond ``SCALAR_MAX`` constraints.
        """
        if self.n_constraints > SCALAR_MAX:
            g = self.gamma_affine(np.array(z, dtype=float) + t * np.array(dz, dtype=float))
            return g.tolist(), (g - np.array(V, dtype=float)).tolist()
        mw, mc = self.n_walls, self.n_cylinders
        gam, mar = [], []
        for a, b, q, Vi in zip(z, dz, self._wall_list, V):
            s = a + t * b
            gi = s * abs(s) * q  # signed: <= 0 unless the equilibrium is strictly inside; NaN stays NaN
            gam.append(gi)
            mar.append(gi - Vi)
        sqrt, tiny = math.sqrt, _TINY
        for ax, bx, ay, by, (r, a, b, c), Vi in zip(z[mw : mw + mc], dz[mw : mw + mc], z[mw + mc :],
                                                   dz[mw + mc :], self._cyl_list, V[mw:]):
            wx, wy = ax + t * bx, ay + t * by
            sx, sy = wx * wx, wy * wy
            d2 = sx + sy
            h = sqrt(d2) - r
            wmw = a * sx + b * sy + c * (wx * wy)
            gi = (h * abs(h)) * d2 / (wmw if wmw > tiny else tiny)
            gam.append(gi)
            mar.append(gi - Vi)
        return gam, mar

    def lyapunov(self, x_model, v) -> np.ndarray:
        """``V_i(x, v)`` (m,) for model state ``x_model`` (n,) and reference ``v`` (3,)."""
        e = x_model - self.e0 - self.E @ v
        return self._Pf @ (e[:, None] * e).ravel()

    def lyapunov_centered(self, x_rel, v) -> np.ndarray:
        """``V_i`` (m,) from ``x_rel = x_model - e0`` (n,) (saves one subtraction per call)."""
        e = x_rel - self.E @ v
        return self._Pf @ (e[:, None] * e).ravel()

    def distance(self, p) -> np.ndarray:
        """Signed distance (m,) [m] of position ``p`` (3,) to each constraint (negative = violated)."""
        mw, mc = self.n_walls, self.n_cylinders
        z = self._Hp @ np.asarray(p, dtype=float) + self._hp
        return np.concatenate([z[:mw], np.hypot(z[mw : mw + mc], z[mw + mc :]) - self.radii])

    def distance_many(self, p) -> np.ndarray:
        """Signed distances (k, m) [m] of positions ``p`` (k, 3)."""
        mw, mc = self.n_walls, self.n_cylinders
        z = np.asarray(p, dtype=float) @ self._Hp.T + self._hp
        return np.concatenate([z[:, :mw], np.hypot(z[:, mw : mw + mc], z[:, mw + mc :]) - self.radii], axis=1)

    @classmethod
    def from_bundle(cls, bundle) -> "Margins":
        """Build from an :class:`erg.bundle.Bundle` (certificates: walls first, then cylinders)."""
        walls = [(w.c, w.d) for w in bundle.walls]
        cyls = [(c.center, c.radius) for c in bundle.cylinders]
        names = [w.name for w in bundle.walls] + [c.name for c in bundle.cylinders]
        if len(bundle.certificates) != len(names):
            raise ValueError(
                f"bundle has {len(bundle.certificates)} certificates for {len(names)} constraints"
            )
        return cls(
            bundle.C, bundle.E, bundle.e0, bundle.offset, walls, cyls,
            [cert.P for cert in bundle.certificates], names,
        )
