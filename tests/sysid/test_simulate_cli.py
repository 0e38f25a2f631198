"""`sysid simulate`: every format, reproducible bit for bit, seeds matter, no clobbering."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from sysid.cli import main
from sysid.data.logs import registry

SUFFIX = {"mcap": ".mcap", "mcap-json": ".mcap", "bag1": ".bag", "bag2": "", "motive-csv": ".csv", "csv": ".csv",
          "ulog": ".ulg"}


def digest(path: Path) -> str:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    if path.suffix == ".csv" and path.with_name(path.stem + ".reference.csv").exists():
        files.append(path.with_name(path.stem + ".reference.csv"))
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


@pytest.mark.parametrize("fmt", sorted(registry.FORMATS))
def test_same_seed_same_bytes_other_seed_differs(tmp_path, fmt, capsys):
    out = {}
    for tag, seed in (("a", 5), ("b", 5), ("c", 6)):
        path = tmp_path / tag / f"flight{SUFFIX[fmt]}"
        path.parent.mkdir()
        if fmt == "bag2":
            path = tmp_path / tag / "flight"
        assert main(["simulate", "--out", str(path), "--format", fmt, "--seed", str(seed),
                     "--scenario", "hover"]) == 0
        out[tag] = (path, digest(path))
    assert out["a"][1] == out["b"][1]
    assert out["a"][1] != out["c"][1]
    raw = registry.module(fmt).read(out["a"][0])
    assert raw.pose.position.shape[1] == 3 and np.isfinite(raw.pose.position).all()


def test_existing_output_is_not_overwritten(tmp_path, capsys):
    path = tmp_path / "mine.csv"
    path.write_text("precious")
    assert main(["simulate", "--out", str(path), "--scenario", "hover"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "--force" in err[0]
    assert path.read_text() == "precious"


def test_truth_file_holds_the_noise_free_state(tmp_path):
    log, truth = tmp_path / "f.csv", tmp_path / "truth.npz"
    assert main(["simulate", "--out", str(log), "--scenario", "hover", "--truth", str(truth)]) == 0
    with np.load(truth) as t:
        measured = registry.module("csv").read(log).pose.position
        err = measured - t["position"][: measured.shape[0]]
        assert 0.5e-3 < np.nanstd(err) < 2e-3  # 1 mm mocap noise by default
