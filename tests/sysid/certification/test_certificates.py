"""Tests of sysid.certification.certificates: independent checks, certify, certificates.json, Gamma."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import example, given, settings, strategies as st

from sysid.certification.certificates import (
    CertificatesFormatError,
    certify,
    check_certificate,
    cover_for,
    cylinder_gamma,
    read_certificates,
    wall_gamma,
    write_certificates,
)
from sysid.errors import InfeasibleSynthesis
from sysid.certification.geofence import Cylinder, Geofence, Wall
from sysid.certification.lyapunov import SynthesisOptions

PAPER2 = Geofence(
    walls=(Wall("net", (1.0, 1.0, 0.0), 1.0),),
    cylinders=(Cylinder("pipe", (-0.6, 0.6), 0.045),),
)


def random_system(rng, n, structure):
    """A random Hurwitz A (n, n) and output matrix C (3, n)."""
    if structure == "blocks":  # per-axis 2x2 blocks in the [p; p_dot] basis
        A = np.zeros((6, 6))
        for i in range(3):
            wn, zeta = rng.uniform(0.5, 3.0), rng.uniform(0.2, 1.5)
            A[i, 3 + i] = 1.0
            A[3 + i, i], A[3 + i, 3 + i] = -wn**2, -2 * zeta * wn
        return A, np.hstack([np.eye(3), np.zeros((3, 3))])
    M = rng.normal(size=(n, n))
    A = M - (np.max(np.linalg.eigvals(M).real) + rng.uniform(0.1, 2.0)) * np.eye(n)
    C = rng.normal(size=(3, n))
    return A, C


def random_walls(rng, k):
    return tuple(Wall(f"w{i}", tuple(rng.normal(size=3)), float(rng.uniform(0.1, 3.0))) for i in range(k))


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(4, 6),
    structure=st.sampled_from(["blocks", "dense"]),
    objective=st.sampled_from(["trace", "logdet", "lyapunov"]),
)
def test_random_stable_systems_give_checked_certificates(seed, n, structure, objective):
    rng = np.random.default_rng(seed)
    A, C = random_system(rng, n, structure)
    fence = Geofence(walls=random_walls(rng, 2), cylinders=(Cylinder("o", (5.0, 5.0), 0.1),))
    certs = certify(A, C, fence, SynthesisOptions(objective))
    assert [c.name for c in certs] == ["w0", "w1", "o"]
    for cert, con in zip(certs, fence.constraints):
        # independent re-check from scratch with numpy
        G = cover_for(C, con)
        P = cert.P
        assert np.max(np.linalg.eigvalsh(A.T @ P + P @ A)) <= cert.checks["tolerance"]
        assert np.min(np.linalg.eigvalsh(P - G.T @ G)) >= -cert.checks["tolerance"]
        np.linalg.cholesky(P)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), objective=st.sampled_from(["trace", "logdet", "lyapunov"]))
@example(seed=3_249_887_060, objective="logdet")  # a dense 6-state A whose unscaled logdet SDP no solver finished
def test_wall_gamma_level_set_never_crosses_the_wall(seed, objective):
    rng = np.random.default_rng(seed)
    A, C = random_system(rng, int(rng.integers(4, 7)), str(rng.choice(["blocks", "dense"])))
    n = A.shape[0]
    x_bar = rng.normal(size=n)
    c = rng.normal(size=3)
    c_hat = c / np.linalg.norm(c)
    offset = rng.normal(size=3)
    # wall placed so that the equilibrium is admissible, at a random distance
    d_hat = -(c_hat @ (C @ x_bar + offset)) + rng.uniform(0.01, 2.0)
    wall = Wall("w", tuple(c), float(d_hat * np.linalg.norm(c)))
    (cert,) = certify(A, C, Geofence(walls=(wall,), cylinders=()), SynthesisOptions(objective))
    P = cert.P
    gamma = wall_gamma(P, C, wall, x_bar, offset)
    assert gamma > 0
    L = np.linalg.cholesky(P)
    u = rng.normal(size=(n, 400))
    u /= np.linalg.norm(u, axis=0)
    cx = C.T @ c_hat
    touching = -np.linalg.solve(P, cx)
    touching /= np.sqrt(touching @ P @ touching)
    dirs = np.hstack([np.linalg.solve(L.T, u), touching[:, None]])  # (x-x_bar)^T P (x-x_bar) = 1
    points = x_bar[:, None] + np.sqrt(gamma) * dirs
    assert np.allclose(np.einsum("ij,ik,kj->j", dirs, P, dirs), 1.0)
    margins = c_hat @ (C @ points + offset[:, None]) + wall.d_hat
    assert np.min(margins) >= -1e-9
    assert margins[-1] == pytest.approx(0.0, abs=1e-7)  # Gamma is the largest such level


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), objective=st.sampled_from(["trace", "logdet", "lyapunov"]))
def test_cylinder_gamma_level_set_never_enters_the_cylinder(seed, objective):
    rng = np.random.default_rng(seed)
    A, C = random_system(rng, int(rng.integers(4, 7)), str(rng.choice(["blocks", "dense"])))
    n = A.shape[0]
    x_bar = rng.normal(size=n)
    p_bar = C @ x_bar
    radius = float(rng.uniform(0.01, 0.5))
    angle = rng.uniform(0, 2 * np.pi)
    gap = rng.uniform(0.01, 1.0)
    center = p_bar[:2] - (radius + gap) * np.array([np.cos(angle), np.sin(angle)])
    cyl = Cylinder("o", (float(center[0]), float(center[1])), radius)
    (cert,) = certify(A, C, Geofence(walls=(), cylinders=(cyl,)), SynthesisOptions(objective))
    gamma = cylinder_gamma(cert.P, C, cyl, x_bar)
    assert gamma > 0
    u = rng.normal(size=(n, 400))
    u /= np.linalg.norm(u, axis=0)
    points = x_bar[:, None] + np.sqrt(gamma) * np.linalg.solve(np.linalg.cholesky(cert.P).T, u)
    xy = (C @ points)[:2] - center[:, None]
    assert np.min(np.hypot(xy[0], xy[1])) >= radius - 1e-9


def test_gamma_is_zero_for_an_inadmissible_equilibrium(paper_model):
    A, _, C, _ = paper_model
    (cert,) = certify(A, C, Geofence(walls=PAPER2.walls, cylinders=()))
    x_bar = np.array([-1.0, -1.0, 0.0, 0.0, 0.0, 0.0])
    assert wall_gamma(cert.P, C, PAPER2.walls[0], x_bar) == 0.0
    inside = np.array([-0.6, 0.61, 0.0, 0.0, 0.0, 0.0])
    assert cylinder_gamma(cert.P, C, PAPER2.cylinders[0], inside) == 0.0


def test_failing_certificate_is_an_error(paper_model):
    A, _, C, _ = paper_model
    G = cover_for(C, PAPER2.walls[0])
    with pytest.raises(InfeasibleSynthesis, match="'net' fails its check"):
        check_certificate(A, np.eye(6) * 0.1, G, "net")
    with pytest.raises(InfeasibleSynthesis, match="A\\^T P \\+ P A"):
        check_certificate(-A, np.eye(6) * 10, G, "net")


def test_cylinders_share_one_solve_and_certify_paper_geofence(paper_model):
    A, _, C, _ = paper_model
    fence = Geofence(walls=PAPER2.walls, cylinders=PAPER2.cylinders + (Cylinder("b", (2.0, 2.0), 0.3),))
    certs = certify(A, C, fence)
    assert [c.kind for c in certs] == ["wall", "cylinder", "cylinder"]
    np.testing.assert_array_equal(certs[1].P, certs[2].P)


def test_certificates_json_round_trip_and_tampering(tmp_path, paper_model):
    A, _, C, _ = paper_model
    options = SynthesisOptions("trace")
    certs = certify(A, C, PAPER2, options)
    path = write_certificates(tmp_path / "certificates.json", A, C, PAPER2, options, certs)
    back = read_certificates(path)
    assert back.geofence == PAPER2
    assert back.options.objective == "trace"
    for a, b in zip(certs, back.certificates):
        np.testing.assert_array_equal(a.P, b.P)
        assert a.checks == b.checks
    doc = json.loads(path.read_text())
    assert [e["name"] for e in doc["certificates"]] == ["net", "pipe"]
    assert set(doc["certificates"][0]["checks"]) == {
        "lyapunov_max_eig", "cover_min_eig", "P_min_eig", "symmetry_error", "tolerance"}
    doc["certificates"][0]["P"][0][0] = 0.01  # no longer covers the wall
    path.write_text(json.dumps(doc))
    with pytest.raises(InfeasibleSynthesis, match="'net'"):
        read_certificates(path)
    path.write_text("{")
    with pytest.raises(CertificatesFormatError, match="not valid JSON"):
        read_certificates(path)
    path.write_text(json.dumps({"format": "other"}))
    with pytest.raises(CertificatesFormatError, match="not a sysid-certificates"):
        read_certificates(path)
