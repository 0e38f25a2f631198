"""Frames end to end (issue 18 item 1): flights logged in ENU (the project's ROS 2 MCAP writer) and a
room described in ENU (``frame = "enu"`` in the geofence file) give a bundle whose ``frame`` names
both sources with their rotation and whose walls are where the lab put them; flight code that feeds
its ENU estimates through ``erg.frames.to_bundle`` never crosses the lab's wall on the simulator."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import erg
from erg import frames
from sysid.cli import main
from sysid.sim import simulate
from sysid.sim.programs import hover

DATA = Path(__file__).resolve().parents[3] / "data"
HOLD_S = 12.0
"""The governed flight's length [s]: it reaches the wall's admissible side (1 - delta east, within
5 cm) after 4.8 s and holds there for the rest."""
NAIVE_S = 8.0
"""The naive flight's length [s]: it is through the east wall 3.6 s after the start."""

ENU_ROOM = """
# the lab's room, in the lab's ROS (ENU) axes: x east, y north, z up
frame = "enu"
start = [0.0, 0.0, 1.2]
altitude = [0.0, 2.5]
[[wall]]
name = "east"          # the east wall, 1 m east of the origin: e <= 1
c = [-1.0, 0.0, 0.0]
d = 1.0
[[wall]]
name = "north"         # n <= 2
c = [0.0, -1.0, 0.0]
d = 2.0
[[cylinder]]
name = "pillar"        # at 0.5 m west, 1.2 m north (ENU floor coordinates)
center = [-0.5, 1.2]
radius = 0.15
"""


@pytest.fixture(scope="module")
def enu_bundle(tmp_path_factory):
    """The room's bundle from two ENU logs: the shipped data/flight-01.mcap (paper steps) and
    data/flight-04.mcap (random steps), which the project's ROS 2 MCAP writer wrote with poses in ENU
    (its default frame, REP-103; tests/sysid/data/test_sample_data.py checks they are what it writes),
    so no flight is simulated here; identify holds the last flight out, as the demo does."""
    d = tmp_path_factory.mktemp("enu")
    datasets = []
    for name in ("flight-01", "flight-04"):
        out = d / name
        assert main(["ingest", str(DATA / f"{name}.mcap"), "--out", str(out)]) == 0
        datasets.append(out)
    assert main(["identify", *map(str, datasets), "--order", "6", "--out", str(d / "model")]) == 0
    (d / "room.toml").write_text(ENU_ROOM)
    assert main(["synthesize", str(d / "model" / "model.json"), "--geofence", str(d / "room.toml"),
                 "--out", str(d / "synth")]) == 0
    assert main(["bundle", "--model", str(d / "model" / "model.json"), "--certificates", str(d / "synth"),
                 "--out", str(d / "bundle.json")]) == 0
    return d


def test_the_bundle_states_its_frame_and_every_source_frame(enu_bundle):
    b = erg.load_bundle(enu_bundle / "bundle.json")
    assert b.frame["name"] == "ned" and b.frame["axes"] == {"x": "north", "y": "east", "z": "down"}
    assert b.frame["recorded"] and b.frame["unrecorded_datasets"] == []
    (enu,) = b.frame["sources"]  # the datasets and the room were all ENU
    assert enu["frame"] == "enu" and enu["geofence"] and len(enu["datasets"]) == 2
    assert np.array_equal(enu["matrix"], frames.rotation("enu"))
    certs = json.loads((enu_bundle / "synth" / "certificates.json").read_text())
    rec = certs["geofence"]["frame"]  # the certificates record the declared frame and the room as written
    assert rec["declared"] == "enu" and rec["as_written"]["wall"][0]["c"] == [-1.0, 0.0, 0.0]
    walls = {w.name: w for w in b.walls}
    # east wall: e <= 1 in ENU is y <= 1 in the bundle's NED frame (x north, y east)
    assert np.allclose(walls["east"].c, [0.0, -1.0, 0.0]) and walls["east"].d == 1.0
    assert np.allclose(walls["north"].c, [-1.0, 0.0, 0.0]) and walls["north"].d == 2.0
    assert np.allclose(b.cylinders[0].center, [1.2, -0.5])  # (north, east)
    header_frame = b.raw["frame"]
    assert header_frame["paper_frame"] is True


