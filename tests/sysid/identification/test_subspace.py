"""The subspace step (:mod:`sysid.identification.subspace`)."""

from __future__ import annotations

import numpy as np

from sysid.identification.subspace import RANK_TOLERANCE, _rank


def test_the_future_inputs_rank_is_the_singular_values_rank(rng):
    """The subspace step's rank of the future inputs' triangular factor (its inverse's bound when
    that proves full rank, else the singular values) is the count of singular values above the
    tolerance, for full, deficient, barely full and barely deficient factors."""
    def svd_rank(R):
        s = np.linalg.svd(R, compute_uv=False)
        return int(np.sum(s > RANK_TOLERANCE * s.max()))

    for k in (1, 7, 49, 101):
        Q1, _ = np.linalg.qr(rng.normal(size=(k, k)))
        Q2, _ = np.linalg.qr(rng.normal(size=(k, k)))
        for smallest in (1.0, 1e-3, 1e-9, 3e-10, 1e-11, 0.0):
            s = np.geomspace(1.0, max(smallest, 1e-300), k) if k > 1 else np.array([max(smallest, 1e-300)])
            s[-1] = smallest
            R = np.linalg.qr(Q1 @ np.diag(s) @ Q2, mode="r")
            assert _rank(R) == svd_rank(R), (k, smallest)
