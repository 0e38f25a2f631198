"""``sysid compare`` / ``sysid.compare``: several models graded on the same flights (issue 29 item 2).

Three models identified from the appendix model's simulated flights (order 6, the true
structure; order 4, too few states on y and z; order 3, one state per axis: deliberately
bad) are compared on two flights none of them saw.  The invariant: each model's fit on a
flight is what validate reports for that model alone on that flight.
"""

from __future__ import annotations

import json
import shutil
import textwrap

import numpy as np
import pytest
from helpers.validation_data import appendix_dataset

import sysid
from sysid.cli import main
from sysid.errors import DatasetError, ParameterError
from sysid.identification.identify import identify
from sysid.validation.compare import CompareOptions, compare, model_names
from sysid.validation.validate import validate

ORDERS = {"order6": 6, "order4": {"x": 2, "y": 1, "z": 1}, "order3": 3}
FLIGHTS = ["n1-7.mcap", "n2-8.mcap"]
"""The flights by their logs' file names (helpers.validation_data names a flight's source <name>-<seed>.mcap)."""


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("compare")
    train = [appendix_dataset(1, n_segments=2, segment_s=20.0, name="a"),
             appendix_dataset(2, n_segments=1, segment_s=20.0, name="b")]
    models = {}
    for name, order in ORDERS.items():
        model = identify(train, holdout="last", order=order, structure="decoupled", horizon=10)
        models[name] = model.save(root / name / "model.json")
    new = [appendix_dataset(7, n_segments=1, segment_s=20.0, name="n1"),
           appendix_dataset(8, n_segments=2, segment_s=15.0, name="n2")]
    flights = [d.save(root / "flights" / f"n{i + 1}") for i, d in enumerate(new)]
    trained = [d.save(root / "train" / f"t{i}") for i, d in enumerate(train)]
    return {"root": root, "models": models, "flights": flights, "train": trained, "new": new, "train_sets": train}


@pytest.fixture(scope="module")
def result(files):
    return sysid.compare([files["models"][n] for n in ORDERS], files["flights"], formats=[])


def test_the_table_ranks_the_good_model_above_the_bad_one(result):
    assert [m.name for m in result.models] == list(ORDERS)  # named after their directories
    assert result.ranking[0] == "order6" and result.ranking[-1] == "order3"
    doc = result.metrics()
    by = {m["name"]: m for m in doc["models"]}
    assert [by[n]["rank"] for n in ("order6", "order3")] == [1, 3]
    for flight in FLIGHTS:
        good, bad = by["order6"]["by_flight"][flight], by["order3"]["by_flight"][flight]
        assert all(good["fit_percent"][a] > bad["fit_percent"][a] + 10.0 for a in "xyz")
        assert all(good["fit_percent"][a] > good["baselines"]["identity"][a] for a in "xyz")
    assert by["order3"]["verdict"]["status"] == "red" and by["order6"]["verdict"]["status"] != "red"
    assert doc["kind"] == "sysid-compare" and [f["name"] for f in doc["flights"]] == FLIGHTS
    assert len(by["order6"]["poles"]["discrete"]) == 6 and len(by["order4"]["poles"]["discrete"]) == 4


def test_each_fit_is_what_validate_reports_for_the_model_alone(files, result):
    """The invariant: compare calls validate, it does not re-implement it."""
    for name in ORDERS:
        model = sysid.load_model(files["models"][name])
        entry = result.model(name)
        for flight, ds in zip(FLIGHTS, files["new"]):
            # validate's own numbers, without the model set and the disturbance LPs (compare does not ask for them)
            alone = validate(model, [ds], uncertainty="none", disturbance_bound=False).metrics()
            mine = entry.flight_metrics[flight]
            assert mine["fit_percent"] == pytest.approx(alone["fit_percent"], rel=1e-12)
            for b in ("identity", "low_order"):
                assert mine["baselines"][b] == pytest.approx(alone["baselines"][b], rel=1e-12)
            assert mine["verdict"]["status"] == alone["verdict"]["status"]
        pooled = validate(model, files["new"], uncertainty="none", disturbance_bound=False)
        np.testing.assert_allclose(entry.result.fit_percent, pooled.fit_percent, rtol=1e-12)


