"""Several short flights kept apart (issue 23 item 1): Crazyflie-class setpoint flights with a
velocity feed-forward, each flown elsewhere in the room (:mod:`sysid.sim.multiflight`).

What is asserted is invariant: held-out fit, DC gains against the true closed loop, and what the
model says about the DC gains the flights cannot determine."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from sysid.identification.bdx0 import fit_bdx0
from sysid.identification.hankel import SegmentFactors, hankel_factor
from sysid.identification.n4sid import N4SID
from sysid.sim.multiflight import joined, multiflight
from sysid.validation.metrics import fit_percent

ORDER = {"x": 3, "y": 3, "z": 2}
HORIZON = 25
NEARLY_FILTERED = dict(leg=(1.5, 4.0), disturbance=0.05, trim=0.02, ff_tau=(0.02, 0.05), ff_lag=0.0,
                       ff_gain=(0.95, 1.0), smoothing=0.8)
"""One planner for every flight: the feed-forward is (almost) a fixed filter of the position setpoint."""
PLANNERS = dict(leg=(1.5, 4.0), disturbance=0.05, ff_tau=(0.05, 0.3), ff_lag=(0.0, 0.1), ff_gain=(0.7, 1.1))
"""Each flight's planner lags and scales its feed-forward differently: the feed-forward's own gain shows."""


def _held_out_fit(model, flight):
    x0 = model.estimate_x0(flight.u, flight.y)
    return fit_percent(flight.y, model.simulate(flight.u, x0))


def _dc(model):
    return np.array(model.decisions["dc_gain"]["value"])


@pytest.fixture(scope="module")
def nearly_filtered():
    return multiflight(0, **NEARLY_FILTERED)


def test_leave_one_out_solutions_equal_refits_without_the_segment(nearly_filtered):
    """fit_bdx0's leave-one-out (B, D) are the joint solutions of the other segments, on both paths."""
    segs = [(f.u[:, [0, 3]], f.y[:, [0]]) for f in nearly_filtered.flights[:4]]
    sub = N4SID(order=3, horizon=HORIZON)
    sub._validate()
    A, C = sub._subspace(segs, HORIZON, 2, 1).ac(3)
    for method in ("normal", "qr"):
        r = fit_bdx0(A, C, segs, method=method, leave_one_out=True)
        assert len(r.leave_one_out) == len(segs)
        for j, (B, D) in enumerate(r.leave_one_out):
            ref = fit_bdx0(A, C, segs[:j] + segs[j + 1:], method=method)
            np.testing.assert_allclose(B, ref.B, rtol=1e-4, atol=1e-6 * np.abs(ref.B).max())
    assert fit_bdx0(A, C, segs[:2], leave_one_out=True).leave_one_out == ()
    # every segment's initial state under each leave-one-out solution, and its intercept
    r = fit_bdx0(A, C, segs, leave_one_out=True)
    for j, x0s in enumerate(r.leave_one_out_x0s):
        ref = fit_bdx0(A, C, segs[:j] + segs[j + 1:])
        np.testing.assert_allclose(r.leave_one_out_c[j], ref.c, atol=1e-6)
        others = [x for k, x in enumerate(x0s) if k != j]
        for x, xr in zip(others, ref.x0s):
            np.testing.assert_allclose(x, xr, rtol=1e-4, atol=1e-6 * np.abs(xr).max())


def test_feedforward_gain_the_flights_cannot_determine_is_reported(nearly_filtered):
    """With one planner the velocity feed-forward is nearly a filtered copy of the position setpoint,
    so its steady-state gain never shows in flights kept apart: the model says so (it used to
    report a noise-driven gain, of either sign, as if it were identified)."""
    model = N4SID(order=ORDER, structure="decoupled", horizon=HORIZON).fit(list(nearly_filtered.flights[:-1])).model_
    spread = model.decisions["dc_gain"]["leave_one_segment_out"]
    assert spread["segments"] == [f.name for f in nearly_filtered.flights[:-1]]
    se = np.array(spread["standard_error"])
    assert "ref_vx -> x" in spread["undetermined"]
    assert se[0, 3] > 0.5 * abs(_dc(model)[0, 3])
    # the position gains are determined, and right (the closed loop tracks its setpoint)
    for a, axis in enumerate("xyz"):
        assert f"ref_{axis} -> {axis}" not in spread["undetermined"]
        assert se[a, a] < 0.05 and abs(_dc(model)[a, a] - 1.0) < 0.05


