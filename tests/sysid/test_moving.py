"""The derived speed bound of a moving obstacle (sysid.certification.moving): its invariants on the appendix model."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.safety_study import PAPER_A, PAPER_B, PAPER_C, PAPER_D
from sysid.deploy.inprocess import certified_bundle
from sysid.certification.families import with_families
from sysid.certification.moving import pursuit_constants, speed_bound, sustainable


@pytest.fixture(scope="module")
def bundle_and_P():
    b = with_families(certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=[]), families=("cylinder",))
    return b, b.families[0].P


def test_constants_of_the_appendix_model(bundle_and_P):
    b, P = bundle_and_P
    k = pursuit_constants(b, P)
    assert k["g"] == pytest.approx(0.8817, abs=1e-3)  # the smaller horizontal DC gain (PAPER_NOTES)
    G = P - b.C[:2].T @ b.C[:2]
    assert k["q"] <= 1.0 + 1e-9 and np.min(np.linalg.eigvalsh(G)) >= -1e-7  # the cover makes q <= 1
    assert k["l"] > 0


def test_bound_is_the_edge_of_the_sustainable_speeds(bundle_and_P):
    b, P = bundle_and_P
    s = speed_bound(b, P, 0.1)
    args = (0.1, pursuit_constants(b, P), b.kappa, b.zeta, b.delta)
    assert 0.0 < s < 1.0
    assert sustainable(0.98 * s, *args) and not sustainable(1.02 * s, *args)


def test_bound_falls_with_the_reaction_time_and_the_pull_of_the_request(bundle_and_P):
    b, P = bundle_and_P
    taus = [0.0, 0.1, 1.0, 2.0, 3.0, 5.0]  # up to ~1 s the retreat speed binds, beyond it the jump at a fix
    bounds = [speed_bound(b, P, t) for t in taus]
    assert all(x >= y for x, y in zip(bounds, bounds[1:])) and bounds[0] > 1.5 * bounds[-1]
    pulls = [speed_bound(b, P, 0.1, attraction=a) for a in (0.0, 0.5, 1.0)]
    assert pulls[0] > pulls[1] > pulls[2]
