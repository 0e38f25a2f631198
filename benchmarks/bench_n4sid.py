"""Subspace identification side by side: ours vs SLICOT (ctrlsys, two routes), SIPPY and nfoursid.

The peers are benchmark-only: the ``bench`` extra of pyproject.toml (``make bench`` installs it);
the library depends on none of them.

System: the seed paper's appendix model (6 states, 3 inputs, 3 outputs),
sampled by zero-order hold at 120 Hz; input: random step sequences on all
three axes (holds of 0.25-1.5 s, +-0.6 m around hover); output noise 1 mm.
Every tool gets the same training record of N samples (one segment), the same
number of block rows and the true order 6.  Held-out fit: a separate 100 s
record, initial state fitted by least squares, NRMSE fit averaged over the
three outputs.  Eigenvalue error: largest relative error of the continuous
eigenvalues ``log(z)/dt`` against the truth (matched by assignment).

Shipped flights (size ``flights``): the three training flights of ``pipelines/paper.toml``
(``data/flight-01..03``, ingested), joined into one record for every tool (``ours-segments``:
ours on the three flights kept apart, as the pipeline fits them), scored on the held-out
``flight-04``.  Their truth is the nonlinear simulator (an attitude loop beside the appendix
model), so there the eigenvalue error is against the appendix model only as a reference.

Each (tool, N) runs in its own subprocess with an address-space cap
(``resource.setrlimit(RLIMIT_AS)``) and a timeout, one BLAS thread (the
machine is shared); the wall time is that of the identification calls only
(``time.perf_counter``; ``cpu_s``: the process's CPU time over the same calls, what a shared
machine's load does not inflate), the peak memory is the child's resident high-water
mark right after the tool returns (Linux's ``VmHWM``: ``ru_maxrss`` would carry the parent's
mark over the fork and exec), including the interpreter, the imports and the data;
``baseline_rss_mb`` is that mark before the tool ran.  A tool that
fails, runs out of memory or time at some N is reported as failed there and
not run at larger N.

Tools:
- ours:      ``sysid.N4SID(order=6, structure='full', weight='moesp')`` (factorization 'auto')
- ours-qr:   the same with ``factorization='qr'`` (streaming QR at every N)
- ours-decoupled: ``structure='decoupled'``, order 2 per axis (the appendix model's structure)
- ours-none: ours with ``offsets='none'`` (no output offset estimated, as SLICOT): the synthetic records
             have none, and estimating one (a row of ones in the Hankel matrix, a future input) gives up
             the signals' constant part, which is what makes ours' eigenvalue error differ from SLICOT's
- slicot-fast: SLICOT's fastest route to a whole model: IB01AD (N4SID, Cholesky of the
             correlation matrix, one batch) + IB01BD (combined: A, C by MOESP, B, D by N4SID
             from the same R; no second pass over the data).  (IB01AD's MOESP R with
             JOBD='M' + IB01BD's MOESP B, D is as fast, but its models score a held-out fit
             below -100 % on this record, so it is not a usable route.)
- slicot:    the slow route: IB01AD (MOESP, fast QR) + IB01BD (A, C) + IB01CD (B, D, x0 from the data)
- sippy:     sippy_unipi OLSims, weights 'N4SID'
- nfoursid:  nfoursid.NFourSID subspace_identification + system_identification

    .venv/bin/python -m benchmarks.bench_n4sid [--sizes 2000 20000 ...] [--tools ...] [--out FILE]
        [--eig-seeds K --eig-sizes 100000 ... --eig-tools ours ours-none slicot-fast]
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
TOOLS = ("ours", "ours-qr", "ours-decoupled", "ours-segments", "ours-none", "slicot-fast", "slicot", "sippy",
         "nfoursid")
SIZES = ("flights", 10_000, 100_000, 1_000_000, 10_000_000)
FLIGHTS = ("data/flight-01.mcap", "data/flight-02.bag", "data/flight-03.csv")
HELD_OUT_FLIGHT = "data/flight-04.mcap"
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
def _ours(u, y, horizon, factorization, structure="full", cuts=(), offsets="auto"):
    from sysid.identification.n4sid import N4SID

    est = N4SID(order=ORDER, structure=structure, weight="moesp", horizon=horizon, factorization=factorization,
                offsets=offsets)
    m = est.fit([_iodata(a, b, k) for k, (a, b) in enumerate(zip(np.split(u, cuts), np.split(y, cuts)))]).model_
    d = m.discrete
    return d.A, d.B, d.C, d.D, m.y0


def _iodata(u, y, k=0):
    from sysid.data.dataset import IOData

    return IOData(name=f"bench:seg{k}", u=u, y=y, dt=DT)


def _slicot_fast(u, y, horizon):
    import ctrlsys

    uf, yf = np.asfortranarray(u), np.asfortranarray(y)
    n, r, sv, iwarn, info = ctrlsys.ib01ad("N", "C", "N", "O", "N", "N", horizon, 3, 3, uf, yf, 0.0, -1.0)
    if info != 0:
        raise RuntimeError(f"IB01AD info={info}")
    A, C, B, D, *_, info = ctrlsys.ib01bd("C", "A", "N", horizon, ORDER, 3, 3, u.shape[0], r, 0.0)
    if info != 0:
        raise RuntimeError(f"IB01BD info={info}")
    return A, B, C, D, np.zeros(3)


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


def _metrics(A, B, C, D, c, vals):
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
        fits = []
        for u_val, y_val in vals:
            x0 = estimate_x0_segment(A, B, C, D, c, u_val, y_val)
            fits.append(np.mean(nrmse_fit(y_val, simulate_segment(A, B, C, D, c, u_val, x0))))
        fit = float(np.mean(fits))
    except (np.linalg.LinAlgError, ValueError, FloatingPointError):
        fit = float("nan")
    return {"eig_error": eig_err, "fit": fit if np.isfinite(fit) else None,
            "spectral_radius": float(np.max(np.abs(z)))}


WARM = {
    "ours": ("sysid.identification.n4sid", "sysid.data.dataset"),
    "ours-qr": ("sysid.identification.n4sid", "sysid.data.dataset"),
    "ours-decoupled": ("sysid.identification.n4sid", "sysid.data.dataset"),
    "ours-segments": ("sysid.identification.n4sid", "sysid.data.dataset"),
    "ours-none": ("sysid.identification.n4sid", "sysid.data.dataset"),
    "slicot-fast": ("ctrlsys",),
    "slicot": ("ctrlsys",),
    "sippy": ("sippy_unipi.OLSims_methods",),
    "nfoursid": ("nfoursid.nfoursid", "pandas"),
}


def _runner(tool, u, y, horizon, cuts=()):
    """The call that identifies ``(A, B, C, D, y0)`` with ``tool`` from one record."""
    return {
        "ours": lambda: _ours(u, y, horizon, "auto"),
        "ours-qr": lambda: _ours(u, y, horizon, "qr"),
        "ours-decoupled": lambda: _ours(u, y, horizon, "auto", "decoupled"),
        "ours-segments": lambda: _ours(u, y, horizon, "auto", cuts=cuts),
        "ours-none": lambda: _ours(u, y, horizon, "auto", offsets="none"),
        "slicot-fast": lambda: _slicot_fast(u, y, horizon),
        "slicot": lambda: _slicot(u, y, horizon),
        "sippy": lambda: _sippy(u, y, horizon),
        "nfoursid": lambda: _nfoursid(u, y, horizon),
    }[tool]


def eig_error_over_seeds(sizes, tools, n_seeds: int, *, horizon=HORIZON, verbose=True) -> dict:
    """Eigenvalue error and held-out fit of each tool over ``n_seeds`` synthetic records per size
    (records ``default_rng([k, N])``, k < n_seeds; one realisation's error is noisy): mean, median and
    every seed's, in this process on one BLAS thread (accuracy only, nothing timed)."""
    from threadpoolctl import threadpool_limits

    val = [make_record(VALIDATION_SAMPLES, np.random.default_rng(2026))]
    out = {}
    with threadpool_limits(limits=1, user_api="blas"):
        for n in [n for n in sizes if n != "flights"]:
            rows = {t: [] for t in tools if t != "ours-segments"}
            for k in range(n_seeds):
                u, y = make_record(int(n), np.random.default_rng([k, int(n)]))
                for t in rows:
                    rows[t].append(_metrics(*_runner(t, u, y, horizon)(), val))
            out[str(int(n))] = {t: {"eig_error_mean": float(np.mean([r["eig_error"] for r in rs])),
                                    "eig_error_median": float(np.median([r["eig_error"] for r in rs])),
                                    "fit_mean": float(np.mean([r["fit"] for r in rs])),
                                    "eig_error": [r["eig_error"] for r in rs]} for t, rs in rows.items()}
            if verbose:
                for t, r in out[str(int(n))].items():
                    print(f"{t:>14} N={int(n):>10,}  {n_seeds} seeds: eig err mean {r['eig_error_mean']:.3e} "
                          f"median {r['eig_error_median']:.3e}  fit {r['fit_mean']:.3f} %", flush=True)
    return out


def child(tool: str, data: Path, horizon: int, mem_bytes: int) -> dict:
    """Run one tool on one record in this (fresh) process; returns the result row."""
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (mem_bytes, mem_bytes))
    with np.load(data) as f:
        u, y, cuts = f["u"], f["y"], f["cuts"]
        vals = [(f[f"u_val{k}"], f[f"y_val{k}"]) for k in range(int(f["n_val"]))]
    run = _runner(tool, u, y, horizon, cuts)
    import importlib

    for mod in WARM[tool]:  # imports are not part of the timing
        importlib.import_module(mod)
    import scipy.optimize  # noqa: F401  (what the metrics import, before the baseline)

    before = _peak_rss_mb()
    c0, t0 = time.process_time(), time.perf_counter()
    A, B, C, D, c = run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    peak = _peak_rss_mb()  # before the metrics' own
    row = {"status": "ok", "wall_s": wall, "cpu_s": cpu}
    row.update(_metrics(A, B, C, D, c, vals))
    row["peak_rss_mb"] = peak
    row["baseline_rss_mb"] = before
    return row


