"""The seed paper's scenarios flown in closed loop: simulator + Kalman filter + governor.

``run_scenario(bundle, "paper-1")`` flies Scenario 1 (wall ``px + py + 1 >= 0``;
requests (0, 0, -1.2), (-0.5, 0.5, -1.2), then the inadmissible (-1, -1, -1.2)) or
``"paper-2"`` (the same wall and a cylinder of radius 0.045 m at (-0.6, 0.6);
requests (0, 0, -0.9) then (-1, 1.2, -0.9)) on the nonlinear simulator
(:func:`sysid.sim.simulate.simulate`: mocap noise, attitude lag), with the
velocity from the paper's Kalman filter (:class:`erg.estimator.VelocityKF`) and
:class:`erg.Governor` in the loop at every mocap frame.

:func:`certified_bundle` builds an :class:`erg.bundle.Bundle` in process from a
continuous model and a geofence (Lyapunov certificates from scipy), for tests and
studies that need a bundle without the file pipeline.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from erg.bundle import Bundle, Certificate, Cylinder, Wall

PAPER_ERG = {"kappa": 2.0, "eta": 0.05, "zeta": 0.5, "delta": 0.4}
"""ERG parameters of the paper's experiments (eta is not given there; 5 cm)."""

PAPER_WALL = Wall("wall", np.array([1.0, 1.0, 0.0]), 1.0)
PAPER_CYLINDER = Cylinder("pipe", np.array([-0.6, 0.6]), 0.045)


def lyapunov_certificate(A, C, normals) -> np.ndarray:
    """``P = s P0`` with ``A^T P0 + P0 A = -I`` and the smallest ``s`` with ``P >= g g^T`` for every ``g``.

    Parameters
    ----------
    A : array (n, n), Hurwitz
    C : array (3, n), position output
    normals : array (k, 3), position-space directions to cover (unit vectors);
        a wall has its unit normal, a vertical cylinder the horizontal axes
        (covering both covers every horizontal unit normal, as ``P >= C_xy^T C_xy``)

    Returns
    -------
    P : ndarray (n, n)
    """
    A = np.asarray(A, dtype=float)
    P0 = scipy.linalg.solve_continuous_lyapunov(A.T, -np.eye(A.shape[0]))
    P0 = 0.5 * (P0 + P0.T)
    Gm = np.asarray(normals, dtype=float).reshape(-1, 3) @ np.asarray(C, dtype=float)  # (k, n)
    s = float(np.linalg.eigvalsh(Gm @ np.linalg.solve(P0, Gm.T)).max())
    return s * P0 * (1.0 + 1e-12)


def certified_bundle(A, B, C, D, walls=(PAPER_WALL,), cylinders=(), *, P=None, dt=1.0 / 120.0,
                     erg=None, estimator=None) -> Bundle:
    """An in-process :class:`erg.bundle.Bundle` for a continuous model and a geofence.

    State map ``S = I``, ``offset = 0``, equilibrium ``x_bar(v) = -A^-1 B v``.

    Parameters
    ----------
    A, B, C, D : arrays (n, n), (n, 3), (3, n), (3, 3), continuous model with
        ``C = [I3 0]`` on a state ``[p; ~p_dot]``
    walls, cylinders : sequences of :class:`erg.bundle.Wall` / :class:`erg.bundle.Cylinder`
    P : sequence of (n, n) or None, certificates (walls first); default
        :func:`lyapunov_certificate` per constraint
    dt : float, discretisation period [s]
    erg : dict with kappa, eta, zeta, delta (default :data:`PAPER_ERG`)
    estimator : dict, KF settings (default the paper's R = 1e-6, Q = 0.01 at 120 Hz)

    Returns
    -------
    Bundle
    """
    A, B, C, D = (np.asarray(M, dtype=float) for M in (A, B, C, D))
    n = A.shape[0]
    walls, cylinders = tuple(walls), tuple(cylinders)
    if P is None:
        P = [lyapunov_certificate(A, C, np.asarray(w.c, float) / np.linalg.norm(w.c)) for w in walls]
        P += [lyapunov_certificate(A, C, np.eye(3)[:2]) for _ in cylinders]
    P = [np.asarray(p, dtype=float) for p in P]
    certs = tuple(
        Certificate(c.name, kind, p, {"source": "sysid.scenario.certified_bundle"})
        for c, kind, p in zip(list(walls) + list(cylinders),
                              ["wall"] * len(walls) + ["cylinder"] * len(cylinders), P)
    )
    M = scipy.linalg.expm(np.block([[A, B], [np.zeros((3, n + 3))]]) * dt)
    erg = dict(PAPER_ERG if erg is None else erg)
    estimator = estimator or {"kind": "constant-velocity-kf", "rate_hz": 120.0,
                              "R": (1e-6 * np.eye(3)).tolist(), "Q": (0.01 * np.eye(3)).tolist()}
    digest = hashlib.sha256(np.concatenate([A.ravel(), B.ravel()] + [p.ravel() for p in P]).tobytes())
    return Bundle(
        schema_version="1.0.0", bundle_id=digest.hexdigest(), A=A, B=B, C=C, D=D, dt=float(dt),
        Ad=M[:n, :n], Bd=M[:n, n:], S=np.eye(n, 6) if n == 6 else _state_map(n), offset=np.zeros(6),
        E=-np.linalg.solve(A, B), e0=np.zeros(n), walls=walls, cylinders=cylinders,
        certificates=certs, kappa=float(erg["kappa"]), eta=float(erg["eta"]),
        zeta=float(erg["zeta"]), delta=float(erg["delta"]), estimator=estimator, raw={},
    )


