"""Scenario top views are seen from above: north (paper x) up, east (paper y) right, with the frame
drawn (axis labels naming north and east, and the lab's own axes, a compass) (issue 29)."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
from helpers.paper import PAPER_A, PAPER_B, PAPER_C, PAPER_D

from erg.frames import bundle_frame
from sysid.closedloop.dynamic import dynamic_top_view
from sysid.closedloop.governed import run_scenario
from sysid.closedloop.plots import static_top_view
from sysid.sim.programs import paper_scenario_2
from sysid.validation.topview import lab_axis
from sysid.deploy.inprocess import PAPER_CYLINDER, PAPER_WALL, certified_bundle


@pytest.fixture(scope="module")
def flown():
    bundle = certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=[PAPER_WALL], cylinders=[PAPER_CYLINDER])
    bundle = dataclasses.replace(bundle, frame={**bundle_frame([("f5bc53baad57", "enu")]), "recorded": True})
    # Scenario 2's two requests held 2 s each: the view draws any flight alike, a 30 s one costs 8 times more
    return bundle, run_scenario(bundle, "paper-2", seed=2, program=paper_scenario_2(hold=2.0))


def lines(ax):
    return {ln.get_label(): ln for ln in ax.get_lines()}


def check_frame_drawn(ax):
    assert ax.get_xlabel().startswith("east [m] (paper y") and ax.get_ylabel().startswith("north [m] (paper x")
    arrows = {a.get_gid(): a for a in ax.texts if a.get_gid() in ("compass-north", "compass-east")}
    north, east = arrows["compass-north"], arrows["compass-east"]
    (nx, ny), (nx0, ny0) = north.xy, north.xyann
    (ex, ey), (ex0, ey0) = east.xy, east.xyann
    assert ny > ny0 and nx == nx0  # north points up
    assert ex > ex0 and ey == ey0  # east points right
    labels = {t.get_gid(): t.get_text() for t in ax.texts}
    assert labels["compass-north-label"] == "N" and labels["compass-east-label"] == "E"


def test_the_static_top_view_is_north_up_east_right(flown):
    bundle, result = flown
    ax = static_top_view(result, bundle).axes[0]
    check_frame_drawn(ax)
    assert "enu: x" in ax.get_xlabel() and "enu: y" in ax.get_ylabel()  # the lab's axes, as the frame says
    got = lines(ax)
    p = got["position p"]
    np.testing.assert_array_equal(p.get_xdata(), result.p[:, 1])  # east to the right
    np.testing.assert_array_equal(p.get_ydata(), result.p[:, 0])  # north up
    req = got["requested"]
    assert (-1.0 in req.get_ydata()) and (1.2 in req.get_xdata())  # (x -1, y 1.2) is 1.2 m east, 1 m south
    wall = got[PAPER_WALL.name]
    e, n = wall.get_xdata(), wall.get_ydata()
    np.testing.assert_allclose(PAPER_WALL.c[0] * n + PAPER_WALL.c[1] * e + PAPER_WALL.d, 0.0, atol=1e-12)
    pipe = next(pt for pt in ax.patches if pt.get_label() == PAPER_CYLINDER.name)
    assert tuple(pipe.center) == (PAPER_CYLINDER.center[1], PAPER_CYLINDER.center[0])
    lo_e, hi_e = ax.get_xlim()
    lo_n, hi_n = ax.get_ylim()
    assert lo_e <= result.p[:, 1].min() and hi_e >= result.p[:, 1].max() and lo_n <= result.p[:, 0].min()


def test_the_lab_axes_are_named_from_the_frame():
    assert [lab_axis("enu", i) for i in (0, 1)] == ["y", "x"]
    assert [lab_axis("nwu", i) for i in (0, 1)] == ["x", "-y"]
    assert [lab_axis("motive-yup", i) for i in (0, 1)] == ["x", "z"]
    assert [lab_axis("ned", i) for i in (0, 1)] == ["x", "y"]


def wall(c, d):
    return SimpleNamespace(c=np.asarray(c, float), d=d)


def test_the_dynamic_top_view_is_north_up_east_right():
    t = np.linspace(0.0, 5.0, 50)
    p = np.column_stack([np.linspace(0.0, -0.5, 50), np.linspace(0.0, 0.9, 50), np.full(50, -1.0)])
    result = SimpleNamespace(
        name="net-moves", t=t, p=p, v=p, p_des=np.tile([-0.5, 0.9, -1.0], (50, 1)),
        shapes={"walls": [((1.0, 1.0, 0.0), 1.0, "net"), ((1.0, 1.0, 0.0), 0.3, "net (moved)")],
                "cylinders": [((0.6, -0.4), 0.1, "pipe")], "cells": [[wall((1, 0, 0), 2.0), wall((-1, 0, 0), 1.0),
                                                                     wall((0, 1, 0), 0.5), wall((0, -1, 0), 3.0)]],
                "track": np.column_stack([np.full(5, -1.0), np.linspace(0.5, 1.5, 5)]), "person_radius": 0.15},
    )
    ax = dynamic_top_view(result).axes[0]
    check_frame_drawn(ax)
    got = lines(ax)
    np.testing.assert_array_equal(got["position p"].get_xdata(), p[:, 1])
    np.testing.assert_array_equal(got["position p"].get_ydata(), p[:, 0])
    moved = got["net (moved)"]
    np.testing.assert_allclose(moved.get_ydata() + moved.get_xdata() + 0.3, 0.0, atol=1e-12)
    assert moved.get_linestyle() == "--"
    track = got["obstacle track"]
    np.testing.assert_array_equal(track.get_xdata(), result.shapes["track"][:, 1])
    pipe = next(pt for pt in ax.patches if pt.get_label() == "pipe")
    assert tuple(pipe.center) == (-0.4, 0.6)
    cell = next(pt for pt in ax.patches if pt.get_label().startswith("cells"))  # x in [-2, 1], y in [-0.5, 3]
    assert cell.get_xy() == (-0.5, -2.0) and cell.get_width() == 3.5 and cell.get_height() == 3.0
