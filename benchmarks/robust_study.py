"""Robust study (issue 24 item 4): nominal vs robust bundles on perturbed nonlinear plants.

Identification: ``--flights`` (default 5) random-step flights (``--steps`` steps each, default 12) of
the nonlinear simulator (AR Drone defaults, OptiTrack-like mocap), written as MCAP and ingested; a
decoupled 6-state N4SID model (last flight held out); ``sysid.validate`` gives the disturbance bound ``w`` (metrics.json
``error_bound``) and the leave-one-flight-out model set.  The paper-2 geofence
(``pipelines/geofences/paper-2.toml``) is certified nominally (``sysid.certify``, trace) and
robustly (:func:`sysid.certification.stage.certify_robust`: every model of the set and ``w``), and
both are built into bundles in memory (:func:`sysid.deploy.bundle.build_bundle`, loaded by
:func:`erg.load_bundle`).  ERG tuning: ``--delta`` (default 0.01 m) and ``--zeta`` (0.3 m), as the
robust tests fly; with the paper's static margin of 0.4 m the margin alone hides any model error.

Monte Carlo: each trial flies the paper-2 requests ((0, 0, -0.9), then (-1, 1.2, -0.9), ``--hold`` s
each, default the paper's 15 s;
the straight path passes 7.7 cm from the pipe; ``--program paper-2-press`` adds the paper-1 request
(-1, -1, -0.9) beyond the net) with circulation ``--circulation`` (default 1: at delta 0.01 the
paper's field stalls behind the pipe) with each bundle on one perturbed plant
(:func:`sysid.closedloop.governed.run_scenario`: KF + governor at every mocap frame).  The
perturbation has a size ``s`` in [0, 1] (stratified over the bins of :data:`BINS`) and a random
direction ``u`` (each component uniform in [0, 1], scaled so the largest is 1); component ``j`` is
``s u_j`` of its full range:

- mass: ``m = 0.47 (1 +- 0.2 s u)`` [kg] (``QuadrotorParams.mass``).  The PD law's gravity
  compensation uses the true mass (a hover thrust the flight stack has calibrated): the change is
  the inertia the PD gains act on.
- motor effectiveness ``e = 1 - 0.4 s u`` (0.6 ... 1.0).  The simulator has no motor model: the
  effectiveness is a gain ``e`` on the commanded PD force (``kp`` and ``kd`` scaled by ``e``), the
  gravity share restored by the same hover-thrust calibration (without it, 0.6 would drop the drone
  by metres: no flight stack flies like that).
- latency ``60 s u`` ms of the governor's reference into the loop (``simulate(latency=)``).
- gust: a world-frame force (``QuadrotorParams.disturbance``, a callable): a constant part of
  magnitude ``g`` in a random direction (horizontal, a third of it vertical) plus a slowly varying
  part (two sinusoids of period 3-10 s, each of amplitude ``g / 2``), ``g = 0.05 s u`` [N] at most
  (1 % of the weight: a light draft).
  Its reference-equivalent offset ``|F| / kp`` per axis is recorded beside ``w``.
- mocap dropouts: ``dropout_probability = 0.2 s u`` (mean gap 3 frames; the KF predicts).

Per flight: ``min_distance`` to the ORIGINAL geofence (net, pipe), violation (any frame outside it,
true position) and its depth, held frames, arrival time at the last request's admissible point
(5 cm band).  Report per bin, for each bundle: violation rate, worst depth, arrival median.

Arrival cost: both bundles on the unperturbed plant with the requests held ``--arrival-hold`` s
(default 60; the Monte Carlo's 15 s is the paper's hold, too short for the robust bundle to arrive).

Smallest sizes (the smoke test's: ``--trials 2 --flights 3 --steps 6 --hold 10 --trial-hold 3
--arrival-hold 2``): three flights give a set of two leave-one-out models and the nominal; six steps
excite each axis (held-out fit 98.8-99.3 %); with a 10 s hold both bundles pass the pipe as with 15 s
(on each model of the set the same closest approach, 0.139-0.154 m; at 6 s the robust bundle is still
short of it), but do not arrive.  ``--trial-hold`` holds the requests of the Monte Carlo flights alone
(default ``--hold``): the smoke run's two trials check the report's bookkeeping, not the pipe.

Set flights: each bundle flown on each model of the set (the model as the plant:
:class:`sysid.closedloop.model_plant.LinearPlant`, 1 mm mocap noise, KF) and on a higher-order
(per-axis orders :data:`OTHER_ORDERS`, the first that identifies) model identified from other flights; the robust bundle's claim covers the set.

Results: ``benchmarks/results/robust.json``.

    .venv/bin/python -m benchmarks.robust_study [--trials N] [--out PATH] [--seed S] [--steps N] [--hold S]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results" / "robust.json"
FENCE = ROOT / "pipelines" / "geofences" / "paper-2.toml"
ORIGINAL = ("net", "pipe")
"""The paper-2 geofence's own constraints (a robust bundle adds the reference-box walls)."""
BINS = ((0.0, 0.0), (0.0, 0.25), (0.25, 0.5), (0.5, 0.75), (0.75, 1.0))
"""Perturbation-size bins ``(lo, hi]``; the first is the unperturbed plant (s = 0)."""
RANGES = {"mass": 0.2, "effectiveness": 0.4, "latency_s": 0.060, "gust_N": 0.05, "dropout": 0.2}
"""Full range of each perturbation component (s u = 1)."""
MASS = 0.47
OTHER_ORDERS = ({"x": 3, "y": 3, "z": 3}, {"x": 4, "y": 4, "z": 3}, {"x": 3, "y": 3, "z": 2})
"""Per-axis orders tried, in turn, for the higher-order model from other flights."""


