"""The C runtime's input delay (erg.h, "Input delay") is erg.delay's, step for step: the references
sent, the statuses and the predicted model state of erg.Governor on delayed bundles (unequal delays,
jittered steps, a reset, an invalid input, an observer model); a delay the ring cannot hold at the
model rate is refused by erg_init; a loop faster than the ring freezes v rather than lose history.

The plant here is the bundle's model with each channel delayed, integrated exactly between the
instants the sent references reach it (the truth does not matter for agreement, only that the flight
reaches the wall's margin and comes back).
"""

from __future__ import annotations

import ctypes
import dataclasses
import shutil
import subprocess

import numpy as np
import pytest
import scipy.linalg

import erg
from helpers import erg_c
from erg.delay import DelayPredictor
from sysid.certification.geofence import Wall
from sysid.deploy.export_c import header_text, observer_basis
from sysid.deploy.inprocess import certified_bundle, with_geofence

I3, Z3 = np.eye(3), np.zeros((3, 3))
KP, KD = 6.0, 1.5  # tests/erg/test_input_delay.py's underdamped position loop
A6 = np.block([[Z3, I3], [-KP * I3, -KD * I3]])
B6 = np.vstack([Z3, KP * I3])
C6 = np.hstack([I3, Z3])
WALL = Wall("wall", np.array([-1.0, 0.0, 0.0]), 0.5)  # x <= 0.5
FAST = {"kappa": 100.0, "eta": 0.05, "zeta": 0.05, "delta": 0.01}
UNEQUAL = (0.07, 0.08, 0.08)
ERG_E_DELAY, ERG_E_ABI = 11, 2
REL = 1e-12


def six_state(delay, dt=0.01):
    b = certified_bundle(A6, B6, C6, Z3, walls=[WALL], dt=dt, erg=FAST)
    return dataclasses.replace(b, input_delay=np.asarray(delay, dtype=float))


def observer_bundle(delay, seed=7):
    """A 9-state lag model in a random basis with an output offset (S = pinv([C; C A]), the observer),
    as helpers.erg_c.random_bundle builds them, behind the wall, with an input delay."""
    rng = np.random.default_rng(seed)
    A, B, C, _ = erg_c.lag_model(K=0.3, tau=0.1)
    Q, _ = np.linalg.qr(rng.standard_normal((9, 9)))
    T = Q @ np.diag(rng.uniform(0.5, 2.0, 9))
    Ti = np.linalg.inv(T)
    A, B, C = T @ A @ Ti, T @ B, C @ Ti
    erg_p = {"kappa": 20.0, "eta": 0.05, "zeta": 0.3, "delta": 0.1}
    base = certified_bundle(erg_c.PAPER_A, erg_c.PAPER_B, erg_c.PAPER_C, erg_c.PAPER_D, walls=[], cylinders=[],
                            erg=erg_p)
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((3, 12))]]) * base.dt)
    y0 = np.array([0.02, -0.01, 0.03])
    S, offset = erg.bundle.state_map_of(A, C, y0)
    E, e0 = erg.bundle.equilibrium_of(A, B, C, None, y0)
    b = dataclasses.replace(base, A=A, B=B, C=C, Ad=M[:9, :9], Bd=M[:9, 9:], S=S, offset=offset, E=E, e0=e0, y0=y0)
    b = with_geofence(b, [WALL], [])
    return dataclasses.replace(b, input_delay=np.asarray(delay, dtype=float))


def other_basis_bundle(delay, seed=3):
    """The seed paper's appendix model (C B != 0) in a random basis with its own state map
    (tests/erg/test_state_map_cbv.py): the measured velocity less C B u, u the reference acting."""
    rng = np.random.default_rng(seed)
    T = np.linalg.qr(rng.standard_normal((6, 6)))[0] @ np.diag(rng.uniform(0.5, 2.0, 6))
    Ti = np.linalg.inv(T)
    A, B, C = T @ erg_c.PAPER_A @ Ti, T @ erg_c.PAPER_B, erg_c.PAPER_C @ Ti
    S, offset = erg.bundle.state_map_of(A, C, np.zeros(3))
    base = certified_bundle(erg_c.PAPER_A, erg_c.PAPER_B, erg_c.PAPER_C, erg_c.PAPER_D, walls=[], cylinders=[])
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((3, 9))]]) * base.dt)
    b = dataclasses.replace(base, A=A, B=B, C=C, Ad=M[:6, :6], Bd=M[:6, 6:], S=S, offset=offset,
                            E=-np.linalg.solve(A, B), e0=np.zeros(6))
    b = with_geofence(b, [WALL], [])
    return dataclasses.replace(b, input_delay=np.asarray(delay, dtype=float))


