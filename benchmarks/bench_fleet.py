"""Fleet identification at scale: local vs dask, merged-R vs stacking all samples (issue 16).

A simulated fleet (``sysid.sim.fleet``: default 50 vehicles x 20 flights, one vehicle with
the degraded motor) is identified -- one model per vehicle plus the fleet model -- three
ways, each in its own subprocess so peak memory is its own:

- ``local``:   ``merged.fit_fleet_local`` (both merge rounds in one process, log by log);
- ``dask``:    ``merged.fit_fleet_dask`` on a new ``LocalCluster`` of ``--workers`` worker
  processes (one thread each, configured as the fleet stage's: ``local_cluster`` with
  ``CLUSTER_CONFIG``; every step of the fit runs on the workers); reported: wall time, each
  worker's peak resident memory (``ru_maxrss`` read on the worker by ``client.run``), and
  dask's own transfer counters (``Worker.transfer_outgoing_bytes_total`` and
  ``transfer_outgoing_log``, split into worker-to-worker and worker-to-client bytes;
  ``bytes_sent`` their sum, against ``contribution_bytes_per_log`` and the logs);
- ``stacked``: every log's samples loaded into one process and one
  ``N4SID(...).fit`` on all of them (the fleet model only), factorization 'auto'
  (the structured correlation method at this size) and, unless ``--no-stacked-qr``,
  'qr' (the same streaming QR the merged fit uses, so agreement is to rounding).

Agreement: largest relative error of the fleet model's discrete eigenvalues and of its
Markov parameters (``C A^k B``, k < 50, relative to the largest) against the merged fit.
Wall times are ``time.perf_counter`` around the fit only (reading logs included, since
the merged fit reads them where it runs); one BLAS thread everywhere.  Every phase has
imported ``sysid.identification`` before its timer (the log readers are imported inside it):
the dask phase has its workers import it first (``worker_import_s``, a cold cluster's start-up;
``--cold`` times the fit with those imports inside instead).  On a shared machine wall times
follow the load; ``cpu_s`` is the work each phase did (the dask phase: the driver's plus the
busiest worker's, its critical path when every worker has a core), ``load_average`` the
machine's at the start and the end.

``--scheduler ADDRESS`` runs the dask phase on an existing cluster instead of a new one (with that
scheduler's configuration): its workers' counters are read as differences over the fit, their peak
memory is their lifetime's.  ``--in-process`` runs the phases one after the other in this process
(the smoke test's quick look: peak memory is then this process's so far, not each phase's own).

    .venv/bin/python -m benchmarks.bench_fleet [--fleet DIR] [--vehicles 50 --flights 20] [--smoke]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "fleet.json"
OPTIONS = {"order": 6}

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def _fleet_logs(fleet: Path) -> dict:
    from sysid.sim.fleet import read_vehicle_id

    by: dict = {}
    for path in sorted(fleet.glob("*/flight-*.mcap")):
        by.setdefault(read_vehicle_id(path), []).append(str(path))
    return by


def _select(by: dict, vehicles: int, flights: int) -> dict:
    ids = sorted(by)[:vehicles]
    return {v: by[v][:flights] for v in ids}


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _invariants(est, k: int = 50) -> dict:
    import numpy as np

    A, B, C = est.A_, est.B_, est.C_
    out, X = [], B
    for _ in range(k):
        out.append(C @ X)
        X = A @ X
    eig = np.sort_complex(np.linalg.eigvals(A))
    return {"eig": [[float(z.real), float(z.imag)] for z in eig], "markov": np.array(out).tolist()}


def _cpu_s() -> float:
    """CPU seconds of this process so far (user + system, every thread)."""
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


def _import_library():
    """What every phase has imported before its timer starts (the log readers are imported inside)."""
    import sysid.identification.merged  # noqa: F401


def _phase(args) -> dict:
    """One measurement, in this (child) process."""
    from sysid.identification import merged as M

    by = _select(_fleet_logs(Path(args.fleet)), args.vehicles, args.flights)
    opts = dict(OPTIONS, horizon=args.horizon) if args.horizon else dict(OPTIONS)
    if args.factorization != "auto" and args.phase in ("local", "dask"):
        opts["factorization"] = args.factorization  # the merged fit's; the stacked fits choose their own
    n_logs = sum(len(v) for v in by.values())
    out = {"phase": args.phase, "vehicles": len(by), "logs": n_logs, "options": opts}
    if args.phase == "local":
        t, c = time.perf_counter(), _cpu_s()
        models, fleet = M.fit_fleet_local(by, opts)
        out["wall_s"], out["cpu_s"] = time.perf_counter() - t, _cpu_s() - c
        out["peak_mib"] = _peak_mib()
    elif args.phase == "dask":
        with _cluster(args) as client:
            client.run(lambda: None)
            if not args.cold:  # the workers import what this process imported before its timer, as stacked's
                t = time.perf_counter()
                client.run(_import_library)
                out["worker_import_s"] = time.perf_counter() - t
            out["cold"] = bool(args.cold)
            cpu0, since = client.run(_cpu_s), client.run(_transfer_mark)
            t, c = time.perf_counter(), _cpu_s()
            models, fleet = M.fit_fleet_dask(client, by, opts)
            out["wall_s"], out["driver_cpu_s"] = time.perf_counter() - t, _cpu_s() - c
            cpu = {w: v - cpu0[w] for w, v in client.run(_cpu_s).items()}
            out["worker_cpu_s"] = cpu
            # the work on the critical path when each worker has a core of its own
            out["cpu_s"] = out["driver_cpu_s"] + max(cpu.values())

            def counters(dask_worker):
                import resource as r

                mark = since[dask_worker.address]
                peers = client_bytes = entries = 0
                for entry in dask_worker.transfer_outgoing_log:
                    if entry.get("start", 0.0) < mark["t"]:
                        continue  # a transfer before the fit (a cluster that was there before)
                    entries += 1
                    who = str(entry.get("who", ""))
                    if who in dask_worker_peers:
                        peers += entry.get("total", 0)
                    else:
                        client_bytes += entry.get("total", 0)
                return {"peak_mib": r.getrusage(r.RUSAGE_SELF).ru_maxrss / 1024.0,
                        "outgoing_bytes_total": int(dask_worker.transfer_outgoing_bytes_total) - mark["bytes"],
                        "outgoing_to_workers": int(peers), "outgoing_to_others": int(client_bytes),
                        "outgoing_count_total": int(dask_worker.transfer_outgoing_count_total) - mark["count"],
                        "log_entries": entries}

            addrs = list(client.scheduler_info()["workers"])
            dask_worker_peers = set(addrs)
            out["workers"] = client.run(counters)
            out["driver_peak_mib"] = _peak_mib()
    elif args.phase in ("stacked", "stacked-qr"):
        from sysid.identification.n4sid import N4SID

        t, c = time.perf_counter(), _cpu_s()
        segs = [s for v in by for p in by[v] for s in M.load_segments(p)]
        fleet = N4SID(**opts, factorization="qr" if args.phase == "stacked-qr" else "auto").fit(segs)
        out["wall_s"], out["cpu_s"] = time.perf_counter() - t, _cpu_s() - c
        out["peak_mib"] = _peak_mib()
        out["samples"] = int(sum(s.u.shape[0] for s in segs))
        out["raw_bytes"] = int(sum(s.u.nbytes + s.y.nbytes for s in segs))
        out["factorization"] = fleet.model_.decisions["per_axis"]["x"]["factorization"]
        models = None
    else:
        raise SystemExit(f"unknown phase {args.phase}")
    out["fleet"] = _invariants(fleet)
    if models is not None:
        from sysid.validation import fleet as F

        doc = F.fleet_statistics({v: m.model_ for v, m in models.items()}, fleet.model_,
                                 flights={v: len(p) for v, p in by.items()})
        out["outliers"] = doc["outliers"]
        out["distances"] = {v: d["distance"] for v, d in doc["vehicles"].items()}
        out["merged_samples"] = fleet.model_.decisions["merged"]["samples"]
        c = M.log_contribution(by[next(iter(by))][0], opts)
        out["contribution_bytes_per_log"] = c.nbytes
        out["hankel_height"] = [int(R.shape[0]) for R in c.factors]
    return out


@contextlib.contextmanager
def _cluster(args):
    """A client of the cluster the dask phase runs on: a new LocalCluster of ``args.workers`` worker
    processes configured as the fleet stage's (``local_cluster``, ``CLUSTER_CONFIG``), or the one at
    ``args.scheduler``."""
    from distributed import Client

    from sysid.fleet.stage import CLUSTER_CONFIG, local_cluster

    if args.scheduler:
        with Client(args.scheduler) as client:
            yield client
        return
    with local_cluster(args.workers, CLUSTER_CONFIG, silence_logs=40) as cluster, Client(cluster) as client:
        yield client


def _transfer_mark(dask_worker) -> dict:
    """Where a worker's transfer counters stand (the fit's traffic is counted from there)."""
    return {"t": time.time() + dask_worker.scheduler_delay,
            "bytes": int(dask_worker.transfer_outgoing_bytes_total),
            "count": int(dask_worker.transfer_outgoing_count_total)}


def _agreement(a: dict, b: dict) -> dict:
    import numpy as np

    ea = np.array([complex(*z) for z in a["eig"]])
    eb = np.array([complex(*z) for z in b["eig"]])
    ma, mb = np.array(a["markov"]), np.array(b["markov"])
    return {"eig_rel": float(np.max(np.abs(ea - eb) / np.abs(ea))),
            "markov_rel": float(np.max(np.abs(ma - mb)) / np.max(np.abs(ma)))}


PHASE_TIMEOUT_S = 1800
SMOKE_PHASE_TIMEOUT_S = 300
"""Longest a phase may run [s] (the full-size dask phase takes minutes; the smoke size seconds)."""


def _run_phase(phase: str, args, fleet: Path) -> dict:
    print(f"-- {phase}", flush=True)
    if args.in_process:
        return json.loads(json.dumps(_phase(argparse.Namespace(**{**vars(args), "phase": phase,
                                                                     "fleet": str(fleet)}))))
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as fh:
        tmp = fh.name
    cmd = [sys.executable, "-m", "benchmarks.bench_fleet", "--phase", phase, "--fleet", str(fleet),
           "--vehicles", str(args.vehicles), "--flights", str(args.flights), "--workers", str(args.workers),
           "--factorization", args.factorization, *(["--cold"] if args.cold else []),
           *(["--scheduler", args.scheduler] if args.scheduler else []),
           "--phase-out", tmp] + (["--horizon", str(args.horizon)] if args.horizon else [])
    try:  # a phase that hangs (a cluster that never comes up) fails the benchmark, it does not stall it
        limit = SMOKE_PHASE_TIMEOUT_S if getattr(args, "smoke", False) else PHASE_TIMEOUT_S
        rc = subprocess.call(cmd, cwd=ROOT, timeout=limit)
    except subprocess.TimeoutExpired:
        return {"phase": phase, "failed": f"no result in {limit} s"}
    if rc != 0:
        return {"phase": phase, "failed": f"exit {rc}"}
    data = json.loads(Path(tmp).read_text())
    os.unlink(tmp)
    return data


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fleet", help="an existing fleet directory (python -m sysid.sim.fleet); default: simulate one")
    ap.add_argument("--vehicles", type=int, default=50)
    ap.add_argument("--flights", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--horizon", type=int, default=None, help="block rows (default: the N4SID default)")
    ap.add_argument("--factorization", choices=("auto", "qr", "correlation"), default="auto",
                    help="the merged fit's Hankel factor per log: Gram matrices ('auto', 'correlation'; the QR "
                         "merge when their sum is not safely positive definite) or streaming-QR factors ('qr')")
    ap.add_argument("--smoke", action="store_true", help="3 vehicles x 2 short flights, horizon 10")
    ap.add_argument("--no-stacked-qr", action="store_true")
    ap.add_argument("--cold", action="store_true",
                    help="time the dask fit on workers that have not imported sysid yet (their imports timed in)")
    ap.add_argument("--scheduler", default=None,
                    help="address of a running Dask scheduler for the dask phase (default: a new LocalCluster)")
    ap.add_argument("--phases", default=None,
                    help="comma-separated phases to run among local, dask, stacked, stacked-qr (default: all)")
    ap.add_argument("--in-process", action="store_true",
                    help="run the phases in this process (peak memory then not each phase's own)")
    ap.add_argument("--out", default=None, help=f"results JSON (default {RESULTS.relative_to(ROOT)}; smoke: none)")
    ap.add_argument("--phase", help=argparse.SUPPRESS)
    ap.add_argument("--phase-out", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.phase:
        Path(args.phase_out).write_text(json.dumps(_phase(args)))
        return 0
    if args.smoke:
        args.vehicles, args.flights, args.horizon = 3, 2, args.horizon or 10
    tmpdir = None
    if args.fleet:
        fleet = Path(args.fleet)
    else:
        from sysid.sim.fleet import write_fleet

        tmpdir = tempfile.TemporaryDirectory(prefix="bench-fleet-")
        fleet = Path(tmpdir.name)
        t = time.perf_counter()
        write_fleet(fleet, args.vehicles, args.flights, steps=3 if args.smoke else 6, jobs=args.workers, quiet=True)
        print(f"simulated {args.vehicles} x {args.flights} flights in {time.perf_counter() - t:.1f} s", flush=True)
    phases = ["local", "dask", "stacked"] + ([] if args.no_stacked_qr else ["stacked-qr"])
    if args.phases:
        chosen = [p for p in args.phases.split(",") if p]
        unknown = sorted(set(chosen) - {"local", "dask", "stacked", "stacked-qr"})
        if unknown:
            ap.error(f"--phases: unknown phase(s) {', '.join(unknown)}")
        phases = [p for p in phases if p in chosen]
    load_start = os.getloadavg()
    res = {p: _run_phase(p, args, fleet) for p in phases}
    ok = [p for p in phases if "failed" not in res[p]]
    summary = {}
    if "local" in ok and "dask" in ok:
        summary["wall_ratio_local_over_dask"] = res["local"]["wall_s"] / res["dask"]["wall_s"]
        summary["dask_equals_local"] = _agreement(res["local"]["fleet"], res["dask"]["fleet"])
        summary["worker_peak_mib"] = [w["peak_mib"] for w in res["dask"]["workers"].values()]
        summary["bytes_worker_to_worker"] = sum(w["outgoing_to_workers"] for w in res["dask"]["workers"].values())
        summary["bytes_worker_to_client"] = sum(w["outgoing_to_others"] for w in res["dask"]["workers"].values())
        summary["bytes_sent"] = summary["bytes_worker_to_worker"] + summary["bytes_worker_to_client"]
        summary["bytes_sent_per_log_contribution"] = summary["bytes_sent"] / res["local"]["contribution_bytes_per_log"]
        if "stacked" in ok:
            summary["wall_ratio_dask_over_stacked"] = res["dask"]["wall_s"] / res["stacked"]["wall_s"]
            summary["cpu_ratio_dask_over_stacked"] = res["dask"]["cpu_s"] / res["stacked"]["cpu_s"]
    for p in ("stacked", "stacked-qr"):
        if p in ok and "local" in ok:
            summary[f"merged_vs_{p}"] = {**_agreement(res[p]["fleet"], res["local"]["fleet"]),
                                         "wall_ratio_stacked_over_merged_local": res[p]["wall_s"] / res["local"]["wall_s"],
                                         "peak_mib_stacked": res[p]["peak_mib"], "peak_mib_merged": res["local"]["peak_mib"],
                                         "factorization": res[p]["factorization"]}
    doc = {"benchmark": "fleet", "vehicles": args.vehicles, "flights_per_vehicle": args.flights,
           "merged_factorization": args.factorization,
           "machine": {"python": platform.python_version(), "platform": platform.platform(),
                       "cpus": os.cpu_count(), "load_average_at_start": load_start,
                       "load_average_at_end": os.getloadavg()},
           "phases": res, "summary": summary}
    for p in ("local", "dask", "stacked", "stacked-qr"):
        for key in ("fleet",):
            if p in res:
                res[p].pop(key, None)
    print(json.dumps(summary, indent=2))
    out = args.out or (None if args.smoke else str(RESULTS))
    if out:
        from sysid.atomic import write_json

        write_json(out, doc)
        print(f"wrote {out}")
    if tmpdir is not None:
        tmpdir.cleanup()
    return 0 if len(ok) == len(phases) else 1


if __name__ == "__main__":
    sys.exit(main())