def _bin_name(lo, hi):
    return "none" if hi == 0 else f"{lo:.2f}-{hi:.2f}"


def _write_flights(tmp: Path, seeds, scenario="random-steps", **overrides):
    """Each seed's ``scenario`` flight (``overrides``: :func:`simulate_scenario`'s) as MCAP, ingested."""
    import sysid
    from sysid.data import writers
    from sysid.sim.scenarios import simulate_scenario

    out = []
    for s in seeds:
        f = simulate_scenario(scenario, seed=int(s), **overrides)
        p = tmp / f"{scenario}-{s}.mcap"
        writers.write("mcap", f, p)
        out.append(sysid.ingest(str(p)))
    return out


def identify_and_certify(tmp: Path, n_flights: int = 5, seed: int = 0, delta: float = 0.01, zeta: float = 0.3,
                         n_steps: int = 12):
    """Model, validation metrics, model set, nominal and robust bundles (erg.Bundle), and what they cost;
    ``n_steps`` random steps per identification flight."""
    import erg
    import sysid
    from sysid.certification.certificates import CertificateSet
    from sysid.certification.geofence import load_geofence
    from sysid.certification.lyapunov import SynthesisOptions
    from sysid.certification.stage import certify_robust
    from sysid.deploy.bundle import ErgParameters, build_bundle, write_bundle

    t0 = time.perf_counter()
    datasets = _write_flights(tmp, [1000 * seed + i + 1 for i in range(n_flights)], n_steps=n_steps)
    model = sysid.identify(datasets, order=6, structure="decoupled")
    result = sysid.validate(model, datasets)
    metrics = result.metrics()
    mset = result.model_set
    if mset is None:
        raise RuntimeError(f"no model set: {metrics.get('uncertainty')}")
    w = [float(metrics["error_bound"][a]["w"]) for a in "xyz"]
    t_ident = time.perf_counter() - t0
    fence = load_geofence(FENCE)
    params = ErgParameters(delta=delta, zeta=zeta)
    t0 = time.perf_counter()
    nominal = sysid.certify(model, fence)
    t_nom = time.perf_counter() - t0
    doc_n = build_bundle(model, nominal, erg=params, created_at="2026-01-01T00:00:00Z")
    t0 = time.perf_counter()
    certs, tight, section = certify_robust(mset, fence, w)
    t_rob = time.perf_counter() - t0
    c = model.continuous
    cs = CertificateSet(c.A, c.C, tight, SynthesisOptions(), tuple(certs), robust=section)
    doc_r = build_bundle(model, cs, geofence=fence, erg=params, created_at="2026-01-01T00:00:00Z")
    b_n = erg.load_bundle(write_bundle(tmp / "nominal.json", doc_n))
    b_r = erg.load_bundle(write_bundle(tmp / "robust.json", doc_r))
    info = {
        "flights": n_flights, "steps_per_flight": n_steps,
        "flight_seeds": [1000 * seed + i + 1 for i in range(n_flights)],
        "model": {"order": int(c.A.shape[0]), "structure": "decoupled",
                  "holdout_fit_percent": {k: round(float(v), 2) for k, v in
                                          (model.decisions.get("holdout_fit") or {}).items()},
                  "poles": sorted([complex(p) for p in np.linalg.eigvals(c.A)], key=lambda z: (z.real, z.imag))},
        "error_bound": {a: {k: metrics["error_bound"][a][k] for k in ("max_abs_error", "p99_abs_error", "w")}
                        for a in "xyz"},
        "w_m": w,
        "set": {"method": mset.method, "n_models": int(mset.n_models) + 1, "nominal_included": True},
        "claim": section["claim"],
        "tightening_m": {e["name"]: float(e["tightening"]) for e in section["constraints"]},
        "erg": dataclasses.asdict(params),
        "seconds": {"identify_validate_set": t_ident, "certify_nominal": t_nom, "certify_robust": t_rob},
        "bundle_ids": {"nominal": b_n.bundle_id, "robust": b_r.bundle_id},
    }
    info["model"]["poles"] = [[round(z.real, 4), round(z.imag, 4)] for z in info["model"]["poles"]]
    return model, mset, b_n, b_r, info


