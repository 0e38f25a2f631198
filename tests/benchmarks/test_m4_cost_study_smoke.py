"""The Cortex-M4F cost study runs end to end on one short flight (double and float under QEMU) and
reports consistent figures; an unknown flight is refused in one line.

Needs arm-none-eabi-gcc and qemu-system-arm: skipped without them unless CI is set."""

from __future__ import annotations

import json
import os

import pytest

from benchmarks import m4_cost_study
from tests.helpers import erg_m4

REASON = erg_m4.missing()
if REASON and not os.environ.get("CI"):
    pytest.skip(REASON, allow_module_level=True)


def test_m4_cost_study_smoke(tmp_path, capsys):
    out = tmp_path / "m4.json"
    assert m4_cost_study.main(["--steps", "40", "--flights", "1 wall", "--profile-steps", "5", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["budgets_cycles"] == {"100 Hz": 1.68e6, "500 Hz": 3.36e5}
    rows = {r["real"]: r for r in report["rows"]}
    assert set(rows) == {"double", "float"}
    for r in rows.values():
        i = r["instructions_per_step"]
        assert r["steps"] == 40 and r["constraints"] == 1 and 0 < i["median"] <= i["max"]
        assert r["cycles_per_step"]["max"] == i["max"] * report["cpi"]
        assert r["fits"] == {"100 Hz": True, "500 Hz": True}  # one wall: a few % of either budget
        st = r["stack_bytes"]
        assert 0 < st["painted_operations"] and 0 < st["painted_init"] < st["static"]["erg_init_full"] + 512
        assert st["static_chain_erg_step"][0] == "erg_step" and r["init_instructions"] > i["max"]
    assert rows["float"]["instructions_per_step"]["mean"] < rows["double"]["instructions_per_step"]["mean"] / 2
    for r in rows.values():  # the profile of 5 steps: erg_step's own code among the functions, shares add up
        prof = r["profile"]
        names = [f["function"] for f in prof["functions"]]
        assert prof["steps"] == 5 and "erg_step" in names and sum(f["share"] for f in prof["functions"]) <= 1.0 + 1e-12
        # the calls as SysTick timed them (+-40 each), and the harness's reading and writing of each
        # operation's record (~320-350 instructions; measured on this flight): a block lost or counted
        # twice by the log's reading shows here
        excess = prof["instructions"] - prof["timed_instructions"]
        assert prof["operations"] == 6 and 0 < excess < 500 * prof["operations"]
    assert "__muldf3" in [f["function"] for f in rows["double"]["profile"]["functions"]]  # double is libgcc's
    assert f"wrote {out}" in capsys.readouterr().out


def test_an_unknown_flight_is_refused_in_one_line(tmp_path, capsys):
    assert m4_cost_study.main(["--flights", "2 walls", "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown flight '2 walls'" in err[0]
    assert not (tmp_path / "x.json").exists()


def test_too_few_steps_are_refused_in_one_line(tmp_path, capsys):
    assert m4_cost_study.main(["--steps", "3", "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--steps 3" in err[0]
    assert not (tmp_path / "x.json").exists()
