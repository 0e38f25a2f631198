"""A measured error bound: how far the flights strayed from the model, as a position and as an input.

Convention: signals are arrays ``(n_samples, n_channels)``; positions and references
in metres; only measured samples count (:attr:`sysid.data.dataset.IOData.measured`).

Two figures per axis, both over the evaluated (held-out and unseen) segments:

- the **simulation error** ``e = y - y_sim``: the measured position minus the model's
  simulation under the same references, from the initial state fitted on the segment
  (what validation's fit grades): its largest magnitude (``max_abs_error``) and its
  99th percentile (``p99_abs_error``) [m];
- the **input disturbance bound** ``w``: the smallest ``||w||_inf`` [m of position
  reference] such that the model driven by ``u + w`` (a disturbance on the position
  references, the velocity feed-forward left as recorded) reproduces every measured
  position within the measurement noise.  Per segment it is the linear program

      minimise   sum_j t_j
      over       x_0, w_0..w_{N-1}, t
      subject to x_{k+1} = A x_k + B (u_k - u0) + B_w w_k
                 |C x_k + D (u_k - u0) + D_w w_k + y0 - y_k| <= eps   (measured k, per axis)
                 |w_{k,j}| <= t_j,   w held constant over blocks of HOLD_S

  solved by HiGHS (:func:`scipy.optimize.linprog`, dual simplex, sparse, on the
  system lifted to the hold, with the response to the references simulated apart),
  one axis block at a time when the model decouples (then each ``t_j`` is that axis's
  own minimum).  Holding ``w`` keeps the program small on a whole flight and errs on
  the safe side: the bound is never below the smallest over all disturbances.  ``eps`` per
  axis is the noise level white Gaussian noise of the segment's own noise estimate
  ``sigma`` exceeds anywhere on the segment with probability :data:`EXCEED_PROBABILITY`
  (``sigma`` from the median absolute second difference of the measured position,
  ``1.4826 MAD / sqrt(6)``: the smooth motion contributes little at mocap rates).
  The bound over the flights is the largest segment's ``w``: one bound all of them are
  consistent with.

A noise-free flight of the model itself gives ``w = 0``; a plant that differs needs a
``w`` that grows with the difference.  ``w`` is what a robust certificate must absorb;
the simulation error is what a margin must cover.
"""

from __future__ import annotations

import math

import numpy as np

EXCEED_PROBABILITY = 0.01
"""Chance that white noise of the estimated level exceeds the tolerance anywhere on a segment."""

HOLD_S = 0.05
"""Each disturbance value is held this long [s] (6 samples at 120 Hz): the bound is the smallest
among such disturbances, so never below the smallest of all (the safe side), and the program
stays small enough to solve on a whole flight."""

PERCENTILE = 99.0
"""The reported percentile of the absolute simulation error [%]."""


# -- the simulation error ------------------------------------------------------------------


def simulation_error_bound(segments, axes=("x", "y", "z"), roles=None) -> dict:
    """Worst and 99th-percentile simulation error per axis over measured samples.

    Parameters
    ----------
    segments : sequence of objects with ``name``, ``y`` (n, p), ``y_sim`` (n, p) [m] and ``measured``
        (n,) bool or None (e.g. :class:`sysid.validation.validate.SegmentEvaluation`)
    axes : sequence of str, output names (p,)
    roles : dict {segment name: role} or None

    Returns
    -------
    dict: per axis {``max_abs_error``, ``p99_abs_error`` [m], ``n_samples``}; ``segments`` (names),
    ``flights`` (dataset ids), ``by_segment`` {name: {axis: max_abs_error}}, ``roles`` if given
    """
    errs = [[] for _ in axes]
    by_segment = {}
    for s in segments:
        e = np.abs(np.asarray(s.y, float) - np.asarray(s.y_sim, float))
        if s.measured is not None:
            e = e[np.asarray(s.measured, bool)]
        by_segment[s.name] = {a: _num(e[:, j].max()) if e.shape[0] else None for j, a in enumerate(axes)}
        for j in range(len(axes)):
            errs[j].append(e[:, j])
    out = {}
    for j, a in enumerate(axes):
        e = np.concatenate(errs[j]) if errs[j] else np.zeros(0)
        out[a] = {
            "max_abs_error": _num(e.max()) if e.size else None,
            "p99_abs_error": _num(np.percentile(e, PERCENTILE)) if e.size else None,
            "n_samples": int(e.size),
        }
    names = [s.name for s in segments]
    out["segments"] = names
    out["flights"] = sorted({n.split(":", 1)[0] for n in names})
    out["by_segment"] = by_segment
    if roles is not None:
        out["roles"] = {n: roles.get(n) for n in names}
    out["method"] = ("measured position minus the model's simulation under the same references, from the initial "
                     "state fitted on each segment; measured samples only")
    return out


