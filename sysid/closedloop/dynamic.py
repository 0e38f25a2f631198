"""Scenarios of geofences that change in flight, flown like the paper's (simulator + KF + governor at 120 Hz).

``pipe-appears``
    Scenario 2's flight to (-1, 1.2, -0.9) with only the net known; 0.8 s into the
    leg the pipe (radius 0.045 m at (-0.6, 0.6)) is added by ``update_geofence``.
``net-moves``
    Scenario 1's requests; at 20 s (hovering at (-0.5, 0.5)) the net moves in, from
    ``px + py + 1 >= 0`` to ``px + py + 0.3 >= 0``: the state does not satisfy it, so
    the governor retreats and applies it; the last request lies beyond the new net.
``obstacle-crosses``
    Hovering at (0, 0, -1); a person (cylinder of radius 0.15 m, first seen 1.5 m
    away) walks at the drone along y = 0.05 for 3 m at ``speed`` (default half the
    bound of :func:`sysid.certification.moving.speed_bound`), position fixes at 10 Hz,
    then leaves (an update without it); the governor's pacing rule pushes the drone
    ahead of the person, and it returns to the hover point once the person is gone.
``l-room``
    The bundle's cells (an L-shaped room, ``pipelines/geofences/l-room.toml``): from
    the centre of the first cell, a request at the centre of the last one, around the
    corner; the flight starts hovering 1 m up (a floor at the take-off height would
    hold the governor at a zero margin).

The bundle must certify the families the scenario updates with (``[[family]]`` in
its geofence), and ``l-room`` needs cells.  Metrics as :mod:`sysid.closedloop.governed`:
``min_margin`` {constraint: m} (signed distance of the true position, over the
time the constraint was in force; a moving obstacle at its TRUE position with its
true radius; cells as the one constraint ``room``), ``final_error`` [m],
``settle_time`` [s], plus what the updates did.
"""

from __future__ import annotations

from sysid.errors import ScenarioUnsupported  # noqa: F401  (defined in sysid.errors; raised here)
from dataclasses import dataclass

import numpy as np

from erg.bundle import Bundle

SCENARIOS = ("pipe-appears", "net-moves", "obstacle-crosses", "l-room")
FIX_PERIOD = 0.1
"""Time between position fixes of a moving obstacle [s] (its reaction time)."""
PERSON_START = (-1.5, 0.05)
"""Where the person of ``obstacle-crosses`` is first seen [m] (the drone hovers at the origin)."""
PERSON_WALK = 3.0
"""How far the person walks before leaving [m]."""
MOVED_NET_D = -0.1
"""Offset of the moved net ``px + py + d >= 0`` in ``net-moves`` [m * sqrt(2)]."""


@dataclass(frozen=True)
class Change:
    """A constraint a scenario adds, or moves, in flight.

    Attributes
    ----------
    at : float, when the governor is told [s]; what : str, the event's name
    name : str, the constraint's name in the geofence
    wall : ``(c (3,), d)`` of a wall that replaces the one of that name, or None
    cylinder : ``(center (2,), radius)`` of a cylinder added, or None
    graded : str, its name in the metrics (a moved wall: the old one keeps ``name`` until the new is in force)
    drawn : str, its label in the plots
    metric : str, the metrics key of the time the new wall came in force ("" for none)
    """

    at: float
    what: str
    name: str
    wall: tuple | None = None
    cylinder: tuple | None = None
    graded: str = ""
    drawn: str = ""
    metric: str = ""

    def fence(self, walls0: list, cyls0: list) -> tuple[list, list]:
        """The walls and cylinders of the update, from those in force before."""
        if self.wall is not None:
            return [(self.wall[0], self.wall[1], self.name)] + [w for w in walls0 if w[2] != self.name], cyls0
        return walls0, cyls0 + [(self.cylinder[0], self.cylinder[1], self.name)]

    def shape(self) -> tuple:
        """``("wall", c, d)`` or ``("cyl", center, radius)`` (arrays) of the new constraint."""
        if self.wall is not None:
            return "wall", np.asarray(self.wall[0], dtype=float), float(self.wall[1])
        return "cyl", np.asarray(self.cylinder[0], dtype=float), float(self.cylinder[1])


