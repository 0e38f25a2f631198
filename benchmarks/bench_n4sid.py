"""Subspace identification side by side: ours vs SLICOT (ctrlsys), SIPPY and nfoursid.

System: the seed paper's appendix model (6 states, 3 inputs, 3 outputs),
sampled by zero-order hold at 120 Hz; input: random step sequences on all
three axes (holds of 0.25-1.5 s, +-0.6 m around hover); output noise 1 mm.
Every tool gets the same training record of N samples (one segment), the same
number of block rows and the true order 6.  Held-out fit: a separate 100 s
record, initial state fitted by least squares, NRMSE fit averaged over the
three outputs.  Eigenvalue error: largest relative error of the continuous
eigenvalues ``log(z)/dt`` against the truth (matched by assignment).

Each (tool, N) runs in its own subprocess with an address-space cap
(``resource.setrlimit(RLIMIT_AS)``) and a timeout, one BLAS thread (the
machine is shared); the wall time is that of the identification calls only
(``time.perf_counter``), the peak memory is the child's resident high-water
mark (``ru_maxrss``, including the interpreter and the data).  A tool that
fails, runs out of memory or time at some N is reported as failed there and
not run at larger N.

Tools:
- ours:      ``sysid.N4SID(order=6, structure='full', weight='moesp')`` (factorization 'auto')
- ours-qr:   the same with ``factorization='qr'`` (streaming QR at every N)
- ours-decoupled: ``structure='decoupled'``, order 2 per axis (the appendix model's structure)
- slicot:    ctrlsys IB01AD (MOESP, fast QR) + IB01BD (A, C) + IB01CD (B, D, x0)
- sippy:     sippy_unipi OLSims, weights 'N4SID'
- nfoursid:  nfoursid.NFourSID subspace_identification + system_identification

    .venv/bin/python -m benchmarks.bench_n4sid [--sizes 2000 20000 ...] [--tools ...] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "n4sid.json"
TOOLS = ("ours", "ours-qr", "ours-decoupled", "slicot", "sippy", "nfoursid")
SIZES = (2_000, 20_000, 100_000, 1_000_000)
DT = 1.0 / 120.0
HORIZON = 15
ORDER = 6
VALIDATION_SAMPLES = 12_000

# The seed paper's appendix model, from its one copy (pipelines/models/paper-appendix.json).
_PAPER = json.loads((Path(__file__).resolve().parents[1] / "pipelines/models/paper-appendix.json").read_text())
PAPER_A, PAPER_B, PAPER_C = (np.array(_PAPER["continuous"][k], dtype=float) for k in "ABC")


# -- data -------------------------------------------------------------------------------
def make_record(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random step sequences (n, 3) and the noisy response (n, 3) of the appendix model."""
    from sysid.identification.bdx0 import simulate_segment
    from sysid.identification.realization import c2d_zoh

    hover = np.array([0.0, 0.0, -1.0])
    u = np.empty((n, 3))
    for a in range(3):
        holds = rng.uniform(0.25, 1.5, size=n // 30 + 2)
        edges = np.cumsum((holds / DT).astype(int))
        levels = hover[a] + rng.uniform(-0.6, 0.6, size=edges.size)
        u[:, a] = levels[np.searchsorted(edges, np.arange(n), side="right")]
    Ad, Bd = c2d_zoh(PAPER_A, PAPER_B, DT)
    x0 = np.linalg.solve(np.eye(6) - Ad, Bd @ u[0])
    y = simulate_segment(Ad, Bd, PAPER_C, np.zeros((3, 3)), np.zeros(3), u, x0)
    return u, y + rng.normal(scale=1e-3, size=y.shape)


# -- the tools (run in the child) -------------------------------------------------------------
def _ours(u, y, horizon, factorization, structure="full"):
    from sysid.identification.n4sid import N4SID

    order = ORDER if structure == "full" else ORDER // 3
    est = N4SID(order=order, structure=structure, weight="moesp", horizon=horizon, factorization=factorization)
    m = est.fit([_iodata(u, y)]).model_
    d = m.discrete
    return d.A, d.B, d.C, d.D, m.y0


def _iodata(u, y):
    from sysid.data.dataset import IOData

    return IOData(name="bench:seg0", u=u, y=y, dt=DT)


def _slicot(u, y, horizon):
    import ctrlsys

    uf, yf = np.asfortranarray(u), np.asfortranarray(y)
    n, r, sv, iwarn, info = ctrlsys.ib01ad("M", "F", "N", "O", "N", "N", horizon, 3, 3, uf, yf, 0.0, -1.0)
    if info != 0:
        raise RuntimeError(f"IB01AD info={info}")
    out = ctrlsys.ib01bd("M", "C", "N", horizon, ORDER, 3, 3, u.shape[0], r, 0.0)
    A, C, info = out[0], out[1], out[-1]
    if info != 0:
        raise RuntimeError(f"IB01BD info={info}")
    z = np.zeros
    x0, B, D, V, rcond, iwarn, info = ctrlsys.ib01cd(
        "X", "C", "B", ORDER, 3, 3, np.asfortranarray(A), np.asfortranarray(z((ORDER, 3))),
        np.asfortranarray(C), np.asfortranarray(z((3, 3))), uf, yf, 0.0,
    )
    if info != 0:
        raise RuntimeError(f"IB01CD info={info}")
    return A, B, C, D, np.zeros(3)


def _sippy(u, y, horizon):
    from sippy_unipi import OLSims_methods

    A, B, C, D, *_ = OLSims_methods.OLSims(y.T.copy(), u.T.copy(), horizon, "N4SID", 0.1, np.nan, ORDER,
                                           False, False)
    return np.asarray(A), np.asarray(B), np.asarray(C), np.asarray(D), np.zeros(3)


def _nfoursid(u, y, horizon):
    import pandas as pd
    from nfoursid.nfoursid import NFourSID

    df = pd.DataFrame(np.hstack([u, y]), columns=["u0", "u1", "u2", "y0", "y1", "y2"])
    n4 = NFourSID(df, output_columns=["y0", "y1", "y2"], input_columns=["u0", "u1", "u2"], num_block_rows=horizon)
    n4.subspace_identification()
    ss, _ = n4.system_identification(rank=ORDER)
    return np.asarray(ss.a), np.asarray(ss.b), np.asarray(ss.c), np.asarray(ss.d), np.zeros(3)


def _metrics(A, B, C, D, c, u_val, y_val):
    from scipy.optimize import linear_sum_assignment

    from sysid.identification.bdx0 import estimate_x0_segment, simulate_segment
    from sysid.identification.order import nrmse_fit

    z = np.linalg.eigvals(A).astype(complex)
    s = np.log(z) / DT
    t = np.linalg.eigvals(PAPER_A)
    if s.size == t.size:
        cost = np.abs(s[:, None] - t[None, :]) / np.abs(t)[None, :]
        r, k = linear_sum_assignment(cost)
        eig_err = float(cost[r, k].max())
    else:
        eig_err = float("inf")
    try:
        x0 = estimate_x0_segment(A, B, C, D, c, u_val, y_val)
        fit = float(np.mean(nrmse_fit(y_val, simulate_segment(A, B, C, D, c, u_val, x0))))
    except (np.linalg.LinAlgError, ValueError, FloatingPointError):
        fit = float("nan")
    return {"eig_error": eig_err, "fit": fit if np.isfinite(fit) else None,
            "spectral_radius": float(np.max(np.abs(z)))}


WARM = {
    "ours": ("sysid.identification.n4sid", "sysid.data.dataset"),
    "ours-qr": ("sysid.identification.n4sid", "sysid.data.dataset"),
    "ours-decoupled": ("sysid.identification.n4sid", "sysid.data.dataset"),
    "slicot": ("ctrlsys",),
    "sippy": ("sippy_unipi.OLSims_methods",),
    "nfoursid": ("nfoursid.nfoursid", "pandas"),
}


def child(tool: str, data: Path, horizon: int, mem_bytes: int) -> dict:
    """Run one tool on one record in this (fresh) process; returns the result row."""
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (mem_bytes, mem_bytes))
    with np.load(data) as f:
        u, y, u_val, y_val = f["u"], f["y"], f["u_val"], f["y_val"]
    run = {
        "ours": lambda: _ours(u, y, horizon, "auto"),
        "ours-qr": lambda: _ours(u, y, horizon, "qr"),
        "ours-decoupled": lambda: _ours(u, y, horizon, "auto", "decoupled"),
        "slicot": lambda: _slicot(u, y, horizon),
        "sippy": lambda: _sippy(u, y, horizon),
        "nfoursid": lambda: _nfoursid(u, y, horizon),
    }[tool]
    import importlib

    for mod in WARM[tool]:  # imports are not part of the timing
        importlib.import_module(mod)
    t0 = time.perf_counter()
    A, B, C, D, c = run()
    wall = time.perf_counter() - t0
    row = {"status": "ok", "wall_s": wall}
    row.update(_metrics(A, B, C, D, c, u_val, y_val))
    row["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return row


def run_one(tool: str, data: Path, horizon: int, mem_gb: float, timeout: float) -> dict:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "benchmarks.bench_n4sid", "--child", tool, "--data", str(data),
           "--horizon", str(horizon), "--mem-gb", str(mem_gb)]
    try:
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"status": "failed", "reason": f"timeout after {timeout:.0f} s"}
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode == 0 and lines:
        return json.loads(lines[-1])
    err = (proc.stderr.strip().splitlines() or [f"exit code {proc.returncode}"])[-1]
    if "MemoryError" in proc.stderr or "Cannot allocate" in proc.stderr or proc.returncode in (-9, 137):
        err = f"out of memory under the {mem_gb:g} GB cap ({err[:120]})"
    return {"status": "failed", "reason": err[:300]}


