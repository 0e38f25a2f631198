"""The C runtime's in-flight geofence updates and cells (erg_update_geofence, erg_init_full) against
erg.Governor, step for step and with no resynchronisation: the same v (to 1e-9), the same step
statuses, the same update status after every update and every step (ok / pending / refused,
refused ones included), the same cell, on update and cell scenarios of the linear plant."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from helpers import erg_c
from helpers.paper import PAPER_A, PAPER_B, PAPER_C, PAPER_D
from sysid.certification.families import with_families
from sysid.certification.geofence import parse_geofence
from sysid.deploy.inprocess import PAPER_WALL, certified_bundle, with_geofence


def _bundle(families=("wall/horizontal", "cylinder"), walls=(PAPER_WALL,), cells=()):
    b = certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=walls)
    return with_families(b, families=families, cells=cells)


def _room(second):
    return parse_geofence({
        "family": [{"kind": "wall", "normals": "any"}, {"kind": "cylinder"}],
        "cell": [{"name": "hall", "min": [-1.0, -1.0, -2.5], "max": [3.0, 1.0, 0.0]}, *second],
        "start": [0.0, 0.0, -1.0]}, toml_layout=True)


def _room_margin(fence, positions):
    """Per position (k, 3) [m], its largest cell margin (``Cell.margin``, every position at once): >= 0 inside the room."""
    per_cell = [np.min(positions @ np.array([w.c_hat for w in c.walls]).T + [w.d_hat for w in c.walls], axis=1)
                for c in fence.cells]
    return np.max(per_cell, axis=0)


def _agree(res):
    assert res["max_abs_dv"] <= 1e-9, res["max_abs_dv"]
    assert res["status_mismatches"] == 0 and res["update_mismatches"] == 0 and res["cell_mismatches"] == 0


def _pipe_next_to_the_drone(p):
    return [((1.0, 1.0, 0.0), 0.5, "net")], [(p[:2] + np.array([0.15, 0.0]), 0.1, "pipe")], 0.0


def test_a_pending_update_retreats_then_applies_as_in_python(lib):
    b = _bundle()
    # the update is applied about 60 steps after it is given; the drone has settled by step 900
    res = erg_c.fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: [1.5, 0.0, -1.0]}, steps=900,
                            events={120: _pipe_next_to_the_drone}, noise=1e-3, seed=1)
    _agree(res)
    assert res["updates"][0].startswith("pending")  # the pipe is too close: the old fence stays in force
    words = res["update_words"]
    assert words[120] == "pending" and words[-1] == "ok"  # ... until the state satisfies it
    assert res["statuses"]["ok"] == 900
    assert res["in_force_min_distance"].min() > 0.0  # never crosses what is in force


def test_refused_updates_change_nothing_in_c_either(lib):
    b = _bundle(families=("wall/horizontal",))
    bad = [([((0.0, 0.0, 1.0), 2.0)], [], 0.0), ([], [((1.0, 1.0), 0.1)], 0.0), ([((0.0, 0.0, 0.0), 1.0)], [], 0.0),
           ([((1.0, np.nan, 0.0), 1.0)], [], 0.0), ([], [], -1.0), ([], [], np.inf)]
    events = {10 + 5 * i: ev for i, ev in enumerate(bad)}
    events[60] = ([((1.0, 0.0, 0.0), 2.0, "front")], [], 0.0)  # then one that is certified and satisfied
    res = erg_c.fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: [1.0, 0.5, -1.0]}, steps=200, events=events)
    _agree(res)
    assert [u.split(":")[0] for u in res["updates"]] == ["refused"] * len(bad) + ["ok"]
    g = erg_c.CGovernor(b, lib)
    g.reset([0.0, 0.0, -1.0])
    g.step([0.0, 0.0, -1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0], 1 / 120)
    assert g.update_geofence([((0.0, 0.0, 1.0), 2.0)], []) == "refused"
    st = g.dynamic_state
    assert st["update_reason"] == 6 and st["update_index"] == 0 and st["m"] == 1  # ERG_R_NO_FAMILY, unchanged


@pytest.mark.parametrize("states", [6, 9])
def test_random_updates_at_random_times_agree(lib, states):
    rng = np.random.default_rng(40 + states)
    seen = set()
    for flight in range(4):  # both wall families, each with and without circulation (flights 0 and 3)
        base, p0 = erg_c.random_bundle(rng, states)
        base = dataclasses.replace(base, kappa=float(rng.uniform(1.0, 8.0)))
        fams = ("wall/horizontal", "cylinder") if flight % 2 else ("wall/any", "cylinder")
        b = with_families(base, families=fams)
        reqs = {0: p0 + rng.uniform(-1.5, 1.5, 3) * [1, 1, 0.2], 600: p0}
        res = erg_c.fly_dynamic(b, lib, p0=p0, requests=reqs, steps=1200,
                                events=erg_c.random_update_events(rng, b, 1200, n_updates=4), noise=1e-3,
                                seed=flight, circulation=0.7 if flight % 3 == 0 else 0.0)
        _agree(res)
        seen |= {u.split(":")[0] for u in res["updates"]}
    assert seen == {"ok", "pending", "refused"}, seen


@pytest.mark.parametrize("second", [
    [{"name": "wing", "min": [1.0, -1.0, -2.5], "max": [3.0, 4.0, 0.0]}],  # L-shaped
    [{"name": "wing", "min": [1.0, -1.0, -2.5], "max": [3.0, 4.0, 0.0]},   # U-shaped: three cells
     {"name": "back", "min": [-1.0, 3.0, -2.5], "max": [3.0, 4.0, 0.0]}],
])
def test_cells_route_and_switch_as_in_python(lib, second):
    fence = _room(second)
    b = _bundle(families=("wall/any", "cylinder"), walls=(), cells=fence.cells)
    far = [0.0, 3.5, -1.0] if len(second) == 2 else [2.0, 3.2, -1.0]
    # around the corner (the last cell is reached after about 1800 steps); outside every cell; back
    # (the hall again about 530 steps later)
    reqs = {0: far, 2000: [5.0, 5.0, -1.0], 2600: [0.0, 0.0, -1.0]}
    events = {2300: ([], [((2.0, 0.0), 0.1, "pipe")], 0.0)}
    res = erg_c.fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests=reqs, steps=3600, events=events, noise=1e-3)
    _agree(res)
    cells = res["cells"]
    assert cells[0] == "hall" and len(set(cells)) == 1 + len(second)  # every cell visited
    assert _room_margin(fence, res["positions"]).min() >= 0.0  # never outside the room


def test_undefined_behaviour_sanitizer_build_agrees():
    lib = erg_c.load(erg_c.build("double", flags=erg_c.UBSAN))
    rng = np.random.default_rng(77)
    base, p0 = erg_c.random_bundle(rng, 9)
    b = with_families(base, families=("wall/any", "cylinder"))
    res = erg_c.fly_dynamic(b, lib, p0=p0, requests={0: p0 + [1.0, -1.0, 0.0]}, steps=800,
                            events=erg_c.random_update_events(rng, b, 800, n_updates=5), noise=1e-3)
    _agree(res)
    fence = _room([{"name": "wing", "min": [1.0, -1.0, -2.5], "max": [3.0, 4.0, 0.0]}])
    b = _bundle(families=("wall/any", "cylinder"), walls=(), cells=fence.cells)
    res = erg_c.fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: [2.0, 3.2, -1.0]}, steps=600)
    _agree(res)
    assert res["cells"][-1] == "wing"  # the switch (about step 270) is in the sanitized flight


def test_moving_obstacles_are_in_force_at_once_and_not_a_margin_in_c(lib):
    g = erg_c.CGovernor(_bundle(), lib)
    g.reset([0.0, 0.0, -1.0])
    g.step([0.0, 0.0, -1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0], 1 / 120)
    assert g.update_geofence([], [((1.0, 1.0), 0.1, "person", 0.5)], reaction_time=0.1) == "ok"
    assert g.dynamic_state["m"] == 0 and g.moving_state["n_moving"] == 1  # pacing rule (tests/erg/test_c_moving.py)
    assert g.update_geofence([], [((1.0, 1.0), 0.1 + 0.5 * 0.1, "person")]) == "ok"  # its reach, given static
    assert g.dynamic_state["m"] == 1 and g.moving_state["n_moving"] == 0


def test_a_perturbed_update_is_caught(lib):
    b = _bundle()
    ok = erg_c.fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: [1.5, 0.0, -1.0]}, steps=600,
                           events={120: _pipe_next_to_the_drone})
    _agree(ok)
    py_only = erg_c.CGovernor(b, lib)  # the C runtime given a pipe 1 mm larger drifts away from Python
    import erg

    gov = erg.Governor(b)
    x = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])
    for g in (gov, py_only):
        g.reset(np.linalg.solve(b.C @ b.E, x[:3]))
    gov.update_geofence(cylinders=[((0.3, 0.0), 0.1, "pipe")])
    py_only.update_geofence([], [((0.3, 0.0), 0.101, "pipe")])
    dv = max(float(np.max(np.abs(gov.step(x, [1.5, 0.2, -1.0], 1 / 120) - py_only.step(x, [1.5, 0.2, -1.0], 1 / 120))))
             for _ in range(200))
    assert dv > 1e-9


def test_single_precision_updates_and_cells_follow_double(lib_float):
    b = _bundle()
    res = erg_c.fly_dynamic(b, lib_float, p0=[0.0, 0.0, -1.0], requests={0: [1.5, 0.0, -1.0]}, steps=900,
                            events={120: _pipe_next_to_the_drone})
    assert res["max_abs_dv"] < 1e-3 and res["status_mismatches"] == 0
    fence = _room([{"name": "wing", "min": [1.0, -1.0, -2.5], "max": [3.0, 4.0, 0.0]}])
    b = _bundle(families=("wall/any", "cylinder"), walls=(), cells=fence.cells)
    # the wing from about step 270, then the approach to the request along it
    res = erg_c.fly_dynamic(b, lib_float, p0=[0.0, 0.0, -1.0], requests={0: [2.0, 3.2, -1.0]}, steps=1200)
    assert res["max_abs_dv"] < 1e-3 and res["cell_mismatches"] <= 5  # the switch may come a step apart
    assert res["cells"][-1] == "wing"


def test_a_bundle_with_a_cell_wall_no_family_covers_is_refused_by_erg_init_full(lib):
    fence = _room([{"name": "wing", "min": [1.0, -1.0, -2.5], "max": [3.0, 4.0, 0.0]}])
    b = _bundle(families=("wall/any", "cylinder"), walls=(), cells=fence.cells)
    b = dataclasses.replace(b, families=tuple(f for f in b.families if f.kind == "cylinder"))
    with pytest.raises(ValueError, match="code 9"):  # ERG_E_GEOMETRY
        erg_c.CGovernor(b, lib)


def test_the_dynamic_equivalence_benchmark_runs_and_agrees(lib):
    res = erg_c.run_dynamic_equivalence(2, 2, seed=5, lib=lib, steps=600)
    assert res["steps"] == 2 * 600 + 2 * 1800 and res["flights_diverged"] == 0
    assert res["max_abs_dv"] <= 1e-9 and res["cell_switches"] >= 2
