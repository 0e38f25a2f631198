"""Flights kept apart vs the same flights joined into one record (issue 23 item 1): fit and time.

Flights: :func:`sysid.sim.multiflight.multiflight` (Crazyflie-class setpoint flights with a lagged
velocity feed-forward, each flown elsewhere in the room, its own 2 cm trim, a moving start and a
draft), seeds 0-5; 5 or 8 training flights identify, ten more are unseen.  Per seed, structure
(decoupled 3+3+2 states, full 8) and number of training flights: the mean fit per axis on the
unseen flights [%] of the model identified with the flights apart (default offsets 'auto') and
joined, the offsets each chose, and the identification time (order given, and order 'auto' for
the time only).

Results: ``benchmarks/results/multiflight.json``.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_multiflight [--quick] [--out PATH]
"""

from __future__ import annotations

import argparse
import platform
import time
from pathlib import Path

import numpy as np

from sysid.atomic import write_json
from sysid.identification.n4sid import N4SID
from sysid.sim.multiflight import joined, multiflight
from sysid.validation.metrics import fit_percent

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "multiflight.json"
PLANNERS = dict(leg=(1.5, 4.0), disturbance=0.05, ff_tau=(0.05, 0.3), ff_lag=(0.0, 0.1), ff_gain=(0.7, 1.1))
UNSEEN = 10
CASES = (("decoupled", {"x": 3, "y": 3, "z": 2}, 5), ("decoupled", {"x": 3, "y": 3, "z": 2}, 8), ("full", 8, 5),
         ("full", 8, 8))


def _fit(model, flights):
    return np.mean([fit_percent(f.y, model.simulate(f.u, model.estimate_x0(f.u, f.y))) for f in flights], axis=0)


def _timed(data, **kw):
    t0 = time.perf_counter()
    est = N4SID(**kw).fit(data)
    return est.model_, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="seed 0 only")
    ap.add_argument("--out", default=str(RESULTS), help="results JSON")
    args = ap.parse_args(argv)
    rows = []
    for structure, order, n_train in CASES:
        for seed in range(1 if args.quick else 6):
            mf = multiflight(seed, **PLANNERS, trim=0.02, n_flights=n_train + UNSEEN)
            train, unseen = list(mf.flights[:n_train]), mf.flights[n_train:]
            apart, ta = _timed(train, order=order, structure=structure, horizon=25)
            one, tj = _timed([joined(train)], order=order, structure=structure, horizon=25)
            _, ta_auto = _timed(train, structure=structure)
            _, tj_auto = _timed([joined(train)], structure=structure)
            fa, fj = _fit(apart, unseen), _fit(one, unseen)
            rows.append({"structure": structure, "training_flights": n_train, "seed": seed,
                         "apart_fit": fa.tolist(), "joined_fit": fj.tolist(), "margin": (fa - fj).tolist(),
                         "offsets_chosen": apart.decisions["offsets"]["chosen"],
                         "seconds": {"apart": ta, "joined": tj, "apart_order_auto": ta_auto,
                                     "joined_order_auto": tj_auto}})
            print(f"{structure:9s} {n_train} flights seed {seed}: apart {np.round(fa, 1)} joined {np.round(fj, 1)} "
                  f"({ta:.1f} s / {tj:.1f} s; order auto {ta_auto:.1f} s / {tj_auto:.1f} s)", flush=True)
            write_json(args.out, {"benchmark": "bench_multiflight", "description": __doc__.split("\n\n")[1].replace("\n", " "),
                                  "machine": {"python": platform.python_version(), "processor": platform.machine()},
                                  "rows": rows})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
