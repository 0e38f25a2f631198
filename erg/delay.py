"""Input delay by prediction: the governor certifies the plant and looks ahead over the delay.

A model identified with an input delay of ``d_j`` samples on reference ``j`` is the plant
``x' = A x + B u(t - tau)`` with a shift register in front of it.  Certifying the register as
states costs ``d`` states per input (57 states for 70-80 ms at 100 Hz) and their observer
does not know them; but the register holds nothing unknown: it holds the references the
governor itself sent.  So the bundle carries the plant (its certificates are the plant's) and
the delays, and the runtime

1. sends reference ``j`` late by ``pad_j = tau - tau_j`` (``tau = max_j tau_j``; one frame on
   the Crazyflie-class flights), so that every reference reaches the plant exactly ``tau`` after
   the governor chose it;
2. predicts the plant state ``tau`` ahead from the measured one, over the references already
   on their way (the governor's own history, held between steps, exact for any step length):
   ``x <- x_bar(v_i) + exp(A h_i) (x - x_bar(v_i))`` for each piece ``(h_i, v_i)`` of
   ``[t - tau, t)``;
3. runs the ERG on that predicted state.

The predicted state ``z(t) = x(t + tau)`` obeys ``z' = A z + B v(t)``: the undelayed plant
driven by the governor's reference with no delay, which is what the certificates certify.
Every state the plant reaches is a predicted state of an earlier step, so the guarantee on
``z`` is the guarantee on ``x`` (docs/governor.md, "Input delay").  Before the first step the
reference in force is taken to be the first one (a drone at rest where the governor starts).

numpy only: the flight side (:mod:`erg`).
"""

from __future__ import annotations

import numpy as np

from erg.bundle import expm

SNAP = 1e-9
"""Relative tolerance under which a piece of the window is taken as a whole step (sums of equal
steps in floating point are not exact) and under which a remainder is dropped."""

CACHE_MAX = 16
"""Distinct piece lengths whose ``exp(A h)`` is kept beyond those of the history's pieces (a steady loop
needs one or two; a jittered one has a new length at every step, each exponentiated once while its piece
is in the window)."""


class DelayPredictor:
    """History of the governor's references and the prediction over the input delay.

    Parameters
    ----------
    A : (n, n), E : (n, 3), e0 : (n,), the continuous plant and its equilibrium map
        ``x_bar(v) = E v + e0``
    delay : (3,) input delay of each reference [s], >= 0, not all zero
    """

    def __init__(self, A, E, e0, delay):
        self.A = np.asarray(A, dtype=float)
        self.E = np.asarray(E, dtype=float)
        self.e0 = np.asarray(e0, dtype=float)
        delay = np.asarray(delay, dtype=float).reshape(3)
        self.tau = float(delay.max())
        self.pad = self.tau - delay  # the late sending of each reference [s]
        self._phi = {}
        self.reset(None)

    def reset(self, v0) -> None:
        """Forget the history; ``v0`` (3,) is the reference in force before it (None: the next one)."""
        self._hist = []  # [(h, v)], oldest first: v was in force for h seconds, ending now
        self._span = 0.0
        self._before = None if v0 is None else np.array(v0, dtype=float)

    def started(self) -> bool:
        return self._before is not None

    def start(self, v0) -> None:
        """The reference in force before the history (at the first step)."""
        self._before = np.array(v0, dtype=float)

    def push(self, h: float, v) -> None:
        """``v`` (3,) was in force for the last ``h`` seconds."""
        self._hist.append((float(h), np.array(v, dtype=float)))
        self._span += float(h)
        keep = self.tau + float(h)  # the window and the step before it (the observer's input)
        while len(self._hist) > 1 and self._span - self._hist[0][0] >= keep:
            old_h, old_v = self._hist.pop(0)
            self._span -= old_h
            self._before = old_v

    def value_at(self, age: float, current=None) -> np.ndarray:
        """The reference in force ``age`` seconds ago (``age <= 0``: ``current``)."""
        if age <= 0.0 and current is not None:
            return current
        acc = 0.0
        for h, v in reversed(self._hist):
            acc += h
            if acc >= age * (1.0 - SNAP):
                return v
        return self._before

    def acting(self) -> np.ndarray:
        """The reference that acts on the plant now (the one sent ``tau`` ago)."""
        return self.value_at(self.tau)

    def output(self, v) -> np.ndarray:
        """What flight code sends for the governor's reference ``v`` (3,): each channel ``pad_j`` late."""
        if not self.pad.any():
            return np.array(v, dtype=float)
        return np.array([v[j] if p <= 0.0 else self.value_at(p)[j] for j, p in enumerate(self.pad)])

    def predict(self, x) -> np.ndarray:
        """The plant state ``tau`` ahead of ``x`` (n,), under the references already sent."""
        pieces, need = [], self.tau
        for h, v in reversed(self._hist):
            if need <= SNAP * self.tau:
                break
            piece = h if h <= need * (1.0 + SNAP) else need
            pieces.append((piece, v))
            need -= piece
        if need > SNAP * self.tau:
            pieces.append((need, self._before))
        x = np.asarray(x, dtype=float)
        for h, v in reversed(pieces):  # oldest first
            xb = self.E @ v + self.e0
            x = xb + self._exp(h) @ (x - xb)
        return x

    def _exp(self, h: float) -> np.ndarray:
        phi = self._phi.get(h)
        if phi is None:
            if len(self._phi) >= CACHE_MAX + len(self._hist):
                live = {piece for piece, _ in self._hist}  # forget only lengths no longer in the window
                self._phi = {k: m for k, m in self._phi.items() if k in live}
            phi = self._phi[h] = expm(self.A * h)
        return phi
