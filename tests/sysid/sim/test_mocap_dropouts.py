"""Speed-dependent mocap dropouts (sysid.sim.mocap): the body lost for 0.1-0.3 s on fast edges."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sysid.sim import mocap as mc
from sysid.sim.scenarios import simulate_scenario


def _runs(mask):
    edges = np.diff(np.r_[0, np.asarray(mask, dtype=int), 0])
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


@pytest.fixture(scope="module")
def square():
    """A 100 Hz Crazyflie-class square flight that loses the body on its fast edges."""
    return simulate_scenario("cf-square", seed=5, laps=1, edge_dropout_probability=0.05)


def test_dropouts_last_0_1_to_0_3_s_and_start_only_when_the_body_is_fast(square):
    lost = np.isnan(square.position[:, 0])
    runs = _runs(lost)
    assert len(runs) >= 5
    assert all(10 <= b - a <= 30 for a, b in runs)  # 0.1 to 0.3 s at 100 Hz
    step = np.r_[0.0, np.linalg.norm(np.diff(square.truth_position, axis=0), axis=1)]
    speed = square.meta["mocap"]["edge_dropout_speed"]
    assert all(step[a] > speed / 100.0 for a, _ in runs)  # faster than edge_dropout_speed when it starts
    assert all(b < lost.size and not lost[b] for _, b in runs[:-1])  # seen again for at least one frame
    assert square.meta["mocap"]["edge_dropout_frames"] == [10, 30]


def test_a_hover_never_loses_the_body_and_the_other_draws_do_not_move():
    params = mc.MocapParams(edge_dropout_probability=0.5)
    off = mc.draw(dataclasses.replace(params, edge_dropout_probability=0.0), 500, np.random.SeedSequence(3))
    on = mc.draw(params, 500, np.random.SeedSequence(3))
    for name in ("jitter_s", "position_noise", "attitude_noise", "occluded", "frozen"):
        assert np.array_equal(getattr(on, name), getattr(off, name))
    at_rest = np.tile([0.0, 0.0, -1.0], (500, 1))
    assert not on.edge_dropouts(at_rest).any()
    assert "edge_dropout_probability" not in mc.MocapParams().to_dict()  # off: the flight metadata as before


def test_the_per_frame_measurer_loses_the_same_frames_as_measure(square):
    params = mc.MocapParams(rate_hz=100.0, edge_dropout_probability=0.05, freeze_probability=0.01)
    draws = mc.draw(params, square.n_samples, np.random.SeedSequence(11))
    p, q = square.truth_position, square.truth_quaternion
    whole, _ = mc.measure(p, q, draws)
    frame = mc.FrameMeasurer(draws)
    one = np.array([frame(k, p[k], q[k])[0] for k in range(square.n_samples)])
    assert np.isnan(whole[:, 0]).sum() > 50
    np.testing.assert_array_equal(np.isnan(one), np.isnan(whole))
    np.testing.assert_allclose(one, whole, rtol=0, atol=1e-12)


@pytest.mark.parametrize("bad", [dict(edge_dropout_probability=1.0), dict(edge_dropout_speed=0.0),
                                 dict(edge_dropout_frames=(0, 3)), dict(edge_dropout_frames=(5, 2))])
def test_bad_dropout_settings_are_refused_naming_the_field(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        mc.MocapParams(**bad)
