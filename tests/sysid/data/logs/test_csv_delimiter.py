"""Plain CSV with other separators (issue 25 item 4): semicolon, tab and whitespace-separated text read
through the CSV reader, the separator sniffed from the header line or given with ``delimiter``."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sysid.cli import main
from sysid.data import writers
from sysid.data.ingest import ingest
from sysid.data.logs import csvlog, reader
from sysid.errors import LogFormatError, ParameterError
from helpers import flights as _flights

SEPARATORS = {"semicolon": ";", "tab": "\t", "whitespace": " "}


@pytest.fixture
def comma(rng, tmp_path):
    path = tmp_path / "flight.csv"
    writers.write("csv", _flights.make_flight(rng, n=1200), path)  # 10 s: long enough to ingest
    return path


def _rewrite(comma, tmp_path, sep):
    """The same table with another separator (a blank cell written ``nan`` between spaces)."""
    table = pd.read_csv(comma, dtype=str, keep_default_na=False)
    path = tmp_path / "other.txt"
    (table.replace("", "nan") if sep == " " else table).to_csv(path, sep=sep, index=False)
    return path


@pytest.mark.parametrize("name", list(SEPARATORS))
def test_the_separator_is_sniffed_and_the_log_reads_as_with_commas(comma, tmp_path, name):
    path = _rewrite(comma, tmp_path, SEPARATORS[name])
    assert csvlog.separator(path) == reader.DELIMITERS[name]
    a, b = csvlog.read(comma), csvlog.read(path)
    np.testing.assert_array_equal(b.pose.t_ns, a.pose.t_ns)
    np.testing.assert_array_equal(b.pose.position, a.pose.position)
    np.testing.assert_array_equal(b.reference.position, a.reference.position)
    assert csvlog.read(path, delimiter=name).pose.position.shape == a.pose.position.shape
    assert csvlog.read(path, delimiter="auto").pose.t_ns.size == a.pose.t_ns.size


def test_a_delimiter_given_is_the_one_used(comma, tmp_path):
    path = _rewrite(comma, tmp_path, ";")
    with pytest.raises(LogFormatError, match=r"missing column\(s\) t, px, py, pz"):
        csvlog.read(path, delimiter="comma")  # one column, named by the whole header line
    with pytest.raises(ParameterError, match="delimiter"):
        reader.ReaderOptions(delimiter="pipe").validated()


def test_sysid_ingest_lists_and_reads_a_whitespace_table(comma, tmp_path, capsys):
    path = _rewrite(comma, tmp_path, " ")
    assert main(["ingest", "--list", str(path), "--format", "csv"]) == 0
    out = capsys.readouterr().out
    assert "  delimiter: whitespace (sniffed from the header line; --delimiter to override)\n" in out
    assert main(["ingest", "--list", str(path), "--format", "csv", "--delimiter", "whitespace"]) == 0
    assert "  delimiter: whitespace\n" in capsys.readouterr().out
    assert "delimiter:" not in (main(["ingest", "--list", str(comma)]), capsys.readouterr().out)[1]
    a = ingest([comma])[0]
    b = ingest([path], format="csv", delimiter="whitespace")[0]
    np.testing.assert_array_equal(b.position, a.position)
    assert b.metadata["reader_options"] == {"delimiter": "whitespace"}


def test_delimiter_does_not_apply_to_other_formats(comma, tmp_path, capsys):
    log = tmp_path / "f.mcap"
    writers.write("mcap", _flights.make_flight(np.random.default_rng(1)), log)
    assert main(["ingest", str(log), "--delimiter", "tab", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"sysid ingest: error: --delimiter: does not apply to mcap logs ({log})"]