def test_feedforward_gain_of_varied_planners_is_determined_and_sensible():
    """Flights whose planners differ expose the feed-forward gain: flights kept apart find it with
    the sign and size of the true closed loop (1 / PID_POS_KP = 0.5 s) and call it determined."""
    mf = _planned(0)
    true = mf.dc_gain()
    model = N4SID(order=ORDER, structure="decoupled", horizon=HORIZON).fit(list(mf.flights[:-1])).model_
    spread = model.decisions["dc_gain"]["leave_one_segment_out"]
    G = _dc(model)
    for a, axis in enumerate("xyz"):
        assert f"ref_v{axis} -> {axis}" not in spread["undetermined"]
        assert 0.5 * true[a, 3 + a] < G[a, 3 + a] < 1.5 * true[a, 3 + a]


def test_per_segment_offsets_keep_flights_apart_at_least_as_good_as_joined():
    """Each flight has its own trim (2 cm per axis): with one offset per flight the full model
    identified from flights kept apart fits a held-out flight at least as well as the model of
    the same flights joined into one record (a shared offset: 8 to 9 points worse in x and y)."""
    mf = _planned(1, trim=0.02)
    train, held = list(mf.flights[:-1]), mf.flights[-1]
    apart = N4SID(order=8, structure="full", horizon=HORIZON, offsets="per-segment").fit(train).model_
    one = N4SID(order=8, structure="full", horizon=HORIZON).fit([joined(train)]).model_
    assert apart.decisions["offsets"]["mode"] == "per-segment"
    assert np.all(_held_out_fit(apart, held) >= _held_out_fit(one, held) - 0.5)


def _mean_fit(model, flights):
    """Fit per axis [%] on flights identification never saw, averaged over them (one flight's fit
    swings by several points with its own unknown trim; the mean over ten is what is compared)."""
    return np.mean([_held_out_fit(model, f) for f in flights], axis=0)


UNSEEN = 10
APART_VS_JOINED = [("decoupled", ORDER, 5, 1.0), ("full", 8, 5, 1.0), ("full", 8, 8, 2.0)]
"""(structure, order, training flights, tolerance [points]).  Measured margins (apart - joined, mean
over 10 unseen flights, seeds 0-5, benchmarks/results/multiflight.json): decoupled with 5 flights
+0.6 to +16 points; full with 5 flights +0.6 to +55 (offsets chosen per output; one choice for all
three axes cost x 5.5 and z 7.4 points in 2 of 6 seeds); full with 8 flights -1.9 (z, seed 1: the
left-out flights prefer the shared offset there, the unseen ones do not) to +19."""

SEEDS = {"decoupled": (0, 2), "full-5-flights": (3, 1), "full-8-flights": (1, 0)}
"""Two seeds of each case, not all of 0-5 (the benchmark flies those): each case's narrowest margin
(decoupled seed 0: y +0.6, offsets x, z shared and y per flight; full-5 seed 3: y +0.6, y per flight;
full-8 seed 1: z -1.9 against the 2-point tolerance, every axis shared) and the next narrowest
(decoupled seed 2: y +2.5, z per flight; full-5 seed 1: y +3.8, x per flight), or for full-8 the only
seed whose offsets are not all shared (seed 0: y per flight).  Every case thus meets both offset
choices of 'auto'; more seeds of the same case took 2.5-3 s of CPU each on the same path."""


def _planned(seed: int, n_flights: int = 6, trim: float = 0.0):
    """``multiflight(seed, **PLANNERS, trim=trim, n_flights=n_flights)``: the first ``n_flights`` of
    the most flights any test here takes of that seed and trim, simulated once per process (a run's
    flights are drawn one after the other from its generator, so they do not depend on how many follow:
    test_the_first_flights_do_not_depend_on_how_many_follow)."""
    mf = _simulated(seed, trim)
    assert n_flights <= len(mf.flights)
    return dataclasses.replace(mf, flights=mf.flights[:n_flights], centers=mf.centers[:n_flights])


@functools.lru_cache(maxsize=None)
def _simulated(seed: int, trim: float):
    most = max([6] + [case[2] + UNSEEN for case, name in zip(APART_VS_JOINED, SEEDS)
                      if trim and seed in SEEDS[name]])
    mf = multiflight(seed, **PLANNERS, trim=trim, n_flights=most)
    for f in mf.flights:  # shared by several tests: one that changed a flight in place would fail
        f.u.flags.writeable = f.y.flags.writeable = False
    return mf