@dataclass(frozen=True)
class Scenario:
    """One row of :data:`TABLE`.

    Attributes
    ----------
    program : str, the requests: 'paper-1', 'paper-2', 'hover' (at (0, 0, -1)) or 'cells' (corner to corner)
    change : Change or None, what is added or moved in flight
    walker : bool, a person walks at the drone (a moving cylinder, fixes every :data:`FIX_PERIOD`)
    needs : tuple of 'wall', 'cylinder' (certified families) or 'cells'
    """

    program: str
    change: Change | None = None
    walker: bool = False
    needs: tuple = ()


TABLE: dict[str, Scenario] = {
    "pipe-appears": Scenario("paper-2", Change(15.8, "pipe appears", "pipe", cylinder=((-0.6, 0.6), 0.045),
                                               graded="pipe", drawn="pipe (appears)"), needs=("cylinder", "wall")),
    "net-moves": Scenario("paper-1", Change(20.0, "net moves in", "net", wall=((1.0, 1.0, 0.0), MOVED_NET_D),
                                            graded="net (moved)", drawn="net (moved)",
                                            metric="moved_net_in_force_at"), needs=("wall",)),
    "obstacle-crosses": Scenario("hover", walker=True, needs=("cylinder",)),
    "l-room": Scenario("cells", needs=("cells",)),
}
"""The scenarios: what each flies, changes and needs (the module docstring says what they show)."""

assert tuple(TABLE) == SCENARIOS


@dataclass(frozen=True)
class DynamicResult:
    """One governed flight with a geofence that changes.

    Attributes
    ----------
    name : str; t : (k,) [s]; p : (k, 3) true position [m]; v, p_des : (k, 3) [m]
    names : tuple of str, every constraint that was in force at some time
    distance : ndarray (k, m), signed distance of the true position to each (NaN while not in force)
    events : list of dict, {t, what, status} of each update
    cells : tuple of str, the cell in force at each frame ("" without cells)
    shapes : dict, geometry for the plots (walls, cylinders, cells, obstacle track)
    target : (3,) [m]; metrics : dict
    status : tuple of str, governor status at each frame; delta : (k,), dynamic safety margin Delta
    update : tuple of str, status of the last geofence update at each frame ("" before the first)
    """

    name: str
    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    p_des: np.ndarray
    names: tuple
    distance: np.ndarray
    events: list
    cells: tuple
    shapes: dict
    target: np.ndarray
    metrics: dict
    status: tuple = ()
    delta: np.ndarray | None = None
    update: tuple = ()


