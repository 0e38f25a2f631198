"""What the tests of the log formats share: a short identification flight, the one-line refusal
check of the command line, the ``--list`` table read back, and ingest beside the MCAP of the same flight."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from sysid.cli import main
from sysid.data import writers
from sysid.data.dataset import Dataset
from sysid.data.ingest import ingest


def short_step_flight():
    """A short identification flight of the simulator: take-off, one step per axis, landing."""
    from helpers.flights import shared_flight

    return shared_flight("paper-steps", 7, amplitudes=(0.5,), holds=(3.0,), takeoff_hold=4.0, landing_hold=4.0,
                         dropout_probability=0.01, dropout_mean_gap=3.0)


def one_line_exit_2(argv, capsys, out_dir=None) -> str:
    """Run the command line; assert exit 2 with one line on stderr, no traceback, no ``out_dir``; the line."""
    code = main([str(a) for a in argv])
    _, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    if out_dir is not None:
        assert not Path(out_dir).exists()
    return lines[0]


def listed(path, capsys) -> tuple[dict[str, dict[str, str]], str]:
    """``sysid ingest --list PATH``: its rows by name (column -> cell) and the whole output."""
    assert main(["ingest", "--list", str(path)]) == 0
    out = capsys.readouterr().out
    header, *lines = out.splitlines()[1:]
    names = re.split(r"\s{2,}", header.strip())
    cells = [re.split(r"\s{2,}", line.strip()) for line in lines]
    return {c[0]: dict(zip(names, c)) for c in cells if len(c) == len(names)}, out


def ingested_beside_mcap(tmp_path, fmt: str, flight, name: str, capsys, *, dt_rtol: float = 1e-6
                         ) -> tuple[Dataset, Dataset]:
    """``flight`` written as ``fmt`` (file ``name``) and ingested by the command line, and the dataset of
    the same flight's MCAP (ENU, converted by its own reader): the ground truth to compare with; their
    grid periods agree to ``dt_rtol``."""
    path, mcap = tmp_path / name, tmp_path / "flight.mcap"
    writers.write(fmt, flight, path)
    writers.write("mcap", flight, mcap)
    assert main(["ingest", str(path), "--out", str(tmp_path / "ds")]) == 0
    assert "segments: seg0[" in capsys.readouterr().out
    ds, ref = Dataset.load(tmp_path / "ds"), ingest([mcap])[0]
    assert ds.metadata["format"] == fmt
    assert abs(ds.t.size - ref.t.size) <= 2 and np.isclose(ds.dt, ref.dt, rtol=dt_rtol, atol=0)
    assert len(ds.segments) == len(ref.segments)
    assert {s["axis"] for s in ds.metadata["segmentation"]["steps"]} == {"x", "y", "z"}
    return ds, ref
