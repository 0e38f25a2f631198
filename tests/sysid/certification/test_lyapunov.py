"""Tests of sysid.certification.lyapunov: the SDPs, the paper's appendix, polishing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sysid.certification.certificates import check_certificate, check_values
from sysid.errors import InfeasibleSynthesis
from sysid.certification.lyapunov import (
    SynthesisOptions,
    cylinder_cover,
    polish,
    synthesize,
    wall_cover,
)
from helpers.paper import PAPER_PW  # tests/helpers/paper.py: paper appendix P_w

NET = np.array([1.0, 1.0, 0.0])  # paper wall px + py + 1 >= 0


def test_trace_reproduces_appendix_pw(paper_model):
    A, _, C, _ = paper_model
    P = synthesize(A, wall_cover(C, NET), SynthesisOptions("trace"))
    assert np.max(np.abs(P - PAPER_PW)) < 1e-3
    check_certificate(A, P, wall_cover(C, NET))


def test_unnormalised_normal_does_not_cover_appendix_pw(paper_model):
    # PAPER_NOTES: with the raw c the appendix P_w is infeasible.
    A, _, C, _ = paper_model
    G = (C.T @ NET)[None, :]
    assert check_values(A, PAPER_PW, G)["cover_min_eig"] < -0.5


@pytest.mark.parametrize("objective", ["logdet", "lyapunov"])
def test_other_objectives_are_valid_and_differ(paper_model, objective):
    A, _, C, _ = paper_model
    G = wall_cover(C, NET)
    P = synthesize(A, G, SynthesisOptions(objective))
    checks = check_certificate(A, P, G)
    assert checks["lyapunov_max_eig"] <= checks["tolerance"]
    assert checks["cover_min_eig"] >= -checks["tolerance"]
    assert np.max(np.abs(P - PAPER_PW)) > 1e-2


def test_logdet_is_bounded_along_unconstrained_directions(paper_model):
    A, _, C, _ = paper_model
    for eps in (1e-3, 1e-2):
        P = synthesize(A, wall_cover(C, NET), SynthesisOptions("logdet", eps=eps))
        assert np.min(np.linalg.eigvalsh(P)) == pytest.approx(eps, rel=1e-2)


def test_lyapunov_objective_is_scaled_lyapunov_solution(paper_model):
    A, _, C, _ = paper_model
    G = wall_cover(C, NET)
    P = synthesize(A, G, SynthesisOptions("lyapunov"))
    # A^T P + P A = -s I for the scale s, and the cover is tight
    L = A.T @ P + P @ A
    s = -L[0, 0]
    assert s > 0
    assert np.allclose(L, -s * np.eye(6), atol=1e-9)
    assert np.min(np.linalg.eigvalsh(P - G.T @ G)) == pytest.approx(0.0, abs=1e-9)


def test_cylinder_cover_is_every_horizontal_direction(paper_model):
    A, _, C, _ = paper_model
    G = cylinder_cover(C)
    P = synthesize(A, G, SynthesisOptions("trace"))
    bound = check_certificate(A, P, G)["cover_min_eig"]
    worst = min(
        np.min(np.linalg.eigvalsh(P - np.outer(C.T @ n, C.T @ n)))
        for n in (np.array([np.cos(t), np.sin(t), 0.0]) for t in np.linspace(0, np.pi, 181))
    )
    assert worst >= bound - 1e-12
    assert worst >= -1e-9


def test_unstable_model_is_refused(paper_model):
    A, _, C, _ = paper_model
    with pytest.raises(InfeasibleSynthesis, match="not Hurwitz"):
        synthesize(A + 2 * np.eye(6), wall_cover(C, NET))


def test_polish_refuses_a_far_from_feasible_matrix(paper_model):
    A, _, C, _ = paper_model
    with pytest.raises(InfeasibleSynthesis, match="not positive definite"):
        polish(A, wall_cover(C, NET), np.zeros((6, 6)))


def test_unknown_objective(paper_model):
    A, _, C, _ = paper_model
    with pytest.raises(ValueError, match="unknown objective"):
        synthesize(A, wall_cover(C, NET), SynthesisOptions("volume"))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), objective=st.sampled_from(["trace", "logdet", "lyapunov"]))
def test_polish_result_passes_check(seed, objective):
    rng = np.random.default_rng(seed)
    n = 4
    M = rng.normal(size=(n, n))
    A = M - (np.max(np.linalg.eigvals(M).real) + rng.uniform(0.2, 2.0)) * np.eye(n)
    C = rng.normal(size=(3, n))
    G = wall_cover(C, rng.normal(size=3))
    P = synthesize(A, G, SynthesisOptions(objective))
    checks = check_values(A, P, G)
    assert checks["lyapunov_max_eig"] <= 0.0
    assert checks["cover_min_eig"] >= 0.0


def test_polish_refuses_a_large_repair(paper_model):
    A, _, C, _ = paper_model
    with pytest.raises(InfeasibleSynthesis, match="did not converge"):
        polish(A, wall_cover(C, NET), 0.1 * np.eye(6))


def test_polish_repairs_a_small_violation(paper_model):
    A, _, C, _ = paper_model
    G = wall_cover(C, NET)
    P = synthesize(A, G, SynthesisOptions("trace"))
    bad = P - 1e-7 * np.eye(6)  # violates the cover by ~1e-7
    assert np.min(np.linalg.eigvalsh(bad - G.T @ G)) < 0
    fixed = polish(A, G, bad)
    checks = check_values(A, fixed, G)
    assert checks["cover_min_eig"] >= 0 and checks["lyapunov_max_eig"] <= 0
    assert np.max(np.abs(fixed - P)) < 1e-5


# ../shared/PAPER_NOTES.md: "min log det differs (xx entry 0.531 vs 0.509)".
PAPER_NOTES_LOGDET_PXX = 0.531


def test_logdet_with_small_eps_matches_the_notes(paper_model):
    A, _, C, _ = paper_model
    P = synthesize(A, wall_cover(C, NET), SynthesisOptions("logdet", eps=1e-6))
    assert P[0, 0] == pytest.approx(PAPER_NOTES_LOGDET_PXX, abs=1e-3)
    assert abs(P[0, 0] - PAPER_PW[0, 0]) > 0.02


def test_a_balanced_basis_is_tried_last_and_its_certificate_holds_in_the_models_basis(monkeypatch):
    """When the SDP fails as given and rescaled, it is solved in a balanced diagonal basis; the P taken
    back (D P' D) is a certificate of the model itself.  (An 11-state delay-auto plant of the
    Crazyflie-class flights failed with both solvers on 2 of 7 walls until then.)"""
    import numpy as np
    from helpers.paper import PAPER_A, PAPER_C

    from sysid.certification import lyapunov
    from sysid.certification.certificates import check_certificate
    from sysid.certification.lyapunov import SynthesisOptions, wall_cover
    from sysid.errors import InfeasibleSynthesis

    t = np.logspace(-2, 2, 6)
    A = (PAPER_A / t[None, :]) * t[:, None]  # the paper model in a badly scaled basis: T A T^-1
    G = wall_cover(PAPER_C / t[None, :], np.array([1.0, 1.0, 0.0]))
    real = lyapunov._solve
    tried = []

    def only_balanced(A_, Ahat, G_, options, errors, label, **kw):
        tried.append(label)
        if "balanced" not in label:
            raise InfeasibleSynthesis("no solver succeeded")
        return real(A_, Ahat, G_, options, errors, label, **kw)

    monkeypatch.setattr(lyapunov, "_solve", only_balanced)
    P = lyapunov.synthesize(A, G, SynthesisOptions())
    assert tried == ["", " (A scaled to unit norm)", " (balanced basis)"]
    check_certificate(A, P, G, "wall")  # in the model's own basis
