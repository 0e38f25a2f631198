"""Synthesis time of the Lyapunov certificates: 6 walls + 4 obstacles.

Geofence: a 4 m x 4 m x 2.5 m box (6 walls: +-x, +-y, floor, ceiling; z down)
with 4 vertical pipes inside.  Models: the seed paper's appendix model
(``pipelines/models/paper-appendix.json``) and a random dense Hurwitz 6-state
model in a non-physical basis (seeded).  For each objective the table gives:
the number of SDPs actually solved (constraints with the same ``G^T G`` share
one: +x/-x walls, all cylinders), the wall-clock time of ``certify`` (solve +
polish + independent check) and of solving every constraint separately, and
the worst check values over the certificates.

Timing: ``time.perf_counter``, best of ``--repeat`` runs (shared machine).
Results: ``benchmarks/results/synthesis.json``.

    .venv/bin/python -m benchmarks.bench_synthesis [--repeat R]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

from sysid.certification.certificates import certify, check_certificate, cover_for
from sysid.certification.geofence import parse_geofence
from sysid.certification.lyapunov import OBJECTIVES, SynthesisOptions, synthesize
from sysid.identification.model import load_model
from sysid.atomic import write_json

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "synthesis.json"

BOX = {
    "wall": [
        {"name": "x_min", "c": [1.0, 0.0, 0.0], "d": 2.0},
        {"name": "x_max", "c": [-1.0, 0.0, 0.0], "d": 2.0},
        {"name": "y_min", "c": [0.0, 1.0, 0.0], "d": 2.0},
        {"name": "y_max", "c": [0.0, -1.0, 0.0], "d": 2.0},
        {"name": "floor", "c": [0.0, 0.0, -1.0], "d": 0.0},
        {"name": "ceiling", "c": [0.0, 0.0, 1.0], "d": 2.5},
    ],
    "cylinder": [
        {"name": "pipe_a", "center": [-0.6, 0.6], "radius": 0.045},
        {"name": "pipe_b", "center": [0.8, 0.5], "radius": 0.1},
        {"name": "pipe_c", "center": [-1.0, -1.0], "radius": 0.2},
        {"name": "pipe_d", "center": [1.2, -0.9], "radius": 0.15},
    ],
    "start": [0.0, 0.0, 0.0],
}


# Appendix P_w of the seed paper (x 1e-1), as in tests/conftest.py PAPER_PW.
PAPER_PW = 0.1 * np.array([
    [5.0869, 5.0981, 0.0001, 0.3446, 0.3610, 0.0001],
    [5.0981, 5.1194, 0.0001, 0.4039, 0.4261, 0.0002],
    [0.0001, 0.0001, 0.0005, 0.0004, 0.0004, 0.0004],
    [0.3446, 0.4039, 0.0004, 1.3942, 1.4610, 0.0006],
    [0.3610, 0.4261, 0.0004, 1.4610, 1.5416, 0.0007],
    [0.0001, 0.0002, 0.0004, 0.0006, 0.0007, 0.0008]])


def paper_reproduction(A, C) -> list[dict]:
    """Each objective on the paper's wall px + py + 1 >= 0, against the appendix P_w."""
    fence = parse_geofence({"wall": [{"name": "net", "c": [1.0, 1.0, 0.0], "d": 1.0}]}, toml_layout=True)
    rows = []
    for objective in OBJECTIVES:
        (cert,) = certify(A, C, fence, SynthesisOptions(objective))
        rows.append({"objective": objective, "max_abs_diff_to_appendix_Pw": float(np.max(np.abs(cert.P - PAPER_PW))),
                     "P_xx": float(cert.P[0, 0]), **cert.checks})
    for eps in (1e-6, 1e-5, 1e-4, 1e-3, 1e-2):
        t0 = time.perf_counter()
        (cert,) = certify(A, C, fence, SynthesisOptions("logdet", eps=eps))
        rows.append({"objective": f"logdet eps={eps:g}", "time_s": time.perf_counter() - t0,
                     "max_abs_diff_to_appendix_Pw": float(np.max(np.abs(cert.P - PAPER_PW))),
                     "P_xx": float(cert.P[0, 0]), **cert.checks})
    return rows


def random_model(seed: int):
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(6, 6))
    A = M - (np.max(np.linalg.eigvals(M).real) + 0.5) * np.eye(6)
    return A, rng.normal(size=(3, 6))


def best_of(fn, repeat):
    times, result = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return min(times), result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    fence = parse_geofence(BOX, source="bench box", toml_layout=True)
    paper = load_model(ROOT / "pipelines/models/paper-appendix.json")
    models = {"paper-appendix": (paper.continuous.A, paper.continuous.C), "random-dense-6": random_model(7)}
    rows = []
    for model_name, (A, C) in models.items():
        for objective in OBJECTIVES:
            options = SynthesisOptions(objective)
            t_shared, certs = best_of(lambda: certify(A, C, fence, options), args.repeat)

            def separately():
                for con in fence.constraints:
                    G = cover_for(C, con)
                    check_certificate(A, synthesize(A, G, options), G, con.name)

            t_sep, _ = best_of(separately, args.repeat)
            n_solves = len({np.round(cover_for(C, c).T @ cover_for(C, c), 12).tobytes()
                            for c in fence.constraints})
            rows.append({
                "model": model_name, "objective": objective,
                "n_walls": len(fence.walls), "n_cylinders": len(fence.cylinders),
                "n_solves": n_solves,
                "certify_s": t_shared, "separately_s": t_sep,
                "worst_lyapunov_max_eig": max(c.checks["lyapunov_max_eig"] for c in certs),
                "worst_cover_min_eig": min(c.checks["cover_min_eig"] for c in certs),
                "min_P_min_eig": min(c.checks["P_min_eig"] for c in certs),
            })
    reproduction = paper_reproduction(*models["paper-appendix"])
    import clarabel
    import cvxpy
    doc = {
        "benchmark": "synthesis of certificates for 6 walls + 4 cylinders",
        "timing": f"time.perf_counter, best of {args.repeat}",
        "environment": {"python": sys.version.split()[0], "platform": platform.platform(),
                        "cvxpy": cvxpy.__version__, "clarabel": getattr(clarabel, "__version__", "?"),
                        "numpy": np.__version__},
        "rows": rows,
        "paper_wall_reproduction": reproduction,
    }
    write_json(RESULTS, doc, indent=1)
    head = f"{'model':16s} {'objective':9s} {'solves':>6s} {'certify [s]':>11s} {'each [s]':>9s} " \
           f"{'max eig(AP+PA)':>15s} {'min eig(P-GG)':>14s} {'min eig P':>10s}"
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['model']:16s} {r['objective']:9s} {r['n_solves']:6d} {r['certify_s']:11.3f} "
              f"{r['separately_s']:9.3f} {r['worst_lyapunov_max_eig']:15.3e} "
              f"{r['worst_cover_min_eig']:14.3e} {r['min_P_min_eig']:10.3e}")
    print()
    print(f"{'objective':16s} {'max|P-P_w|':>10s} {'P_xx':>7s} {'max eig(AP+PA)':>15s} {'min eig(P-cc)':>14s} {'min eig P':>10s}")
    for r in reproduction:
        print(f"{r['objective']:16s} {r['max_abs_diff_to_appendix_Pw']:10.2e} {r['P_xx']:7.4f} "
              f"{r['lyapunov_max_eig']:15.3e} {r['cover_min_eig']:14.3e} {r['P_min_eig']:10.3e}")
    print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
