"""Offsets chosen per output in one MIMO block (issue 23 item 1, structure 'full'): several flights
kept apart never worse than the same flights joined, from as few as five flights.

What is asserted is invariant: held-out fit, least-squares solutions against
:func:`sysid.identification.bdx0.fit_bdx0`, and the rule behind the recorded choice."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from sysid.identification.bdx0 import (_layout, _Modal, _segment_gram, OffsetProblem, estimate_x0_segment, fit_bdx0,
                                       per_segment_offsets, simulate_segment)
from sysid.identification.n4sid import OFFSETS_TOLERANCE, N4SID
from sysid.sim.multiflight import joined, multiflight
from sysid.validation.metrics import fit_percent

HORIZON = 25
PLANNERS = dict(leg=(1.5, 4.0), disturbance=0.05, ff_tau=(0.05, 0.3), ff_lag=(0.0, 0.1), ff_gain=(0.7, 1.1))
"""As benchmarks/bench_multiflight.py: each flight's planner lags and scales its feed-forward differently."""
UNSEEN = 10


@functools.lru_cache(maxsize=None)
def _flown(seed: int):
    """``multiflight(seed, **PLANNERS, trim=0.02, n_flights=5 + UNSEEN)``, once per process; its first
    five flights are those of ``n_flights=5`` (a run's flights are drawn one after the other:
    test_n4sid_multiflight.py::test_the_first_flights_do_not_depend_on_how_many_follow)."""
    mf = multiflight(seed, **PLANNERS, trim=0.02, n_flights=5 + UNSEEN)
    for f in mf.flights:  # shared by several tests: one that changed a flight in place would fail
        f.u.flags.writeable = f.y.flags.writeable = False
    return mf.flights


@functools.lru_cache(maxsize=None)
def _apart(seed: int):
    """The full model of the first five flights of :func:`_flown` kept apart (offsets 'auto'), once per process."""
    return N4SID(order=8, structure="full", horizon=HORIZON).fit(list(_flown(seed)[:5])).model_


def _mean_fit(model, flights):
    return np.mean([fit_percent(f.y, model.simulate(f.u, model.estimate_x0(f.u, f.y))) for f in flights], axis=0)


@pytest.mark.parametrize("seed", [1, 5])
def test_full_model_from_five_flights_apart_within_a_point_of_joined(seed):
    """The two seeds where one offset choice for all three axes lost against joined (x -5.5 points
    at seed 1, z -7.4 at seed 5, benchmarks/results/multiflight.json before per-output offsets):
    with the choice made per output, apart is within a point of joined on every axis."""
    train, unseen = list(_flown(seed)[:5]), _flown(seed)[5:]
    apart = _apart(seed)
    one = N4SID(order=8, structure="full", horizon=HORIZON).fit([joined(train)]).model_
    fa, fj = _mean_fit(apart, unseen), _mean_fit(one, unseen)
    assert np.all(fa >= fj - 1.0), f"apart {fa.round(1)} vs joined {fj.round(1)}"


def test_choice_is_the_best_assignment_by_the_recorded_rule():
    """decisions['offsets'] of a full block: every one of the 2^3 assignments scored, the chosen one
    the best by mean left-out fit unless it beats the shared offset by no more than the tolerance."""
    dec = _apart(1).decisions["offsets"]  # the five flights of multiflight(1, ..., n_flights=5)
    block = dec["per_block"]["all"]
    cands = block["candidates"]
    assert sorted(tuple(c["chosen"].values()) for c in cands) == sorted(
        (a, b, c) for a in ("estimate", "per-segment") for b in ("estimate", "per-segment")
        for c in ("estimate", "per-segment"))
    shared = next(c for c in cands if set(c["chosen"].values()) == {"estimate"})
    best = max(cands, key=lambda c: np.mean(c["fit"]))
    expected = best if np.mean(best["fit"]) > np.mean(shared["fit"]) + OFFSETS_TOLERANCE else shared
    assert dec["chosen"] == block["chosen"] == expected["chosen"]
    assert block["leave_one_segment_out_fit"]["chosen"] == expected["fit"]
    assert all(f"{a} one" in dec["summary"] for a in "xyz")


