"""Lyapunov matrices for geofence constraints (semidefinite programs, cvxpy).

For a stable continuous model ``x_dot = A x + B v`` every ``P = P^T > 0`` with
``A^T P + P A <= 0`` makes the level sets of ``V = (x - x_bar)^T P (x - x_bar)``
invariant.  Scaling ``P`` does not change those sets, so each problem fixes the
scale with a *cover* constraint ``P >= G^T G``:

- wall ``c . p + d >= 0``: ``G = c_x^T`` (1, n) with ``c_x = C^T c / ||c||``
  (normalised normal; with the raw ``c`` the paper's appendix P_w is infeasible);
- vertical cylinder: a single P serves every horizontal unit normal
  ``n = (n_x, n_y, 0)``.  ``P >= C^T n n^T C`` for all such n is equivalent to
  ``x^T P x >= max_n (n^T C_xy x)^2 = ||C_xy x||^2`` for all x, i.e. to
  ``P >= C_xy^T C_xy`` with ``C_xy = C[:2]`` (2, n).  Since the cover matrix is
  the same for every cylinder, one P serves all of them.

``P > 0`` is imposed as ``P >= eps I``.

An SDP solution satisfies its constraints only to the solver's tolerance
(violations of ~1e-9 to 1e-5).  It is therefore *polished* (:func:`polish`):
``P <- P + tau P_L`` with ``A^T P_L + P_L A = -I`` and the smallest
``tau >= 0`` giving ``A^T P + P A <= 0``, then ``P <- s P`` with the smallest
``s >= 1`` giving ``P >= G^T G``.  A relative change above ``MAX_POLISH``
(1 %: the certificate stays valid, at most 1 % more conservative) means the
solver did not converge: that result is rejected and the same problem is tried
with ``A / ||A||_2`` (the same feasible set; it rescues stiff models), then in a
balanced basis, then all three with SCS, then :class:`InfeasibleSynthesis`.

Objectives
----------
trace
    ``min trace(P)``.  With the normalised wall normal this reproduces the
    paper's appendix P_w (see ``../shared/PAPER_NOTES.md``).
logdet
    The paper's eq. (10) intent: the largest invariant ellipsoid
    ``{x^T P x <= 1}`` inside the constraint, ``max log det Q`` with ``Q = P^-1``
    s.t. ``A Q + Q A^T <= 0``, ``G Q G^T <= I`` (the cover constraint, by a
    Schur complement).  As printed it is unbounded along unconstrained
    directions (P -> 0 along z for a vertical wall); it is made well posed by
    the same bound ``P >= eps I`` (``Q <= I / eps``), which caps P from below
    exactly along those directions (P equals eps there).  Its default eps is
    1e-3, chosen by measurement: the eigenvalues of Q span ``[~0.1, 1/eps]``
    and on 300 random Hurwitz 4-6 state models with 2 walls and a cylinder
    Clarabel + SCS failed 3 times at eps = 1e-4 and never at 1e-3.  The price:
    on the appendix model and the paper's wall the bound also pulls the
    constrained block (P_xx = 0.5417 at eps = 1e-3 vs 0.5313 for every eps in
    [1e-6, 1e-4]); pass a smaller eps for the sharper ellipsoid.
lyapunov
    The paper's choice for obstacles: ``P0`` solves ``A^T P0 + P0 A + I = 0``
    and ``P = s P0`` with the smallest ``s`` satisfying the cover constraint,
    ``s = lambda_max(G P0^-1 G^T)``.  No SDP is needed.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from sysid.errors import InfeasibleSynthesis

OBJECTIVES = ("trace", "logdet", "lyapunov")
MAX_POLISH = 1e-2
DEFAULT_EPS = {"trace": 1e-6, "logdet": 1e-3, "lyapunov": 1e-6}


@dataclass(frozen=True)
class SynthesisOptions:
    """Options of the synthesis.

    Attributes
    ----------
    objective : {"trace", "logdet", "lyapunov"}
    eps : float or None, lower eigenvalue bound of P (``P >= eps I``) [units of P];
        None selects ``DEFAULT_EPS[objective]``
    solver : str, cvxpy solver tried first ("CLARABEL"); SCS is the fallback
    """

    objective: str = "trace"
    eps: float | None = None
    solver: str = "CLARABEL"

    @property
    def eps_value(self) -> float:
        """The eps in force."""
        return float(DEFAULT_EPS.get(self.objective, 1e-6) if self.eps is None else self.eps)


def wall_cover(C: np.ndarray, c) -> np.ndarray:
    """Cover matrix ``G = (C^T c / ||c||)^T`` of a wall, shape (1, n).

    Parameters
    ----------
    C : ndarray (3, n), position output matrix
    c : array_like (3,), wall normal
    """
    c = np.asarray(c, dtype=float)
    return (np.asarray(C, dtype=float).T @ (c / np.linalg.norm(c)))[None, :]


def cylinder_cover(C: np.ndarray) -> np.ndarray:
    """Cover matrix ``G = C_xy`` of a vertical cylinder, shape (2, n)."""
    return np.asarray(C, dtype=float)[:2].copy()


def check_stable(A: np.ndarray) -> None:
    """Raise :class:`InfeasibleSynthesis` unless ``A`` (n, n) is Hurwitz."""
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or not np.all(np.isfinite(A)):
        raise InfeasibleSynthesis(f"A must be a finite square matrix, got shape {A.shape}")
    re = float(np.max(np.linalg.eigvals(A).real))
    if re >= 0:
        raise InfeasibleSynthesis(
            f"model A is not Hurwitz (max real part of eigenvalues {re:.6g} >= 0): "
            "no P > 0 with A^T P + P A <= 0 makes level sets shrink"
        )


def synthesize(A: np.ndarray, G: np.ndarray, options: SynthesisOptions = SynthesisOptions()) -> np.ndarray:
    """Lyapunov matrix for one cover constraint ``P >= G^T G``.

    Parameters
    ----------
    A : ndarray (n, n), continuous state matrix [1/s], Hurwitz
    G : ndarray (k, n), cover matrix (:func:`wall_cover`, :func:`cylinder_cover`)
    options : SynthesisOptions

    Returns
    -------
    P : ndarray (n, n), symmetric.  Not yet checked: see
        :func:`sysid.certification.certificates.check_certificate`.

    Raises
    ------
    InfeasibleSynthesis
        A not Hurwitz, or every solver failed.
    ValueError
        Unknown objective.
    """
    A = np.asarray(A, dtype=float)
    G = np.atleast_2d(np.asarray(G, dtype=float))
    if options.objective not in OBJECTIVES:
        raise ValueError(f"unknown objective {options.objective!r}; expected one of {OBJECTIVES}")
    check_stable(A)
    if options.objective == "lyapunov":
        return polish(A, G, _lyapunov(A, G))
    return _sdp(A, G, options)


def polish(A: np.ndarray, G: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Make a near-feasible P strictly feasible (see module docstring).

    First ``P <- P + tau P_L`` with the smallest ``tau >= 0`` giving
    ``A^T P + P A <= 0``; then ``P <- s P`` with ``s = max(1, lambda_max(G P^-1 G^T))``,
    which gives ``P >= G^T G`` (Schur complement) and keeps the first property.

    Parameters
    ----------
    A : ndarray (n, n), Hurwitz; G : ndarray (k, n); P : ndarray (n, n)

    Returns
    -------
    ndarray (n, n), symmetric

    Raises
    ------
    InfeasibleSynthesis
        P is not positive definite, or the relative change exceeds ``MAX_POLISH``.
    """
    from scipy.linalg import eigvalsh, solve_continuous_lyapunov

    n = A.shape[0]
    P = 0.5 * (P + P.T)
    eig = eigvalsh(P)
    if not eig[0] > 0:
        raise InfeasibleSynthesis(f"solver result is not positive definite (min eig {eig[0]:.3g})")
    scale = float(eig[-1])
    lyap = A.T @ P + P @ A
    excess = float(np.max(eigvalsh(0.5 * (lyap + lyap.T))))
    change = 0.0
    if excess > -1e-12 * scale:
        PL = solve_continuous_lyapunov(A.T, -np.eye(n))
        PL = 0.5 * (PL + PL.T)
        tau = excess + 1e-12 * scale
        P = P + tau * PL
        change = tau * float(np.max(eigvalsh(PL))) / scale
    M = G @ np.linalg.solve(P, G.T)
    s = max(1.0, float(np.max(eigvalsh(0.5 * (M + M.T))))) * (1.0 + 1e-12)
    change += s - 1.0
    if change > MAX_POLISH:
        raise InfeasibleSynthesis(
            f"solver result too far from feasible (A^T P + P A max eig {excess:.3g}, "
            f"cover scale {s:.6g}, relative change {change:.3g} > {MAX_POLISH}); the SDP did not converge"
        )
    return s * P


