"""``sysid validate``: artifacts on success; one clear line and exit 2 on bad input, nothing written."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _validation_data import appendix_dataset, true_model

from sysid.cli import main


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("validate_cli")
    flights = [appendix_dataset(51, n_segments=2, segment_s=25.0, name="ca"),
               appendix_dataset(52, n_segments=1, segment_s=25.0, name="cb")]
    paths = [str(f.save(root / f"ds{i}")) for i, f in enumerate(flights)]
    model = str(true_model(flights).save(root / "model.json"))
    return root, model, paths, flights


def test_validate_writes_metrics_plots_and_report(files, tmp_path, capsys):
    _, model, data, flights = files
    out = tmp_path / "val"
    assert main(["validate", model, "--data", *data, "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert "metrics.json" in names and "report.html" in names
    assert {"tracking.png", "residuals.png", "steps.png", "poles.png"} <= set(names)
    d = json.loads((out / "metrics.json").read_text())
    assert d["evaluated_on"] == "held-out"
    assert d["split"]["validation"] == [s.name for s in flights[-1].io_segments()]
    assert all(v >= 98.0 for v in d["fit_percent"].values())
    assert all(d["baselines"]["identity"][a] < d["fit_percent"][a] for a in "xyz")
    assert "held-out" in capsys.readouterr().out


def test_on_training_flag_is_labelled_in_every_output(files, tmp_path):
    _, model, data, _ = files
    out = tmp_path / "train"
    assert main(["validate", model, "--data", *data, "--out", str(out), "--on-training"]) == 0
    assert json.loads((out / "metrics.json").read_text())["evaluated_on"] == "training"
    assert "TRAINING" in (out / "report.html").read_text()


def _bad(capsys, argv, out):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()
    return err


def test_channel_count_mismatch_is_a_clear_error(files, tmp_path, capsys):
    root, _, data, _ = files
    two = tmp_path / "two_axis.json"
    A = np.array([[0.0, 1.0, 0, 0], [-1.8, -1.1, 0, 0], [0, 0, 0, 1.0], [0, 0, -1.6, -1.0]])
    two.write_text(json.dumps({
        "dt": 1 / 120, "continuous": {"A": A.tolist(), "B": [[0, 0], [1.6, 0], [0, 0], [0, 1.4]],
                                      "C": [[1, 0, 0, 0], [0, 0, 1, 0]]},
    }))
    out = tmp_path / "o1"
    err = _bad(capsys, ["validate", str(two), "--data", data[0], "--out", str(out)], out)
    assert data[0] in err and "3 reference" in err and "2 inputs" in err


def test_sample_rate_mismatch_is_a_clear_error(files, tmp_path, capsys):
    _, model, _, _ = files
    slow = appendix_dataset(53, n_segments=2, segment_s=10.0, dt=0.01, name="slow")
    path = str(slow.save(tmp_path / "slow"))
    out = tmp_path / "o2"
    err = _bad(capsys, ["validate", model, "--data", path, "--out", str(out)], out)
    assert path in err and "100 Hz" in err and "120 Hz" in err


def test_missing_held_out_flight_and_bad_files(files, tmp_path, capsys):
    root, model, data, _ = files
    out = tmp_path / "o3"
    err = _bad(capsys, ["validate", model, "--data", data[0], "--out", str(out)], out)
    assert "--on-training" in err
    err = _bad(capsys, ["validate", str(root / "nope.json"), "--data", *data, "--out", str(out)], out)
    assert "nope.json" in err
    empty = tmp_path / "no_datasets"  # (a directory holding datasets means all of them)
    empty.mkdir()
    err = _bad(capsys, ["validate", model, "--data", str(empty), "--out", str(out)], out)
    assert "dataset.json" in err and str(empty) in err


def test_directory_of_datasets_and_an_unseen_flight(files, tmp_path, capsys):
    root, model, data, flights = files
    lab = tmp_path / "ingested"  # what `sysid ingest a b c --out DIR` writes
    flights[1].save(lab / "cb")
    appendix_dataset(53, n_segments=1, segment_s=25.0, name="new").save(lab / "new")
    out = tmp_path / "val"
    assert main(["validate", model, "--data", str(lab), "--out", str(out)]) == 0
    d = json.loads((out / "metrics.json").read_text())
    assert d["inputs"]["datasets"] == [str(lab / "cb"), str(lab / "new")]
    assert d["evaluated_on"] == "held-out + unseen"
    assert {s["role"] for s in d["segments"]} == {"held-out", "unseen"}
    page = (out / "report.html").read_text()
    assert "UNSEEN flights" in page and 'id="by-role"' in page
    text = capsys.readouterr().out
    assert "unseen: fit" in text and "held-out: fit" in text
    # only training data given: one line, exit 2
    only_train = tmp_path / "train"
    flights[0].save(only_train / "ca")
    assert main(["validate", model, "--data", str(only_train), "--out", str(tmp_path / "v2")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nothing to evaluate" in err[0] and "--on-training" in err[0]