def test_a_model_trained_on_a_flight_leaves_its_segments_out_for_all(files):
    """A flight one model trained on is graded for none of them (said so), and nothing at all is refused."""
    models = [sysid.load_model(files["models"][n]) for n in ("order6", "order3")]
    new_model = identify(files["new"], holdout="last", order=3, structure="decoupled", horizon=10)
    sets = [*files["new"], *files["train_sets"]]
    r = compare([*models, new_model], sets, CompareOptions(names=("six", "three", "on-new")))
    # n1 trained the new model; the held-out flight of the first two (b) trained neither of them...
    # but a trained both: only segments no model trained on are graded
    graded = set(r.segments)
    assert not graded & {f"{files['new'][0].id}:{s.name}" for s in files["new"][0].segments}
    note = next(n for n in r.notes if "left out" in n)
    assert "n1-7.mcap:seg0 (on-new was trained on it)" in note and "a-1.mcap:seg0 (six, three were trained" in note
    with pytest.raises(DatasetError, match="no segment can be graded for every model"):
        compare([models[0], new_model], files["train_sets"][:1] + files["new"][:1])


def test_names_are_told_apart_by_their_parent_directories():
    assert model_names(["b/lab/identify/model/model.json", "b/paper/identify/model"]) == [
        "lab/\u2026/model", "paper/\u2026/model"]
    assert model_names(["x/order6/model.json", "y/order6.json", "z/m.json"]) == ["x/order6", "y/order6", "m"]
    assert model_names(["m.json", "m.json"]) == ["m", "m#2"]


def test_python_options_are_checked_by_name(files):
    m = files["models"]["order6"]
    with pytest.raises(ParameterError, match="names"):
        sysid.compare([m, files["models"]["order3"]], files["flights"], names="one")
    with pytest.raises(ParameterError, match="max_lag"):
        sysid.compare([m], files["flights"], max_lag=0)
    with pytest.raises(TypeError, match="models"):
        sysid.compare([m, 3], files["flights"])
    with pytest.raises(ParameterError, match="models"):
        sysid.compare([], files["flights"])