def _lyapunov(A, G) -> np.ndarray:
    from scipy.linalg import solve_continuous_lyapunov

    n = A.shape[0]
    P0 = solve_continuous_lyapunov(A.T, -np.eye(n))
    P0 = 0.5 * (P0 + P0.T)
    M = G @ np.linalg.solve(P0, G.T)
    s = float(np.max(np.linalg.eigvalsh(0.5 * (M + M.T))))
    return s * P0


def _sdp(A, G, options) -> np.ndarray:
    """Solve the SDP with A as given; if the solver fails, once more with ``A / ||A||_2``, then
    in a balanced state basis; then the same three with SCS.

    ``A^T P + P A <= 0`` is invariant to scaling A by a positive number, so the
    rescaled problem has the same feasible set; it rescues stiff or fast models
    whose unscaled problem the solvers cannot finish.  In the basis ``x = T x'`` of a diagonal
    ``T`` that balances A's rows and columns (``scipy.linalg.matrix_balance``) the problem is
    the same, ``A' = T^-1 A T``, ``G' = G T``, ``P = T^-T P' T^-1``, and its entries of one
    magnitude: an 11-state plant whose states span orders of magnitude (the attitude lag of a
    delay-auto model, issue 23) failed with both solvers until then.  ``polish`` always checks
    against A itself.  SCS (first order) comes last: on a problem the first solver finishes only
    rescaled, SCS on the unscaled one ran to its iteration limit (about a minute) before the
    rescaled problem was tried.
    """
    from scipy.linalg import matrix_balance

    errors: list[str] = []
    scale = float(np.linalg.norm(A, 2))
    attempts = [(A, G, None, ""), (A / scale, G, None, " (A scaled to unit norm)")] if scale > 0 else [(A, G, None, "")]
    Ab, (t, _) = matrix_balance(A, permute=False, separate=True)  # Ab = T^-1 A T, T = diag(t)
    if np.all(np.isfinite(t)) and np.all(t > 0) and not np.all(t == 1.0):
        attempts.append((Ab, G * t, 1.0 / t, " (balanced basis)"))
    for solver in dict.fromkeys([options.solver, "SCS"]):  # SCS, first-order, only once the first failed on all
        for Ahat, Ghat, back, label in attempts:
            try:
                return _solve(A, Ahat, G, options, errors, label, Ghat=Ghat, back=back, solver=solver)
            except InfeasibleSynthesis:
                continue
    raise InfeasibleSynthesis(f"{options.objective} synthesis failed ({'; '.join(errors)})")


