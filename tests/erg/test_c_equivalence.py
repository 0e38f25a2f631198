"""The C runtime (erg/c) against erg.Governor: the same v to 1e-9 and the same statuses on random
flights (walls and cylinders, 6- and 9-state models, jittered dt, NaN and huge inputs, initial
violations, held states, resets), once through ctypes and once as a program built with
-fsanitize=address,undefined.  The 100,000-step run is ``python -m benchmarks.c_runtime_study``."""

from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest

from helpers import erg_c


def test_ten_thousand_random_steps_agree_with_the_python_runtime(lib):
    res = erg_c.run_equivalence(10_000, seed=11, lib=lib, steps_per_flight=500)
    assert res["steps"] >= 10_000
    assert res["max_abs_dv"] <= 1e-9, res["max_abs_dv"]
    assert res["status_mismatches"] == 0 and res["fraction_mismatches"] == 0
    assert res["max_rel_delta_error"] <= 1e-9
    assert res["ties_decided_differently"] <= res["tie_steps"] <= 10
    # every status was exercised, on both model sizes
    assert all(res["statuses"][s] > 0 for s in erg_c.STATUS_NAMES), res["statuses"]
    kinds = res["flight_kinds"]
    assert {6, 9} == {f["states"] for f in kinds}
    assert any(f["walls"] and f["cylinders"] for f in kinds) and any(f["circulation"] > 0 for f in kinds)
    assert any(f["resync"] for f in kinds) and any(not f["resync"] for f in kinds)


def test_a_perturbed_runtime_is_caught(lib):
    # the comparison can fail: the same flight against a governor with another kappa
    rng = np.random.default_rng(3)
    bundle, p0 = erg_c.random_bundle(rng, 6)
    rec, py = erg_c.fly(bundle, rng, 300, p0=p0, noise=1e-3)
    import dataclasses

    other = dataclasses.replace(bundle, kappa=bundle.kappa * (1 + 1e-6))
    res = erg_c.compare(py, erg_c.CGovernor(other, lib).run(rec))
    assert res["max_abs_dv"] > 1e-9


def test_sanitized_driver_agrees():
    cc = shutil.which("gcc") or erg_c.compiler()
    driver = erg_c.build("double", kind="driver", cc=cc,
                         flags=("-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
                                "-fno-omit-frame-pointer"))
    env = {**os.environ, "ASAN_OPTIONS": "abort_on_error=0:detect_leaks=1", "UBSAN_OPTIONS": "halt_on_error=1"}
    rng = np.random.default_rng(5)
    seen = set()
    for states in (6, 9):
        bundle, p0 = erg_c.random_bundle(rng, states)
        rec, py = erg_c.fly(bundle, rng, 800, p0=p0, circulation=0.7, max_dt=0.3, resync=True)
        res = erg_c.compare(py, erg_c.run_driver(driver, bundle, rec, circulation=0.7, env=env))
        assert res["max_abs_dv"] <= 1e-9 and res["status_mismatches"] == 0
        seen |= {k for k, v in res["statuses"].items() if v}
    bundle, rec = erg_c.error_flight()
    res = erg_c.compare(erg_c.replay(bundle, rec), erg_c.run_driver(driver, bundle, rec, env=env))
    assert res["status_mismatches"] == 0 and res["statuses"]["error"] > 0
    assert {"ok", "invalid-input"} <= seen


def test_runtime_has_no_mutable_global_state():
    cc = shutil.which("gcc") or erg_c.compiler()
    obj = erg_c.compile_c([erg_c.RUNTIME / "erg.c"], [*erg_c.STRICT, "-O2"], output="object", cc=cc)
    nm = shutil.which("nm")
    assert nm, "binutils nm is part of the build environment"
    symbols = subprocess.run([nm, str(obj)], check=True, capture_output=True, text=True).stdout.split("\n")
    entries = [ln.split()[-2:] for ln in symbols if len(ln.split()) >= 2]
    writable = {name for kind, name in entries if kind in "BbDdCcGgSsVv"}
    assert not writable, writable  # no .data/.bss: nothing outside the caller's erg_governor
    assert any(kind in "Rr" and name == "ERG_DEFAULT_OPTIONS" for kind, name in entries)
    undefined = {ln.split()[-1] for ln in symbols if ln.split()[:1] == ["U"]}
    assert undefined <= {"sqrt", "sqrtf", "memset", "memcpy", "fabs"}, undefined
