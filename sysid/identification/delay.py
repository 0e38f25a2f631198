"""Input delay as states: an integer-sample transport delay folded into (A, B, C, D).

Convention: signals are arrays ``(n_samples, n_channels)``; a delay is an
integer number of samples ``d >= 0`` per input channel, ``dt`` in seconds.

A delayed input ``u_j[k - d]`` is realised by ``d`` extra states per input,
so the model stays a plain LTI system that every later stage (validation,
synthesis, the governor) uses unchanged:

- discrete side (exact): a shift register ``z_1[k+1] = u[k]``,
  ``z_l[k+1] = z_(l-1)[k]``; the plant is driven by ``z_d``;
- continuous side (approximation): a chain of ``d`` first-order lags of time
  constant ``dt`` each, ``tau z_1' = u - z_1``, ``tau z_l' = z_(l-1) - z_l``.
  Its DC gain is exactly 1 and its mean delay exactly ``d dt``; it is Hurwitz
  and has no right-half-plane zeros (unlike a Pade approximation), so the
  certificates and the equilibrium map are those of the identified plant.
  The continuous model is therefore *not* the zero-order-hold equivalent of
  the discrete one on the delay states (a shift register has eigenvalues at 0,
  which have no continuous counterpart); everything that simulates or
  predicts uses the discrete model.
"""

from __future__ import annotations

import numpy as np

CONTINUOUS_APPROXIMATION = (
    "chain of d first-order lags of time constant dt per delayed input (DC gain 1, mean delay d dt); "
    "the discrete model holds the exact d-sample shift register"
)


def shift_segment(u: np.ndarray, y: np.ndarray, delays) -> tuple[np.ndarray, np.ndarray]:
    """Align a segment for identifying the undelayed plant: ``(u_j[k - d_j], y[k])`` for ``k >= max d``.

    Parameters
    ----------
    u : ndarray (N, m) [input units];  y : ndarray (N, p) [m]
    delays : sequence of int (m,), delay of each input [samples]

    Returns
    -------
    u_shifted : ndarray (N - max d, m);  y_shifted : ndarray (N - max d, p)
    """
    delays = [int(d) for d in delays]
    top = max(delays, default=0)
    N = u.shape[0]
    cols = [u[top - d : N - d, j] for j, d in enumerate(delays)]
    return np.column_stack(cols) if cols else u[top:], y[top:]


def augment(Ad, Bd, Ac, Bc, C, D, delays, dt: float):
    """Append the delay states of every input to a model.

    Parameters
    ----------
    Ad, Bd : ndarray (n, n), (n, m), discrete plant (driven by the delayed inputs)
    Ac, Bc : ndarray (n, n), (n, m), continuous plant
    C, D : ndarray (p, n), (p, m)
    delays : sequence of int (m,), delay of each input [samples]
    dt : float, sample period [s] (the lag time constant)

    Returns
    -------
    (Ad, Bd, Ac, Bc, C, D) with ``n + sum(delays)`` states: the plant states
    first, then for each delayed input its states ``z_1 .. z_d`` (``z_l`` holds
    the input of ``l`` samples ago).  A direct feed-through of a delayed input
    moves into ``C`` on its last delay state.
    """
    Ad, Bd, Ac, Bc, C, D = (np.asarray(a, float) for a in (Ad, Bd, Ac, Bc, C, D))
    delays = [int(d) for d in delays]
    n, m = Bd.shape
    p = C.shape[0]
    N = n + sum(delays)
    if N == n:
        return Ad, Bd, Ac, Bc, C, D
    A2, B2, F2, G2 = np.zeros((N, N)), np.zeros((N, m)), np.zeros((N, N)), np.zeros((N, m))
    C2, D2 = np.zeros((p, N)), D.copy()
    A2[:n, :n], F2[:n, :n], C2[:, :n] = Ad, Ac, C
    o = n
    for j, d in enumerate(delays):
        if d == 0:
            B2[:n, j], G2[:n, j] = Bd[:, j], Bc[:, j]
            continue
        first, last = o, o + d - 1
        B2[first, j] = 1.0
        G2[first, j] = 1.0 / dt
        for s in range(first, last + 1):
            F2[s, s] = -1.0 / dt
            if s > first:
                A2[s, s - 1] = 1.0
                F2[s, s - 1] = 1.0 / dt
        A2[:n, last], F2[:n, last] = Bd[:, j], Bc[:, j]
        C2[:, last] = D[:, j]
        D2[:, j] = 0.0
        o += d
    return A2, B2, F2, G2, C2, D2