def _peak_rss_mb() -> float:
    """This process's resident high-water mark [MB]: Linux's VmHWM (reset by exec, so it is the
    child's own), else ``ru_maxrss`` (which Linux carries over exec from the parent's fork)."""
    import resource

    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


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


def flight_records():
    """The shipped training flights joined into one record ``(u, y, cuts)`` (``cuts``: where each
    flight starts after the first) and the held-out flight's segments ``[(u, y)]``."""
    from sysid.data.ingest import ingest_log

    def segments(path):
        opts = {"rigid_body": "drone"} if path.endswith(".csv") else {}
        return [(s.u, s.y) for s in ingest_log(ROOT / path, **opts).io_segments()]

    train = [seg for path in FLIGHTS for seg in segments(path)]
    cuts = np.cumsum([u.shape[0] for u, _ in train])[:-1]
    return np.vstack([u for u, _ in train]), np.vstack([y for _, y in train]), cuts, segments(HELD_OUT_FLIGHT)


def _size_key(n):
    return -1 if n == "flights" else int(n)


def benchmark(sizes=SIZES, tools=TOOLS, *, horizon=HORIZON, mem_gb=4.0, timeout=300.0, seed=2026,
              out: Path | None = RESULTS, verbose=True, eig_seeds: int = 0, eig_tools=(), eig_sizes=()) -> dict:
    """Run every tool at every size (``'flights'``: the shipped flights); returns (and writes) the
    results document.  ``ours-segments`` runs on the flights only (elsewhere it is ``ours``).
    With ``eig_seeds``, also :func:`eig_error_over_seeds` for ``eig_tools`` at ``eig_sizes``
    (the document's ``eig_error_over_seeds``)."""
    rng = np.random.default_rng(seed)
    synthetic_val = [make_record(VALIDATION_SAMPLES, rng)]
    rows, failed_at = [], {}
    loads = [os.getloadavg()]
    with tempfile.TemporaryDirectory(prefix="bench_n4sid_") as tmp:
        for n in sizes:
            if n == "flights":
                u, y, cuts, vals = flight_records()
            else:
                u, y = make_record(int(n), np.random.default_rng([seed, int(n)]))
                cuts, vals = np.zeros(0, int), synthetic_val
            data = Path(tmp) / f"n{n}.npz"
            np.savez(data, u=u, y=y, cuts=cuts, n_val=len(vals),
                     **{f"{w}_val{k}": a for k, v in enumerate(vals) for w, a in zip("uy", v)})
            samples = int(u.shape[0])
            del u, y
            for tool in tools:
                if tool == "ours-segments" and n != "flights":
                    continue
                if tool in failed_at and n != "flights":
                    row = {"status": "failed", "reason": f"not run: failed at N={failed_at[tool]}"}
                else:
                    row = run_one(tool, data, horizon, mem_gb, timeout)
                    if row["status"] != "ok" and n != "flights":
                        failed_at[tool] = n
                row = {"tool": tool, "n": n if n == "flights" else int(n), "samples": samples, **row}
                rows.append(row)
                if verbose:
                    print(_line(row), flush=True)
            data.unlink()
            loads.append(os.getloadavg())
    doc = {
        "benchmark": "n4sid",
        "system": "seed paper appendix model, ZOH 120 Hz, 6 states, 3 in, 3 out; random steps; 1 mm noise",
        "flights": {"train": list(FLIGHTS), "held_out": HELD_OUT_FLIGHT,
                    "note": "joined into one record; eig_error against the appendix model (reference only)"},
        "horizon": horizon,
        "order": ORDER,
        "validation_samples": VALIDATION_SAMPLES,
        "memory_cap_gb": mem_gb,
        "timeout_s": timeout,
        "blas_threads": 1,
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count(), "cpu": _cpu_name(),
                    "load_average_1_5_15": {"start": loads[0], "end": loads[-1]}},
        "results": rows,
    }
    if eig_seeds:
        doc["eig_error_over_seeds"] = {"seeds": eig_seeds, "records": "make_record(N, default_rng([k, N])), k < seeds",
                                       "sizes": eig_error_over_seeds(eig_sizes, eig_tools, eig_seeds,
                                                                     horizon=horizon, verbose=verbose)}
        doc["machine"]["load_average_1_5_15"]["end"] = os.getloadavg()
    if out is not None:
        from sysid.atomic import write_json

        write_json(out, doc)
    return doc


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def _n(r) -> str:
    return f"{'flights':>10}" if r["n"] == "flights" else f"{r['n']:>10,}"


