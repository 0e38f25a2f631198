"""Missing outputs (sysid.identification.missing): the smoother fill, predictions and initial states
from measured samples only, and the refit loop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sysid.data.dataset import IOData
from sysid.identification import missing
from sysid.identification.model import Matrices, StateSpaceModel

DT = 0.01


def _model(with_k: bool = True) -> StateSpaceModel:
    """Two decoupled position loops (states p, v per axis) in innovation form, y0 = hover offset."""
    A = np.zeros((4, 4))
    B = np.zeros((4, 2))
    for a, (kp, kd) in enumerate([(4.0, 3.0), (9.0, 4.0)]):
        i = 2 * a
        A[i : i + 2, i : i + 2] = np.eye(2) + DT * np.array([[0.0, 1.0], [-kp, -kd]])
        B[i + 1, a] = DT * kp
    C = np.zeros((2, 4))
    C[0, 0] = C[1, 2] = 1.0
    K = np.array([[0.6, 0.0], [3.0, 0.0], [0.0, 0.5], [0.0, 2.0]]) if with_k else None
    Re = np.diag([1e-6, 4e-6]) if with_k else None
    return StateSpaceModel(dt=DT, discrete=Matrices(A, B, C, np.zeros((2, 2))), continuous=None, K=K,
                           noise_cov=Re, u0=np.zeros(2), y0=np.array([0.1, -1.0]), inputs=("ref_x", "ref_y"),
                           outputs=("x", "y"))


def _data(model, n=400, seed=0, gaps=((52, 75), (151, 170), (262, 290))):
    """Steps of the reference, the innovation-form output, and a mask with three gaps on the edges."""
    rng = np.random.default_rng(seed)
    u = np.zeros((n, 2))
    u[50:, 0], u[150:, 1], u[260:, 0] = 0.5, -0.3, -0.2
    d = model.discrete
    K = np.zeros((4, 2)) if model.K is None else model.K
    e = rng.multivariate_normal(np.zeros(2), np.diag([1e-6, 4e-6]), n)
    x, y = np.array([0.0, 0.0, 0.0, 0.0]), np.empty((n, 2))
    for t in range(n):
        y[t] = d.C @ x + e[t] + model.y0
        x = d.A @ x + d.B @ u[t] + K @ e[t]
    measured = np.ones(n, bool)
    for a, b in gaps:
        measured[a:b] = False
    return u, y, measured


def _brute_force_fill(model, u, y, measured):
    """The same least-squares problem, built column by column from StateSpaceModel.predict (an independent path)."""
    miss = np.flatnonzero(~measured)
    W = np.linalg.inv(np.linalg.cholesky(model.noise_cov))
    n, p = model.order, y.shape[1]
    base = np.where(measured[:, None], y, 0.0)

    def errors(values, x0):
        yy = base.copy()
        yy[miss] = values.reshape(-1, p)
        return ((yy - model.predict(u, yy, 1, x0)) @ W.T).reshape(-1)

    zero_v, zero_x = np.zeros(miss.size * p), np.zeros(n)
    e0 = errors(zero_v, zero_x)
    cols = [errors(np.eye(miss.size * p)[j], zero_x) - e0 for j in range(miss.size * p)]
    cols += [errors(zero_v, np.eye(n)[j]) - e0 for j in range(n)]
    sol, *_ = np.linalg.lstsq(np.column_stack(cols), -e0, rcond=None)
    out = y.copy()
    out[miss] = sol[: miss.size * p].reshape(-1, p)
    return out


def test_the_smoother_fill_solves_the_prediction_error_least_squares_problem():
    model = _model()
    u, y, measured = _data(model)
    np.testing.assert_allclose(missing.smooth_outputs(model, u, y, measured),
                               _brute_force_fill(model, u, y, measured), rtol=0, atol=1e-9)


def test_gaps_further_apart_than_the_predictor_remembers_are_solved_apart_to_the_same_values():
    model = _model()
    u, y, measured = _data(model, n=1200, gaps=((52, 75), (500, 520), (1000, 1030)))
    np.testing.assert_allclose(missing.smooth_outputs(model, u, y, measured),
                               _brute_force_fill(model, u, y, measured), rtol=0, atol=1e-9)


@pytest.mark.parametrize("seed", range(40))
def test_the_normal_equations_from_lagged_products_are_the_jacobians(seed):
    """J'J and -J'e0 built from H's lagged products equal the Jacobian's, for gaps anywhere in the
    window, the last ones reaching past its end, with and without the initial state."""
    rng = np.random.default_rng(seed)
    p, lags, n = int(rng.integers(1, 4)), int(rng.integers(1, 30)), int(rng.integers(1, 5))
    L = int(rng.integers(lags, 120))
    H = rng.standard_normal((lags, p, p)) * (rng.random((lags, p, p)) > 0.2)
    k = int(rng.integers(1, min(L, 40) + 1))
    miss = np.arange(L - k, L) if seed % 3 == 0 else np.sort(rng.choice(L, k, replace=False))
    e0 = rng.standard_normal((L, p))
    F = rng.standard_normal((int(rng.integers(1, L + 5)), p, n)) if seed % 2 else None
    J = missing._jacobian(L, H, miss, F)
    M, rhs = missing._normal_equations(e0, H, miss, F)
    scale = np.abs((J.T @ J).toarray()).max()
    np.testing.assert_allclose(M.toarray(), (J.T @ J).toarray(), rtol=0, atol=1e-13 * scale)
    np.testing.assert_allclose(rhs, -(J.T @ e0.reshape(-1)), rtol=0, atol=1e-13 * np.abs(J.T @ e0.reshape(-1)).max())


@pytest.mark.parametrize("lags, p", [(1, 1), (2, 3), (7, 2), (300, 3)])
def test_the_lagged_products_by_fft_are_the_sums(lags, p):
    """G[d] = sum_s H[s+d]' H[s] from the correlations by FFT equals the sums, at every lag (no
    wrap-around), for a response decaying by ten orders of magnitude."""
    rng = np.random.default_rng(lags)
    H = rng.standard_normal((lags, p, p)) * np.exp(-np.arange(lags) * 23.0 / lags)[:, None, None]
    Hf = H.reshape(lags * p, p)
    want = np.stack([Hf[d * p:].T @ Hf[: (lags - d) * p] for d in range(lags)])
    np.testing.assert_allclose(missing._lagged_gram(H), want, rtol=0, atol=1e-14 * np.abs(want).max())


@pytest.mark.parametrize("N", [0, 1, 63, 64, 65, 3000])
def test_a_decaying_response_is_the_recursion_truncated_where_it_was(N):
    """C Ak^k G0 by the rows' recursion, in blocks, is the powers' recursion, stops at the same term
    (below the tolerance of the peak so far, across block edges) or at N, and a zero response is empty."""
    rng = np.random.default_rng(N)
    n, p = 6, 2
    Ak = rng.standard_normal((n, n))
    Ak *= 0.9 / np.max(np.abs(np.linalg.eigvals(Ak)))
    C = rng.standard_normal((p, n))
    for G0 in (rng.standard_normal((n, p)), np.eye(n)):
        want, G, peak = [], G0.copy(), 0.0
        for _ in range(N):
            h = C @ G
            peak = max(peak, float(np.max(np.abs(h))))
            if peak == 0.0 or np.max(np.abs(h)) < missing.IMPULSE_TOLERANCE * peak:
                break
            want.append(h)
            G = Ak @ G
        got = missing._decaying(C, Ak, G0, N)
        assert got.shape == (len(want), p, G0.shape[1]) and (N < 3000 or 64 < len(want) < 3000)
        if want:
            np.testing.assert_allclose(got, np.array(want), rtol=0, atol=1e-12 * np.abs(want).max())
    assert missing._decaying(np.zeros((p, n)), Ak, np.eye(n), N).shape == (0, p, n)


def test_the_smoother_fill_beats_a_straight_line_and_reads_no_stored_fill():
    model = _model()
    u, y, measured = _data(model)
    rng = np.random.default_rng(5)
    corrupt = np.where(measured[:, None], y, rng.normal(0.0, 10.0, y.shape))
    fill = missing.smooth_outputs(model, u, corrupt, measured)
    np.testing.assert_array_equal(fill, missing.smooth_outputs(model, u, y, measured))
    np.testing.assert_array_equal(fill[measured], y[measured])
    smooth_err = np.sqrt(np.mean((fill - y)[~measured] ** 2))
    line_err = np.sqrt(np.mean((missing.interpolate_missing(corrupt, measured) - y)[~measured] ** 2))
    assert smooth_err < 0.3 * line_err, (smooth_err, line_err)  # 1.8 mm against 8.4 mm (the noise is 1-2 mm)


def test_without_a_noise_model_the_fill_is_the_simulation_from_the_measured_initial_state():
    model = _model(with_k=False)
    u, y, measured = _data(model)
    fill = missing.smooth_outputs(model, u, y, measured)
    sim = missing.simulate_from_measured(model, u, y, measured)
    np.testing.assert_allclose(fill[~measured], sim[~measured], rtol=0, atol=1e-9)


def test_predictions_and_initial_states_use_measured_samples_only():
    model = _model()
    u, y, measured = _data(model)
    all_measured = np.ones(len(y), bool)
    np.testing.assert_allclose(missing.predict_measured(model, u, y, all_measured, 1),
                               model.predict(u, y, 1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(missing.predict_measured(model, u, y, all_measured, 10),
                               model.predict(u, y, 10), rtol=0, atol=1e-12)
    np.testing.assert_allclose(missing.estimate_x0_measured(model, u, y, all_measured),
                               model.estimate_x0(u, y), rtol=0, atol=1e-8)
    corrupt = np.where(measured[:, None], y, 99.0)
    for fn in (missing.estimate_x0_measured, missing.predictor_x0_measured):
        np.testing.assert_array_equal(fn(model, u, corrupt, measured), fn(model, u, y, measured))
    for k in (1, 10):
        np.testing.assert_array_equal(missing.predict_measured(model, u, corrupt, measured, k),
                                      missing.predict_measured(model, u, y, measured, k))


def test_a_mask_that_measures_nothing_or_has_the_wrong_shape_is_refused_naming_the_segment():
    from sysid.errors import IdentificationError

    with pytest.raises(IdentificationError, match="seg0.*no output sample is measured"):
        missing.measured_mask(np.zeros(5, bool), 5, "seg0")
    with pytest.raises(IdentificationError, match=r"seg0.*shape \(5,\)"):
        missing.measured_mask(np.ones(4, bool), 5, "seg0")


def test_the_refit_loop_records_what_it_did_and_never_reads_the_stored_fill():
    model = _model()
    segs = []
    for seed in (1, 2):
        u, y, measured = _data(model, n=1500, seed=seed)
        u[700:, 1], u[1000:, 0] = 0.4, 0.3
        y = model.simulate(u) + np.random.default_rng(seed).normal(0.0, 1e-3, y.shape)
        segs.append(IOData(f"f{seed}:seg0", u, y, DT, ("x", "y"), measured))
    opts = dict(order=4, structure="decoupled", weight="n4sid")
    est, dec = missing.fit_with_missing(segs, opts)
    assert dec["first_model"]["fitted_on"] == "complete stretches"
    assert 2 <= dec["iterations"] <= missing.MAX_ITERATIONS
    fitted_on = [h["fitted_on"] for h in dec["history"]]
    assert fitted_on[:2] == ["complete stretches", "outputs filled by the previous model"]
    assert dec["n_unmeasured"] == sum(int((~s.measured).sum()) for s in segs)
    assert dec["missing_fraction"] == pytest.approx(dec["n_unmeasured"] / 3000)
    assert np.all(missing.measured_fit(est.model_, segs) > 99.0)
    # each decoupled axis is the one of the fit on whole segments that explains its measured samples best
    whole = [h["measured_fit_percent"] for h in dec["history"] if h["fitted_on"] != "complete stretches"]
    np.testing.assert_allclose(dec["measured_fit_percent"], np.max(whole, axis=0), rtol=0, atol=1e-9)
    assert set(dec["kept"]["per_axis"]) == {"x", "y"}
    corrupt = [dataclasses.replace(s, y=np.where(s.measured[:, None], s.y, -50.0)) for s in segs]
    est2, dec2 = missing.fit_with_missing(corrupt, opts)
    np.testing.assert_array_equal(est2.A_, est.A_)
    assert dec2["history"] == dec["history"]


def test_delay_auto_is_searched_on_the_first_whole_fit_and_held_in_the_refits(monkeypatch):
    # three decoupled loops seeing the reference 2 samples late, gaps on the edges; tolerance 0: the
    # loop runs to its cap, so refits follow the first fit on whole segments
    from sysid.identification import n4sid

    A, B = np.zeros((6, 6)), np.zeros((6, 3))
    for a, (kp, kd) in enumerate([(4.0, 3.0), (9.0, 4.0), (6.0, 3.5)]):
        A[2 * a : 2 * a + 2, 2 * a : 2 * a + 2] = np.eye(2) + DT * np.array([[0.0, 1.0], [-kp, -kd]])
        B[2 * a + 1, a] = DT * kp
    C = np.zeros((3, 6))
    C[0, 0] = C[1, 2] = C[2, 4] = 1.0
    plant = StateSpaceModel(dt=DT, discrete=Matrices(A, B, C, np.zeros((3, 3))), continuous=None,
                            u0=np.zeros(3), y0=np.zeros(3), inputs=("ref_x", "ref_y", "ref_z"),
                            outputs=("x", "y", "z"))
    segs = []
    for seed in (1, 2):
        rng = np.random.default_rng(seed)
        u = np.repeat(rng.uniform(-0.5, 0.5, (26, 3)), 60, axis=0)[:1500]
        y = plant.simulate(np.vstack([np.zeros((2, 3)), u[:-2]])) + rng.normal(0.0, 1e-3, (1500, 3))
        measured = np.ones(1500, bool)
        for k in range(60, 1500, 300):
            measured[k : k + 20] = False
        segs.append(IOData(f"f{seed}:seg0", u, y, DT, ("x", "y", "z"), measured))
    fits = []  # every N4SID fit the loop runs: (its options, what it was fitted on, the estimator)

    class Recorded(n4sid.N4SID):
        def fit(self, data, *args, **kwargs):
            out = super().fit(data, *args, **kwargs)
            fits.append((self.get_params(), data, out))
            return out

    monkeypatch.setattr(n4sid, "N4SID", Recorded)
    opts = dict(order=6, structure="decoupled", weight="n4sid", delay="auto", max_delay=3)
    est, dec = missing.fit_with_missing(segs, opts, tolerance=0.0, max_iterations=4)
    monkeypatch.undo()
    assert dec["iterations"] == 4 and not dec["converged"]
    assert dec["first_model"]["fitted_on"] == "complete stretches"
    # the first model (complete stretches) only starts the fill, at delay 0: one search in all
    assert [h["delay_searched"] for h in dec["history"]] == [False, True, False, False]
    assert dec["history"][0]["delay"] == {a: 0 for a in "xyz"}
    held = fits[1][2].delay_  # the first fit on whole segments
    given = missing._as_option(held)
    assert given is not None
    assert dec["delay"]["per_axis"] == held and dec["delay"]["searched_on_iteration"] == 2
    assert [f[0]["delay"] for f in fits[:2]] == [0, "auto"]
    assert len(fits) >= 4 and all(f[0]["delay"] == given for f in fits[2:])  # no refit searches again
    assert [h["delay"] for h in dec["history"][1:]] == [held] * 3
    # a held refit is the fit with that delay given, on the same fills
    for _, data, refit in fits[2:]:
        again = n4sid.N4SID(**{**opts, "delay": given}).fit(data)
        for name in ("A_", "B_", "C_", "D_"):
            np.testing.assert_array_equal(getattr(again, name), getattr(refit, name))
    # the model returned says the delay was searched and names the delay asked for
    assert est.model_.provenance["parameters"]["delay"] == "auto"
    assert est.model_.decisions["delay"]["mode"] == "auto"
    for axis, d in est.model_.decisions["per_axis"].items():
        assert d["delay"]["chosen"] == held[axis]
        assert d["delay"]["mode"] == "auto" and len(d["delay"]["candidates"]) == 4


def test_a_held_delay_is_given_as_the_option_takes_it():
    assert missing._as_option({"x": 3, "y": 3}) == 3
    assert missing._as_option({"x": 1, "y": 0, "z": 4}) == {"x": 1, "y": 0, "z": 4}
    assert missing._as_option({"y": 0, "x": 1}) == {"x": 1, "y": 0}  # two axes: given as well
    assert missing._as_option({"x": 1, "y": 0, "z": 0, "3": 2}) is None  # an unnamed axis: searched again
