"""Moving obstacles in the C runtime (erg_update_geofence with max_speed > 0, the pacing rule of
erg.Governor) against erg.Governor, step for step and with no resynchronisation: the same v (to
1e-9 m), the same step statuses, update statuses and evading flags (and the pacing rule's
"blocked" and "dt > MOVING_DT_MAX" notes), on head-on and crossing obstacles with fixes at 0.1 s,
an obstacle pinning the drone against a wall, and refused updates; the tube constant is the one
`sysid export-c` computes offline (bundle.h, ERG_MOVING_K)."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest

from helpers import erg_c
from helpers.paper import PAPER_A, PAPER_B, PAPER_C, PAPER_D
from erg import Governor
from erg.updates import MOVING_DT_MAX, pacing_constants
from sysid.certification.families import with_families
from sysid.certification.moving import speed_bound
from sysid.deploy.export_c import export_dir, moving_constant
from sysid.deploy.inprocess import PAPER_WALL, certified_bundle

TAU = 0.1
FIX_EVERY = 12  # steps at 120 Hz: a fix every 0.1 s
RADIUS = 0.15


def _bundle(families=("wall/horizontal", "cylinder"), walls=(PAPER_WALL,)):
    b = certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=walls)
    return with_families(b, families=families)


def _agree(res):
    assert res["max_abs_dv"] <= 1e-9, res["first_divergence"]
    assert res["status_mismatches"] == 0 and res["update_mismatches"] == 0, res["first_divergence"]
    assert res["evading_mismatches"] == 0, res["first_divergence"]


def _fixes(track, speed, steps, walls=(), extra=(), every=FIX_EVERY, dt=1 / 120):
    """Events of fly_dynamic: every `every` steps the obstacle's true centre track(t) as a fix."""
    walls = [(w.c, w.d, w.name) if hasattr(w, "c") else w for w in walls]
    return {k: (walls, [*extra, (track(k * dt), RADIUS, "person", speed)], TAU) for k in range(0, steps, every)}


def _closest(res, track, dt=1 / 120):
    t = np.arange(len(res["positions"])) * dt + dt  # position after step k
    o = np.array([track(tk) for tk in t])
    return float(np.min(np.hypot(*(res["positions"][:, :2] - o).T)) - RADIUS)


def test_the_tube_constant_is_exported_and_equals_the_python_governors():
    b = _bundle()
    P = next(f.P for f in b.families if f.kind == "cylinder")
    k, dt_max = moving_constant(b)
    assert k == pacing_constants(b.A, b.C, b.E, (P,))["k"] and dt_max == MOVING_DT_MAX
    assert 0.5 < k < 20.0
    assert moving_constant(_bundle(families=("wall/horizontal",)))[0] == -1.0  # no cylinder family


@pytest.mark.parametrize("fraction", [0.5, 1.0, 3.0])
def test_a_head_on_obstacle_is_paced_and_evaded_as_in_python(lib, fraction):
    """First seen 1.5 m ahead, heading at the hovering drone (away from the wall behind it), fixes every
    0.1 s; the request at the start."""
    b = _bundle()
    bound = speed_bound(b, TAU, sighting=1.5, radius=RADIUS)
    speed = fraction * bound
    steps = int(120 * min(3.0 / speed, 12.0))

    def track(t):
        return np.array([-1.5 + speed * t, 0.05])

    res = erg_c.fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: [0.0, 0.0, -1.0]}, steps=steps,
                            events=_fixes(track, speed, steps, walls=b.walls), noise=1e-3, seed=3)
    _agree(res)
    # every fix in force at once (the first update waits for a state only for its walls)
    assert res["updates"][0].startswith("pending: no state yet") and all(u == "ok" for u in res["updates"][1:])
    n_evading = sum(e == "person" for e in res["evading"])
    assert n_evading > steps // 10  # the pacing rule acted, and C evaded at the same steps
    if fraction <= 1.0:
        assert _closest(res, track) > 0.0  # the claim below the bound (true position, true radius)


