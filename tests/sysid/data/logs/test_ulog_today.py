"""PX4 as it is today (issue 25 item 5): hints that work on current logs, and a warning for a coarse pose.

Current PX4 keeps only ``lat, lon, alt`` in ``position_setpoint_triplet``: the old hint
``ref_topic=position_setpoint_triplet ref_field=current`` then fails, so it is offered only
where the log's triplet has a local ``x, y, z``.  The real log is foxglove's ulog2mcap
fixture (``../shared/real-logs/``, see its SOURCES.md), logged with PX4's default profile:
``vehicle_local_position`` at 10 Hz.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from helpers.mcap_flight import make_flight

from sysid.errors import LogFormatError, render
from sysid.data.logs import ulog
from sysid.data import writers

REAL = Path(__file__).resolve().parents[4] / ".." / "shared" / "real-logs"
FOXGLOVE = REAL / "foxglove_test_ulog.ulg"
PYULOG_SAMPLE = REAL / "pyulog_sample_log_small.ulg"


def test_a_triplet_of_lat_lon_alt_is_not_offered_as_the_reference():
    with pytest.raises(LogFormatError) as err:
        ulog.read(FOXGLOVE)
    msg = str(err.value)
    assert "ref_field=current" not in msg
    assert "this log's position_setpoint_triplet holds only lat, lon, alt, a global position" in msg
    assert "current PX4 logs trajectory_setpoint" in msg


def test_a_triplet_with_a_local_position_in_one_message_is_not_offered():
    """pyulog's sample logs its triplet once: offered, the hint led to a second refusal (1 setpoint, 2 needed)."""
    with pytest.raises(LogFormatError) as err:
        ulog.read(PYULOG_SAMPLE)
    msg = str(err.value)
    assert "ref_field=current" not in msg
    assert ("(this log's position_setpoint_triplet has a local x, y, z in 1 message(s), too few for a reference: at "
            "least 2 are needed)") in msg


def test_supply_hint_follows_the_fields():
    local = ("current.x", "current.y", "current.z")
    assert "ref_field=current" in render(ulog.supply_hint(local))
    assert "(here ref_topic=position_setpoint_triplet ref_field=current)" in render(ulog.supply_hint(local, 40))
    assert "ref_field=current" not in render(ulog.supply_hint(local, 1))
    assert "ref_field=current" not in render(ulog.supply_hint(("current.lat", "current.lon", "current.alt")))
    assert "ref_field=current" not in render(ulog.supply_hint(None))


def _decimated(flight, k):
    n = flight.t_ns.size
    return dataclasses.replace(flight, **{
        f.name: getattr(flight, f.name)[::k] for f in dataclasses.fields(flight)
        if isinstance(getattr(flight, f.name), np.ndarray) and getattr(flight, f.name).shape[:1] == (n,)
    })


def test_a_10_hz_pose_is_warned_as_coarse_and_a_fast_one_is_not(tmp_path):
    flight = make_flight(seed=3)
    rate = (flight.t_ns.size - 1) * 1e9 / (flight.t_ns[-1] - flight.t_ns[0])
    slow = _decimated(flight, int(round(rate / 10.0)))
    writers.write("ulog", flight, tmp_path / "fast.ulg")
    writers.write("ulog", slow, tmp_path / "slow.ulg")
    assert not [w for w in ulog.read(tmp_path / "fast.ulg").warnings if "coarse" in w]
    (line,) = [w for w in ulog.read(tmp_path / "slow.ulg").warnings if "coarse" in w]
    assert line.startswith("pose topic 'vehicle_local_position' is logged at 10.0 Hz, coarse for identification")