def draw_perturbation(rng: np.random.Generator, size: float) -> dict:
    """One perturbed plant of size ``size`` in [0, 1] (see the module docstring)."""
    u = rng.uniform(0.0, 1.0, 5)
    u = u / u.max()
    su = size * u
    sign = float(rng.choice([-1.0, 1.0]))
    direction = rng.normal(size=3)
    direction[2] *= 1.0 / 3.0
    direction /= np.linalg.norm(direction)
    g = RANGES["gust_N"] * su[3]
    periods = rng.uniform(3.0, 10.0, 2)
    phases = rng.uniform(0.0, 2 * np.pi, 2)
    dirs = rng.normal(size=(2, 3))
    dirs[:, 2] *= 1.0 / 3.0
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return {
        "size": float(size), "mass_kg": MASS * (1.0 + sign * RANGES["mass"] * su[0]),
        "effectiveness": 1.0 - RANGES["effectiveness"] * su[1], "latency_s": RANGES["latency_s"] * su[2],
        "gust": {"magnitude_N": float(g), "constant": (g * direction).tolist(),
                 "periods_s": periods.tolist(), "phases": phases.tolist(), "directions": dirs.tolist()},
        "dropout": RANGES["dropout"] * su[4],
    }


class Gust:
    """A constant force plus two slow sinusoids [N] (picklable; :class:`QuadrotorParams` ``disturbance``).

    Called at every stage of the simulator's integrator: three Python floats from ``math`` (numpy's
    per-call cost on 2- and 3-element arrays was half of a perturbed flight's time)."""

    def __init__(self, g: dict):
        self.c = np.asarray(g["constant"], float)
        self.amp = 0.5 * g["magnitude_N"]
        self.om = 2 * np.pi / np.asarray(g["periods_s"], float)
        self.ph = np.asarray(g["phases"], float)
        self.d = np.asarray(g["directions"], float)
        self._terms = (tuple(self.c.tolist()), float(self.amp), tuple(self.om.tolist()), tuple(self.ph.tolist()),
                       tuple(map(tuple, self.d.tolist())))

    def __call__(self, t):
        (c0, c1, c2), amp, (om0, om1), (ph0, ph1), ((a0, a1, a2), (b0, b1, b2)) = self._terms
        s0, s1 = math.sin(om0 * t + ph0), math.sin(om1 * t + ph1)
        return (c0 + amp * (s0 * a0 + s1 * b0), c1 + amp * (s0 * a1 + s1 * b1), c2 + amp * (s0 * a2 + s1 * b2))

    def worst(self) -> np.ndarray:
        """Largest |force| per axis it can reach [N]."""
        return np.abs(self.c) + self.amp * (np.abs(self.d[0]) + np.abs(self.d[1]))