def test_a_crossing_obstacle_and_a_request_behind_it_agree(lib):
    """The obstacle crosses the path to a request 2 m away; a static pillar stays a margin."""
    b = _bundle()
    speed = 0.3

    def track(t):
        return np.array([1.0, -1.5 + speed * t])  # walks through and on

    steps = 120 * 25
    pillar = ((2.6, 0.6), 0.1, "pillar")
    res = erg_c.fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: [2.0, 0.0, -1.0]}, steps=steps,
                            events=_fixes(track, speed, steps, walls=b.walls, extra=[pillar]), noise=1e-3, seed=4)
    _agree(res)
    assert all(u == "ok" for u in res["updates"][1:])
    assert any(e == "person" for e in res["evading"]) and any(e is None for e in res["evading"][1:])
    assert _closest(res, track) > 0.0
    assert res["in_force_min_distance"].min() > 0.0  # the static wall and pillar are never crossed
    p_end = res["positions"][-1]
    p_goal = b.C @ (b.E @ np.array([2.0, 0.0, -1.0]) + b.e0)  # the equilibrium of the request
    assert np.linalg.norm(p_end - p_goal) < 0.05  # it gets there once the person has passed


def test_pacing_limits_every_step_of_p_bar_to_u_dt_in_c(lib):
    b = _bundle(walls=())
    speed = 0.25
    steps = 120 * 6
    g = erg_c.CGovernor(b, lib)
    G = b.C @ b.E
    v = np.linalg.solve(G, np.array([0.0, 0.0, -1.0]) - b.C @ b.e0)
    g.reset(v)
    x = np.concatenate([[0.0, 0.0, -1.0], np.zeros(3)])
    v = g.step(x, x[:3], 1 / 120)
    assert g.update_geofence([], [((5.0, 5.0), RADIUS, "person", speed)], reaction_time=TAU) == "ok"
    ms = g.moving_state
    assert ms["n_moving"] == 1 and ms["pace"] == speed and ms["tube"] == pytest.approx(moving_constant(b)[0] * speed)
    assert g.dynamic_state["m"] == 0  # not one of the margins
    prev = v
    for _ in range(steps):
        vn = g.step(x, [3.0, 0.0, -1.0], 1 / 120)  # a far request: the field would run at full speed
        assert np.linalg.norm(G @ (vn - prev)) <= speed / 120 * (1 + 1e-12)
        prev = vn
    assert np.linalg.norm(G @ (prev - v)) == pytest.approx(speed * steps / 120, rel=1e-6)


def test_an_obstacle_pinning_the_drone_against_a_wall_holds_as_in_python(lib):
    """The evasion is blocked by a wall right behind the drone: the static margins win (not guaranteed)."""
    b = _bundle(walls=())
    speed = 0.2

    def track(t):
        return np.array([1.5 - speed * t, 0.0])

    steps = 120 * 8
    back = ((1.0, 0.0, 0.0), 0.3, "back")  # x >= -0.3; the obstacle comes from +x
    res = erg_c.fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: [0.0, 0.0, -1.0]}, steps=steps,
                            events=_fixes(track, speed, steps, walls=[back]), noise=1e-3, seed=5)
    _agree(res)  # includes the "blocked by the static constraints" flag at the same steps
    assert res["positions"][:, 0].min() >= -0.3
    assert "person" in res["evading"][-120:]  # still evading in the last second (evading is per step)
    # held against the wall (the state kept where it is): the evasion runs out of static margin
    g, gov = erg_c.CGovernor(b, lib), Governor(b)
    x = np.array([-0.25, 0.0, -1.0, 0.0, 0.0, 0.0])
    v0 = np.linalg.solve(b.C @ b.E, x[:3] - b.C @ b.e0)
    blocked = 0
    for h in (g, gov):
        h.reset(v0)
        h.step(x, x[:3], 1 / 120)
        h.update_geofence([back], [((0.5, 0.0), RADIUS, "person", speed)], reaction_time=TAU)
    for _ in range(240):
        dv = g.step(x, [0.0, 0.0, -1.0], 1 / 120) - gov.step(x, [0.0, 0.0, -1.0], 1 / 120)
        assert np.max(np.abs(dv)) <= 1e-9
        d, ms = gov.diagnostics, g.moving_state
        assert d.evading == "person" and ms["evading"] == 0
        assert ms["evade_blocked"] == ("blocked by the static constraints" in d.reason)
        blocked += ms["evade_blocked"]
    assert blocked > 100 and np.all(gov.diagnostics.margin >= 0.0)


