"""A small hand-made Flight for the log-format tests (no simulator: fast and fully known)."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from sysid.sim.flight import EPOCH_NS, Flight

STEPS_NS = (0, 1_000_000_000, 2_000_000_000)
STEPS = ((0.0, 0.0, -1.0), (0.5, 0.0, -1.0), (0.5, -0.4, -1.2))


def make_flight(rng, n=360, rate=120.0, gaps=((40, 44), (150, 151)), t_offset_ns=0,
                ref_t_ns=STEPS_NS, ref_position=STEPS) -> Flight:
    """Step-response Flight (paper frame): reference steps, 1 mm noise, 0.2 ms jitter, NaN rows at ``gaps``."""
    t_ns = EPOCH_NS + t_offset_ns + np.round(np.arange(n) / rate * 1e9).astype(np.int64)
    t_ns = t_ns + rng.integers(-200_000, 200_000, n)
    ref_t_ns = EPOCH_NS + np.asarray(ref_t_ns, dtype=np.int64)
    ref_position = np.asarray(ref_position, dtype=float)
    truth_reference = ref_position[np.searchsorted(ref_t_ns, t_ns, side="right") - 1]
    truth = truth_reference + 0.05 * np.sin(np.arange(n)[:, None] / 40.0 + np.arange(3))
    position = truth + rng.normal(0.0, 1e-3, (n, 3))
    yaw = 0.3 * np.sin(np.arange(n) / 90.0)
    quaternion = np.column_stack([0.01 * np.ones(n), -0.02 * np.ones(n), np.sin(yaw / 2), np.cos(yaw / 2)])
    quaternion /= np.linalg.norm(quaternion, axis=1, keepdims=True)
    for a, b in gaps:
        position[a:b] = np.nan
        quaternion[a:b] = np.nan
    return Flight(t_ns, position, quaternion, ref_t_ns, ref_position, truth, np.zeros((n, 3)),
                  np.nan_to_num(quaternion), truth_reference, {"seed": 1})  # fmt: skip


def takes_off_and_lands(seed: int = 9) -> Flight:
    """A simulated step flight that takes off from the floor, steps 0.5 m and lands (its data show which
    axis is up), with 1 % occlusion dropouts: what the mocap-export tests write and read back."""
    return shared_flight("paper-steps", seed, amplitudes=(0.5,), holds=(3.0,), takeoff_hold=4.0,
                         landing_hold=4.0, dropout_probability=0.01, dropout_mean_gap=3.0)


def shared_flight(scenario: str, seed: int, **overrides) -> Flight:
    """``simulate_scenario(scenario, seed, **overrides)``, simulated once per test process and shared by every
    test module that flies it; its arrays are read-only (a test that would change them in place fails, so no
    test sees another's edits: change a copy, e.g. ``dataclasses.replace``)."""
    return _simulated(scenario, int(seed), tuple(sorted(overrides.items())))


@functools.lru_cache(maxsize=None)
def _simulated(scenario: str, seed: int, overrides: tuple) -> Flight:
    from sysid.sim.scenarios import simulate_scenario

    flight = simulate_scenario(scenario, seed, **dict(overrides))
    for f in dataclasses.fields(flight):
        value = getattr(flight, f.name)
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
    return flight
