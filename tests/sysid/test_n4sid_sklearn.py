"""N4SID follows the scikit-learn estimator protocol (issue 15): get_params / set_params /
__repr__ / sklearn.base.clone, and fit on plain arrays (one or a list of segments)."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone

from sysid.data.dataset import IOData
from sysid.errors import IdentificationError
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
    with pytest.raises(IdentificationError, match="weight"):
        est.set_params(weight="bogus")
    assert est.weight == "moesp"  # a refused value leaves the estimator unchanged
    with pytest.raises(IdentificationError, match="unknown parameter.*colour"):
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