def _line(r) -> str:
    if r["status"] != "ok":
        return f"{r['tool']:>14} N={_n(r)}  FAILED: {r['reason']}"
    fit = "n/a" if r.get("fit") is None else f"{r['fit']:.2f}"
    return (f"{r['tool']:>14} N={_n(r)}  {r['wall_s']:8.3f} s (cpu {r['cpu_s']:.3f})  {r['peak_rss_mb']:8.1f} MB  "
            f"eig err {r['eig_error']:.2e}  fit {fit} %")


def table(doc: dict) -> str:
    """Side-by-side table: time and memory as ratios to SLICOT's fastest route (``x slicot``: its time
    over the tool's, above 1 when the tool is faster), eigenvalue error over that route's."""
    by = {(r["tool"], r["n"]): r for r in doc["results"]}
    sizes = sorted({r["n"] for r in doc["results"]}, key=_size_key)
    tools = list(dict.fromkeys(r["tool"] for r in doc["results"]))
    head = (f"{'N':>10} {'tool':>14} {'time [s]':>9} {'cpu [s]':>8} {'speed-up':>8} {'cpu x':>6} {'mem [MB]':>9} "
            f"{'eig err':>9} {'err/ref':>8} {'fit [%]':>8}")
    out = ["speed-up = slicot-fast wall time / tool's; cpu x = the same in CPU time; "
           "err/ref = eig err / slicot-fast's", head, "-" * len(head)]
    for n in sizes:
        ref = by.get(("slicot-fast", n), {})
        for t in tools:
            r = by.get((t, n))
            if r is None:
                continue
            if r["status"] != "ok":
                out.append(f"{_n(r)} {t:>14}  FAILED: {r['reason'][:80]}")
                continue
            ok = ref.get("status") == "ok"
            speed = ref["wall_s"] / r["wall_s"] if ok else float("nan")
            cpu = r.get("cpu_s", float("nan"))
            cpu_speed = ref.get("cpu_s", float("nan")) / cpu if ok and cpu > 0 else float("nan")
            er = r["eig_error"] / ref["eig_error"] if ok and ref["eig_error"] > 0 else float("nan")
            fit = float("nan") if r.get("fit") is None else r["fit"]
            out.append(f"{_n(r)} {t:>14} {r['wall_s']:9.3f} {cpu:8.3f} {speed:8.2f} {cpu_speed:6.2f} "
                       f"{r['peak_rss_mb']:9.1f} {r['eig_error']:9.2e} {er:8.2f} {fit:8.2f}")
    return "\n".join(out)


