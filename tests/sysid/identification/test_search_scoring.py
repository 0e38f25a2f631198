"""The candidates of the order and delay searches are scored as before issue 28's speed-ups: one
simulation per held-out segment (``fitted_response``) instead of two, a fold's orders fitted in one
joint least squares, every AIC from the normal equations instead of simulations, the model at a
searched delay taking its order from the delay search's candidates there and its Hankel Gram matrices
from the search's.  The choices are those of the reference scoring."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.errors import IdentificationError, ParameterError
from sysid.identification.bdx0 import estimate_x0_segment, fit_bdx0, fitted_response, simulate_segment
from sysid.identification.n4sid import N4SID
from sysid.identification.order import Candidate, aic, nrmse_fit
from sysid.identification.realization import c2d_zoh, check_real_log

DT = 0.01
DELAYS = (3, 1)


class Reference(N4SID):
    """N4SID scoring every candidate the way it did before: order by order (no joint least squares of
    a fold's orders), the AIC from a simulation of every fitting segment, and the held-out initial
    state, then a second simulation from it."""

    def _candidates(self, sub, orders, fit_segs, val_segs, dt, label):
        return {n: self._candidate(sub, n, fit_segs, val_segs, dt, label) for n in orders}

    def _candidate(self, sub, n, fit_segs, val_segs, dt, label):
        A, C, stable = self._candidate_ac(sub, n)  # the candidate's (A, C) as N4SID makes it
        try:
            check_real_log(A, source=f"axis {label}")
            r, _ = self._ls(A, C, fit_segs, dt, label)
        except (IdentificationError, np.linalg.LinAlgError, ValueError) as exc:
            return Candidate(n, float("nan"), float("inf"), stable, False, str(exc))
        ss = sum(float(np.sum((y - simulate_segment(A, r.B, C, r.D, r.c, u, x0)) ** 2))
                 for (u, y), x0 in zip(fit_segs, r.x0s))
        count = sum(y.size for _, y in fit_segs)
        fits = []
        for u, y in val_segs:
            x0 = estimate_x0_segment(A, r.B, C, r.D, r.c, u, y)
            fits.append(nrmse_fit(y, simulate_segment(A, r.B, C, r.D, r.c, u, x0)))
        m = fit_segs[0][0].shape[1]
        return Candidate(n, float(np.nanmean(fits)) if fits else float("nan"),
                         aic(ss, count, n * (m + 1) + n * len(fit_segs)), stable)


@pytest.fixture(scope="module")
def flights():
    """Three flights of two second-order axes with position and velocity references
    (``u = [r_x, r_y, v_x, v_y]``), inputs reaching x 3 samples late and y 1, 1 mm noise."""
    A = np.array([[0.0, 1.0], [-6.0, -4.0]])
    B = np.array([[0.0, 0.0], [6.0, 4.0]])
    Ad, Bd = c2d_zoh(A, B, DT)
    rng = np.random.default_rng(28)
    out = []
    for _ in range(3):
        r = np.repeat(rng.uniform(-0.5, 0.5, size=(30, 2)), 60, axis=0)
        u = np.hstack([r, np.gradient(r, DT, axis=0).clip(-2, 2)])
        y = np.empty((r.shape[0], 2))
        for a, d in enumerate(DELAYS):
            x = np.zeros(2)
            for k in range(r.shape[0]):
                y[k, a] = x[0]
                x = Ad @ x + Bd @ u[max(0, k - d), [a, a + 2]]
        out.append((u, y + 1e-3 * rng.normal(size=y.shape)))
    return out


def test_one_simulation_gives_the_initial_state_and_the_response(flights):
    A = np.array([[0.95, 0.1], [-0.2, 0.9]])
    B = np.array([[0.1, 0.0], [0.05, 0.02]])
    C = np.array([[1.0, 0.5]])
    D = np.zeros((1, 2))
    u, y = flights[0][0][:, [0, 2]], flights[0][1][:, :1]
    x0, y_hat = fitted_response(A, B, C, D, np.array([0.1]), u, y)
    x0_ref = estimate_x0_segment(A, B, C, D, np.array([0.1]), u, y)
    np.testing.assert_allclose(x0, x0_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y_hat, simulate_segment(A, B, C, D, np.array([0.1]), u, x0_ref), rtol=0, atol=1e-12)


def test_delay_and_order_auto_choose_what_the_reference_scoring_chooses(flights):
    opts = dict(order="auto", structure="decoupled", delay="auto", max_delay=5, max_order=3, horizon=10)
    fast = N4SID(**opts).fit([u for u, _ in flights], [y for _, y in flights], dt=DT)
    ref = Reference(**opts).fit([u for u, _ in flights], [y for _, y in flights], dt=DT)
    assert fast.delay_ == ref.delay_ == {"x": 3, "y": 1}
    for axis in "xy":
        _same_search(fast.model_.decisions["per_axis"][axis], ref.model_.decisions["per_axis"][axis])
    np.testing.assert_allclose(fast.A_, ref.A_, rtol=0, atol=1e-12)


def test_a_searched_delay_gives_the_model_its_order_and_the_fit_at_that_delay(flights):
    """With delay auto the order is the one the delay was chosen with (the delay search's candidates at
    the chosen delay: the same held-out fits and AICs), and the model is the fit at that delay and
    order given, though its Hankel Gram matrices come from the delay search's.  Two axes, whose
    delays and orders are given per axis (x and y: the data's axes)."""
    opts = dict(order="auto", structure="decoupled", delay="auto", max_delay=5, max_order=3, horizon=10)
    us, ys = [u for u, _ in flights], [y for _, y in flights]
    auto = N4SID(**opts).fit(us, ys, dt=DT)
    assert auto.delay_ == dict(zip("xy", DELAYS))
    orders = {}
    for axis, delay in auto.delay_.items():
        dec = auto.model_.decisions["per_axis"][axis]
        row = next(c for c in dec["delay"]["candidates"] if c["delay"] == delay)
        assert row["order"] == dec["order"]["chosen"]
        chosen = next(c for c in dec["order"]["candidates"] if c["order"] == row["order"])
        assert chosen["heldout_fit"] == row["heldout_fit"] and np.isfinite(chosen["aic"])
        assert dec["order"]["internal_validation"] == dec["delay"]["internal_validation"]
        orders[axis] = row["order"]
    given = N4SID(**{**opts, "delay": dict(auto.delay_), "order": orders}).fit(us, ys, dt=DT)
    assert given.model_.decisions["delay"]["mode"] == "given" and given.delay_ == auto.delay_
    for name in ("A_", "B_", "C_", "D_"):
        np.testing.assert_allclose(getattr(auto, name), getattr(given, name), rtol=0, atol=1e-9)
    with pytest.raises(ParameterError, match=r"^delay: per-axis delay needs exactly the axes \['x', 'y'\]"):
        N4SID(**{**opts, "delay": {"x": 1, "y": 2, "z": 3}}).fit(us, ys, dt=DT)


def _same_search(got, want):
    assert got["order"]["chosen"] == want["order"]["chosen"]
    f, r = got["delay"]["candidates"], want["delay"]["candidates"]
    assert len(f) == 6 and [c["order"] for c in f] == [c["order"] for c in r]
    np.testing.assert_allclose([c["heldout_fit"] for c in f], [c["heldout_fit"] for c in r], rtol=0, atol=1e-9)
    # the order search at the chosen delay still reports every candidate's AIC, as the reference does
    # (its residual from the least squares' normal equations, the reference's from simulations)
    f, r = got["order"]["candidates"], want["order"]["candidates"]
    np.testing.assert_allclose([c["aic"] for c in f], [c["aic"] for c in r], rtol=1e-9)
    assert got["order"]["by_aic"] == want["order"]["by_aic"]
    np.testing.assert_allclose([c["heldout_fit"] for c in f], [c["heldout_fit"] for c in r], rtol=0, atol=1e-9)


def test_the_least_squares_residual_is_the_simulated_one(flights):
    A = np.array([[0.97, 0.05], [-0.1, 0.92]])
    C = np.array([[1.0, 0.0]])
    segs = [(u[:, [0, 2]], y[:, :1]) for u, y in flights]
    r = fit_bdx0(A, C, segs)
    ss = sum(float(np.sum((y - simulate_segment(A, r.B, C, r.D, r.c, u, x0)) ** 2)) for (u, y), x0 in zip(segs, r.x0s))
    assert r.residual_ss == pytest.approx(ss, rel=1e-9)


def test_the_held_out_fit_on_the_candidates_modal_form_is_the_same(flights):
    """A candidate's held-out fit reuses the eigendecomposition of its modal form (formed for its least
    squares) and gives the same numbers as computing it again; an ill-conditioned form is not used."""
    from sysid.identification.bdx0 import modal_form
    from sysid.identification.order import heldout_fit

    A = np.array([[0.95, 0.1], [-0.2, 0.9]])
    B = np.array([[0.1, 0.0], [0.05, 0.02]])
    C = np.array([[1.0, 0.5]])
    u, y = flights[1][0][:, [0, 2]], flights[1][1][:, :1]
    args = (A, B, C, np.zeros((1, 2)), np.array([0.1]), u, y)
    np.testing.assert_array_equal(heldout_fit(*args, modal=modal_form(A, C)), heldout_fit(*args))
    J = np.array([[0.9, 1.0], [0.0, 0.9]])  # a Jordan block: no modal form, the fallback answers
    assert not modal_form(J, C).ok
    np.testing.assert_array_equal(heldout_fit(J, *args[1:], modal=modal_form(J, C)), heldout_fit(J, *args[1:]))