def plant_of(pert: dict):
    from sysid.sim.mocap import MocapParams
    from sysid.sim.quadrotor import QuadrotorParams

    base = QuadrotorParams()
    e = pert["effectiveness"]
    gust = Gust(pert["gust"])
    plant = dataclasses.replace(base, mass=pert["mass_kg"], kp=tuple(e * k for k in base.kp),
                                kd=tuple(e * k for k in base.kd),
                                disturbance=gust if pert["gust"]["magnitude_N"] > 0 else (0.0, 0.0, 0.0))
    mocap = MocapParams(dropout_probability=pert["dropout"])
    return plant, mocap, gust.worst() / np.asarray(plant.kp)


def fly(bundle, plant, mocap, latency, seed, circulation=1.0, program=None, hold=15.0) -> dict:
    """One paper-2 flight, each request held ``hold`` s; distances to the ORIGINAL geofence only."""
    from sysid.closedloop.governed import run_scenario

    res = run_scenario(bundle, "paper-2", seed=seed, plant=plant, mocap=mocap, latency=latency,
                       circulation=circulation, program=program_of(program, hold))
    idx = [res.names.index(n) for n in ORIGINAL]
    d = res.distance[:, idx]
    dmin = float(d.min())
    m = res.metrics
    return {"min_distance_m": dmin, "closest_m": {n: float(d[:, i].min()) for i, n in enumerate(ORIGINAL)},
            "violation": bool(dmin < 0.0), "depth_m": float(max(0.0, -dmin)),
            "violation_frames": int((d.min(axis=1) < 0.0).sum()), "frames": int(res.t.size),
            "held_frames": int(m["held_steps"]), "arrival_s": m["arrival_time"],
            "final_error_m": float(m["final_error"])}


def program_of(name, hold: float = 15.0):
    """The reference program, each request held ``hold`` s (the paper's 15 s): paper-2's own, or
    ``paper-2-press`` (paper-2, then the paper-1 request (-1, -1, -0.9) beyond the net: the governor
    holds v at the net's margin)."""
    from sysid.sim.programs import ReferenceProgram, paper_scenario_2

    if name in (None, "paper-2"):
        return paper_scenario_2(hold)
    if name == "paper-2-press":
        pos = [(0.0, 0.0, -0.9), (-1.0, 1.2, -0.9), (-1.0, -1.0, -0.9)]
        return ReferenceProgram(hold * np.arange(3.0), np.array(pos), 3 * hold, "paper-2-press")
    raise ValueError(f"unknown program {name!r}")


def _trial(args):
    """One Monte Carlo trial (both bundles on one perturbed plant); a process-pool job."""
    i, pert, b_n, b_r, w, seed, circulation, program, hold = args
    plant, mocap, gust_ref = plant_of(pert)
    tr = {"trial": i, "perturbation": pert, "gust_reference_equivalent_m": gust_ref.tolist(),
          "gust_within_w": bool(np.all(gust_ref <= w))}
    for label, b in (("nominal", b_n), ("robust", b_r)):
        tr[label] = fly(b, plant, mocap, pert["latency_s"], seed * 100003 + i, circulation, program, hold)
    return tr


def arrival_cost(b_n, b_r, hold: float, seed: int = 0, circulation: float = 1.0) -> dict:
    """Both bundles on the unperturbed simulator with paper-2's requests held ``hold`` s each: arrival at
    the last request's admissible point (5 cm band) and the cost of robustness in seconds."""
    from sysid.closedloop.governed import run_scenario
    from sysid.sim.programs import paper_scenario_2

    out = {"hold_s": hold}
    for label, b in (("nominal", b_n), ("robust", b_r)):
        res = run_scenario(b, "paper-2", seed=seed, circulation=circulation, program=paper_scenario_2(hold))
        idx = [res.names.index(n) for n in ORIGINAL]
        out[label] = {"arrival_s": res.metrics["arrival_time"], "settle_s": res.metrics["settle_time"],
                      "final_error_m": float(res.metrics["final_error"]),
                      "min_distance_m": float(res.distance[:, idx].min()), "held_frames": res.metrics["held_steps"]}
    a, b = out["nominal"]["arrival_s"], out["robust"]["arrival_s"]
    out["arrival_cost_s"] = None if a is None or b is None else b - a
    return out