@pytest.fixture(scope="module")
def problem():
    segs = [(f.u, f.y) for f in _flown(1)[:5]]  # multiflight(1, ..., n_flights=5)
    est = N4SID(order=8, structure="full", horizon=HORIZON)
    est._validate()
    A, C = est._subspace(segs, HORIZON, 6, 3).ac(8)
    return A, C, segs, OffsetProblem(A, C, segs, True, [])


def test_uniform_assignments_are_the_shared_and_per_segment_least_squares(problem):
    """All shared: fit_bdx0 with an intercept; all per segment: the augmented per-segment solve --
    B, the new-flight offset, and every leave-one-out solution."""
    A, C, segs, prob = problem
    for own, ref in (((False,) * 3, fit_bdx0(A, C, segs, leave_one_out=True)),
                     ((True,) * 3, per_segment_offsets(A, C, segs, True, [], True))):
        r = prob.solve(own)
        scale = np.abs(ref.B).max()
        np.testing.assert_allclose(r.B, ref.B, atol=1e-6 * scale)
        np.testing.assert_allclose(r.c, ref.c, atol=1e-7)
        for (B, _), (Br, _), c, cr in zip(r.leave_one_out, ref.leave_one_out, r.leave_one_out_c, ref.leave_one_out_c):
            np.testing.assert_allclose(B, Br, atol=1e-6 * scale)
            np.testing.assert_allclose(c, cr, atol=1e-7)


def test_left_out_fit_from_the_gram_matrices_equals_simulating(problem):
    """The left-out fit of a mixed assignment, computed from the per-output Gram matrices, equals
    estimating each left-out segment's initial state and simulating it."""
    A, C, segs, prob = problem
    r = prob.solve((True, False, True))
    err, dev = 0.0, 0.0
    for (u, y), (B, D), c in zip(segs, r.leave_one_out, r.leave_one_out_c):
        x0 = estimate_x0_segment(A, B, C, D, c, u, y)
        err = err + np.sum((y - simulate_segment(A, B, C, D, c, u, x0)) ** 2, axis=0)
        dev = dev + np.sum((y - y.mean(axis=0)) ** 2, axis=0)
    np.testing.assert_allclose(prob.leave_one_out_fit(r), 100.0 * (1.0 - np.sqrt(err / dev)), atol=1e-6)


def test_qr_path_equals_the_normal_equations(problem):
    """When the normal equations are ill-conditioned (a shared offset next to a slow mode) the
    assignment is solved by QR of each segment's triangular factor: the same solution."""
    A, C, segs, prob = problem
    own = (False, True, False)
    r = prob.solve(own)
    qr = OffsetProblem(A, C, segs, True, [])
    qr._normal = lambda *args: None
    ref = qr.solve(own)
    np.testing.assert_allclose(r.B, ref.B, atol=1e-6 * np.abs(ref.B).max())
    np.testing.assert_allclose(r.c, ref.c, atol=1e-7)
    for (B, _), (Br, _) in zip(r.leave_one_out, ref.leave_one_out):
        np.testing.assert_allclose(B, Br, atol=1e-6 * np.abs(Br).max())


@pytest.mark.parametrize("d_zero", [True, False])
@pytest.mark.parametrize("A", [np.diag([0.9, 0.5]), np.array([[0.9, 1.0], [0.0, 0.9]])], ids=["modal", "jordan"])
def test_output_grams_sum_to_the_segment_gram(A, d_zero):
    """The per-output Gram matrices add up to fit_bdx0's Gram matrix of the segment, on the modal
    path and on the regressor path (a Jordan block has no modal form)."""
    rng = np.random.default_rng(0)
    C = np.array([[1.0, 0.0], [0.3, 1.0]])
    u, y = rng.normal(size=(300, 2)), rng.normal(size=(300, 2))
    modal = _Modal(A, C)
    offs, q = _layout(2, 2, 2, d_zero, True)
    G = _segment_gram(modal, u, y, offs, 2, q, 2, 2, d_zero, True, 1000, per_output=True)
    ref = _segment_gram(modal, u, y, offs, 2, q, 2, 2, d_zero, True, 1000)
    assert G.shape == (2,) + ref.shape
    np.testing.assert_allclose(G.sum(axis=0), ref, rtol=1e-10, atol=1e-9 * np.abs(ref).max())