def _solve(A, Ahat, G, options, errors: list[str], label: str, *, solver: str, Ghat=None,
           back=None) -> np.ndarray:
    """The SDP on ``(Ahat, Ghat)`` with ``solver`` alone (:func:`_sdp` tries the next); its P taken
    back to A's basis (``P = D P' D``, ``D = diag(back)``) and polished against ``(A, G)``."""
    import cvxpy as cp

    Ghat = G if Ghat is None else Ghat
    n, k = A.shape[0], G.shape[0]
    X = cp.Variable((n, n), symmetric=True)
    if options.objective == "trace":
        P = X
        cons = [Ahat.T @ P + P @ Ahat << 0, P - Ghat.T @ Ghat >> 0, P >> options.eps_value * np.eye(n)]
        problem = cp.Problem(cp.Minimize(cp.trace(P)), cons)
    else:  # logdet, in Q = P^-1
        Q = X
        cons = [Ahat @ Q + Q @ Ahat.T << 0, Ghat @ Q @ Ghat.T << np.eye(k), Q << np.eye(n) / options.eps_value]
        problem = cp.Problem(cp.Maximize(cp.log_det(Q)), cons)
    for solver in solved(problem, solver, errors, label, then=()):
        value = None
        if problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and X.value is not None:
            value = _to_P(X.value, options.objective)
            if value is not None and back is not None:
                value = back[:, None] * value * back[None, :]
        if value is None:
            errors.append(f"{solver}{label}: status {problem.status}")
            continue
        try:  # an inaccurate solution is kept only if a small polish repairs it
            return polish(A, G, value)
        except InfeasibleSynthesis as exc:
            errors.append(f"{solver}{label} ({problem.status}): {exc}")
    raise InfeasibleSynthesis("no solver succeeded")


def solved(problem, first: str, errors: list[str], label: str = "", then=("SCS",)):
    """Solve ``problem`` with ``first``, then each of ``then`` (SCS); yields each solver's name once it
    has run (its status is then on ``problem``).  A solver that raises is recorded in ``errors`` and
    skipped."""
    import cvxpy as cp

    for solver in dict.fromkeys([first, *then]):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=solver)
        except cp.error.SolverError as exc:
            errors.append(f"{solver}{label}: {exc}")
            continue
        yield solver


def _to_P(value, objective):
    value = 0.5 * (value + value.T)
    if objective == "logdet":
        try:
            value = np.linalg.inv(value)
        except np.linalg.LinAlgError:
            return None
        value = 0.5 * (value + value.T)
    return value if np.all(np.isfinite(value)) else None
