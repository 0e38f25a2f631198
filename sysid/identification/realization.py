"""Realisations of a linear model: sampling, basis changes, constraints, stability.

Everything here is a pure function of matrices.  Conventions: discrete models
``x[k+1] = A x[k] + B u[k]``, ``y[k] = C x[k] + D u[k]``; continuous models
``x' = A x + B u``, ``y = C x + D u``; ``dt`` is the sample period [s].
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from sysid.errors import IdentificationError


def c2d_zoh(A, B, dt):
    """Zero-order-hold discretisation.

    Parameters
    ----------
    A : ndarray (n, n), continuous state matrix [1/s]
    B : ndarray (n, m), continuous input matrix
    dt : float, sample period [s]

    Returns
    -------
    Ad : ndarray (n, n), Bd : ndarray (n, m)
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = sla.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def d2c_zoh(Ad, Bd, dt, *, source="model"):
    """Exact inverse of zero-order hold via the logarithm of the augmented matrix.

    ``logm([[Ad, Bd], [0, I]]) / dt = [[A, B], [0, 0]]``, through the eigenvectors of ``Ad`` when
    they are well conditioned (:data:`EIGENVECTOR_CONDITION`: the same result to about 1e-13, at
    a fraction of the cost), else by :func:`scipy.linalg.logm`.  A discrete eigenvalue
    on the closed negative real axis (or at 0) has no real logarithm: the model
    cannot come from sampling any real continuous system and is refused.

    Parameters
    ----------
    Ad : ndarray (n, n), Bd : ndarray (n, m), dt : float [s]
    source : str, named in the error message

    Returns
    -------
    A : ndarray (n, n) [1/s], B : ndarray (n, m)

    Raises
    ------
    IdentificationError
        When an eigenvalue of ``Ad`` is real and <= 0 (no real logarithm).
    """
    Ad = np.asarray(Ad, float)
    Bd = np.asarray(Bd, float)
    n, m = Bd.shape
    lam, V = np.linalg.eig(Ad)
    _refuse_negative_real(lam, source)
    fast = _log_by_eigenvectors(lam, V, Bd)
    if fast is not None:
        return fast[0] / dt, fast[1] / dt
    M = np.eye(n + m)
    M[:n, :n] = Ad
    M[:n, n:] = Bd
    L = sla.logm(M)
    if np.iscomplexobj(L):
        if np.max(np.abs(L.imag)) > 1e-8 * max(1.0, np.max(np.abs(L.real))):
            raise IdentificationError(source, "matrix logarithm of the sampled model is not real")
        L = L.real
    L = L / dt
    return L[:n, :n], L[:n, n:]


EIGENVECTOR_CONDITION = 1e3
"""Largest condition number of ``Ad``'s eigenvectors for which :func:`d2c_zoh` takes the logarithm
through them (agreeing with :func:`scipy.linalg.logm` of the augmented matrix to about 1e-13,
relative); beyond it (nearly repeated or defective eigenvalues) ``logm`` itself."""


def _log_by_eigenvectors(lam, V, Bd):
    """``(log Ad, phi(Ad) Bd)`` with ``phi(z) = log(z) / (z - 1)`` (``phi(1) = 1``) from
    ``Ad = V diag(lam) V^-1``: the blocks of ``logm([[Ad, Bd], [0, I]])``, since ``Bd = dt
    (Ad - I) (log Ad)^-1 Bc`` for the continuous ``Bc``.  None when the eigenvectors are too
    ill-conditioned (:data:`EIGENVECTOR_CONDITION`) or the result is not real."""
    if not np.all(np.isfinite(V)) or np.linalg.cond(V) > EIGENVECTOR_CONDITION:
        return None
    Vi = np.linalg.inv(V)
    d = lam.astype(complex) - 1.0
    lg = np.log1p(d)
    small = np.abs(d) < 1e-6
    phi = np.where(small, 1.0 - d / 2 + d * d / 3, lg / np.where(small, 1.0, d))
    L = (V * lg) @ Vi
    W = (V * phi) @ (Vi @ Bd)
    scale = max(1e-300, float(np.max(np.abs(L), initial=0.0)), float(np.max(np.abs(W), initial=0.0)))
    if max(float(np.max(np.abs(L.imag), initial=0.0)), float(np.max(np.abs(W.imag), initial=0.0))) > 1e-10 * scale:
        return None
    return L.real, W.real


