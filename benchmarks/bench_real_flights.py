"""Identification of Crazyflie-class flights: inputs, input delay and frozen-frame handling.

Flights: the simulator's Crazyflie-class profile (:mod:`sysid.sim.crazyflie`:
PID position controller with velocity feed-forward, 30 ms input latency,
100 Hz position-only mocap with frozen frames), scenarios ``cf-square``,
``cf-random`` and ``cf-multisine``.  Training: ``cf-square`` (seed 0),
``cf-random`` (seed 1), ``cf-multisine`` (seed 2); held out (the last flight,
``holdout='last'``): ``cf-random`` (seed 3); unseen by identification and
evaluated by ``sysid.validation.validate``: ``cf-square`` (seed 5).

Configurations: inputs position vs position + velocity, input delay 0 vs
``'auto'``, frozen-frame detection on (ingest default) vs off
(``freeze_max=0``); structure decoupled, order 'auto'.  Per configuration:
held-out simulation fit per axis [%] (``decisions['holdout_fit']``), the fit on
the unseen flight and its identity baseline, the chosen delays and orders,
and the identification time.

Results: ``benchmarks/results/real_flights.json``.

    .venv/bin/python -m benchmarks.bench_real_flights [--quick]
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import platform
import sys
import time
from pathlib import Path

from sysid.atomic import write_json
from sysid.identification.identify import identify
from sysid.data.ingest import ingest_raw
from sysid.data.logs.types import PoseStream, RawLog, ReferenceStream
from sysid.sim.scenarios import simulate_scenario
from sysid.validation.validate import validate

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "real_flights.json"
TRAIN = (("cf-square", 0), ("cf-random", 1), ("cf-multisine", 2))
HELD_OUT = ("cf-random", 3)
UNSEEN = ("cf-square", 5)


def flight_dataset(name: str, seed: int, *, freeze_max: float = 1.0, **overrides):
    """Simulate a named flight and ingest it (what ``sysid ingest`` does with its log).

    Parameters
    ----------
    name : str, scenario; seed : int
    freeze_max : float, frozen-frame detection (0 turns it off) [s]
    **overrides : passed to :func:`sysid.sim.scenarios.simulate_scenario` (e.g. ``duration``)

    Returns
    -------
    Dataset
    """
    f = simulate_scenario(name, seed=seed, **overrides)
    digest = hashlib.sha256(f"{name}:{seed}:{sorted(overrides.items())}".encode()).hexdigest()
    raw = RawLog(
        path=f"{name}-{seed}.sim", sha256=digest, format="sim",
        pose=PoseStream(f.t_ns, f.position, f.quaternion, "mocap", "simulated"),
        reference=ReferenceStream(f.ref_t_ns, f.ref_position, "setpoint", "simulated",
                                  velocity=f.ref_velocity, acceleration=f.ref_acceleration),
        frame="ned",
    )
    return ingest_raw(raw, freeze_max=freeze_max)


def run_configuration(train, held, unseen, *, inputs, delay, order="auto"):
    """Identify on ``train + [held]`` (the last is held out) and validate on ``unseen``.

    Returns
    -------
    dict with ``holdout_fit``, ``unseen_fit``, ``unseen_identity``, ``delay``, ``order``, ``seconds``
    """
    t0 = time.perf_counter()
    model = identify([*train, held], holdout="last", inputs=inputs, delay=delay, order=order)
    seconds = time.perf_counter() - t0
    res = validate(model, [unseen])
    m = res.metrics()
    per_axis = model.decisions["order"].get("per_axis", {})
    return {
        "inputs": list(inputs),
        "delay_option": delay,
        "holdout_fit": model.decisions["holdout_fit"],
        "unseen_fit": m["fit_percent"],
        "unseen_identity": m["baselines"].get("identity"),
        "delay_samples": {a: d["samples"] for a, d in (model.delay or {}).items()} or {a: 0 for a in "xyz"},
        "order_per_axis": per_axis,
        "states": model.order,
        "stable": bool(model.decisions.get("stable")),
        "identify_seconds": seconds,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="one configuration (position + velocity, order 6), 10 s flights: a smoke run")
    ap.add_argument("--out", default=str(RESULTS), help="results JSON")
    args = ap.parse_args(argv)
    overrides = {"duration": 10.0} if args.quick else {}
    order = 6 if args.quick else "auto"
    configs = (
        [(("position", "velocity"), 0, True)] if args.quick
        else [(i, d, f) for f, i, d in itertools.product([True, False], [("position",), ("position", "velocity")],
                                                           [0, "auto"])]
    )
    data = {}
    rows = []
    for inputs, delay, freeze in configs:
        fmax = 1.0 if freeze else 0.0
        if fmax not in data:
            data[fmax] = (
                [flight_dataset(n, s, freeze_max=fmax, **overrides) for n, s in TRAIN],
                flight_dataset(*HELD_OUT, freeze_max=fmax, **overrides),
                flight_dataset(*UNSEEN, freeze_max=fmax, **overrides),
            )
        train, held, unseen = data[fmax]
        row = run_configuration(train, held, unseen, inputs=inputs, delay=delay, order=order)
        row["freeze_handling"] = freeze
        rows.append(row)
        fit = ", ".join(f"{a} {v:.2f}" for a, v in row["holdout_fit"].items())
        print(f"inputs {'+'.join(inputs):18s} delay {str(delay):5s} freezes {'on ' if freeze else 'off'}: "
              f"held-out fit {fit} %  delay {row['delay_samples']}  ({row['identify_seconds']:.1f} s)",
              flush=True)
        write_json(args.out, _document(rows, overrides, order, complete=len(rows) == len(configs)))
    print(f"wrote {args.out}")
    return 0


def _document(rows, overrides, order, complete: bool) -> dict:
    return {
        "benchmark": "bench_real_flights",
        "description": __doc__.split("\n\n")[1].replace("\n", " "),
        "flights": {"training": [list(t) for t in TRAIN], "held_out": list(HELD_OUT), "unseen": list(UNSEEN),
                    "overrides": overrides},
        "structure": "decoupled",
        "order": order,
        "machine": {"python": sys.version.split()[0], "platform": platform.platform()},
        "complete": complete,
        "results": rows,
    }


if __name__ == "__main__":
    raise SystemExit(main())
