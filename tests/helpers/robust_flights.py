"""Closed-loop flights of a governor on each model of a set, with a bounded reference disturbance.

The plant is a model of the set in its own basis (deviation form, its own offsets), driven by the
governor's ``v`` plus a disturbance ``w(t)`` held for ``hold`` seconds at a corner of the box
``|w_k| <= w_k`` (random, seeded) or fixed (``direction``); the governor measures the plant's
position and velocity exactly (the claim does not cover the estimator).  Exact discretisation in
the modal basis at ``h``.
"""

from __future__ import annotations

import functools

import numpy as np

PAPER_2 = {"walls": [{"name": "net", "c": [1.0, 1.0, 0.0], "d": 1.0}],
           "cylinders": [{"name": "pipe", "center": [-0.6, 0.6], "radius": 0.045}], "start": [0.0, 0.0, 0.0]}
"""The seed paper's scenario 2 geofence (PAPER_NOTES.md), starting at the origin."""


@functools.lru_cache(maxsize=None)
def appendix_set(w: float = 0.02) -> dict:
    """The seed paper's appendix model flown on five 30 s step flights at 40 Hz (2 mm noise,
    tests/helpers/validation_data.py), identified (decoupled, 6 states, horizon 10), its
    leave-one-flight-out set, and :data:`PAPER_2` certified robustly for the set and ``w`` [m] per axis.

    Once per process (tests/sysid/certification/test_robust_certificates.py and tests/erg/test_c_robust.py
    read the same set): ``flights``, ``model``, ``mset``, ``fence``, ``certs``, ``tight``, ``section``.
    Callers read them, never change them (the dict and ``section`` are shared)."""
    from sysid.certification.geofence import parse_geofence
    from sysid.certification.stage import certify_robust
    from sysid.identification.identify import identify
    from sysid.identification.uncertainty import model_set

    from .validation_data import appendix_dataset

    flights = [appendix_dataset(i, n_segments=1, segment_s=30.0, dt=1.0 / 40.0, name="s0", noise=2e-3)
               for i in range(5)]
    model = identify(flights, order=6, structure="decoupled", horizon=10)
    mset = model_set(flights, model)
    fence = parse_geofence(PAPER_2, source="paper-2")
    certs, tight, section = certify_robust(mset, fence, [w] * 3)
    return dict(flights=flights, model=model, mset=mset, fence=fence, certs=tuple(certs), tight=tight,
                section=section)


def fly_member(governor, model, requests, *, w, h=1.0 / 120.0, seconds_each=12.0, hold=0.5, seed=0,
               direction=None, start=(0.0, 0.0, 0.0)):
    """Positions (k, 3) [m] and applied references (k, 3) of ``governor`` (``reset``, ``step``) flying
    ``requests`` [(3,), ...] in turn on ``model`` (a StateSpaceModel with 3 position inputs)."""
    c = model.continuous
    A, B, C = (np.asarray(M, float) for M in (c.A, c.B, c.C))
    D = np.asarray(c.D, float)
    u0 = np.asarray(model.u0, float)
    y0 = np.asarray(model.y0, float)
    G = C @ -np.linalg.solve(A, B) + D
    start = np.asarray(start, float)
    v = np.linalg.solve(G, start - y0) + u0
    x = -np.linalg.solve(A, B @ (v - u0))
    lam, W = np.linalg.eig(A)
    Wi = np.linalg.inv(W)
    WiB = Wi @ B
    ed = np.exp(lam * h)
    rng = np.random.default_rng(seed)
    w = np.asarray(w, float)
    governor.reset(v)
    ps, vs = [], []
    k_hold = max(1, int(round(hold / h)))
    dist = np.zeros(3)
    k = 0
    for p_des in requests:
        for _ in range(int(seconds_each / h)):
            if k % k_hold == 0:
                dist = w * (np.asarray(direction, float) if direction is not None
                            else rng.choice([-1.0, 1.0], size=3))
            u = v + dist - u0
            p = C @ x + D @ u + y0
            pdot = C @ (A @ x + B @ u)
            v = np.asarray(governor.step(np.concatenate([p, pdot]), np.asarray(p_des, float), h), float)
            ps.append(p)
            vs.append(v)
            u = v + dist - u0
            x = (W @ (ed * (Wi @ x) + (ed - 1.0) / lam * (WiB @ u))).real
            k += 1
    return np.array(ps), np.array(vs)


def distances(p, walls, cylinders) -> np.ndarray:
    """Signed distances (k, m) [m] of positions (k, 3) to walls ``(c, d)`` then cylinders ``(center, r)``."""
    out = [(p @ (np.asarray(c, float) / np.linalg.norm(c))) + d / np.linalg.norm(c) for c, d in walls]
    out += [np.hypot(p[:, 0] - ce[0], p[:, 1] - ce[1]) - r for ce, r in cylinders]
    return np.stack(out, axis=1)
