"""The salvage policy (issue 26): what a damaged log may lose without ``salvage=True``, and what is said."""

from __future__ import annotations

import pytest

from sysid.errors import LogFormatError
from sysid.data.logs.salvage import MAX_FRACTION, Loss, verdict

T0 = 1_700_000_000_000_000_000


def _loss(count, a=2.0, b=3.5):
    return Loss("chunk at byte 4109", "fails its CRC check", count, T0 + int(a * 1e9), T0 + int(b * 1e9))


def test_no_loss_no_word():
    assert verdict("f.mcap", [], 100, T0) == []


def test_a_loss_within_the_bound_is_a_warning_saying_where_why_how_many_and_when():
    (line,) = verdict("f.mcap", [_loss(10)], 9990, T0)
    assert line == ("damaged: chunk at byte 4109 fails its CRC check, 10 message(s) from 2.000 s to 3.500 s "
                    "(log time); dropped 10 of 10000 messages (0.10 %), read the rest")


def test_a_loss_beyond_the_bound_or_of_unknown_size_is_refused_unless_salvage():
    kept = 1000
    over = int(MAX_FRACTION * kept) + 2
    for losses in ([_loss(over)], [_loss(None)], [_loss(1), _loss(None)]):
        with pytest.raises(LogFormatError) as err:
            verdict("f.mcap", losses, kept, T0)
        assert str(err.value).startswith("f.mcap: damaged: chunk at byte 4109 fails its CRC check")
        assert str(err.value).endswith("a salvage drops without salvage=True (pass it to read the rest anyway)")
        (line,) = verdict("f.mcap", losses, kept, T0, salvage=True)
        assert line.endswith("read the rest")


def test_nothing_lost_is_said_so_and_many_places_are_counted():
    (line,) = verdict("f.bag", [Loss("bytes 10 to 20", "do not hold valid records", 0)], 50, T0)
    assert line == "damaged: bytes 10 to 20 do not hold valid records, no message lost; dropped 0 of 50 messages (0.00 %), read the rest"
    (line,) = verdict("f.bag", [_loss(1, k, k + 1) for k in range(5)], 10_000, T0)
    assert "; 2 more damaged place(s); dropped 5 of 10005 messages (0.05 %, log time 0.000 s to 5.000 s)" in line