def _need(bundle: Bundle, name: str) -> None:
    """Refuse a scenario :data:`SCENARIOS` does not name, or whose families or cells the bundle lacks."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; expected one of {SCENARIOS}")
    kinds = {(f.kind, f.normals) for f in bundle.families}
    needs = TABLE[name].needs
    if "cells" in needs and not bundle.cells:
        raise ScenarioUnsupported(f"scenario {name} needs a bundle with [[cell]]s "
                                  "(e.g. pipelines/geofences/l-room.toml)")
    if "cylinder" in needs and ("cylinder", None) not in kinds:
        raise ScenarioUnsupported(f"scenario {name} adds a cylinder: the bundle needs [[family]] kind = \"cylinder\"")
    if "wall" in needs and not any(k == "wall" for k, _ in kinds):
        raise ScenarioUnsupported(f"scenario {name} updates walls: the bundle needs [[family]] kind = \"wall\"")


def _program(bundle: Bundle, name: str, duration: float = 50.0):
    from sysid.sim.programs import ReferenceProgram, paper_scenario_1, paper_scenario_2

    kind = TABLE[name].program
    if kind == "paper-2":
        return paper_scenario_2()
    if kind == "paper-1":
        return paper_scenario_1()
    if kind == "hover":
        return ReferenceProgram([0.0], [(0.0, 0.0, -1.0)], duration, name)
    a, z = _far_corners(bundle.cells[0], bundle.cells[-1])
    return ReferenceProgram([0.0, 6.0], [(a[0], a[1], -1.0), (z[0], z[1], -1.0)], 40.0, name)


def _far_corners(first, last, inset: float = 0.5):
    """A point of ``first`` and one of ``last`` [m] (xy), ``inset`` inside them, as far apart as their
    vertices allow (the corners of boxes; the largest inscribed ball's centre otherwise)."""
    from sysid.certification.geofence import _chebyshev

    def corners(cell):
        box = _box_xy([w for w in cell.walls if abs(w.c[2]) < 1e-12])
        if box is None:
            hs = [(w.c / np.linalg.norm(w.c), w.d / np.linalg.norm(w.c)) for w in cell.walls]
            return [_chebyshev(hs)[0][:2]]
        (x0, x1), (y0, y1) = box
        return [np.array([x, y]) for x in (x0 + inset, x1 - inset) for y in (y0 + inset, y1 - inset)]

    pairs = [(a, z) for a in corners(first) for z in corners(last)]
    return max(pairs, key=lambda az: float(np.linalg.norm(az[0] - az[1])))


def _room_margin(cells, p) -> float:
    return max(min(float(w.c @ p + w.d) / float(np.linalg.norm(w.c)) for w in c.walls) for c in cells)


def run_dynamic_scenario(bundle: Bundle, name: str, *, seed: int = 0, circulation: float = 0.0,
                         speed: float | None = None, plant=None, mocap=None) -> DynamicResult:
    """Fly a scenario of :data:`SCENARIOS` on the nonlinear simulator with the governor in the loop.

    Parameters
    ----------
    bundle : Bundle, with the families (and cells) the scenario needs
    name : str
    seed : int, simulator seed; circulation : float, tangential gain around cylinders
    speed : float or None, obstacle speed of ``obstacle-crosses`` [m/s] (None: half the bound)
    plant, mocap : simulator parameters (default AR Drone, OptiTrack-like)

    Raises
    ------
    ScenarioUnsupported
        The bundle lacks what the scenario needs.
    """
    from erg.governor import Governor
    from sysid.closedloop.governed import scenario_filter, scenario_metrics
    from sysid.sim.mocap import MocapParams
    from sysid.sim.quadrotor import QuadrotorParams
    from sysid.sim.simulate import simulate

    _need(bundle, name)
    row = TABLE[name]
    change = row.change
    program = _program(bundle, name)
    plant = QuadrotorParams() if plant is None else plant
    mocap = MocapParams() if mocap is None else mocap
    frame_dt = 1.0 / float(mocap.rate_hz)
    kf = scenario_filter(bundle, frame_dt)
    gov = Governor(bundle, circulation=circulation)
    walls0 = [(w.c, w.d, w.name) for w in bundle.walls]
    cyls0 = [(c.center, c.radius, c.name) for c in bundle.cylinders]
    person_r, bound, walk = PERSON_RADIUS, None, None
    if row.walker:
        speed, bound, walk = _walker(bundle, speed)
        program = _program(bundle, name, duration=max(50.0, walk + 30.0))
    schedule = [] if change is None else [(change.at, change.what, lambda g: g.update_geofence(
        *change.fence(walls0, cyls0)))]
    person = ((lambda t: np.array([PERSON_START[0] + speed * min(t, walk), PERSON_START[1]]))
              if row.walker else None)
    moved = change.name if change is not None and change.wall is not None else None  # the wall that moves
    log = {key: [] for key in LOG_KEYS}
    events, state = [], {"t": None, "k": 0, "next_fix": 0.0}

    def governor(t, p_meas, q_meas, p_des):
        if state["t"] is None:
            p0 = p_meas if np.all(np.isfinite(p_meas)) else np.zeros(3)
            kf.reset(p0)
            p_hat, v_hat, dt = p0, np.zeros(3), frame_dt
        else:
            dt = t - state["t"]
            p_hat, v_hat = kf.step(p_meas, dt)
        state["t"] = t
        while state["k"] < len(schedule) and t >= schedule[state["k"]][0]:
            _, what, fn = schedule[state["k"]]
            events.append({"t": float(t), "what": what, "status": fn(gov)})
            state["k"] += 1
        if person is not None and t >= state["next_fix"] and state["t"] is not None and log["t"]:
            if t <= walk:
                status = gov.update_geofence(walls=walls0, cylinders=cyls0 + [(person(t), person_r, "person", speed)],
                                             reaction_time=FIX_PERIOD)
                events.append({"t": float(t), "what": "fix", "status": status})
                state["next_fix"] = t + FIX_PERIOD - 1e-9
            else:
                events.append({"t": float(t), "what": "person leaves",
                               "status": gov.update_geofence(walls=walls0, cylinders=cyls0)})
                state["next_fix"] = np.inf
        v = gov.step(np.concatenate([p_hat, v_hat]), p_des, dt)
        _log_step(log, t, v, gov, moved)
        return v

    x0 = np.concatenate([program.positions[0] * ([1.0, 1.0, 1.0] if row.program == "cells" else [1.0, 1.0, 0.0]),
                         np.zeros(3)])  # on the ground; in cells hovering 1 m up (a floor would hold it at 0)
    flight = simulate(program, plant=plant, mocap=mocap, seed=seed, governor=governor, x0=x0)
    t = np.asarray(log["t"])
    p = flight.truth_position
    p_des = program.at(t)
    track = None if person is None else np.array([person(tk) for tk in t])
    names, dist, applied_at = _distances(bundle, change, t, p, log, track, walk, person_r)
    target = _target(bundle, name, program.positions[-1])
    safe = np.where(np.isnan(dist), np.inf, dist)
    metrics = scenario_metrics(t, p, safe, names, target, float(program.times[-1]))
    metrics["min_margin"] = {n: (None if not np.isfinite(safe[:, i]).any() else float(np.min(safe[:, i])))
                             for i, n in enumerate(names)}
    _mark_in_force(events, t, log["update"])
    metrics.update({"scenario": name, "seed": int(seed), "circulation": float(circulation),
                    "bundle_id": bundle.bundle_id, "constraints": names, "target": target.tolist(),
                    "final_position": p[-1].tolist(), "frames": int(t.size), **_event_counts(events, log)})
    if change is not None and change.metric:
        metrics[change.metric] = applied_at
    if row.walker:
        metrics.update({"obstacle_speed": speed, "speed_bound": bound, "fix_period": FIX_PERIOD,
                        "obstacle_radius": person_r})
    return DynamicResult(name, t, p, np.asarray(log["v"]), p_des, tuple(names), dist, events,
                         tuple(log["cell"]), _shapes(bundle, change, track, person_r), target, metrics,
                         tuple(log["status"]),
                         np.asarray(log["delta"], dtype=float), tuple(log["update"]))


def _event_counts(events: list, log: dict) -> dict:
    """The flight's updates (each with when it came in force), its fixes given and applied, its cell
    switches and how many steps had each governor status."""
    fixes = [e for e in events if e["what"] == "fix"]
    return {"updates": [e for e in events if e["what"] != "fix"],
            "fixes": {"count": len(fixes), "applied": sum(e["status"] == "ok" for e in fixes)},
            "cell_switches": int(sum(a != b for a, b in zip(log["cell"][:-1], log["cell"][1:]))),
            "statuses": {s: int(log["status"].count(s)) for s in sorted(set(log["status"]))}}


PERSON_RADIUS = 0.15
"""Radius of the walking person's cylinder [m] (``person-walks``)."""


def _walker(bundle: Bundle, speed: float | None) -> tuple[float, float, float]:
    """The person's speed (None: half the bound), the bound the bundle certifies for fixes every
    :data:`FIX_PERIOD` seen from the start, and how long the walk takes [s]."""
    from sysid.certification.moving import speed_bound

    bound = speed_bound(bundle, FIX_PERIOD, sighting=float(np.hypot(*PERSON_START)), radius=PERSON_RADIUS)
    speed = 0.5 * bound if speed is None else float(speed)
    if not speed >= 0.01:
        raise ScenarioUnsupported(f"obstacle speed must be >= 0.01 m/s, got {speed:.3g} (bound {bound:.3g} m/s)")
    return speed, bound, PERSON_WALK / speed


LOG_KEYS = ("t", "v", "status", "delta", "cell", "names", "moved_d", "update")
"""What :func:`run_dynamic_scenario` logs at every governor step (:func:`_log_step`)."""


def _log_step(log: dict, t: float, v, gov, moved: str | None) -> None:
    """One governor step into ``log``: the reference, the diagnostics, the constraints in force and
    the moved wall's offset (NaN while it is not in force)."""
    names = gov.margins.names
    for key, value in (("t", t), ("v", v), ("status", gov.status), ("delta", gov.delta), ("cell", gov.cell or ""),
                       ("update", gov.update), ("names", names)):
        log[key].append(value)
    log["moved_d"].append(float(gov.margins.d_hat[names.index(moved)]) if moved in names[:gov.margins.n_walls]
                          else np.nan)


def _target(bundle: Bundle, name: str, last_request) -> np.ndarray:
    """Where the last request should bring the drone: the closest admissible point of the scenario's
    final geofence, or with cells the request projected into the last cell."""
    from sysid.closedloop.governed import closest_admissible

    if not bundle.cells:
        return closest_admissible(last_request, _final_fence(bundle, name), bundle.delta)
    from erg.cells import project

    return project(last_request, [(w.c / np.linalg.norm(w.c), w.d / np.linalg.norm(w.c), bundle.delta)
                                  for w in bundle.cells[-1].walls])


def _mark_in_force(events: list, t, updates) -> None:
    """Each update event's ``in_force_at``: the first frame from it on whose update status is ok (None: never)."""
    for e in events:
        if e["what"] != "fix":
            e["in_force_at"] = next((float(tk) for tk, u in zip(t, updates) if tk >= e["t"] and u == "ok"), None)


def _shapes(bundle: Bundle, change: Change | None, track, person_r: float) -> dict:
    """What the plots draw: the bundle's walls, cylinders and cells, the changed constraint, the person's track."""
    shapes = {"walls": [(np.asarray(w.c, float), float(w.d), w.name) for w in bundle.walls],
              "cylinders": [(np.asarray(c.center, float), float(c.radius), c.name) for c in bundle.cylinders],
              "cells": [c.walls for c in bundle.cells], "delta": bundle.delta}
    if change is not None:
        kind, a, b = change.shape()
        shapes["walls" if kind == "wall" else "cylinders"].append((a, b, change.drawn))
    if track is not None:
        shapes["track"] = track
        shapes["person_radius"] = person_r
    return shapes


def _distances(bundle: Bundle, change: Change | None, t, p, log: dict, track, walk, person_r: float):
    """Signed distance (k, m) of the true position ``p`` to every constraint while it was in force,
    their names, and when a moved wall's new place came in force (None: never, or no moved wall).

    ``track`` (k, 2): the walking person's centre (None: no person), gone after ``walk`` [s]."""
    moved = change.name if change is not None and change.wall is not None else None
    geo = {w.name: ("wall", np.asarray(w.c, float), float(w.d)) for w in bundle.walls}
    geo.update({c.name: ("cyl", np.asarray(c.center, float), float(c.radius)) for c in bundle.cylinders})
    if change is not None:
        geo[change.graded] = change.shape()
    names = [n for n in geo]
    if track is not None:
        names.append("person")
    if bundle.cells:
        names.append("room")
    dist = np.full((t.size, len(names)), np.nan)
    applied_at = None
    if moved is not None:  # the old wall until the moved one is in force
        _, c_new, d_new = change.shape()
        old_on = ~np.isclose(np.asarray(log["moved_d"]), d_new / np.linalg.norm(c_new))
        switched = np.flatnonzero(~old_on)
        applied_at = float(t[switched[0]]) if switched.size else None
    for j, n in enumerate(names):
        if n == "room":
            dist[:, j] = [_room_margin(bundle.cells, q) for q in p]
            continue
        if n == "person":
            dist[:, j] = np.hypot(*(p[:, :2] - track).T) - person_r
            dist[t > walk, j] = np.nan  # gone
            continue
        kind, a, b = geo[n]
        val = (p @ a + b) / np.linalg.norm(a) if kind == "wall" else np.hypot(*(p[:, :2] - a).T) - b
        inforce = np.array([n.split(" ")[0] in nm for nm in log["names"]])
        if moved is not None and n == moved:
            inforce = old_on
        if moved is not None and n == change.graded:
            inforce = ~old_on
        dist[inforce, j] = val[inforce]
    return names, dist, applied_at


def _final_fence(bundle: Bundle, name: str) -> Bundle:
    import dataclasses

    from erg.bundle import Cylinder, Wall

    change = TABLE[name].change
    if change is None:
        return bundle
    kind, a, b = change.shape()
    if kind == "cyl":
        return dataclasses.replace(bundle, cylinders=bundle.cylinders + (Cylinder(change.name, a, b),))
    walls = tuple(w for w in bundle.walls if w.name != change.name) + (Wall(change.name, a, b),)
    return dataclasses.replace(bundle, walls=walls)


def dynamic_top_view(result: DynamicResult):
    """The top view of a changing-geofence flight (north up, east right): the walls (a moved one
    dashed), the cylinders (one that appears faded), the cells, the obstacle's track, p and v."""
    from types import SimpleNamespace

    from matplotlib.patches import Circle, Rectangle

    from sysid.closedloop.plots import east_north, finish_top_view, geofence_frame, top_view_figure, wall_line

    sh = result.shapes
    p, v = result.p, result.v
    boxes = [_box_xy([w for w in walls if abs(w.c[2]) < 1e-12]) for walls in sh["cells"]]
    corners = [np.array([[x0, y0], [x1, y1]]) for (x0, x1), (y0, y1) in (b for b in boxes if b is not None)]
    pts = np.vstack([p[:, :2], v[:, :2], result.p_des[:, :2]] + corners)
    # the whole room when it is bounded near the flight (as the static scenarios' top view)
    lo, hi = geofence_frame([SimpleNamespace(c=np.asarray(c, float), d=d, name=nm) for c, d, nm in sh["walls"]],
                            [SimpleNamespace(center=np.asarray(o, float), radius=r) for o, r, _ in sh["cylinders"]],
                            0.0, pts)
    fig, ax = top_view_figure((6.4, 6.0))
    for c, d, nm in sh["walls"]:
        wall_line(ax, np.asarray(c, float), d, lo, hi, color="k", ls="-" if "moved" not in nm else "--", lw=2,
                  label=nm)
    for o, r, nm in sh["cylinders"]:
        ax.add_patch(Circle(east_north(o), r, color="tab:gray", alpha=0.5 if "appears" in nm else 1.0, label=nm))
    for k, box in enumerate(boxes):
        if box is not None:
            (x0, x1), (y0, y1) = box
            ax.add_patch(Rectangle((y0, x0), y1 - y0, x1 - x0, fill=False, lw=1.5, ec="tab:green",
                                   label="cells (the room is their union)" if k == 0 else None))
    if "track" in sh:
        tr = east_north(sh["track"])
        ax.plot(tr[:, 0], tr[:, 1], color="tab:orange", lw=1, label="obstacle track")
        for k in np.linspace(0, len(tr) - 1, 6).astype(int):
            ax.add_patch(Circle(tr[k], sh["person_radius"], color="tab:orange", alpha=0.3))
    return finish_top_view(fig, ax, result, lo, hi)


def write_dynamic_plots(result: DynamicResult, out_dir) -> list:
    """``top_view.png``, ``time_series.png``, ``margin.png`` (distance per constraint while in force)."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sysid.closedloop.plots import AXIS_NAMES, save_figure, save_top_view

    out_dir = Path(out_dir)
    p, v, t = result.p, result.v, result.t
    paths = [save_top_view(dynamic_top_view(result), out_dir)]

    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(t, p[:, i], "b-", label="p")
        ax.plot(t, v[:, i], "r--", label="v")
        ax.plot(t, result.p_des[:, i], "g:", label="p_des")
        ax.set_ylabel(f"{AXIS_NAMES[i]} [m]")
        ax.grid(True, alpha=0.3)
        for e in result.events:
            if e["what"] != "fix":
                ax.axvline(e["t"], color="tab:purple", lw=0.8)
    axes[0].legend(fontsize=8, ncol=3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{result.name}: position, applied and requested reference")
    fig.tight_layout()
    paths.append(out_dir / "time_series.png")
    save_figure(fig, paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    for i, n in enumerate(result.names):
        ax.plot(t, result.distance[:, i], label=n)
    ax.axhline(0.0, color="r", lw=1)
    for e in result.events:
        if e["what"] != "fix":
            ax.axvline(e["t"], color="tab:purple", lw=0.8)
    ax.set_ylabel("distance while in force [m]")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.suptitle(f"{result.name}: margin per constraint (negative = violated)")
    fig.tight_layout()
    paths.append(out_dir / "margin.png")
    save_figure(fig, paths[-1], dpi=110)
    plt.close(fig)
    return paths


def _box_xy(walls):
    """x and y bounds of axis-aligned vertical walls, or None."""
    x0 = x1 = y0 = y1 = None
    for w in walls:
        c = np.asarray(w.c, float)
        if abs(c[1]) < 1e-12 and c[0] > 0:
            x0 = -w.d / c[0]
        elif abs(c[1]) < 1e-12 and c[0] < 0:
            x1 = -w.d / c[0]
        elif abs(c[0]) < 1e-12 and c[1] > 0:
            y0 = -w.d / c[1]
        elif abs(c[0]) < 1e-12 and c[1] < 0:
            y1 = -w.d / c[1]
    if None in (x0, x1, y0, y1):
        return None
    return (x0, x1), (y0, y1)
