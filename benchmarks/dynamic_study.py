"""Safety study of geofences that change in flight (issue 14), beside today's static numbers.

All flights on the seed paper's appendix model (the identified linear model),
discretised exactly at 120 Hz, with 1 mm mocap noise and the paper's velocity
Kalman filter (:class:`erg.estimator.VelocityKF`), governed at every frame.

updates
    A random geofence around a start at rest (1-3 walls of any normal, 0-3 cylinders,
    as :mod:`benchmarks.safety_study`), 2 random requests of 5 s, and 1-3 updates at
    random times, each a new random geofence drawn around the CURRENT position with
    distances in [-0.3, 1.5] m (negative: the wall or obstacle already reaches past
    the drone, so the update is pending until the governor has retreated).  A
    violation is a true position outside a constraint IN FORCE (the claim); the depth
    the drone was inside a newly issued constraint before it came in force is
    reported apart (not claimed: nothing can undo an obstacle dropped on the drone).
moving
    A vertical cylinder (radius 0.15 m) first seen 1.5 m from the hovering drone, heading
    at it (missing the start by up to 0.3 m; about head-on) for 3 m, at ``f`` times the
    bound of :func:`sysid.certification.moving.speed_bound` (fixes every 0.1 s; the pacing
    rule of :mod:`erg.updates`); the request stays at the start (it pulls the drone back
    towards the obstacle).  A violation: the true position inside the TRUE obstacle.
    Conservativeness: how far the drone is pushed from its start, beside the tube.
rooms
    Random L-shaped (2 boxes) and U-shaped (3 boxes) rooms as cells; start near the
    far end of the first leg, a request at the far end of the last (one corner in an
    L, two in a U).  A
    violation: the true position outside the union of the cells.

Conservativeness: time to come within 5 cm of the request's equilibrium position,
governed / ungoverned, where the ungoverned flight is safe: for updates on single
requests whose straight path stays ``delta`` clear of the final geofence (the
update is drawn away from the path); for rooms against an ungoverned flight through
the same waypoints (the portal, then the request), switching at 5 cm.

Results: ``benchmarks/results/dynamic.json``.

    .venv/bin/python -m benchmarks.dynamic_study [--updates N] [--moving M] [--rooms R] [--seed S] [--factors F,...]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import scipy.linalg

from benchmarks.safety_study import (PAPER_A, PAPER_B, PAPER_C, PAPER_D, TOL, arrival_times, random_geofence,
                                     random_requests, random_start)
from erg import Governor
from erg.estimator import VelocityKF
from sysid.atomic import write_json
from sysid.deploy.inprocess import certified_bundle, with_geofence
from sysid.certification.families import with_families
from sysid.certification.geofence import box_cell, cell_overlaps
from sysid.certification.moving import runtime_tube_per_speed, speed_bound
from sysid.progress import Progress

RESULTS = Path(__file__).resolve().parent / "results" / "dynamic.json"
STATIC = Path(__file__).resolve().parent / "results" / "safety.json"
DT = 1.0 / 120.0
FIX = 0.1
"""Time between position fixes of a moving obstacle [s]."""
FACTORS = (0.25, 0.5, 0.9, 1.0, 1.5, 3.0, 6.0, 12.0)
"""Obstacle speeds, as multiples of the derived bound."""
SIGHTING = 1.5
"""Distance [m] from the hovering drone's start to the moving obstacle's centre at its first fix."""
RADIUS = 0.15
"""The moving obstacle's radius [m]."""


class LinearPlant:
    """Exact discretisation of the bundle's model; noisy position, KF velocity."""

    def __init__(self, b, p0, rng, noise):
        n = b.A.shape[0]
        M = scipy.linalg.expm(np.block([[b.A, b.B], [np.zeros((3, n + 3))]]) * DT)
        self.Ad, self.Bd, self.C = M[:n, :n], M[:n, n:], b.C
        self.v0 = np.linalg.solve(b.C @ b.E, p0)
        self.x = b.E @ self.v0
        self.kf = VelocityKF(DT, R=1e-6, Q=0.01)
        self.kf.reset(p0)
        self.rng, self.noise = rng, noise

    def measure(self):
        p_hat, v_hat = self.kf.step(self.C @ self.x + self.rng.standard_normal(3) * self.noise, DT)
        return np.concatenate([p_hat, v_hat])

    def advance(self, v):
        self.x = self.Ad @ self.x + self.Bd @ v
        return self.C @ self.x


