"""``sysid validate``: artifacts on success; one clear line and exit 2 on bad input, nothing written."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from helpers.validation_data import appendix_dataset, true_model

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
    # the default format is png alone: every plot a PNG file, embedded in the report, no other format
    assert d["plots"]["formats"] == ["png"]
    stems = {f.rsplit(".", 1)[0] for f in d["plots"]["files"]}
    assert {"tracking", "residuals", "cross_correlation", "bode", "steps", "poles"} <= stems
    assert sorted(d["plots"]["files"]) == sorted(f"{s}.png" for s in stems)
    assert all((out / f"{s}.png").read_bytes().startswith(b"\x89PNG\r\n\x1a\n") for s in stems)
    assert not list(out.glob("*.svg")) and not list(out.glob("*.pdf"))
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(stems) and 'class="formats"' not in page


def test_format_none_writes_the_metrics_and_the_report_without_plots(files, tmp_path, capsys):
    _, model, data, _ = files
    out = tmp_path / "val"
    assert main(["validate", model, "--data", *data, "--out", str(out), "--format", "none"]) == 0
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["metrics.json", "report.html"]
    d = json.loads((out / "metrics.json").read_text())
    assert d["plots"] == {"formats": [], "files": []} and all(v >= 98.0 for v in d["fit_percent"].values())
    assert "<img" not in (out / "report.html").read_text()
    assert "no plots" in capsys.readouterr().out


def test_on_training_flag_is_labelled_in_every_output(files, tmp_path):
    _, model, data, _ = files
    out = tmp_path / "train"  # (no figures: what is checked is the label; figures cost most of a run)
    assert main(["validate", model, "--data", *data, "--out", str(out), "--on-training", "--format", "none"]) == 0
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
    out = tmp_path / "val"  # (the roles are the report's tables and metrics.json: no figures needed)
    assert main(["validate", model, "--data", str(lab), "--out", str(out), "--format", "none"]) == 0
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


def test_every_format_and_the_acceptance_are_written(files, tmp_path, capsys):
    # svg and pdf here, png by default above: every format is written by one run or the other (the
    # rule for png with the others, png embedded and the rest linked, is test_plots' encoded_figures test)
    _, model, data, _ = files
    out = tmp_path / "formats"
    argv = ["validate", model, "--data", *data, "--out", str(out), "--format", "svg,pdf",
            "--min-fit", "99.99", "--require-white"]
    assert main(argv) == 0
    d = json.loads((out / "metrics.json").read_text())
    stems = {f.rsplit(".", 1)[0] for f in d["plots"]["files"]}
    assert {"tracking", "residuals", "cross_correlation", "bode", "steps", "poles"} <= stems
    magic = {"svg": b"<?xml", "pdf": b"%PDF-"}
    for stem in stems:
        for fmt, head in magic.items():
            blob = (out / f"{stem}.{fmt}").read_bytes()
            assert blob.startswith(head), (stem, fmt)
            assert fmt != "svg" or b"<svg" in blob[:2000]
    assert d["plots"]["formats"] == ["svg", "pdf"] and not list(out.glob("*.png"))
    # without png the report embeds the SVG and links the PDF, a file beside it
    page = (out / "report.html").read_text()
    assert page.count("data:image/svg+xml;base64,") == len(stems) and "data:image/png" not in page
    for stem in stems:
        assert f'href="{stem}.pdf"' in page and f'href="{stem}.svg"' not in page
    hrefs = re.findall(r'href="([^"]*)"', page)
    assert hrefs and all((out / h).is_file() for h in hrefs)
    # thresholds recorded: the true model's fit is below 99.99 % on some axis, its residuals are white
    acc = d["acceptance"]
    assert acc["thresholds"] == {"min_fit": 99.99, "require_white": True, "require_uncorrelated": False}
    below = [a for a, f in d["fit_percent"].items() if f < 99.99]
    assert not acc["passed"] and [f[0] for f in acc["failures"]] == below
    assert all("min_fit" in f for f in acc["failures"])
    text = capsys.readouterr().out
    assert text.startswith("verdict: PASS (green)") and "acceptance: FAILED" in text
    assert "Acceptance FAILED" in page
    # the same run with a threshold it meets (no figures: what is checked is the acceptance)
    out2 = tmp_path / "formats2"
    assert main(["validate", model, "--data", *data, "--out", str(out2), "--format", "none",
                 "--min-fit", "90"]) == 0
    d2 = json.loads((out2 / "metrics.json").read_text())
    assert d2["acceptance"]["passed"] and "Acceptance FAILED" not in (out2 / "report.html").read_text()
    assert "acceptance: passed" in capsys.readouterr().out


def test_bad_format_and_threshold_are_clear_errors(files, tmp_path, capsys):
    _, model, data, _ = files
    out = tmp_path / "o4"
    err = _bad(capsys, ["validate", model, "--data", *data, "--out", str(out), "--format", "png,gif"], out)
    assert "--format" in err and "gif" in err
    err = _bad(capsys, ["validate", model, "--data", *data, "--out", str(out), "--min-fit", "lots"], out)
    assert "--min-fit" in err and "lots" in err
