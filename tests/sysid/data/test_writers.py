"""The writers' table: one writer for every format the readers know, and a clear refusal otherwise."""

from __future__ import annotations

import pytest

from sysid.data import writers
from sysid.data.logs import registry


def test_every_format_read_has_its_writer():
    assert list(writers.WRITERS) == list(registry.FORMATS)
    for fmt in writers.WRITERS:
        assert callable(writers.module(fmt).write)


def test_an_unknown_format_is_refused_naming_the_known_ones():
    with pytest.raises(ValueError, match=r"no writer for log format 'hdf5'; expected one of mcap, mcap-json, "):
        writers.write("hdf5", None, "x.h5")


def test_the_mcap_writer_adds_metadata_records_after_its_own(tmp_path):
    """``metadata={name: {...}}`` (the fleet's vehicle record): written as strings beside the writer's
    ``sysid`` record, which it may not replace."""
    from mcap.reader import make_reader

    from helpers.flights import make_flight
    import numpy as np

    flight = make_flight(np.random.default_rng(3))
    path = tmp_path / "f.mcap"
    writers.write("mcap", flight, path, metadata={"fleet": {"vehicle": "cf-07", "flight": 2}})
    with open(path, "rb") as fh:
        records = {m.name: dict(m.metadata) for m in make_reader(fh).iter_metadata()}
    assert records["fleet"] == {"vehicle": "cf-07", "flight": "2"} and records["sysid"]["frame"] == "enu"
    with pytest.raises(ValueError, match="'sysid' is the writer's own"):
        writers.write("mcap", flight, tmp_path / "g.mcap", metadata={"sysid": {}})
    assert not (tmp_path / "g.mcap").exists()