def _paper_bundle(families):
    b = certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=[], cylinders=[])
    return with_families(b, families=families)


def _distances(walls, cylinders, p):
    """Signed distances (m,) [m] of ``p`` (3,) to walls ``(c, d, name)`` and cylinders ``(o, r, name, ...)``."""
    out = [float(np.asarray(c) @ p + d) / float(np.linalg.norm(c)) for c, d, *_ in walls]
    out += [math.hypot(p[0] - o[0], p[1] - o[1]) - r for o, r, *_ in cylinders]
    return out


def _random_update(rng, p):
    """A random geofence drawn around position ``p`` (3,): distances in [-0.3, 1.5] m."""
    walls, cyls = [], []
    for i in range(int(rng.integers(1, 4))):
        n = rng.normal(size=3)
        n[2] *= 0.3
        n /= np.linalg.norm(n)
        walls.append((n, float(rng.uniform(-0.3, 1.5) - n @ p), f"u{i}"))
    for i in range(int(rng.integers(0, 3))):
        r = float(rng.uniform(0.03, 0.3))
        a = rng.uniform(0, 2 * np.pi)
        dist = r + rng.uniform(-0.3, 1.5)
        cyls.append((p[:2] + dist * np.array([np.cos(a), np.sin(a)]), r, f"o{i}"))
    return walls, cyls


def update_trial(rng, b, seconds_each=5.0, noise=1e-3):
    """One flight with random updates; violations are measured against the constraints in force."""
    p0 = random_start(rng)
    w0, c0 = random_geofence(rng, p0)
    walls = [(w.c, w.d, w.name) for w in w0]
    cyls = [(c.center, c.radius, c.name) for c in c0]
    gov = Governor(with_geofence(b, w0, c0))  # the first geofence is the bundle's (in force from the start)
    plant = LinearPlant(b, p0, rng, noise)
    gov.reset(plant.v0)
    requests = random_requests(rng, 2)
    steps = int(seconds_each / DT)
    total = steps * len(requests)
    times = sorted(rng.choice(np.arange(120, total - 240), size=int(rng.integers(1, 4)), replace=False).tolist())
    in_force = (walls, cyls)
    issued, issued_at, pending_depth, waits, immediate, never = None, None, 0.0, [], 0, 0
    worst = math.inf
    statuses = set()
    k = 0
    for req in requests:
        for _ in range(steps):
            if times and k == times[0]:
                times.pop(0)
                if issued is not None:
                    never += 1  # superseded while still pending
                issued = _random_update(rng, plant.C @ plant.x)
                issued_at = k
                status = gov.update_geofence(walls=issued[0], cylinders=issued[1])
                if status == "ok":
                    immediate += 1
                    in_force, issued = issued, None
                    waits.append(0.0)
            v = gov.step(plant.measure(), req, DT)
            statuses.add(gov.diagnostics.status)
            if issued is not None and gov.diagnostics.update == "ok":
                in_force, issued = issued, None
                waits.append((k - issued_at) * DT)
            p = plant.advance(v)
            worst = min(worst, min(_distances(*in_force, p), default=math.inf))
            if issued is not None:
                pending_depth = min(pending_depth, min(_distances(*issued, p), default=0.0))
            k += 1
    if issued is not None:
        never += 1
    return {"min_distance": worst, "pending_depth": -pending_depth, "waits": waits, "immediate": immediate,
            "not_applied": never, "statuses": sorted(statuses)}


