"""The governor's cost per step on a Cortex-M4F, counted under QEMU (issue 30): instructions,
estimated cycles at 168 MHz against a 100 Hz and a 500 Hz loop, and stack bytes.

Each recorded closed-loop flight of ``tests/helpers/erg_m4.py`` (1 wall; 6 walls + 8 cylinders;
the same on a 9-state model, through the observer; updates in flight; a moving obstacle) is
replayed by the exported governor built for the Cortex-M4F (``arm-none-eabi-gcc -O2``, hard float,
double and ``-DERG_REAL=float``) under ``qemu-system-arm -M mps2-an386 -icount shift=0``.  With
``-icount shift=0`` the virtual clock advances 1 ns per guest instruction; the harness times each
call with SysTick (25 MHz: 40 instructions per tick, calibrated on a loop in the run), so the
instruction counts are exact to +-40 per call.  QEMU does not model the pipeline, so cycles are
estimated as instructions x :data:`CPI`.

Cycles per instruction: 1.5 assumed, 2.0 as the pessimistic case.  On the Cortex-M4 most
data-processing instructions, MUL/UMULL and single-precision VADD/VMUL take 1 cycle, a load 2 (1
when pipelined behind another), a taken branch 2-4 (pipeline refill), VDIV/VSQRT 14; the STM32F405
runs its flash with 5 wait states at 168 MHz behind the ART accelerator (prefetch and a 1 kB
instruction cache), which hides them on loops but not on every taken branch into new code.  The
step is loops of loads, multiply-adds and branches (in double: libgcc's integer soft-float
routines, branchy), hence 1.5, and 2.0 for a step that misses the cache.

Also per flight: instructions by the number of halvings of the trial step (where the time goes:
every halving evaluates every margin again), the largest ``erg_update_geofence`` and
``erg_init_full`` (once, at boot), and stack: the painted peak of the operations and of
``erg_init_full`` less the harness's own frames (``main``), and the compiler's static bound of each
entry point (``-fstack-usage``, the deepest call chain in ``erg.c``).

With ``--profile-steps N``: the instructions per function of the first N steps of each flight
(``erg_m4.profile``: QEMU's log of every block executed, less a run with no operation), beside
the SysTick-timed instructions of the same operations (the profile's excess is the harness's
reading and writing of each operation's record).

Results: ``benchmarks/results/m4_cost.json``.

    .venv/bin/python -m benchmarks.m4_cost_study [--steps 480] [--flights NAME ...] [--profile-steps 40]
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "m4_cost.json"
CLOCK_HZ = 168e6
CPI = 1.5
CPI_PESSIMISTIC = 2.0
BUDGETS_HZ = (100, 500)
"""Loop rates: 1.68 M and 336 k cycles per step at 168 MHz."""


def _halvings(fraction: np.ndarray) -> list:
    """Halvings of the trial step of each step (step_fraction = 2^-k; 0: no trial step was safe)."""
    return ["none" if f <= 0.0 else str(int(round(-math.log2(f)))) for f in fraction]


def measure(flight, real: str, workdir=None, profile_steps: int = 0) -> dict:
    """One flight replayed on the target: the cost and stack figures (module docstring); builds
    are cached in ``workdir`` (default: the helpers' cache directory).  With ``profile_steps``,
    also the instructions per function of its first ``profile_steps`` steps (erg_m4.profile)."""
    from tests.helpers import erg_m4

    exported = erg_m4.export(flight.bundle, workdir)
    program = erg_m4.build(exported, real, "m4", workdir=workdir)
    r = erg_m4.run(program, flight.ops, workdir=workdir)
    if r.exit_code != 0 or r.init_code != 0 or r.ops_done != len(flight.python):
        raise RuntimeError(f"{flight.name} ({real}): the target run failed (exit {r.exit_code}, init {r.init_code})")
    ins = np.round(r.instructions)  # exact to +-40 (one SysTick tick)
    st = flight.steps
    steps = ins[st]
    by = {}
    for k, n in zip(_halvings(r.records[st, 6]), steps):
        by.setdefault(k, []).append(n)
    updates = ins[flight.python[:, 0] == erg_m4.UPDATE]
    static = erg_m4.static_stack(exported, real, workdir=workdir)
    worst = float(steps.max())
    row = {
        "flight": flight.name, "real": real, "states": int(flight.bundle.n_states),
        "constraints": int(np.max(r.records[st, 10])), "steps": int(st.sum()),
        "instructions_per_step": {"mean": float(steps.mean()), "median": float(np.median(steps)),
                                  "p99": float(np.percentile(steps, 99)), "max": worst},
        "instructions_by_halvings": {k: {"steps": len(v), "mean": float(np.mean(v))} for k, v in sorted(by.items())},
        "cycles_per_step": {"cpi": CPI, "mean": float(steps.mean()) * CPI, "max": worst * CPI,
                            "max_at_cpi_2": worst * CPI_PESSIMISTIC},
        "us_per_step_at_168mhz": {"mean": float(steps.mean()) * CPI / CLOCK_HZ * 1e6, "max": worst * CPI / CLOCK_HZ * 1e6},
        "budget_share_of_max": {f"{hz} Hz": worst * CPI / (CLOCK_HZ / hz) for hz in BUDGETS_HZ},
        "fits": {f"{hz} Hz": worst * CPI_PESSIMISTIC <= CLOCK_HZ / hz for hz in BUDGETS_HZ},
        "fits_at_cpi_1_5": {f"{hz} Hz": worst * CPI <= CLOCK_HZ / hz for hz in BUDGETS_HZ},
        "update_instructions_max": float(updates.max()) if updates.size else None,
        "init_instructions": round(r.init_instructions),
        "init_ms_at_168mhz": r.init_instructions * CPI / CLOCK_HZ * 1e3,
        "stack_bytes": {"painted_operations": r.stack_peak - r.stack_base,
                        "painted_init": r.init_stack_peak - r.stack_base, "harness_base": r.stack_base,
                        "static": {k: v["bytes"] for k, v in static.items()},
                        "static_chain_erg_step": static["erg_step"]["chain"]},
        "governor_bytes": r.governor_bytes, "insns_per_tick": r.insns_per_tick,
    }
    if profile_steps:
        prof = erg_m4.profile(program, erg_m4.first_steps(flight.ops, profile_steps), workdir=workdir)
        total = sum(prof.values())
        k = int(np.flatnonzero(st)[:profile_steps][-1]) + 1  # the operations profiled
        row["profile"] = {"steps": profile_steps, "instructions": total, "operations": k,
                          "timed_instructions": float(ins[:k].sum()),
                          "functions": [{"function": f, "instructions": n, "share": n / total}
                                        for f, n in list(prof.items())[:12]]}
    return row


def main(argv=None) -> int:
    from tests.helpers import erg_m4

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=480, help="steps per recorded flight (120 Hz)")
    ap.add_argument("--flights", nargs="*", default=None, help="flights to measure (default: all)")
    ap.add_argument("--profile-steps", type=int, default=0,
                    help="also profile the first N steps of each flight per function (slow: QEMU logs every block)")
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args(argv)
    if args.steps < 40:
        print(f"m4_cost_study: --steps {args.steps}: at least 40 steps per flight", file=sys.stderr)
        return 2
    why = erg_m4.missing()
    if why:
        print(f"m4_cost_study: {why}", file=sys.stderr)
        return 2
    names = args.flights or list(erg_m4.SCENARIOS)
    unknown = [n for n in names if n not in erg_m4.SCENARIOS]
    if unknown:
        print(f"m4_cost_study: unknown flight {unknown[0]!r} (one of {', '.join(erg_m4.SCENARIOS)})", file=sys.stderr)
        return 2
    flights = erg_m4.scenarios(args.steps, names)
    rows = [measure(flights[name], real, None, args.profile_steps) for name in names for real in ("double", "float")]
    print(f"{'flight':34s} {'real':6s} {'insn mean':>9s} {'insn max':>9s} {'cyc max':>9s} {'us max':>7s} "
          f"{'100Hz':>6s} {'500Hz':>6s} {'stack':>6s} {'static':>6s} {'init ms':>7s}")
    for r in rows:
        i, share = r["instructions_per_step"], r["budget_share_of_max"]
        print(f"{r['flight']:34s} {r['real']:6s} {i['mean']:9.0f} {i['max']:9.0f} {r['cycles_per_step']['max']:9.0f} "
              f"{r['us_per_step_at_168mhz']['max']:7.0f} {share['100 Hz']:6.1%} {share['500 Hz']:6.1%} "
              f"{r['stack_bytes']['painted_operations']:6d} {r['stack_bytes']['static']['erg_step']:6d} "
              f"{r['init_ms_at_168mhz']:7.1f}")
    from sysid.atomic import write_json

    out = write_json(Path(args.out), {"python": sys.version.split()[0], "machine": platform.machine(),
                                      "clock_hz": CLOCK_HZ, "cpi": CPI, "cpi_pessimistic": CPI_PESSIMISTIC,
                                      "budgets_cycles": {f"{hz} Hz": CLOCK_HZ / hz for hz in BUDGETS_HZ},
                                      "steps_per_flight": args.steps, "rows": rows})
    for r in rows:
        if "profile" in r:
            top = ", ".join(f"{f['function']} {f['share']:.0%}" for f in r["profile"]["functions"][:6])
            print(f"profile of {r['flight']} ({r['real']}, first {r['profile']['steps']} steps): {top}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