# -- the input disturbance bound -----------------------------------------------------------


def noise_level(y, measured=None) -> np.ndarray:
    """Robust white-noise level (p,) [m] of a position record (n, p): ``1.4826 MAD(d2) / sqrt(6)``
    of the second differences over triples of measured samples."""
    y = np.asarray(y, float)
    ok = np.ones(y.shape[0], bool) if measured is None else np.asarray(measured, bool)
    if y.shape[0] < 3:
        return np.zeros(y.shape[1])
    d2 = y[2:] - 2 * y[1:-1] + y[:-2]
    keep = ok[2:] & ok[1:-1] & ok[:-2]
    if not keep.any():
        return np.zeros(y.shape[1])
    d2 = d2[keep]
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return 1.4826 * mad / math.sqrt(6.0)


def tolerance(sigma, n_samples: int, exceed_probability: float = EXCEED_PROBABILITY) -> np.ndarray:
    """``eps = z sigma`` with ``P(max_k |noise_k| > eps) = exceed_probability`` over ``n_samples``."""
    from scipy.stats import norm

    z = float(norm.isf(exceed_probability / (2.0 * max(int(n_samples), 1))))
    return z * np.asarray(sigma, float)


def _blocks(model, pos):
    """(state indices, output rows) of the axis blocks of a model whose A, B_pos, C decompose, else one
    block of everything."""
    from scipy.sparse.csgraph import connected_components

    d = model.discrete
    n, p = d.A.shape[0], d.C.shape[0]
    M = np.zeros((n + p, n + p), bool)
    M[:n, :n] = d.A != 0
    M[n:, :n] = d.C != 0
    for j, c in enumerate(pos):  # the disturbance of axis j enters where its reference does
        M[:n, n + j] |= d.B[:, c] != 0
        M[n + j, n + j] = True
    k, label = connected_components(M | M.T, directed=False)
    out = []
    for c in range(k):
        idx = np.flatnonzero(label == c)
        states = idx[idx < n]
        rows = idx[idx >= n] - n
        if rows.size:
            out.append((states, rows))
    return out


