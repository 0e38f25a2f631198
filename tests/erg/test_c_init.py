"""erg_init of the C runtime refuses what it cannot govern safely, with its error code; a
governor that was never initialised only reports ERG_ERROR; a bundle compiled with other
ERG_MAX_* than erg.c is refused (ERG_E_ABI) instead of corrupting memory."""

from __future__ import annotations

import ctypes
import shutil
import subprocess

import numpy as np
import pytest

from helpers import erg_c
from sysid.deploy.inprocess import PAPER_CYLINDER, PAPER_WALL, certified_bundle
from sysid.deploy.export_c import header_text, observer_basis

ERG_E_SIZE, ERG_E_NONFINITE, ERG_E_PARAMETER, ERG_E_CERTIFICATE, ERG_E_GEOFENCE, ERG_E_OBSERVER = 3, 4, 5, 6, 7, 8
ERG_E_MODEL = 10
PAPER = (erg_c.PAPER_A, erg_c.PAPER_B, erg_c.PAPER_C, erg_c.PAPER_D)


def init_code(lib, flat) -> int:
    mem = ctypes.create_string_buffer(lib.shim_sizeof())
    flat = np.ascontiguousarray(flat, dtype=float)
    return lib.shim_init_flat(mem, flat.ctypes.data_as(ctypes.POINTER(ctypes.c_double)))


def offsets(bundle):
    """Start of each block of the flat layout (erg_c_shim.c)."""
    n, mw, mc = bundle.n_states, len(bundle.walls), len(bundle.cylinders)
    k = observer_basis(bundle)[0].shape[1]
    sizes = [("A", n * n), ("B", 3 * n), ("C", 3 * n), ("S", 6 * n), ("offset", 6), ("E", 3 * n), ("e0", n),
             ("wall_c", 3 * mw), ("wall_d", mw), ("center", 2 * mc), ("radius", mc), ("P", (mw + mc) * n * n),
             ("U", n * k), ("u0", 3), ("y0", 3)]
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
    f = np.concatenate([f[:-6], U.ravel(), f[-6:]])  # U before u0, y0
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
    runtime = erg_c.compile_c([erg_c.RUNTIME / "erg.c"], [*erg_c.STRICT, "-O2"], output="object", cc=cc)
    for main_flags, expect in (([], 0), (["-DERG_MAX_STATES=9"], 2), (["-DERG_REAL=float"], 2)):
        unit = erg_c.compile_c([tmp_path / "main.c"], [*erg_c.STRICT, "-O2", f"-I{erg_c.RUNTIME}", *main_flags],
                               output="object", cc=cc)
        program = erg_c.compile_c([unit, runtime], cc=cc)
        assert subprocess.run([str(program)], timeout=60).returncode == expect, main_flags


# ---------------------------------------------------------------- issue 31 item 2: maps derived from the model


@pytest.fixture(scope="module")
def sysid_bundles(tmp_path_factory):
    """The bundles sysid writes (tests/helpers/sysid_bundles.py), loaded: {name: erg.Bundle}."""
    import json

    from erg import load_bundle
    from helpers.sysid_bundles import sysid_bundles as docs

    root = tmp_path_factory.mktemp("bundles")
    out = {}
    for name, doc in docs().items():
        (root / f"{name}.json").write_text(json.dumps(doc))
        out[name] = load_bundle(root / f"{name}.json")
    return out


def _tamper(bundle, case):
    """The flat bundle of ``bundle`` with one issue-31 edit (C has no hash: only the physics check can catch it)."""
    f = erg_c.flatten(bundle)
    at, n = offsets(bundle), bundle.n_states
    if case == "velocity-rows":
        S = f[at["S"]:at["S"] + 6 * n].reshape(n, 6)
        S[:, 3:] *= 0.01
    elif case == "offset-positions":
        f[at["offset"]:at["offset"] + 3] = [0.5, 0.5, 0.0]
    elif case == "offset-velocities":
        f[at["offset"] + 3:at["offset"] + 6] = [-1.0, -1.0, 0.0]
    elif case == "e0-shift-no-offsets":
        f[at["e0"]:at["e0"] + n] += np.linalg.pinv(bundle.C) @ np.array([0.11, 0.11, 0.0])
        f[at["u0"]:at["u0"] + 6] = 0.0  # the header's u0, y0 NULL or zero
    elif case == "no-offsets":
        f[at["u0"]:at["u0"] + 6] = 0.0
    elif case == "E":
        f[at["E"]:at["E"] + 3 * n] *= 1.1  # A E != -B
    elif case == "y0":
        f[at["y0"]] += 0.01  # e0 (and offset[3:]) no longer the model's
    return f