def moving_trial(rng, b, factor, bound, noise=1e-3, radius=0.15, settle=3.0):
    """An obstacle first seen ``SIGHTING`` m from a hovering drone, crossing near it at ``factor * bound`` [m/s].

    It heads at the drone's start (missing its centre by up to 0.3 m), travels ``2 SIGHTING`` and
    stops; the flight lasts until ``settle`` s after that.  The request stays at the start (it pulls
    the drone back towards the obstacle).  Returns the closest distance of the true position to the
    TRUE obstacle, how far the drone was pushed from its start, and the fraction of steps evading.
    """
    p0 = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), -1.0])
    speed = factor * bound
    a = rng.uniform(0, 2 * np.pi)
    u = np.array([np.cos(a), np.sin(a)])
    miss = rng.uniform(-0.3, 0.3)
    start = p0[:2] - SIGHTING * u + miss * np.array([-u[1], u[0]])
    travel = 2.0 * SIGHTING / speed
    gov = Governor(b)
    plant = LinearPlant(b, p0, rng, noise)
    gov.reset(plant.v0)
    gov.step(plant.measure(), p0, DT)  # hovering before the obstacle shows up
    plant.advance(gov.v)
    worst, fixes, applied, pushed, evading = math.inf, 0, 0, 0.0, 0
    steps = int((travel + settle) / DT)
    for k in range(steps):
        t = k * DT
        o = start + speed * min(t, travel) * u
        if k % round(FIX / DT) == 0:
            fixes += 1
            applied += gov.update_geofence(cylinders=[(o, radius, "person", speed)], reaction_time=FIX) == "ok"
        v = gov.step(plant.measure(), p0, DT)
        evading += gov.diagnostics.evading is not None
        p = plant.advance(v)
        worst = min(worst, math.hypot(p[0] - o[0], p[1] - o[1]) - radius)
        pushed = max(pushed, float(np.linalg.norm(p - p0)))
    return {"min_distance": worst, "fixes": fixes, "applied": applied, "pushed": pushed,
            "evading_fraction": evading / steps}


def random_room(rng):
    """An L (2 boxes) or U (3 boxes) room of random size as cells; floor 0, ceiling 2.5 m up."""
    w = rng.uniform(1.2, 2.0)  # corridor width [m]
    a = rng.uniform(2.0 * w + 0.8, 2.0 * w + 2.5)  # leg length [m]: the two legs of a U never touch
    z = (-2.5, 0.0)

    c = 0.5 * a  # the room is centred on the origin (the model's DC gain is 0.89: far from the
    # origin the field, which works on the reference, rests short of a request near a wall)

    def box(name, x0, x1, y0, y1):
        return box_cell(name, (x0 - c, y0 - c, z[0]), (x1 - c, y1 - c, z[1]))

    cells = [box("leg1", 0.0, a, 0.0, w), box("base", a - w, a, 0.0, a)]
    kind, goal = "L", (a - 0.5 * w - c, a - 0.5 * w - c)
    if rng.random() < 0.5:
        cells.append(box("leg2", 0.0, a, a - w, a))
        kind, goal = "U", (0.5 * w - c, a - 0.5 * w - c)
    return kind, cells, (0.5 * w - c, 0.5 * w - c), goal


def room_trial(rng, kind, cells, start, goal, seconds=60.0, noise=1e-3):
    """From the far end of the first leg to the far end of the last (1 corner in an L, 2 in a U)."""
    b = with_families(certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=[], cylinders=[]),
                      families=("wall/any",), cells=cells)
    p0 = np.array([start[0], start[1], -1.0])
    req = np.linalg.solve(b.C @ b.E, np.array([goal[0], goal[1], -1.0]))  # settles at the goal
    goal = b.C @ b.E @ req
    out = {"kind": kind}
    for governed in (True, False):
        plant = LinearPlant(b, p0, rng, noise)
        gov = Governor(b)
        gov.reset(plant.v0)
        way = _waypoints(cells, p0, req) if not governed else [req]
        ps, switches, cur = [], 0, None
        for k in range(int(seconds / DT)):
            if governed:
                v = gov.step(plant.measure(), req, DT)
                c = gov.diagnostics.cell
                switches += cur is not None and c != cur
                cur = c
            else:  # waypoints on the true state: no estimate, only measure()'s noise draw (the same later trials)
                plant.rng.standard_normal(3)
                if len(way) > 1 and np.linalg.norm(plant.C @ plant.x - b.C @ b.E @ way[0]) < TOL:
                    way.pop(0)
                v = way[0]
            ps.append(plant.advance(v))
        ps = np.asarray(ps)
        worst = _deepest(cells, ps)
        t = np.arange(1, len(ps) + 1) * DT
        key = "governed" if governed else "waypoints"
        out[key] = {"min_distance": worst, "arrival": arrival_times(t, ps, [goal], [0.0])[0]}
        if governed:
            out[key]["switches"] = int(switches)
    return out