def segment_disturbance_bound(model, u, y, measured=None, *, eps=None,
                              exceed_probability: float = EXCEED_PROBABILITY, hold_s: float = HOLD_S) -> dict:
    """The smallest ``||w||_inf`` per axis for one segment (see the module docstring).

    Parameters
    ----------
    model : StateSpaceModel with a discrete part
    u : ndarray (N, m), the recorded references (the model's inputs) [m, m/s]
    y : ndarray (N, p), measured position [m]; measured : ndarray (N,) bool or None
    eps : array (p,) or None, noise tolerance [m]; None: from :func:`noise_level` and :func:`tolerance`
    hold_s : float, how long each disturbance value is held [s] (at least one sample)

    Returns
    -------
    dict: ``w`` (p,) [m of reference], ``sigma`` (p,) and ``eps`` (p,) [m], ``hold`` [samples],
    ``status`` ('optimal' or the solver's message)
    """
    from scipy import sparse
    from scipy.optimize import linprog

    d = model.discrete
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    N = y.shape[0]
    ok = np.ones(N, bool) if measured is None else np.asarray(measured, bool)
    pos = model.reference_columns() or list(range(d.C.shape[0]))
    sigma = noise_level(y, ok)
    eps = tolerance(sigma, int(ok.sum()), exceed_probability) if eps is None else np.asarray(eps, float)
    r = max(1, int(round(hold_s / model.dt)))
    M = -(-N // r)  # blocks of r samples (the last may be shorter)
    target = y - model.simulate(u)  # what the free response of x0 and the response to w must reproduce
    w = np.zeros(d.C.shape[0])
    status = "optimal"
    k_all = np.arange(N)
    blk, lag = k_all // r, k_all % r
    keep = np.flatnonzero(ok)
    for states, rows in _blocks(model, pos):
        A = d.A[np.ix_(states, states)]
        C = d.C[np.ix_(rows, states)]
        Bw = d.B[np.ix_(states, [pos[j] for j in rows])]
        Dw = d.D[np.ix_(rows, [pos[j] for j in rows])]
        nb, q = len(states), len(rows)
        # lifted: x_{ir+l} = A^l s_i + G_l w_i, G_l = sum_{h<l} A^h Bw; y = C x + Dw w
        Al, Gl = [np.eye(nb)], [np.zeros((nb, q))]
        for _ in range(r):
            Gl.append(A @ Gl[-1] + Bw)
            Al.append(A @ Al[-1])
        CA = np.stack([C @ Al[l] for l in range(r)])  # (r, q, nb)
        CG = np.stack([C @ Gl[l] + Dw for l in range(r)])  # (r, q, q)
        ns, nw = M * nb, M * q
        nv = ns + 2 * nw  # s_i, w_i, and t_i: the bound, one copy per block (no dense column)
        # output rows: one per (measured sample, output of the block)
        kk = np.repeat(keep, q)
        oo = np.tile(np.arange(q), keep.size)
        row = np.arange(kk.size)
        rs = np.repeat(row, nb)
        cs = (blk[kk][:, None] * nb + np.arange(nb)[None, :]).reshape(-1)
        vs = CA[lag[kk], oo].reshape(-1)
        rw = np.repeat(row, q)
        cw = ns + (blk[kk][:, None] * q + np.arange(q)[None, :]).reshape(-1)
        vw = CG[lag[kk], oo].reshape(-1)
        G = sparse.csr_matrix((np.r_[vs, vw], (np.r_[rs, rw], np.r_[cs, cw])), shape=(kk.size, nv))
        tgt = target[kk, rows[oo]]
        tol = eps[rows[oo]]
        # |w_ij| <= t_ij
        zero_s = sparse.csr_matrix((nw, ns))
        Aub = sparse.vstack([G, -G, sparse.hstack([zero_s, sparse.eye(nw), -sparse.eye(nw)]),
                             sparse.hstack([zero_s, -sparse.eye(nw), -sparse.eye(nw)])]).tocsc()
        bub = np.concatenate([tgt + tol, -tgt + tol, np.zeros(2 * nw)])
        # s_{i+1} = A^r s_i + G_r w_i;  t_{i+1} = t_i
        Aeq = beq = None
        if M > 1:
            shift = sparse.eye(M - 1, M, k=1) - sparse.eye(M - 1, M)
            dyn = sparse.hstack([sparse.kron(sparse.eye(M - 1, M, k=1), sparse.eye(nb))
                                 - sparse.kron(sparse.eye(M - 1, M), sparse.csr_matrix(Al[r])),
                                 -sparse.kron(sparse.eye(M - 1, M), sparse.csr_matrix(Gl[r])),
                                 sparse.csr_matrix((nb * (M - 1), nw))])
            same = sparse.hstack([sparse.csr_matrix((q * (M - 1), ns + nw)), sparse.kron(shift, sparse.eye(q))])
            Aeq = sparse.vstack([dyn, same]).tocsc()
            beq = np.zeros(Aeq.shape[0])
        c = np.zeros(nv)
        c[ns + nw:ns + nw + q] = 1.0
        bounds = [(None, None)] * (ns + nw) + [(0.0, None)] * nw
        res = linprog(c, A_ub=Aub, b_ub=bub, A_eq=Aeq, b_eq=beq, bounds=bounds, method="highs-ds")
        if res.status != 0:
            status = res.message
            w[rows] = np.nan
            continue
        w[rows] = np.maximum(res.x[ns + nw:ns + nw + q], 0.0)
    return {"w": w, "sigma": sigma, "eps": eps, "hold": r, "status": status}


def disturbance_bound(model, segments, axes=("x", "y", "z"), *,
                      exceed_probability: float = EXCEED_PROBABILITY) -> dict:
    """The input disturbance bound over ``segments`` (objects with ``name``, ``u``, ``y``, ``measured``).

    Returns
    -------
    dict: per axis {``w`` [m of reference]: the largest segment's bound, ``sigma`` [m]: the noise
    estimate of that segment}; ``by_segment`` {name: {axis: {w, sigma, eps}}}; ``method``; ``units``;
    ``failed`` (segments the solver did not solve, with its message)
    """
    by_segment, failed = {}, {}
    worst = {a: (0.0, 0.0) for a in axes}
    for s in segments:
        r = segment_disturbance_bound(model, s.u, s.y, s.measured, exceed_probability=exceed_probability)
        if r["status"] != "optimal":
            failed[s.name] = str(r["status"])
        by_segment[s.name] = {a: {"w": _num(r["w"][j]), "sigma": _num(r["sigma"][j]), "eps": _num(r["eps"][j])}
                              for j, a in enumerate(axes)}
        for j, a in enumerate(axes):
            if np.isfinite(r["w"][j]) and r["w"][j] >= worst[a][0]:
                worst[a] = (float(r["w"][j]), float(r["sigma"][j]))
    out = {a: {"w": _num(worst[a][0]), "sigma": _num(worst[a][1])} for a in axes}
    out["by_segment"] = by_segment
    out["units"] = "m of position reference"
    out["exceed_probability"] = exceed_probability
    out["method"] = ("smallest ||w||_inf such that the model driven by the references plus w on the position "
                     "references reproduces every measured position within eps = z sigma (sigma: robust noise "
                     "level of the segment from second differences; z: exceeded by white noise with probability "
                     f"{exceed_probability:g} over the segment); linear program per segment (HiGHS); the bound "
                     "is the largest segment's")
    if failed:
        out["failed"] = failed
    return out


def error_bound(result, *, exceed_probability: float = EXCEED_PROBABILITY) -> dict:
    """The metrics.json ``error_bound`` of a :class:`~sysid.validation.validate.ValidationResult`:
    :func:`simulation_error_bound` with ``w`` and ``sigma`` of :func:`disturbance_bound` per axis."""
    axes = tuple(result.outputs)
    out = simulation_error_bound(result.segments, axes, result.split.get("roles"))
    dist = disturbance_bound(result.model, result.segments, axes, exceed_probability=exceed_probability)
    for a in axes:
        out[a]["w"] = dist[a]["w"]
        out[a]["noise_sigma"] = dist[a]["sigma"]
    out["disturbance"] = {k: v for k, v in dist.items() if k not in axes}
    return out


# -- what a bundle carries -----------------------------------------------------------------


def robustness_summary(metrics: dict) -> dict:
    """What the bundle should carry of a validation's ``metrics``: the error bound [m] and ``w``
    [m of reference] per axis, what they were measured on, and the model set's summary.

    Parameters
    ----------
    metrics : dict, the metrics.json content of ``sysid validate``

    Returns
    -------
    dict: ``error_bound`` {axis: {max_abs_error, p99_abs_error, n_samples}} [m]; ``w`` {axis: m};
    ``measured_on`` {evaluated_on, segments, flights}; ``model_set`` (method, n_models, level, pole
    and DC-gain regions) or None when validation made none; ``claim``, the figures in words.

    Raises
    ------
    KeyError
        ``metrics`` holds no ``error_bound`` (a validation from before it was measured).
    """
    eb = metrics["error_bound"]
    axes = [a for a in (metrics.get("fit_percent") or {}) if a in eb] or \
        [a for a, v in eb.items() if isinstance(v, dict) and "max_abs_error" in v]
    bound = {a: {k: eb[a].get(k) for k in ("max_abs_error", "p99_abs_error", "n_samples")} for a in axes}
    w = {a: eb[a].get("w") for a in axes}
    unc = metrics.get("uncertainty") or {}
    model_set = None
    if unc.get("n_models"):
        model_set = {k: unc[k] for k in ("method", "n_models", "dof", "level", "poles", "poles_unit", "dc_gain",
                                         "seed", "block_s") if k in unc}
    words = ", ".join(f"{a} {1e3 * bound[a]['max_abs_error']:.1f} mm" for a in axes
                      if bound[a]["max_abs_error"] is not None)
    wtext = ", ".join(f"{a} {1e3 * w[a]:.1f} mm" for a in axes if w[a] is not None)
    flights = eb.get("flights") or []
    return {
        "error_bound": bound,
        "w": w,
        "w_units": "m of position reference",
        "measured_on": {"evaluated_on": metrics.get("evaluated_on"), "segments": list(eb.get("segments") or []),
                        "flights": list(flights)},
        "model_set": model_set,
        "claim": (f"on {len(flights)} flight(s) the model did not train on ({metrics.get('evaluated_on')}), the measured "
                  f"position stayed within {words} of the model's simulation"
                  + (f", and the model driven by references disturbed by at most {wtext} reproduces every measured "
                     "position within the noise" if wtext else "")),
    }


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None
