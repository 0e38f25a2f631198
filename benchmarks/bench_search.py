"""What order and delay search cost (issue 28 item 3): ``delay='auto'`` against one fit at a given
delay, and ``order='auto'`` on a 1M-sample record.

- delay: the Crazyflie-class flights of :mod:`benchmarks.bench_real_flights` (three training
  flights and the held-out one, inputs position + velocity, decoupled, order 'auto'), identified
  with ``delay='auto'`` and with the delay it chose given (one fit, which searches no delay: its
  model's delay decision says 'given'); the ratio is the search's cost;
- order: bench_n4sid's record of the appendix model at 1,000,000 samples (120 Hz), the estimator's
  defaults (decoupled, horizon 0.5 s) with ``order='auto'``, against the order it chose given.

Each run is its own process with ``SYSID_BLAS_THREADS=1``, the delay runs' whole identification inside
that limit as the CLI runs it (not only the N4SID fits: the fill and fit loop around them spun a second
BLAS thread, 2.9-5.2 s CPU for the same fit on a loaded machine) (``--repeat``: the run with the least CPU
time of several is kept, every run listed); wall and CPU time, the child's peak
resident memory (VmHWM, as bench_n4sid reads it) and the choices; the load average beside them (shared machine),
and the code measured: the git revision and the files of the package that differ from it (a shared working tree).

    .venv/bin/python -m benchmarks.bench_search [--only delay|order] [--samples N] [--repeat N] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "search.json"
ORDER_SAMPLES = 1_000_000


def _flights():
    from benchmarks.bench_real_flights import HELD_OUT, TRAIN, flight_dataset

    return [flight_dataset(n, s) for n, s in TRAIN] + [flight_dataset(*HELD_OUT)]


def child(kind: str, data: Path, option: str) -> dict:
    from benchmarks.bench_n4sid import _peak_rss_mb

    if kind == "delay":
        import pickle

        from sysid.identification.identify import identify

        from sysid.threads import blas_limit, configured

        datasets = pickle.loads(data.read_bytes())
        delay = option if option == "auto" else json.loads(option)
        c0, t0 = time.process_time(), time.perf_counter()
        with blas_limit(configured() or None):  # as `sysid identify` runs: one thread outside N4SID too
            model = identify(datasets, holdout="last", inputs=("position", "velocity"), delay=delay, order="auto")
        choice = {"delay": {a: d["samples"] for a, d in (model.delay or {}).items()} or {a: 0 for a in "xyz"},
                  "order": model.decisions["order"].get("per_axis"), "delay_mode": model.decisions["delay"]["mode"]}
    else:
        from benchmarks.bench_n4sid import DT
        from sysid.identification.n4sid import N4SID

        with np.load(data) as f:
            u, y = f["u"], f["y"]
        order = option if option == "auto" else json.loads(option)
        c0, t0 = time.process_time(), time.perf_counter()
        est = N4SID(order=order).fit(u, y, dt=DT)
        choice = {"order": est.model_.decisions["order"].get("per_axis")}
    return {"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
            "peak_rss_mb": _peak_rss_mb(), **choice}


def _run(kind: str, data: Path, option: str, repeat: int = 1) -> dict:
    """``repeat`` runs, each in its own process; the row of the one with the least CPU time, with every
    run's times and load in ``runs`` (on a shared machine the least is the steadiest figure)."""
    env = dict(os.environ, SYSID_BLAS_THREADS="1")
    rows = []
    for _ in range(max(1, int(repeat))):
        load = os.getloadavg()[0]
        proc = subprocess.run([sys.executable, "-m", "benchmarks.bench_search", "--child", kind, "--data", str(data),
                               "--option", option], cwd=ROOT, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(proc.stderr.strip().splitlines()[-1])
        row = {"kind": kind, "option": option, "load_1min": load, **json.loads(proc.stdout.strip().splitlines()[-1])}
        print(f"{kind:>5} {option:<28} wall {row['wall_s']:8.2f} s  cpu {row['cpu_s']:8.2f} s  "
              f"{row['peak_rss_mb']:7.1f} MB  {row.get('delay', '')} {row['order']}  (load {load:.1f})", flush=True)
        rows.append(row)
    choices = {json.dumps({k: r.get(k) for k in ("delay", "order")}, sort_keys=True) for r in rows}
    if len(choices) > 1:
        raise RuntimeError(f"{kind} {option}: the runs chose differently: {sorted(choices)}")
    best = dict(min(rows, key=lambda r: r["cpu_s"]))
    best["runs"] = [{k: r[k] for k in ("wall_s", "cpu_s", "peak_rss_mb", "load_1min")} for r in rows]
    return best


def _code() -> dict:
    """The revision measured and the package files that differ from it (uncommitted work is measured too)."""
    def git(*args):
        proc = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)
        return proc.stdout if proc.returncode == 0 else None

    revision, changed = git("rev-parse", "--short", "HEAD"), git("status", "--porcelain", "--", "sysid", "benchmarks")
    return {"revision": None if revision is None else revision.strip(),
            "modified": None if changed is None else sorted(line[3:] for line in changed.splitlines() if line)}


def benchmark(only=None, out: Path | None = RESULTS, samples: int = ORDER_SAMPLES, repeat: int = 1) -> dict:
    rows, code = [], _code()  # before the runs: another session may commit while they run
    with tempfile.TemporaryDirectory(prefix="bench_search_") as tmp:
        if only in (None, "delay"):
            import pickle

            data = Path(tmp) / "flights.pkl"
            data.write_bytes(pickle.dumps(_flights()))
            auto = _run("delay", data, "auto", repeat)
            given = _run("delay", data, json.dumps(auto["delay"]), repeat)
            if (auto["delay_mode"], given["delay_mode"]) != ("auto", "given"):  # one fit: no delay search
                raise RuntimeError(f"delay modes {auto['delay_mode']!r}, {given['delay_mode']!r}: expected auto, given")
            rows += [auto, given]
        if only in (None, "order"):
            from benchmarks.bench_n4sid import make_record

            u, y = make_record(samples, np.random.default_rng([2026, samples]))
            data = Path(tmp) / "order.npz"
            np.savez(data, u=u, y=y)
            auto = _run("order", data, "auto", repeat)
            given = _run("order", data, json.dumps(auto["order"]), repeat)
            rows += [auto, given]
    ratios = {}
    for kind in ("delay", "order"):
        pair = [r for r in rows if r["kind"] == kind]
        if len(pair) == 2:
            ratios[kind] = {"auto_over_given_wall": pair[0]["wall_s"] / pair[1]["wall_s"],
                            "auto_over_given_cpu": pair[0]["cpu_s"] / pair[1]["cpu_s"]}
    doc = {"benchmark": "search", "blas_threads": 1, "cpus": os.cpu_count(), "code": code,
           "order_samples": samples if only in (None, "order") else None, "repeat": repeat, "results": rows,
           "ratios": ratios}
    print(json.dumps(ratios))
    if out is not None:
        from sysid.atomic import write_json

        write_json(out, doc)
    return doc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("delay", "order"))
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--samples", type=int, default=ORDER_SAMPLES, help="samples of the order search's record")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each configuration (the least CPU time is kept)")
    ap.add_argument("--child", choices=("delay", "order"), help=argparse.SUPPRESS)
    ap.add_argument("--data", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--option", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.data, args.option)))
        return 0
    benchmark(args.only, args.out, args.samples, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