class DelayedPlant:
    """The bundle's model with channel j delayed by delay_j: ``x' = A x + B (u(t) - u0)``, ``u_j(t)`` the
    reference sent ``delay_j`` before ``t``; measured ``[C x; C x'] + offset`` (model coordinates, x absolute)."""

    def __init__(self, b, delay, v0):
        self.b, self.delay = b, np.asarray(delay, dtype=float)
        self.u0 = np.zeros(3) if b.u0 is None else np.asarray(b.u0, dtype=float)
        y0 = np.zeros(3) if b.y0 is None else np.asarray(b.y0, dtype=float)
        self.xs = np.linalg.pinv(b.C) @ y0  # the model's rest under u = u0 (E u0 + e0)
        self.x = b.E @ v0 + b.e0
        self.t = 0.0
        self.channels = [[(-1e9, float(v0[j]))] for j in range(3)]
        n = b.n_states
        self._aug = np.block([[b.A, b.B], [np.zeros((3, n + 3))]])

    def u(self, t):
        return np.array([[val for te, val in ch if te <= t][-1] for ch in self.channels])

    def advance(self, dt):
        t1 = self.t + dt
        cuts = sorted({self.t, t1, *(te for ch in self.channels for te, _ in ch if self.t < te < t1)})
        n, xs = self.b.n_states, self.xs
        for a, c in zip(cuts[:-1], cuts[1:]):
            M = scipy.linalg.expm(self._aug * (c - a))
            u = self.u(a)
            self.x = xs + M[:n, :n] @ (self.x - xs) + M[:n, n:] @ (u - self.u0)
        self.t = t1

    def measure(self):
        b = self.b
        xdot = b.A @ (self.x - self.xs) + b.B @ (self.u(self.t) - self.u0)
        return np.concatenate([b.C @ self.x, b.C @ xdot]) + np.asarray(b.offset, dtype=float)

    def send(self, sent):
        for j in range(3):
            self.channels[j].append((self.t + self.delay[j], float(sent[j])))


