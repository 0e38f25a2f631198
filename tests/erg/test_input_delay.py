"""Input delay by prediction (erg.delay): the governor of a delayed plant runs on the plant state
the delay will bring, so the certificates of the undelayed plant hold (docs/governor.md, Input delay).

The truth here is integrated exactly, event by event: each sent reference channel switches at
the instant it reaches the plant, at whatever (jittered) times the governor ran.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg

import erg
from erg.delay import DelayPredictor
from erg.margins import Margins
from sysid.certification.geofence import Wall
from sysid.deploy.inprocess import certified_bundle

I3, Z3 = np.eye(3), np.zeros((3, 3))
KP, KD = 6.0, 1.5  # an underdamped position loop: its overshoot is what the certificates bound
A = np.block([[Z3, I3], [-KP * I3, -KD * I3]])
B = np.vstack([Z3, KP * I3])
C = np.hstack([I3, Z3])
WALL = Wall("wall", np.array([-1.0, 0.0, 0.0]), 0.5)  # x <= 0.5
FAST = {"kappa": 100.0, "eta": 0.05, "zeta": 0.05, "delta": 0.01}


def bundle(delay):
    b = certified_bundle(A, B, C, Z3, walls=[WALL], dt=0.01, erg=FAST)
    return dataclasses.replace(b, input_delay=np.asarray(delay, dtype=float))


def propagate(x, t0, t1, events):
    """The plant state at ``t1`` from ``x`` at ``t0``; ``events`` [(time, u)] sorted: u from that time on."""
    u = None
    for te, ue in events:
        if te <= t0:
            u = ue
    cuts = sorted({t0, t1, *(te for te, _ in events if t0 < te < t1)})
    for a, b in zip(cuts[:-1], cuts[1:]):
        for te, ue in events:
            if te <= a:
                u = ue
        M = scipy.linalg.expm(np.block([[A, B], [np.zeros((3, 9))]]) * (b - a))
        x = M[:6, :6] @ x + M[:6, 6:] @ u
    return x


def fly(b, delay, steps, rng, requests, jitter=0.3):
    """Fly the governor of ``b`` on the plant delayed by ``delay`` (3,) [s], with jittered steps.

    Returns the step times, the governor's references (its own v), its model states (the
    predicted ones) and the plant's input events (for :func:`propagate`)."""
    gov = erg.Governor(b)
    v0 = np.array([0.0, 0.0, -1.0])
    gov.reset(v0)
    channels = [[(-1e9, v0[j])] for j in range(3)]  # per channel: (time it reaches the plant, value)

    def events():
        stamps = sorted({te for ch in channels for te, _ in ch})
        return [(te, np.array([[u for tt, u in ch if tt <= te][-1] for ch in channels])) for te in stamps]

    t, x = 0.0, np.r_[v0, np.zeros(3)]
    times, vs, xms, statuses = [], [], [], []
    for k in range(steps):
        p_des = requests[k * len(requests) // steps]
        dt = 0.01
        if k:
            dt = 0.01 * (1.0 + jitter * rng.uniform(-1.0, 1.0))
            x = propagate(x, t, t + dt, events())
            t += dt
        sent = gov.step(x, p_des, dt)
        times.append(t)
        vs.append(gov.v)
        xms.append(np.array(gov.diagnostics.x_model))
        statuses.append(gov.diagnostics.status)
        for j in range(3):
            channels[j].append((t + delay[j], float(sent[j])))
    return np.array(times), np.array(vs), np.array(xms), statuses, events()


REQUESTS = [np.array([2.0, 0.4, -1.2]), np.array([-0.5, -0.3, -0.8])]


@pytest.mark.parametrize("delay, jitter", [((0.03, 0.03, 0.03), 0.3), ((0.07, 0.08, 0.08), 0.0)])
def test_the_predicted_state_is_the_plant_state_one_delay_later(delay, jitter):
    """z(t) = x(t + tau) exactly: one delay, at steps jittered by 30 %; unequal delays (each channel
    sent pad_j late), at regular steps (with jitter a late channel switches up to a step off)."""
    delay = np.array(delay)
    tau = float(delay.max())
    times, vs, xms, statuses, events = fly(bundle(delay), delay, 90, np.random.default_rng(3), REQUESTS, jitter)
    x = np.r_[0.0, 0.0, -1.0, 0.0, 0.0, 0.0]
    worst, t = 0.0, 0.0
    for k, tk in enumerate(times):
        x = propagate(x, t, tk, events)
        t = tk
        truth = propagate(x, tk, tk + tau, events)
        worst = max(worst, float(np.max(np.abs(xms[k] - truth))))
    assert worst < 1e-9, worst
    assert statuses.count("ok") == len(statuses)
    assert np.ptp(vs[:, 0]) > 0.3  # the reference moved: the check is not of a drone at rest


def test_every_channel_reaches_the_plant_after_the_largest_delay():
    """Unequal delays: the channel of 70 ms is sent 10 ms late, so every v_j acts 80 ms after it was chosen."""
    delay = np.array([0.07, 0.08, 0.08])
    times, vs, _, _, events = fly(bundle(delay), delay, 40, np.random.default_rng(4), REQUESTS, 0.0)
    for k in range(5, len(times)):
        at = times[k] + 0.08 + 1e-6  # just after the reference chosen at step k reaches the plant
        u = [e for te, e in events if te <= at][-1]
        np.testing.assert_allclose(u, vs[k], rtol=0, atol=1e-12)


@pytest.mark.parametrize("tau", [0.1, 0.3])
def test_the_certified_invariant_holds_on_the_delayed_plant(tau):
    """The proof's invariant, V(x(t + tau) - x_bar(v(t))) <= Gamma(v(t)) for every constraint, on the
    true plant state, and the wall never crossed, over a request beyond the wall and back."""
    delay = np.full(3, tau)
    b = bundle(delay)
    times, vs, _, statuses, events = fly(b, delay, 160, np.random.default_rng(5), REQUESTS)
    mg = Margins.from_bundle(b)
    x = np.r_[0.0, 0.0, -1.0, 0.0, 0.0, 0.0]
    t, worst, closest = 0.0, np.inf, np.inf
    for k, tk in enumerate(times):
        x = propagate(x, t, tk, events)
        t = tk
        ahead = propagate(x, tk, tk + tau, events)
        worst = min(worst, float(np.min(mg.gamma(vs[k]) - mg.lyapunov(ahead, vs[k]))))
        closest = min(closest, 0.5 - float(x[0]))
    assert worst >= -1e-9, worst
    assert closest > 0.0
    assert max(vs[:, 0]) > 0.3  # it went for the wall


def test_predictor_history_and_output_padding():
    A1 = -np.eye(6)
    p = DelayPredictor(A1, np.vstack([I3, I3]), np.zeros(6), [0.02, 0.01, 0.0])
    assert p.tau == pytest.approx(0.02) and p.pad.tolist() == pytest.approx([0.0, 0.01, 0.02])
    p.start(np.zeros(3))
    np.testing.assert_array_equal(p.output(np.ones(3)), [1.0, 0.0, 0.0])  # y and z sent late
    p.push(0.01, np.ones(3))
    np.testing.assert_array_equal(p.output(2 * np.ones(3)), [2.0, 1.0, 0.0])
    p.push(0.01, 2 * np.ones(3))
    np.testing.assert_array_equal(p.acting(), np.ones(3))
    # no history beyond the delay and one step is kept
    for _ in range(50):
        p.push(0.01, 3 * np.ones(3))
    assert len(p._hist) <= 4
    np.testing.assert_allclose(p.predict(np.zeros(6)), 3 * (1 - np.exp(-0.02)) * np.ones(6), rtol=1e-12)
