"""Automatic order selection: singular values, an information criterion and held-out fit.

With step-like inputs the singular-value gap of the subspace step is not a
reliable order indicator (it vanishes or points at the wrong order), so the
decision is made on what matters -- the simulation fit on data the candidate
was not fitted on -- with the gap and the information criterion reported
beside it.  Rule: among usable candidates (stable, or stabilised when that is
enabled), take the smallest order whose held-out fit is within ``tolerance``
percentage points of the best.

A candidate's held-out fit (:func:`heldout_fit`) is the fit of its simulation from the
least-squares initial state of the held-out segment, from one recursive filter per mode
over the segment: the cost of scoring a candidate is that of one pass over the held-out
samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter


@dataclass(frozen=True)
class Candidate:
    """One candidate order.

    Attributes
    ----------
    order : int
    fit : float, held-out simulation fit [%] (mean over outputs; NaN if not evaluated)
    criterion : float, Akaike information criterion on the fitting data (lower is better; NaN when
        the candidate was scored without a pass over the fitting data: no ``by_aic`` then)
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


HELDOUT_DECAY = 1e-20
"""The free response counts for the initial state until every mode has decayed by this factor."""


def heldout_fit(A, B, C, D, c, u, y, modal=None) -> np.ndarray:
    """Fit per output [%] (:func:`nrmse_fit`) of the model ``(A, B, C, D, c)`` on a held-out segment,
    simulated from the segment's least-squares initial state.

    The same numbers as ``nrmse_fit(y, fitted_response(A, B, C, D, c, u, y)[1])``
    (:func:`sysid.identification.bdx0.fitted_response`), computed on the modal form: every mode's
    forced response is one first- or second-order recursion over the whole segment (the inputs
    mixed into the mode first, so the filters do not grow with the inputs), and the initial state
    is fitted on the samples before every mode has decayed by ``HELDOUT_DECAY`` (the rest carry no
    free response).  An ill-conditioned eigenbasis falls back to ``fitted_response``.

    Parameters
    ----------
    A : (n, n), B : (n, m), C : (p, n), D : (p, m), c : (p,), discrete model with output intercept
    u : ndarray (N, m), y : ndarray (N, p), the held-out segment
    modal : the modal form of ``(A, C)`` (:func:`sysid.identification.bdx0.modal_form`), optional:
        its eigendecomposition is taken instead of computing it again

    Returns
    -------
    ndarray (p,), NaN for a constant output
    """
    A, B, C, D = (np.asarray(M, float) for M in (A, B, C, D))
    u, y = np.asarray(u, float), np.asarray(y, float)
    if modal is not None and modal.ok:  # the same decomposition, well conditioned
        lam, V, Vi = modal.eig
    else:
        lam, V = np.linalg.eig(A)
        if not (np.all(np.isfinite(V)) and np.linalg.cond(V) < 1e8):
            from sysid.identification.bdx0 import fitted_response

            return nrmse_fit(y, fitted_response(A, B, C, D, c, u, y)[1])
        Vi = np.linalg.inv(V)
    G, H = Vi @ B, C @ V  # modal input gains (n, m) and output weights (p, n)
    (N, m), n, p = u.shape, A.shape[0], C.shape[0]
    uT = np.ascontiguousarray(u.T)  # (m, N): one contiguous row per input
    y_hat = np.empty((p, N))  # one contiguous row per output
    y_hat[:] = np.asarray(c, float)[:, None]
    if np.any(D):
        y_hat += D @ uT
    for a in np.flatnonzero(lam.imag >= 0):
        z, h = lam[a], H[:, a]
        if z.imag == 0:  # x[k+1] = z x[k] + g[k]
            x = lfilter([0.0, 1.0], [1.0, -z.real], G[a].real @ uT)
            for i in range(p):
                y_hat[i] += h[i].real * x
            continue
        # a pair adds 2 Re(h x), x = (q^-1 - conj(z) q^-2) / |1 - z q^-1|^2 g: real recursions of Re g, Im g
        den = [1.0, -2.0 * z.real, abs(z) ** 2]
        hr, hi = 2.0 * h.real, 2.0 * h.imag
        num_r = np.stack([np.zeros(p), hr, -hr * z.real - hi * z.imag], axis=1)  # (p, 3): on Re g
        num_i = np.stack([np.zeros(p), hi, hr * z.imag - hi * z.real], axis=1)  # (p, 3): on Im g
        if m == 1:  # g = G[a] u: one recursion of u per output
            for i in range(p):
                y_hat[i] += lfilter(G[a, 0].real * num_r[i] - G[a, 0].imag * num_i[i], den, uT[0])
            continue
        gr, gi = G[a].real @ uT, G[a].imag @ uT
        for i in range(p):
            y_hat[i] += lfilter(num_r[i], den, gr)
            y_hat[i] -= lfilter(num_i[i], den, gi)
    rho = float(np.max(np.abs(lam)))
    K = N if rho >= 1.0 else 1 if rho == 0.0 else min(N, int(np.ceil(np.log(HELDOUT_DECAY) / np.log(rho))) + 1)
    k = np.arange(K, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        powers = np.exp(k[:, None] * np.log(lam.astype(complex))[None, :])  # (K, n): lam^k
    powers[:, lam == 0] = (k == 0)[:, None]
    O = np.real((powers[:, None, :] * H[None]).reshape(K * p, n) @ Vi).reshape(K, p, n)  # C A^k: one product
    yT = np.ascontiguousarray(y.T)
    x0, *_ = np.linalg.lstsq(O.reshape(-1, n), (yT[:, :K] - y_hat[:, :K]).T.reshape(-1), rcond=1e-12)
    y_hat[:, :K] += (O @ x0).T
    # nrmse_fit on the (p, N) rows
    e = np.linalg.norm(yT - y_hat, axis=1)
    d = np.linalg.norm(yT - yT.mean(axis=1, keepdims=True), axis=1)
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
    aics = [c for c in pool if np.isfinite(c.criterion)]
    rest = [c.order for c in sorted(pool, key=lambda c: -c.fit) if c.order not in near]
    decision = {
        "chosen": chosen,
        "ranking": near + rest,
        "rule": reason,
        "tolerance_pp": tolerance,
        "best_fit": best,
        "by_aic": min(aics, key=lambda c: c.criterion).order if aics else None,
        "candidates": [
            {"order": c.order, "heldout_fit": c.fit, "aic": c.criterion, "stable": c.stable,
             "usable": c.usable, "note": c.note}
            for c in candidates
        ],
    }
    return chosen, decision