def benchmark(sizes=SIZES, tools=TOOLS, *, horizon=HORIZON, mem_gb=4.0, timeout=300.0, seed=2026,
              out: Path | None = RESULTS, verbose=True) -> dict:
    """Run every tool at every size; returns (and writes) the results document."""
    rng = np.random.default_rng(seed)
    u_val, y_val = make_record(VALIDATION_SAMPLES, rng)
    rows, failed_at = [], {}
    with tempfile.TemporaryDirectory(prefix="bench_n4sid_") as tmp:
        for n in sizes:
            u, y = make_record(int(n), np.random.default_rng([seed, int(n)]))
            data = Path(tmp) / f"n{n}.npz"
            np.savez(data, u=u, y=y, u_val=u_val, y_val=y_val)
            for tool in tools:
                if tool in failed_at:
                    row = {"status": "failed", "reason": f"not run: failed at N={failed_at[tool]}"}
                else:
                    row = run_one(tool, data, horizon, mem_gb, timeout)
                    if row["status"] != "ok":
                        failed_at[tool] = n
                row = {"tool": tool, "n": int(n), **row}
                rows.append(row)
                if verbose:
                    print(_line(row), flush=True)
            data.unlink()
    doc = {
        "benchmark": "n4sid",
        "system": "seed paper appendix model, ZOH 120 Hz, 6 states, 3 in, 3 out; random steps; 1 mm noise",
        "horizon": horizon,
        "order": ORDER,
        "validation_samples": VALIDATION_SAMPLES,
        "memory_cap_gb": mem_gb,
        "timeout_s": timeout,
        "blas_threads": 1,
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count()},
        "results": rows,
    }
    if out is not None:
        from sysid.atomic import write_json

        write_json(out, doc)
    return doc


