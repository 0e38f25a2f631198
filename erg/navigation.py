"""The navigation field rho(p_des, v): attraction (eq. 14) plus repulsion (eqs. 16-17).

All terms are evaluated at the applied reference ``v`` [m] (not at the measured
position: ERG theory, and the authors' code, use ``v``).  With ``zeta > delta > 0``:

- attraction (14): ``rho_a = (p_des - v) / max(||p_des - v||, eta)``;
- wall repulsion (16), normal normalised, ``s = c_hat . v + d_hat`` [m]:
  ``max((zeta - s) / (zeta - delta), 0) c_hat``;
- cylinder repulsion (17) with the distance corrected to
  ``phi = sqrt((v_x - x_o)^2 + (v_y - y_o)^2)`` (the printed minus sign is a typo):
  ``max((zeta - phi + r) / (zeta - delta), 0) [(v_x - x_o) / phi, (v_y - y_o) / phi, 0]``;
- optional circulation (not in the paper): for each cylinder, the tangential unit
  vector ``t`` (the radial one turned by 90 degrees in the horizontal plane, signed
  towards the side of ``p_des``, ties counter-clockwise) times
  ``circulation * w * max(-n . rho_a, 0)``, where ``w`` is the repulsion weight above.
  It acts only while the attraction pushes into the obstacle, so a request straight
  behind an obstacle is not a dead end.

Each repulsion has magnitude 1 at distance ``delta`` and 0 beyond ``zeta``, so the
attraction (magnitude <= 1) cannot push ``v`` closer than ``delta`` to an isolated
constraint: the field's rest point for an inadmissible request lies at distance
``delta`` from the constraint.
"""

from __future__ import annotations

import math

import numpy as np

SCALAR_MAX = 32
"""Up to this many walls + cylinders, :meth:`NavigationField.components_list` loops over Python floats."""


def attraction(v, p_des, eta: float) -> np.ndarray:
    """Eq. (14): ``(p_des - v) / max(||p_des - v||, eta)`` (3,)."""
    diff = np.asarray(p_des, dtype=float) - np.asarray(v, dtype=float)
    return diff / max(float(np.sqrt(diff @ diff)), float(eta))


def wall_repulsion(v, c, d, zeta: float, delta: float) -> np.ndarray:
    """Eq. (16) of one wall ``c . p + d >= 0`` at ``v`` (3,): normal normalised, distance in metres."""
    c = np.asarray(c, dtype=float)
    norm = float(np.linalg.norm(c))
    s = float(c @ np.asarray(v, dtype=float) + d) / norm
    return max((zeta - s) / (zeta - delta), 0.0) * c / norm


def cylinder_repulsion(v, center, radius: float, zeta: float, delta: float) -> np.ndarray:
    """Eq. (17) of one vertical cylinder at ``v`` (3,), with ``phi = sqrt(dx^2 + dy^2)`` (corrected sign)."""
    dx = float(v[0]) - float(center[0])
    dy = float(v[1]) - float(center[1])
    phi = math.sqrt(dx * dx + dy * dy)
    if phi == 0.0:
        return np.zeros(3)
    w = max((zeta - phi + radius) / (zeta - delta), 0.0)
    return np.array([w * dx / phi, w * dy / phi, 0.0])


