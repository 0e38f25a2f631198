"""erg_init of the C runtime refuses what it cannot govern safely, with its error code; a
governor that was never initialised only reports ERG_ERROR; a bundle compiled with other
ERG_MAX_* than erg.c is refused (ERG_E_ABI) instead of corrupting memory."""

from __future__ import annotations

import ctypes
import shutil
import subprocess

import numpy as np
import pytest

from benchmarks import erg_c
from sysid.deploy.inprocess import PAPER_CYLINDER, PAPER_WALL, certified_bundle
from sysid.deploy.export_c import header_text

ERG_E_SIZE, ERG_E_NONFINITE, ERG_E_PARAMETER, ERG_E_CERTIFICATE, ERG_E_GEOFENCE, ERG_E_OBSERVER = 3, 4, 5, 6, 7, 8
PAPER = (erg_c.PAPER_A, erg_c.PAPER_B, erg_c.PAPER_C, erg_c.PAPER_D)


@pytest.fixture(scope="module")
def lib():
    return erg_c.load(erg_c.build("double"))


def init_code(lib, flat) -> int:
    mem = ctypes.create_string_buffer(lib.shim_sizeof())
    flat = np.ascontiguousarray(flat, dtype=float)
    return lib.shim_init_flat(mem, flat.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))


def offsets(bundle):
    """Start of each block of the flat layout (erg_c_shim.c)."""
    n, mw, mc = bundle.n_states, len(bundle.walls), len(bundle.cylinders)
    sizes = [("A", n * n), ("B", 3 * n), ("C", 3 * n), ("S", 6 * n), ("offset", 6), ("E", 3 * n), ("e0", n),
             ("wall_c", 3 * mw), ("wall_d", mw), ("center", 2 * mc), ("radius", mc), ("P", (mw + mc) * n * n)]
    out, at = {}, 11
    for name, size in sizes:
        out[name] = at
        at += size
    return out


def test_valid_bundle_is_accepted(lib):
    b = certified_bundle(*PAPER, walls=[PAPER_WALL], cylinders=[PAPER_CYLINDER])
    assert init_code(lib, erg_c.flatten(b)) == 0


@pytest.mark.parametrize("case, code", [
    ("nan-A", ERG_E_NONFINITE), ("inf-P", ERG_E_NONFINITE), ("kappa", ERG_E_PARAMETER),
    ("zeta<=delta", ERG_E_PARAMETER), ("eta", ERG_E_PARAMETER), ("circulation", ERG_E_PARAMETER),
    ("P-indefinite", ERG_E_CERTIFICATE), ("P-asymmetric", ERG_E_CERTIFICATE), ("zero-normal", ERG_E_GEOFENCE),
    ("radius", ERG_E_GEOFENCE), ("states", ERG_E_SIZE), ("constraints", ERG_E_SIZE),
])
def test_bad_bundles_are_refused_with_their_code(lib, case, code):
    b = certified_bundle(*PAPER, walls=[PAPER_WALL], cylinders=[PAPER_CYLINDER])
    f = erg_c.flatten(b)
    at = offsets(b)
    if case == "nan-A":
        f[at["A"] + 3] = np.nan
    elif case == "inf-P":
        f[at["P"] + 7] = np.inf
    elif case == "kappa":
        f[7] = 0.0
    elif case == "zeta<=delta":
        f[9] = f[10]
    elif case == "eta":
        f[8] = -0.1
    elif case == "circulation":
        f[6] = -1.0
    elif case == "P-indefinite":
        f[at["P"]] = -1.0
    elif case == "P-asymmetric":
        f[at["P"] + 1] += 1e-3
    elif case == "zero-normal":
        f[at["wall_c"]:at["wall_c"] + 3] = 0.0
    elif case == "radius":
        f[at["radius"]] = 0.0
    elif case == "states":
        f[0] = 13  # more than ERG_MAX_STATES (12)
    elif case == "constraints":
        f[2] = 40  # more than ERG_MAX_CONSTRAINTS (32)
    assert init_code(lib, f) == code


def test_observer_basis_must_complement_the_state_map(lib):
    b = certified_bundle(*PAPER, walls=[PAPER_WALL])
    U = np.zeros((6, 1))
    U[0, 0] = 1.0  # inside range(S) = everything: not a complement
    f = erg_c.flatten(b)
    f[3] = 1
    f = np.concatenate([f, U.ravel()])
    assert init_code(lib, f) == ERG_E_OBSERVER


def test_uninitialised_governor_reports_error_and_nan(lib):
    mem = ctypes.create_string_buffer(lib.shim_sizeof())  # zeroed, never passed to erg_init
    x = (ctypes.c_double * 6)(0, 0, -1, 0, 0, 0)
    p = (ctypes.c_double * 3)(0, 0, -1)
    v = (ctypes.c_double * 3)(1, 2, 3)
    assert erg_c.STATUS_NAMES[lib.erg_step(mem, x, p, 1 / 120, v)] == "error"
    assert np.all(np.isnan(v[:]))
    lib.erg_reset(mem, None)  # a no-op, not a crash
    assert erg_c.STATUS_NAMES[lib.erg_step(mem, x, p, 1 / 120, v)] == "error"


def test_failed_init_leaves_the_governor_unusable(lib):
    b = certified_bundle(*PAPER, walls=[PAPER_WALL])
    good = erg_c.CGovernor(b, lib)
    f = erg_c.flatten(b)
    f[7] = 0.0
    assert lib.shim_init_flat(good._mem, f.ctypes.data_as(ctypes.POINTER(ctypes.c_double))) == ERG_E_PARAMETER
    good.step(np.array([0.0, 0.0, -1.0, 0, 0, 0]), np.array([0.0, 0.0, -1.0]), 1 / 120)
    assert good.status == "error"


def test_bundle_compiled_with_other_sizes_is_refused(tmp_path):
    b = certified_bundle(*PAPER, walls=[PAPER_WALL], cylinders=[PAPER_CYLINDER])
    (tmp_path / "bundle.h").write_text(header_text(b))
    (tmp_path / "main.c").write_text('#include "erg.h"\n#include "bundle.h"\n'
                                     "static erg_governor gov;\n"
                                     "int main(void) { return erg_init(&gov, &ERG_BUNDLE); }\n")
    cc = shutil.which("gcc") or erg_c.compiler()
    for main_flags, expect in (([], 0), (["-DERG_MAX_STATES=9"], 2), (["-DERG_REAL=float"], 2)):
        subprocess.run([cc, *erg_c.STRICT, "-O2", f"-I{erg_c.RUNTIME}", *main_flags, "-c", "main.c", "-o", "main.o"],
                       cwd=tmp_path, check=True, capture_output=True, text=True, timeout=300)
        subprocess.run([cc, *erg_c.STRICT, "-O2", "-c", str(erg_c.RUNTIME / "erg.c"), "-o", "erg.o"],
                       cwd=tmp_path, check=True, capture_output=True, text=True, timeout=300)
        subprocess.run([cc, "main.o", "erg.o", "-lm", "-o", "main"], cwd=tmp_path, check=True, timeout=300)
        assert subprocess.run([str(tmp_path / "main")], timeout=60).returncode == expect, main_flags
