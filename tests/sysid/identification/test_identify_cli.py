"""The identify stage and `sysid identify`: split, provenance, model.json, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers.n4sid_data import DT, ff_dataset, ff_segments, simulate, step_program
from helpers.paper import PAPER_A, PAPER_B, PAPER_C

from sysid.cli import main
from sysid.data.dataset import Dataset, Segment
from sysid.errors import DatasetError
from sysid.identification.identify import identify
from sysid.identification.model import load_model


def flight(A, B, C, rng, *, n_segments=2, seconds=30.0, sha="0", constant_axis=None):
    us, ys, segs, k = [], [], [], 0
    for j in range(n_segments):
        n = int(seconds / DT)
        axes = tuple(a for a in range(3) if a != constant_axis)
        u = step_program(rng, n, axes=axes)
        us.append(u)
        ys.append(simulate(A, B, C, u, rng=rng))
        segs.append(Segment(f"seg{j}", k, k + n, tuple("xyz"[a] for a in axes)))
        k += n
    u, y = np.vstack(us), np.vstack(ys)
    return Dataset(
        dt=DT, t=np.arange(k) * DT, position=y, quaternion=np.tile([0, 0, 0, 1.0], (k, 1)), reference=u,
        velocity=np.zeros((k, 3)), valid=np.ones(k, bool), interpolated=np.zeros(k, bool),
        outlier=np.zeros(k, bool), segments=tuple(segs),
        metadata={"sha256": sha * 64, "source": f"flight-{sha}.mcap"},
    )


@pytest.fixture(scope="module")
def flights():
    rng = np.random.default_rng(99)
    return [flight(PAPER_A, PAPER_B, PAPER_C, rng, sha=s) for s in "abc"]


def test_identify_records_split_and_provenance(flights):
    m = identify(flights, order=6)
    prov = m.provenance
    assert [d["id"] for d in prov["datasets"]] == ["a" * 12, "b" * 12, "c" * 12]
    assert prov["split"]["validation"] == ["cccccccccccc:seg0", "cccccccccccc:seg1"]
    assert "aaaaaaaaaaaa:seg1" in prov["split"]["training"]
    assert not set(prov["split"]["training"]) & set(prov["split"]["validation"])
    assert prov["parameters"]["order"] == 6 and prov["version"]
    assert all(v > 98 for v in m.decisions["holdout_fit"].values())


def test_identify_rejects_misspelt_option(flights):
    with pytest.raises(TypeError, match="ordr"):
        identify(flights, ordr=2)


def test_identify_single_segment_cannot_hold_out(flights):
    one = flights[0]
    single = Dataset(**{**one.__dict__, "segments": one.segments[:1]})
    with pytest.raises(DatasetError, match="held out"):
        identify([single])
    m = identify([single], holdout="none", order=6)
    assert m.provenance["split"]["validation"] == []


def test_cli_writes_model_json(flights, tmp_path, capsys):
    paths = [str(ds.save(tmp_path / f"ds{j}")) for j, ds in enumerate(flights)]
    out = tmp_path / "model"
    code = main(["identify", *paths, "--out", str(out), "--order", "6", "--structure", "decoupled"])
    assert code == 0
    raw = json.loads((out / "model.json").read_text())
    for key in ("dt", "discrete", "continuous", "order", "structure", "inputs", "outputs", "K", "noise_cov",
                "u0", "y0", "state_basis", "singular_values", "decisions", "provenance"):
        assert key in raw
    assert raw["order"] == 6 and raw["structure"] == "decoupled" and raw["inputs"] == ["ref_x", "ref_y", "ref_z"]
    assert raw["provenance"]["datasets"][0]["path"] == paths[0]
    m = load_model(out / "model.json")
    eig = np.linalg.eigvals(m.continuous.A)
    assert np.all(eig.real < 0)
    assert "held-out fit" in capsys.readouterr().out
    code = main(["identify", *paths, "--out", str(out), "--structure", "full", "--weight", "cva",
                 "--dc-gain-identity"])
    assert code == 0
    m = load_model(out / "model.json")
    np.testing.assert_allclose(m.dc_gain(), np.eye(3), atol=1e-8)
    assert m.structure == "full"


def test_cli_bad_input_exit_2_one_line_no_partial_output(flights, tmp_path, capsys):
    out = tmp_path / "model"
    assert main(["identify", str(tmp_path / "missing"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing" in err[0] and "dataset" in err[0]
    flat = flight(PAPER_A, PAPER_B, PAPER_C, np.random.default_rng(1), sha="d", constant_axis=1)
    paths = [str(flat.save(tmp_path / "flat")), str(flights[1].save(tmp_path / "ok"))]
    # only the flat flight trains: its y reference never moves
    assert main(["identify", *paths, "--out", str(out), "--order", "6"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "axis y" in err[0] and "dddddddddddd:seg0" in err[0]
    assert not out.exists() or not any(out.iterdir())
    assert main(["identify", paths[0], "--out", str(out), "--order", "zero"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sysid identify: error: --order: must be a positive integer")


def test_nonlinear_simulator_flights_end_to_end(tmp_path, capsys):
    """simulate -> ingest -> identify on the nonlinear quadrotor: no truth, so held-out fit and stable poles.

    The flights are the simulator's random steps, 6 per flight instead of the command's 12 (the
    simulation was 90 % of this test's time; held-out fit 99.1-99.6 % either way), written as
    ``sysid simulate`` writes them (tests/sysid/sim/test_simulate_cli.py: the command's bytes are
    the writer's of the same simulation); ingest and identify run as commands."""
    import shutil

    from helpers.build_cache import cached_build

    from sysid.data import writers
    from sysid.sim.scenarios import simulate_scenario

    def flights(root):  # simulated once per distinct code (helpers.build_cache), copied here
        for seed in (1, 2, 3):
            writers.write("mcap", simulate_scenario("random-steps", seed=seed, n_steps=6), root / f"f{seed}.mcap")

    cached = cached_build("identify-cli-random-steps", [], flights)
    paths = []
    for seed in (1, 2, 3):
        log = tmp_path / f"f{seed}.mcap"
        shutil.copyfile(cached / log.name, log)
        assert main(["ingest", str(log), "--out", str(tmp_path / f"ds{seed}")]) == 0
        paths.append(str(tmp_path / f"ds{seed}"))
    out = tmp_path / "model"
    assert main(["identify", *paths, "--out", str(out)]) == 0
    m = load_model(out / "model.json")
    fit = m.decisions["holdout_fit"]
    assert min(fit.values()) >= 98.0, fit
    eig = np.linalg.eigvals(m.continuous.A)
    assert np.all(eig.real < 0)
    # the dominant (slowest) pair of every axis is a damped oscillation near 1 rad/s
    slow = eig[np.abs(eig) < 3]
    assert slow.size == 6 and np.all(np.abs(slow.imag) > 0.5)
    capsys.readouterr()


# -- reference channels, delay, dataset directories, the order convention -----------------


@pytest.fixture(scope="module")
def ff_sets():
    segs = ff_segments(np.random.default_rng(31), n_segments=3, seconds=20.0)
    return [ff_dataset(s, sha) for s, sha in zip(segs, "def")]


def test_identify_with_velocity_inputs_names_them(ff_sets):
    m = identify(ff_sets, order=6, inputs=("velocity", "position"))
    assert m.inputs == ("ref_x", "ref_y", "ref_z", "ref_vx", "ref_vy", "ref_vz")
    assert m.provenance["parameters"]["inputs"] == ["position", "velocity"]
    assert all(v > 99 for v in m.decisions["holdout_fit"].values())
    assert m.input_kinds() == ("position", "velocity")


def test_missing_reference_channel_is_one_line_naming_the_flag(ff_sets, tmp_path, capsys):
    import dataclasses

    from sysid.identification.identify import MissingInputError

    bare = dataclasses.replace(ff_sets[0], reference_velocity=None)
    with pytest.raises(MissingInputError, match="holds no reference velocity"):
        identify([bare, ff_sets[1]], order=6, inputs=("position", "velocity"))
    paths = [str(bare.save(tmp_path / "bare")), str(ff_sets[1].save(tmp_path / "ok"))]
    out = tmp_path / "m"
    assert main(["identify", *paths, "--out", str(out), "--order", "6", "--inputs", "position,velocity"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "(--inputs position,velocity needs a log that records it)" in err[0] and "bare" in err[0]
    assert not out.exists()


def test_cli_directory_of_datasets_means_all_of_them_in_order(ff_sets, tmp_path, capsys):
    root = tmp_path / "ingested"
    for name, ds in zip(("c", "a", "b"), ff_sets):
        ds.save(root / name)
    out = tmp_path / "model"
    assert main(["identify", str(root), "--out", str(out), "--order", "x=2,y=2,z=2",
                 "--inputs", "position,velocity", "--delay", "0", "-q"]) == 0
    raw = json.loads((out / "model.json").read_text())
    assert [d["path"] for d in raw["provenance"]["datasets"]] == [str(root / n) for n in "abc"]
    assert raw["order"] == 6 and raw["inputs"][3:] == ["ref_vx", "ref_vy", "ref_vz"]
    assert "inputs ref_x" in capsys.readouterr().out
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["identify", str(empty), "--out", str(tmp_path / "m2")]) == 2
    assert "holds no datasets" in capsys.readouterr().err


def test_cli_order_is_the_whole_state_dimension(flights, tmp_path, capsys):
    paths = [str(ds.save(tmp_path / f"ds{j}")) for j, ds in enumerate(flights)]
    assert main(["identify", *paths, "--out", str(tmp_path / "m"), "--order", "7"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--order x=3,y=2,z=2" in err[0] and "split evenly" in err[0]
    for flag, value, problem in (("--order", "x=2,y=2", "per-axis order needs exactly the axes ['x', 'y', 'z']"),
                                 ("--order", "x=2,w=2", "order per axis is written x=..,y=..,z=.."),
                                 ("--delay", "-1", "must be 'auto' or an integer >= 0")):
        assert main(["identify", *paths, "--out", str(tmp_path / "m"), flag, value]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"sysid identify: error: {flag}: {problem}"), err
