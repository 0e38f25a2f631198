"""The speed of a moving obstacle under which the governor keeps 0 violations: a proved bound (offline).

The runtime (:mod:`erg.updates`, *pacing rule*) keeps a moving cylinder (radius ``r``,
maximum speed ``s`` [m/s], fixes at most ``tau`` [s] apart) in force as the disk
``D_k`` of radius ``R = r + s tau`` around its last fix ``o_k``, and while it is in
force moves the equilibrium position ``p_bar`` of the reference by at most
``U dt`` per step (``U = s``).  Two facts, both on the linear model (proofs in
``docs/governor.md``, "Moving obstacles"):

1. *Tube.*  With ``v`` held, ``V = e^T P e`` decays at least as ``exp(-mu t)``;
   a step that moves ``p_bar`` by ``|d| <= U dt`` raises ``sqrt(V)`` by at most
   ``beta |d|``.  So once ``sqrt(V) <= l = beta U dt / (1 - exp(-mu dt / 2))``
   it stays there, and the horizontal position stays within
   ``c = sqrt(q) l = k U`` of ``p_bar`` (:func:`erg.updates.tube_radius`).  ``P`` is
   any Lyapunov matrix with a decay rate: the runtime takes the narrower tube of
   ``A^T P + P A = -I`` and the bundle's cylinder family (:func:`erg.updates.pacing_constants`).
2. *Pacing.*  A field step is accepted only if ``p_bar`` stays ``c + s tau``
   clear of ``D_k``; closer than that, ``p_bar`` moves straight away by ``U dt``.
   At a fix the disk moves by at most ``s (t_{k+1} - t_k)``.  Hence
   ``d - s (t - t_k)`` (``d``: distance of ``p_bar`` to ``D_k``) never falls at
   a fix, never falls while evading (``U >= s``), and is ``>= c`` after a field
   step: ``d >= c`` at all times once it holds at the first fix.

So the position stays out of ``D_k``, which holds the obstacle until the next fix:
**0 violations**, for an obstacle first seen (first fix) at distance ``D`` from a
drone at rest at its reference (``V = 0``), whenever
``D - r - s tau >= k s``, i.e.

    s <= s*(D) = (D - r) / (k + tau),     k = sqrt(q) beta dt_max / (1 - exp(-mu dt_max / 2)).

Assumptions: one moving obstacle; fixes are its true position, at most ``tau``
apart; steps at most ``dt_max`` apart; the evasion is not blocked by a static
constraint (a wall behind the drone can pin it at any speed); the linear model
with the governor's model state equal to the true state.
"""

from __future__ import annotations

import math

from erg.updates import MOVING_DT_MAX, moving_constants, pacing_constants, tube_radius

__all__ = ["moving_constants", "pacing_constants", "tube_radius", "tube_per_speed", "speed_bound"]


def tube_per_speed(A, C, E, P, dt_max: float = MOVING_DT_MAX) -> float:
    """``k`` [s]: the tube radius per m/s of pace (module docstring), for the model ``(A, C, E)`` and ``P``."""
    return tube_radius(moving_constants(A, C, E, P), 1.0, dt_max)


def runtime_tube_per_speed(bundle, dt_max: float = MOVING_DT_MAX) -> float:
    """``k`` [s] as the runtime takes it: the best of ``A^T P + P A = -I`` and the bundle's cylinder family."""
    fam = [f.P for f in getattr(bundle, "families", ()) if f.kind == "cylinder"]
    c = pacing_constants(bundle.A, bundle.C, bundle.E, fam)
    return tube_radius(c, 1.0, dt_max) if math.isfinite(c["k"]) else math.inf


def speed_bound(bundle, tau: float, sighting: float, radius: float, dt_max: float = MOVING_DT_MAX) -> float:
    """Largest obstacle speed [m/s] with 0 violations guaranteed: ``(sighting - radius) / (k + tau)``.

    Parameters
    ----------
    bundle : erg.bundle.Bundle (its A, C, E and cylinder family: the runtime's tube,
        :func:`runtime_tube_per_speed`)
    tau : float, longest time between applied fixes [s]
    sighting : float, distance [m] from the hovering drone to the obstacle's centre at its first fix
    radius : float, the obstacle's radius [m]
    dt_max : float, longest governor step [s]

    Returns 0 when the obstacle is first seen already within its radius, or no Lyapunov
    matrix of the model decays (``k`` infinite).
    """
    tau, sighting, radius = float(tau), float(sighting), float(radius)
    if not (tau >= 0 and math.isfinite(tau)):
        raise ValueError(f"tau must be a finite number >= 0 [s], got {tau}")
    k = runtime_tube_per_speed(bundle, dt_max)
    if not math.isfinite(k) or sighting <= radius:
        return 0.0
    return (sighting - radius) / (k + tau)
