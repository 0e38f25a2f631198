"""The seed paper's scenarios flown in closed loop: simulator + Kalman filter + governor.

``run_scenario(bundle, "paper-1")`` flies Scenario 1 (wall ``px + py + 1 >= 0``;
requests (0, 0, -1.2), (-0.5, 0.5, -1.2), then the inadmissible (-1, -1, -1.2)) or
``"paper-2"`` (the same wall and a cylinder of radius 0.045 m at (-0.6, 0.6);
requests (0, 0, -0.9) then (-1, 1.2, -0.9)) on the nonlinear simulator
(:func:`sysid.sim.simulate.simulate`: mocap noise, attitude lag), with the
velocity from the paper's Kalman filter (:class:`erg.estimator.VelocityKF`) and
:class:`erg.Governor` in the loop at every mocap frame.

Plots: :mod:`sysid.closedloop.plots`; in-process bundles: :mod:`sysid.deploy.inprocess`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from erg.bundle import Bundle

SCENARIOS = ("paper-1", "paper-2")
SETTLE_TOL = 0.05
"""Settling band around the admissible point closest to the last request [m]."""


@dataclass(frozen=True)
class ScenarioResult:
    """One governed flight and what the governor did at each mocap frame.

    Attributes
    ----------
    name : str, scenario name
    flight : sysid.sim.flight.Flight, the simulated flight (truth and measurements)
    t : ndarray (k,), frame times from the start [s]
    p : ndarray (k, 3), true position [m]
    v : ndarray (k, 3), applied reference [m]
    p_des : ndarray (k, 3), requested position [m]
    delta : ndarray (k,), dynamic safety margin Delta
    active : tuple of str, constraint of smallest margin at each frame
    status : tuple of str, governor status at each frame
    names : tuple of str, constraint names
    distance : ndarray (k, m), signed distance of the true position to each constraint [m]
    target : ndarray (3,), admissible point closest to the last request [m]
    metrics : dict, ``min_margin``, ``final_error``, ``settle_time`` (+ details)
    """

    name: str
    flight: object
    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    p_des: np.ndarray
    delta: np.ndarray
    active: tuple
    status: tuple
    names: tuple
    distance: np.ndarray
    target: np.ndarray
    metrics: dict


def scenario_program(name: str):
    """The reference program of a named paper scenario."""
    from sysid.sim.programs import paper_scenario_1, paper_scenario_2

    if name == "paper-1":
        return paper_scenario_1()
    if name == "paper-2":
        return paper_scenario_2()
    raise ValueError(f"unknown scenario {name!r}; expected one of {SCENARIOS}")


def scenario_bundle(bundle: Bundle, name: str) -> Bundle:
    """The bundle restricted to the constraints of the scenario.

    Scenario 1 of the paper has the wall only: a bundle that also carries
    cylinders flies it with its walls alone.  Scenario 2 uses every constraint.
    """
    if name == "paper-1" and bundle.cylinders:
        k = len(bundle.walls)
        return dataclasses.replace(bundle, cylinders=(), certificates=bundle.certificates[:k])
    return bundle


def closest_admissible(p, bundle: Bundle, offset: float = 0.0, iterations: int = 200) -> np.ndarray:
    """Point closest to ``p`` (3,) [m] at distance >= ``offset`` [m] from every constraint.

    Exact for a single constraint (a projection); for several, cyclic projections
    (the nearest point of the intersection when it is convex, a nearby
    admissible point otherwise).
    """
    q = np.asarray(p, dtype=float).copy()
    for _ in range(iterations):
        moved = False
        for w in bundle.walls:
            c = np.asarray(w.c, dtype=float)
            nrm = np.linalg.norm(c)
            s = (c @ q + w.d) / nrm
            if s < offset - 1e-12:
                q = q + (offset - s) * c / nrm
                moved = True
        for cy in bundle.cylinders:
            dxy = q[:2] - np.asarray(cy.center, dtype=float)
            r = float(np.hypot(*dxy))
            need = cy.radius + offset
            if r < need - 1e-12:
                u = dxy / r if r > 0 else np.array([1.0, 0.0])
                q[:2] = np.asarray(cy.center, dtype=float) + need * u
                moved = True
        if not moved:
            break
    return q


def scenario_filter(bundle: Bundle, frame_dt: float):
    """The velocity Kalman filter of ``bundle.estimator`` (paper defaults where absent) at the mocap period [s]."""
    from erg.estimator import VelocityKF

    est = bundle.estimator or {}
    return VelocityKF(frame_dt, R=est.get("R", 1e-6 * np.eye(3)), Q=est.get("Q", 0.01 * np.eye(3)))


PLANTS = ("ardrone", "crazyflie", "model")
"""Vehicles a scenario can fly: the paper's AR Drone (step programs, 120 Hz mocap) or the
Crazyflie-class profile of :mod:`sysid.sim.crazyflie` (30 ms input latency, 100 Hz
position-only mocap with frozen frames) on the nonlinear simulator, or ``model``: the
identified model itself (the bundle's, or ``plant_model``; :mod:`sysid.closedloop.model_plant`)."""


def plant_profile(name: str, bundle=None, plant_model=None):
    """``(plant, MocapParams, latency [s])`` of a named vehicle (see :data:`PLANTS`); for ``model``
    the plant is a :class:`~sysid.closedloop.model_plant.LinearPlant` (``plant_model``, a model.json,
    else the bundle's own model)."""
    from sysid.errors import InputError
    from sysid.sim.mocap import MocapParams
    from sysid.sim.quadrotor import QuadrotorParams

    if plant_model is not None and name != "model":
        raise InputError("plant_model", f"applies to plant 'model' only (plant is {name!r})")
    if name == "model":
        from sysid.closedloop.model_plant import plant_of_bundle, plant_of_model

        return (plant_of_bundle(bundle) if plant_model is None else plant_of_model(plant_model)), MocapParams(), 0.0
    if name == "ardrone":
        return QuadrotorParams(), MocapParams(), 0.0
    if name == "crazyflie":
        from sysid.sim.crazyflie import crazyflie_mocap, crazyflie_plant

        return crazyflie_plant(), crazyflie_mocap(), 0.030
    raise InputError("plant", f"unknown plant {name!r}; expected one of {', '.join(PLANTS)}")


def run_scenario(bundle: Bundle, name: str, *, seed: int = 0, circulation: float = 0.0,
                 plant=None, mocap=None, program=None, latency: float = 0.0, start=None) -> ScenarioResult:
    """Fly a paper scenario on the nonlinear simulator with the governor in the loop.

    The governor runs at every mocap frame on ``x = [p_hat; v_hat]`` from the
    paper's Kalman filter (settings from ``bundle.estimator``); occluded frames
    only predict.

    Parameters
    ----------
    bundle : Bundle
    name : str, ``"paper-1"`` or ``"paper-2"``
    seed : int, seeds the simulator's mocap noise and jitter
    circulation : float, tangential gain around cylinders (0 = the paper's field)
    plant : sysid.sim.quadrotor.QuadrotorParams (the nonlinear simulator; default the AR Drone), or
        a :class:`sysid.closedloop.model_plant.LinearPlant` (an identified model as the plant, its
        frames at the bundle's estimator rate with 1 mm noise)
    mocap : sysid.sim.mocap.MocapParams, default OptiTrack-like
    program : ReferenceProgram, default the scenario's
    latency : float, transport delay of the governor's reference into the loop [s]
    start : (3,) or None, initial position at rest [m]; default the bundle's geofence ``start``
        (``constraints.start``), else the origin on the ground

    Returns
    -------
    ScenarioResult
    """
    from erg.governor import Governor
    from sysid.sim.mocap import MocapParams
    from sysid.sim.quadrotor import QuadrotorParams
    from sysid.sim.simulate import simulate

    from sysid.closedloop.model_plant import LinearPlant, fly_model

    program = scenario_program(name) if program is None else program
    start = getattr(bundle, "start", None) if start is None else start
    bundle = scenario_bundle(bundle, name)
    linear = isinstance(plant, LinearPlant)
    plant = QuadrotorParams() if plant is None else plant
    mocap = MocapParams() if mocap is None else mocap
    rate = float(bundle.estimator.get("rate_hz", mocap.rate_hz)) if linear else float(mocap.rate_hz)
    frame_dt = 1.0 / rate
    kf = scenario_filter(bundle, frame_dt)
    gov = Governor(bundle, circulation=circulation)
    log = {"t": [], "v": [], "delta": [], "active": [], "status": []}
    state = {"t": None}

    def governor(t, p_meas, q_meas, p_des):
        if state["t"] is None:
            p0 = p_meas if np.all(np.isfinite(p_meas)) else np.zeros(3)
            kf.reset(p0)
            p_hat, v_hat = p0, np.zeros(3)
            dt = frame_dt
        else:
            dt = t - state["t"]
            p_hat, v_hat = kf.step(p_meas, dt)
        state["t"] = t
        v = gov.step(np.concatenate([p_hat, v_hat]), p_des, dt)
        log["t"].append(t)
        log["v"].append(v)
        log["delta"].append(gov.delta)
        log["active"].append(gov.active or "")
        log["status"].append(gov.status)
        return v

    if linear:
        flight = fly_model(plant, program, governor, rate_hz=rate, start=start, seed=seed)
    else:
        x0 = None if start is None else np.concatenate([np.asarray(start, dtype=float), np.zeros(3)])
        flight = simulate(program, plant=plant, mocap=mocap, seed=seed, governor=governor, latency=latency, x0=x0)
    t = np.asarray(log["t"])
    p = flight.truth_position
    p_des = program.at(t)
    mg = gov.margins
    distance = mg.distance_many(p)
    target = closest_admissible(program.positions[-1], bundle, bundle.delta)
    metrics = scenario_metrics(t, p, distance, mg.names, target, float(program.times[-1]))
    metrics.update({
        "requests": _per_request(program, bundle, t, p, distance, mg.names),
        "scenario": name, "seed": int(seed), "circulation": float(circulation),
        "bundle_id": bundle.bundle_id, "constraints": list(mg.names),
        # the governor's v is flown as the position setpoint with zero feed-forward (docs/bundle.md)
        "reference": {"inputs": ["ref_x", "ref_y", "ref_z"], "feedforward": "zero",
                      "identified_inputs": (bundle.raw.get("model") or {}).get("identified_inputs",
                                                                             ["ref_x", "ref_y", "ref_z"])},
        "last_request": program.positions[-1].tolist(), "target": target.tolist(),
        "final_position": p[-1].tolist(), "final_reference": np.asarray(log["v"][-1]).tolist(),
        "frames": int(t.size),
        "statuses": {s: int(log["status"].count(s)) for s in sorted(set(log["status"]))},
        "held_steps": int(log["status"].count("held")),
        "violation_steps": int(log["status"].count("violation")),
        "closest": {n: float(distance[:, i].min()) for i, n in enumerate(mg.names)},
        "arrival_time": arrival_time(t, p, target, float(program.times[-1])),
        "plant": (flight.meta if linear else {"plant": "simulator"}),
        "start": None if start is None else [float(a) for a in start],
    })
    return ScenarioResult(name, flight, t, p, np.asarray(log["v"]), p_des, np.asarray(log["delta"]),
                          tuple(log["active"]), tuple(log["status"]), mg.names, distance, target, metrics)


def _per_request(program, bundle, t, p, distance, names) -> list[dict]:
    """Each request's target (the closest admissible point), its position and error at the next
    request, and its settle time."""
    ends = list(program.times[1:]) + [float(t[-1]) + 1.0]
    out = []
    for req, t0, t1 in zip(program.positions, program.times, ends):
        sel = (t >= t0) & (t < t1)
        tgt = closest_admissible(req, bundle, bundle.delta)
        seg = scenario_metrics(t[sel], p[sel], distance[sel], names, tgt, float(t0))
        out.append({"request": req.tolist(), "target": tgt.tolist(), "start": float(t0),
                    "position_at_end": p[sel][-1].tolist(), "error_at_end": seg["final_error"],
                    "settle_time": seg["settle_time"]})
    return out


def arrival_time(t, p, target, t_last_request, tol: float = SETTLE_TOL):
    """Seconds from the last request until the position is first within ``tol`` [m] of ``target``
    (None if never)."""
    after = np.flatnonzero((t >= t_last_request) & (np.linalg.norm(p - np.asarray(target), axis=1) <= tol))
    return None if after.size == 0 else float(t[after[0]] - t_last_request)


def scenario_metrics(t, p, distance, names, target, t_last_request, tol: float = SETTLE_TOL) -> dict:
    """``min_margin`` {name: m}, ``final_error`` [m], ``settle_time`` [s] (None if not settled).

    Parameters
    ----------
    t : (k,) [s]; p : (k, 3) true positions [m]; distance : (k, m) signed distances [m]
    names : constraint names; target : (3,) admissible point closest to the last request
    t_last_request : float, time of the last request switch [s]
    tol : float, settling band [m]: settled once within ``tol`` of ``target`` for good
    """
    err = np.linalg.norm(p - np.asarray(target), axis=1)
    after = t >= t_last_request
    outside = np.flatnonzero(after & (err > tol))
    if err[-1] > tol:
        settle = None
    elif outside.size == 0:
        settle = 0.0
    else:
        settle = float(t[outside[-1] + 1] - t_last_request) if outside[-1] + 1 < t.size else None
    return {
        "min_margin": {n: float(distance[:, i].min()) for i, n in enumerate(names)},
        "final_error": float(err[-1]),
        "settle_time": settle,
        "settle_tolerance": tol,
    }
