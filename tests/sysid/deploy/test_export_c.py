"""Tests of sysid.deploy.export_c and ``sysid export-c BUNDLE --out DIR``: the header compiles with
gcc -std=c99 -Wall -Werror and holds exactly the bundle's values; the exported directory
builds with ``cc -std=c99 -O2 -IDIR DIR/*.c main.c -lm`` into a governor that returns what
erg.Governor returns for the same bundle file; --out is guarded."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from erg import load_bundle
from sysid.cli import main
from sysid.deploy.export_c import header_text
from sysid.ownership import RECORD

ROOT = Path(__file__).resolve().parents[3]
PAPER_MODEL = ROOT / "pipelines/models/paper-appendix.json"
GCC = shutil.which("gcc") or "gcc"  # gcc is part of the build environment


def certify(tmp_path, geofence) -> Path:
    out = tmp_path / "synth"
    assert main(["synthesize", str(PAPER_MODEL), "--geofence", str(geofence), "--out", str(out)]) == 0
    path = tmp_path / "bundle.json"
    assert main(["bundle", "--model", str(PAPER_MODEL), "--certificates", str(out), "--out", str(path)]) == 0
    return path


@pytest.fixture(scope="module")
def make_bundle(tmp_path_factory):
    """``make_bundle(tmp_path, geofence)``: the paper model certified for ``geofence`` and bundled by the
    CLI (:func:`certify`) once per geofence for the module; each call copies bundle.json into ``tmp_path``
    (a test may edit its copy)."""
    made = {}

    def make(tmp_path, geofence) -> Path:
        if geofence not in made:
            made[geofence] = certify(tmp_path_factory.mktemp("certified"), geofence)
        path = tmp_path / "bundle.json"
        shutil.copyfile(made[geofence], path)
        return path

    return make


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
    body = ['#include <stdio.h>', '#include "c/bundle.h"', "int main(void) {",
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
def test_header_compiles_and_matches_json(tmp_path, fence, make_bundle):
    path = make_bundle(tmp_path, ROOT / "pipelines/geofences" / fence)
    assert main(["export-c", str(path), "--out", str(tmp_path / "c")]) == 0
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
    text = (tmp_path / "c" / "bundle.h").read_text()
    assert text.count("#ifndef ERG_BUNDLE_H") == 1 and text.rstrip().endswith("#endif /* ERG_BUNDLE_H */")


def test_header_included_twice_and_partly_used(tmp_path, make_bundle):
    path = make_bundle(tmp_path, ROOT / "pipelines/geofences/paper-2.toml")
    assert main(["export-c", str(path), "--out", str(tmp_path / "c")]) == 0
    (tmp_path / "main.c").write_text('#include "c/bundle.h"\n#include "c/bundle.h"\n'
                                     "int main(void) { return ERG_A[0][0] < 0.0 ? 0 : 1; }\n")
    subprocess.run([GCC, "-std=c99", "-Wall", "-Werror", "main.c", "-o", "main"],
                   cwd=tmp_path, check=True, capture_output=True, timeout=120)
    assert subprocess.run([str(tmp_path / "main")], timeout=60).returncode == 0


def test_tampered_bundle_is_not_exported(tmp_path, capsys, make_bundle):
    path = make_bundle(tmp_path, ROOT / "pipelines/geofences/paper-1.toml")
    text = path.read_text().replace('"kappa": 2.0', '"kappa": 2.5')
    path.write_text(text)
    capsys.readouterr()  # (the bundle's own warning: no validation given)
    assert main(["export-c", str(path), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "bundle_id mismatch" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists()


def nine_state_bundle(tmp_path) -> Path:
    """A hand-written 9-state model (attitude-lag state per axis) certified and bundled by the CLI:
    its state map has rank 6 < 9, so the exported runtime runs the observer."""
    from helpers.erg_c import lag_model

    A, B, C, _ = lag_model()
    model = tmp_path / "model9.json"
    model.write_text(json.dumps({"dt": 1.0 / 120.0, "continuous": {
        "A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "D": np.zeros((3, 3)).tolist()}}))
    certs = tmp_path / "certs9"
    assert main(["synthesize", str(model), "--geofence", str(ROOT / "pipelines/geofences/paper-2.toml"),
                 "--out", str(certs)]) == 0
    path = tmp_path / "bundle9.json"
    assert main(["bundle", "--model", str(model), "--certificates", str(certs), "--out", str(path)]) == 0
    return path


def flight_program(records) -> str:
    """A C program that replays step records (ops, v0, x, p_des, dt) through the exported governor
    and prints ``status v0 v1 v2`` per step."""
    rows = ",\n".join("{" + ", ".join(repr(float(a)) if np.isfinite(a) else
                                      ("(1.0/0.0)" if a > 0 else "(-1.0/0.0)") if np.isinf(a) else "NAN_"
                                      for a in r) + "}" for r in records)
    return f"""#include <math.h>
