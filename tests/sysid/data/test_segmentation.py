"""Segmentation of a gridded flight (sysid.data.segmentation)."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.data.segmentation import flight_phases, runs, segment, step_events

DT = 0.01


def _flight(n=4000):
    """Ground 0-5 s, airborne 5-35 s (z = -1), ground again; steps on x at 10 s, y at 20 s."""
    t = np.arange(n) * DT
    p = np.zeros((n, 3))
    air = (t >= 5) & (t < 35)
    p[air, 2] = -1.0
    ref = np.zeros((n, 3))
    ref[(t >= 4.5) & (t < 34), 2] = -1.0
    ref[t >= 10, 0] = 0.5
    ref[t >= 20, 1] = -0.3
    return p, ref, np.ones(n, bool)


def test_runs():
    assert runs(np.array([0, 1, 1, 0, 1], bool)) == [(1, 3), (4, 5)]
    assert runs(np.zeros(3, bool)) == []
    assert runs(np.ones(3, bool)) == [(0, 3)]


def test_step_events_list_every_axis_change():
    _, ref, _ = _flight()
    ev = step_events(ref)
    assert [(e.index, e.axis, e.before, e.after) for e in ev] == [
        (450, "z", 0.0, -1.0),
        (1000, "x", 0.0, 0.5),
        (2000, "y", 0.0, -0.3),
        (3400, "z", -1.0, 0.0),
    ]


def test_ground_phase_takeoff_and_landing_are_trimmed():
    p, ref, valid = _flight()
    phases = flight_phases(p, valid, DT, altitude_min=0.1, settle_s=1.0, landing_margin_s=0.5)
    assert phases == [(500 + 100, 3500 - 50)]


def test_log_starting_airborne_is_not_trimmed_at_its_start():
    p, ref, valid = _flight()
    phases = flight_phases(p[600:], valid[600:], DT, settle_s=1.0, landing_margin_s=0.5)
    assert phases == [(0, 2900 - 50)]


def test_long_gap_splits_segments_and_axes_are_per_segment():
    p, ref, valid = _flight()
    valid[1500:1600] = False
    p[1500:1600] = np.nan
    s = segment(p, ref, valid, DT, settle_s=1.0, landing_margin_s=0.5, min_length_s=3.0)
    assert [(g.name, g.start, g.stop, g.axes) for g in s.segments] == [
        ("seg0", 600, 1500, ("x",)),
        ("seg1", 1600, 3450, ("y", "z")),  # z: the landing command, until 0.5 s before touch-down
    ]
    assert s.warnings == ()


def test_short_segments_are_dropped_listed_not_warned_one_by_one_and_names_stay_consecutive():
    p, ref, valid = _flight()
    for a, b in [(800, 810), (1000, 1010)]:  # leaves 600-800 (2 s) and 810-1000 (1.9 s)
        valid[a:b] = False
        p[a:b] = np.nan
    s = segment(p, ref, valid, DT, settle_s=1.0, landing_margin_s=0.5, min_length_s=3.0)
    assert [(g.name, g.start) for g in s.segments] == [("seg0", 1010)]
    assert s.dropped == ((600, 800), (810, 1000))
    assert not any("dropped" in w for w in s.warnings)  # ingestion sums them up in one line
    d = s.to_dict(DT)
    assert d["airborne_s"] == pytest.approx(28.5) and d["kept_s"] == pytest.approx(24.4)


def test_never_airborne_gives_no_phase():
    p, ref, valid = _flight()
    p[:, 2] = -p[:, 2]  # wrong frame: z up
    s = segment(p, ref, valid, DT)
    assert s.phases == () and s.segments == ()


@pytest.mark.parametrize("bounce_at", [2000])
def test_two_flights_in_one_log_give_two_phases(bounce_at):
    p, ref, valid = _flight()
    p[bounce_at : bounce_at + 300, 2] = 0.0  # landed for 3 s, then took off again
    phases = flight_phases(p, valid, DT, settle_s=1.0, landing_margin_s=0.5)
    assert phases == [(600, bounce_at - 50), (bounce_at + 300 + 100, 3450)]


def test_segment_without_a_step_is_kept_with_a_warning():
    p, ref, valid = _flight()
    ref[:, :2] = 0.0  # no x, y steps: only take-off and landing on z, both trimmed away
    ref[(np.arange(len(ref)) >= 3400), 2] = -1.0
    s = segment(p, ref, valid, DT, settle_s=1.0, landing_margin_s=0.5)
    assert [(g.name, g.axes) for g in s.segments] == [("seg0", ())]
    assert s.warnings == ("segment seg0 (28.50 s at t = 6.00 s) has no reference step",)


def test_a_trajectory_reference_lists_only_the_first_steps():
    from sysid.data.segmentation import MAX_LISTED_STEPS

    n = 3000
    ref = np.column_stack([np.linspace(0, 1, n), np.zeros(n), np.full(n, -1.0)])
    pos = ref.copy()
    seg = segment(pos, ref, np.ones(n, bool), 0.01, settle_s=0.0, landing_margin_s=0.0)
    d = seg.to_dict(0.01)
    assert d["n_steps"] == n - 1 == len(seg.steps)
    assert len(d["steps"]) == MAX_LISTED_STEPS and d["steps"][-1]["index"] == MAX_LISTED_STEPS
    assert seg.segments[0].axes == ("x",)
