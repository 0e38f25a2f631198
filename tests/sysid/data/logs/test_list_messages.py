"""What --list and the refusals say (issue 25 item 6), on files the project writes and on real logs.

* cflib CSVs log the OptiTrack position sent to the drone (``otX``) beside the onboard
  estimate (``stateX``): the motion capture is taken, and the notes say so.
* A topic logged in bursts (PX4's ``event``: messages microseconds apart, then seconds of
  silence) has no rate: ``--list`` shows ``bursty`` where it showed 250000.00.
* A ROS 2 bag directory whose storage file is gone is refused in the bag's words.
* A Motive export without a rigid body says what it holds instead of "only markers".
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers.flights import make_flight

from sysid.cli import main
from sysid.errors import LogFormatError
from sysid.data.logs import csvguess, csvlog, motive, rosbag2, rosmsg, ulog
from sysid.data import writers

REAL = Path(__file__).resolve().parents[4] / ".." / "shared" / "real-logs"
FOXGLOVE = REAL / "foxglove_test_ulog.ulg"
CFLIB = ["timestamp", "stateX", "stateY", "stateZ", "otX", "otY", "otZ"]


def test_cflib_mocap_columns_are_preferred_over_the_onboard_estimate():
    assert csvguess.guess(CFLIB) == {"t": "timestamp", "px": "otX", "py": "otY", "pz": "otZ"}
    assert csvguess.preferences(CFLIB) == [
        "motion capture (otX, otY, otZ) preferred over the onboard estimate (stateX, stateY, stateZ)"]
    assert csvguess.guess(["t", "stateX", "stateY", "stateZ"])["px"] == "stateX"  # the estimate alone is taken
    assert csvguess.preferences(["t", "stateX", "stateY", "stateZ"]) == []


def test_cflib_csv_list_says_which_columns_it_took(tmp_path):
    path = tmp_path / "cf.csv"
    rows = "".join(f"{10 * k},{0.1 * k},0,1,{0.1 * k + 0.01},0,1.02\n" for k in range(20))
    path.write_text(",".join(CFLIB) + "\n" + rows)
    mapping, _ = csvlog.proposed_mapping(path)
    assert (mapping["px"], mapping["py"], mapping["pz"]) == ("otX", "otY", "otZ")
    notes = csvlog.list_notes(path)
    assert "mapping: motion capture (otX, otY, otZ) preferred over the onboard estimate (stateX, stateY, stateZ)" \
        in notes


def test_a_bursty_topic_is_shown_as_bursty(capsys):
    rates = {c.name: c.rate_hz for c in ulog.list_channels(FOXGLOVE)}
    assert rosmsg.is_bursty(rates["event"]) and not rosmsg.is_bursty(rates["vehicle_local_position"])
    assert main(["ingest", "--list", str(FOXGLOVE)]) == 0
    out = capsys.readouterr().out
    (event,) = [line.split() for line in out.splitlines() if line.split()[:1] == ["event"]]
    assert event[3] == "bursty" and "250000.00" not in out
    (pose,) = [line.split() for line in out.splitlines() if line.split()[:1] == ["vehicle_local_position"]]
    assert pose[3] == "9.99"


def test_median_rate_of_regular_and_bursty_times():
    regular = np.arange(100, dtype=np.int64) * 10_000_000
    assert rosmsg.median_rate(regular) == pytest.approx(100.0) and not rosmsg.is_bursty(rosmsg.median_rate(regular))
    bursts = np.concatenate([s * 1_000_000_000 + np.arange(4) * 4_000 for s in range(6)]).astype(np.int64)
    assert rosmsg.is_bursty(rosmsg.median_rate(bursts))
    assert not rosmsg.is_bursty(float("nan"))


@pytest.mark.parametrize("storage, suffix", [("mcap", ".mcap"), ("sqlite3", ".db3")])
def test_a_ros2_bag_without_its_storage_file_says_so_in_the_bags_words(tmp_path, storage, suffix, capsys):
    path = tmp_path / "bag"
    writers.write("bag2", make_flight(np.random.default_rng(0)), path, storage=storage)
    (store,) = path.glob(f"*{suffix}")
    store.unlink()
    with pytest.raises(LogFormatError) as err:
        rosbag2.read(path)
    assert str(err.value) == (f"{path}: the bag's {suffix} file is missing: {store.name} (named by metadata.yaml's "
                              "relative_file_paths, absent from the directory)")
    assert "database" not in str(err.value)
    assert main(["ingest", "--list", str(path)]) == 2
    assert "database" not in capsys.readouterr().err


def test_a_motive_export_without_any_marker_is_not_called_markers_only(tmp_path):
    take = tmp_path / "take.csv"
    writers.write("motive-csv", make_flight(np.random.default_rng(1)), take)
    lines = take.read_text().splitlines()
    header = next(k for k, line in enumerate(lines) if line.startswith("Frame,Time (Seconds)"))
    empty = tmp_path / "empty.csv"
    empty.write_text("\n".join(lines[:2] + [",".join(line.split(",")[:2]) for line in lines[2:]]) + "\n")
    with pytest.raises(LogFormatError) as err:
        motive.list_channels(empty)
    assert str(err.value) == (f"{empty}: export holds no rigid body, no markers or any other data column "
                              "(re-export from Motive with Rigid Bodies enabled)")
    assert header > 2
    markers = tmp_path / "markers.csv"
    lines[2] = ",".join("Marker" if t == "Rigid Body" else t for t in lines[2].split(","))
    markers.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogFormatError, match="export holds no rigid body, only markers "):
        motive.read(markers)
