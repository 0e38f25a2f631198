"""``sysid.deploy.export_c`` with families and cells: the exported directory builds (-std=c99 -Wall
-Wextra -Werror -pedantic) into a program that loads ERG_GEOMETRY with erg_init_full, takes an
in-flight update with erg_update_geofence, and returns what erg.Governor returns for the same
bundle file on the same inputs (an L-shaped room: the cell switch and the update included)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import scipy.linalg

from erg import Governor, load_bundle
from helpers.c_export import build_export
from sysid.cli import main
from sysid.deploy.export_c import export_dir

ROOT = Path(__file__).resolve().parents[3]
PAPER_MODEL = ROOT / "pipelines/models/paper-appendix.json"
L_ROOM = ROOT / "pipelines/geofences/l-room.toml"
GCC = shutil.which("gcc") or "gcc"

MAIN = r"""
#include <stdio.h>
#include "bundle.h"
/* stdin: records of 11 doubles: op (0 step, 1 update with a pipe at (a, b) radius c, then step),
 * x (6), p_des (3), dt (the update's a, b, c in x[0..2] when op = 1, followed by a step record).
 * stdout: per step: status, v (3), update status, cell (6 doubles). */
int main(void) {
    static erg_governor gov;
    double r[11], v[3], out[6], cen[2], rad;
    int rc = erg_init_full(&gov, &ERG_BUNDLE, &ERG_GEOMETRY, &ERG_DEFAULT_OPTIONS);
    if (rc) return 10 + rc;
    while (fread(r, sizeof r, 1, stdin) == 1) {
        if (r[0] == 1.0) {
            cen[0] = r[1];
            cen[1] = r[2];
            rad = r[3];
            erg_update_geofence(&gov, 0, 0, 0, cen, &rad, 0, 1, 0.0);
            continue;
        }
        out[0] = (double)erg_step(&gov, r + 1, r + 7, r[10], v);
        out[1] = v[0];
        out[2] = v[1];
        out[3] = v[2];
        out[4] = (double)gov.update_status;
        out[5] = (double)gov.cell;
        fwrite(out, sizeof out, 1, stdout);
    }
    return 0;
}
"""


def test_exported_cells_bundle_flies_like_the_python_runtime(tmp_path):
    synth = tmp_path / "synth"
    assert main(["synthesize", str(PAPER_MODEL), "--geofence", str(L_ROOM), "--out", str(synth)]) == 0
    path = tmp_path / "bundle.json"
    assert main(["bundle", "--model", str(PAPER_MODEL), "--certificates", str(synth), "--out", str(path)]) == 0
    b = load_bundle(path)
    assert b.cells and b.families
    out = export_dir(tmp_path / "c", b, source=str(path))
    header = (out / "bundle.h").read_text()
    assert "ERG_GEOMETRY" in header and "#define ERG_N_CELLS 2" in header
    (tmp_path / "main.c").write_text(MAIN)
    # gcc -std=c99 -Wall -Wextra -Werror -pedantic -O2 -IOUT OUT/erg.c main.c -lm (through the compile cache)
    exe = build_export(out, tmp_path / "main.c", "-std=c99 -Wall -Wextra -Werror -pedantic -O2".split(), GCC)

    # a Python flight of the linear plant: around the corner, a pipe dropped in the hall on the way
    gov = Governor(b)
    dt = 1.0 / 120.0
    n = b.n_states
    M = scipy.linalg.expm(np.block([[b.A, b.B], [np.zeros((3, n + 3))]]) * dt)
    v = np.linalg.solve(b.C @ b.E, np.array([0.0, 0.0, -1.0]))
    x = b.E @ v
    gov.reset()  # both start from the first measured position
    records, py = [], []
    rng = np.random.default_rng(3)
    request = np.array([2.0, 3.2, -1.0])
    for k in range(120 * 25):
        if k == 240:
            gov.update_geofence(cylinders=[((0.0, 0.6), 0.1, "pipe")])
            records.append(np.r_[1.0, 0.0, 0.6, 0.1, np.zeros(7)])
        meas = np.r_[b.C @ x, b.C @ (b.A @ x + b.B @ v)] + 1e-3 * rng.standard_normal(6)
        v = gov.step(meas, request, dt)
        d = gov.diagnostics
        records.append(np.r_[0.0, meas, request, dt])
        py.append([d.status, d.update, d.cell, *v])
        x = M[:n, :n] @ x + M[:n, n:] @ v
    data = np.concatenate(records).astype(float).tobytes()
    proc = subprocess.run([str(exe)], input=data, capture_output=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    c = np.frombuffer(proc.stdout, dtype=float).reshape(-1, 6)
    assert c.shape[0] == len(py)
    words = ("ok", "pending", "refused", "")
    v_py = np.array([p[3:] for p in py], dtype=float)
    assert np.max(np.abs(c[:, 1:4] - v_py)) <= 1e-9
    statuses = ("ok", "held", "violation", "invalid-input", "uninitialised", "error")
    assert [p[0] for p in py] == [statuses[int(s)] for s in c[:, 0]]
    assert [p[1] for p in py] == [words[int(s)] for s in c[:, 4]]
    assert [p[2] for p in py] == [b.cells[int(k)].name for k in c[:, 5]]
    assert py[0][2] == "hall" and py[-1][2] == "wing"  # the switch happened, in both
    assert py[240][1] == "ok"  # the pipe (0.6 m beside the drone's path) came in force