def _deepest(cells, ps) -> float:
    """The smallest over positions ``ps`` (k, 3) [m] of their largest margin over the cells [m]: >= 0 when
    every position is inside some cell (each cell's margin is its walls' smallest, as ``Cell.margin``)."""
    inside = [np.min([ps @ w.c_hat + w.d_hat for w in c.walls], axis=0) for c in cells]
    return float(np.max(inside, axis=0).min())


def _waypoints(cells, p0, req):
    """The ungoverned comparison: overlap portals in cell order, then the request."""
    ov = {o.cells: np.array(o.portal) for o in cell_overlaps(cells)}
    pts = [np.array([ov[(i, i + 1)][0], ov[(i, i + 1)][1], -1.0]) for i in range(len(cells) - 1)]
    return pts + [req]


def conservative_update_trial(rng, b, seconds=20.0, noise=1e-3):
    """A single safe request; at a random time an update adds constraints clear of the path (satisfied)."""
    from benchmarks.safety_study import safe_request

    p0 = random_start(rng)
    w0, c0 = random_geofence(rng, p0)
    req = safe_request(rng, p0, (w0, c0), 0.4)
    if req is None:
        return None
    extra_t = int(rng.uniform(1.0, 5.0) / DT)
    res = {}
    for governed in (True, False):
        plant = LinearPlant(b, p0, rng, noise)
        gov = Governor(b)
        gov.update_geofence(walls=[(w.c, w.d, w.name) for w in w0], cylinders=[(c.center, c.radius, c.name) for c in c0])
        gov.reset(plant.v0)
        ps = []
        for k in range(int(seconds / DT)):
            if governed and k == extra_t:  # a pillar far from the path: the update is satisfied
                far = p0[:2] + 3.0 * (p0[:2] - req[:2]) / max(np.linalg.norm(p0[:2] - req[:2]), 1e-9)
                gov.update_geofence(walls=[(w.c, w.d, w.name) for w in w0],
                                    cylinders=[(c.center, c.radius, c.name) for c in c0] + [(far, 0.1, "far")])
            x = plant.measure()
            v = gov.step(x, req, DT) if governed else req
            ps.append(plant.advance(v))
        ps = np.asarray(ps)
        t = np.arange(1, len(ps) + 1) * DT
        dist = min(min(_distances([(w.c, w.d) for w in w0], [(c.center, c.radius) for c in c0], q), default=math.inf)
                   for q in ps)
        res[governed] = (arrival_times(t, ps, [b.C @ b.E @ req], [0.0])[0], dist)
    (tg, _), (tf, df) = res[True], res[False]
    if df < 0 or not math.isfinite(tf) or tf <= 0:
        return None
    return tg / tf if math.isfinite(tg) else math.inf


def _ratio_summary(r):
    r = np.asarray([x for x in r if x is not None])
    fin = r[np.isfinite(r)]
    return {"compared": int(r.size), "governed_not_arrived": int((~np.isfinite(r)).sum()),
            "ratio_median": float(np.median(fin)) if fin.size else None,
            "ratio_p10": float(np.quantile(fin, 0.1)) if fin.size else None,
            "ratio_p90": float(np.quantile(fin, 0.9)) if fin.size else None}