def test_the_first_flights_do_not_depend_on_how_many_follow():
    """What _planned relies on, on short flights."""
    few, more = (multiflight(4, **PLANNERS, trim=0.02, seconds=2.0, n_flights=n) for n in (2, 3))
    for a, b in zip(few.flights, more.flights):
        np.testing.assert_array_equal(a.u, b.u)
        np.testing.assert_array_equal(a.y, b.y)
    np.testing.assert_array_equal(few.centers, more.centers[:2])


@pytest.mark.parametrize("structure, order, flights, tolerance, seed", [
    pytest.param(*case, seed, id=f"{name}-seed{seed}")
    for case, name in zip(APART_VS_JOINED, SEEDS) for seed in SEEDS[name]])
def test_flights_apart_at_least_as_good_as_joined(structure, order, flights, tolerance, seed):
    """Issue 23 item 1: several flights kept apart never do worse than the same flights joined into
    one record.  Each flight is flown elsewhere in the room with its own 2 cm trim, starts moving
    and carries a draft; the default offsets ('auto') choose per output between one shared offset
    and one per flight by leave-one-flight-out fit."""
    mf = _planned(seed, flights + UNSEEN, trim=0.02)
    train, unseen = list(mf.flights[:flights]), mf.flights[flights:]
    apart = N4SID(order=order, structure=structure, horizon=HORIZON).fit(train).model_
    one = N4SID(order=order, structure=structure, horizon=HORIZON).fit([joined(train)]).model_
    fa, fj = _mean_fit(apart, unseen), _mean_fit(one, unseen)
    assert np.all(fa >= fj - tolerance), f"apart {fa.round(1)} vs joined {fj.round(1)}"
    assert np.all(fa > 70.0)


def test_auto_offsets_record_the_choice_and_the_figures():
    """decisions['offsets']: what each axis got, the leave-one-flight-out fit of the candidates,
    the rule, and one line saying it; with one record there is nothing to leave out."""
    mf = _planned(1, trim=0.02)
    train = list(mf.flights[:5])
    dec = N4SID(order=ORDER, structure="decoupled", horizon=HORIZON).fit(train).model_.decisions["offsets"]
    assert dec["mode"] == "auto" and set(dec["chosen"]) == {"x", "y", "z"}
    for axis in "xyz":
        block = dec["per_block"][axis]
        cv = block["leave_one_segment_out_fit"]
        assert block["chosen"][axis] in ("estimate", "per-segment") and len(cv["estimate"]) == 1
        better = np.mean(cv["per-segment"]) > np.mean(cv["estimate"]) + 0.1
        assert block["chosen"] == {axis: "per-segment" if better else "estimate"} == {axis: dec["chosen"][axis]}
        assert len(block["candidates"]) == 2
        assert f"{axis}: one" in dec["summary"]
    assert "\n" not in dec["summary"] and dec["summary"].startswith("offsets auto: ")
    single = N4SID(order=ORDER, structure="decoupled", horizon=HORIZON).fit([joined(train)]).model_
    assert single.decisions["offsets"]["chosen"] == {"x": "estimate", "y": "estimate", "z": "estimate"}
    full = N4SID(order=8, structure="full", horizon=HORIZON).fit(train).model_.decisions["offsets"]
    assert list(full["per_block"]) == ["all"] and full["per_block"]["all"]["chosen"] == full["chosen"]
    assert len(full["per_block"]["all"]["candidates"]) == 8  # every assignment to x, y, z


@pytest.mark.parametrize("method", ["qr", "correlation"])
def test_segment_factors_of_any_set_equal_the_factor_of_its_windows(nearly_filtered, method):
    """Order selection factorizes each flight once and combines the factors per fold: the same
    L L^T as factorizing the fold's windows directly."""
    segs = [(f.u[:, [0, 3]], f.y[:, [0]]) for f in nearly_filtered.flights[:4]]
    cache = SegmentFactors(segs, 10, method=method, constant=True)
    for which in ([0, 1, 2, 3], [1, 3], [2]):
        L, J, _ = cache.factor(which)
        ref, Jr, _ = hankel_factor([segs[k] for k in which], 10, method=method, constant=True)
        assert J == Jr
        np.testing.assert_allclose(L @ L.T, ref @ ref.T, rtol=1e-9, atol=1e-9 * np.abs(ref @ ref.T).max())
