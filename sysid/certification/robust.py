"""Robust certificates: one Lyapunov matrix per constraint for every model of a set, and
constraints tightened by the worst effect of the set's mismatch and a reference disturbance.

Convention: positions in metres (paper frame, NED), references in metres of position
reference, rates in 1/s; a state is that of the nominal model (absolute, as its
equilibrium map ``x_bar(v) = E v + e0``).

The set in one basis
--------------------
Each model ``i`` of a :class:`~sysid.identification.uncertainty.ModelSet` (the nominal one
included) is brought to the nominal state basis by ``x = T_i x_i`` with
``T_i = O^+ O_i``, ``O = [C; C A; ..; C A^q]`` (the smallest ``q`` that gives rank ``n``).
For a 6-state model with ``[C; C A]`` invertible this is the state the governor computes
from the measured position and velocity (``S = [C; C A]^-1``, :func:`erg.bundle.state_map_of`),
so every model is seen through the measurement the runtime uses.

What is certified
-----------------
Per cover matrix ``G`` (:mod:`sysid.certification.lyapunov`; walls sharing a normal and all
cylinders share one), the SDP of the nominal synthesis written once per model:

    min trace(P)  s.t.  (A_i + a/2 I)^T P + P (A_i + a/2 I) <= 0  for every i,
                        P >= G^T G,  P >= eps I

for a few decay rates ``a`` (:data:`DECAY_FRACTIONS` of ``2 min_i min |Re eig A_i|``); the one
with the smallest tightening is kept.  The decay actually certified is then read from the
numbers, not from the solver: ``alpha = min_i lambda_min(-L^-1 (A_i^T P + P A_i) L^-T)``
(``P = L L^T``), and it must be positive.

With ``v`` held and the plant any model ``i`` driven by ``v + w`` (``|w_k| <= w_k`` per axis),
the error to the NOMINAL equilibrium ``e = x - x_bar(v)`` obeys

    e_dot = A_i e + r_i(v) + B_i w,   r_i(v) = A_i (x_bar(v) - x_bar_i(v))

(``r_i``: the set's equilibrium mismatch, affine in ``v``).  With
``sigma = max_i max_{v, w} ||P^{1/2} (r_i(v) + B_i w)||`` over the corners of the reference box
(below) and of the disturbance box (the maximum of a convex function over a box is at a
corner), ``d/dt sqrt(V) <= -alpha/2 sqrt(V) + sigma``, so ``sqrt(V)`` cannot grow beyond
``sqrt(gamma_w)``, ``gamma_w = (2 sigma / alpha)^2``, unless it already is.

The governor moves ``v`` only while every margin is positive, ``V < Gamma_t(v)``
(:mod:`erg.governor`), with ``Gamma_t`` computed on the constraint tightened by
``t = sqrt(gamma_w c_x^T P^-1 c_x)`` (a wall; a cylinder: ``sqrt(gamma_w lambda_max(C_xy P^-1
C_xy^T))``): ``sqrt(Gamma) = sqrt(Gamma_t) + sqrt(gamma_w)``.  Hence
``g = sqrt(V) - sqrt(Gamma_t(v))`` stays ``<= sqrt(gamma_w)``: where ``g >= 0`` ``v`` is held,
and at ``g = sqrt(gamma_w)`` ``sqrt(V) >= sqrt(gamma_w)`` does not grow.  So
``V <= Gamma(v)`` of the ORIGINAL constraint for ever: the position stays on its admissible
side (at least ``clearance`` from it when the constraint is also moved by ``clearance``).
Expressed as tightened constraints (smaller ``d``, larger radius) with the common ``P``, a
robust bundle is flown by the unchanged Python and C runtimes.

The reference box
-----------------
``r_i(v)`` grows with ``v`` (a DC gain 1 % off puts the drone 1 cm off per metre of
reference), so the claim needs bounded references.  The box is the geofence's own bound per
axis where its walls give one within ``reach`` of the start (or the origin), else
``start +- reach``; the sides the walls do not give are added to the certified geofence as
walls (``reach-x-min`` ... ``reach-z-max``), so the governor enforces them.

Not covered: the mismatch of the direct term ``C B v`` the runtime subtracts from the
measured velocity (``(C_i B_i - C B) v``, reported as ``feedthrough_mismatch``), the state
estimator, and the discretisation of the runtime (the nominal guarantee's own caveats).

Confidence
----------
A set drawn by the bootstrap is a sample of models, and the certificate is a scenario
program: ``P`` (``n (n + 1) / 2`` numbers) and ``sigma`` (1) are fitted to the ``N`` sampled
models, ``d = n (n + 1) / 2 + 1`` decision variables.  Campi & Garatti (2008): the probability
that another model of the same distribution violates the certificate exceeds ``eps`` with
probability at most ``sum_{j < d} C(N, j) eps^j (1 - eps)^(N - j)``.  One program per
distinct cover and per tried decay rate, so ``beta`` is split between them (a union bound).
A leave-one-flight-out set is not an independent sample: its claim is for its models only.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import numpy as np

from sysid.certification.geofence import Cylinder, Geofence, Wall
from sysid.certification.lyapunov import SynthesisOptions, check_stable, solved
from sysid.errors import InfeasibleSynthesis

DECAY_FRACTIONS = (0.3, 0.5, 0.7, 0.85, 0.95)
"""Tried decay rates, as fractions of the largest any common P could certify (2 min |Re eig|)."""

BETA = 1e-3
"""Confidence parameter of the scenario bound (the claim holds with probability >= 1 - BETA)."""

EPS_TARGET = 0.05
"""Violation probability for which the needed number of sampled models is stated."""

REACH = 2.0
"""Default half-width of the reference box around the start [m]."""

RTOL = 1e-7


@dataclass(frozen=True)
class SetInBasis:
    """The set's models in the nominal state basis.

    Attributes
    ----------
    A, B : tuple of ndarray (n, n) and (n, 3), the nominal model first
    E, e0 : ndarray (n, 3), (n,), nominal equilibrium map ``x_bar(v) = E v + e0``
    R, r0 : tuple of ndarray (n, 3), (n,), mismatch ``r_i(v) = R_i v + r0_i``
    C : ndarray (3, n), nominal position output matrix
    feedthrough : float, ``max_i ||C_i B_i - C B||_2`` (not covered, reported)
    sampled : bool, the refits are an independent sample (bootstrap)
    """

    A: tuple
    B: tuple
    E: np.ndarray
    e0: np.ndarray
    R: tuple
    r0: tuple
    C: np.ndarray
    feedthrough: float
    sampled: bool
    method: str = ""

    @property
    def n_models(self) -> int:
        return len(self.A)


def _position_part(model):
    """The model driven by its position references only (zero feed-forward, as the governor flies)."""
    kinds = model.input_kinds() if hasattr(model, "input_kinds") else None
    if model.n_inputs == 3 and kinds in (None, ("position",)):
        return model
    return model.position_model()


def _observability(A, C, n) -> np.ndarray:
    blocks, M = [C], C
    while np.linalg.matrix_rank(np.vstack(blocks)) < n and len(blocks) <= n:
        M = M @ A
        blocks.append(M)
    return np.vstack(blocks)


def _equilibrium(A, B, C, u0, y0):
    E = -np.linalg.solve(A, B)
    return E, np.linalg.pinv(C) @ y0 - E @ u0


def in_nominal_basis(mset) -> SetInBasis:
    """The nominal model and every refit of ``mset`` in the nominal state basis (module docstring).

    Raises
    ------
    InfeasibleSynthesis
        A model is not Hurwitz, or its state is not observable from the positions.
    """
    nom = _position_part(mset.nominal)
    c = nom.continuous
    A0, B0, C0 = (np.asarray(M, float) for M in (c.A, c.B, c.C))
    n = A0.shape[0]
    O0 = _observability(A0, C0, n)
    if np.linalg.matrix_rank(O0) < n:
        raise InfeasibleSynthesis("the nominal model's state is not observable from the positions")
    q = O0.shape[0] // 3
    O0p = np.linalg.pinv(O0)
    E0, e00 = _equilibrium(A0, B0, C0, nom.u0, nom.y0)
    As, Bs, Rs, r0s, ft = [], [], [], [], 0.0
    for k, m in enumerate((nom,) + tuple(_position_part(x) for x in mset.models)):
        mc = m.continuous
        if mc is None:
            raise InfeasibleSynthesis(f"model set member {k - 1} has no continuous matrices")
        Ai, Bi, Ci = (np.asarray(M, float) for M in (mc.A, mc.B, mc.C))
        check_stable(Ai)
        Oi = np.vstack([Ci @ np.linalg.matrix_power(Ai, j) for j in range(q)])
        T = O0p @ Oi
        if np.linalg.cond(T) > 1e8:
            raise InfeasibleSynthesis(f"model set member {k - 1}: its state does not map to the nominal basis")
        Ti = np.linalg.inv(T)
        At, Bt = T @ Ai @ Ti, T @ Bi
        Ei, e0i = _equilibrium(Ai, Bi, Ci, m.u0, m.y0)
        As.append(At)
        Bs.append(Bt)
        Rs.append(At @ (E0 - T @ Ei))
        r0s.append(At @ (e00 - T @ e0i))
        ft = max(ft, float(np.linalg.norm(Ci @ Bi - C0 @ B0, 2)))
    return SetInBasis(A=tuple(As), B=tuple(Bs), E=E0, e0=e00, R=tuple(Rs), r0=tuple(r0s), C=C0,
                      feedthrough=ft, sampled=mset.method == "bootstrap", method=mset.method)


# -- the reference box ----------------------------------------------------------------------


def reference_box(fence: Geofence, reach: float = REACH):
    """Bounds per axis of the positions the claim covers, and the walls to add for them.

    Returns
    -------
    lo, hi : ndarray (3,) [m]; walls : tuple of Wall, the sides the geofence's walls do not give
    """
    from scipy.optimize import linprog

    centre = np.zeros(3) if fence.start is None else np.asarray(fence.start, float)
    lo, hi, extra = centre - reach, centre + reach, []
    Aub = np.array([-np.asarray(w.c, float) for w in fence.walls]).reshape(-1, 3)
    bub = np.array([float(w.d) for w in fence.walls])
    for j, axis in enumerate("xyz"):
        for sign, side in ((-1.0, "min"), (1.0, "max")):
            cost = np.zeros(3)
            cost[j] = -sign  # maximise sign * p_j
            own = None
            if len(bub):
                res = linprog(cost, A_ub=Aub, b_ub=bub, bounds=[(None, None)] * 3, method="highs")
                if res.status == 0:
                    own = float(res.x[j])
            limit = hi[j] if sign > 0 else lo[j]
            if own is not None and (own <= limit if sign > 0 else own >= limit):
                if sign > 0:
                    hi[j] = own
                else:
                    lo[j] = own
                continue
            c = np.zeros(3)
            c[j] = -sign
            name = f"reach-{axis}-{side}"
            while name in {con.name for con in fence.constraints}:
                name = "robust-" + name
            extra.append(Wall(name=name, c=tuple(float(a) for a in c), d=float(sign * limit)))
    return lo, hi, tuple(extra)


def _corners(lo, hi) -> np.ndarray:
    return np.array([[hi[k] if (b >> k) & 1 else lo[k] for k in range(3)] for b in range(8)])


# -- synthesis -------------------------------------------------------------------------------


@dataclass(frozen=True)
class RobustCertificate:
    """A common Lyapunov matrix for one cover, its certified decay and the disturbance level."""

    P: np.ndarray
    alpha: float
    sigma: float
    gamma: float
    decay_target: float
    checks: dict = field(default_factory=dict)


def common_lyapunov(A_list, G, decay: float, options: SynthesisOptions = SynthesisOptions()) -> np.ndarray:
    """``min trace(P)`` s.t. ``(A_i + decay/2 I)^T P + P (A_i + decay/2 I) <= 0`` for every i,
    ``P >= G^T G``, ``P >= eps I``; the cover then enforced by scaling (``P <- s P``).

    The program is built once per thread, model order and set size (:func:`_common_program`), its
    data (the ``A_i``, the decay, ``G^T G``, ``eps``) cvxpy parameters: :func:`robust_certify` solves
    it for every cover and decay rate, and cvxpy compiles it only the first time.

    Raises
    ------
    InfeasibleSynthesis
        Every solver failed, or no such P exists.
    """
    import cvxpy as cp

    n = A_list[0].shape[0]
    G = np.atleast_2d(np.asarray(G, float))
    scale = max(float(np.linalg.norm(A, 2)) for A in A_list)
    problem, P, A_par, decay_par, GG_par, eps_par = _common_program(n, len(A_list))
    GG = G.T @ G
    GG_par.value = 0.5 * (GG + GG.T)
    eps_par.value = options.eps_value
    errors = []
    for s in (1.0, scale):  # the LMIs are invariant to scaling every A_i (and the decay) by s > 0
        for par, A in zip(A_par, A_list):
            par.value = np.asarray(A, float) / s
        decay_par.value = decay / s
        for solver in solved(problem, options.solver, errors):
            if problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and P.value is not None \
                    and np.all(np.isfinite(P.value)):
                Pv = 0.5 * (P.value + P.value.T)
                if np.linalg.eigvalsh(Pv)[0] > 0:
                    M = G @ np.linalg.solve(Pv, G.T)
                    return max(1.0, float(np.max(np.linalg.eigvalsh(0.5 * (M + M.T))))) * (1 + 1e-12) * Pv
            errors.append(f"{solver}: status {problem.status}")
    raise InfeasibleSynthesis("; ".join(errors))


_PROGRAMS = threading.local()


def _common_program(n: int, m: int):
    """The common-P program for ``m`` models of order ``n``, one per thread (a cvxpy problem is not
    safe to solve from two threads at once): ``(problem, P, [A_i], decay, G^T G, eps)``, each
    ``A_i^T P + P A_i + decay P <= 0`` (the decay as ``(A_i + decay/2 I)``)."""
    import cvxpy as cp

    cache = _PROGRAMS.__dict__.setdefault("programs", {})
    if (n, m) not in cache:
        P = cp.Variable((n, n), symmetric=True)
        A_par = [cp.Parameter((n, n)) for _ in range(m)]
        decay = cp.Parameter(nonneg=True)
        GG = cp.Parameter((n, n), symmetric=True)
        eps = cp.Parameter(nonneg=True)
        cons = [P - GG >> 0, P >> eps * np.eye(n)]
        cons += [A.T @ P + P @ A + decay * P << 0 for A in A_par]
        cache[(n, m)] = (cp.Problem(cp.Minimize(cp.trace(P)), cons), P, A_par, decay, GG, eps)
    return cache[(n, m)]


def certified_decay(A_list, P) -> float:
    """``min_i lambda_min(-L^-1 (A_i^T P + P A_i) L^-T)`` with ``P = L L^T``: the decay rate
    ``A_i^T P + P A_i <= -alpha P`` holds with for every model (eigenvalues, not solver status)."""
    L = np.linalg.cholesky(0.5 * (P + P.T))
    Li = np.linalg.inv(L)
    out = math.inf
    for A in A_list:
        M = A.T @ P + P @ A
        out = min(out, float(np.min(np.linalg.eigvalsh(-Li @ (0.5 * (M + M.T)) @ Li.T))))
    return out


def disturbance_level(P, sib: SetInBasis, v_corners, w) -> float:
    """``sigma = max_i max_{v, w} ||P^{1/2} (R_i v + r0_i + B_i w)||`` over the box corners."""
    L = np.linalg.cholesky(0.5 * (P + P.T))
    w = np.asarray(w, float)
    w_corners = _corners(-w, w)
    best = 0.0
    for R, r0, B in zip(sib.R, sib.r0, sib.B):
        z = (v_corners @ R.T + r0)[:, None, :] + (w_corners @ B.T)[None, :, :]  # (8, 8, n)
        best = max(best, float(np.max(np.linalg.norm(z.reshape(-1, z.shape[-1]) @ L, axis=1))))
    return best


def tightening(P, C, con, gamma) -> float:
    """Worst position deviation [m] towards constraint ``con`` over ``{e^T P e <= gamma}``."""
    if isinstance(con, Wall):
        cx = C.T @ con.c_hat
        return math.sqrt(gamma * float(cx @ np.linalg.solve(P, cx)))
    Cxy = C[:2]
    M = Cxy @ np.linalg.solve(P, Cxy.T)
    return math.sqrt(gamma * float(np.max(np.linalg.eigvalsh(0.5 * (M + M.T)))))


def scenario_epsilon(n_samples: int, d: int, beta: float) -> float:
    """Smallest ``eps`` with ``sum_{j < d} C(N, j) eps^j (1 - eps)^(N - j) <= beta`` (Campi & Garatti
    2008); 1.0 when ``N < d`` (no confidence)."""
    from scipy.stats import binom

    if n_samples < d:
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if binom.cdf(d - 1, n_samples, mid) <= beta:
            hi = mid
        else:
            lo = mid
    return hi


def scenario_samples(eps: float, d: int, beta: float) -> int:
    """Smallest ``N`` with ``sum_{j < d} C(N, j) eps^j (1 - eps)^(N - j) <= beta``."""
    from scipy.stats import binom

    N = d
    while binom.cdf(d - 1, N, eps) > beta:
        N = N * 2
    lo, hi = N // 2, N
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if binom.cdf(d - 1, mid, eps) <= beta:
            hi = mid
        else:
            lo = mid
    return hi


@dataclass(frozen=True)
class RobustResult:
    """What :func:`robust_certify` gives: the tightened geofence, one common P per constraint and
    the ``robust`` document (certificates.json and the bundle)."""

    geofence: Geofence
    P: tuple
    section: dict


def _best_certificate(sib, G, con, slowest: float, v_corners, w, options, source: str) -> RobustCertificate:
    """The common certificate of the set for a constraint's cover ``G``: of the decay targets
    :data:`DECAY_FRACTIONS` of the slowest mode, the one that tightens ``con`` least."""
    best, failures = None, []
    for frac in DECAY_FRACTIONS:
        target = frac * 2.0 * slowest
        try:
            P = common_lyapunov(sib.A, G, target, options)
        except InfeasibleSynthesis as exc:
            failures.append(f"decay {target:.3g}/s: {exc}")
            continue
        alpha = certified_decay(sib.A, P)
        if not alpha > 0:
            failures.append(f"decay {target:.3g}/s: certified decay {alpha:.3g} <= 0")
            continue
        sigma = disturbance_level(P, sib, v_corners, w)
        gamma = (2.0 * sigma / alpha) ** 2
        t = tightening(P, sib.C, con, gamma)
        if best is None or t < best[0]:
            best = (t, RobustCertificate(P=P, alpha=alpha, sigma=sigma, gamma=gamma, decay_target=target))
    if best is None:
        raise InfeasibleSynthesis(
            f"no common Lyapunov matrix for the {sib.n_models} models of the set ({source}) with a "
            f"positive decay ({' '.join('; '.join(failures[:2]).split())}); fewer states, a smaller kappa or more "
            "flights (a tighter set) would help")
    return best[1]


def _tightened(per, sib, clearance: float, extra) -> tuple[list, list, list]:
    """Each constraint of ``per`` ((constraint, certificate, tightening)) moved in by its tightening
    and ``clearance``: the walls, the cylinders, and each one's entry of the section."""
    walls, cyls, entries = [], [], []
    for con, rc, t in per:
        move = t + clearance
        checks = [_lmi_max(A, rc.P) for A in sib.A]
        entry = {"name": con.name, "kind": "wall" if isinstance(con, Wall) else "cylinder",
                 "tightening": t, "clearance": clearance, "alpha": rc.alpha, "sigma": rc.sigma,
                 "gamma_w": rc.gamma, "decay_target": rc.decay_target,
                 "lyapunov_max_eig_over_set": max(checks), "added": con in extra}
        if isinstance(con, Wall):
            cn = float(np.linalg.norm(con.c))
            new = Wall(name=con.name, c=con.c, d=float(con.d) - cn * move)
            entry.update(original_d=float(con.d), d=new.d)
            walls.append(new)
        else:
            new = Cylinder(name=con.name, center=con.center, radius=float(con.radius) + move)
            entry.update(original_radius=float(con.radius), radius=new.radius)
            cyls.append(new)
        entries.append(entry)
    return walls, cyls, entries


