"""Frequency response (model vs Welch H1 estimate) and per-axis poles and zeros, on the appendix model."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.validation_data import appendix_dataset, true_model, wrong_order_model

from sysid.validation import plots
from sysid.validation.frequency import empirical_response, model_response, welch_length
from sysid.validation.modes import axis_modes, dominant_span
from sysid.validation.validate import validate


@pytest.fixture(scope="module")
def flights():
    return [appendix_dataset(81, name="fa"), appendix_dataset(82, n_segments=3, segment_s=60.0, name="fb")]


@pytest.fixture(scope="module")
def results(flights):
    # without the disturbance bound's linear programs: nothing here reads w (test_error_bound.py does)
    return tuple(validate(m, flights, disturbance_bound=False) for m in (true_model(flights), wrong_order_model(flights)))


def _errors(result, threshold):
    fr = result.frequency
    ratio = fr.H / model_response(result.model, fr.f)
    ok = fr.coherence >= threshold
    gain = np.abs(20 * np.log10(np.abs(ratio)))
    phase = np.abs(np.degrees(np.angle(ratio)))
    return fr, ok, gain, phase


def test_estimate_agrees_with_the_true_model_where_coherence_is_high(results):
    true, wrong = results
    fr, ok, gain, phase = _errors(true, 0.9)
    assert fr.windows >= 12
    for j in range(3):
        sel = ok[:, j]
        assert sel.sum() >= 15
        assert fr.f[sel].min() < 0.2 and fr.f[sel].max() > 1.0  # the band around the loop's bandwidth
        assert np.median(gain[sel, j]) < 0.5 and gain[sel, j].max() < 1.5  # [dB]
        assert np.median(phase[sel, j]) < 3.0 and phase[sel, j].max() < 8.0  # [deg]
    # a first-order model is far from the same estimate (the estimate is not the model's own echo)
    _, ok_w, gain_w, phase_w = _errors(wrong, 0.9)
    for j in range(3):
        assert np.median(gain_w[ok_w[:, j], j]) > 6.0 and np.median(phase_w[ok_w[:, j], j]) > 30.0
    # and the metrics say so
    agree = true.metrics()["frequency_response"]["agreement"]
    agree_w = wrong.metrics()["frequency_response"]["agreement"]
    for a in "xyz":
        assert agree[a]["max_gain_error_db"] < agree_w[a]["max_gain_error_db"] / 3


def test_coherence_is_low_without_excitation(flights):
    """A reference that never moves carries no information: coherence near zero on that axis."""
    segs = []
    for s in flights[1].io_segments():
        u = s.u.copy()
        u[:, 1] = u[0, 1]  # y reference constant
        segs.append((u, s.y))
    fr = empirical_response(segs, flights[1].dt)
    assert np.all(fr.coherence[:, 1] == 0.0) and np.all(np.isnan(fr.H[:, 1]))
    assert np.median(fr.coherence[fr.f < 1.0, 0]) > 0.8


def test_welch_length_keeps_enough_windows():
    dt = 1 / 120
    for lengths in ([9000], [4800, 4800], [30000, 500], [3000]):
        n = welch_length(lengths, dt)
        assert n & (n - 1) == 0 and n * dt <= 40.0
        windows = sum((k - n) // (n // 2) + 1 for k in lengths if k >= n)
        assert windows >= 12 or n == 128
        # the next longer window would average fewer than 12
        assert sum((k - 2 * n) // n + 1 for k in lengths if k >= 2 * n) < 12 or 2 * n * dt > 40.0


def _tf(A, B, C, D, s, i, j):
    return (C[j] @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B[:, i]) + D[j, i])


def test_axis_modes_partition_the_poles_and_find_real_zeros(results):
    m = results[0].model
    c = m.continuous
    modes = axis_modes(c.A, c.B, c.C, c.D, ("x", "y", "z"))
    eig = np.linalg.eigvals(c.A)
    got = np.concatenate([md.poles for md in modes])
    assert sorted(got, key=lambda v: (v.real, v.imag)) == pytest.approx(
        sorted(eig, key=lambda v: (v.real, v.imag)))  # decoupled: each pole on exactly one axis
    for j, md in enumerate(modes):
        assert md.poles.size == 2 and np.all(md.poles.real < 0)
        for z in md.zeros:  # a zero of axis j: the channel's transfer function vanishes there
            scale = abs(_tf(c.A, c.B, c.C, c.D, 1j * abs(z) + 0.1, j, j))
            assert abs(_tf(c.A, c.B, c.C, c.D, z, j, j)) < 1e-6 * scale
    # the discrete modes are the continuous ones mapped by z = exp(s dt)
    d = m.discrete
    dm = axis_modes(d.A, d.B, d.C, d.D, ("x", "y", "z"), continuous=False)
    for a, b in zip(modes, dm):
        assert sorted(np.exp(a.poles * m.dt), key=np.angle) == pytest.approx(sorted(b.poles, key=np.angle), abs=1e-9)
    assert dominant_span(modes) == pytest.approx(max(abs(eig)))


def test_bode_and_pole_figures(results):
    true = results[0]
    figs = plots.validation_figures(true)
    bode = figs["bode"]
    assert len(bode.axes) == 9  # gain, phase, coherence x 3 axes
    for j in range(3):
        g, ph, coh = bode.axes[j], bode.axes[3 + j], bode.axes[6 + j]
        assert g.get_xscale() == "log" and g.get_ylabel() in ("gain [dB]", "")
        model_line = next(ln for ln in g.get_lines() if ln.get_label() == "model")
        f = model_line.get_xdata()
        expect = 20 * np.log10(np.abs(model_response(true.model, f)[:, j]))
        assert np.allclose(model_line.get_ydata(), expect)
        assert coh.get_ylim()[1] <= 1.1 and coh.get_xlabel() == "frequency [Hz]"
        assert ("north", "east", "down")[j] in g.get_title()
    assert plots.FRAME_NOTE in bode.get_suptitle()
    poles = figs["poles"]
    s_ax = poles.axes[1]
    labels = [ln.get_label() for ln in s_ax.get_lines()]
    assert {"poles x", "poles y", "poles z"} <= set(labels)
    colours = {ln.get_label(): ln.get_color() for ln in s_ax.get_lines()}
    assert len({colours["poles x"], colours["poles y"], colours["poles z"]}) == 3
    # the s-plane view frames every pole of the appendix model (none is fast)
    lo, hi = s_ax.get_xlim()
    eig = np.linalg.eigvals(true.model.continuous.A)
    assert lo <= eig.real.min() and hi >= 0.0


def test_a_fast_pole_is_listed_not_framed():
    """An actuator lag at -145 rad/s in series with axis x: the view frames the dominant poles, the box
    names the fast one (it no longer squashes the others into the origin)."""
    from helpers.paper import PAPER_A, PAPER_B, PAPER_C, PAPER_D

    n = PAPER_A.shape[0]
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = PAPER_A
    A[n, n] = -145.0
    B = np.zeros((n + 1, 3))
    B[:n, 1:] = PAPER_B[:, 1:]
    B[:n, 0] = 0.0
    A[:n, n] = PAPER_B[:, 0]  # the lag's state drives axis x as its reference did
    B[n, 0] = 145.0
    C = np.hstack([PAPER_C, np.zeros((3, 1))])
    modes = axis_modes(A, B, C, PAPER_D, ("x", "y", "z"))
    assert np.min(np.abs(modes[0].poles + 145.0)) < 1e-6
    assert modes[0].poles.size == 3 and modes[1].poles.size == 2 and modes[2].poles.size == 2
    eig = np.linalg.eigvals(A)
    slow = eig[np.abs(eig) < 10]
    fig = plots.plot_poles(None, eig, None, None, modes)
    ax = fig.axes[1]
    lo, hi = ax.get_xlim()
    assert lo <= slow.real.min() and lo > -10.0  # framed on the dominant poles
    box = [t.get_text() for t in ax.texts if t.get_text().startswith("outside this view")]
    assert box and "pole x: -145 1/s" in box[0]
