"""N4SID: ground-truth recovery, invariances, step-input stress, bad input.

Truth is the seed paper's appendix model (tests/conftest.py) sampled at 120 Hz
with 1 mm output noise and paper-like step programs (tests/sysid/n4sid_data.py).
Assertions are on invariants only: eigenvalues, DC gain, Markov parameters, fit.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers.n4sid_data import DT, HOVER, rel_eig_error, segments, simulate, step_program

from sysid.data.dataset import Dataset, IOData, Segment
from sysid.errors import IdentificationError, ParameterError
from sysid.identification.n4sid import N4SID
from sysid.identification.order import nrmse_fit


@pytest.fixture(scope="module")
def truth():
    from helpers.paper import PAPER_A, PAPER_B, PAPER_C

    return PAPER_A.copy(), PAPER_B.copy(), PAPER_C.copy()


@pytest.fixture(scope="module")
def flights(truth):
    A, B, C = truth
    return segments(A, B, C, np.random.default_rng(7), n_segments=4, seconds=40.0)


@pytest.fixture(scope="module")
def fitted(flights):
    """``fitted(**options)``: ``N4SID(**options)`` fitted on ``flights[:3]``, once per module and options
    (the tests that share a fit only read it: the model is a frozen value)."""
    cache = {}

    def fit(**options):
        key = tuple(sorted(options.items()))
        if key not in cache:
            cache[key] = N4SID(**options).fit(flights[:3])
        return cache[key]

    return fit


def markov(model, k=40):
    d = model.discrete
    out, M = [], d.B
    for _ in range(k):
        out.append(d.C @ M)
        M = d.A @ M
    return np.array(out)


def dc_rel_error(model, A, B, C):
    G = -C @ np.linalg.solve(A, B)
    return float(np.abs(model.dc_gain() - G).max() / np.abs(np.diag(G)).min())


def heldout_fit(model, segs):
    fits = []
    for s in segs:
        x0 = model.estimate_x0(s.u, s.y)
        fits.append(nrmse_fit(s.y, model.simulate(s.u, x0)))
    return float(np.mean(fits))


@pytest.mark.parametrize("structure, order", [("decoupled", 6), ("full", 6), ("decoupled", "auto"), ("full", "auto")])
def test_ground_truth_recovery(truth, flights, fitted, structure, order):
    A, B, C = truth
    est = fitted(order=order, structure=structure)
    m = est.model_
    assert m.order == 6
    assert rel_eig_error(m.eigenvalues("continuous"), np.linalg.eigvals(A)) < 0.02
    assert dc_rel_error(m, A, B, C) < 0.01
    assert heldout_fit(m, flights[3:]) > 98.0
    # the realisation the flight side needs: C = [I 0], velocity second
    np.testing.assert_allclose(m.continuous.C, np.hstack([np.eye(3), np.zeros((3, 3))]), atol=1e-9)
    assert m.state_basis.startswith("position-velocity")
    # learned attributes agree with the model
    np.testing.assert_array_equal(est.A_, m.discrete.A)
    assert est.order_ == 6 and len(est.x0s_) == 3


@pytest.mark.parametrize("weight", ["moesp", "cva", "n4sid"])
def test_weightings_recover_eigenvalues(truth, weight):
    A, B, C = truth
    segs = segments(A, B, C, np.random.default_rng(11), n_segments=3, seconds=40.0, hold=(0.5, 2.0))
    m = N4SID(order=6, structure="full", weight=weight).fit(segs).model_
    assert rel_eig_error(m.eigenvalues(), np.linalg.eigvals(A)) < 0.02


def test_factorizations_agree(truth, flights):
    a = N4SID(order=6, factorization="qr").fit(flights[:3]).model_
    b = N4SID(order=6, factorization="correlation").fit(flights[:3]).model_
    np.testing.assert_allclose(markov(a), markov(b), atol=1e-7)


def test_invariant_to_state_basis_of_truth(truth, rng):
    A, B, C = truth
    T = rng.normal(size=(6, 6)) + 3 * np.eye(6)
    At, Bt, Ct = T @ A @ np.linalg.inv(T), T @ B, C @ np.linalg.inv(T)
    r1, r2 = np.random.default_rng(3), np.random.default_rng(3)
    s1 = segments(A, B, C, r1, n_segments=3, seconds=30.0)
    s2 = segments(At, Bt, Ct, r2, n_segments=3, seconds=30.0)
    np.testing.assert_allclose(s1[0].y, s2[0].y, atol=1e-9)
    for structure, order in (("full", 6), ("decoupled", 6)):
        m1 = N4SID(order=order, structure=structure).fit(s1).model_
        m2 = N4SID(order=order, structure=structure).fit(s2).model_
        np.testing.assert_allclose(np.sort_complex(m1.eigenvalues()), np.sort_complex(m2.eigenvalues()), atol=1e-6)
        np.testing.assert_allclose(markov(m1), markov(m2), atol=1e-7)


def test_segments_together_or_one_log_with_gaps(flights):
    segs = flights[:3]
    gap = 50
    parts_u, parts_y, seg_defs, k = [], [], [], 0
    for j, s in enumerate(segs):
        parts_u.append(s.u)
        parts_y.append(s.y)
        seg_defs.append(Segment(f"seg{j}", k, k + len(s.u), ("x", "y", "z")))
        k += len(s.u)
        # a gap: garbage samples that must never enter the identification
        parts_u.append(np.full((gap, 3), 9.0))
        parts_y.append(np.full((gap, 3), np.nan))
        k += gap
    u, y = np.vstack(parts_u), np.vstack(parts_y)
    n = u.shape[0]
    ds = Dataset(
        dt=DT, t=np.arange(n) * DT, position=y, quaternion=np.tile([0, 0, 0, 1.0], (n, 1)), reference=u,
        velocity=np.zeros((n, 3)), valid=np.isfinite(y[:, 0]), interpolated=np.zeros(n, bool),
        outlier=np.zeros(n, bool), segments=tuple(seg_defs), metadata={"sha256": "ab" * 32},
    )
    a = N4SID(order=6).fit(ds)
    b = N4SID(order=6).fit(ds.io_segments())
    c = N4SID(order=6).fit([IOData(s.name, s.u, s.y, s.dt) for s in segs])
    np.testing.assert_array_equal(a.A_, b.A_)
    np.testing.assert_allclose(a.A_, c.A_, atol=1e-12)
    np.testing.assert_allclose(markov(a.model_), markov(c.model_), atol=1e-12)
    # segment order does not matter either (columns of the Hankel matrix commute)
    d = N4SID(order=6).fit([segs[2], segs[0], segs[1]])
    np.testing.assert_allclose(markov(d.model_), markov(c.model_), atol=1e-8)
    np.testing.assert_allclose(d.x0s_[1], c.x0s_[0], atol=1e-6)


def test_step_input_stress_auto_beats_gap_and_stays_stable(truth):
    """Long-hold random steps: the singular-value gap picks the wrong order at a classical horizon."""
    A, B, C = truth
    rng = np.random.default_rng(5)
    segs = segments(A, B, C, rng, n_segments=4, seconds=40.0, hold=(8.0, 15.0))
    train, held = segs[:3], segs[3:]
    cases = (("full", 6, True, 8), ("decoupled", 6, True, 6), ("full", 6, False, 8))
    for structure, true_order, enforce, horizon in cases:
        opts = dict(structure=structure, horizon=horizon, enforce_stability=enforce)
        auto = N4SID(order="auto", **opts).fit(train)
        ref = N4SID(order=true_order, **opts).fit(train)
        d = auto.model_.decisions
        gaps = [d["order"]["by_gap"]] if structure == "full" else [v["order"]["by_gap"] for v in d["per_axis"].values()]
        per_block = true_order if structure == "full" else true_order // 3
        assert all(g != per_block for g in gaps), gaps  # the stress is real: the gap is misleading
        assert heldout_fit(auto.model_, held) >= heldout_fit(ref.model_, held) - 0.5
        assert np.max(np.abs(np.linalg.eigvals(auto.model_.discrete.A))) < 1


def test_dc_gain_identity_constraint(flights):
    m = N4SID(order=6, dc_gain_identity=True).fit(flights[:3]).model_
    np.testing.assert_allclose(m.dc_gain(), np.eye(3), atol=1e-8)
    assert m.decisions["dc_gain"]["constrained_to_identity"] is True
    E, e0 = m.equilibrium_map()
    np.testing.assert_allclose(m.continuous.C @ (E @ np.ones(3) + e0), np.ones(3) + m.y0, atol=1e-8)


def test_cb_zero_makes_second_block_exactly_velocity(flights):
    m = N4SID(order=6, cb_zero=True).fit(flights[:3]).model_
    c = m.continuous
    np.testing.assert_allclose(c.C @ c.B, 0, atol=1e-9)
    # x = [p; p_dot]: d/dt of the position block is the velocity block
    np.testing.assert_allclose(c.A[:3], np.hstack([np.zeros((3, 3)), np.eye(3)]), atol=1e-8)
    assert m.state_basis == "position-velocity"


def test_offsets_are_estimated(truth, rng):
    A, B, C = truth
    y0 = np.array([0.12, -0.3, 0.05])  # mocap origin offset
    segs = segments(A, B, C, rng, n_segments=3, seconds=40.0, y0=y0)
    m = N4SID(order=6).fit(segs).model_
    np.testing.assert_allclose(m.y0, y0, atol=2e-3)
    assert rel_eig_error(m.eigenvalues(), np.linalg.eigvals(A)) < 0.02
    plain = N4SID(order=6, offsets="none").fit(segs).model_
    np.testing.assert_array_equal(plain.y0, 0)


def test_feedthrough_estimated_near_zero(flights):
    m = N4SID(order=6, d_zero=False).fit(flights[:3]).model_
    assert np.abs(m.discrete.D).max() < 0.01


def test_kalman_predictor_and_noise_covariance(truth, flights, fitted):
    # output noise only: the innovations are the 1 mm measurement noise
    m = fitted(order=6, structure="decoupled").model_
    assert np.all(np.diag(m.noise_cov) > 0.5e-6) and np.all(np.diag(m.noise_cov) < 2e-6)
    s = flights[3]
    x0 = m.estimate_x0(s.u, s.y)
    e_sim = np.linalg.norm(s.y - m.simulate(s.u, x0))
    assert np.linalg.norm(s.y - m.predict(s.u, s.y, k=1, x0=x0)) < 1.1 * e_sim
    # with process noise (gusts) the predictor must beat simulation, and k-step degrades towards it
    A, B, C = truth
    segs = segments(A, B, C, np.random.default_rng(21), n_segments=4, seconds=40.0, process=2e-4)
    m = N4SID(order=6).fit(segs[:3]).model_
    s = segs[3]
    x0 = m.estimate_x0(s.u, s.y)
    e_sim = np.linalg.norm(s.y - m.simulate(s.u, x0))
    e1 = np.linalg.norm(s.y - m.predict(s.u, s.y, k=1, x0=x0))
    e30 = np.linalg.norm(s.y - m.predict(s.u, s.y, k=30, x0=x0))
    assert e1 < 0.7 * e_sim and e1 < e30
    assert np.all(np.abs(np.linalg.eigvals(m.discrete.A - m.K @ m.discrete.C)) < 1)


def test_results_before_fit_raise():
    est = N4SID()
    with pytest.raises(AttributeError, match="fit"):
        est.A_
    with pytest.raises(AttributeError, match="fit"):
        est.model_


def test_init_only_stores_options():
    est = N4SID(order="nonsense", weight="bogus")
    assert est.order == "nonsense" and est.weight == "bogus"
    with pytest.raises(ParameterError, match="^order: "):
        est.fit([])
    with pytest.raises(ParameterError, match="^weight: "):
        N4SID(weight="bogus").fit([])


def _seg(name, u, y):
    return IOData(name=name, u=u, y=y, dt=DT)


def test_bad_input_too_few_samples(flights):
    short = _seg("flight:tiny", flights[0].u[:15], flights[0].y[:15])
    with pytest.raises(IdentificationError, match="too few samples") as err:
        N4SID(order=6, horizon=10).fit([flights[0], short])
    assert "flight:tiny" in str(err.value)


def test_bad_input_constant_reference_on_an_axis(truth, rng):
    A, B, C = truth
    u = step_program(rng, 3000, axes=(0, 2))
    y = simulate(A, B, C, u, rng=rng)
    with pytest.raises(IdentificationError, match=r"input ref_y \(axis y\) is constant") as err:
        N4SID(order=6).fit([_seg("f:seg0", u, y), _seg("f:seg1", u, y)])
    assert "f:seg0" in str(err.value)


def test_bad_input_nan_names_segment_and_axis(flights):
    y = flights[1].y.copy()
    y[123, 2] = np.nan
    with pytest.raises(IdentificationError, match=r"position on axis z .* sample 123") as err:
        N4SID(order=6).fit([flights[0], _seg("f:seg1", flights[1].u, y)])
    assert "f:seg1" in str(err.value)


def test_bad_input_mismatched_lengths(flights):
    with pytest.raises(IdentificationError, match="mismatched lengths") as err:
        N4SID(order=6).fit([_seg("f:bad", flights[0].u, flights[0].y[:-5])])
    assert "f:bad" in str(err.value)


def test_continuous_model_is_exact_inverse_of_zoh(fitted):
    from sysid.identification.realization import c2d_zoh

    m = fitted(order=6, structure="decoupled").model_
    Ad, Bd = c2d_zoh(m.continuous.A, m.continuous.B, m.dt)
    np.testing.assert_allclose(Ad, m.discrete.A, atol=1e-10)
    np.testing.assert_allclose(Bd, m.discrete.B, atol=1e-10)
    assert HOVER.shape == (3,)


def test_instability_is_detected_and_enforced_or_kept_when_asked(rng):
    # a slowly diverging axis: continuous eigenvalues 0.05 and -2 (discrete 1.0004 and 0.983)
    A = np.array([[0.0, 1.0], [0.1, -1.95]])
    B = np.array([[0.0], [0.5]])
    C = np.array([[1.0, 0.0]])
    segs = []
    for s in range(3):
        u = step_program(rng, 2400, axes=(0,))[:, :1] * 0.2
        y = simulate(A, B, C, u, x0=np.zeros(2), rng=rng, noise=1e-4)
        segs.append(IOData(f"f:seg{s}", u, y, DT))
    m = N4SID(order=2).fit(segs).model_
    st = m.decisions["stability"]
    assert st["stable_as_identified"] is False and st["changed"] is True
    assert max(abs(complex(*z)) for z in st["before"]) > 1
    assert np.max(np.abs(np.linalg.eigvals(m.discrete.A))) < 1
    kept = N4SID(order=2, enforce_stability=False).fit(segs).model_
    assert kept.decisions["stability"]["changed"] is False
    assert np.max(np.abs(np.linalg.eigvals(kept.discrete.A))) > 1
    assert np.max(np.linalg.eigvals(kept.continuous.A).real) == pytest.approx(0.05, rel=0.2)
    # 'auto' returns a stable model unless enforcement is off and no order is stable
    auto = N4SID(order="auto", max_order=3).fit(segs).model_
    assert np.max(np.abs(np.linalg.eigvals(auto.discrete.A))) < 1
    asked = N4SID(order="auto", max_order=3, enforce_stability=False).fit(segs).model_
    assert np.max(np.abs(np.linalg.eigvals(asked.discrete.A))) > 1  # the truth diverges: nothing stable fits
    assert "unstable" in asked.decisions["order"]["warning"]


def test_bad_input_too_few_samples_in_total(rng):
    tiny = [_seg(f"f:s{j}", rng.normal(size=(30, 3)), rng.normal(size=(30, 3))) for j in range(2)]
    with pytest.raises(IdentificationError, match="too few samples.*Hankel columns") as err:
        N4SID(order=6, horizon=10).fit(tiny)
    assert "f:s0" in str(err.value) and "axis x" in str(err.value)


@pytest.mark.parametrize("option, value", [("factorization", "lu"), ("max_order", 0), ("structure", "diag"),
                                           ("offsets", "mean"), ("order", 0), ("horizon", 1)])
def test_bad_options_are_errors_at_fit(flights, option, value):
    with pytest.raises(ParameterError, match=f"^{option}: "):
        N4SID(**{option: value}).fit(flights[:1])


# -- order convention, reference channels, input delay ------------------------------------


def test_order_is_the_state_dimension_of_the_whole_model(flights, fitted):
    m = fitted(order=6, structure="decoupled").model_
    assert m.order == 6 and m.decisions["order"]["per_axis"] == {"x": 2, "y": 2, "z": 2}
    per = N4SID(order={"x": 2, "y": 2, "z": 1}).fit(flights[:3]).model_
    assert per.order == 5 and per.decisions["order"]["per_axis"] == {"x": 2, "y": 2, "z": 1}
    assert fitted(order=6, structure="full").model_.order == 6


@pytest.mark.parametrize("order, structure, match", [
    (7, "decoupled", r"does not split evenly.*per-axis orders, e\.g\. order x=3,y=2,z=2"),
    ({"x": 2, "y": 2}, "decoupled", r"per-axis order needs exactly the axes \['x', 'y', 'z'\] of the data; "
                                    r"unknown \[\], missing \['z'\]"),
    ({"x": 2, "w": 2}, "decoupled", r"order per axis names some of the axes x, y and z"),
    ({"x": 2, "y": 2, "z": 0}, "decoupled", r"order of axis z must be >= 1"),
    ({"x": 2, "y": 2, "z": 2}, "full", "need structure 'decoupled'"),
])
def test_bad_orders_are_refused_with_the_per_axis_form(flights, order, structure, match):
    # the per-axis form is IdentifyOptions' (``sysid identify --order x=3,y=3,z=2``), checked by its converter
    with pytest.raises(ParameterError, match="^order: .*" + match):
        N4SID(order=order, structure=structure).fit(flights[:3])


@pytest.fixture(scope="module")
def ff_flights():
    from helpers.n4sid_data import ff_segments

    return ff_segments(np.random.default_rng(21), n_segments=4, seconds=30.0)


def test_velocity_feedforward_inputs_per_axis(ff_flights):
    """Axis i gets (ref_i, ref_v_i): recovers the loop; position-only cannot."""
    from helpers.n4sid_data import FF_GAINS, ff_axis

    train, held = ff_flights[:3], ff_flights[3:]
    assert len(held) == 1
    m = N4SID(order=6).fit(train).model_
    assert m.inputs == ("ref_x", "ref_y", "ref_z", "ref_vx", "ref_vy", "ref_vz")
    assert m.n_inputs == 6 and m.order == 6
    for a, (kp, kd) in enumerate(FF_GAINS):
        A, B, C = ff_axis(kp, kd)
        rows = [a, a + 3]
        np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(m.continuous.A[np.ix_(rows, rows)])),
                                   np.sort_complex(np.linalg.eigvals(A)), rtol=0.02)
        # position DC gain 1.  The columns of r and r_v = dr/dt are not separately identifiable (only
        # G_r + s G_v is), so the test is on the joint response: the held-out fit below.
        assert m.dc_gain()[a, a] == pytest.approx(1.0, abs=0.01)
    # no cross-axis terms: decoupled
    assert np.all(m.dc_gain()[0, [1, 2, 4, 5]] == 0)
    fit_ff = heldout_fit(m, held)
    pos_only = N4SID(order=6).fit([IOData(s.name, s.u[:, :3], s.y, s.dt) for s in train]).model_
    fit_pos = heldout_fit(pos_only, [IOData(s.name, s.u[:, :3], s.y, s.dt) for s in held])
    assert fit_ff > 99.0 and fit_ff > fit_pos + 0.5
    # the position-only view of the model: same A, C; the position columns of B
    pm = m.position_model()
    assert pm.inputs == ("ref_x", "ref_y", "ref_z")
    np.testing.assert_array_equal(pm.continuous.B, m.continuous.B[:, :3])
    np.testing.assert_array_equal(pm.continuous.A, m.continuous.A)


def test_given_delay_is_states_with_zero_leading_markov_parameters():
    from helpers.n4sid_data import ff_segments

    segs = ff_segments(np.random.default_rng(5), n_segments=4, seconds=20.0, delay=3, steps=True, noise=1e-4)
    pos = [IOData(s.name, s.u[:, :3], s.y, s.dt) for s in segs]
    m = N4SID(order=6, delay=3).fit(pos[:3]).model_
    assert m.order == 6 + 3 * 3 and m.delay == {a: {"samples": 3, "seconds": pytest.approx(0.03)} for a in "xyz"}
    h = markov(m, 6)
    np.testing.assert_allclose(h[:3], 0.0, atol=1e-15)
    assert np.all(np.abs(np.diagonal(h[4], axis1=0, axis2=1)) > 1e-6)
    assert np.max(np.linalg.eigvals(m.continuous.A).real) < 0
    # a plain LTI model: the continuous chain keeps the DC gain of the identified plant
    np.testing.assert_allclose(np.diag(m.dc_gain()), 1.0, atol=0.02)
    plain = N4SID(order=6).fit(pos[:3]).model_
    # held-out error (100 - fit) at least halved by the delay states
    assert 100 - heldout_fit(m, pos[3:]) < 0.5 * (100 - heldout_fit(plain, pos[3:]))


def test_auto_delay_is_found_on_held_out_fit():
    from helpers.n4sid_data import ff_segments

    segs = ff_segments(np.random.default_rng(8), n_segments=3, seconds=15.0, delay=3, steps=True, noise=1e-4)
    pos = [IOData(s.name, s.u[:, :3], s.y, s.dt) for s in segs]
    est = N4SID(order=6, delay="auto", max_delay=5).fit(pos)
    assert est.delay_ == {"x": 3, "y": 3, "z": 3}
    dec = est.model_.decisions["per_axis"]["x"]["delay"]
    assert dec["mode"] == "auto" and [c["delay"] for c in dec["candidates"]] == list(range(6))
    fits = {c["delay"]: c["heldout_fit"] for c in dec["candidates"]}
    assert 100 - fits[3] < 0.5 * (100 - fits[0])


def test_per_axis_options_name_the_axes_the_data_has():
    """The options cannot know the data: a per-axis order or delay names any of x, y and z (in the
    axes' order, as written or as a table), and the fit checks them against the data's axes."""
    from sysid.identification.options import IdentifyOptions

    opts = IdentifyOptions(order="y=2,x=3", delay={"y": 1, "x": 4}).validated()
    assert list(opts.order.items()) == [("x", 3), ("y", 2)] and list(opts.delay.items()) == [("x", 4), ("y", 1)]
    for bad, match in (({}, "names some of the axes"), ({"x": 1, "w": 2}, "names some of the axes"),
                       ("x=1,x=2", "is written x=..,y=..,z=.."), ({"x": 0}, "order of axis x must be >= 1")):
        with pytest.raises(ParameterError, match="^order: .*" + match):
            IdentifyOptions(order=bad).validated()