def _linear_plant(model, source):
    from sysid.closedloop.model_plant import LinearPlant

    c = model.continuous
    A, B, C, D = (np.asarray(getattr(c, k), float) for k in "ABCD")
    u0 = np.zeros(B.shape[1]) if model.u0 is None else np.asarray(model.u0, float).reshape(-1)
    y0 = np.zeros(3) if model.y0 is None else np.asarray(model.y0, float).reshape(-1)
    return LinearPlant(A, B, C, D, u0, y0, (0, 1, 2), source)


def set_flights(b_n, b_r, model, mset, other, seed=0, circulation=1.0, program=None, hold=15.0) -> dict:
    """Each bundle on each model of the set (nominal first) and on ``other`` (a model from other flights)."""
    plants = [("nominal", model)] + [(f"set-{i}", m) for i, m in enumerate(mset.models)]
    out = {"members": [], "other": None}
    for name, m in plants:
        row = {"model": name}
        for label, b in (("nominal", b_n), ("robust", b_r)):
            row[label] = fly(b, _linear_plant(m, name), None, 0.0, seed, circulation, program, hold)
        out["members"].append(row)
    if other is not None:
        row = {"model": f"order {other.continuous.A.shape[0]} from other flights"}
        for label, b in (("nominal", b_n), ("robust", b_r)):
            row[label] = fly(b, _linear_plant(other, "other"), None, 0.0, seed, circulation, program, hold)
        out["other"] = row
    for label in ("nominal", "robust"):
        out[f"{label}_violations_on_set"] = int(sum(r[label]["violation"] for r in out["members"]))
        out[f"{label}_min_distance_on_set_m"] = float(min(r[label]["min_distance_m"] for r in out["members"]))
    return out


def summarise(trials: list) -> dict:
    """Per bin and bundle: violation rate and depth, held frames, arrival; plus all trials."""
    out = {}
    for lo, hi in BINS + ((0.0, 1.0),):
        name = "all" if (lo, hi) == (0.0, 1.0) else _bin_name(lo, hi)
        sel = [t for t in trials if (t["perturbation"]["size"] == 0.0 if hi == 0 else
                                     (name == "all" or lo < t["perturbation"]["size"] <= hi))]
        row = {"trials": len(sel)}
        for label in ("nominal", "robust"):
            fl = [t[label] for t in sel]
            v = [f for f in fl if f["violation"]]
            arr = [f["arrival_s"] for f in fl if f["arrival_s"] is not None]
            row[label] = {
                "violations": len(v), "violation_rate": (len(v) / len(fl)) if fl else None,
                "worst_depth_m": max((f["depth_m"] for f in v), default=0.0),
                "mean_depth_when_violating_m": (float(np.mean([f["depth_m"] for f in v])) if v else 0.0),
                "min_distance_m": min((f["min_distance_m"] for f in fl), default=None),
                "held_frames_mean": float(np.mean([f["held_frames"] for f in fl])) if fl else None,
                "arrived": len(arr), "arrival_median_s": float(np.median(arr)) if arr else None,
                "final_error_median_m": float(np.median([f["final_error_m"] for f in fl])) if fl else None,
            }
        both = [(t["nominal"]["arrival_s"], t["robust"]["arrival_s"]) for t in sel]
        both = [(a, b) for a, b in both if a is not None and b is not None]
        row["arrival_cost_median_s"] = float(np.median([b - a for a, b in both])) if both else None
        row["gust_within_w"] = int(sum(t["gust_within_w"] for t in sel))
        out[name] = row
    return out


