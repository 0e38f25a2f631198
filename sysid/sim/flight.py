"""The simulator's output: what the mocap saw, what was commanded, and the truth."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

EPOCH_NS = 1_700_000_000_000_000_000
"""Fixed wall-clock origin of simulated logs [ns], so files are reproducible bit for bit."""


@dataclass(frozen=True)
class Flight:
    """One simulated flight, paper frame (z down), SI units.

    Attributes
    ----------
    t_ns : ndarray (n,), int64, mocap frame timestamps [ns] (with jitter), from ``EPOCH_NS``
    position : ndarray (n, 3), measured position [m]; NaN rows = occluded frames
    quaternion : ndarray (n, 4), measured attitude [x, y, z, w]; NaN rows = occluded frames;
        all NaN for a position-only mocap (``meta['mocap']['orientation'] == False``):
        writers then write no orientation at all
    ref_t_ns : ndarray (m,), int64, times the reference was published [ns]
    ref_position : ndarray (m, 3), published reference [m]
    ref_velocity : ndarray (m, 3) or None, published reference velocity (feed-forward
        of trajectory setpoints) [m/s]; None for step programs
    ref_acceleration : ndarray (m, 3) or None, published reference acceleration [m/s^2]
    truth_position, truth_velocity : ndarray (n, 3), true state at ``t_ns`` [m], [m/s]
    truth_quaternion : ndarray (n, 4), true attitude at ``t_ns``
    truth_reference : ndarray (n, 3), reference applied to the PD loop at ``t_ns`` [m]
    meta : dict, JSON-serialisable parameters (plant, mocap, program, seed, scenario);
        ``latency_s`` is the transport delay of the reference into the loop [s],
        ``feedforward`` says which reference derivatives the loop used, and
        ``mocap['freezes']`` lists the frozen runs ``[first frame, frames]``
        (:func:`sysid.sim.mocap.freeze_mask` turns them into a mask)
    requested : ndarray (n, 3) or None, governed flights only: the program's request
        ``p_des`` handed to the governor at each frame [m] (``truth_reference`` then
        holds the governor's output ``v``)
    """

    t_ns: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    ref_t_ns: np.ndarray
    ref_position: np.ndarray
    truth_position: np.ndarray
    truth_velocity: np.ndarray
    truth_quaternion: np.ndarray
    truth_reference: np.ndarray
    meta: dict = field(default_factory=dict)
    requested: np.ndarray | None = None
    ref_velocity: np.ndarray | None = None
    ref_acceleration: np.ndarray | None = None

    @property
    def has_orientation(self) -> bool:
        """False for a position-only mocap: writers then omit the attitude."""
        return bool(np.isfinite(self.quaternion).any())

    @property
    def n_samples(self) -> int:
        return int(self.t_ns.size)
