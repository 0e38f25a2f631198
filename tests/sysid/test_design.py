"""``sysid design``: identification flights inside a lab's geofence (issue 23 item 8)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sysid.certification.geofence import load_geofence, parse_geofence
from sysid.cli import main
import sysid
from sysid.experiment import DesignOptions, design, multisine, persistent_excitation_order
from sysid.errors import InputError

ROOT = Path(__file__).resolve().parents[2]
ROOM = {"wall": [{"name": "north", "c": [-1.0, 0.0, 0.0], "d": 2.0}, {"name": "south", "c": [1.0, 0.0, 0.0], "d": 2.0},
                 {"name": "east", "c": [0.0, -1.0, 0.0], "d": 2.0}, {"name": "west", "c": [0.0, 1.0, 0.0], "d": 2.0},
                 {"name": "floor", "c": [0.0, 0.0, -1.0], "d": 0.0}, {"name": "ceiling", "c": [0.0, 0.0, 1.0], "d": 2.5}],
        "cylinder": [{"name": "pillar", "center": [1.0, 1.0], "radius": 0.2}],
        "start": [0.0, 0.0, -1.2]}


@pytest.fixture(scope="module")
def room():
    return parse_geofence(ROOM, toml_layout=True)  # a 4 m x 4 m room with a pillar


def test_every_setpoint_keeps_the_margin_inside_the_room(room):
    out = design(room, DesignOptions(amplitude=0.5, margin=0.4))
    assert set(f["signal"] for f in out["design"]["flights"]) == {"multisine", "prbs", "steps"}
    for name, arr in out["flights"].items():
        p = arr[:, 1:4]
        assert np.all(np.abs(p[:, :2]) <= 2.0 - 0.4 + 1e-9) and np.all((p[:, 2] <= -0.4) & (p[:, 2] >= -2.1))
        assert np.all(np.hypot(p[:, 0] - 1.0, p[:, 1] - 1.0) - 0.2 >= 0.4 - 1e-9)
        np.testing.assert_allclose(p[0], ROOM["start"]) and np.testing.assert_allclose(p[-1], ROOM["start"])
        assert np.all(np.diff(arr[:, 0]) > 0)


def test_the_multisine_feed_forward_is_its_derivative_and_each_axis_has_its_own_frequencies():
    t = np.arange(0, 30, 0.01)
    x, dx = multisine(t, 30.0, 1.0, 0.3, 0)
    y, _ = multisine(t, 30.0, 1.0, 0.3, 1)
    assert np.abs(x).max() == pytest.approx(0.3)
    np.testing.assert_allclose(np.gradient(x, t)[5:-5], dx[5:-5], atol=2e-3)
    X, Y = np.abs(np.fft.rfft(x)), np.abs(np.fft.rfft(y))
    assert not np.any((X > 0.1 * X.max()) & (Y > 0.1 * Y.max()))  # disjoint lines


def test_persistent_excitation_order():
    rng = np.random.default_rng(0)
    assert persistent_excitation_order(np.zeros(500)) == 0
    assert persistent_excitation_order(np.ones(500)) == 1
    assert persistent_excitation_order(np.sin(0.3 * np.arange(500))) == 2  # one sine: order 2
    assert persistent_excitation_order(rng.standard_normal(500), max_order=30) == 30  # white noise: any order


def test_an_amplitude_that_does_not_fit_is_refused_with_one_that_does(room):
    with pytest.raises(InputError, match="amplitude.*at most"):
        design(room, DesignOptions(amplitude=1.5, margin=0.4))
    with pytest.raises(InputError, match="center"):
        design(room, DesignOptions(center=(1.0, 1.1, -1.2)))  # beside the pillar


def test_cli_writes_csvs_and_design_json(tmp_path, capsys):
    out = tmp_path / "flights"
    assert main(["design", "--geofence", str(ROOT / "pipelines/geofences/l-room.toml"), "--out", str(out),
                 "--signals", "multisine,steps", "--frame", "enu"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 3 and "persistently exciting order" in lines[0]
    doc = json.loads((out / "design.json").read_text())
    assert doc["frame"] == "enu" and doc["columns"] == ["t", "x", "y", "z", "vx", "vy", "vz"]
    data = np.loadtxt(out / "design-01-multisine.csv", delimiter=",", skiprows=1)
    assert data.shape[1] == 7 and np.allclose(data[0, 1:4], [0.0, 0.0, 1.0])  # start (0, 0, -1) ned = z up 1 m
    assert all(f["persistently_exciting_order"]["x"] >= 6 for f in doc["flights"])
    assert main(["design", "--geofence", str(ROOT / "pipelines/geofences/l-room.toml"), "--out", str(out),
                 "--amplitude", "9"]) == 2  # refused; the earlier output untouched
    assert (out / "design-02-steps.csv").exists()


def test_the_python_front_door_has_the_same_name_and_options(room, tmp_path):
    flights = sysid.design(room, signals="steps", amplitude=0.2)
    assert list(flights["flights"]) == ["design-01-steps"]
    sysid.design(ROOT / "pipelines/geofences/l-room.toml", tmp_path / "d", signals=("prbs",))
    assert (tmp_path / "d" / "design-01-prbs.csv").exists()