def run(n_trials: int, seed: int = 0, n_flights: int = 5, delta: float = 0.01, zeta: float = 0.3,
        other: bool = True, quiet: bool = False, circulation: float = 1.0, program: str = "paper-2",
        jobs: int = 1, arrival_hold: float = 60.0, n_steps: int = 12, hold: float = 15.0,
        trial_hold: float | None = None) -> dict:
    from sysid.progress import Progress

    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="robust-study-") as tmp:
        tmp = Path(tmp)
        model, mset, b_n, b_r, info = identify_and_certify(tmp, n_flights, seed, delta, zeta, n_steps)
        other_model = None
        if other:
            import sysid

            ds = _write_flights(tmp, [1000 * seed + 500 + i for i in range(3)], attitude_tau=0.15)
            from sysid.errors import InputError

            tried = []
            for order in OTHER_ORDERS:
                try:
                    other_model = sysid.identify(ds, order=order, structure="decoupled")
                    break
                except InputError as exc:
                    tried.append(f"{order}: {exc}")
            info["other_model"] = None if other_model is None else {
                "order": int(other_model.continuous.A.shape[0]),
                "structure": "decoupled " + ",".join(f"{k}={v}" for k, v in order.items()), "refused": tried,
                                   "flights": "3 random-step flights, attitude_tau 0.15 s (not the set's)",
                                   "holdout_fit_percent": {k: round(float(v), 2) for k, v in
                                                           (other_model.decisions.get("holdout_fit") or {}).items()}}
    t0 = time.perf_counter()
    sets = set_flights(b_n, b_r, model, mset, other_model, seed, circulation, program, hold)
    t_sets = time.perf_counter() - t0
    arrival = arrival_cost(b_n, b_r, arrival_hold, seed, circulation) if arrival_hold > 0 else None
    rng = np.random.default_rng(seed)
    trial_hold = hold if trial_hold is None else trial_hold
    w = np.asarray(info["w_m"])
    jobs_args = []
    for i in range(n_trials):
        lo, hi = BINS[i % len(BINS)]
        size = 0.0 if hi == 0 else float(rng.uniform(lo, hi)) or hi
        jobs_args.append((i, draw_perturbation(rng, size), b_n, b_r, w, seed, circulation, program, trial_hold))
    trials = []
    t0 = time.perf_counter()
    with Progress(total=n_trials, label="robust study", unit="flights", quiet=quiet) as bar:
        if jobs > 1:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(jobs) as pool:
                for tr in pool.map(_trial, jobs_args):
                    trials.append(tr)
                    bar.advance()
        else:
            for a in jobs_args:
                trials.append(_trial(a))
                bar.advance()
    t_mc = time.perf_counter() - t0
    info["seconds"].update({"set_flights": t_sets, "monte_carlo": t_mc, "total": time.perf_counter() - t_start})
    return {
        "study": "robust (issue 24 item 4)", "seed": seed, "trials": n_trials, "bins": [_bin_name(*b) for b in BINS],
        "ranges": RANGES, "scenario": f"{program} requests on the nonlinear simulator, KF + governor at 120 Hz",
        "program": program, "hold_s": hold, "trial_hold_s": trial_hold, "circulation": circulation,
        "modelling": {
            "mass": "QuadrotorParams.mass; gravity compensation uses the true mass (calibrated hover thrust)",
            "effectiveness": "gain on the commanded PD force (kp, kd scaled), gravity share restored by the "
                             "hover-thrust calibration; the simulator has no motor model",
            "latency": "simulate(latency=): transport delay of the governor's reference",
            "gust": "QuadrotorParams.disturbance: constant force + two sinusoids (3-10 s), world frame",
            "dropout": "MocapParams.dropout_probability (mean gap 3 frames); the KF predicts",
        },
        "identification": info, "set_flights": sets, "arrival": arrival, "summary": summarise(trials), "per_trial": trials,
        "python": platform.python_version(),
    }


