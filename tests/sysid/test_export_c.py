"""Tests of sysid.export_c: the header compiles with gcc -std=c99 -Wall -Werror and
holds exactly the bundle's values."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from erg import load_bundle
from sysid.cli import main

ROOT = Path(__file__).resolve().parents[2]
PAPER_MODEL = ROOT / "pipelines/models/paper-appendix.json"
GCC = shutil.which("gcc") or "gcc"  # gcc is part of the build environment


def make_bundle(tmp_path, geofence) -> Path:
    out = tmp_path / "synth"
    assert main(["synthesize", str(PAPER_MODEL), "--geofence", str(geofence), "--out", str(out)]) == 0
    path = tmp_path / "bundle.json"
    assert main(["bundle", "--model", str(PAPER_MODEL), "--certificates", str(out), "--out", str(path)]) == 0
    return path


def printer(bundle) -> str:
    """A C program printing every exported value as `NAME index... value`."""
    arrays = {"ERG_A": bundle.A, "ERG_B": bundle.B, "ERG_C": bundle.C, "ERG_D": bundle.D,
              "ERG_AD": bundle.Ad, "ERG_BD": bundle.Bd, "ERG_S": bundle.S, "ERG_OFFSET": bundle.offset,
              "ERG_E": bundle.E, "ERG_E0": bundle.e0,
              "ERG_KF_R": np.array(bundle.estimator["R"]), "ERG_KF_Q": np.array(bundle.estimator["Q"]),
              "ERG_P": np.array([c.P for c in bundle.certificates])}
    if bundle.walls:
        arrays["ERG_WALL_C"] = np.array([w.c for w in bundle.walls])
        arrays["ERG_WALL_D"] = np.array([w.d for w in bundle.walls])
    if bundle.cylinders:
        arrays["ERG_CYLINDER_CENTER"] = np.array([c.center for c in bundle.cylinders])
        arrays["ERG_CYLINDER_RADIUS"] = np.array([c.radius for c in bundle.cylinders])
    body = ['#include <stdio.h>', '#include "bundle.h"', "int main(void) {",
            'printf("ID %s\\n", ERG_BUNDLE_ID);', 'printf("VERSION %s\\n", ERG_SCHEMA_VERSION);',
            'printf("DIMS %d %d %d %d %d %d\\n", ERG_N_STATES, ERG_N_INPUTS, ERG_N_OUTPUTS, '
            'ERG_N_WALLS, ERG_N_CYLINDERS, ERG_N_CERTIFICATES);']
    for name in ("ERG_KAPPA", "ERG_ETA", "ERG_ZETA", "ERG_DELTA", "ERG_DT", "ERG_KF_RATE_HZ"):
        body.append(f'printf("{name} %.17g\\n", {name});')
    for name, arr in arrays.items():
        for idx in np.ndindex(arr.shape):
            sub = "".join(f"[{i}]" for i in idx)
            body.append(f'printf("{name} {" ".join(map(str, idx))} %.17g\\n", {name}{sub});')
    body.append('printf("NAME %s\\n", ERG_CERTIFICATE_NAMES[0]);')
    body += ["return 0;", "}"]
    return "\n".join(body) + "\n", arrays


@pytest.mark.parametrize("fence", ["paper-1.toml", "paper-2.toml"])
def test_header_compiles_and_matches_json(tmp_path, fence):
    path = make_bundle(tmp_path, ROOT / "pipelines/geofences" / fence)
    assert main(["export-c", str(path), "--out", str(tmp_path / "bundle.h")]) == 0
    bundle = load_bundle(path)
    source, arrays = printer(bundle)
    (tmp_path / "main.c").write_text(source)
    for extra in ([], ["-Wextra", "-pedantic"]):
        subprocess.run([GCC, "-std=c99", "-Wall", "-Werror", *extra, "main.c", "-o", "main"],
                       cwd=tmp_path, check=True, capture_output=True, text=True, timeout=120)
    lines = subprocess.run([str(tmp_path / "main")], check=True, capture_output=True, text=True,
                           timeout=60).stdout.splitlines()
    head = {ln.split(" ", 1)[0]: ln.split(" ", 1)[1] for ln in lines[:9]}
    doc = json.loads(path.read_text())
    assert head["ID"] == doc["bundle_id"]
    assert head["VERSION"] == doc["schema_version"]
    assert head["DIMS"].split() == [str(v) for v in (6, 3, 3, len(bundle.walls), len(bundle.cylinders),
                                                      len(bundle.certificates))]
    assert float(head["ERG_KAPPA"]) == doc["erg"]["kappa"]
    assert float(head["ERG_ETA"]) == doc["erg"]["eta"]
    assert float(head["ERG_ZETA"]) == doc["erg"]["zeta"]
    assert float(head["ERG_DELTA"]) == doc["erg"]["delta"]
    assert float(head["ERG_DT"]) == doc["model"]["dt"]
    got = {}
    for ln in lines[9:-1]:
        name, *rest = ln.split()
        got.setdefault(name, []).append((tuple(int(i) for i in rest[:-1]), float(rest[-1])))
    assert set(got) == set(arrays)
    for name, arr in arrays.items():
        for idx, value in got[name]:
            assert value == arr[idx], (name, idx)  # bit-exact round trip
    np.testing.assert_array_equal(np.array([v for _, v in got["ERG_P"]]).reshape(arrays["ERG_P"].shape),
                                  np.array([c["P"] for c in doc["certificates"]]))
    assert lines[-1] == "NAME net"
    text = (tmp_path / "bundle.h").read_text()
    assert text.count("#ifndef ERG_BUNDLE_H") == 1 and text.rstrip().endswith("#endif /* ERG_BUNDLE_H */")


def test_header_included_twice_and_partly_used(tmp_path):
    path = make_bundle(tmp_path, ROOT / "pipelines/geofences/paper-2.toml")
    assert main(["export-c", str(path), "--out", str(tmp_path / "bundle.h")]) == 0
    (tmp_path / "main.c").write_text('#include "bundle.h"\n#include "bundle.h"\n'
                                     "int main(void) { return ERG_A[0][0] < 0.0 ? 0 : 1; }\n")
    subprocess.run([GCC, "-std=c99", "-Wall", "-Werror", "main.c", "-o", "main"],
                   cwd=tmp_path, check=True, capture_output=True, timeout=120)
    assert subprocess.run([str(tmp_path / "main")], timeout=60).returncode == 0


def test_tampered_bundle_is_not_exported(tmp_path, capsys):
    path = make_bundle(tmp_path, ROOT / "pipelines/geofences/paper-1.toml")
    text = path.read_text().replace('"kappa": 2.0', '"kappa": 2.5')
    path.write_text(text)
    assert main(["export-c", str(path), "--out", str(tmp_path / "bundle.h")]) == 2
    err = capsys.readouterr().err
    assert "bundle_id mismatch" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "bundle.h").exists()