#include <stdio.h>
#include "erg.h"
#include "bundle.h"
#define NAN_ (0.0/0.0)
static const double REC[{len(records)}][14] = {{
{rows}
}};
int main(void) {{
    static erg_governor gov;
    int k, rc = erg_init(&gov, &ERG_BUNDLE);
    if (rc != 0) {{ printf("init %d\\n", rc); return 1; }}
    for (k = 0; k < {len(records)}; ++k) {{
        double v[3];
        erg_status s;
        if (REC[k][0] == 1.0) erg_reset(&gov, &REC[k][1]);
        else if (REC[k][0] == 2.0) erg_reset(&gov, 0);
        s = erg_step(&gov, &REC[k][4], &REC[k][10], REC[k][13], v);
        printf("%s %.17g %.17g %.17g\\n", erg_status_name(s), v[0], v[1], v[2]);
    }}
    return 0;
}}
"""


@pytest.fixture(scope="module")
def bundle9(tmp_path_factory) -> Path:
    return nine_state_bundle(tmp_path_factory.mktemp("nine"))


@pytest.mark.parametrize("states", [6, 9])
def test_exported_directory_builds_and_flies_like_the_python_runtime(tmp_path, states, bundle9, make_bundle):
    from helpers.erg_c import STATUS_NAMES, fly

    path = make_bundle(tmp_path, ROOT / "pipelines/geofences/paper-2.toml") if states == 6 else bundle9
    out = tmp_path / "flight"
    assert main(["export-c", str(path), "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == [RECORD, "bundle.h", "erg.c", "erg.h", "export-c.json"]
    assert json.loads((out / "export-c.json").read_text())["bundle_id"] == json.loads(path.read_text())["bundle_id"]
    bundle = load_bundle(path)
    assert bundle.n_states == states
    rec, py = fly(bundle, np.random.default_rng(states), 600, p0=np.array([0.0, 0.0, -1.0]), noise=1e-3)
    (tmp_path / "main.c").write_text(flight_program(rec))
    # the documented build line (cc -std=c99 -O2 DIR/*.c main.c -IDIR -lm), then the strict one
    from helpers.c_export import build_export

    fly_exe = build_export(out, tmp_path / "main.c", ["-std=c99", "-O2"], "cc")
    strict = build_export(out, tmp_path / "main.c", "-std=c99 -Wall -Wextra -Werror -pedantic -O2".split(), GCC)
    for exe in (fly_exe, strict):
        lines = subprocess.run([str(exe)], check=True, capture_output=True, text=True,
                               timeout=60).stdout.splitlines()
        assert len(lines) == len(rec)
        status = [ln.split()[0] for ln in lines]
        v = np.array([[float(a) for a in ln.split()[1:]] for ln in lines])
        assert status == [STATUS_NAMES[int(s)] for s in py[:, 0]]
        both_nan = np.isnan(v) & np.isnan(py[:, 1:4])
        assert np.all(both_nan | (np.abs(v - py[:, 1:4]) <= 1e-9))
    assert {"ok", "invalid-input"} <= set(status) and {"held", "violation"} & set(status)


def test_out_is_guarded_and_an_earlier_export_is_replaced(tmp_path, capsys, make_bundle):
    path = make_bundle(tmp_path, ROOT / "pipelines/geofences/paper-1.toml")
    out = tmp_path / "c"
    assert main(["export-c", str(path), "--out", str(out)]) == 0
    assert main(["export-c", str(path), "--out", str(out)]) == 0  # an earlier export: replaced
    assert (out / "erg.c").read_text() == (ROOT / "erg/c/erg.c").read_text()
    capsys.readouterr()
    (out / "erg.c").write_text("my port")  # edited since: the user's now (issue 26)
    assert main(["export-c", str(path), "--out", str(out)]) == 2
    assert "erg.c, changed since sysid wrote it" in capsys.readouterr().err
    assert (out / "erg.c").read_text() == "my port"
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    user_file = tmp_path / "flight.h"
    user_file.write_text("keep me too")
    for target in (mine, user_file, path, tmp_path):
        assert main(["export-c", str(path), "--out", str(target)]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "--out" in err
    assert (mine / "notes.txt").read_text() == "keep me" and user_file.read_text() == "keep me too"
    assert load_bundle(path).bundle_id


def test_observer_basis_is_the_python_runtimes(tmp_path, bundle9, make_bundle):
    # the exported U spans the coordinates erg.Governor predicts, and it predicts them too
    from erg import Governor
    from sysid.deploy.export_c import observer_basis

    for path, k in ((make_bundle(tmp_path, ROOT / "pipelines/geofences/paper-1.toml"), 0),
                    (bundle9, 3)):
        bundle = load_bundle(path)
        U, predict = observer_basis(bundle)
        gov = Governor(bundle)
        assert U.shape == (bundle.n_states, k)
        if k:
            np.testing.assert_allclose(U @ U.T, gov._U @ gov._U.T, atol=1e-12)
            np.testing.assert_allclose(U.T @ bundle.S, 0.0, atol=1e-12)
            assert predict is (gov._obs is not None) is True
        else:
            assert gov._U is None and not predict
        assert f"#define ERG_N_UNMEASURED {k}" in header_text(bundle)


def test_an_export_named_erg_is_refused_before_anything_is_written(tmp_path, capsys, make_bundle):
    """A directory erg/ beside a flight script is a namespace package that hides the erg Python package."""
    bundle = make_bundle(tmp_path, ROOT / "pipelines/geofences/paper-1.toml")
    capsys.readouterr()
    assert main(["export-c", str(bundle), "--out", str(tmp_path / "flight" / "erg")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "hides the erg Python package" in err and "erg-c" in err
    assert not (tmp_path / "flight" / "erg").exists()