def print_table(doc: dict) -> None:
    s = doc["summary"]
    fmt = lambda x, k=3: "-" if x is None else f"{x:.{k}f}"  # noqa: E731
    print(f"{'bin (size)':>10s} {'n':>4s} | {'nominal viol':>12s} {'depth [m]':>9s} {'arr [s]':>7s} | "
          f"{'robust viol':>11s} {'depth [m]':>9s} {'arr [s]':>7s} | {'arr cost [s]':>12s}")
    for name in doc["bins"] + ["all"]:
        r = s[name]
        n, ro = r["nominal"], r["robust"]
        print(f"{name:>10s} {r['trials']:4d} | {n['violations']:5d} ({fmt(n['violation_rate'], 2):>4s}) "
              f"{fmt(n['worst_depth_m']):>9s} {fmt(n['arrival_median_s'], 2):>7s} | "
              f"{ro['violations']:4d} ({fmt(ro['violation_rate'], 2):>4s}) {fmt(ro['worst_depth_m']):>9s} "
              f"{fmt(ro['arrival_median_s'], 2):>7s} | {fmt(r['arrival_cost_median_s'], 2):>12s}")
    st = doc["set_flights"]
    print(f"set flights ({len(st['members'])} models): nominal {st['nominal_violations_on_set']} violations "
          f"(min {st['nominal_min_distance_on_set_m']:.4f} m), robust {st['robust_violations_on_set']} "
          f"(min {st['robust_min_distance_on_set_m']:.4f} m)")
    a = doc.get("arrival")
    if a:
        print(f"arrival, requests held {a['hold_s']:.0f} s, unperturbed plant: nominal {a['nominal']['arrival_s']} s, "
              f"robust {a['robust']['arrival_s']} s (cost {a['arrival_cost_s']} s)")
    if st["other"]:
        o = st["other"]
        print(f"{o['model']}: nominal min {o['nominal']['min_distance_m']:.4f} m, "
              f"robust min {o['robust']['min_distance_m']:.4f} m")


def main(argv=None) -> int:
    from sysid.atomic import write_json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=100, help="Monte Carlo trials (each flies both bundles)")
    ap.add_argument("--flights", type=int, default=5, help="identification flights (the set: leave one out)")
    ap.add_argument("--steps", type=int, default=12, help="random steps per identification flight")
    ap.add_argument("--hold", type=float, default=15.0,
                    help="seconds each request is held in the Monte Carlo and set flights (the paper's 15 s)")
    ap.add_argument("--trial-hold", type=float, default=None,
                    help="seconds each request is held in the Monte Carlo flights alone (default: --hold)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--delta", type=float, default=0.01, help="ERG static margin [m]")
    ap.add_argument("--zeta", type=float, default=0.3, help="ERG influence distance [m]")
    ap.add_argument("--circulation", type=float, default=1.0,
                    help="tangential gain around cylinders (0: the paper's field, which stalls behind the pipe "
                         "at delta 0.01)")
    ap.add_argument("--program", choices=("paper-2", "paper-2-press"), default="paper-2",
                    help="paper-2's requests, or them then (-1, -1, -0.9) beyond the net")
    ap.add_argument("--arrival-hold", type=float, default=60.0,
                    help="arrival cost: paper-2 on the unperturbed plant with each request held this long [s] "
                         "(0: skip)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes for the trials")
    ap.add_argument("--no-other", action="store_true", help="skip the higher-order model from other flights")
    ap.add_argument("--out", default=str(RESULTS))
    ap.add_argument("-q", "--quiet", action="store_true")
    args = ap.parse_args(argv)
    if args.steps < 3 or not args.hold > 0 or not (args.trial_hold is None or args.trial_hold > 0):
        print(f"robust_study: --steps {args.steps} --hold {args.hold} --trial-hold {args.trial_hold}: at least 3 "
              "steps (one per axis) and positive holds", file=sys.stderr)
        return 2
    doc = run(args.trials, args.seed, args.flights, args.delta, args.zeta, other=not args.no_other, quiet=args.quiet,
              circulation=args.circulation, program=args.program, jobs=args.jobs, arrival_hold=args.arrival_hold,
              n_steps=args.steps, hold=args.hold, trial_hold=args.trial_hold)
    print_table(doc)
    print(f"wrote {write_json(args.out, doc)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
