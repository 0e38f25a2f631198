"""Geofences that change in flight (erg.updates): switching, retreat, refusal, moving obstacles, cells.

Invariants asserted: margins of the constraints in force, signed distances of the true
position, statuses; never a particular trajectory.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from erg import Governor
from erg.bundle import Cylinder, Wall
from sysid.deploy.inprocess import PAPER_WALL, certified_bundle
from sysid.certification.families import with_families
from sysid.certification.geofence import parse_geofence

from helpers.paper import PAPER_A, PAPER_B, PAPER_C, PAPER_D

DT = 1.0 / 120.0


def _bundle(families=("wall/horizontal", "cylinder"), walls=(PAPER_WALL,), cylinders=(), cells=()):
    b = certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=walls, cylinders=cylinders)
    return with_families(b, families=families, cells=cells)


class Plant:
    """The appendix model at 120 Hz, exact discretisation, measured [p; p_dot] without noise."""

    def __init__(self, b, p0):
        n = b.A.shape[0]
        M = scipy.linalg.expm(np.block([[b.A, b.B], [np.zeros((3, n + 3))]]) * DT)
        self.Ad, self.Bd, self.b = M[:n, :n], M[:n, n:], b
        self.v0 = np.linalg.solve(b.C @ b.E, p0)
        self.x = b.E @ self.v0
        self.v = self.v0

    def meas(self):
        b = self.b
        return np.concatenate([b.C @ self.x, b.C @ (b.A @ self.x + b.B @ self.v)])

    def advance(self, v):
        self.v = v
        self.x = self.Ad @ self.x + self.Bd @ v
        return self.b.C @ self.x


def _fly(gov, plant, request, steps, events=()):
    """Fly; ``events`` {step: callable(gov)}; returns positions and per-step (names, margins, distances)."""
    gov.reset(plant.v0)
    events = dict(events)
    out = []
    for k in range(steps):
        if k in events:
            events[k](gov)
        v = gov.step(plant.meas(), request, DT)
        p = plant.advance(v)
        mg = gov.margins
        d = gov.diagnostics
        assert _read(gov) == (d.status, d.delta, d.active, d.cell, d.update)
        out.append((p, mg.names, mg.distance(p), d))
    return out


def _read(gov):
    """What a logging loop reads of the last step without building its diagnostics."""
    return gov.status, gov.delta, gov.active, gov.cell, gov.update


def test_the_last_steps_status_delta_active_cell_and_update_are_the_diagnostics():
    # (every flight of this module checks them at every step: _fly); here the steps it does not fly
    fence = _room()
    b = _bundle(families=("wall/any", "cylinder"), walls=(), cells=fence.cells)
    gov = Governor(b)
    assert _read(gov) == ("uninitialised", 0.0, None, None, "")
    d = gov.diagnostics
    assert _read(gov) == (d.status, d.delta, d.active, d.cell, d.update)
    plant = Plant(b, np.array([0.0, 0.0, -1.0]))
    _fly(gov, plant, np.array([0.5, 0.0, -1.0]), 5)
    for x in (np.full(6, np.nan), np.zeros(5)):
        gov.step(x, (0.5, 0.0, -1.0), DT)
        d = gov.diagnostics
        assert d.status == "invalid-input" and _read(gov) == (d.status, d.delta, d.active, d.cell, d.update)
    assert gov.update_geofence(cylinders=[((2.0, 0.0), 0.1, "pipe")]) == "ok"
    d = gov.diagnostics  # an update between steps: what a loop reading after it sees
    assert gov.update == d.update == "ok" and _read(gov) == (d.status, d.delta, d.active, d.cell, d.update)
    plain = Governor(_bundle())
    plain.reset(Plant(plain.bundle, np.array([0.0, 0.0, -1.0])).v0)
    plain.step(np.r_[0.0, 0.0, -1.0, 0.0, 0.0, 0.0], (0.0, 0.0, -1.0), DT)
    d = plain.diagnostics
    assert d.active in d.names and _read(plain) == (d.status, d.delta, d.active, None, "")


def test_an_update_the_state_satisfies_is_in_force_at_once_and_keeps_the_guarantee():
    rng = np.random.default_rng(0)
    for trial in range(6):
        b = _bundle()
        plant = Plant(b, np.array([0.0, 0.0, -1.0]))
        gov = Governor(b)
        statuses = []

        def update(g):
            p = b.C @ plant.x
            walls = []
            for i in range(int(rng.integers(1, 3))):
                a = rng.uniform(0, 2 * np.pi)
                n = np.array([np.cos(a), np.sin(a), 0.0])
                walls.append((n, float(rng.uniform(0.7, 1.5) - n @ p), f"w{i}"))
            o = p[:2] + rng.uniform(0.8, 1.5) * np.array([1.0, 0.0])
            statuses.append(g.update_geofence(walls=walls, cylinders=[(o, 0.1, "pipe")]))

        request = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), -1.0])
        log = _fly(gov, plant, request, 900, {240: update})
        assert statuses == ["ok"]  # satisfied: the new walls are >= 0.7 m away, the pipe >= 0.7 m
        for p, names, dist, d in log[241:]:
            assert set(names) >= {"pipe"}
            assert d.status == "ok" and np.min(d.margin) >= 0.0  # certified set of the new constraints
            assert np.min(dist) >= 0.0


def test_an_unsatisfied_update_retreats_then_applies_and_never_crosses_an_active_constraint():
    b = _bundle()
    plant = Plant(b, np.array([0.0, 0.0, -1.0]))
    gov = Governor(b)
    got = []
    def appear(g):  # the pipe appears 5 cm from the drone, and the net is moved closer
        o = (b.C @ plant.x)[:2] + np.array([0.15, 0.0])
        got.append(g.update_geofence(walls=[((1.0, 1.0, 0.0), 0.5, "net")], cylinders=[(o, 0.1, "pipe")]))
        got.append(o)

    ev = {120: appear}
    log = _fly(gov, plant, np.array([1.5, 0.0, -1.0]), 2400, ev)
    assert got[0].startswith("pending")
    assert "'pipe'" in got[0]
    applied = next(k for k, (_, names, _, d) in enumerate(log) if d.update == "ok" and "pipe" in names)
    assert 120 < applied < 120 + 10 * 120  # within 10 s
    for k, (p, names, dist, d) in enumerate(log):
        # every step: the constraints in force are never crossed, and their margin stays >= 0
        assert np.min(dist) >= 0.0, (k, names, dist)
        assert d.status == "ok"
    o = got[1]
    for p, *_ in log[applied:]:  # from the moment it is in force, the pipe is never entered
        assert np.hypot(*(p[:2] - o)) >= 0.1


def test_refused_updates_change_nothing_and_say_why():
    b = _bundle(families=("wall/horizontal",))
    gov = Governor(b)
    plant = Plant(b, np.array([0.0, 0.0, -1.0]))
    _fly(gov, plant, np.array([0.0, 0.0, -1.0]), 3)
    before = gov.margins.names
    cases = [
        ({"walls": [((0.0, 0.0, 1.0), 2.0)]}, "in no certified family"),
        ({"cylinders": [((1.0, 1.0), 0.1)]}, "cylinder 'cylinder0' is in no certified family"),
        ({"walls": [((0.0, 0.0, 0.0), 1.0)]}, "cannot be normalised"),
        ({"walls": [((1.0, np.nan, 0.0), 1.0)]}, "finite"),
        ({"walls": [((1.0, 0.0, 0.0), 1.0, "a"), ((0.0, 1.0, 0.0), 1.0, "a")]}, "given twice"),
        ({"walls": [((1.0, 0.0, 0.0), "one")]}, "must be a number"),
        ({"walls": [((1.0, 0.0, 0.0), 1.0, "bad\x00name")]}, "printable"),
        ({"walls": [], "reaction_time": -1.0}, "reaction_time"),
    ]
    for kwargs, needle in cases:
        status = gov.update_geofence(**kwargs)
        assert status.startswith("refused") and needle in status, status
        assert gov.diagnostics.update == "refused"
        assert gov.margins.names == before
    b0 = certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=[PAPER_WALL])  # no family at all
    assert "none: the bundle certifies no family" in Governor(b0).update_geofence(walls=[((1.0, 0.0, 0.0), 1.0)])


def test_step_is_bit_for_bit_unchanged_by_families_and_by_an_identical_update():
    rng = np.random.default_rng(4)
    walls = [Wall("net", np.array([1.0, 1.0, 0.0]), 1.0), Wall("x", np.array([-1.0, 0.2, 0.0]), 1.5)]
    cyls = [Cylinder("pipe", np.array([-0.6, 0.6]), 0.045)]
    plain = certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=walls, cylinders=cyls)
    fam = with_families(plain)
    a, c, u = Governor(plain), Governor(fam), Governor(fam)
    for g in (a, c, u):
        g.reset((0.0, 0.0, -1.0))
    for k in range(600):
        x = np.r_[rng.normal(0, 0.3, 3), rng.normal(0, 0.2, 3)]
        x[2] -= 1.0
        p = rng.uniform(-2, 2, 3)
        if k == 50:  # the same geofence again: same certificates, same arithmetic
            assert u.update_geofence(walls=walls, cylinders=cyls) == "ok"
        va, vc, vu = a.step(x, p, DT), c.step(x, p, DT), u.step(x, p, DT)
        assert np.array_equal(va, vc)
        if u.diagnostics.update == "ok":
            assert np.array_equal(va, vu)


def test_moving_obstacle_is_grown_by_its_reach_and_kept_out_of_the_margins():
    """A moving cylinder is in force at once as its grown disk, enforced by the pacing rule, not a margin."""
    from erg.updates import pacing_constants

    b = _bundle()
    gov = Governor(b)
    plant = Plant(b, np.array([0.0, 0.0, -1.0]))
    _fly(gov, plant, np.array([0.0, 0.0, -1.0]), 2)
    assert gov.update_geofence(walls=[(w.c, w.d, w.name) for w in b.walls],
                               cylinders=[((2.0, 0.0), 0.1, "person", 1.5)], reaction_time=0.2) == "ok"
    gov.step(plant.meas(), (0.0, 0.0, -1.0), DT)
    assert gov.margins.names == tuple(w.name for w in b.walls)  # the static part only
    pace, obs, tube = gov._moving
    P = next(f.P for f in b.families if f.kind == "cylinder")
    assert pace == 1.5 and tube == pytest.approx(1.5 * pacing_constants(b.A, b.C, b.E, (P,))["k"])
    ((ox, oy, R, band, name),) = obs
    assert (ox, oy, name) == (2.0, 0.0, "person")
    assert R == pytest.approx(0.1 + 1.5 * 0.2) and band == pytest.approx(tube + 1.5 * 0.2)
    # a later update without it removes it; a static cylinder (speed 0) is a margin as before
    assert gov.update_geofence(cylinders=[((2.0, 0.0), 0.1, "pillar")]) == "ok"
    gov.step(plant.meas(), (0.0, 0.0, -1.0), DT)
    assert gov._moving is None and gov.margins.names == ("pillar",)


def test_a_step_longer_than_the_tube_covers_says_so():
    from erg.updates import MOVING_DT_MAX

    b = _bundle(walls=())
    gov = Governor(b)
    plant = Plant(b, np.array([0.0, 0.0, -1.0]))
    gov.reset(plant.v0)
    gov.update_geofence(cylinders=[((3.0, 0.0), 0.1, "person", 0.2)], reaction_time=0.1)
    gov.step(plant.meas(), (0.0, 0.0, -1.0), DT)
    assert gov.diagnostics.status == "ok" and "guarantee" not in gov.diagnostics.reason
    gov.step(plant.meas(), (0.0, 0.0, -1.0), 2 * MOVING_DT_MAX)
    assert "outside the moving obstacles' guarantee" in gov.diagnostics.reason


def test_a_moving_obstacle_without_a_cylinder_family_is_refused():
    b = _bundle(families=("wall/horizontal",))
    gov = Governor(b)
    status = gov.update_geofence(cylinders=[((2.0, 0.0), 0.1, "person", 0.2)], reaction_time=0.1)
    assert status.startswith("refused:") and "person" in status and gov._moving is None


@pytest.mark.parametrize("fraction", [0.5, 0.95])
def test_a_moving_obstacle_below_the_bound_is_avoided_with_every_fix_applied(fraction):
    """An obstacle aimed 5 cm beside the hovering drone, the request pulling it back; fixes at 10 Hz."""
    from sysid.certification.moving import speed_bound

    b = _bundle(walls=())
    gov = Governor(b)
    plant = Plant(b, np.array([0.0, 0.0, -1.0]))
    tau = 0.1
    bound = speed_bound(b, tau, sighting=2.0, radius=0.1)
    assert 0.05 < bound < 1.0
    speed = fraction * bound
    fixes, worst, evaded = [], np.inf, 0
    gov.reset(plant.v0)
    gov.step(plant.meas(), (0.0, 0.0, -1.0), DT)
    for k in range(int(120 * 4.0 / speed)):
        t = k * DT
        o = np.array([-2.0 + speed * t, 0.05])
        if k % 12 == 0:
            fixes.append(gov.update_geofence(cylinders=[(o, 0.1, "person", speed)], reaction_time=tau))
        v = gov.step(plant.meas(), (0.0, 0.0, -1.0), DT)
        evaded += gov.diagnostics.evading == "person"
        p = plant.advance(v)
        worst = min(worst, np.hypot(*(p[:2] - o)) - 0.1)
    assert all(f == "ok" for f in fixes)
    assert worst > 0.0 and evaded > 0


def test_evasion_blocked_by_a_wall_holds_the_reference_inside_the_static_margins():
    """A wall right behind the drone: the static guarantee wins over the evasion (not guaranteed: pinned)."""
    b = _bundle(walls=())
    gov = Governor(b)
    plant = Plant(b, np.array([0.0, 0.0, -1.0]))
    gov.reset(plant.v0)
    wall = ((1.0, 0.0, 0.0), 0.3, "back")  # x >= -0.3, the obstacle comes from +x
    for k in range(120 * 6):
        o = np.array([1.5 - 0.2 * k * DT, 0.0])
        if k % 12 == 0:
            gov.update_geofence(walls=[wall], cylinders=[(o, 0.1, "person", 0.2)], reaction_time=0.1)
        v = gov.step(plant.meas(), (0.0, 0.0, -1.0), DT)
        d = gov.diagnostics
        if d.update == "ok":
            assert np.all(d.margin >= 0.0)
        p = plant.advance(v)
        assert p[0] >= -0.3  # never through the wall in force
    assert gov.diagnostics.evading == "person"


def _room():
    return parse_geofence({
        "family": [{"kind": "wall", "normals": "any"}, {"kind": "cylinder"}],
        "cell": [{"name": "hall", "min": [-1.0, -1.0, -2.5], "max": [3.0, 1.0, 0.0]},
                 {"name": "wing", "min": [1.0, -1.0, -2.5], "max": [3.0, 4.0, 0.0]}],
        "start": [0.0, 0.0, -1.0]}, toml_layout=True)


def test_a_request_around_the_corner_is_reached_through_the_overlap():
    fence = _room()
    b = _bundle(families=("wall/any", "cylinder"), walls=(), cells=fence.cells)
    gov = Governor(b)
    plant = Plant(b, np.array([0.0, 0.0, -1.0]))
    request = np.array([2.0, 3.2, -1.0])
    log = _fly(gov, plant, request, 120 * 30)
    cells = [d.cell for *_, d in log]
    assert cells[0] == "hall" and cells[-1] == "wing"
    switch = cells.index("wing")
    p_switch = log[switch][0]
    assert all(c.margin(p_switch) > 0 for c in fence.cells)  # switched inside the overlap
    for p, names, dist, d in log:
        assert max(c.margin(p) for c in fence.cells) >= 0.0  # never outside the room
        assert np.min(dist) >= 0.0 and np.min(d.margin) >= 0.0
    goal = b.C @ b.E @ request
    assert np.linalg.norm(log[-1][0] - goal) < 0.05


def test_an_update_with_cells_keeps_the_cell_walls():
    fence = _room()
    b = _bundle(families=("wall/any", "cylinder"), walls=(), cells=fence.cells)
    gov = Governor(b)
    plant = Plant(b, np.array([0.0, 0.0, -1.0]))
    _fly(gov, plant, np.array([0.0, 0.0, -1.0]), 3)
    assert gov.update_geofence(cylinders=[((2.0, 0.0), 0.1, "pipe")]) == "ok"
    gov.step(plant.meas(), (0.0, 0.0, -1.0), DT)
    assert "pipe" in gov.margins.names and "hall.xmin" in gov.margins.names


def test_a_retreat_without_room_keeps_the_reference_near():
    """A pending update whose offset set is empty (a 0.3 m gap: no point is delta from both walls)
    must not send the reference away (cyclic projections would drift along the gap)."""
    b = _bundle(families=("wall/any", "cylinder"), walls=())
    gov = Governor(b)
    plant = Plant(b, np.array([0.0, 0.0, -1.0]))
    n = np.array([1.0, 0.3, 0.1]) / np.linalg.norm([1.0, 0.3, 0.1])
    m = np.array([-1.0, -0.25, -0.05]) / np.linalg.norm([1.0, 0.25, 0.05])
    walls = [(n, -0.05, "a"), (m, 0.25, "b")]  # the drone 5 cm outside 'a'; 'b' 0.25 m ahead
    log = _fly(gov, plant, np.array([0.0, 0.0, -1.0]), 600, {60: lambda g: g.update_geofence(walls=walls)})
    for p, *_ in log:
        assert np.linalg.norm(p - np.array([0.0, 0.0, -1.0])) < 0.6
    assert log[-1][3].update in ("ok", "pending")
