"""The governor: DSM and update equations, the safety invariant on the linear plant, robustness."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg

from erg import Governor
from erg.bundle import Cylinder, Wall
from erg.governor import GovernorError
from erg.margins import wall_gamma
from sysid.deploy.inprocess import PAPER_CYLINDER, PAPER_WALL, certified_bundle

DT = 1.0 / 120.0


@pytest.fixture
def bundle(paper_model):
    return certified_bundle(*paper_model, walls=[PAPER_WALL], cylinders=[PAPER_CYLINDER])


def equilibrium(bundle, v):
    return bundle.E @ np.asarray(v, dtype=float)


def discrete(bundle, dt):
    n = bundle.A.shape[0]
    M = scipy.linalg.expm(np.block([[bundle.A, bundle.B], [np.zeros((3, n + 3))]]) * dt)
    return M[:n, :n], M[:n, n:]


def fly_linear(bundle, gov, x, requests, dt, seconds, rng=None, noise=0.0):
    """Closed loop on the linear model (ZOH of v); returns min margin, min distance per constraint, last x."""
    Ad, Bd = discrete(bundle, dt)
    min_margin, min_dist = math.inf, np.full(len(bundle.certificates), math.inf)
    for p_des in requests:
        for _ in range(int(round(seconds / dt))):
            meas = x if rng is None else x + noise * rng.standard_normal(6)
            v = gov.step(meas, p_des, dt)
            d = gov.diagnostics
            assert d.status == "ok", d.reason
            min_margin = min(min_margin, float(d.margin.min()))
            x = Ad @ x + Bd @ v
            min_dist = np.minimum(min_dist, gov.margins.distance(x[:3]))
    return min_margin, min_dist, x


def test_dsm_and_euler_step_hand_computed(paper_model):
    # One wall, x at the equilibrium of v: V = 0, Delta = kappa * Gamma(v) and the step is
    # v + dt * Delta * rho, rho = attraction + repulsion (far from the wall: attraction only).
    b = certified_bundle(*paper_model, walls=[PAPER_WALL])
    gov = Governor(b)
    v0 = np.array([0.0, 0.0, -1.2])
    gov.reset(v0)
    p_des = np.array([-0.3, 0.4, -1.2])  # ||p_des - v0|| = 0.5 > eta
    v1 = gov.step(equilibrium(b, v0), p_des, DT)
    p_bar = b.C @ equilibrium(b, v0)
    gamma = wall_gamma(p_bar, [1, 1, 0], 1.0, b.certificates[0].P, b.C)
    # wall distance of v0: 1/sqrt(2) = 0.707 > zeta: no repulsion; rho = (-0.6, 0.8, 0)
    expect = v0 + DT * 2.0 * gamma * np.array([-0.6, 0.8, 0.0])
    np.testing.assert_allclose(v1, expect, rtol=1e-12)
    assert gov.diagnostics.delta == pytest.approx(2.0 * gamma, rel=1e-12)
    assert gov.diagnostics.step_fraction == 1.0
    assert gov.diagnostics.active == "wall"


def test_safety_invariant_on_the_linear_plant(bundle, rng):
    # Gamma_i(v) - V_i(x, v) >= 0 at every step, and the true position never leaves the geofence.
    gov = Governor(bundle)
    x = np.zeros(6)
    x[:3] = bundle.C @ equilibrium(bundle, [0.0, 0.0, -0.9])
    gov.reset([0.0, 0.0, -0.9])
    requests = [np.array(r) for r in [(-1.0, 1.2, -0.9), (-1.0, -1.0, -1.2), (-0.6, 0.6, -1.0),
                                      (0.3, -2.0, -1.0), (-2.0, 0.0, -0.5)]]
    min_margin, min_dist, _ = fly_linear(bundle, gov, x, requests, DT, 8.0)
    assert min_margin >= 0.0
    assert min_dist.min() > 0.0


@pytest.mark.parametrize("dt", [0.05, 0.5, 3.0])
def test_safety_for_any_step_length(bundle, dt):
    # Large periods: the step is shortened by bisection, never leaves the certified set.
    gov = Governor(bundle)
    gov.reset([0.0, 0.0, -1.0])
    x = np.concatenate([bundle.C @ equilibrium(bundle, [0.0, 0.0, -1.0]), np.zeros(3)])
    requests = [np.array([-1.0, -1.0, -1.2]), np.array([-1.0, 1.2, -0.9]), np.array([-0.6, 0.6, -1.0])]
    min_margin, min_dist, _ = fly_linear(bundle, gov, x, requests, dt, 30.0)
    assert min_margin >= 0.0
    assert min_dist.min() > 0.0


def test_scenario_1_on_the_linear_model(paper_model):
    b = certified_bundle(*paper_model, walls=[PAPER_WALL])
    gov = Governor(b)
    v0 = np.array([0.0, 0.0, -1.2])
    gov.reset(v0)
    x = equilibrium(b, v0)
    _, _, x = fly_linear(b, gov, x, [np.array([-0.5, 0.5, -1.2])], DT, 25.0)
    np.testing.assert_allclose(gov.v, [-0.5, 0.5, -1.2], atol=1e-3)
    _, min_dist, x = fly_linear(b, gov, x, [np.array([-1.0, -1.0, -1.2])], DT, 40.0)
    # Rest point of the field: on the wall normal through p_des at distance delta = 0.4
    # (see test_navigation): v* = (-0.21716, -0.21716, -1.2).
    np.testing.assert_allclose(gov.v, [-0.21716, -0.21716, -1.2], atol=2e-3)
    assert min_dist.min() > 0.3


def test_noisy_measurements_keep_the_linear_plant_safe(bundle):
    rng = np.random.default_rng(7)
    gov = Governor(bundle)
    gov.reset([0.0, 0.0, -0.9])
    x = equilibrium(bundle, [0.0, 0.0, -0.9])
    Ad, Bd = discrete(bundle, DT)
    min_dist = math.inf
    for p_des in [np.array([-1.0, 1.2, -0.9]), np.array([-1.0, -1.0, -0.9])]:
        for _ in range(int(15 / DT)):
            v = gov.step(x + 1e-3 * rng.standard_normal(6), p_des, DT)
            x = Ad @ x + Bd @ v
            min_dist = min(min_dist, gov.margins.distance(x[:3]).min())
    assert min_dist > 0.0


def test_non_finite_input_and_bad_dt_hold_the_last_v(bundle):
    gov = Governor(bundle)
    gov.reset([0.0, 0.0, -1.0])
    x = equilibrium(bundle, [0.0, 0.0, -1.0])
    p_des = np.array([-0.5, 0.5, -1.0])
    v_ok = gov.step(x, p_des, DT)
    bad_x = x.copy()
    bad_x[3] = np.nan
    cases = [
        (bad_x, p_des, DT, "x is not finite"),
        (x, np.array([np.inf, 0, 0]), DT, "p_des is not finite"),
        (x, p_des, 0.0, "dt must be"),
        (x, p_des, -DT, "dt must be"),
        (x, p_des, float("nan"), "dt must be"),
        (x[:4], p_des, DT, "ill-shaped"),
    ]
    for xx, pp, dt, msg in cases:
        v = gov.step(xx, pp, dt)
        np.testing.assert_array_equal(v, v_ok)
        assert gov.diagnostics.status == "invalid-input"
        assert msg in gov.diagnostics.reason
    # Still works afterwards.
    gov.step(x, p_des, DT)
    assert gov.diagnostics.status == "ok"


def test_raise_on_error(bundle):
    gov = Governor(bundle, raise_on_error=True)
    gov.reset([0.0, 0.0, -1.0])
    with pytest.raises(GovernorError, match="dt must be"):
        gov.step(np.zeros(6), np.zeros(3), 0.0)
    with pytest.raises(GovernorError, match="certified set"):
        gov.step(np.array([-1.0, -1.0, -1.0, 0, 0, 0]), np.zeros(3), DT)


def test_initial_violation_freezes_v(bundle):
    gov = Governor(bundle)
    v0 = np.array([0.0, 0.0, -1.0])
    gov.reset(v0)
    x = np.array([-1.0, -1.0, -1.0, 0.0, 0.0, 0.0])  # beyond the wall px + py + 1 >= 0
    for _ in range(10):
        v = gov.step(x, np.array([0.5, 0.5, -1.0]), DT)
        np.testing.assert_array_equal(v, v0)
    d = gov.diagnostics
    assert d.status == "violation" and d.delta == 0.0
    assert "wall" in d.reason and "measured position violates wall" in d.reason
    assert d.distance[0] == pytest.approx(-1 / math.sqrt(2))


def test_uninitialised_start_from_measured_position(bundle):
    gov = Governor(bundle)
    assert gov.v is None and gov.diagnostics.status == "uninitialised"
    v = gov.step(np.full(6, np.nan), np.zeros(3), DT)
    assert np.isnan(v).all() and gov.diagnostics.status == "uninitialised"
    p = np.array([0.2, -0.1, -1.0])
    # The first v is the reference whose equilibrium position is p (appendix DC gain ~0.89 in x, y);
    # requesting exactly that reference leaves it in place (zero attraction).
    v_init = np.linalg.solve(bundle.C @ bundle.E, p)
    assert abs(v_init[0]) > abs(p[0]) * 1.1
    gov.step(np.concatenate([p, np.zeros(3)]), v_init, DT)
    np.testing.assert_allclose(gov.v, v_init, atol=1e-12)
    np.testing.assert_allclose(bundle.C @ equilibrium(bundle, gov.v), p, atol=1e-9)


def test_reset_and_diagnostics_are_read_only(bundle):
    gov = Governor(bundle)
    gov.reset([0.1, 0.2, -1.0])
    np.testing.assert_array_equal(gov.v, [0.1, 0.2, -1.0])
    with pytest.raises(ValueError):
        gov.reset([np.nan, 0, 0])
    gov.step(equilibrium(bundle, [0.1, 0.2, -1.0]), np.array([0.0, 0.0, -1.0]), DT)
    d = gov.diagnostics
    assert d.names == ("wall", "pipe")
    assert d.margin.shape == (2,) and np.all(d.margin == d.gamma - d.V)
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.status = "x"
    with pytest.raises(ValueError):
        d.margin[0] = 1.0
    arrays = {f.name: getattr(d, f.name) for f in dataclasses.fields(d) if isinstance(getattr(d, f.name), np.ndarray)}
    assert set(arrays) >= {"v", "gamma", "V", "margin", "distance", "rho", "attraction", "repulsion", "x_model"}
    for name, a in arrays.items():  # every array, not only the margins (they share one read-only buffer)
        assert not a.flags.writeable, name
    np.testing.assert_array_equal(d.distance, gov.margins.distance(equilibrium(bundle, [0.1, 0.2, -1.0])[:3]))
    np.testing.assert_array_equal(d.v, gov.v)
    # the returned v is a copy
    v = gov.step(equilibrium(bundle, [0.1, 0.2, -1.0]), np.array([0.0, 0.0, -1.0]), DT)
    v[0] = 99.0
    assert gov.v[0] != 99.0


def test_many_constraints(paper_model):
    walls = [Wall(f"w{i}", np.array(c, float), 2.0) for i, c in
             enumerate([(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, -1), (0, 0, 1)])]
    rng = np.random.default_rng(3)
    cyl = [Cylinder(f"c{i}", rng.uniform(-1.5, 1.5, 2), 0.05) for i in range(8)]
    b = certified_bundle(*paper_model, walls=walls, cylinders=cyl)
    gov = Governor(b, circulation=1.0)
    gov.reset([0.0, 0.0, -1.0])
    x = equilibrium(b, [0.0, 0.0, -1.0])
    # start must be safe with respect to the random cylinders
    assert gov.margins.distance(x[:3]).min() > 0
    min_margin, min_dist, _ = fly_linear(b, gov, x, [np.array([3.0, 3.0, -1.0]), np.array([-3.0, 0.5, -1.0])],
                                         DT, 10.0)
    assert min_margin >= 0 and min_dist.min() > 0


def test_state_map_offset_and_equilibrium_offset_are_honoured(paper_model, rng):
    # The same physical system written in two bases.  b0: state z = x_meas - o, input v - o_p,
    # S = I, offset 0 (constraints shifted by -o_p).  b1: model state T z, S = T, offset o,
    # E' = T E, e0' = -T E o_p, P' = T^-T P T^-1, constraints in measured coordinates.
    # The governor must produce v1 = v0 + o_p at every step.
    A, B, C, D = paper_model
    o = np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0])
    o_p = o[:3]
    T = np.eye(6) + 0.3 * rng.normal(size=(6, 6))
    T[:3] = np.hstack([np.eye(3), np.zeros((3, 3))])  # keeps C' S = C T^-1 T = [I 0]
    Ti = np.linalg.inv(T)
    walls0 = [Wall("wall", np.array([1.0, 1.0, 0.0]), 1.0 + np.array([1.0, 1.0, 0.0]) @ o_p)]
    cyl0 = [Cylinder("pipe", np.array([-0.6, 0.6]) - o_p[:2], 0.045)]
    b0 = certified_bundle(A, B, C, D, walls=walls0, cylinders=cyl0)
    P1 = [Ti.T @ c.P @ Ti for c in b0.certificates]
    b1 = dataclasses.replace(
        certified_bundle(T @ A @ Ti, T @ B, C @ Ti, D, walls=[PAPER_WALL], cylinders=[PAPER_CYLINDER], P=P1),
        S=T, offset=o, E=T @ b0.E, e0=-T @ b0.E @ o_p,
    )
    g0, g1 = Governor(b0), Governor(b1)
    v_start = np.array([0.0, 0.0, -1.0])
    g0.reset(v_start - o_p)
    g1.reset(v_start)
    Ad, Bd = discrete(b0, DT)
    z = b0.E @ (v_start - o_p)
    for p_des in [np.array([-1.0, 1.2, -0.9]), np.array([-1.0, -1.0, -1.2])]:
        for _ in range(600):
            x_meas = z + o
            v0 = g0.step(z, p_des - o_p, DT)
            v1 = g1.step(x_meas, p_des, DT)
            np.testing.assert_allclose(v1, v0 + o_p, atol=1e-9)
            np.testing.assert_allclose(g1.diagnostics.margin, g0.diagnostics.margin, rtol=1e-6, atol=1e-9)
            z = Ad @ z + Bd @ v0


def test_state_outside_the_level_set_but_inside_the_fence_is_held(bundle):
    # Near the wall, moving fast towards it: V > Gamma although the position is admissible.
    gov = Governor(bundle, raise_on_error=True)  # "held" is normal operation: no exception
    v0 = np.array([-0.2, -0.2, -1.0])
    gov.reset(v0)
    x = np.concatenate([bundle.C @ equilibrium(bundle, v0), [-3.0, -3.0, 0.0]])
    v = gov.step(x, np.array([0.5, 0.5, -1.0]), DT)
    d = gov.diagnostics
    assert d.status == "held" and d.delta == 0.0 and d.margin.min() < 0
    assert d.distance.min() > 0
    np.testing.assert_array_equal(v, v0)


@pytest.mark.parametrize("circulation", [0.0, 1.0])
def test_request_straight_behind_the_pipe_needs_circulation(bundle, circulation):
    # Start (0, 0), pipe at (-0.6, 0.6), request (-1.2, 1.2): the segment runs through the pipe's
    # axis, parallel to the wall (wall distance 1/sqrt(2) > zeta: no wall repulsion), so the plain
    # field is symmetric about it and has a rest point in front of the pipe where the unit
    # attraction meets repulsion weight (zeta - phi + r)/(zeta - delta) = 1, i.e. phi = r + delta
    # = 0.445 m.  The circulation term turns v around the pipe instead.
    gov = Governor(bundle, circulation=circulation)
    v0 = np.array([0.0, 0.0, -0.9])
    gov.reset(v0)
    x = equilibrium(bundle, v0)
    _, min_dist, x = fly_linear(bundle, gov, x, [np.array([-1.2, 1.2, -0.9])], DT, 30.0)
    assert min_dist.min() > 0
    phi = math.hypot(gov.v[0] + 0.6, gov.v[1] - 0.6)
    if circulation == 0.0:
        assert phi == pytest.approx(0.045 + 0.4, abs=2e-3)
        assert abs(gov.v[0] + gov.v[1]) < 1e-6  # still on the segment
    else:
        np.testing.assert_allclose(gov.v, [-1.2, 1.2, -0.9], atol=1e-3)


def lag_model_bundle(paper_model, K=0.3, tau=0.1):
    """A 9-state [p; p_dot; z] model, z = a + K p (a: lagged acceleration), S = [I6; 0]: the
    measurement [p; p_dot] does not determine z, and z_bar = K p_bar != 0 at rest."""
    from sysid.deploy.inprocess import with_geofence

    m, kp, kd = 0.47, np.diag([0.5, 0.5, 0.8]), np.diag([0.5, 0.5, 0.4])
    I3, Z3 = np.eye(3), np.zeros((3, 3))
    A = np.block([[Z3, I3, Z3], [Z3, Z3, I3], [-kp / (m * tau), -kd / (m * tau), -I3 / tau]])
    B = np.vstack([Z3, Z3, kp / (m * tau)])
    T = np.block([[I3, Z3, Z3], [Z3, I3, Z3], [K * I3, Z3, I3]])
    Ti = np.linalg.inv(T)
    A, B, C = T @ A @ Ti, T @ B, np.hstack([I3, Z3, Z3])
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((3, 12))]]) * DT)
    b6 = certified_bundle(*paper_model, walls=[PAPER_WALL], cylinders=[PAPER_CYLINDER])
    b9 = dataclasses.replace(b6, A=A, B=B, C=C, Ad=M[:9, :9], Bd=M[:9, 9:], S=np.vstack([np.eye(6), np.zeros((3, 6))]),
                             E=-np.linalg.solve(A, B), e0=np.zeros(9))
    return with_geofence(b9, b6.walls, b6.cylinders)


def test_unmeasured_model_states_are_predicted(paper_model):
    b = lag_model_bundle(paper_model)
    gov = Governor(b)
    p0 = np.array([-0.3, 0.2, -1.0])
    v0 = np.linalg.solve(b.C @ b.E, p0)
    x_true = b.E @ v0  # at rest: z = 0.3 p0
    np.testing.assert_allclose(x_true[6:], 0.3 * p0, atol=1e-12)
    gov.step(x_true[:6], v0, DT)
    np.testing.assert_allclose(gov.diagnostics.x_model, x_true, atol=1e-12)
    # Closed loop on the 9-state plant: the prediction tracks z, nothing is violated, the
    # admissible request is reached and the inadmissible one stops at the wall offset.
    min_dist, worst_z = math.inf, 0.0
    for p_des in [np.array([0.3, 0.5, -1.0]), np.array([-1.0, -1.0, -1.0])]:
        for _ in range(int(25 / DT)):
            v = gov.step(x_true[:6], p_des, DT)
            d = gov.diagnostics
            assert d.status in ("ok", "held")
            worst_z = max(worst_z, float(np.abs(d.x_model[6:] - x_true[6:]).max()))
            x_true = b.Ad @ x_true + b.Bd @ v
            min_dist = min(min_dist, gov.margins.distance(b.C @ x_true).min())
        if p_des[1] > 0:
            np.testing.assert_allclose(b.C @ x_true, p_des, atol=5e-3)
    assert min_dist > 0.3
    assert worst_z < 0.05
    np.testing.assert_allclose(gov.v[:2], [-0.21716, -0.21716], atol=5e-3)


def test_invariant_on_random_geofences(paper_model):
    # 25 random geofences (1-3 walls, 0-3 cylinders around an admissible start at rest), random
    # requests, random control periods up to 0.2 s: the margin is never negative and the true
    # position never leaves the geofence on the linear plant.
    from sysid.deploy.inprocess import certified_bundle as make

    rng = np.random.default_rng(11)
    for trial in range(25):
        p0 = np.array([0.0, 0.0, -1.0])
        walls = []
        for i in range(int(rng.integers(1, 4))):
            n = rng.normal(size=3)
            n /= np.linalg.norm(n)
            walls.append(Wall(f"w{i}", n, float(rng.uniform(0.1, 1.0) - n @ p0)))
        cyls = []
        for i in range(int(rng.integers(0, 4))):
            c = rng.uniform(-1.5, 1.5, 2)
            r = float(rng.uniform(0.03, 0.3))
            if np.hypot(*c) > r + 0.1:
                cyls.append(Cylinder(f"c{i}", c, r))
        b = make(*paper_model, walls=walls, cylinders=cyls)
        gov = Governor(b, circulation=float(rng.uniform(0, 1)))
        gov.reset(np.linalg.solve(b.C @ b.E, p0))
        x = b.E @ gov.v
        dt = float(rng.uniform(0.005, 0.2))
        requests = [rng.uniform([-2, -2, -2], [2, 2, -0.3]) for _ in range(3)]
        min_margin, min_dist, _ = fly_linear(b, gov, x, requests, dt, 4.0)
        assert min_margin >= 0.0, trial
        assert min_dist.min() > 0.0, trial


def test_non_finite_margins_and_internal_errors_hold_v(bundle):
    gov = Governor(bundle)
    v0 = np.array([0.0, 0.0, -1.0])
    gov.reset(v0)
    # finite but absurd state (V would overflow): rejected as input
    v = gov.step(np.full(6, 1e200), np.zeros(3), DT)
    np.testing.assert_array_equal(v, v0)
    assert gov.diagnostics.status == "invalid-input" and "implausibly large" in gov.diagnostics.reason

    def broken(_v):
        raise FloatingPointError("simulated fault")

    gov.margins.gamma = broken
    gov.reset(v0)
    v = gov.step(equilibrium(bundle, v0), np.array([0.5, 0.5, -1.0]), DT)
    np.testing.assert_array_equal(v, v0)
    assert gov.diagnostics.status == "error" and "simulated fault" in gov.diagnostics.reason
    strict = Governor(bundle, raise_on_error=True)
    strict.margins.gamma = broken
    strict.reset(v0)
    with pytest.raises(GovernorError, match="simulated fault"):
        strict.step(equilibrium(bundle, v0), np.array([0.5, 0.5, -1.0]), DT)


@pytest.mark.parametrize("dt", ["0.01", True, np.array([0.01]), 0.01 + 0j, None, [0.01]])
def test_step_rejects_a_dt_that_is_not_a_real_number(bundle, dt):
    """Issue 17: a string, a bool, an array or a complex dt holds v with status invalid-input."""
    gov = Governor(bundle)
    x = np.array([0.0, 0.0, -1.0, 0, 0, 0])
    v0 = gov.step(x, np.array([0.0, 0.0, -1.0]), 0.01).copy()
    v = gov.step(x, np.array([0.1, 0.0, -1.0]), dt)
    assert gov.diagnostics.status == "invalid-input" and np.array_equal(v, v0)


@pytest.mark.parametrize("bad", [np.array([0, 0, -1, 0, 0, 0], dtype=complex), ["0", "0", "-1", "0", "0", "0"],
                                 np.zeros(6, dtype=bool)])
def test_step_rejects_complex_text_or_boolean_state(bundle, bad):
    gov = Governor(bundle)
    gov.step(np.array([0.0, 0.0, -1.0, 0, 0, 0]), np.array([0.0, 0.0, -1.0]), 0.01)
    gov.step(bad, np.array([0.0, 0.0, -1.0]), 0.01)
    assert gov.diagnostics.status == "invalid-input"
    gov.step(np.array([0.0, 0.0, -1.0, 0, 0, 0]), np.array([0.0, 0.0, -1.0]) + 0j, 0.01)
    assert gov.diagnostics.status == "invalid-input"