def _confidence(sib, n: int, programs: int, beta: float) -> dict:
    """The section's confidence: the scenario bound of a sampled set (``programs`` programs of
    ``n (n + 1) / 2 + 1`` decision variables each, beta split over them), or the claim's scope."""
    d = n * (n + 1) // 2 + 1
    conf = {"sampled": sib.sampled, "n_models": sib.n_models, "decision_variables": d, "programs": programs,
            "beta": beta}
    if sib.sampled:
        N = sib.n_models - 1  # the nominal is not a draw
        eps = scenario_epsilon(N, d, beta / programs)
        conf.update(n_samples=N, eps=eps,
                    samples_for_eps={"eps": EPS_TARGET, "n": scenario_samples(EPS_TARGET, d, beta / programs)},
                    statement=(f"with confidence {1 - beta:g}, a model drawn like the set's {N} bootstrap refits "
                               f"violates these certificates with probability <= {eps:.3g} (Campi & Garatti 2008, "
                               f"{d} decision variables per program, beta split over {programs} programs)"))
    else:
        conf.update(statement=("the set is not an independent sample (leave-one-flight-out): the claim holds for "
                               f"its {sib.n_models} models, with no probability for other models"))
    return conf


def robust_certify(mset, fence: Geofence, w, *, reach: float = REACH, clearance: float = 0.0,
                   options: SynthesisOptions = SynthesisOptions(), beta: float = BETA,
                   source: str = "model set") -> RobustResult:
    """Common certificates over ``mset`` and the geofence tightened for it and for ``w`` (module docstring).

    Parameters
    ----------
    mset : ModelSet; fence : Geofence (paper frame)
    w : array_like (3,), reference disturbance bound per axis [m]
    reach : float, half-width of the reference box where the walls give none [m]
    clearance : float, distance the claim keeps from every constraint [m]
    options : SynthesisOptions (objective 'trace')
    beta : float, confidence parameter of the scenario bound

    Raises
    ------
    InfeasibleSynthesis
        No common P with a positive decay exists for the set, or the tightened geofence is empty
        at its start.  The message names what would help.
    """
    import time

    from sysid.certification.checks import cover_for

    t0 = time.process_time()
    if options.objective != "trace":
        raise ValueError(f"robust certificates use the 'trace' objective, got {options.objective!r}")
    w = np.asarray(w, float).reshape(3)
    if not (np.all(np.isfinite(w)) and np.all(w >= 0)):
        raise ValueError(f"w must be 3 finite numbers >= 0 [m], got {w.tolist()}")
    if fence.cells or fence.families:
        raise ValueError("robust certificates cover fixed walls and cylinders; this geofence declares "
                         "run-time families or cells, which are certified on the nominal model only")
    sib = in_nominal_basis(mset)
    lo, hi, extra = reference_box(fence, reach)
    full = Geofence(walls=tuple(fence.walls) + extra, cylinders=tuple(fence.cylinders), start=fence.start,
                    altitude=fence.altitude, declared=fence.declared)
    nom = _position_part(mset.nominal)
    Gp = np.asarray(nom.dc_gain(), float)
    p_corners = _corners(lo, hi)
    v_corners = (np.linalg.solve(Gp, (p_corners - nom.y0).T)).T + nom.u0  # p_bar(v) = G (v - u0) + y0
    slowest = min(float(np.min(-np.linalg.eigvals(A).real)) for A in sib.A)
    n = sib.A[0].shape[0]
    cache: dict[bytes, tuple] = {}
    per = []
    for con in full.constraints:
        G = cover_for(sib.C, con)
        key = np.round(G.T @ G, 12).tobytes()
        if key not in cache:
            cache[key] = _best_certificate(sib, G, con, slowest, v_corners, w, options, source)
        rc = cache[key]
        t = tightening(rc.P, sib.C, con, rc.gamma)
        per.append((con, rc, t))
    walls, cyls, entries = _tightened(per, sib, clearance, extra)
    tight = Geofence(walls=tuple(walls), cylinders=tuple(cyls), start=fence.start, altitude=fence.altitude,
                     declared=fence.declared)
    if fence.start is not None:
        bad = [con.name for con in tight.constraints if _distance(con, np.asarray(fence.start, float)) <= 0]
        if bad:
            raise InfeasibleSynthesis(
                f"the robust geofence excludes its own start (tightened past it: {', '.join(bad)}; "
                f"tightening up to {max(e['tightening'] for e in entries):.3g} m); more flights (a tighter "
                "set, a smaller w) or fewer states would help")
    conf = _confidence(sib, n, len(cache) * len(DECAY_FRACTIONS), beta)
    tmax = {e["name"]: e["tightening"] + clearance for e in entries}
    section = {
        "original_geofence": fence.to_dict(),
        "set": {"method": sib.method, "n_models": sib.n_models, "nominal_included": True,
                "refits": len(mset.models), "sha256": _set_digest(mset)},
        "w": {a: float(x) for a, x in zip("xyz", w)}, "w_units": "m of position reference",
        "reference_box": {"lo": lo.tolist(), "hi": hi.tolist(), "reach": reach,
                          "added_walls": [x.name for x in extra]},
        "clearance": clearance,
        "constraints": entries,
        "confidence": conf,
        "feedthrough_mismatch": sib.feedthrough,
        "not_covered": ["the mismatch of C B v the runtime subtracts from the measured velocity "
                        f"(max ||C_i B_i - C B|| = {sib.feedthrough:.3g})", "the state estimator",
                        "the runtime's discretisation"],
        "synthesis_cpu_s": time.process_time() - t0,
        "claim": (f"for every model in this set ({sib.n_models} models, {sib.method}, the nominal included) and "
                  f"reference disturbances up to w = ({', '.join(f'{1e3 * x:.1f}' for x in w)}) mm per axis, with "
                  f"references inside the box [{', '.join(f'{a:.2f}' for a in lo)}] .. "
                  f"[{', '.join(f'{a:.2f}' for a in hi)}] m, the drone "
                  + (f"stays at least {clearance:g} m from each wall and cylinder of the geofence" if clearance > 0
                     else "stays on the admissible side of each wall and outside each cylinder of the geofence")
                  + " (the governor enforces them tightened by "
                  + ", ".join(f"{k} {1e3 * v:.1f} mm" for k, v in tmax.items()) + ")"),
    }
    return RobustResult(geofence=tight, P=tuple(rc.P for _, rc, _ in per), section=section)


def section_problem(section, fence: Geofence) -> str:
    """What is wrong with a ``robust`` section for the (tightened) ``fence``; "" when nothing
    (:func:`erg.bundle.robust_section_problem`, the loader's own check)."""
    from erg.bundle import robust_section_problem

    return robust_section_problem(section, fence.walls, fence.cylinders)


def _set_digest(mset) -> str | None:
    """sha256 of the canonical JSON of the set's matrices (:meth:`ModelSet.to_dict`), or None."""
    import hashlib
    import json

    try:
        text = json.dumps(mset.to_dict(), sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError, AttributeError):
        return None
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _lmi_max(A, P) -> float:
    M = A.T @ P + P @ A
    return float(np.max(np.linalg.eigvalsh(0.5 * (M + M.T))))


def _distance(con, p) -> float:
    if isinstance(con, Wall):
        return float(con.c_hat @ p + con.d_hat)
    return float(np.hypot(*(p[:2] - np.asarray(con.center, float)))) - float(con.radius)
