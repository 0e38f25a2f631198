"""N4SID follows the scikit-learn estimator protocol (issue 15): get_params / set_params /
__repr__ / sklearn.base.clone, and fit on plain arrays (one or a list of segments)."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone

from sysid.data.dataset import IOData
from sysid.errors import IdentificationError, ParameterError
from sysid.identification.n4sid import N4SID
from sysid.identification.realization import c2d_zoh

DT = 1.0 / 100.0


def _segment(seed: int, n: int = 1500):
    """A damped second-order position loop per axis (x, y, z), driven by random steps; 1 mm noise."""
    rng = np.random.default_rng(seed)
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3:, :3] = -np.diag([1.8, 1.6, 1.3])
    A[3:, 3:] = -np.diag([1.1, 1.0, 1.05])
    B = np.zeros((6, 3))
    B[3:] = np.diag([1.8, 1.6, 1.3])
    Ad, Bd = c2d_zoh(A, B, DT)
    u = np.zeros((n, 3))
    for a in range(3):
        k = 0
        while k < n:
            step = int(rng.uniform(1.0, 3.0) / DT)
            u[k : k + step, a] = rng.uniform(-0.5, 0.5)
            k += step
    x = np.zeros(6)
    y = np.empty((n, 3))
    for k in range(n):
        y[k] = x[:3]
        x = Ad @ x + Bd @ u[k]
    return u, y + 1e-3 * rng.standard_normal(y.shape)


def _eig(est):
    return np.sort_complex(np.linalg.eigvals(est.model_.discrete.A))


def test_get_params_round_trips_and_deep_is_accepted():
    est = N4SID(order=6, weight="cva", horizon=12)
    p = est.get_params(deep=True)
    assert p == est.get_params(deep=False) == est.get_params()
    assert p["order"] == 6 and p["weight"] == "cva" and p["horizon"] == 12
    assert N4SID(**p).get_params() == p


def test_set_params_sets_validates_and_returns_self():
    est = N4SID()
    assert est.set_params(order=4, structure="full") is est
    assert (est.order, est.structure) == (4, "full")
    with pytest.raises(ParameterError, match="^weight: "):
        est.set_params(weight="bogus")
    assert est.weight == "moesp"  # a refused value leaves the estimator unchanged
    with pytest.raises(ParameterError, match="^colour: unknown parameter"):
        est.set_params(colour="red")


def test_repr_shows_only_non_default_params():
    assert repr(N4SID()) == "N4SID()"
    text = repr(N4SID(order=6, d_zero=False))
    assert text == "N4SID(order=6, d_zero=False)"
    assert "weight" not in text


def test_sklearn_clone_copies_params_not_the_fit():
    u, y = _segment(1)
    est = N4SID(order=6, horizon=15).fit(u, y, dt=DT)
    twin = clone(est)
    assert twin is not est and twin.get_params() == est.get_params()
    with pytest.raises(AttributeError, match="fit"):
        twin.model_
    np.testing.assert_allclose(_eig(twin.fit(u, y, dt=DT)), _eig(est), rtol=1e-12, atol=0)


def test_set_records_replaces_what_the_model_says_and_nothing_it_learned():
    with pytest.raises(AttributeError, match="fit"):
        N4SID().set_records(decisions={})
    u, y = _segment(5, 800)
    est = N4SID(order=6, horizon=15).fit(u, y, dt=DT)
    before, A = est.model_, est.A_
    decisions = {**before.decisions, "delay": {**before.decisions["delay"], "mode": "auto", "note": "elsewhere"}}
    assert est.set_records(decisions=decisions, parameters={"delay": "auto"}) is est
    after = est.model_
    assert after.decisions == decisions and after.provenance["parameters"]["delay"] == "auto"
    assert before.provenance["parameters"]["delay"] == 0  # the fitted model itself is a value: not changed
    assert {k: v for k, v in after.provenance["parameters"].items() if k != "delay"} == \
        {k: v for k, v in before.provenance["parameters"].items() if k != "delay"}
    for k in "ABCD":
        assert getattr(after.discrete, k) is getattr(before.discrete, k)
    assert after.order == before.order and est.A_ is A
    with pytest.raises(ParameterError, match="^colour: not an option"):
        est.set_records(parameters={"colour": "red"})
    assert est.model_ is after  # a refused call changes nothing


def test_fit_on_arrays_equals_fit_on_iodata():
    segs = [_segment(2), _segment(3)]
    a = N4SID(order=6, horizon=15).fit([u for u, _ in segs], [y for _, y in segs], dt=DT)
    b = N4SID(order=6, horizon=15).fit([IOData(f"s{k}", u, y, DT) for k, (u, y) in enumerate(segs)])
    np.testing.assert_allclose(_eig(a), _eig(b), rtol=1e-12, atol=0)
    np.testing.assert_allclose(a.B_, b.B_, rtol=1e-12, atol=1e-14)
    assert len(a.x0s_) == 2
    one = N4SID(order=6, horizon=15).fit(*segs[0], dt=DT)
    assert one.model_.dt == DT and len(one.x0s_) == 1
    # continuous poles of the truth: -0.5 +- 1.24j (x) etc.; every identified pole is stable and damped
    assert np.all(np.abs(_eig(one)) < 1)


def test_fit_on_arrays_refuses_bad_calls():
    u, y = _segment(4, 600)
    with pytest.raises(IdentificationError, match="^dt: .*sample period"):
        N4SID(order=6).fit(u, y)
    with pytest.raises(IdentificationError, match="^dt: must be a positive"):
        N4SID(order=6).fit(u, y, dt=-1.0)
    with pytest.raises(IdentificationError, match="^y: 2 input arrays but 1"):
        N4SID(order=6).fit([u, u], [y], dt=DT)
    with pytest.raises(IdentificationError, match="mismatched lengths"):
        N4SID(order=6).fit(u, y[:-5], dt=DT)


# -- issue 31 item 7: options are validated once, by their declarations (IdentifyOptions) -------

def test_defaults_and_converters_are_the_declared_ones():
    import inspect

    from sysid.identification.n4sid import N4SIDOptions
    from sysid.identification.stage import IdentifyOptions
    from sysid.identification.subspace import WEIGHTS
    from sysid.options import spec_of

    signature = inspect.signature(N4SID).parameters
    declared = {f.name: f for f in N4SIDOptions.option_fields()}
    assert tuple(signature) == tuple(declared)  # every estimator option is declared, none twice
    for name, f in declared.items():
        assert _same_value(signature[name].default, f.default), name
    stage = {f.name: f for f in IdentifyOptions.option_fields() if f.name in signature}
    assert set(stage) == {"order", "delay", "structure", "weight", "horizon", "dc_gain_identity", "cb_zero",
                          "enforce_stability"}
    for name, f in stage.items():  # the identify stage's declaration is the estimator's: no drift
        assert _same_value(signature[name].default, f.default), name
        assert spec_of(declared[name]) is spec_of(f), name
    assert set(spec_of(declared["weight"]).choices) == set(WEIGHTS)


def _same_value(a, b) -> bool:
    return type(a) is type(b) and a == b


@pytest.mark.parametrize("name, value, problem", [
    ("cb_zero", "no", "must be true or false"),
    ("d_zero", "no", "must be true or false"),
    ("dc_gain_identity", 1, "must be true or false"),
    ("enforce_stability", None, "must be true or false"),
    ("order_tolerance", float("nan"), "must be a finite number"),
    ("order_tolerance", -0.5, "must be >= 0"),
    ("horizon", True, "must be an integer"),
    ("max_order", True, "must be an integer"),
    ("chunk", True, "must be an integer"),
    ("max_delay", True, "must be an integer"),
    ("order", True, "must be a positive integer"),
    ("delay", False, "must be 'auto' or an integer"),
    ("weight", "bogus", "must be one of"),
])
def test_bad_option_values_are_refused_naming_the_option(name, value, problem):
    est = N4SID()
    with pytest.raises(ParameterError, match=f"^{name}: {problem}"):
        est.set_params(**{name: value})
    assert est.get_params() == N4SID().get_params()  # a refused value leaves the estimator unchanged
    est = N4SID(**{name: value})  # __init__ only stores ...
    assert getattr(est, name) is value
    u, y = _segment(5, 600)
    with pytest.raises(ParameterError, match=f"^{name}: {problem}"):  # ... fit refuses it
        est.fit(u, y, dt=DT)


def test_a_refused_set_params_leaves_the_estimator_unchanged():
    est = N4SID(order=6)
    with pytest.raises(ParameterError, match="^d_zero: "):
        est.set_params(horizon=12, d_zero="no")
    assert est.get_params() == N4SID(order=6).get_params()


def test_boolean_text_means_what_it_says():
    # "false" is truthy in Python: it used to switch the C B = 0 constraint on
    u, y = _segment(6)
    off = N4SID(order=6, horizon=15, structure="full").fit(u, y, dt=DT)
    text = N4SID(order=6, horizon=15, structure="full", cb_zero="false").fit(u, y, dt=DT)
    on = N4SID(order=6, horizon=15, structure="full", cb_zero=True).fit(u, y, dt=DT)
    assert "cb_zero" not in text.model_.decisions["constraints"] and "cb_zero" in on.model_.decisions["constraints"]
    np.testing.assert_allclose(text.B_, off.B_, rtol=1e-12, atol=1e-14)
    assert text.get_params()["cb_zero"] == "false"  # stored as given (scikit-learn) ...
    assert text.model_.provenance["parameters"]["cb_zero"] is False  # ... recorded as used


def test_numpy_scalars_are_accepted_where_python_numbers_are():
    u, y = _segment(7, 900)
    est = N4SID(order=np.int64(6), horizon=np.int64(12), order_tolerance=np.float64(0.2), d_zero=np.True_)
    assert est.fit(u, y, dt=np.float64(DT)).order_ == 6
    assert est.model_.provenance["parameters"]["horizon"] == 12


@pytest.mark.parametrize("dt", [True, "0.01", 0.0, -0.01, float("inf"), float("nan"), 0.01 + 0j, None])
def test_dt_must_be_a_positive_finite_real_number(dt):
    u, y = _segment(8, 600)
    with pytest.raises(IdentificationError, match="^dt: "):
        N4SID(order=6).fit(u, y, dt=dt)


def _bad_arrays():
    u, y = _segment(9, 600)
    nan_u = u.copy()
    nan_u[5, 1] = np.nan
    inf_y = y.copy()
    inf_y[7, 2] = np.inf
    return [
        ("complex u", (u + 1e-3j, y), r"^u: .*real.*complex"),
        ("complex y", (u, y.astype(complex)), r"^y: .*real.*complex"),
        ("bool u", (u > 0, y), r"^u: .*real.*bool"),
        ("str u", (u.astype(str), y), r"^u: .*real.*str"),
        ("object u", (u.astype(object), y), r"^u: .*real.*object"),
        ("ragged u", ([[0.0, 1.0], [2.0]], y[:2]), r"^u: "),
        ("NaN in u", (nan_u, y), r"^u: .*not finite.*sample 5, channel 1"),
        ("inf in y", (u, inf_y), r"^y: .*not finite.*sample 7, channel 2"),
        ("NaN in the second u", ([u, nan_u], [y, y]), r"^u\[1\]: .*not finite.*sample 5, channel 1"),
        ("complex second y", ([u, u], [y, y + 1j]), r"^y\[1\]: .*real.*complex"),
    ]


@pytest.mark.parametrize("case, args, match", _bad_arrays(), ids=[c for c, _, _ in _bad_arrays()])
def test_fit_arrays_must_be_finite_real_numbers(case, args, match):
    with pytest.raises(IdentificationError, match=match):
        N4SID(order=6).fit(*args, dt=DT)


def test_fit_segments_must_hold_real_numbers():
    u, y = _segment(10, 600)
    with pytest.raises(IdentificationError, match=r"^f:seg0: reference .*real.*complex"):
        N4SID(order=6).fit([IOData("f:seg0", u + 1e-3j, y, DT)])
    with pytest.raises(IdentificationError, match=r"^f:seg0: position .*real.*bool"):
        N4SID(order=6).fit([IOData("f:seg0", u, y > 0, DT)])