def run(n_updates=1000, n_moving=100, n_rooms=200, seed=0, n_conservative=None, quiet=False,
        factors=FACTORS) -> dict:
    """Run the study; returns the JSON-ready summary."""
    rng = np.random.default_rng(seed)
    b_upd = _paper_bundle(("wall/any", "cylinder"))
    b_mov = _paper_bundle(("cylinder",))
    P = next(f.P for f in b_mov.families if f.kind == "cylinder")
    bound = speed_bound(b_mov, FIX, SIGHTING, RADIUS)
    tube_k = runtime_tube_per_speed(b_mov)
    out = {"seed": seed, "model": "seed paper appendix (linear), 1 mm noise, velocity KF, 120 Hz",
           "erg": {"kappa": b_upd.kappa, "eta": b_upd.eta, "zeta": b_upd.zeta, "delta": b_upd.delta}}
    t0 = time.perf_counter()
    trials = []
    with Progress(total=n_updates, label="updates", unit="flights", quiet=quiet) as bar:
        for _ in range(n_updates):
            trials.append(update_trial(rng, b_upd))
            bar.advance()
    if trials:
        md = np.array([t["min_distance"] for t in trials])
        waits = np.concatenate([t["waits"] for t in trials] or [np.zeros(0)])
        n_cons = max(1, n_updates // 5) if n_conservative is None else n_conservative
        ratios = [conservative_update_trial(rng, b_upd) for _ in range(n_cons)]
        out["updates"] = {
            "flights": len(trials), "violations": int((md < 0).sum()), "min_distance_in_force_m": float(md.min()),
            "updates_issued": int(sum(len(t["waits"]) + t["not_applied"] for t in trials)),
            "applied_at_once": int(sum(t["immediate"] for t in trials)),
            "applied_after_retreat": int(sum(len(t["waits"]) - t["immediate"] for t in trials)),
            "not_applied_before_superseded_or_end": int(sum(t["not_applied"] for t in trials)),
            "retreat_wait_s": {"median": float(np.median(waits[waits > 0])) if (waits > 0).any() else None,
                               "max": float(waits.max()) if waits.size else None},
            "deepest_inside_a_pending_constraint_m": float(max(t["pending_depth"] for t in trials)),
            "trials_with_status": {k: int(sum(k in t["statuses"] for t in trials))
                                   for k in ("ok", "held", "violation")},
            "conservativeness": _ratio_summary(ratios),
        }
        out["updates_seconds"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    rows = []
    with Progress(total=n_moving * len(factors), label="moving obstacles", unit="flights", quiet=quiet) as bar:
        for f in (factors if n_moving else ()):
            res = []
            for _ in range(n_moving):
                res.append(moving_trial(rng, b_mov, f, bound))
                bar.advance()
            md = np.array([r["min_distance"] for r in res])
            pushed = np.array([r["pushed"] for r in res])
            rows.append({"speed_factor": f, "speed_m_s": f * bound, "flights": len(res),
                         "violations": int((md < 0).sum()), "min_distance_m": float(md.min()),
                         "worst_depth_m": float(max(0.0, -md.min())),
                         "median_min_distance_m": float(np.median(md)),
                         "tube_plus_reach_m": tube_k * f * bound + f * bound * FIX,
                         "pushed_from_start_m": {"median": float(np.median(pushed)), "max": float(pushed.max())},
                         "evading_fraction_median": float(np.median([r["evading_fraction"] for r in res])),
                         "fixes_applied_fraction": float(sum(r["applied"] for r in res) / max(1, sum(r["fixes"] for r in res)))})
    if rows:
        out["moving"] = {"speed_bound_m_s": bound, "tube_per_speed_s": tube_k, "fix_period_s": FIX,
                         "sighting_m": SIGHTING, "obstacle_radius_m": RADIUS, "rule": "pacing (erg.updates)",
                         "rows": rows}
        out["moving_seconds"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    rooms = []
    with Progress(total=n_rooms, label="rooms", unit="flights", quiet=quiet) as bar:
        for _ in range(n_rooms):
            rooms.append(room_trial(rng, *random_room(rng)))
            bar.advance()
    if rooms:
        md = np.array([r["governed"]["min_distance"] for r in rooms])
        ratios = []
        for r in rooms:
            tg, tw = r["governed"]["arrival"], r["waypoints"]["arrival"]
            if r["waypoints"]["min_distance"] >= 0 and math.isfinite(tw) and tw > 0:
                ratios.append(tg / tw if math.isfinite(tg) else math.inf)
        out["rooms"] = {"flights": len(rooms), "cell_switches": int(sum(r["governed"]["switches"] for r in rooms)), "L": sum(r["kind"] == "L" for r in rooms),
                        "U": sum(r["kind"] == "U" for r in rooms), "violations": int((md < 0).sum()),
                        "min_distance_m": float(md.min()),
                        "arrived": int(sum(math.isfinite(r["governed"]["arrival"]) for r in rooms)),
                        "waypoint_flights_violating": int(sum(r["waypoints"]["min_distance"] < 0 for r in rooms)),
                        "conservativeness_vs_waypoints": _ratio_summary(ratios)}
        out["rooms_seconds"] = time.perf_counter() - t0
    if STATIC.exists():
        s = json.loads(STATIC.read_text()).get("linear") or {}
        out["static_linear_for_comparison"] = {
            k: s.get(k) for k in ("trials", "violations", "min_distance_governed_m")}
        out["static_linear_for_comparison"]["ratio_median"] = (s.get("conservativeness") or {}).get("ratio_median")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=1000, help="flights with random updates")
    ap.add_argument("--moving", type=int, default=100, help="flights per obstacle speed")
    ap.add_argument("--rooms", type=int, default=200, help="flights in random L/U rooms")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--factors", default=",".join(str(f) for f in FACTORS),
                    help="obstacle speeds as multiples of the bound, comma-separated")
    ap.add_argument("--out", default=str(RESULTS))
    ap.add_argument("-q", "--quiet", action="store_true")
    ap.add_argument("--merge", action="store_true",
                    help="keep the sections of an existing --out that this run does not redo (N = 0)")
    args = ap.parse_args(argv)
    try:
        factors = tuple(float(f) for f in args.factors.split(","))
    except ValueError:
        ap.error(f"--factors: expected comma-separated numbers, got {args.factors!r}")
    if not factors or not all(f > 0 for f in factors):
        ap.error(f"--factors: every factor must be > 0, got {args.factors!r}")
    doc = run(args.updates, args.moving, args.rooms, args.seed, quiet=args.quiet, factors=factors)
    if args.merge and Path(args.out).exists():
        doc = {**json.loads(Path(args.out).read_text()), **doc}
    u, m, r = doc.get("updates"), doc.get("moving"), doc.get("rooms")
    st = doc.get("static_linear_for_comparison", {})
    if st:
        print(f"static (today, benchmarks/results/safety.json): {st['trials']} flights, {st['violations']} violations, "
              f"min distance {st['min_distance_governed_m']:.3f} m, t_gov/t_free median {st['ratio_median']:.2f}")
    if u:
        c = u["conservativeness"]
        print(f"updates: {u['flights']} flights, {u['violations']} violations in force, min distance "
              f"{u['min_distance_in_force_m']:.3f} m; applied at once {u['applied_at_once']}, after retreat "
              f"{u['applied_after_retreat']} (median wait {u['retreat_wait_s']['median']}), not applied "
              f"{u['not_applied_before_superseded_or_end']}; t_gov/t_free median {c['ratio_median']}")
    if m:
        print(f"moving: bound {m['speed_bound_m_s']:.3f} m/s (fixes every {m['fix_period_s']} s, first seen "
              f"{m.get('sighting_m')} m away)")
    for row in (m or {}).get("rows", []):
        print(f"  {row['speed_factor']:4.2f} x bound ({row['speed_m_s']:.3f} m/s): {row['violations']}/{row['flights']} "
              f"violations, min distance {row['min_distance_m']:+.3f} m (median {row.get('median_min_distance_m', 0):.3f}), "
              f"pushed {row.get('pushed_from_start_m', {}).get('max', 0):.2f} m max, fixes applied "
              f"{100 * row['fixes_applied_fraction']:.1f} %")
    if r:
        c = r["conservativeness_vs_waypoints"]
        print(f"rooms: {r['flights']} ({r['L']} L, {r['U']} U), {r['violations']} violations, min distance "
              f"{r['min_distance_m']:.3f} m, arrived {r['arrived']}; t_gov/t_waypoints median {c['ratio_median']}")
    out = write_json(args.out, doc)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
