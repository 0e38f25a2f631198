"""Automatic order selection: singular values, an information criterion and held-out fit.

With step-like inputs the singular-value gap of the subspace step is not a
reliable order indicator (it vanishes or points at the wrong order), so the
decision is made on what matters -- the simulation fit on data the candidate
was not fitted on -- with the gap and the information criterion reported
beside it.  Rule: among usable candidates (stable, or stabilised when that is
enabled), take the smallest order whose held-out fit is within ``tolerance``
percentage points of the best.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Candidate:
    """One candidate order.

    Attributes
    ----------
    order : int
    fit : float, held-out simulation fit [%] (mean over outputs; NaN if not evaluated)
    criterion : float, Akaike information criterion on the fitting data (lower is better)
    stable : bool, the subspace estimate of A was stable (before any enforcement)
    usable : bool, a model could be built (e.g. a real logarithm exists)
    note : str, why a candidate is unusable
    """

    order: int
    fit: float
    criterion: float
    stable: bool
    usable: bool = True
    note: str = ""


def nrmse_fit(y: np.ndarray, y_hat: np.ndarray) -> np.ndarray:
    """Fit per channel [%] (MATLAB ``compare``): ``100 (1 - ||y - y_hat|| / ||y - mean(y)||)``.

    The one NRMSE of the project (:func:`sysid.validation.metrics.fit_percent` pools segments
    and calls it).  Arrays (n_samples, p); NaN for a constant channel (the fit is undefined).
    """
    y = np.asarray(y, float)
    e = np.linalg.norm(y - np.asarray(y_hat, float), axis=0)
    d = np.linalg.norm(y - y.mean(axis=0), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d > 0, 100.0 * (1.0 - e / np.where(d > 0, d, 1.0)), np.nan)


def aic(residual_ss: float, n_values: int, n_params: int) -> float:
    """Akaike's criterion for Gaussian residuals: ``N log(SS/N) + 2 d``."""
    n_values = max(int(n_values), 1)
    return float(n_values * np.log(max(residual_ss, 1e-300) / n_values) + 2 * n_params)


def gap_order(singular_values: np.ndarray, max_order: int) -> int:
    """Classical choice: the order after which the log singular values drop the most."""
    s = np.asarray(singular_values, float)[: max_order + 1]
    s = np.maximum(s, 1e-300)
    if s.size < 2:
        return 1
    return int(np.argmax(np.log(s[:-1]) - np.log(s[1:])) + 1)


def select_order(candidates: list[Candidate], *, tolerance: float = 0.1, allow_unstable: bool = False):
    """Choose an order from evaluated candidates.

    Parameters
    ----------
    candidates : list of Candidate
    tolerance : float, percentage points of held-out fit given up for a smaller order
    allow_unstable : bool, whether candidates whose subspace A was unstable may be chosen (when they
        were stabilised before scoring); without it an unstable model is chosen only if nothing else is usable

    Returns
    -------
    order : int
    decision : dict, the candidates and the reason, for ``model.decisions``
    """
    pool = [c for c in candidates if c.usable and np.isfinite(c.fit) and (c.stable or allow_unstable)]
    reason = "smallest order within tolerance of the best held-out fit"
    if not pool:
        pool = [c for c in candidates if c.usable and np.isfinite(c.fit)]
        reason = "no stable candidate: best held-out fit among unstable ones"
    if not pool:
        raise ValueError("no usable order candidate")
    best = max(c.fit for c in pool)
    chosen = min(c.order for c in pool if c.fit >= best - tolerance)
    near = sorted(c.order for c in pool if c.fit >= best - tolerance)
    rest = [c.order for c in sorted(pool, key=lambda c: -c.fit) if c.order not in near]
    decision = {
        "chosen": chosen,
        "ranking": near + rest,
        "rule": reason,
        "tolerance_pp": tolerance,
        "best_fit": best,
        "by_aic": min(pool, key=lambda c: c.criterion).order,
        "candidates": [
            {"order": c.order, "heldout_fit": c.fit, "aic": c.criterion, "stable": c.stable,
             "usable": c.usable, "note": c.note}
            for c in candidates
        ],
    }
    return chosen, decision