def test_refused_moving_updates_change_nothing_in_c_either(lib):
    b_none = _bundle(families=("wall/horizontal",))
    bad = [([], [((1.0, 1.0), 0.1, "p", 0.3)], TAU),  # no cylinder family
           ([], [((1.0, 1.0), 0.1, "p", -0.3)], TAU),  # negative speed
           ([], [((1.0, 1.0), 0.1, "p", np.nan)], TAU),
           ([], [((1.0, 1.0), 0.1, "p", 0.3)], -1.0)]
    events = {10 + 5 * i: ev for i, ev in enumerate(bad)}
    res = erg_c.fly_dynamic(b_none, lib, p0=[0.0, 0.0, -1.0], requests={0: [0.5, 0.0, -1.0]}, steps=60, events=events)
    _agree(res)
    assert [u.split(":")[0] for u in res["updates"]] == ["refused"] * len(bad)
    g = erg_c.CGovernor(b_none, lib)
    assert g.update_geofence([], [((1.0, 1.0), 0.1, "p", 0.3)], reaction_time=TAU) == "refused"
    assert g.dynamic_state["update_reason"] == 6 and g.moving_state["n_moving"] == 0  # ERG_R_NO_FAMILY

    b = _bundle()  # a refused fix keeps the moving obstacle in force as it was
    speed = 0.3

    def track(t):
        return np.array([1.5 - speed * t, 0.1])

    steps = 600
    events = _fixes(track, speed, steps, walls=b.walls)
    events[121] = ([], [((0.5, 0.0), -0.1, "person", speed)], TAU)
    res = erg_c.fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: [0.0, 0.0, -1.0]}, steps=steps,
                            events=events, noise=1e-3, seed=6)
    _agree(res)
    assert sum(u.startswith("refused") for u in res["updates"]) == 1
    assert any(e == "person" for e in res["evading"])


def test_a_bundle_whose_model_has_no_decay_refuses_moving_obstacles_in_c(lib):
    b = _bundle()
    g = erg_c.CGovernor(b, lib)
    geo = g._geo.copy()
    geo[-2] = -1.0  # moving_k as export-c writes it when no Lyapunov matrix decays
    mem = erg_c.ctypes.create_string_buffer(lib.shim_sizeof())
    assert lib.shim_init_geometry(mem, erg_c._ptr(g._flat), erg_c._ptr(geo)) == 0
    g._mem = mem
    g.step([0.0, 0.0, -1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0], 1 / 120)
    assert g.update_geofence([], [((1.0, 1.0), 0.1, "p", 0.3)], reaction_time=TAU) == "refused"
    assert g.dynamic_state["update_reason"] == 11 and g.dynamic_state["update_index"] == 0  # ERG_R_NO_DECAY
    assert g.update_geofence([], [((1.0, 1.0), 0.1, "p")]) == "ok"  # static cylinders still fine


def test_steps_longer_than_the_tube_covers_are_flagged_as_in_python(lib):
    b = _bundle(walls=())
    speed = 0.3
    dt = 0.06  # > MOVING_DT_MAX

    def track(t):
        return np.array([1.5 - speed * t, 0.05])

    steps = 150
    res = erg_c.fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: [0.0, 0.0, -1.0]}, steps=steps, dt=dt,
                            events=_fixes(track, speed, steps, every=2, dt=dt), seed=7)
    _agree(res)  # the dt flag is compared every step
    g = erg_c.CGovernor(b, lib)
    g.reset(np.linalg.solve(b.C @ b.E, np.array([0.0, 0.0, -1.0]) - b.C @ b.e0))
    x = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])
    g.step(x, x[:3], dt)
    assert not g.moving_state["dt_over"]  # no moving obstacle: no pacing rule, no flag
    g.update_geofence([], [((3.0, 0.0), RADIUS, "person", speed)], reaction_time=TAU)
    g.step(x, x[:3], dt)
    assert g.moving_state["dt_over"]
    g.step(x, x[:3], MOVING_DT_MAX)
    assert not g.moving_state["dt_over"]