def enforce_stability(A, *, margin: float = 1e-6):
    """Reflect discrete eigenvalues outside the unit circle to the inside.

    An eigenvalue ``z`` with ``|z| >= 1`` becomes ``1/conj(z)`` (the all-pass
    reflection, which keeps the magnitude response of the mode), pulled to
    ``|z| <= 1 - margin``; the eigenvectors are kept.

    Parameters
    ----------
    A : ndarray (n, n), discrete state matrix

    Returns
    -------
    A_new : ndarray (n, n)
    report : dict, ``changed`` (bool), ``before`` / ``after`` eigenvalues ([re, im] pairs) of the changed modes
    """
    A = np.asarray(A, float)
    lam, V = np.linalg.eig(A)
    bad = np.abs(lam) >= 1 - margin
    if not bad.any():
        return A.copy(), {"changed": False, "spectral_radius": float(np.max(np.abs(lam), initial=0.0))}
    new = lam.copy()
    r = np.abs(lam[bad])
    refl = lam[bad] / np.maximum(r, 1e-300) ** 2
    new[bad] = refl * np.minimum(1.0, (1 - margin) / np.abs(refl))
    if np.linalg.cond(V) < 1e10:
        A_new = (V * new) @ np.linalg.inv(V)
        A_new = A_new.real
        method = "reflection 1/conj(z) of the unstable modes"
    else:
        rho = np.max(np.abs(lam))
        A_new = A * ((1 - margin) / rho)
        method = "uniform scaling (eigenvectors ill-conditioned)"
    return A_new, {
        "changed": True,
        "method": method,
        "before": [[float(z.real), float(z.imag)] for z in lam[bad]],
        "after": [[float(z.real), float(z.imag)] for z in new[bad]],
        "spectral_radius": float(np.max(np.abs(np.linalg.eigvals(A_new)))),
    }


def is_stable_discrete(A, margin: float = 0.0) -> bool:
    """All eigenvalues strictly inside the circle of radius ``1 - margin``."""
    return bool(np.all(np.abs(np.linalg.eigvals(A)) < 1 - margin))


def kalman_gain(A, C, cov):
    """Steady-state Kalman gain of the innovation form from noise covariances.

    Parameters
    ----------
    A : ndarray (n, n), C : ndarray (p, n), discrete
    cov : ndarray (n+p, n+p), joint covariance ``[[Q, S], [S^T, R]]`` of process and measurement noise

    Returns
    -------
    K : ndarray (n, p), innovation-form gain ``x[k+1] = A x + B u + K e``
    Re : ndarray (p, p), innovation covariance ``C P C^T + R``
    """
    n = A.shape[0]
    cov = (cov + cov.T) / 2
    w, V = np.linalg.eigh(cov)
    w = np.maximum(w, 1e-12 * max(w.max(), 1e-300))
    cov = (V * w) @ V.T
    Q, S, R = cov[:n, :n], cov[:n, n:], cov[n:, n:]
    P = _filter_riccati_doubling(A, C, Q, R, S)
    if P is None:
        P = sla.solve_discrete_are(A.T, C.T, Q, R, s=S)
    Re = C @ P @ C.T + R
    K = np.linalg.solve(Re.T, (A @ P @ C.T + S).T).T
    return K, (Re + Re.T) / 2


def _filter_riccati_doubling(A, C, Q, R, S, *, iterations: int = 64):
    """The stabilising solution ``P`` of the filter Riccati equation
    ``P = A P A^T - (A P C^T + S)(R + C P C^T)^-1 (A P C^T + S)^T + Q`` by the structure-preserving
    doubling algorithm (the cross term removed first; each step doubles the Riccati iterations it
    stands for), or None when it does not converge, the result does not solve the equation to
    1e-10 relative, or the filter it gives is not stable (then the caller takes scipy's
    Schur-vector solver).  A few products of ``n x n`` matrices instead of a generalized Schur
    decomposition of the ``(2n + p)`` pencil and its checks."""
    n = A.shape[0]
    try:
        Rs = np.linalg.cholesky(R)
    except np.linalg.LinAlgError:
        return None
    Ri_C = sla.cho_solve((Rs, True), C)  # R^-1 C
    Ri_St = sla.cho_solve((Rs, True), S.T)  # R^-1 S^T
    Ak = (A - S @ Ri_C).T  # the control form: a = A^T, b = C^T, cross term removed
    Gk = C.T @ Ri_C
    Hk = Q - S @ Ri_St
    Hk = (Hk + Hk.T) / 2
    eye = np.eye(n)
    with np.errstate(over="ignore", invalid="ignore"):  # diverging (no stabilising solution): None
        try:
            return _doubling(A, C, Q, R, S, Ak, Gk, Hk, eye, iterations)
        except np.linalg.LinAlgError:
            return None


