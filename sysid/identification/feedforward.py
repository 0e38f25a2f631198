"""Can these flights give the zero-feed-forward model the governor flies? (issue 23 item 3)

The governor sends its output ``v`` as a position setpoint with zero velocity feed-forward
(bundle.json ``feedforward``).  A model identified with inputs (position reference, velocity
reference) predicts that regime by superposition: its position columns alone.  Those columns
are determined by the data only when the velocity reference is not a fixed linear filter of
the position reference across the training flights: if ``r_v = F(q) r_p`` on every flight,
every pair ``(G_p + F H, G_v - H)`` explains the flights equally well, and the zero-feed-forward
response ``G_p`` is anything (the real Crazyflie flights' negative feed-forward gains).

The test, per axis, over the training segments pooled: the least-squares causal filter ``F``
from the position reference's increments to the velocity reference (the forward difference and
``WINDOW_S`` of lags: what a low-order causal model can absorb; a planner that feeds forward
where it is heading, a lead, it cannot) and the fraction of the velocity reference it leaves
unexplained, ``||r_v - F r_p|| / ||r_v||``.  Near 0 (one planner for every flight, exact,
scaled or lagged derivatives): undetermined.  At least :data:`UNEXPLAINED_MIN`: determined.
Segments with no velocity reference at all (steps, position-only setpoints) are the
zero-feed-forward regime itself and determine it directly.

Each segment's own unexplained fraction (its own best filter) says which flights carry
feed-forward of their own: a segment whose fraction is near 0 adds nothing here alone, but
does once pooled with flights flown by another planner.
"""

from __future__ import annotations

import numpy as np

WINDOW_S = 0.25
"""Longest lag of the causal filter from position-reference increments to the velocity reference [s]."""
UNEXPLAINED_MIN = 0.1
"""Fraction of the velocity reference a common filter of the position reference must leave
unexplained for the zero-feed-forward response to be determined by the flights."""
ZERO_RMS = 1e-6
"""Velocity reference RMS [m/s] below which a segment flies without feed-forward."""
_CHUNK = 65536


def _normal_equations(p, v, dt, taps):
    """X'X, X'v and v'v of the regression of ``v[k]`` on ``dp[k - j] / dt``,
    ``j = 0..taps`` (``dp[k] = p[k+1] - p[k]``, the forward difference: a smooth reference's
    derivative), accumulated in chunks (bounded memory)."""
    dp = np.diff(np.asarray(p, float)) / dt
    v = np.asarray(v, float)
    width = taps + 1
    rows = dp.size - width + 1
    XtX, Xtv, vtv = np.zeros((width, width)), np.zeros(width), 0.0
    if rows <= 0:
        return XtX, Xtv, vtv
    windows = np.lib.stride_tricks.sliding_window_view(dp, width)
    target = v[taps: taps + rows]
    for a in range(0, rows, _CHUNK):
        X = np.ascontiguousarray(windows[a: a + _CHUNK])
        t = target[a: a + _CHUNK]
        XtX += X.T @ X
        Xtv += X.T @ t
        vtv += float(t @ t)
    return XtX, Xtv, vtv


def _unexplained(XtX, Xtv, vtv) -> float:
    """``||v - X h|| / ||v||`` at the least-squares ``h`` (NaN when ``v`` is 0)."""
    if not vtv > 0:
        return float("nan")
    h = np.linalg.lstsq(XtX, Xtv, rcond=1e-10)[0]
    resid = vtv - 2.0 * float(h @ Xtv) + float(h @ XtX @ h)
    return float(np.sqrt(max(resid, 0.0) / vtv))