def test_random_obstacle_flights_agree_and_the_float_build_follows(lib, lib_float):
    rng = np.random.default_rng(14)
    b = _bundle()
    bound = speed_bound(b, TAU, sighting=1.5, radius=RADIUS)
    for flight in range(4):
        speed = float(rng.uniform(0.3, 2.0)) * bound
        a = rng.uniform(0, 2 * np.pi)
        start = 1.5 * np.array([np.cos(a), np.sin(a)])
        aim = rng.uniform(-0.3, 0.3, 2)
        head = (aim - start) / np.linalg.norm(aim - start)

        def track(t, start=start, head=head, speed=speed):
            return start + head * speed * min(t, 3.0 / speed)

        steps = 120 * 8
        res = erg_c.fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: [0.3, 0.2, -1.0]}, steps=steps,
                                events=_fixes(track, speed, steps, walls=b.walls), noise=1e-3, seed=flight,
                                lib_float=lib_float)
        _agree(res)
        # float: an evasion decision at the edge of the band may flip (a step of U dt, a few mm)
        assert res["float_max_abs_dv"] < 2e-2, res["float_max_abs_dv"]


def test_the_exported_header_carries_the_constant_and_a_program_flies_a_moving_obstacle(tmp_path):
    b = _bundle()
    out = export_dir(tmp_path / "c", b)
    text = (out / "bundle.h").read_text()
    k, _ = moving_constant(b)
    assert f"#define ERG_MOVING_K ({k!r})" in text
    main = tmp_path / "main.c"
    main.write_text(r"""
#include <stdio.h>
#include "bundle.h"
int main(void) {
    static erg_governor gov;
    double x[6] = {0, 0, -1, 0, 0, 0}, p[3] = {0, 0, -1}, v[3], c[2] = {0.8, 0.0}, r = 0.15, s = 0.3;
    int i, evaded = 0;
    if (erg_init_full(&gov, &ERG_BUNDLE, &ERG_GEOMETRY, &ERG_DEFAULT_OPTIONS)) return 2;
    erg_reset(&gov, 0);
    if (erg_step(&gov, x, p, 1.0 / 120, v) != ERG_OK) return 5;
    if (erg_update_geofence(&gov, 0, 0, 0, c, &r, &s, 1, 0.1) != ERG_UPDATE_OK) return 3;
    for (i = 0; i < 120; ++i) {
        if (erg_step(&gov, x, p, 1.0 / 120, v) != ERG_OK) return 4;
        evaded += gov.evading == 0;
    }
    printf("%d %.17g\n", evaded, v[0]);
    return 0;
}
""")
    exe = erg_c.compile_c([out / "erg.c", main], [*erg_c.STRICT, "-O2", f"-I{out}"])
    evaded, vx = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()
    assert int(evaded) == 120 and float(vx) < -0.1  # closer than c + s tau: pushed away (-x) every step