def _doubling(A, C, Q, R, S, Ak, Gk, Hk, eye, iterations):
    """The doubling steps of :func:`_filter_riccati_doubling` and the checks of their result."""
    n = Ak.shape[0]
    for _ in range(iterations):
        WAG = np.linalg.solve(eye + Gk @ Hk, np.hstack([Ak, Gk]))
        WA, WG = WAG[:, :n], WAG[:, n:]
        H_next = Hk + Ak.T @ Hk @ WA
        Gk, Ak = Gk + Ak @ WG @ Ak.T, Ak @ WA
        H_next = (H_next + H_next.T) / 2
        Gk = (Gk + Gk.T) / 2
        done = np.max(np.abs(H_next - Hk)) <= 1e-14 * max(np.max(np.abs(H_next)), 1e-300)
        Hk = H_next
        if not np.all(np.isfinite(Hk)):
            return None
        if done:
            break
    else:
        return None
    P = Hk
    Re = R + C @ P @ C.T
    M = A @ P @ C.T + S
    res = A @ P @ A.T - P - M @ np.linalg.solve(Re, M.T) + Q
    if np.max(np.abs(res)) > 1e-10 * max(np.max(np.abs(P)), np.max(np.abs(Q)), 1e-300):
        return None
    K = np.linalg.solve(Re.T, M.T).T
    if np.max(np.abs(np.linalg.eigvals(A - K @ C))) >= 1.0:
        return None
    return P


def derivative_basis(A, C, *, tol: float = 1e-9):
    """Similarity ``T`` whose new state stacks outputs and their time derivatives.

    Rows of ``T`` are chosen greedily from ``[C; C A; C A^2; ...]`` (continuous
    ``A``): first every output (so ``C T^-1 = [I 0]``), then first derivatives
    (``C A x = dy/dt - C B u``), and so on, until ``n`` independent rows.

    Returns
    -------
    T : ndarray (n, n), new state ``x' = T x``
    labels : list of (level, output index), the meaning of each new state
    """
    A = np.asarray(A, float)
    C = np.asarray(C, float)
    n, p = A.shape[0], C.shape[0]
    rows, labels = [], []
    block = C.copy()
    for level in range(n):
        for i in range(p):
            cand = np.vstack(rows + [block[i]])
            s = np.linalg.svd(cand, compute_uv=False)
            if s[-1] > tol * s[0] * np.sqrt(len(rows) + 1):
                rows.append(block[i])
                labels.append((level, i))
            if len(rows) == n:
                break
        if len(rows) == n:
            break
        block = block @ A
    if len(rows) < n:
        raise IdentificationError("model", f"(A, C) is not observable: only {len(rows)} of {n} states")
    return np.vstack(rows), labels


def transform(A, B, C, T):
    """``(T A T^-1, T B, C T^-1)``."""
    Ti = np.linalg.inv(T)
    return T @ A @ Ti, T @ B, C @ Ti


def dc_gain_constraint(Ad, C, target, *, with_d: bool):
    """Linear constraint rows for ``C (I - Ad)^-1 B + D = target`` (row-major vec).

    Returns
    -------
    (E_B (p*m, n*m), E_D (p*m, p*m) or None, f (p*m,))
    """
    n = Ad.shape[0]
    target = np.asarray(target, float)
    p, m = target.shape
    M = C @ np.linalg.inv(np.eye(n) - Ad)
    EB = np.kron(M, np.eye(m))
    ED = np.eye(p * m) if with_d else None
    return EB, ED, target.reshape(-1)


def cb_zero_constraint(Ac, C, dt, m: int):
    """Constraint rows for ``C B_c = 0`` on the discrete ``B_d = Psi B_c`` (row-major vec).

    ``Psi = int_0^dt exp(Ac s) ds``, so ``C B_c = C Psi^-1 B_d``: with it the
    second block of the derivative basis is exactly the output velocity.

    Returns
    -------
    (E_B (p*m, n*m), None, f (p*m,))
    """
    n = Ac.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = Ac
    M[:n, n:] = np.eye(n)
    Psi = sla.expm(M * dt)[:n, n:]
    W = C @ np.linalg.inv(Psi)
    return np.kron(W, np.eye(m)), None, np.zeros(C.shape[0] * m)


def check_real_log(Ad, *, source="model") -> None:
    """Refuse a discrete ``Ad`` with an eigenvalue on the closed negative real axis (no real
    logarithm: no continuous model samples to it by zero-order hold); the eigenvalue test of
    :func:`d2c_zoh` without the logarithm itself (what scoring many candidates needs)."""
    _refuse_negative_real(np.linalg.eigvals(np.asarray(Ad, float)), source)


def _refuse_negative_real(lam, source) -> None:
    """The refusal of :func:`check_real_log` from the eigenvalues ``lam``."""
    bad = [z for z in lam if abs(z.imag) <= 1e-9 * max(1.0, abs(z)) and z.real <= 0]
    if bad:
        raise IdentificationError(
            source,
            f"discrete eigenvalue {bad[0].real:.6g} has no real logarithm "
            "(on the negative real axis or zero): no continuous model samples to it by zero-order hold",
        )


def log_real(Ad, dt, *, source="model"):
    """Continuous state matrix ``logm(Ad) / dt``, refusing eigenvalues without a real logarithm."""
    n = Ad.shape[0]
    Ac, _ = d2c_zoh(Ad, np.zeros((n, 1)), dt, source=source)
    return Ac
