"""Side reference files: their time and length units must be the log's (issue 26).

A side file states no unit; :func:`sysid.data.logs.sideref.check_against_pose` judges it by the pose
it commands.  Fixtures: the project's simulated flight and its own writers.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from sysid.errors import LogFormatError
from sysid.data.logs import csvlog, sideref
from sysid.data.logs.types import ReferenceStream
from helpers.flights import shared_flight
from sysid.data import writers
from sysid.data.writers import csvlog as csvlog_writer


@pytest.fixture(scope="module")
def flight():
    return shared_flight("paper-steps", 9, amplitudes=(0.5,), holds=(3.0,), takeoff_hold=4.0, landing_hold=4.0)


def _ref(flight, t_ns=None, position=None) -> ReferenceStream:
    return ReferenceStream(flight.ref_t_ns if t_ns is None else t_ns,
                           flight.ref_position if position is None else position, "ref.csv", "csv")


def test_the_flight_s_own_reference_passes(flight):
    sideref.check_against_pose("ref.csv", "log", flight.t_ns, flight.position, _ref(flight), time_unit="ns")


def test_a_constant_reference_passes(flight):
    hover = np.tile(flight.ref_position[-1], (3, 1))
    sideref.check_against_pose("ref.csv", "log", flight.t_ns, flight.position,
                               _ref(flight, flight.ref_t_ns[:3], hover), time_unit="ns")


@pytest.mark.parametrize("factor,unit,actual", [(1000, "s", "ms"), (1e-3, "ms", "s"), (1e6, "s", "us")])
def test_times_in_another_unit_are_refused_naming_it(flight, factor, unit, actual):
    t0 = int(flight.t_ns[0])
    t = t0 + np.round((flight.ref_t_ns - t0) * factor).astype(np.int64)
    with pytest.raises(LogFormatError) as err:
        sideref.check_against_pose("ref.csv", "log", flight.t_ns, flight.position, _ref(flight, t_ns=t),
                                   time_unit=unit, origin_ns=t0)
    assert str(err.value).startswith(f"ref.csv: its time column is in {actual}, not in {unit} like that of log")


@pytest.mark.parametrize("factor,looks", [(1e-3, "metres"), (10.0, "millimetres")])
def test_values_in_another_length_unit_are_refused(flight, factor, looks):
    # read as millimetres (x 1e-3) a file in metres; read as centimetres (x 1e-2) a file in millimetres
    metres_per_unit = 1e-3 if factor < 1 else 1e-2
    with pytest.raises(LogFormatError) as err:
        sideref.check_against_pose("ref.csv", "log", flight.t_ns, flight.position,
                                   _ref(flight, position=flight.ref_position * factor), time_unit="s",
                                   length_unit="unit", metres_per_unit=metres_per_unit)
    assert str(err.value).startswith(f"ref.csv: its values are not in the length unit of log (unit) (it looks like "
                                     f"{looks}): the reference tracks the pose when multiplied by {1 / factor:g}")


def test_a_reference_off_the_log_s_clock_is_refused(flight):
    late = flight.ref_t_ns + (flight.t_ns[-1] - flight.t_ns[0]) * 2
    with pytest.raises(LogFormatError) as err:
        sideref.check_against_pose("ref.csv", "log", flight.t_ns, flight.position, _ref(flight, t_ns=late),
                                   time_unit="ns")
    assert "do not overlap those of log" in str(err.value)


def test_plain_csv_with_a_side_reference_in_ms_beside_seconds_is_refused(flight, tmp_path):
    log = tmp_path / "pose.csv"
    writers.write("csv", flight, log, reference=False)  # t: seconds since the first frame
    t0 = int(flight.t_ns[0])
    good = pd.DataFrame({"time": [csvlog_writer.format_seconds(int(t) - t0) for t in flight.ref_t_ns],
                         **{c: flight.ref_position[:, k] for k, c in enumerate(sideref.POSITION)}})
    good.to_csv(tmp_path / "ref.csv", index=False)
    assert csvlog.read(log, reference=tmp_path / "ref.csv").reference.t_ns.size == flight.ref_t_ns.size
    ms = replace_time(good, lambda s: f"{float(s) * 1000:.3f}")
    ms.to_csv(tmp_path / "ref_ms.csv", index=False)
    with pytest.raises(LogFormatError) as err:
        csvlog.read(log, reference=tmp_path / "ref_ms.csv")
    assert str(err.value).startswith(f"{tmp_path / 'ref_ms.csv'}: its time column is in ms, not in s like that of {log}")


def replace_time(table: pd.DataFrame, fn) -> pd.DataFrame:
    out = table.copy()
    out["time"] = [fn(s) for s in table["time"]]
    return out


# -- a side reference off the log's time range, in the same unit (issue 25 item 3) -----------------------------
def _side_csv(path, times, position) -> None:
    pd.DataFrame({"time": times, **{c: position[:, k] for k, c in enumerate(sideref.POSITION)}}).to_csv(path, index=False)


@pytest.fixture(scope="module")
def mcap_log(flight, tmp_path_factory):
    log = tmp_path_factory.mktemp("side") / "log.mcap"  # times: ns since the epoch
    writers.write("mcap", flight, log)
    return log


@pytest.mark.parametrize("constant", [False, True])
def test_a_reference_in_seconds_beside_a_log_in_nanoseconds_is_refused_naming_time_unit(flight, mcap_log,
                                                                                         tmp_path, constant):
    from sysid.data.ingest import read_log

    # seconds since the take's start (as a user's own script writes them) beside a bag's epoch nanoseconds
    seconds = (flight.ref_t_ns - flight.t_ns[0]) / 1e9
    times, position = ((["0.5"], np.array([[0.0, 0.0, 1.2]])) if constant
                       else ([f"{s:.6f}" for s in seconds], flight.ref_position))
    _side_csv(tmp_path / "ref.csv", times, position)
    with pytest.raises(LogFormatError) as err:
        read_log(mcap_log, reference=tmp_path / "ref.csv")
    span = "0.500 s to 0.500 s" if constant else f"-0.000 s to {seconds[-1]:.3f} s"
    t0, t1 = flight.t_ns[0] / 1e9, flight.t_ns[-1] / 1e9
    assert str(err.value) == (
        f"{tmp_path / 'ref.csv'}: its times ({span}) do not overlap those of {mcap_log} ({t0:.3f} s to {t1:.3f} s): "
        "write its time column on the log's clock, in ns like the log's times (for a CSV or TUM log, time_unit says "
        "what unit they are in)")


@pytest.mark.parametrize("constant", [False, True])
def test_a_reference_in_nanoseconds_beside_a_log_in_seconds_is_refused(flight, tmp_path, constant):
    log = tmp_path / "pose.csv"
    writers.write("csv", flight, log, reference=False)  # t: seconds since the first frame
    rel = flight.ref_t_ns - flight.t_ns[0]
    first = rel < 9_000_000_000  # the first 9 s: read as seconds, still inside the int64 ns range
    assert np.any(flight.ref_position[first] != flight.ref_position[0])  # the take-off step among them
    times, position = (rel[3:4], flight.ref_position[3:4]) if constant else (rel[first], flight.ref_position[first])
    _side_csv(tmp_path / "ref.csv", times, position)
    with pytest.raises(LogFormatError) as err:
        csvlog.read(log, reference=tmp_path / "ref.csv", time_unit="s")
    said = str(err.value)
    span = f"{rel[3]:.3f} s to {rel[3]:.3f} s" if constant else f"{rel[0]:.3f} s to {rel[first][-1]:.3f} s"  # ns read as s
    log_span = f"0.000 s to {(flight.t_ns[-1] - flight.t_ns[0]) / 1e9:.3f} s"
    if constant:  # 0.3 s in ns read as 3e8 s: long after the log
        assert f"its times ({span}) do not overlap those of {log} ({log_span})" in said
    else:  # 0..9 s read as 0..9e9 s: the take-off step lies inside the log, the unit error shows in the tracking
        assert said.startswith(f"{tmp_path / 'ref.csv'}: its time column is in ns, not in s like that of {log}")
        assert f"its times {span}, the log's {log_span}" in said
    assert said.endswith("(for a CSV or TUM log, time_unit says what unit they are in)")


def test_a_constant_reference_published_just_before_the_log_is_held_into_it(flight):
    before = np.array([flight.t_ns[0] - 200_000_000])  # 0.2 s before the first frame
    sideref.check_against_pose("ref.csv", "log", flight.t_ns, flight.position,
                               _ref(flight, before, flight.ref_position[-1:]), time_unit="ns")