def evidence(segments, *, has_velocity_input: bool) -> dict:
    """What the training segments say about the zero-feed-forward model, for ``model.decisions``.

    Parameters
    ----------
    segments : list of IOData whose ``u`` is ``[ref_x, ref_y, ref_z, ref_vx, ref_vy, ref_vz]``
        (position and velocity references, :data:`sysid.data.dataset.INPUT_CHANNELS` order);
        an empty list when the flights carry no velocity reference at all
    has_velocity_input : bool, the model was identified with the velocity reference as an input

    Returns
    -------
    dict with ``zero_feedforward_model`` (``'direct'``: no flight has feed-forward, the model is
    the zero-feed-forward one; ``'determined'``; ``'undetermined'``; ``'not identified'``: the
    flights fly feed-forward and the model has no velocity input, so it is the response with
    the flights' own feed-forward), ``per_axis`` (pooled unexplained fraction), ``segments``
    (per segment: velocity RMS and own unexplained fraction), ``flights_that_give_it``, ``rule``.
    """
    rule = (f"per axis, the fraction of the velocity reference that no common causal filter of the position "
            f"reference (0..{WINDOW_S:g} s of lags, pooled over the training segments) explains; "
            f"determined at {UNEXPLAINED_MIN:g} or more, or by segments flown without feed-forward")
    out = {"rule": rule, "has_velocity_input": bool(has_velocity_input), "segments": {}, "per_axis": {}}
    segs = [s for s in segments if np.asarray(s.u).shape[1] >= 6]
    if not segs:
        out.update(zero_feedforward_model="direct", flights_that_give_it=[])
        return out
    dt = float(segs[0].dt)
    taps = max(1, int(round(WINDOW_S / dt)))
    pooled = [[np.zeros((taps + 1,) * 2), np.zeros(taps + 1), 0.0] for _ in range(3)]
    with_ff, without_ff, own_feedforward = [], [], []
    for s in segs:
        u = np.asarray(s.u, float)
        rms = np.sqrt(np.mean(u[:, 3:6] ** 2, axis=0))
        own = []
        for a in range(3):
            XtX, Xtv, vtv = _normal_equations(u[:, a], u[:, 3 + a], dt, taps)
            own.append(_unexplained(XtX, Xtv, vtv))
            for j, val in enumerate((XtX, Xtv, vtv)):
                pooled[a][j] = pooled[a][j] + val
        (with_ff if np.any(rms > ZERO_RMS) else without_ff).append(s.name)
        if np.any(np.asarray(own) >= UNEXPLAINED_MIN):
            own_feedforward.append(s.name)
        out["segments"][s.name] = {"velocity_rms": rms.tolist(),
                                   "unexplained_own": [None if not np.isfinite(x) else x for x in own]}
    if not with_ff:
        out.update(zero_feedforward_model="direct", flights_that_give_it=without_ff)
        return out
    if not has_velocity_input:
        out.update(zero_feedforward_model="not identified", flights_that_give_it=without_ff,
                   flights_with_feedforward=with_ff)
        return out
    fractions = {}
    for a, axis in enumerate("xyz"):
        XtX, Xtv, vtv = pooled[a]
        fractions[axis] = _unexplained(XtX, Xtv, vtv)
    out["per_axis"] = {k: (None if not np.isfinite(v) else v) for k, v in fractions.items()}
    # an axis whose velocity reference is zero everywhere has nothing to separate
    short = [k for k, v in fractions.items() if np.isfinite(v) and v < UNEXPLAINED_MIN]
    determined = not short or bool(without_ff)
    out["zero_feedforward_model"] = "determined" if determined else "undetermined"
    # flights without feed-forward give it alone; otherwise the feed-forward flights together (their
    # planners differ) or none
    out["flights_that_give_it"] = without_ff + (with_ff if not short else
                                                [n for n in own_feedforward if n not in without_ff])
    if not determined:
        out["undetermined_axes"] = short
    return out


def problem(decision: dict | None) -> str | None:
    """Why the zero-feed-forward model of ``decision`` (:func:`evidence`) cannot be trusted, with the
    fix; None when it can (or the model predates the check)."""
    if not isinstance(decision, dict):
        return None
    kind = decision.get("zero_feedforward_model")
    fix = ("fly identification flights without feed-forward (sysid design --no-feedforward, or "
           "steps) or with another planner, and identify on them too")
    if kind == "not identified":
        return ("the training flights fly velocity feed-forward but the model has no velocity input, so it is "
                "their response with that feed-forward, not the zero-feed-forward one the governor flies; "
                "identify with inputs position,velocity, or " + fix)
    if kind == "undetermined":
        axes = ", ".join(decision.get("undetermined_axes", []))
        frac = decision.get("per_axis", {})
        worst = min((v for v in frac.values() if v is not None), default=0.0)
        return (f"the training flights cannot tell the response to the position setpoint from the response to "
                f"its feed-forward on {axes}: the velocity reference is a fixed filter of the position "
                f"reference on every flight (unexplained {100 * worst:.1f} %, at least "
                f"{100 * UNEXPLAINED_MIN:g} % needed), so the zero-feed-forward model the governor flies is not "
                f"determined; " + fix)
    return None