def test_cli_round_trip_writes_the_table_the_figures_and_the_report(files, tmp_path, capsys):
    out = tmp_path / "cmp"
    models = [str(files["models"][n].parent) for n in ORDERS]
    argv = ["compare", *models, "--data", str(files["root"] / "flights"), "--out", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "order6 > order4 > order3" in text and "wrote" in text
    doc = json.loads((out / "compare.json").read_text())
    assert doc["ranking"] == ["order6", "order4", "order3"]
    assert doc["inputs"]["datasets"] == [str(files["root"] / "flights" / "n1"), str(files["root"] / "flights" / "n2")]
    names = {p.name for p in out.iterdir()}
    assert {"compare.json", "report.html", "fit.png", "tracking-n1-7.mcap.png", "tracking-n2-8.mcap.png", "poles.png",
            "bode.png"} <= names
    page = (out / "report.html").read_text()
    assert page.count("<img") == 5 and 'id="table"' in page
    for n in ORDERS:
        assert n in page
    # an earlier comparison is replaced; a file of the user's in it is not
    assert main([*argv, "--format", "none", "--names", "six,four,three"]) == 0
    doc = json.loads((out / "compare.json").read_text())
    assert doc["ranking"] == ["six", "four", "three"] and doc["plots"]["files"] == []
    assert "<img" not in (out / "report.html").read_text()
    capsys.readouterr()
    # on training data: said in the title, the summary and compare.json
    train = tmp_path / "on-training"
    assert main(["compare", *models, "--data", str(files["train"][0]), "--out", str(train), "--on-training",
                 "--format", "none"]) == 0
    assert "ON TRAINING DATA" in (train / "report.html").read_text() and "TRAINING" in capsys.readouterr().out
    assert json.loads((train / "compare.json").read_text())["on_training"] is True
    (out / "notes.txt").write_text("mine")
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(out) in err
    assert (out / "notes.txt").read_text() == "mine" and (out / "compare.json").is_file()


def _bad(capsys, argv, out):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()
    return err


def test_bad_input_is_one_line_naming_the_file(files, tmp_path, capsys):
    m6, m3 = (str(files["models"][n]) for n in ("order6", "order3"))
    flights = [str(p) for p in files["flights"]]
    out = tmp_path / "o"
    err = _bad(capsys, ["compare", m6, str(tmp_path / "nope.json"), "--data", *flights, "--out", str(out)], out)
    assert "nope.json" in err
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    err = _bad(capsys, ["compare", m6, str(bad), "--data", *flights, "--out", str(out)], out)
    assert "bad.json" in err
    err = _bad(capsys, ["compare", m6, m6, "--data", *flights, "--out", str(out)], out)
    assert "given twice" in err
    slow = appendix_dataset(53, n_segments=1, segment_s=10.0, dt=0.01, name="slow")
    path = str(slow.save(tmp_path / "slow"))
    err = _bad(capsys, ["compare", m6, m3, "--data", path, "--out", str(out)], out)
    assert path in err and "100 Hz" in err
    err = _bad(capsys, ["compare", m6, m3, "--data", str(files["train"][0]), "--out", str(out)], out)
    assert "training segment" in err
    err = _bad(capsys, ["compare", m6, m3, "--data", *flights, "--out", str(out), "--names", "a"], out)
    assert "--names" in err
    # --out is an input, or lies inside one
    inside = files["flights"][0] / "x"
    err = _bad(capsys, ["compare", m6, m3, "--data", *flights, "--out", str(inside)], inside)
    assert "inside the input" in err


def test_a_pipeline_compares_its_model_with_the_compare_tables_models(tmp_path, capsys):
    """[compare] models: the pipeline's own model and the published appendix model on its flights."""
    from helpers.build_cache import cached_build

    from sysid.data import writers
    from sysid.pipeline import engine
    from sysid.pipeline.spec import load_pipeline
    from sysid.pipeline.stages import plan
    from sysid.sim.scenarios import simulate_scenario

    def flights(root):  # two steps and back per axis, not four (the simulation was half the test's time)
        for i in range(2):
            writers.write("csv", simulate_scenario("paper-steps", seed=30 + i, amplitudes=(0.5, -0.3),
                                                   holds=(4.0, 4.0), takeoff_hold=4.0), root / f"f{i}.csv")

    cached = cached_build("compare-pipeline-flights", [], flights)  # simulated once per distinct code
    for i in range(2):
        shutil.copyfile(cached / f"f{i}.csv", tmp_path / f"f{i}.csv")
    appendix = (sysid.__file__.rsplit("/sysid/", 1)[0]) + "/pipelines/models/paper-appendix.json"
    (tmp_path / "p.toml").write_text(textwrap.dedent(f"""\
        name = "cmp"
        [inputs]
        logs = [{{ path = "f0.csv" }}, {{ path = "f1.csv" }}]
        [ingest]
        velocity = "filter"
        [identify]
        order = 6
        structure = "decoupled"
        horizon = 10
        [compare]
        models = ["{appendix}"]
        names = ["ours", "appendix"]
        formats = []
        """))
    spec = load_pipeline(tmp_path / "p.toml")
    stage = next(s for s in plan(spec, spec.build_root) if s.stage == "compare")
    assert stage.args[0][1] == appendix and stage.command[0] == "compare"
    assert main(["run", str(tmp_path / "p.toml"), "compare", "-q"]) == 0
    doc = json.loads((spec.build_root / "cmp" / "compare" / "report" / "compare.json").read_text())
    assert [m["name"] for m in doc["models"]] == ["ours", "appendix"]
    assert doc["ranking"][0] == "ours"  # identified on this simulator, against a published model
    assert [s.state for s in engine.status(spec, spec.build_root) if s.name == "compare"] == ["fresh"]
    from sysid.pipeline.summary import render

    text = render(spec, spec.build_root)
    assert "comparison (pooled mean fit): ours > appendix" in text and "compare/report/report.html" in text
    # a model that is not there: refused before anything runs, naming the file and the key
    (tmp_path / "r.toml").write_text((tmp_path / "p.toml").read_text().replace(appendix, "other/identify/model"))
    assert main(["run", str(tmp_path / "r.toml"), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "r.toml" in err and "[compare] models" in err
    assert str(tmp_path / "other" / "identify" / "model" / "model.json") in err
    # no [compare] models: no compare stage
    (tmp_path / "q.toml").write_text((tmp_path / "p.toml").read_text().replace(f'models = ["{appendix}"]', ""))
    assert not [s for s in plan(load_pipeline(tmp_path / "q.toml")) if s.stage == "compare"]


def test_the_figures_draw_every_model(result):
    """Each figure has every model in it, in its colour, with the numbers the table gives."""
    from sysid.validation.compare_plots import comparison_figures, model_color

    figs = comparison_figures(result)
    assert list(figs) == ["fit", "tracking-n1-7.mcap", "tracking-n2-8.mcap", "poles", "bode"]
    names = list(ORDERS)
    bars = figs["fit"].axes[0].patches
    assert len(bars) == 3 * len(names)
    assert [b.get_height() for b in bars[:3]] == pytest.approx(list(result.model("order6").result.fit_percent))
    for ax, j in zip(figs["tracking-n2-8.mcap"].axes, range(3)):
        labels = [ln.get_label() for ln in ax.get_lines()]
        assert labels[:2] == ["reference", "measured"]
        for i, n in enumerate(names):
            fit = result.model(n).by_flight["n2-8.mcap"].fit_percent[j]
            line = next(ln for ln in ax.get_lines() if ln.get_label() == f"{n}, fit {fit:.1f} %")
            assert line.get_color() == model_color(i)
    panels = [ax for ax in figs["poles"].axes if ax.get_visible()]
    assert [ax.get_title().split(" (")[0] for ax in panels] == names
    gains = figs["bode"].axes[:3]
    for ax in gains:
        assert [ln.get_label() for ln in ax.get_lines()][:3] == names
