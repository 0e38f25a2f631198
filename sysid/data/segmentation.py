"""Split a gridded flight into identification experiments.

Ground contact is nonlinear, so the samples on the ground, the take-off
transient and the landing are trimmed: a flight phase is a run of samples
whose altitude is above ``altitude_min`` (paper frame, z down: ``z <
-altitude_min``), shortened by ``settle_s`` after a take-off and by
``landing_margin_s`` before a landing.  Samples that are not valid (long gaps)
split phases into segments; identification never joins samples across them.
Short gaps (interpolated, valid) stay inside their segment: the reference is
known throughout, only the measured output is missing there.  Each segment
lists the axes whose reference steps inside it.  Segments shorter than
``min_length_s`` are dropped and listed in :attr:`Segmentation.dropped`, not
warned about one by one: ingestion says in one line how much of the flight
was kept and why (:func:`sysid.data.ingest.kept_summary`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from sysid.data.dataset import AXES, Segment


_BLOCK = 1 << 16
"""Samples compared per block by :func:`step_events` (bounds its temporaries)."""

MAX_LISTED_STEPS = 1000
"""Reference steps listed in a dataset's metadata (step programs have a few dozen)."""


@dataclass(frozen=True)
class StepEvent:
    """A change of the (piecewise constant) reference on one axis.

    Attributes
    ----------
    index : int, first grid sample holding the new value
    axis : str, ``x``, ``y`` or ``z``
    before, after : float, reference before and after [m]
    """

    index: int
    axis: str
    before: float
    after: float


@dataclass(frozen=True)
class Segmentation:
    """Result of :func:`segment`.

    Attributes
    ----------
    segments : tuple of Segment, named ``seg0``, ``seg1``, ... in time order
    steps : tuple of StepEvent, every reference step of the flight
    phases : tuple of (start, stop), airborne phases after trimming (grid indices)
    dropped : tuple of (start, stop), candidate segments too short to keep
    warnings : tuple of str
    """

    segments: tuple[Segment, ...]
    steps: tuple[StepEvent, ...]
    phases: tuple[tuple[int, int], ...]
    dropped: tuple[tuple[int, int], ...]
    warnings: tuple[str, ...]

    def airborne_s(self, dt: float) -> float:
        """Length of the airborne phases after trimming [s]."""
        return sum(b - a for a, b in self.phases) * dt

    def kept_s(self, dt: float) -> float:
        """Length of the segments kept [s]."""
        return sum(len(s) for s in self.segments) * dt

    def to_dict(self, dt: float) -> dict:
        """JSON summary; a trajectory reference changes at every sample, so only the first
        :data:`MAX_LISTED_STEPS` steps are listed (``n_steps`` counts them all)."""
        return {
            "steps": [dict(asdict(s), t_s=s.index * dt) for s in self.steps[:MAX_LISTED_STEPS]],
            "n_steps": len(self.steps),
            "phases": [{"start": a, "stop": b, "start_s": a * dt, "stop_s": b * dt} for a, b in self.phases],
            "dropped": [{"start": a, "stop": b, "length_s": (b - a) * dt} for a, b in self.dropped],
            "airborne_s": self.airborne_s(dt),
            "kept_s": self.kept_s(dt),
        }


def step_events(reference: np.ndarray, *, tolerance: float = 1e-9) -> list[StepEvent]:
    """Reference steps of ``reference`` (n, 3) [m], in time order (axis order within a sample)."""
    reference = np.asarray(reference, dtype=float)
    out = []
    for a in range(0, max(reference.shape[0] - 1, 0), _BLOCK):  # samples a..b, without (n, 3) temporaries
        jumps = np.abs(np.diff(reference[a : a + _BLOCK + 1], axis=0)) > tolerance
        for k, j in np.argwhere(jumps) + [a, 0]:
            out.append(StepEvent(int(k) + 1, AXES[j], float(reference[k, j]), float(reference[k + 1, j])))
    return out


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges ``(start, stop)`` of the runs of True in a boolean mask (n,)."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def flight_phases(
    position: np.ndarray,
    valid: np.ndarray,
    dt: float,
    *,
    altitude_min: float = 0.1,
    settle_s: float = 1.0,
    landing_margin_s: float = 1.0,
) -> list[tuple[int, int]]:
    """Airborne phases (start, stop) of a gridded flight, ground phase and transients trimmed.

    Parameters
    ----------
    position : ndarray (n, 3), paper frame, z down [m]
    valid : ndarray (n,) bool
    dt : float, grid period [s]
    altitude_min : float, altitude above which the drone is airborne [m]
    settle_s : float, time skipped after a take-off [s]
    landing_margin_s : float, time skipped before a landing [s]

    A phase that starts (ends) with the record, not with a take-off (landing),
    is not shortened there.  Invalid samples neither start nor end a phase.
    """
    valid = np.asarray(valid, dtype=bool)
    vidx = np.flatnonzero(valid)
    if vidx.size == 0:
        return []
    air = np.asarray(position, dtype=float)[vidx, 2] < -altitude_min
    settle, margin = int(round(settle_s / dt)), int(round(landing_margin_s / dt))
    out = []
    for a, b in runs(air):
        start = int(vidx[a]) + (settle if a > 0 else 0)
        stop = int(vidx[b - 1]) + 1 - (margin if b < vidx.size else 0)
        if stop > start:
            out.append((start, stop))
    return out


def segment(
    position: np.ndarray,
    reference: np.ndarray,
    valid: np.ndarray,
    dt: float,
    *,
    altitude_min: float = 0.1,
    settle_s: float = 1.0,
    landing_margin_s: float = 1.0,
    min_length_s: float = 3.0,
) -> Segmentation:
    """Segments of a gridded flight: airborne phases split at invalid samples.

    Parameters
    ----------
    position : ndarray (n, 3), paper frame, z down [m]; NaN where invalid
    reference : ndarray (n, 3), reference on the grid [m]
    valid : ndarray (n,) bool, False inside long gaps
    dt : float, grid period [s]
    min_length_s : float, shortest segment kept [s]; shorter ones are dropped (listed in
        ``dropped``, summed up by the caller in one line)
    altitude_min, settle_s, landing_margin_s : see :func:`flight_phases`
    """
    valid = np.asarray(valid, dtype=bool)
    phases = flight_phases(
        position, valid, dt, altitude_min=altitude_min, settle_s=settle_s, landing_margin_s=landing_margin_s
    )
    steps = step_events(reference)
    keep, dropped, warnings = [], [], []
    min_n = int(np.ceil(min_length_s / dt - 1e-9))
    for a, b in phases:
        for s, e in runs(valid[a:b]):
            s, e = s + a, e + a
            if e - s < min_n:
                dropped.append((s, e))
            else:
                keep.append((s, e))
    segments = []
    for i, (s, e) in enumerate(keep):
        axes = {ev.axis for ev in steps if s < ev.index < e}
        segments.append(Segment(f"seg{i}", s, e, tuple(a for a in AXES if a in axes)))
        if not axes:
            warnings.append(f"segment seg{i} ({(e - s) * dt:.2f} s at t = {s * dt:.2f} s) has no reference step")
    return Segmentation(tuple(segments), tuple(steps), tuple(phases), tuple(dropped), tuple(warnings))
