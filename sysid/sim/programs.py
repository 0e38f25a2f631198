"""Reference programs: piecewise-constant position setpoints over time (paper frame, z down).

Altitude is negative: ``(0, 0, -1.2)`` is 1.2 m above the ground (``z = 0``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AXES = ("x", "y", "z")
MIN_ALTITUDE = 0.2
"""Random steps keep their targets at least this high above the ground [m]."""


@dataclass(frozen=True)
class ReferenceProgram:
    """A piecewise-constant reference: ``positions[i]`` holds from ``times[i]`` to ``times[i+1]``.

    Parameters
    ----------
    times : ndarray (m,), strictly increasing switching times [s], ``times[0] == 0``
    positions : ndarray (m, 3), setpoints [m], paper frame
    duration : float or None, length of the flight [s]; None = last switch + 10 s
    name : str, label recorded in the flight's metadata
    """

    times: np.ndarray
    positions: np.ndarray
    duration: float | None = None
    name: str = ""

    def __post_init__(self):
        times = np.array(self.times, dtype=float).reshape(-1)
        positions = np.array(self.positions, dtype=float)
        if times.size == 0 or positions.shape != (times.size, 3):
            raise ValueError(
                f"ReferenceProgram: times (m,) and positions (m, 3) must match, "
                f"got {np.shape(self.times)} and {np.shape(self.positions)}"
            )
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(positions))):
            raise ValueError("ReferenceProgram: times and positions must be finite")
        if times[0] != 0.0:
            raise ValueError(f"ReferenceProgram: times[0] must be 0 s, got {times[0]}")
        if np.any(np.diff(times) <= 0):
            raise ValueError("ReferenceProgram: times must be strictly increasing")
        if self.duration is not None and not (float(self.duration) > times[-1]):
            raise ValueError(
                f"ReferenceProgram: duration {self.duration} s must exceed the last switch {times[-1]} s"
            )
        times.flags.writeable = False
        positions.flags.writeable = False
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "positions", positions)
        if self.duration is not None:
            object.__setattr__(self, "duration", float(self.duration))

    @property
    def end(self) -> float:
        """Flight length [s]: ``duration``, or 10 s after the last switch."""
        return self.duration if self.duration is not None else float(self.times[-1]) + 10.0

    def at(self, t) -> np.ndarray:
        """Setpoint at time(s) ``t`` [s]: (3,) for a scalar, (n, 3) for an array (right-continuous)."""
        t_arr = np.asarray(t, dtype=float)
        idx = np.searchsorted(self.times, t_arr, side="right") - 1
        return self.positions[np.clip(idx, 0, None)]

    def to_dict(self) -> dict:
        """JSON-serialisable description."""
        return {
            "name": self.name,
            "times": self.times.tolist(),
            "positions": self.positions.tolist(),
            "duration": self.end,
        }


def _program(segments, name, start=(0.0, 0.0, 0.0), ground_hold=1.0):
    """Build a program from (position, hold [s]) segments, after ``ground_hold`` s at ``start``."""
    times, positions, t = [], [], 0.0
    if ground_hold > 0:
        times.append(0.0)
        positions.append(tuple(start))
        t = ground_hold
    for pos, hold in segments:
        times.append(t)
        positions.append(tuple(float(c) for c in pos))
        t += float(hold)
    return ReferenceProgram(np.array(times), np.array(positions), duration=t, name=name)


def paper_identification_steps(
    base=(0.0, 0.0, -1.2),
    amplitudes=(0.5, -0.3, 0.3, 0.8),
    holds=(6.0, 5.0, 7.0, 4.0, 8.0),
    takeoff_hold=8.0,
    landing_hold=6.0,
    ground_hold=1.0,
) -> ReferenceProgram:
    """The identification flight: take-off, consecutive steps along x, y, z, landing.

    One second on the ground, take-off to ``base``, then for each axis the
    offsets ``amplitudes`` from ``base`` in turn and back to ``base`` (with the
    defaults, consecutive steps of 0.5 to 0.8 m), each held for the next of
    ``holds`` (cycled), and finally landing straight below ``base``.  Along z the
    offsets are scaled by 0.6 and sign-flipped so the drone goes up first.

    Returns
    -------
    ReferenceProgram
    """
    base = np.asarray(base, dtype=float)
    segments, n = [(base, takeoff_hold)], 0
    for axis in range(3):
        scale = -0.6 if axis == 2 else 1.0
        for a in tuple(amplitudes) + (0.0,):
            target = base.copy()
            target[axis] += scale * a
            segments.append((target, holds[n % len(holds)]))
            n += 1
    segments.append(((base[0], base[1], 0.0), landing_hold))
    return _program(segments, "paper-identification-steps", ground_hold=ground_hold)


def random_steps(
    rng,
    axes=AXES,
    amplitude=(0.2, 0.8),
    hold=(2.0, 6.0),
    n_steps=12,
    base=(0.0, 0.0, -1.2),
    takeoff_hold=6.0,
    landing_hold=5.0,
    ground_hold=1.0,
) -> ReferenceProgram:
    """Random single-axis steps about ``base``, between take-off and landing.

    Each step moves to ``base + s a e_axis`` with ``axis`` drawn from ``axes``,
    ``a ~ U(amplitude)`` [m], sign ``s = +-1``; it is held ``U(hold)`` s.  A z
    target that would come closer than ``MIN_ALTITUDE`` to the ground takes the
    other sign.

    Parameters
    ----------
    rng : numpy.random.Generator or int seed
    axes : sequence of 'x', 'y', 'z'
    amplitude, hold : (low, high) ranges [m], [s]
    n_steps : int
    base : (3,) operating point [m]

    Returns
    -------
    ReferenceProgram
    """
    rng = np.random.default_rng(rng)
    bad = [a for a in axes if a not in AXES]
    if bad or not axes:
        raise ValueError(f"random_steps: axes must be among {AXES}, got {axes!r}")
    if n_steps < 1:
        raise ValueError(f"random_steps: n_steps must be >= 1, got {n_steps}")
    base = np.asarray(base, dtype=float)
    segments = [(base, takeoff_hold)]
    for _ in range(int(n_steps)):
        axis = AXES.index(axes[int(rng.integers(len(axes)))])
        a = rng.uniform(*amplitude) * (1.0 if rng.random() < 0.5 else -1.0)
        if axis == 2 and base[2] + a > -MIN_ALTITUDE:
            a = -a
        target = base.copy()
        target[axis] += a
        segments.append((target, rng.uniform(*hold)))
    segments.append(((base[0], base[1], 0.0), landing_hold))
    return _program(segments, "random-steps", ground_hold=ground_hold)


def hover(altitude=1.2, duration=30.0) -> ReferenceProgram:
    """Take-off from the ground to ``(0, 0, -altitude)`` and hold for the rest of ``duration`` s."""
    return ReferenceProgram(np.zeros(1), np.array([[0.0, 0.0, -float(altitude)]]), duration, "hover")


def paper_scenario_1(hold=12.0) -> ReferenceProgram:
    """Scenario 1 of the seed paper: take-off to (0, 0, -1.2), then (-0.5, 0.5, -1.2), then (-1, -1, -1.2).

    The last request lies beyond the wall ``px + py + 1 >= 0``.  Each setpoint
    is held ``hold`` s; the flight starts on the ground at the first request.
    """
    pos = [(0.0, 0.0, -1.2), (-0.5, 0.5, -1.2), (-1.0, -1.0, -1.2)]
    return ReferenceProgram(hold * np.arange(3.0), np.array(pos), 3 * hold, "paper-scenario-1")


def paper_scenario_2(hold=15.0) -> ReferenceProgram:
    """Scenario 2 of the seed paper: take-off to (0, 0, -0.9), then (-1, 1.2, -0.9).

    The straight path passes the cylinder at (-0.6, 0.6).  Each setpoint is held
    ``hold`` s; the flight starts on the ground at the first request.
    """
    pos = [(0.0, 0.0, -0.9), (-1.0, 1.2, -0.9)]
    return ReferenceProgram(hold * np.arange(2.0), np.array(pos), 2 * hold, "paper-scenario-2")
