"""The Crazyflie-class lab path, measured (issue 23): what a lab gets from the shipped flights.

Flights: ``data/cf-01.csv`` (random waypoints, a planner that publishes the velocity 80 ms
late) and ``data/cf-02.csv`` (multisine, feed-forward 0.7 of the derivative) train;
``data/cf-03.mcap`` (squares, never seen by identification) is the unseen flight.  The
profile (:mod:`sysid.sim.crazyflie`): 30 ms input latency, a 100 Hz position-only mocap that
freezes and loses the body for 0.1-0.3 s on fast edges.

Measured, each on the unseen flight (simulation fit per axis [%], measured samples only):

- ``apart_vs_joined``: the two training flights kept apart as segments vs joined into one
  record (the second appended to the first), same options (decoupled, inputs position +
  velocity, x=3,y=3,z=2);
- ``dropouts_kept_vs_cut``: ingest with the default ``gap_max`` (0.5 s: dropouts stay inside
  their flight as unmeasured outputs) vs ``gap_max = 0.05`` s (every dropout cuts the flight;
  pieces under ``min_segment`` are dropped);
- ``lab_path`` (not in ``--quick``): identify with order auto and delay auto, validate,
  certify ``pipelines/geofences/cf-room.toml`` (a 4 m room with a pillar), bundle, fly the
  requests of ``pipelines/crazyflie.toml`` on the identified model (``plant='model'``; ``--objective``
  the certificates' SDP objective: the trace SDP of a model with long delay chains may not converge):
  arrival, closest approach per constraint, held and violation frames; the measured-state
  prediction error at 0.01 / 0.1 / 0.5 s (1 / 10 / 50 steps).

Results: ``benchmarks/results/cf_lab_path.json``.

    .venv/bin/python -m benchmarks.cf_lab_path [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TRAIN = ("cf-01.csv", "cf-02.csv")
UNSEEN = "cf-03.mcap"
IDENTIFY = dict(inputs=("position", "velocity"), structure="decoupled", weight="n4sid",
                order={"x": 3, "y": 3, "z": 2})
QUICK = 1000
"""Samples of each training flight in ``--quick`` (10 s at 100 Hz)."""
REQUESTS = ((1.2, 1.0, -1.2, 10.0), (-1.2, 1.2, -0.8, 8.0), (1.0, -1.2, -1.0, 8.0), (-1.0, -1.0, -1.0, 8.0))


def _round(d, k=2):
    return {a: round(float(v), k) for a, v in d.items()}


def _ingest(data: Path, **options):
    import sysid

    return [sysid.ingest(str(data / name), velocity="smoother", **options) for name in (*TRAIN, UNSEEN)]


def _unseen_fit(model, unseen) -> dict:
    from sysid.validation.validate import validate

    m = validate(model, [unseen], uncertainty="none", disturbance_bound=False).metrics()
    return {"fit": _round(m["fit_percent"]), "identity": _round(m["baselines"]["identity"])}


def _segments(datasets):
    from sysid.data.dataset import split_segments

    return split_segments(list(datasets), "none", inputs=IDENTIFY["inputs"])[0]


def _fit(segments):
    from sysid.identification.missing import fit_with_missing
    from sysid.identification.n4sid import N4SID

    opts = {k: v for k, v in IDENTIFY.items() if k != "inputs"}
    if any(s.measured is not None for s in segments):
        est = fit_with_missing(segments, opts)[0]
    else:
        est = N4SID(**opts).fit(segments)
    names = ("ref_x", "ref_y", "ref_z", "ref_vx", "ref_vy", "ref_vz")
    return dataclasses.replace(est.model_, inputs=names)


def _joined(segments):
    """All segments as one record, end to end (what 'the same data concatenated' means)."""
    from sysid.data.dataset import IOData

    masks = [np.ones(s.y.shape[0], bool) if s.measured is None else s.measured for s in segments]
    measured = np.concatenate(masks)
    return [IOData("joined", np.vstack([s.u for s in segments]), np.vstack([s.y for s in segments]),
                   segments[0].dt, measured=None if measured.all() else measured)]


def apart_vs_joined(data: Path, quick: bool) -> dict:
    *train, unseen = _ingest(data)
    segs = _segments(train)
    if quick:  # the first 10 s of each flight
        segs = [dataclasses.replace(s, u=s.u[:QUICK], y=s.y[:QUICK],
                                    measured=None if s.measured is None else s.measured[:QUICK]) for s in segs]
    out = {}
    for name, use in (("apart", segs), ("joined", _joined(segs))):
        t = time.perf_counter()
        model = _fit(use)
        out[name] = {**_unseen_fit(model, unseen), "seconds": round(time.perf_counter() - t, 1),
                     "segments": len(use)}
    return out


def dropouts_kept_vs_cut(data: Path) -> dict:
    out = {}
    for name, gap in (("kept", None), ("cut", 0.05)):
        sets = _ingest(data, **({} if gap is None else {"gap_max": gap}))
        *train, unseen = sets
        segs = _segments(train)
        kept_s = sum(s.y.shape[0] for s in segs) * segs[0].dt
        model = _fit(segs)
        out[name] = {**_unseen_fit(model, unseen), "gap_max_s": gap if gap is not None else 0.5,
                     "training_segments": len(segs), "training_seconds": round(kept_s, 1)}
    return out


def lab_path(data: Path, work: Path, objective: str = "trace") -> dict:
    import sysid
    from sysid.closedloop.stage import ScenarioOptions, fly
    from erg import load_bundle

    *train, unseen = _ingest(data)
    t = time.perf_counter()
    model = sysid.identify(train, inputs=["position", "velocity"], structure="decoupled", weight="n4sid",
                           holdout="none", order="auto", delay="auto")
    t_id = time.perf_counter() - t
    from sysid.errors import InfeasibleSynthesis, InputError

    result = sysid.validate(model, [unseen])
    metrics = result.metrics()
    out = {
        "identify_seconds": round(t_id, 1),
        "objective": objective,
        "n_states": int(model.order),
        "order": model.decisions["order"]["per_axis"],
        "delay": {a: d.get("samples") for a, d in (model.decisions.get("delay", {}).get("per_axis") or {}).items()},
        "unseen_fit": _round(metrics["fit_percent"]),
        "identity": _round(metrics["baselines"]["identity"]),
        "verdict": metrics["verdict"]["status"],
        "prediction_mean_error_m": {f"{int(h) * 0.01:g} s": round(float(v), 4)
                                    for h, v in metrics["prediction"].items()},
    }
    try:
        certs = sysid.certify(model, str(ROOT / "pipelines/geofences/cf-room.toml"), objective=objective)
        doc = sysid.bundle(model, certs, validation=result, out=str(work / "bundle.json"))
    except (InputError, InfeasibleSynthesis) as exc:  # a refusal is a result of the study, said as the CLI says it
        out["refused"] = f"{type(exc).__name__}: {exc}"[:600]
        return out
    bundle = load_bundle(work / "bundle.json")
    out["zero_feedforward_model"] = doc["model"]["feedforward"].get("zero_feedforward_model")
    out["bundle_states"] = bundle.n_states
    out["input_delay_s"] = None if bundle.input_delay is None else [round(float(x), 3) for x in bundle.input_delay]
    for key, plant in (("scenario", "model"), ("scenario_sim", "crazyflie")):
        run, _ = fly(bundle, "across", ScenarioOptions(plant=plant, requests=REQUESTS, circulation=1.0))
        m = run.metrics
        out[key] = {"plant": plant, "arrival_time_s": m.get("arrival_time"), "held_steps": m.get("held_steps"),
                    "violation_steps": m.get("violation_steps"), "closest_m": _round(m.get("closest", {}), 3),
                    "requests_reached": [r["error_at_end"] < 0.05 for r in m.get("requests", [])]}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="apart vs joined on 10 s of each flight only")
    ap.add_argument("--data", default=str(ROOT / "data"))
    ap.add_argument("--objective", default="trace", help="certificate objective of the lab path (trace, lyapunov)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/cf_lab_path.json"))
    args = ap.parse_args(argv)
    data = Path(args.data)
    res = {"python": sys.version.split()[0], "machine": platform.machine(),
           "apart_vs_joined": apart_vs_joined(data, args.quick)}
    if not args.quick:
        res["dropouts_kept_vs_cut"] = dropouts_kept_vs_cut(data)
        with tempfile.TemporaryDirectory() as tmp:
            res["lab_path"] = lab_path(data, Path(tmp), args.objective)
    from sysid.atomic import write_json

    write_json(Path(args.out), res)
    print(res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