ISSUE_31_CASES = ("velocity-rows", "offset-positions", "offset-velocities", "e0-shift-no-offsets", "E")


def test_sysid_bundles_are_accepted(lib, sysid_bundles):
    for name, b in sysid_bundles.items():
        assert init_code(lib, erg_c.flatten(b)) == 0, name
        assert init_code(lib, _tamper(b, "none")) == 0, name  # the tampering helper itself changes nothing


@pytest.mark.parametrize("case", ISSUE_31_CASES)
def test_a_map_not_derived_from_the_model_is_refused(lib, sysid_bundles, case):
    for name, b in sysid_bundles.items():
        assert init_code(lib, _tamper(b, case)) == ERG_E_MODEL, (name, case)


def test_offsets_of_the_model_are_what_e0_is_checked_against(lib, sysid_bundles):
    b = sysid_bundles["identified-6"]
    assert np.abs(b.y0).max() > 1e-5
    assert init_code(lib, _tamper(b, "no-offsets")) == ERG_E_MODEL  # e0 = C^+ y0 needs the y0
    assert init_code(lib, _tamper(b, "y0")) == ERG_E_MODEL
    f = erg_c.flatten(b)
    f[offsets(b)["u0"]] = np.nan
    assert init_code(lib, f) == ERG_E_NONFINITE


def test_position_offset_of_a_certified_bundle_is_refused(lib):
    # the in-memory bundle of the other tests (S = I6): the same edits
    b = certified_bundle(*PAPER, walls=[PAPER_WALL], cylinders=[PAPER_CYLINDER])
    for case in ISSUE_31_CASES:
        assert init_code(lib, _tamper(b, case)) == ERG_E_MODEL, case


def test_state_map_with_a_component_the_measurement_does_not_see_is_refused(lib, sysid_bundles):
    b = sysid_bundles["identified-8"]
    O = np.vstack([b.C, b.C @ b.A])
    null = np.linalg.svd(O)[2][-1]
    f = erg_c.flatten(b)
    at = offsets(b)
    S = f[at["S"]:at["S"] + 6 * 8].reshape(8, 6)
    S += 0.05 * np.outer(null, np.ones(6))  # C S and C A S unchanged
    assert np.abs(O @ S - np.eye(6)).max() < 1e-9
    assert init_code(lib, f) == ERG_E_MODEL


def test_exported_header_carries_the_offsets_erg_init_checks(tmp_path, sysid_bundles):
    # the bundle.h of an identified bundle (y0 != 0) loads; the same struct without its offsets does not
    b = sysid_bundles["identified-6"]
    (tmp_path / "bundle.h").write_text(header_text(b))
    (tmp_path / "main.c").write_text(
        '#include "erg.h"\n#include "bundle.h"\n'
        "static erg_governor gov;\n"
        "int main(void) {\n"
        "    erg_bundle bare = ERG_BUNDLE;\n"
        "    int full = erg_init(&gov, &ERG_BUNDLE);\n"
        "    bare.u0 = 0;\n"
        "    bare.y0 = 0;\n"
        "    return 16 * full + erg_init(&gov, &bare);\n"
        "}\n")
    cc = shutil.which("gcc") or erg_c.compiler()
    runtime = erg_c.compile_c([erg_c.RUNTIME / "erg.c"], [*erg_c.STRICT, "-O2"], output="object", cc=cc)
    unit = erg_c.compile_c([tmp_path / "main.c"], [*erg_c.STRICT, "-O2", f"-I{erg_c.RUNTIME}"], output="object", cc=cc)
    program = erg_c.compile_c([unit, runtime], cc=cc)
    assert subprocess.run([str(program)], timeout=60).returncode == 0 * 16 + ERG_E_MODEL