def test_random_static_updates_while_an_obstacle_moves_agree(lib):
    """Pending and applied static updates (walls, pillars near the drone) while the obstacle's fixes arrive."""
    rng = np.random.default_rng(7)
    b = _bundle()
    seen = set()
    for flight in range(3):
        speed = float(rng.uniform(0.2, 0.8))
        a = rng.uniform(0, 2 * np.pi)
        start = 1.6 * np.array([np.cos(a), np.sin(a)])

        def track(t, start=start, speed=speed):
            return start - start / np.linalg.norm(start) * speed * min(t, 3.0 / speed)

        steps = 120 * 8
        statics = erg_c.random_update_events(rng, b, steps, n_updates=4, refused=False)
        at = sorted(statics)
        events = {}
        for k in range(0, steps, FIX_EVERY):
            src = max((s for s in at if s <= k), default=None)

            def ev(p, k=k, src=src):
                walls, cyls, _ = statics[src](p) if src is not None else ([(PAPER_WALL.c, PAPER_WALL.d, "wall")], [], 0)
                return walls, [*cyls, (track(k / 120), RADIUS, "person", speed)], TAU

            events[k] = ev
        res = erg_c.fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: [1.0, -0.5, -1.0]}, steps=steps,
                                events=events, noise=1e-3, seed=flight)
        _agree(res)
        seen |= {u.split(":")[0] for u in res["updates"]}
        assert any(e == "person" for e in res["evading"])
    assert {"ok", "pending"} <= seen


def test_a_perturbed_obstacle_speed_is_caught(lib):
    """The comparison can fail: the C runtime told 1 % more speed drifts away from Python."""
    b = _bundle(walls=())
    g, gov = erg_c.CGovernor(b, lib), Governor(b)
    x = np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])
    v0 = np.linalg.solve(b.C @ b.E, x[:3] - b.C @ b.e0)
    for h in (g, gov):
        h.reset(v0)
        h.step(x, x[:3], 1 / 120)
    gov.update_geofence(cylinders=[((1.2, 0.0), RADIUS, "person", 0.3)], reaction_time=TAU)
    g.update_geofence([], [((1.2, 0.0), RADIUS, "person", 0.303)], reaction_time=TAU)
    dv = max(float(np.max(np.abs(g.step(x, [0.5, 0.0, -1.0], 1 / 120) - gov.step(x, [0.5, 0.0, -1.0], 1 / 120))))
             for _ in range(120))
    assert dv > 1e-6


def test_the_moving_equivalence_benchmark_runs_and_agrees(lib):
    res = erg_c.run_moving_equivalence(3, seed=2, lib=lib, steps=480)
    assert res["steps"] == 3 * 480 and res["flights_diverged"] == 0 and res["max_abs_dv"] <= 1e-9
    assert res["evading_mismatches"] == 0 and res["steps_evading"] > 0
    assert res["update_statuses"]["ok"] > 0


def test_undefined_behaviour_sanitizer_build_agrees_on_moving_obstacles():
    lib = erg_c.load(erg_c.build("double", flags=erg_c.UBSAN))
    b = _bundle(walls=())
    speed = 0.6

    def track(t):
        return np.array([1.5 - speed * t, 0.1])

    back = ((1.0, 0.0, 0.0), 0.6, "back")
    res = erg_c.fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: [0.0, 0.0, -1.0]}, steps=600,
                            events=_fixes(track, speed, 600, walls=[back]), noise=1e-3, seed=9)
    _agree(res)
    assert any(e == "person" for e in res["evading"])



def test_evading_is_a_per_step_note_cleared_when_the_obstacle_is_gone(lib):
    """An obstacle evaded, then removed by an update: no later step says it evades it, in Python and C."""
    b = _bundle()
    speed = 0.5 * speed_bound(b, TAU, sighting=1.5, radius=RADIUS)
    gone = int(120 * 1.2 / speed)  # the person has come 1.2 m closer: the drone evades by then
    steps = gone + 240

    def track(t):
        return np.array([-1.5 + speed * t, 0.05])

    events = _fixes(track, speed, gone, walls=b.walls)
    events[gone] = ([(w.c, w.d, w.name) for w in b.walls], [], TAU)  # the person leaves the arena
    res = erg_c.fly_dynamic(b, lib, p0=[0.0, 0.0, -1.0], requests={0: [0.0, 0.0, -1.0]}, steps=steps,
                            events=events, noise=1e-3, seed=3)
    _agree(res)
    assert any(e == "person" for e in res["evading"][:gone])  # it did evade while the person was there
    assert all(e is None for e in res["evading"][gone + 1:]), res["evading"][gone + 1:gone + 5]
