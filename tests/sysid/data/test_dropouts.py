"""Dropouts kept, not cut (issue 23 item 2): a mocap that loses the body for 0.1-0.3 s on fast edges.

The reference is known throughout a flight; only the measured output is missing.  Ingest keeps
such gaps inside their segment and says in one line per file what it kept; identification fits
through them (sysid.identification.missing); validation counts measured samples only.
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest

from sysid.cli import main
from sysid.data.dataset import Dataset, split_segments
from sysid.data.ingest import ingest_raw
from sysid.data.logs.types import PoseStream, RawLog, ReferenceStream
from sysid.errors import IdentificationError
from sysid.identification.identify import identify
from sysid.identification.n4sid import N4SID
from sysid.sim.scenarios import simulate_scenario
from sysid.validation.validate import validate
from sysid.data import writers

DROPOUTS = dict(edge_dropout_probability=0.03, edge_dropout_speed=0.5, edge_dropout_frames=(10, 30))
ONE_PLANNER = dict(feedforward_gain=1.0, feedforward_lag=0.0)
"""Every flight here feeds forward the exact derivative (one planner): what is compared is the
dropouts, not how well single flights of different planners tell the inputs apart."""
"""Lost for 0.1 to 0.3 s at 100 Hz, on frames faster than 0.5 m/s (the legs of a square peak at 0.94 m/s)."""
INPUTS = ("position", "velocity")
IDENTIFY = dict(inputs=INPUTS, order={"x": 3, "y": 3, "z": 2}, structure="decoupled", weight="n4sid",
                cb_zero=True, holdout="none")
"""A Crazyflie-class identification, everything trained on."""


def _raw(flight, name: str) -> RawLog:
    """The flight as a reader would return it (paper frame, arrays of its own: ingestion may work in
    them), with a digest of its own."""
    c = np.copy
    ref_v, ref_a = (None if a is None else c(a) for a in (flight.ref_velocity, flight.ref_acceleration))
    return RawLog(name, hashlib.sha256(name.encode()).hexdigest(), "csv",
                  PoseStream(c(flight.t_ns), c(flight.position), c(flight.quaternion), "pose", "csv"),
                  ReferenceStream(c(flight.ref_t_ns), c(flight.ref_position), "reference", "csv",
                                  velocity=ref_v, acceleration=ref_a), "ned")


# -- ingest ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def square():
    """A Crazyflie-class square flight (three laps, 67 s) that loses the body on its fast edges."""
    return simulate_scenario("cf-square", seed=1, **DROPOUTS, **ONE_PLANNER)


def test_a_square_flight_with_dropouts_stays_whole_and_says_so_in_one_line(square, flights):
    lost = np.isnan(square.position[:, 0])
    assert lost.mean() > 0.05  # several 0.1-0.3 s dropouts
    ds = flights["kept"]  # ingest_raw of the square flight, default options
    seg = ds.metadata["segmentation"]
    assert seg["kept_s"] >= 0.9 * seg["airborne_s"]
    inside = np.zeros(ds.t.size, bool)
    for s in ds.segments:
        inside[s.start : s.stop] = True
    assert (~ds.measured & inside).sum() > 100  # the dropouts are inside the segments, as missing outputs
    assert ds.metadata["quality"]["measured"]["n_unmeasured_in_segments"] == int((~ds.measured & inside).sum())
    lines = [w for w in ds.metadata["warnings"] if "gap_max = 0.5 s" in w]
    assert len(lines) == 1 and lines[0] == seg["summary"], ds.metadata["warnings"]
    assert lines[0].startswith("kept ") and "bridged" in lines[0]
    assert not any("dropped a segment" in w for w in ds.metadata["warnings"])
    assert any(s.measured is not None for s in ds.io_segments())


def test_the_old_gap_max_cuts_the_same_flight_into_pieces_and_says_why(flights):
    ds = flights["cut"]  # ingest_raw of the square flight with gap_max=0.05
    seg = ds.metadata["segmentation"]
    assert seg["kept_s"] < 0.5 * seg["airborne_s"] and len(seg["dropped"]) >= 5
    lines = [w for w in ds.metadata["warnings"] if "gap_max = 0.05 s" in w]
    assert len(lines) == 1, ds.metadata["warnings"]
    assert "split the flight" in lines[0] and "min_segment = 3 s dropped" in lines[0]


def test_sysid_ingest_prints_one_summary_line_per_file_naming_gap_max(square, tmp_path, capsys):
    other = simulate_scenario("cf-square", seed=2, laps=1, **DROPOUTS)
    logs = [tmp_path / "a.csv", tmp_path / "b.csv"]
    for flight, path in zip((square, other), logs):
        writers.write("csv", flight, path)
    assert main(["ingest", *map(str, logs), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err.splitlines()
    for log in logs:
        # the line is the dataset's own (stored in it), so it names the option as the dataset does
        mine = [line for line in err if line.startswith(f"sysid ingest: warning: {log}: ") and "gap_max = 0.5 s" in line]
        assert len(mine) == 1, err
        assert "kept " in mine[0] and "bridged" in mine[0]
    assert not any("dropped a segment" in line for line in err)
    back = Dataset.load(tmp_path / "out" / "a")
    assert back.metadata["quality"]["measured"]["n_unmeasured_in_segments"] > 0
    assert np.array_equal(back.measured, back.valid & ~back.interpolated)


# -- identification and validation ------------------------------------------------------------

@pytest.fixture(scope="module")
def flights(square):
    """The square flight three ways -- without dropouts, with them kept, with them cut at the old
    gap_max of 0.05 s -- and a flight none of them saw (random waypoints, tracked throughout)."""
    clean = simulate_scenario("cf-square", seed=1, edge_dropout_probability=0.0, **ONE_PLANNER)
    unseen = simulate_scenario("cf-random", seed=21, freeze_probability=0.0, edge_dropout_probability=0.0,
                               **ONE_PLANNER)
    return {
        "clean": ingest_raw(_raw(clean, "clean")),
        "kept": ingest_raw(_raw(square, "lossy")),
        "cut": ingest_raw(_raw(square, "lossy"), gap_max=0.05),
        "unseen": ingest_raw(_raw(unseen, "unseen")),
    }


@pytest.fixture(scope="module")
def models(flights):
    out = {}
    for name in ("clean", "kept", "cut"):
        try:
            out[name] = identify([flights[name]], **IDENTIFY)
        except IdentificationError as exc:  # what is left after the cut may not carry a model at all
            out[name] = exc
    return out


def _unseen_fit(model, flights):
    # the fit only: no disturbance bound w (a linear program per axis) and no predictions
    result = validate(model, [flights["unseen"]], disturbance_bound=False, predict_horizons=())
    assert result.split["evaluated_on"] == "unseen"
    return result.fit_percent


def test_identification_through_dropouts_fits_an_unseen_flight_as_without_them(flights, models):
    kept = flights["kept"].metadata["segmentation"]
    cut = flights["cut"].metadata["segmentation"]
    assert kept["kept_s"] >= 0.9 * kept["airborne_s"] and cut["kept_s"] < 0.3 * cut["airborne_s"]
    fit = {name: _unseen_fit(m, flights) for name, m in models.items() if not isinstance(m, Exception)}
    print({name: np.round(f, 1).tolist() for name, f in fit.items()}, cut["kept_s"])
    # measured on seeds 1-6 (fit on the unseen flight [%]): kept - clean per axis -1.8 .. +3.3 (N4SID
    # moves a weakly excited axis by a point or two with any small change of these data); the cut
    # keeps 7-20 s of 61 s, and its identification fails (3 seeds) or loses 5-10 points on the mean
    assert np.all(fit["kept"] >= fit["clean"] - 2.0), fit
    assert "cut" not in fit or np.mean(fit["cut"]) <= np.mean(fit["kept"]) - 4.0, fit
    dec = models["kept"].decisions["missing_outputs"]
    assert 0.1 < dec["missing_fraction"] < 0.3 and 2 <= dec["iterations"] <= 6
    assert dec["first_model"]["fitted_on"] == "complete stretches"


def test_a_flight_without_gaps_takes_the_plain_n4sid_path_bit_for_bit(flights):
    train, _ = split_segments([flights["unseen"]], "none", inputs=INPUTS)
    assert all(s.measured is None for s in train)  # a flight without gaps
    model = identify([flights["unseen"]], **IDENTIFY)
    assert "missing_outputs" not in model.decisions
    opts = {k: v for k, v in IDENTIFY.items() if k not in ("holdout", "inputs")}
    plain = N4SID(**opts).fit(train).model_
    for name in ("A", "B", "C", "D"):
        assert np.array_equal(getattr(model.discrete, name), getattr(plain.discrete, name))


def _corrupted(ds: Dataset) -> Dataset:
    """The dataset with nonsense where its position is not measured (7 m off, NaN in part)."""
    m = ds.measured[:, None]
    pos = np.where(m, ds.position, ds.position + 7.0)
    pos[np.flatnonzero(~ds.measured)[::2]] = np.nan
    return dataclasses.replace(ds, position=pos)


@pytest.fixture(scope="module")
def shorter():
    """A two-lap square (seed 3) that loses the body on 1 % of its fast frames (7 % of its samples
    missing): identified through its dropouts twice here, each time in an eighth of the three-lap
    lossy flight's CPU (the fill's windows grow with the dropouts a predictor's memory spans)."""
    flight = simulate_scenario("cf-square", seed=3, laps=2, **{**DROPOUTS, "edge_dropout_probability": 0.01},
                               **ONE_PLANNER)
    return ingest_raw(_raw(flight, "shorter"))


def test_metrics_and_the_model_ignore_the_values_of_unmeasured_samples(shorter, models):
    model = models["clean"]
    evaluated = validate(model, [shorter])
    assert evaluated.split["evaluated_on"] == "unseen"
    n_unmeasured = int((~np.concatenate([s.measured for s in evaluated.segments])).sum())
    assert n_unmeasured > 100
    assert evaluated.whiteness.n_samples == sum(s.y.shape[0] for s in evaluated.segments) - n_unmeasured
    again = validate(model, [_corrupted(shorter)])
    assert again.metrics() == evaluated.metrics()
    for a, b in zip(again.segments, evaluated.segments):
        np.testing.assert_array_equal(a.y, b.y)
    fitted = identify([shorter], **IDENTIFY)
    assert fitted.decisions["missing_outputs"]["iterations"] >= 2
    corrupted = _corrupted(shorter)
    refit = identify([dataclasses.replace(corrupted, position=np.nan_to_num(corrupted.position))], **IDENTIFY)
    np.testing.assert_array_equal(refit.discrete.A, fitted.discrete.A)
    assert refit.decisions["missing_outputs"]["history"] == fitted.decisions["missing_outputs"]["history"]