def _size(text: str):
    return text if text == "flights" else int(float(text))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=_size, nargs="+", default=list(SIZES),
                    help="numbers of samples, or 'flights' (the shipped flights)")
    ap.add_argument("--tools", nargs="+", choices=TOOLS, default=list(TOOLS))
    ap.add_argument("--horizon", type=int, default=HORIZON)
    ap.add_argument("--mem-gb", type=float, default=4.0)
    ap.add_argument("--timeout", type=float, default=300.0)
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--eig-seeds", type=int, default=0,
                    help="also the eigenvalue error over this many synthetic records per size (mean, median)")
    ap.add_argument("--eig-tools", nargs="+", choices=TOOLS, default=["ours", "ours-none", "slicot-fast"])
    ap.add_argument("--eig-sizes", type=_size, nargs="+", default=[100_000])
    ap.add_argument("--child", choices=TOOLS, help=argparse.SUPPRESS)
    ap.add_argument("--data", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child, args.data, args.horizon, int(args.mem_gb * 2**30))))
        return 0
    doc = benchmark(args.sizes, args.tools, horizon=args.horizon, mem_gb=args.mem_gb, timeout=args.timeout,
                    out=args.out, eig_seeds=args.eig_seeds, eig_tools=args.eig_tools, eig_sizes=args.eig_sizes)
    print()
    print(table(doc))
    print(f"\nresults: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
