"""The README's demo figures are what the demo computes (held-out fit, identity baseline, order auto),
and its lab-path figures are the last run of benchmarks/cf_lab_path.py."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from sysid.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _triple(pattern: str) -> list[float]:
    """The numbers a README pattern's groups capture."""
    m = re.search(pattern, " ".join(README.split()))
    assert m, f"README no longer states {pattern!r}"
    return [float(g) for g in m.groups()]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The demo pipeline up to validate, without what no test here reads: its figures (``formats = []``:
    the numbers are metrics.json's), its Foxglove file (``mcap``), the model set's refits for confidence
    regions (``uncertainty``: one identification per training flight) and the disturbance bound's linear
    programs (``disturbance_bound``); none of them changes the fit or the baselines (the validate stage
    computes those first, from the model and the held-out flight alone)."""
    root = tmp_path_factory.mktemp("demo")
    build = root / "build"
    text = (ROOT / "pipelines" / "paper.toml").read_text()
    assert text.count("\n[validate]\n") == 1 and '"../data/' in text
    text = text.replace("\n[validate]\n", "\n[validate]\nformats = []\nuncertainty = \"none\"\n"
                                                "disturbance_bound = false\n").replace('"../data/', f'"{ROOT}/data/')
    text = text.replace('file = "geofences/', f'file = "{ROOT}/pipelines/geofences/')
    assert text.count("\nmcap = true") == 2  # validate's and the scenarios' (not run here)
    text = text.replace("\nmcap = true", "\nmcap = false")
    (root / "paper.toml").write_text(text)
    assert main(["run", str(root / "paper.toml"), "--build-dir", str(build), "-q", "validate"]) == 0
    return build / "paper"


def test_the_stated_held_out_fit_and_baseline_are_the_demos(demo):
    metrics = json.loads((demo / "validate" / "report" / "metrics.json").read_text())
    fit = _triple(r"it scores ([\d.]+) / ([\d.]+) / ([\d.]+) % held-out fit")
    base = _triple(r"against ([\d.]+) / ([\d.]+) / ([\d.]+) % for the identity baseline")
    assert fit == [round(metrics["fit_percent"][a], 1) for a in "xyz"]
    assert base == [round(metrics["baselines"]["identity"][a], 1) for a in "xyz"]


def test_the_stated_order_auto_figures_are_what_auto_finds(demo, tmp_path):
    datasets = sorted(str(d) for d in (demo / "ingest").glob("*/dataset"))
    out = tmp_path / "auto"
    assert main(["identify", *datasets, "--out", str(out), "--order", "auto", "--weight", "n4sid", "-q"]) == 0
    model = json.loads((out / "model.json").read_text())
    fit = _triple(r"3 \+ 3 \+ 2 states, ([\d.]+) / ([\d.]+) / ([\d.]+) %")
    assert fit == [round(model["decisions"]["holdout_fit"][a], 1) for a in "xyz"]
    orders = {a: b["order"]["chosen"] for a, b in model["decisions"]["per_axis"].items()}
    assert orders == {"x": 3, "y": 3, "z": 2}


def test_the_stated_lab_path_figures_are_the_last_lab_path_run():
    """The lab path's order, delay, states and prediction errors are those of
    benchmarks/results/cf_lab_path.json (too long a run for the suite: re-run `benchmarks/cf_lab_path.py`
    after a change to identification, and this test says when the README and the run disagree)."""
    run = json.loads((ROOT / "benchmarks" / "results" / "cf_lab_path.json").read_text())["lab_path"]
    order = _triple(r"identify picks (\d+) / (\d+) / (\d+) states")
    delay = _triple(r"and a delay of (\d+) / (\d+) / (\d+) samples")
    states, register = _triple(r"samples: (\d+) states, (\d+) of them the delay's shift register")
    errors = _triple(r"the position errs by ([\d.]+) / ([\d.]+) / ([\d.]+) mm at 0.01 / 0.1 / 0.5 s")
    assert order == [run["order"][a] for a in "xyz"]
    assert delay == [run["delay"][a] for a in "xyz"]
    assert states == run["n_states"] == sum(order) + register and register == 2 * sum(delay)  # 2 inputs an axis
    assert errors == [round(1000 * run["prediction_mean_error_m"][h], 1) for h in ("0.01 s", "0.1 s", "0.5 s")]