class NavigationField:
    """Attraction plus repulsion for a fixed geofence, precomputed.

    Parameters
    ----------
    c_hat : array (k_w, 3), unit wall normals; d_hat : array (k_w,), offsets [m]
    centers : array (k_c, 2), radii : array (k_c,), cylinders [m]
    eta : float, smoothing of the attraction [m], > 0
    zeta, delta : float, influence and safety distances of the repulsion [m],
        ``zeta > delta >= 0``
    circulation : float, gain of the tangential term around cylinders (0 = off)
    """

    def __init__(self, c_hat, d_hat, centers, radii, *, eta, zeta, delta, circulation=0.0):
        if not (float(zeta) > float(delta) >= 0.0):
            raise ValueError(f"NavigationField: need zeta > delta >= 0, got zeta={zeta}, delta={delta}")
        if not float(eta) > 0.0:
            raise ValueError(f"NavigationField: eta must be > 0 [m], got {eta}")
        if not float(circulation) >= 0.0:
            raise ValueError(f"NavigationField: circulation must be >= 0, got {circulation}")
        self.c_hat = np.asarray(c_hat, dtype=float).reshape(-1, 3)
        self.d_hat = np.asarray(d_hat, dtype=float).reshape(-1)
        self.centers = np.asarray(centers, dtype=float).reshape(-1, 2)
        self.radii = np.asarray(radii, dtype=float).reshape(-1)
        self.eta, self.zeta, self.delta = float(eta), float(zeta), float(delta)
        self.circulation = float(circulation)
        self._inv_band = 1.0 / (self.zeta - self.delta)
        self._zeta_w = self.zeta - self.d_hat
        self._zeta_c = self.zeta + self.radii
        self._has_walls = self.c_hat.shape[0] > 0
        self._has_cyl = self.centers.shape[0] > 0
        k = self.centers.shape[0]
        self._Hc = np.vstack([np.repeat(np.eye(3)[:1], k, 0), np.repeat(np.eye(3)[1:2], k, 0)])
        self._hc = np.concatenate([-self.centers[:, 0], -self.centers[:, 1]])
        self._Rc = self._Hc.T.copy()  # (3, 2k): sums the x rows into x, the y rows into y
        self._zero = np.zeros(3)
        self._zero.flags.writeable = False
        self._c_list = [tuple(c) for c in self.c_hat.tolist()]
        self._zc_list = self._zeta_c.tolist()
        self._small = len(self._c_list) + len(self._zc_list) <= SCALAR_MAX
        # affine part of the field in v: [wall weights before clamping (k_w); v_xy - o (2 k_c)]
        self._affine = (np.vstack([-self.c_hat * self._inv_band, self._Hc]),
                        np.concatenate([self._zeta_w * self._inv_band, self._hc]))

    def __call__(self, v: np.ndarray, p_des: np.ndarray) -> np.ndarray:
        """The field rho (3,) at reference ``v`` (3,) [m] for request ``p_des`` (3,) [m]."""
        return self.components(v, p_des)[0]

    def components(self, v: np.ndarray, p_des: np.ndarray):
        """``(rho, attraction, repulsion, circulation)``, each (3,) (the last is None when off)."""
        L, l0 = self._affine
        return self.components_affine(v, p_des, L @ v + l0)[:4]

    def components_affine(self, v: np.ndarray, p_des: np.ndarray, a: np.ndarray):
        """:meth:`components` from ``a = L v + l0`` (the affine part, precomputed by the caller),
        plus ``||p_des - v||`` [m] as a fifth value."""
        diff = p_des - v
        dist = math.sqrt(diff @ diff)
        rho_a = diff / (dist if dist > self.eta else self.eta)
        rep = self._zero
        circ = None
        nw = self.c_hat.shape[0]
        if self._has_walls:
            rep = np.maximum(a[:nw], 0.0) @ self.c_hat
        if self._has_cyl:
            z = a[nw:]  # [v_x - x_o (k); v_y - y_o (k)]
            k = self.centers.shape[0]
            phi = np.hypot(z[:k], z[k:])
            if min((phi - self._zeta_c).tolist()) >= 0.0:  # no cylinder within its influence band
                return rho_a + rep, rho_a, rep, circ, dist
            w = np.maximum((self._zeta_c - phi) * self._inv_band, 0.0)
            kw = w / np.maximum(phi, 1e-12)
            rep = rep + self._Rc @ (np.concatenate((kw, kw)) * z)
            if self.circulation > 0.0:
                inv = 1.0 / np.maximum(phi, 1e-12)
                nx, ny = z[:k] * inv, z[k:] * inv
                push = np.maximum(-(nx * rho_a[0] + ny * rho_a[1]), 0.0)
                tx, ty = -ny, nx
                side = np.where(tx * diff[0] + ty * diff[1] < 0.0, -1.0, 1.0)
                c = self.circulation * w * push * side
                circ = np.array([c @ tx, c @ ty, 0.0])
                return rho_a + rep + circ, rho_a, rep, circ, dist
        return rho_a + rep, rho_a, rep, circ, dist

    def components_list(self, v, p_des, a):
        """:meth:`components_affine` with ``v``, ``p_des`` (3,) and ``a`` as lists of floats.

        Python floats for small geofences (numpy's per-call overhead dominates on tiny
        arrays); returns ``rho`` as an array (3,) and the parts as tuples.  The sums run in
        a different order than the vectorised version (differences at rounding level).
        Falls back to :meth:`components_affine` with circulation or beyond ``SCALAR_MAX``.
        """
        if self.circulation > 0.0 or not self._small:
            return self.components_affine(np.array(v, dtype=float), np.array(p_des, dtype=float),
                                          np.array(a, dtype=float))
        v0, v1, v2 = v
        p0, p1, p2 = p_des
        d0, d1, d2 = p0 - v0, p1 - v1, p2 - v2
        dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        den = dist if dist > self.eta else self.eta
        a0, a1, a2 = d0 / den, d1 / den, d2 / den
        r0 = r1 = r2 = 0.0
        nw = len(self._c_list)
        for w, (c0, c1, c2) in zip(a, self._c_list):
            if w > 0.0:
                r0 += w * c0
                r1 += w * c1
                r2 += w * c2
        if self._zc_list:
            k = len(self._zc_list)
            ib = self._inv_band
            for zx, zy, zc in zip(a[nw : nw + k], a[nw + k :], self._zc_list):
                phi = math.sqrt(zx * zx + zy * zy)
                if phi < zc:
                    kw = (zc - phi) * ib / (phi if phi > 1e-12 else 1e-12)
                    r0 += kw * zx
                    r1 += kw * zy
        rho = np.array((a0 + r0, a1 + r1, a2 + r2))
        return rho, (a0, a1, a2), (r0, r1, r2), None, dist

    @classmethod
    def from_bundle(cls, bundle, circulation: float = 0.0) -> "NavigationField":
        """Build from an :class:`erg.bundle.Bundle` and its ERG parameters."""
        c = np.array([np.asarray(w.c, dtype=float) for w in bundle.walls]).reshape(-1, 3)
        d = np.array([float(w.d) for w in bundle.walls])
        norms = np.linalg.norm(c, axis=1)
        centers = np.array([np.asarray(cy.center, dtype=float) for cy in bundle.cylinders]).reshape(-1, 2)
        radii = np.array([float(cy.radius) for cy in bundle.cylinders])
        return cls(
            c / norms[:, None], d / norms, centers, radii,
            eta=bundle.eta, zeta=bundle.zeta, delta=bundle.delta, circulation=circulation,
        )