def test_a_governed_enu_flight_never_crosses_the_labs_wall(enu_bundle):
    b = erg.load_bundle(enu_bundle / "bundle.json")
    gov = erg.Governor(b)
    kf = erg.VelocityKF.from_bundle(b)
    request_enu = np.array([1.6, 1.2, 1.2])  # beyond the east wall, behind the pillar's line
    state = {"t": None}
    seen_enu = []

    def flight_code(t, p_meas, q_meas, p_des):
        # what a ROS 2 node sees: its pose in ENU (the simulator works in NED)
        p_enu = frames.position_from_bundle("enu", p_meas)
        seen_enu.append(p_enu)
        p = frames.to_bundle("enu", p_enu, bundle=b)
        if state["t"] is None:
            kf.reset(p)
            dt = 1.0 / b.estimator["rate_hz"]
        else:
            dt = t - state["t"]
        state["t"] = t
        p_hat, v_hat = kf.step(p, dt)
        x = frames.to_bundle("enu", frames.from_bundle("enu", p_hat), frames.from_bundle("enu", v_hat), bundle=b)
        return gov.step(x, frames.to_bundle("enu", request_enu, bundle=b), dt)

    x0 = np.r_[frames.to_bundle("enu", [0.0, 0.0, 1.2]), np.zeros(3)]
    flight = simulate(hover(altitude=1.2, duration=HOLD_S), seed=4, x0=x0, governor=flight_code)
    truth_enu = frames.position_from_bundle("enu", flight.truth_position)
    assert truth_enu[:, 0].max() < 1.0  # never east of the lab's east wall
    assert truth_enu[:, 1].max() < 2.0
    assert truth_enu[:, 0].max() > 0.3  # it did fly towards it (the request is beyond the wall)
    pillar = np.hypot(truth_enu[:, 0] + 0.5, truth_enu[:, 1] - 1.2)
    assert pillar.min() > 0.15
    d = gov.diagnostics
    assert d.status == "ok"
    assert truth_enu[-1, 0] == pytest.approx(1.0 - b.delta, abs=0.05)  # it waits delta before the wall


def test_the_same_flight_code_without_the_transform_crosses_the_wall(enu_bundle):
    """The defect of issue 18: ENU estimates given to the governor as they are (only z flipped) put
    x east where the bundle has x north, and the drone flies through the lab's east wall."""
    b = erg.load_bundle(enu_bundle / "bundle.json")
    gov, kf, state = erg.Governor(b), erg.VelocityKF.from_bundle(b), {"t": None}
    flip = np.array([1.0, 1.0, -1.0])
    request_enu = np.array([1.6, 1.2, 1.2])

    def naive(t, p_meas, q_meas, p_des):
        p = frames.position_from_bundle("enu", p_meas) * flip
        if state["t"] is None:
            kf.reset(p)
        dt = 1.0 / b.estimator["rate_hz"] if state["t"] is None else t - state["t"]
        state["t"] = t
        p_hat, v_hat = kf.step(p, dt)
        v = gov.step(np.r_[p_hat, v_hat], request_enu * flip, dt)
        return frames.to_bundle("enu", v * flip)  # the setpoint, published as ENU and flown

    x0 = np.r_[frames.to_bundle("enu", [0.0, 0.0, 1.2]), np.zeros(3)]
    flight = simulate(hover(altitude=1.2, duration=NAIVE_S), seed=4, x0=x0, governor=naive)
    truth_enu = frames.position_from_bundle("enu", flight.truth_position)
    assert truth_enu[:, 0].max() > 1.0  # through the east wall