def fly_both(b, lib, steps, *, jitter, seed, events=True, noise=1e-4):
    """erg.Governor in the loop of the delayed plant, the C runtime stepped on the same inputs.

    Returns per step: Python's and C's sent references, statuses, and model states (predicted)."""
    rng = np.random.default_rng(seed)
    py, c = erg.Governor(b), erg_c.CGovernor(b, lib)
    G = b.C @ b.E
    g0 = b.C @ b.e0 + np.asarray(b.offset, dtype=float)[:3]
    v0 = np.linalg.solve(G, np.array([0.0, 0.0, -1.0]) - g0)
    py.reset(v0)
    c.reset(v0)
    plant = DelayedPlant(b, b.input_delay, v0)
    requests = [np.array([2.0, 0.4, -1.2]), np.array([-0.5, -0.3, -0.8]), np.array([1.5, -0.2, -1.0])]
    out = {"py": [], "c": [], "status_py": [], "status_c": [], "xm_py": [], "xm_c": []}
    for k in range(steps):
        p_des = requests[k * len(requests) // steps]
        dt = 0.01 * (1.0 + jitter * rng.uniform(-1.0, 1.0)) if k else 0.01
        if k:
            plant.advance(dt)
        x = plant.measure() + noise * rng.standard_normal(6)
        if events and k == steps // 3:
            x[2] = np.nan  # an invalid input: both hold, returning the last reference sent
        if events and k == steps // 2:
            py.reset(None)  # restart from the measured position
            c.reset(None)
        if events and k == 2 * steps // 3:
            v_here = np.linalg.solve(G, x[:3] - g0)
            py.reset(v_here)
            c.reset(v_here)
        sp, sc = py.step(x, p_des, dt), c.step(x, p_des, dt)
        out["py"].append(sp)
        out["c"].append(sc)
        out["status_py"].append(py.diagnostics.status)
        out["status_c"].append(c.status)
        out["xm_py"].append(np.array(py.diagnostics.x_model))
        out["xm_c"].append(c.delay_state["x_model"])
        if np.all(np.isfinite(sp)):
            plant.send(sp)
    return {k: (np.array(v) if k not in ("status_py", "status_c") else v) for k, v in out.items()}


def rel_diff(a, b):
    return float(np.max(np.abs(a - b) / (1.0 + np.abs(b))))


CASES = {
    "6-state unequal, steady dt": (lambda: six_state(UNEQUAL), 0.0),
    "6-state unequal, jittered dt": (lambda: six_state(UNEQUAL), 0.3),
    "6-state equal 30 ms, jittered dt": (lambda: six_state((0.03, 0.03, 0.03)), 0.3),
    "9-state observer, unequal, jittered dt": (lambda: observer_bundle(UNEQUAL), 0.3),
    "6-state other basis (C B v), unequal, jittered dt": (lambda: other_basis_bundle(UNEQUAL), 0.3),
}


@pytest.mark.parametrize("case", list(CASES))
def test_c_sends_what_python_sends_step_for_step(lib, case):
    make, jitter = CASES[case]
    b = make()
    U, predict = observer_basis(b)
    if case.startswith("9-state"):
        assert U.shape[1] == 3 and predict  # the reduced-order observer runs (its input: the acting v)
    if "C B v" in case:
        assert np.abs(b.C @ b.B).max() > 0.05  # the velocity correction uses the acting v
    r = fly_both(b, lib, 240, jitter=jitter, seed=11)
    assert r["status_py"] == r["status_c"]
    assert r["status_py"][240 // 3] == "invalid-input"
    np.testing.assert_array_equal(r["py"][240 // 3], r["py"][240 // 3 - 1])  # the hold sends the last sent
    assert rel_diff(r["c"], r["py"]) <= REL, rel_diff(r["c"], r["py"])
    assert rel_diff(r["xm_c"], r["xm_py"]) <= 1e-11, rel_diff(r["xm_c"], r["xm_py"])
    assert np.ptp(r["py"][:, 0]) > 0.1  # the references moved (towards the wall and back)
    if np.ptp(b.input_delay) > 0:  # the 70 ms channel is sent one step late: x differs from y's timing
        assert not np.array_equal(r["py"][1:, 0], r["py"][:-1, 0])


def test_the_wall_margin_is_reached_and_the_statuses_agree_there(lib):
    """A request beyond the wall: the governor stops short with the margin active (Delta small),
    and both runtimes agree through the approach."""
    b = six_state(UNEQUAL)
    r = fly_both(b, lib, 240, jitter=0.3, seed=5, events=False)
    assert r["status_py"] == r["status_c"]
    assert max(r["py"][:, 0]) > 0.3
    assert rel_diff(r["c"], r["py"]) <= REL


def init_code(lib, flat) -> int:
    mem = ctypes.create_string_buffer(lib.shim_sizeof())
    flat = np.ascontiguousarray(flat, dtype=float)
    return lib.shim_init_flat(mem, flat.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))


def test_a_delay_the_ring_cannot_hold_is_refused(lib):
    # the default ring holds 64 entries: tau / dt + 3 <= 64 (0.60 s at 100 Hz: 63)
    assert init_code(lib, erg_c.flatten(six_state((0.60, 0.3, 0.0)))) == 0
    assert init_code(lib, erg_c.flatten(six_state((0.62, 0.3, 0.0)))) == ERG_E_DELAY
    assert init_code(lib, erg_c.flatten(six_state((0.02, 0.62, 0.0)))) == ERG_E_DELAY
    f = erg_c.flatten(six_state((0.02, 0.01, 0.0)))
    f[-3] = -0.01
    assert init_code(lib, f) == ERG_E_DELAY  # a negative delay
    f = erg_c.flatten(six_state((0.02, 0.01, 0.0)))
    f[-5] = 0.0
    assert init_code(lib, f) == ERG_E_DELAY  # no model period to size the ring with
    f[-5] = np.nan
    assert init_code(lib, f) == 4  # ERG_E_NONFINITE


def _compile_main(tmp_path, bundle, main_flags, runtime_flags):
    (tmp_path / "bundle.h").write_text(header_text(bundle))
    (tmp_path / "main.c").write_text('#include "erg.h"\n#include "bundle.h"\n'
                                     "static erg_governor gov;\n"
                                     "int main(void) { return erg_init(&gov, &ERG_BUNDLE); }\n")
    cc = shutil.which("gcc") or erg_c.compiler()
    unit = erg_c.compile_c([tmp_path / "main.c"], [*erg_c.STRICT, "-O2", f"-I{erg_c.RUNTIME}", *main_flags],
                           output="object", cc=cc)
    runtime = erg_c.compile_c([erg_c.RUNTIME / "erg.c"], [*erg_c.STRICT, "-O2", *runtime_flags], output="object", cc=cc)
    return subprocess.run([str(erg_c.compile_c([unit, runtime], cc=cc))], timeout=60).returncode


def test_exported_header_carries_the_delay_and_the_ring_size_is_in_the_abi(tmp_path):
    b = six_state(UNEQUAL)
    text = header_text(b)
    assert "#define ERG_HAS_INPUT_DELAY 1" in text
    assert "ERG_INPUT_DELAY[3] ERG_UNUSED = {0.07, 0.08, 0.08};" in text
    assert "&ERG_INPUT_DELAY[0], /* input_delay */" in text and "ERG_DT, /* dt */" in text
    assert _compile_main(tmp_path, b, [], []) == 0
    small = ["-DERG_MAX_DELAY_STEPS=10"]  # 0.08 / 0.01 + 3 = 11 entries: too few
    assert _compile_main(tmp_path, b, small, small) == ERG_E_DELAY
    assert _compile_main(tmp_path, b, small, []) == ERG_E_ABI  # the bundle's unit sees another ring
    plain = dataclasses.replace(b, input_delay=None)
    text = header_text(plain)
    assert "ERG_INPUT_DELAY[" not in text and "#define ERG_HAS_INPUT_DELAY 0" in text
    assert "    0, /* input_delay */" in text
    assert _compile_main(tmp_path, plain, [], []) == 0


def test_undelayed_bundle_flattens_to_no_delay(lib):
    b = dataclasses.replace(six_state(UNEQUAL), input_delay=None)
    f = erg_c.flatten(b)
    assert f[-4] == 0.0 and not f[-3:].any()
    py, c = erg.Governor(b), erg_c.CGovernor(b, lib)
    x = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])
    for _ in range(30):
        vp, vc = py.step(x, np.array([1.0, 0.0, -1.0]), 0.01), c.step(x, np.array([1.0, 0.0, -1.0]), 0.01)
        assert rel_diff(vc, vp) <= REL
    assert c.delay_state["entries"] == 0


@pytest.fixture(scope="module")
def lib_small_ring():
    """The runtime with a ring of 12 entries (enough for 80 ms at the model's 100 Hz, not at 500 Hz)."""
    return erg_c.load(erg_c.build("double", flags=("-DERG_MAX_DELAY_STEPS=12",)))


def test_a_loop_faster_than_the_ring_freezes_v_and_keeps_the_prediction_exact(lib_small_ring):
    """500 Hz on a 100 Hz bundle with 80 ms: the ring of 12 holds 24 ms of steps.  The runtime freezes
    v (delay-full) until the history covers the delay, merges only equal references, and its predicted
    state stays the exact one over the references it really applied (DelayPredictor fed with them)."""
    b = six_state((0.08, 0.08, 0.08))
    c = erg_c.CGovernor(b, lib_small_ring)
    v0 = np.array([0.0, 0.0, -1.0])
    c.reset(v0)
    ref = DelayPredictor(b.A, b.E, b.e0, b.input_delay)
    ref.reset(v0)
    rng = np.random.default_rng(2)
    x = np.r_[v0, np.zeros(3)]
    v_prev, statuses, worst, frozen_moved = v0.copy(), [], 0.0, 0
    for k in range(600):
        dt = 0.002 * (1.0 + 0.2 * rng.uniform(-1.0, 1.0))
        x = x + np.r_[0.02 * dt * np.ones(3), 1e-3 * rng.standard_normal(3)]
        p_des = np.array([0.4, 0.3, -1.1]) if k < 300 else np.array([-0.3, 0.0, -0.9])
        c.step(x, p_des, dt)
        st = c.delay_state
        ref.push(dt, v_prev)
        worst = max(worst, rel_diff(st["x_model"], ref.predict(x)))
        statuses.append(c.status)
        if c.status == "delay-full":
            frozen_moved += not np.array_equal(st["v"], v_prev)
        assert st["entries"] <= 12
        v_prev = st["v"].copy()
    assert statuses.count("delay-full") > 10
    assert statuses.count("ok") > 100  # it resumes once the history covers the delay
    assert frozen_moved == 0
    assert worst <= 1e-10, worst  # a dropped entry's remainder: its length to 1e-9 of the piece (erg.delay.SNAP)


def test_the_single_precision_build_flies_the_delay(lib_float):
    """-DERG_REAL=float: the same flight as erg.Governor to float accuracy (free-running: a few steps
    at the wall's margin take another halving), the same statuses."""
    for seed in (11, 5):
        r = fly_both(six_state(UNEQUAL), lib_float, 240, jitter=0.3, seed=seed)
        assert np.mean([a == c for a, c in zip(r["status_py"], r["status_c"])]) >= 0.95
        dv = np.max(np.abs(r["c"] - r["py"]), axis=1)
        assert np.median(dv) < 1e-5 and dv.max() < 5e-3, (np.median(dv), dv.max())


def test_single_precision_rounding_never_certifies_a_crossing_of_the_predicted_state(lib_float):
    """Every accepted float step satisfies Gamma(v) - V(z, v) >= 0 in double, z the exact prediction
    (erg.delay in double over the references the float runtime applied): the rounding bound covers
    the prediction (erg.c, dl_predict)."""
    b = six_state(UNEQUAL)
    mg = erg.margins.Margins.from_bundle(b)
    c = erg_c.CGovernor(b, lib_float)
    v0 = np.array([0.0, 0.0, -1.0])
    c.reset(v0)
    ref = DelayPredictor(b.A, b.E, b.e0, b.input_delay)
    ref.reset(v0)
    plant = DelayedPlant(b, b.input_delay, v0)
    rng = np.random.default_rng(9)
    v_prev, worst, accepted, farthest = v0.copy(), np.inf, 0, -np.inf
    for k in range(300):
        dt = 0.01 * (1.0 + 0.3 * rng.uniform(-1.0, 1.0)) if k else 0.01
        if k:
            plant.advance(dt)
        farthest = max(farthest, float(plant.x[0]))
        x = plant.measure() + 1e-4 * rng.standard_normal(6)
        sent = c.step(x, np.array([2.0, 0.4, -1.2]) if k < 200 else np.array([-0.5, 0.0, -1.0]), dt)
        plant.send(sent)
        ref.push(dt, v_prev)
        v = c.delay_state["v"]
        if c.status == "ok" and c.diagnostics.step_fraction > 0:
            accepted += 1
            z = ref.predict(x)
            gam, V = mg.gamma(v), mg.lyapunov(z, v)
            worst = min(worst, float(np.min((gam - V) / (1.0 + np.abs(gam) + np.abs(V)))))
        v_prev = v.copy()
    assert accepted > 100
    assert worst >= 0.0, worst
    assert worst < 1e-3  # the margin was nearly used up: the check is not of a drone far from the wall
    assert 0.3 < farthest < 0.5
