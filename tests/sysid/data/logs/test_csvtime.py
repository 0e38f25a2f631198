"""CSV time columns: integer ns/us/ms/s and decimal seconds to int64 ns, exactly, with the unit detected."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sysid.errors import InputError, LogFormatError
from sysid.data.logs import csvtime

EUROC_NS = np.array([1403636579758555392, 1403636579763555584, 1403636579768555520, 1403636579773555457])
"""EuRoC MAV ground-truth stamps (ns since the epoch, 200 Hz; the last one moved off the float64 grid of
256 ns at this magnitude)."""


def _text(values):
    return np.array([str(v) for v in values])


def test_euroc_nanoseconds_kept_to_the_last_digit():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy RuntimeWarning (overflow in a float cast) may leak
        t, unit = csvtime.to_ns("gt.csv", "#timestamp", _text(EUROC_NS))
    assert unit == "ns"
    np.testing.assert_array_equal(t, EUROC_NS)
    assert t.dtype == np.int64
    assert not np.array_equal(np.round(EUROC_NS.astype(float)).astype(np.int64), EUROC_NS)  # float64 would round


@pytest.mark.parametrize("unit", ["us", "ms"])
def test_epoch_integers_in_other_units(unit):
    f = csvtime.UNITS[unit]
    values = EUROC_NS // f
    t, got = csvtime.to_ns("gt.csv", "t", _text(values))
    assert got == unit
    np.testing.assert_array_equal(t, values * f)


@pytest.mark.parametrize(("values", "unit", "factor"), [
    ([0, 5, 10, 15, 20], "ms", 1_000_000),  # 200 Hz in ms since start
    ([1000, 11000, 21000, 31000], "us", 1_000),  # 100 Hz in us since start
    ([0, 8_333_333, 16_666_667, 25_000_000], "ns", 1),  # 120 Hz in ns since start
])  # fmt: skip
def test_relative_integers_by_their_spacing(values, unit, factor):
    t, got = csvtime.to_ns("f.csv", "t", _text(values))
    assert got == unit
    np.testing.assert_array_equal(t, np.array(values) * factor)


def test_decimal_seconds_are_exact_and_given_units_win():
    text = np.array(["1700000000.123456789", "1700000000.131790123", "-0.5", "1e-3"])
    t, unit = csvtime.to_ns("f.csv", "t", text, "s")
    assert unit == "s"
    np.testing.assert_array_equal(t, [1700000000123456789, 1700000000131790123, -500_000_000, 1_000_000])
    t, unit = csvtime.to_ns("f.csv", "t", _text([0, 5, 10]), "ns")
    assert unit == "ns" and t.tolist() == [0, 5, 10]


def test_errors_name_the_file_column_and_option():
    with pytest.raises(LogFormatError) as err:
        csvtime.to_ns("f.csv", "t", _text(["0", "99999999999999999999"]))
    assert str(err.value) == "f.csv: column 't': time '99999999999999999999' (data row 2) does not fit in int64"
    with pytest.raises(LogFormatError) as err:
        csvtime.to_ns("f.csv", "t", _text([9_300_000_000, 9_300_000_001]), "s")
    assert str(err.value).endswith("beyond the int64 ns range; check time_unit")
    with pytest.raises(LogFormatError) as err:
        csvtime.to_ns("f.csv", "t", _text([0, 9_000_000_000_000_000_000]))
    assert str(err.value).endswith("pass time_unit=s|ms|us|ns")
    with pytest.raises(LogFormatError) as err:
        csvtime.to_ns("f.csv", "t", np.array(["0.1", "abc"]))
    assert str(err.value) == "f.csv: column 't' holds a non-numeric time 'abc' (data row 2)"
    with pytest.raises(InputError) as err:
        csvtime.to_ns("f.csv", "t", _text([0, 1]), "min")
    assert str(err.value) == "time_unit: unknown time unit 'min'; expected one of s, ms, us, ns"


def test_float32_setpoints_read_as_the_decimals_commanded():
    from sysid.data.logs.float32 import as_decimal

    stored = np.array([1.2, -0.35, 1e-3, np.nan, np.inf], dtype=np.float32)
    out = as_decimal(stored)
    assert out.dtype == np.float64
    assert out[:3].tolist() == [1.2, -0.35, 1e-3]  # not 1.2000000476837158
    assert np.isnan(out[3]) and out[4] == np.inf
    assert np.array_equal(out[:3].astype(np.float32), stored[:3])  # the same float32 values
