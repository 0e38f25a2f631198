"""Merged-R identification equals the single-process N4SID fit on the same data (issue 16).

Compared are invariants, never a state basis: discrete eigenvalues (relative 1e-10),
Markov parameters C A^k B (relative to their largest, 1e-10), output offset and DC gain."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sysid.data.dataset import IOData
from sysid.errors import GramNotDefinite, IdentificationError
from sysid.identification import merged as M
from sysid.identification.bdx0 import fit_bdx0, reduce_bdx0, solve_reduced
from sysid.identification.n4sid import N4SID
from sysid.identification.realization import c2d_zoh

DT = 1.0 / 100.0
TOL = 1e-10


def _segment(seed: int, n: int = 700, offset=(0.0, 0.0, -1.0), noise: float = 1e-3):
    """Second-order position loop per axis with slight cross-coupling; random steps; ``noise`` [m] (1 mm)."""
    rng = np.random.default_rng(seed)
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3:, :3] = -np.diag([1.8, 1.6, 1.3])
    A[3:, 3:] = -np.diag([1.1, 1.0, 1.05])
    A[3, 4] = 0.05
    B = np.zeros((6, 3))
    B[3:] = np.diag([1.8, 1.6, 1.3])
    Ad, Bd = c2d_zoh(A, B, DT)
    u = np.zeros((n, 3))
    for a in range(3):
        k = 0
        while k < n:
            step = int(rng.uniform(0.8, 2.0) / DT)
            u[k : k + step, a] = rng.uniform(-0.5, 0.5)
            k += step
    x = np.concatenate([rng.uniform(-0.1, 0.1, 3), np.zeros(3)])
    y = np.empty((n, 3))
    for k in range(n):
        y[k] = x[:3]
        x = Ad @ x + Bd @ u[k]
    return u, y + np.asarray(offset) + noise * rng.standard_normal(y.shape)


@pytest.fixture(scope="module")
def logs():
    """Six 'logs' of two segments each (a log is a list of IOData)."""
    return [[IOData(f"log{k}:seg{j}", *_segment(10 * k + j), DT) for j in range(2)] for k in range(6)]


def _markov(est, k=30):
    A, B, C = est.A_, est.B_, est.C_
    out, X = [], B
    for _ in range(k):
        out.append(C @ X)
        X = A @ X
    return np.array(out)


def _assert_same(a, b):
    ea = np.sort_complex(np.linalg.eigvals(a.A_))
    eb = np.sort_complex(np.linalg.eigvals(b.A_))
    assert ea.shape == eb.shape
    # delay states are a shift register (eigenvalue 0, a Jordan block whose computed eigenvalues
    # scatter by sqrt(eps)); the dynamics are the nonzero eigenvalues
    live_a, live_b = ea[np.abs(ea) > 1e-4], eb[np.abs(eb) > 1e-4]
    assert live_a.shape == live_b.shape and live_a.size >= 6
    assert np.max(np.abs(live_a - live_b) / np.abs(live_a)) < TOL
    ma, mb = _markov(a), _markov(b)
    assert np.max(np.abs(ma - mb)) < TOL * np.max(np.abs(ma))
    np.testing.assert_allclose(b.model_.y0, a.model_.y0, rtol=TOL, atol=TOL)
    np.testing.assert_allclose(b.D_, a.D_, rtol=TOL, atol=TOL * max(1.0, np.abs(a.D_).max()))
    ga = np.array(a.model_.decisions["dc_gain"]["value"])
    gb = np.array(b.model_.decisions["dc_gain"]["value"])
    np.testing.assert_allclose(gb, ga, rtol=0, atol=TOL * np.abs(ga).max())


CASES = [
    dict(order=6, horizon=10),
    dict(order=6, horizon=10, structure="full", d_zero=False),
    dict(order={"x": 2, "y": 2, "z": 2}, horizon=10, delay=2, dc_gain_identity=True),
    dict(order=6, horizon=10, cb_zero=True, weight="cva"),
]


def _blocks(est):
    """The decisions of each identified block (per axis, or the one full block)."""
    return list(est.model_.decisions.get("per_axis", {"all": est.model_.decisions}).values())


def _factorizations(est):
    return [b["factorization"] for b in _blocks(est)]


@pytest.mark.parametrize("opts", CASES, ids=["decoupled", "full-D", "delay-dc", "cbzero-cva"])
def test_merged_fit_equals_single_process_fit(logs, opts):
    """factorization='qr' (the careful choice): each log ships its streaming-QR factor."""
    single = N4SID(**opts, factorization="qr").fit([s for log in logs for s in log])
    merged = M.fit_merged(logs, {**opts, "factorization": "qr"}, split_every=2)
    _assert_same(single, merged)
    assert _factorizations(merged) == ["qr"] * len(_factorizations(merged))
    assert merged.model_.provenance["segments"] == single.model_.provenance["segments"]
    assert merged.model_.decisions["merged"]["logs"] == len(logs)
    assert merged.x0s_ == []  # the initial states stay with their logs


@pytest.mark.parametrize("factorization", ["auto", "correlation"])
@pytest.mark.parametrize("opts", CASES, ids=["decoupled", "full-D", "delay-dc", "cbzero-cva"])
def test_merged_gram_matrices_equal_the_single_process_correlation_fit(logs, opts, factorization):
    """factorization='auto' (the merged default) or 'correlation': each log ships its Hankel Gram
    matrix, the Grams sum, and the fit equals the single-process correlation method on all
    segments, whatever the grouping."""
    single = N4SID(**opts, factorization="correlation").fit([s for log in logs for s in log])
    merged = M.fit_merged(logs, {**opts, "factorization": factorization}, split_every=2)
    _assert_same(single, merged)
    for est in (single, merged):  # the Cholesky of the Gram matrices was used, no fallback to QR
        assert _factorizations(est) == ["correlation"] * len(_factorizations(est))
    assert not any("factorization_fallback" in b for b in _blocks(merged))
    assert merged.model_.decisions["merged"]["method"].startswith("Hankel Gram matrix per log")
    contribs = [M.log_contribution(log, {**opts, "factorization": factorization}) for log in logs]
    assert {c.kind for c in contribs} == {"gram"}
    left, right = M.merge([M.merge(contribs[:4]), M.merge(contribs[4:])]), M.merge(contribs)
    for Gl, Gr in zip(left.factors, right.factors):
        assert np.max(np.abs(Gl - Gr)) < 1e-12 * np.max(np.abs(Gr)) and np.allclose(Gr, Gr.T, rtol=0, atol=0)


def test_a_gram_sum_not_safely_positive_definite_falls_back_to_the_qr_merge():
    """Logs with 0.1 um of noise: the summed Gram matrix squares a condition number of ~1e7 (the
    outputs are nearly exact functions of the states and inputs), beyond what its Cholesky factor
    can be trusted with, so the default merge takes the QR merge of the same logs, as the
    single-process correlation method falls back to QR, and says so in the decisions."""
    quiet = [[IOData(f"quiet{k}:seg{j}", *_segment(10 * k + j, noise=1e-7), DT) for j in range(2)] for k in range(3)]
    opts = dict(order=6, horizon=10)
    gram = M.merge([M.log_contribution(log, opts) for log in quiet])
    assert gram.kind == "gram"
    with pytest.raises(IdentificationError, match="^factorization: .*not safely positive definite") as info:
        M.subspace_step(gram, opts)
    assert isinstance(info.value, GramNotDefinite)
    merged = M.fit_merged(quiet, opts, split_every=2)
    assert _factorizations(merged) == ["qr"] * 3
    assert all("not safely positive definite: QR merge" in b["factorization_fallback"] for b in _blocks(merged))
    assert merged.model_.decisions["merged"]["method"].startswith("Hankel R per log")
    single = N4SID(**opts, factorization="qr").fit([s for log in quiet for s in log])
    _assert_same(single, merged)
    models, fleet = M.fit_fleet_local({"a": quiet[:2], "b": quiet[2:]}, opts)
    _assert_same(merged, fleet)
    assert all(_factorizations(m) == ["qr"] * 3 for m in models.values())


def test_default_horizon_matches_the_single_process_default(logs):
    single = N4SID(order=6, factorization="qr").fit([s for log in logs for s in log])
    merged = M.fit_merged(logs, {"order": 6})
    assert merged.model_.decisions["per_axis"]["x"]["horizon"] == single.model_.decisions["per_axis"]["x"]["horizon"]
    _assert_same(single, merged)


def test_merge_is_associative(logs):
    contribs = [M.log_contribution(log, {"order": 6, "horizon": 10}) for log in logs]
    left = M.merge([M.merge(contribs[:4]), M.merge(contribs[4:])])
    right = M.merge([contribs[0], M.merge(contribs[1:])])
    for Rl, Rr in zip(left.factors, right.factors):
        # R is unique up to the signs of its rows: compare R^T R
        np.testing.assert_allclose(Rl.T @ Rl, Rr.T @ Rr, rtol=0, atol=1e-9 * np.abs(Rl.T @ Rl).max())
    assert left.windows == right.windows and left.segments == right.segments
    assert left.logs == 6 and left.nbytes == sum(R.nbytes for R in left.factors)


def test_reduced_bdx0_equals_joint_least_squares_on_both_branches(logs):
    est = N4SID(order=6, horizon=10, factorization="qr").fit([s for log in logs for s in log])
    A = est.model_.discrete.A[np.ix_([0, 3], [0, 3])]  # a fixed (A, C): the x axis block
    C = np.array([[1.0, 0.0]])
    segs = [(np.asarray(s.u)[:, [0]], np.asarray(s.y)[:, [0]]) for log in logs for s in log]
    groups = [segs[:5], segs[5:9], segs[9:]]
    red = reduce_bdx0(A, C, groups[0]).merge(reduce_bdx0(A, C, groups[1])).merge(reduce_bdx0(A, C, groups[2]))
    assert red.segments == len(segs) and red.normal_ok
    for method, r in (("auto", red), ("qr", dataclasses.replace(red, normal_ok=False))):
        joint = fit_bdx0(A, C, segs, method=method)
        got = solve_reduced(r)
        np.testing.assert_allclose(got.B, joint.B, rtol=1e-10, atol=0)
        np.testing.assert_allclose(got.c, joint.c, rtol=1e-10, atol=0)
        assert got.x0s == ()


def test_refusals_name_the_option(logs):
    with pytest.raises(IdentificationError, match="^order: .*given order"):
        M.fit_merged(logs, {"order": "auto"})
    with pytest.raises(IdentificationError, match="^delay: "):
        M.fit_merged(logs, {"order": 6, "delay": "auto"})
    a = M.log_contribution(logs[0], {"order": 6, "horizon": 10})
    b = M.log_contribution(logs[1], {"order": 6, "horizon": 12})
    with pytest.raises(IdentificationError, match="differ in channels/horizon"):
        M.merge([a, b])
    short = [IOData("short:seg0", *_segment(99, 15), DT)]
    with pytest.raises(IdentificationError, match="^short:seg0: segment short:seg0 is too short"):
        M.log_contribution(short, {"order": 6, "horizon": 10})


def test_merged_fit_reads_measured_samples_only(logs):
    """A log whose mocap lost the body (IOData.measured False over 0.3 s): the merged fit uses its
    complete stretches, so whatever fills the gap (here 7 m of nonsense) changes nothing."""
    opts = dict(order=6, horizon=10)

    def gapped(fill):
        out = []
        for log in logs:
            segs = []
            for s in log:
                measured = np.ones(s.y.shape[0], bool)
                measured[300:330] = False
                y = s.y.copy()
                y[~measured] = fill
                segs.append(dataclasses.replace(s, y=y, measured=measured))
            out.append(segs)
        return out

    a = M.fit_merged(gapped(7.0), opts, split_every=2)
    b = M.fit_merged(gapped(-3.0), opts, split_every=2)
    _assert_same(a, b)
    names = a.model_.provenance["segments"]
    assert all("@" in n for n in names) and len(names) == 2 * 2 * len(logs)  # two stretches a segment
    stretches = M.measured_only([s for log in gapped(7.0) for s in log])
    _assert_same(N4SID(**opts, factorization="qr").fit(stretches), a)
