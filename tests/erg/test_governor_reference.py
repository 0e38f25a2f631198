"""The optimised Governor.step computes what the equations say: a step-by-step comparison with a
straightforward implementation (a Python loop over constraints on the scalar equations of
erg.margins and erg.navigation, the observer discretised with scipy's expm)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from erg import Governor
from erg.governor import SUBSTEPS_MAX
from erg.bundle import Cylinder, Wall
from erg.margins import SCALAR_MAX, Margins, cylinder_gamma, lyapunov_value, wall_gamma
from erg.navigation import attraction, cylinder_repulsion, wall_repulsion
from sysid.deploy.inprocess import certified_bundle, with_geofence


class ReferenceGovernor:
    """The ERG step written out plainly (the documented algorithm, nothing precomputed)."""

    def __init__(self, bundle, circulation=0.0, max_bisections=12):
        self.b = bundle
        self.max_bisections = max_bisections
        self.v = None
        self.circulation = circulation
        self.field = Governor(bundle, circulation=circulation).field  # only for the circulation term
        S = np.asarray(bundle.S, dtype=float)
        Us, sv, _ = np.linalg.svd(S)
        rank = int((sv > 1e-9 * sv.max()).sum())
        self.U = Us[:, rank:] if rank < S.shape[0] else None
        self.z = self.y_prev = None

    def reset(self, v0):
        self.v = np.array(v0, dtype=float)
        self.z = None

    def x_model(self, x, dt):
        b = self.b
        y = x - b.offset
        if self.U is None:
            return b.S @ y
        U, A = self.U, b.A
        if self.z is None:
            self.z = U.T @ (b.E @ self.v + b.e0)
        else:
            Auu = U.T @ A @ U
            Phi = scipy.linalg.expm(Auu * dt)
            f = U.T @ A @ b.S @ (0.5 * (y + self.y_prev)) + U.T @ b.B @ self.v
            self.z = Phi @ self.z + np.linalg.solve(Auu, (Phi - np.eye(len(Phi))) @ f)
        self.y_prev = y
        return b.S @ y + U @ self.z

    def margins(self, xm, v):
        b = self.b
        x_bar = b.E @ v + b.e0
        p_bar = b.C @ x_bar + b.offset[:3]
        Ps = [c.P for c in b.certificates]
        gam = [wall_gamma(p_bar, w.c, w.d, P, b.C) for w, P in zip(b.walls, Ps)]
        gam += [cylinder_gamma(p_bar, c.center, c.radius, P, b.C) for c, P in zip(b.cylinders, Ps[len(b.walls):])]
        V = [lyapunov_value(xm, x_bar, P) for P in Ps]
        return np.array(gam), np.array(V)

    def rho(self, v, p_des):
        b = self.b
        if self.circulation > 0.0:  # no scalar equation of the circulation term: the vectorised field
            return self.field(v, p_des)
        r = attraction(v, p_des, b.eta)
        for w in b.walls:
            r = r + wall_repulsion(v, w.c, w.d, b.zeta, b.delta)
        for c in b.cylinders:
            r = r + cylinder_repulsion(v, c.center, c.radius, b.zeta, b.delta)
        return r

    def step(self, x, p_des, dt):
        """Returns (v, status, delta, step_fraction, gamma, V) of the last sub-step."""
        v = self.v
        self.xm = xm = self.x_model(x, dt)
        h_max = 0.5 * (self.b.zeta - self.b.delta)  # the Euler increment's bound ("Long steps")
        remaining = dt
        for _ in range(SUBSTEPS_MAX):
            gam, V = self.margins(xm, v)
            g = float((gam - V).min()) if len(gam) else math.inf
            if not g > 0.0:  # strictly (the proof's side condition)
                self.v = v
                return v.copy(), "held", 0.0, 0.0, gam, V
            delta = self.b.kappa * g
            h, used = remaining * delta, remaining
            if h > h_max and delta < math.inf:
                h, used = h_max, h_max / delta
            remaining -= used
            h = min(h, max(float(np.linalg.norm(p_des - v)), self.b.eta))
            rho = self.rho(v, p_des)
            frac, fraction = 1.0, 0.0
            if h > 0.0:
                for _ in range(self.max_bisections + 1):
                    cand = v + (h * frac) * rho
                    gc, Vc = self.margins(xm, cand)
                    if not len(gc) or (gc - Vc).min() > 0.0:
                        v, gam, V, fraction = cand, gc, Vc, frac
                        break
                    frac *= 0.5
            if not fraction > 0.0 or not remaining > 0.0:
                break
        self.v = v
        return v.copy(), "ok", delta, fraction, gam, V


def random_geofence(rng, p0, n_walls, n_cyl):
    walls = []
    for i in range(n_walls):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        walls.append(Wall(f"w{i}", 2.0 * n, 2.0 * float(rng.uniform(0.2, 1.2) - n @ p0)))
    cyls = []
    while len(cyls) < n_cyl:
        c = rng.uniform(-1.5, 1.5, 2)
        r = float(rng.uniform(0.03, 0.3))
        if np.hypot(*(c - p0[:2])) > r + 0.15:
            cyls.append(Cylinder(f"c{len(cyls)}", c, r))
    return walls, cyls


def compare(bundle, rng, circulation=0.0, steps=400, noise=0.0, jitter=True):
    """Fly the linear plant with the optimised governor; the reference steps on the same inputs."""
    n = bundle.A.shape[0]
    bundle = dataclasses.replace(bundle, kappa=float(rng.uniform(2.0, 40.0)))  # long steps: bisections
    gov, ref = Governor(bundle, circulation=circulation), ReferenceGovernor(bundle, circulation)
    p0 = np.array([0.0, 0.0, -1.0])
    v0 = np.linalg.solve(bundle.C @ bundle.E, p0 - bundle.C @ bundle.e0 - bundle.offset[:3])
    gov.reset(v0)
    ref.reset(v0)
    x_true = bundle.E @ v0 + bundle.e0
    worst = 0.0
    statuses = set()
    dt = 1.0 / 120.0
    for k in range(steps):
        if k % 100 == 0:
            p_des = rng.uniform([-2.5, -2.5, -2.5], [2.5, 2.5, 0.0])
            dt = float(rng.choice([1.0 / 120.0, rng.uniform(0.002, 0.5)]))
        step_dt = dt * (1.0 + 0.05 * rng.uniform(-1.0, 1.0)) if jitter else dt  # jitter: a new dt every step
        meas = np.concatenate([bundle.C @ x_true, bundle.C @ (bundle.A @ x_true + bundle.B @ gov.v)])
        # measurement noise, and bursts of gross errors (margin < 0: v held)
        kick = 0.3 if k % 100 >= 90 else noise
        meas = meas + bundle.offset + kick * rng.standard_normal(6)
        v = gov.step(meas, p_des, step_dt)
        v_ref, status, delta, fraction, gam, V = ref.step(meas, p_des, step_dt)
        d = gov.diagnostics
        statuses.add(d.status)
        assert d.status in ("held", "violation") if status == "held" else d.status == status
        assert d.step_fraction == fraction
        scale = 1.0 + float(np.abs(np.concatenate([gam, V])).max(initial=0.0))
        worst = max(worst, float(np.abs(v - v_ref).max()), abs(d.delta - delta) / scale,
                    float(np.abs(d.gamma - gam).max(initial=0.0)) / scale,
                    float(np.abs(d.V - V).max(initial=0.0)) / scale,
                    float(np.abs(d.x_model - ref.xm).max()) / (1.0 + float(np.abs(ref.xm).max())))
        np.testing.assert_array_equal(d.margin, d.gamma - d.V)
        ref.v = v.copy()  # the reference continues from the same v (no accumulation of rounding)
        Ad = scipy.linalg.expm(bundle.A * step_dt)
        Bd = np.linalg.solve(bundle.A, (Ad - np.eye(n)) @ bundle.B)
        x_true = Ad @ x_true + Bd @ v
    assert worst < 1e-12, worst
    return statuses


@pytest.mark.parametrize("seed", range(4))
def test_step_equals_the_reference_on_random_geofences(paper_model, seed):
    # up to 4 walls and 4 cylinders: every geofence of at most SCALAR_MAX constraints takes the same
    # (scalar) path, and the cost of the plain reference grows with the count; the vectorised path
    # has its own test below
    rng = np.random.default_rng(100 + seed)
    walls, cyls = random_geofence(rng, np.array([0.0, 0.0, -1.0]), int(rng.integers(1, 5)), int(rng.integers(0, 5)))
    b = certified_bundle(*paper_model, walls=walls, cylinders=cyls)
    compare(b, rng, noise=2e-3 if seed % 2 else 0.0)


def test_step_equals_the_reference_with_circulation(paper_model):
    rng = np.random.default_rng(7)
    walls, cyls = random_geofence(rng, np.array([0.0, 0.0, -1.0]), 2, 5)
    compare(certified_bundle(*paper_model, walls=walls, cylinders=cyls), rng, circulation=1.0)


def lag_model(K=0.3, tau=0.1):
    """9-state [p; p_dot; a + K p] model (a: lagged acceleration), S = [I6; 0] (as in test_governor)."""
    m, kp, kd = 0.47, np.diag([0.5, 0.5, 0.8]), np.diag([0.5, 0.5, 0.4])
    I3, Z3 = np.eye(3), np.zeros((3, 3))
    A = np.block([[Z3, I3, Z3], [Z3, Z3, I3], [-kp / (m * tau), -kd / (m * tau), -I3 / tau]])
    B = np.vstack([Z3, Z3, kp / (m * tau)])
    T = np.block([[I3, Z3, Z3], [Z3, I3, Z3], [K * I3, Z3, I3]])
    Ti = np.linalg.inv(T)
    return T @ A @ Ti, T @ B, np.hstack([I3, Z3, Z3]), np.vstack([np.eye(6), np.zeros((3, 6))])


@pytest.mark.parametrize("offset, jitter", [(False, True), (True, True), (False, False)])
def test_step_equals_the_reference_with_observer(paper_model, offset, jitter):
    # 9-state model with unmeasured coordinates (reduced-order observer), optionally a measurement offset.
    rng = np.random.default_rng(8)
    A, B, C, S = lag_model()
    walls, cyls = random_geofence(rng, np.array([0.0, 0.0, -1.0]), 3, 6)
    b6 = certified_bundle(*paper_model, walls=walls, cylinders=cyls)
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((3, 12))]]) / 120.0)
    b9 = dataclasses.replace(b6, A=A, B=B, C=C, Ad=M[:9, :9], Bd=M[:9, 9:], S=S, E=-np.linalg.solve(A, B),
                             e0=np.zeros(9))
    b9 = with_geofence(b9, b6.walls, b6.cylinders)
    if offset:
        b9 = dataclasses.replace(b9, offset=np.array([0.02, -0.03, 0.01, 0.0, 0.0, 0.0]))
    compare(b9, rng, jitter=jitter)


def test_large_geofence_uses_the_vectorised_path_and_agrees(paper_model):
    rng = np.random.default_rng(9)
    walls, cyls = random_geofence(rng, np.array([0.0, 0.0, -1.0]), 1, SCALAR_MAX)  # one more than SCALAR_MAX
    b = certified_bundle(*paper_model, walls=walls, cylinders=cyls)
    assert len(b.certificates) > SCALAR_MAX
    compare(b, rng, steps=200)


def test_scalar_margins_equal_the_vectorised_ones(rng):
    # Margins.margins_along (Python floats) = Margins.gamma_affine (numpy), bit for bit, including
    # inadmissible equilibria (Gamma = 0) and NaN propagation.
    C = np.hstack([np.eye(3), np.zeros((3, 3))])
    E = np.vstack([np.eye(3), np.zeros((3, 3))])
    walls = [(rng.normal(size=3), rng.normal()) for _ in range(4)]
    cyls = [(rng.uniform(-1, 1, 2), rng.uniform(0.05, 0.5)) for _ in range(5)]
    Ps = []
    for _ in range(9):
        L = rng.normal(size=(6, 6))
        Ps.append(L @ L.T + 0.1 * np.eye(6))
    mg = Margins(C, E, np.zeros(6), np.zeros(6), walls, cyls, Ps)
    for _ in range(200):
        v, d = rng.uniform(-1.5, 1.5, 3), rng.normal(size=3)
        t = float(rng.uniform(0, 0.5))
        z, dz = mg.affine(v), mg.affine(d) - mg.affine(np.zeros(3))
        V = rng.uniform(0, 1, 9)
        gam, mar = mg.margins_along(z.tolist(), dz.tolist(), t, V.tolist())
        expect = mg.gamma_affine(z + t * dz)
        np.testing.assert_array_equal(gam, expect)
        np.testing.assert_array_equal(mar, expect - V)
    z = mg.affine(np.zeros(3))
    z[[0, 5]] = np.nan
    gam, _ = mg.margins_along(z.tolist(), [0.0] * len(z), 0.0, [0.0] * 9)
    np.testing.assert_array_equal(np.isnan(gam), np.isnan(mg.gamma_affine(z)))