def with_geofence(bundle: Bundle, walls=(), cylinders=(), P=None) -> Bundle:
    """The same model and ERG parameters with another geofence (Lyapunov certificates by default).

    Works for any model order and state map (``P`` acts on the bundle's model state).
    """
    A, C = np.asarray(bundle.A, dtype=float), np.asarray(bundle.C, dtype=float)
    walls, cylinders = tuple(walls), tuple(cylinders)
    if P is None:
        P = [lyapunov_certificate(A, C, np.asarray(w.c, float) / np.linalg.norm(w.c)) for w in walls]
        P += [lyapunov_certificate(A, C, np.eye(3)[:2]) for _ in cylinders]
    kinds = ["wall"] * len(walls) + ["cylinder"] * len(cylinders)
    certs = tuple(Certificate(c.name, k, np.asarray(p, dtype=float), {"source": "sysid.scenario.with_geofence"})
                  for c, k, p in zip(list(walls) + list(cylinders), kinds, P))
    return dataclasses.replace(bundle, walls=walls, cylinders=cylinders, certificates=certs)


def _state_map(n: int) -> np.ndarray:
    raise ValueError(f"certified_bundle needs a 6-state [p; p_dot] model, got n = {n}")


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


def run_scenario(bundle: Bundle, name: str, *, seed: int = 0, circulation: float = 0.0,
                 plant=None, mocap=None, program=None) -> ScenarioResult:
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
    plant : sysid.sim.quadrotor.QuadrotorParams, default the AR Drone
    mocap : sysid.sim.mocap.MocapParams, default OptiTrack-like
    program : ReferenceProgram, default the scenario's

    Returns
    -------
    ScenarioResult
    """
    from erg.estimator import VelocityKF
    from erg.governor import Governor
    from sysid.sim.mocap import MocapParams
    from sysid.sim.quadrotor import QuadrotorParams
    from sysid.sim.simulate import simulate

    program = scenario_program(name) if program is None else program
    bundle = scenario_bundle(bundle, name)
    plant = QuadrotorParams() if plant is None else plant
    mocap = MocapParams() if mocap is None else mocap
    est = bundle.estimator or {}
    R = np.diag(np.asarray(est.get("R", 1e-6 * np.eye(3)), dtype=float))
    Q = np.diag(np.asarray(est.get("Q", 0.01 * np.eye(3)), dtype=float))
    frame_dt = 1.0 / float(mocap.rate_hz)
    kf = VelocityKF(frame_dt, R=R, Q=Q)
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
        d = gov.diagnostics
        log["t"].append(t)
        log["v"].append(v)
        log["delta"].append(d.delta)
        log["active"].append(d.active or "")
        log["status"].append(d.status)
        return v

    flight = simulate(program, plant=plant, mocap=mocap, seed=seed, governor=governor)
    t = np.asarray(log["t"])
    p = flight.truth_position
    p_des = program.at(t)
    mg = gov.margins
    distance = mg.distance_many(p)
    target = closest_admissible(program.positions[-1], bundle, bundle.delta)
    metrics = scenario_metrics(t, p, distance, mg.names, target, float(program.times[-1]))
    ends = list(program.times[1:]) + [float(t[-1]) + 1.0]
    per_request = []
    for req, t0, t1 in zip(program.positions, program.times, ends):
        sel = (t >= t0) & (t < t1)
        tgt = closest_admissible(req, bundle, bundle.delta)
        seg = scenario_metrics(t[sel], p[sel], distance[sel], mg.names, tgt, float(t0))
        per_request.append({"request": req.tolist(), "target": tgt.tolist(), "start": float(t0),
                            "position_at_end": p[sel][-1].tolist(), "error_at_end": seg["final_error"],
                            "settle_time": seg["settle_time"]})
    metrics.update({
        "requests": per_request,
        "scenario": name, "seed": int(seed), "circulation": float(circulation),
        "bundle_id": bundle.bundle_id, "constraints": list(mg.names),
        "last_request": program.positions[-1].tolist(), "target": target.tolist(),
        "final_position": p[-1].tolist(), "final_reference": np.asarray(log["v"][-1]).tolist(),
        "frames": int(t.size),
        "statuses": {s: int(log["status"].count(s)) for s in sorted(set(log["status"]))},
    })
    return ScenarioResult(name, flight, t, p, np.asarray(log["v"]), p_des, np.asarray(log["delta"]),
                          tuple(log["active"]), tuple(log["status"]), mg.names, distance, target, metrics)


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


def write_plots(result: ScenarioResult, bundle: Bundle, out_dir) -> list:
    """PNG plots like the paper's Fig. 7/8; returns the written paths.

    ``top_view.png``: wall(s), obstacle(s) with their offset ``delta``, requested
    and reached points, trajectory of p and of v.  ``time_series.png``: p, v and
    p_des per axis.  ``margin.png``: Delta and the active constraint over time.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from pathlib import Path

    out_dir = Path(out_dir)
    bundle = scenario_bundle(bundle, result.name)
    paths = []
    p, v, t = result.p, result.v, result.t
    pts = np.vstack([p[:, :2], v[:, :2], result.p_des[:, :2]])
    lo, hi = pts.min(axis=0) - 0.5, pts.max(axis=0) + 0.5

    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    gx = np.linspace(lo[0], hi[0], 2)
    for w in bundle.walls:
        c = np.asarray(w.c, dtype=float)
        nrm = np.linalg.norm(c[:2])
        if nrm < 1e-9:
            continue
        for off, style in ((0.0, "k-"), (bundle.delta, "k:")):
            dd = w.d - off * np.linalg.norm(c)
            if abs(c[1]) > 1e-9:
                ax.plot(gx, -(c[0] * gx + dd) / c[1], style, lw=2 if off == 0 else 1,
                        label=f"{w.name}" if off == 0 else f"{w.name} + delta")
            else:
                ax.axvline(-dd / c[0], color="k", ls="-" if off == 0 else ":")
    for cy in bundle.cylinders:
        ax.add_patch(plt.Circle(cy.center, cy.radius, color="tab:gray", label=cy.name))
        ax.add_patch(plt.Circle(cy.center, cy.radius + bundle.delta, fill=False, ls=":", color="tab:gray"))
    ax.plot(p[:, 0], p[:, 1], "b-", label="position p")
    ax.plot(v[:, 0], v[:, 1], "r--", lw=1, label="applied reference v")
    req = np.unique(result.p_des, axis=0)
    ax.plot(req[:, 0], req[:, 1], "g*", ms=14, label="requested")
    ax.plot(p[0, 0], p[0, 1], "ks", ms=8, label="take-off")
    ax.plot(p[-1, 0], p[-1, 1], "bo", ms=8, label="reached")
    ax.plot(result.target[0], result.target[1], "mx", ms=10, label="closest admissible")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{result.name}: top view")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    paths.append(out_dir / "top_view.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(t, p[:, i], "b-", label="p")
        ax.plot(t, v[:, i], "r--", label="v")
        ax.plot(t, result.p_des[:, i], "g:", label="p_des")
        ax.set_ylabel(f"{'xyz'[i]} [m]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, ncol=3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{result.name}: position, applied and requested reference")
    fig.tight_layout()
    paths.append(out_dir / "time_series.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(7.5, 6.5), sharex=True)
    a1.plot(t, result.delta, "k-")
    a1.set_ylabel("Delta")
    a1.grid(True, alpha=0.3)
    names = list(result.names)
    idx = np.array([names.index(a) if a in names else -1 for a in result.active])
    a2.step(t, idx, where="post")
    a2.set_yticks(range(len(names)), names)
    a2.set_ylabel("active")
    for i, n in enumerate(names):
        a3.plot(t, result.distance[:, i], label=n)
    a3.axhline(0.0, color="r", lw=1)
    a3.set_ylabel("distance [m]")
    a3.set_xlabel("t [s]")
    a3.legend(fontsize=8)
    a3.grid(True, alpha=0.3)
    fig.suptitle(f"{result.name}: dynamic safety margin and active constraint")
    fig.tight_layout()
    paths.append(out_dir / "margin.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths
