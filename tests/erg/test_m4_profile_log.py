"""The reading of QEMU's ``-d in_asm,exec,nochain`` log behind the Cortex-M4F profile
(helpers.erg_m4.executed_instructions): each execution is charged the size of the latest
translation of its pc, on a hand-written excerpt in QEMU 7.2's format whose counts are checked by
hand.  The profile of a real run is checked against the SysTick-timed calls in
tests/benchmarks/test_m4_cost_study_smoke.py."""

from __future__ import annotations

import pytest

from helpers import erg_m4

EXCERPT = b"""----------------
IN: main
0x00009440:  3901       subs     r1, #1
0x00009442:  d1fd       bne      #0x9440

Trace 0: 0x7fba7c000100 [00800408/00009440/00000110/ff020200] main
Trace 0: 0x7fba7c000100 [00800408/00009440/00000110/ff020200] main
Stopped execution of TB chain before 0x7fba7c003c80 [00009440] main
----------------
IN: erg_step
0x00001000:  b508       push     {r3, lr}
0x00001002:  f8d2 3d88  ldr.w    r3, [r2, #0xd88]
0x00001006:  f443 0370  orr      r3, r3, #0xf00000

Trace 0: 0x7fba7c000200 [00800408/00001000/00000110/ff020200] erg_step
cpu_io_recompile: rewound execution of TB to 00001002
----------------
IN: erg_step
0x00001002:  f8d2 3d88  ldr.w    r3, [r2, #0xd88]

Trace 0: 0x7fba7c000300 [00800408/00001002/00000110/ff038201] erg_step
----------------
IN: erg_step
0x00001000:  b508       push     {r3, lr}

Trace 0: 0x7fba7c000400 [00800408/00001000/00000110/ff038201] erg_step
Trace 0: 0x7fba7c000100 [00800408/00009440/00000110/ff020200] main
Trace 12: 0x7fba7c000500 [00800408/00002000/00000110/ff020200] memset
"""
"""Counts by hand: 0x9440 (2 instructions) runs 3 times: 6; 0x1000 runs once as 3 instructions,
then, translated again as 1 (after the I/O recompile), once: 4; 0x1002 once: 1; 0x2000 was never
translated in the excerpt: 0.  The ``Stopped execution`` line names a pc but is no execution."""


def test_each_execution_is_charged_its_latest_translation():
    assert erg_m4.executed_instructions(EXCERPT) == {0x9440: 6, 0x1000: 4, 0x1002: 1, 0x2000: 0}


def test_a_log_starting_at_a_translation_reads_the_same():
    text = EXCERPT.split(b"\n", 1)[1]  # no "----" line first
    assert text.startswith(b"IN:")
    assert erg_m4.executed_instructions(text) == {0x9440: 6, 0x1000: 4, 0x1002: 1, 0x2000: 0}
    assert erg_m4.executed_instructions(text.rstrip(b"\n")) == {0x9440: 6, 0x1000: 4, 0x1002: 1, 0x2000: 0}


def test_executions_before_any_translation_are_charged_nothing():
    trace = b"Trace 0: 0x7fba7c000100 [00800408/00009440/00000110/ff020200] main\n"
    assert erg_m4.executed_instructions(trace + EXCERPT) == {0x9440: 6, 0x1000: 4, 0x1002: 1, 0x2000: 0}
    assert erg_m4.executed_instructions(trace) == {0x9440: 0}
    assert erg_m4.executed_instructions(b"") == {}


def test_the_total_is_the_block_sizes_times_their_executions():
    """Many executions of the same two blocks: totals scale with the counts, one entry per pc."""
    block = b"IN: f\n" + b"".join(b"0x%08x:  bf00       nop\n" % (0x100 + 2 * i) for i in range(5)) + b"\n"
    other = b"IN: g\n0x00000200:  4770       bx       lr\n\n"
    runs = [b"Trace 0: 0x7f00 [00000000/%08x/00000000/00000000] x\n" % pc for pc in [0x100] * 1000 + [0x200] * 7]
    log = b"----------------\n" + block + other + b"".join(runs)
    assert erg_m4.executed_instructions(log) == {0x100: 5 * 1000, 0x200: 7}


@pytest.mark.parametrize("bad", [
    b"Trace 0: 0x7fba7c000100 [00800408/9440/00000110/ff020200] main\n",  # pc not 8 digits
    b"Trace 0: 0x7fba7c000100 [00800408/0000944g/00000110/ff020200] main\n",  # not hexadecimal
    b"Trace 0: 0x7fba7c000100 main\n",  # no fields
])
def test_a_malformed_execution_line_is_refused(bad):
    with pytest.raises(RuntimeError, match="QEMU log"):
        erg_m4.executed_instructions(EXCERPT + bad)


def test_an_execution_inside_a_translation_is_refused():
    """The reading assumes QEMU writes a translation's instruction lines together (one log lock)."""
    text = EXCERPT.replace(b"0x00009442:", b"Trace 0: 0x7f [00800408/00009440/0/0] main\n0x00009442:")
    with pytest.raises(RuntimeError, match="inside a translated block"):
        erg_m4.executed_instructions(text)
