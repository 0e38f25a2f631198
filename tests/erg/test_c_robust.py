"""A robust bundle (schema 1.3, sysid.certification.robust) flies unchanged in the C runtime: its
constraints are the tightened ones and its certificates the common P, so erg_init accepts it and
erg_step gives erg.Governor's v on every model of the set, with no violation of the ORIGINAL
geofence under the certified reference disturbance (double and float builds)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.robust_flights import PAPER_2 as FENCE, appendix_set, distances, fly_member

import erg
from helpers import erg_c
from sysid.certification.certificates import CertificateSet
from sysid.certification.lyapunov import SynthesisOptions
from sysid.deploy.bundle import ErgParameters, build_bundle, write_bundle
from sysid.deploy.export_c import header_text

W = 0.02


@pytest.fixture(scope="module")
def robust(tmp_path_factory):
    # the set tests/sysid/certification/test_robust_certificates.py certifies (built once per process)
    case = appendix_set(W)
    model, mset, fence, certs, tight, section = (case[k] for k in ("model", "mset", "fence", "certs", "tight",
                                                                    "section"))
    c = model.continuous
    doc = build_bundle(model, CertificateSet(c.A, c.C, tight, SynthesisOptions(), certs, robust=section),
                       geofence=fence, erg=ErgParameters(delta=0.01, zeta=0.3))
    path = write_bundle(tmp_path_factory.mktemp("robust") / "bundle.json", doc)
    return erg.load_bundle(path), (model,) + mset.models


def test_the_header_export_names_the_tightened_constraints(robust):
    bundle, _ = robust
    text = header_text(bundle)
    assert '#define ERG_SCHEMA_VERSION "1.3.0"' in text and '"reach-x-min"' in text
    assert f"{bundle.walls[0].d!r}" in text  # the net's tightened offset, bit for bit


@pytest.mark.parametrize("requests", [[(-1.0, -1.0, -1.2)], [(0.0, 0.0, -0.9), (-1.0, 1.2, -0.9)]])
def test_c_flies_every_model_of_the_set_like_python_and_inside_the_geofence(robust, lib, lib_float, requests):
    bundle, members = robust
    walls = [(w["c"], w["d"]) for w in FENCE["walls"]]
    cyls = [(c["center"], c["radius"]) for c in FENCE["cylinders"]]
    for i, m in enumerate(members):
        kw = dict(w=[W] * 3, seconds_each=6.0, seed=i, direction=(-1.0, -1.0, 0.0) if len(requests) == 1 else None)
        p_py, v_py = fly_member(erg.Governor(bundle), m, requests, **kw)
        p_c, v_c = fly_member(erg_c.CGovernor(bundle, lib), m, requests, **kw)
        p_f, _ = fly_member(erg_c.CGovernor(bundle, lib_float), m, requests, **kw)
        assert np.max(np.abs(v_c - v_py)) <= 1e-9
        assert np.max(np.abs(v_py[-1] - v_py[0])) > 0.3  # it flew somewhere
        for p in (p_py, p_c, p_f):
            assert distances(p, walls, cyls).min() > 0.0