def _line(r) -> str:
    if r["status"] != "ok":
        return f"{r['tool']:>14} N={r['n']:>9,}  FAILED: {r['reason']}"
    fit = "n/a" if r.get("fit") is None else f"{r['fit']:.2f}"
    return (f"{r['tool']:>14} N={r['n']:>9,}  {r['wall_s']:8.3f} s  {r['peak_rss_mb']:8.1f} MB  "
            f"eig err {r['eig_error']:.2e}  fit {fit} %")


def table(doc: dict) -> str:
    """Side-by-side table with ratios to ours (time) and to SLICOT (eigenvalue error)."""
    by = {(r["tool"], r["n"]): r for r in doc["results"]}
    sizes = sorted({r["n"] for r in doc["results"]})
    tools = list(dict.fromkeys(r["tool"] for r in doc["results"]))
    head = (f"{'N':>9} {'tool':>14} {'time [s]':>9} {'x ours':>7} {'mem [MB]':>9} {'eig err':>9} "
            f"{'/slicot':>8} {'fit [%]':>8}")
    out = [head, "-" * len(head)]
    for n in sizes:
        ours = by.get(("ours", n), {})
        sl = by.get(("slicot", n), {})
        for t in tools:
            r = by.get((t, n))
            if r is None:
                continue
            if r["status"] != "ok":
                out.append(f"{n:>9,} {t:>14}  FAILED: {r['reason'][:80]}")
                continue
            ratio = r["wall_s"] / ours["wall_s"] if ours.get("status") == "ok" else float("nan")
            er = r["eig_error"] / sl["eig_error"] if sl.get("status") == "ok" and sl["eig_error"] > 0 else float("nan")
            fit = float("nan") if r.get("fit") is None else r["fit"]
            out.append(f"{n:>9,} {t:>14} {r['wall_s']:9.3f} {ratio:7.2f} {r['peak_rss_mb']:9.1f} "
                       f"{r['eig_error']:9.2e} {er:8.2f} {fit:8.2f}")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--tools", nargs="+", choices=TOOLS, default=list(TOOLS))
    ap.add_argument("--horizon", type=int, default=HORIZON)
    ap.add_argument("--mem-gb", type=float, default=4.0)
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--child", choices=TOOLS, help=argparse.SUPPRESS)
    ap.add_argument("--data", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.data, args.horizon, int(args.mem_gb * 2**30))))
        return 0
    doc = benchmark(args.sizes, args.tools, horizon=args.horizon, mem_gb=args.mem_gb, timeout=args.timeout,
                    out=args.out)
    print()
    print(table(doc))
    print(f"\nresults: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
