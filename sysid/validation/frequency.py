"""Frequency response: the model's, and an empirical estimate from the evaluated segments.

Per axis ``j`` the channel is position reference ``j`` -> measured position
``j``.  The empirical estimate is the H1 estimator ``H = P_uy / P_uu`` with
Welch-averaged (cross) spectra (:func:`scipy.signal.csd`, Hann windows, 50 %
overlap, mean removed per window), the spectra of all evaluated segments
summed with their number of windows as weights (no window spans two
segments).  The coherence ``|P_uy|^2 / (P_uu P_yy)`` says where the estimate is
trustworthy: near 1 the output is explained linearly by that reference; low
where the reference has no power (step references carry little above ~1 Hz)
or where the other axes' references and noise dominate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

COHERENT = 0.75
"""Coherence from which an empirical point is called reliable (drawn in colour, used in the metrics).
With :data:`MIN_WINDOWS` windows its random gain error is about ``sqrt(1 - c) / sqrt(2 c windows)``,
0.12 (1 dB) at 0.75 and 12 windows."""


@dataclass(frozen=True)
class EmpiricalResponse:
    """H1 estimate per axis.

    Attributes
    ----------
    f : ndarray (k,) [Hz], without 0
    H : ndarray (k, p) complex, position [m] per reference [m]
    coherence : ndarray (k, p) [-]
    nperseg : int, Welch window length [samples];  windows : int, windows averaged
    """

    f: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    nperseg: int
    windows: int


MIN_WINDOWS = 12
"""Windows averaged at least (when the segments allow): with fewer, the coherence of unrelated signals is
often high by chance (about ``(1 - c)^(windows - 1)`` of the frequencies exceed ``c``)."""


def _windows(n: int, nperseg: int) -> int:
    return (n - nperseg) // (nperseg // 2) + 1 if n >= nperseg else 0


def welch_length(lengths, dt: float, longest_s: float = 40.0, min_windows: int = MIN_WINDOWS) -> int:
    """A power-of-two Welch window: the longest (finest frequency resolution) that still averages
    ``min_windows`` windows (50 % overlap) over all segments (a segment shorter than the window gives
    none) and spans at most ``longest_s``; at least 128 samples."""
    lengths = list(lengths)
    n = 2 ** int(np.floor(np.log2(max(128, max(lengths)))))
    while n > 128 and (n * dt > longest_s or sum(_windows(k, n) for k in lengths) < min_windows):
        n //= 2
    return int(n)


def empirical_response(segments, dt: float, columns=None, nperseg: int | None = None) -> EmpiricalResponse:
    """H1 frequency-response estimate per axis from segments ``[(u, y), ...]``.

    Parameters
    ----------
    segments : list of (u (n_i, m), y (n_i, p)) [m]
    dt : float [s]
    columns : list of int (p,), the input column of each axis (default: 0..p-1)
    nperseg : int, Welch window (default :func:`welch_length`)
    """
    p = segments[0][1].shape[1]
    columns = list(range(p)) if columns is None else list(columns)
    usable = [(u, y) for u, y in segments if u.shape[0] >= 128]
    if not usable:
        raise ValueError("no segment is long enough (128 samples) for a frequency-response estimate")
    nperseg = nperseg or welch_length([u.shape[0] for u, _ in usable], dt)
    fs = 1.0 / dt
    suu = syy = suy = None
    total = 0
    for u, y in usable:
        k = _windows(u.shape[0], nperseg)
        if k == 0:
            continue
        kw = dict(fs=fs, nperseg=nperseg, noverlap=nperseg // 2, detrend="constant", axis=0)
        uu = np.stack([signal.welch(u[:, c], **kw)[1] for c in columns], axis=1)
        yy = np.stack([signal.welch(y[:, j], **kw)[1] for j in range(p)], axis=1)
        f, uy0 = signal.csd(u[:, columns[0]], y[:, 0], **kw)
        uy = np.stack([uy0] + [signal.csd(u[:, columns[j]], y[:, j], **kw)[1] for j in range(1, p)], axis=1)
        suu = k * uu if suu is None else suu + k * uu
        syy = k * yy if syy is None else syy + k * yy
        suy = k * uy if suy is None else suy + k * uy
        total += k
    if total == 0:
        raise ValueError(f"no segment is as long as the {nperseg}-sample window")
    keep = f > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        H = suy / suu
        coh = np.abs(suy) ** 2 / (suu * syy)
    coh = np.clip(np.nan_to_num(coh, nan=0.0), 0.0, 1.0)
    # a reference that never moves (beyond 1 um) carries no information: no estimate, coherence 0
    moved = np.array([max(float(np.ptp(u[:, c])) for u, _ in usable) > 1e-6 for c in columns])
    H[:, ~moved] = np.nan
    coh[:, ~moved] = 0.0
    return EmpiricalResponse(f=f[keep], H=H[keep], coherence=coh[keep], nperseg=int(nperseg), windows=int(total))


def model_response(model, f, columns=None) -> np.ndarray:
    """The discrete model's frequency response ``C (e^{jwT} I - A)^-1 B + D`` (k, p) per axis
    (input ``columns[j]`` -> output ``j``) at frequencies ``f`` [Hz]."""
    d = model.discrete
    p = d.C.shape[0]
    columns = list(range(p)) if columns is None else list(columns)
    z = np.exp(2j * np.pi * np.asarray(f, float) * model.dt)
    n = d.A.shape[0]
    out = np.empty((z.size, p), complex)
    B = d.B[:, columns]
    I = np.eye(n)
    for i, zi in enumerate(z):
        X = np.linalg.solve(zi * I - d.A, B)
        G = d.C @ X + d.D[:, columns]
        out[i] = np.diag(G)
    return out


def agreement(emp: EmpiricalResponse, H_model_at_f: np.ndarray, axes, threshold: float = COHERENT) -> dict:
    """Per axis, how the model agrees with the estimate where the coherence is at least ``threshold``:
    the coherent band [Hz], the largest gain error [dB] and phase error [deg] over it (None without
    coherent points)."""
    out = {}
    for j, a in enumerate(axes):
        ok = emp.coherence[:, j] >= threshold
        if not ok.any():
            out[a] = {"coherent_points": 0, "coherent_band_hz": None, "max_gain_error_db": None,
                      "max_phase_error_deg": None}
            continue
        ratio = emp.H[ok, j] / H_model_at_f[ok, j]
        out[a] = {
            "coherent_points": int(ok.sum()),
            "coherent_band_hz": [float(emp.f[ok].min()), float(emp.f[ok].max())],
            "max_gain_error_db": float(np.max(np.abs(20 * np.log10(np.abs(ratio))))),
            "max_phase_error_deg": float(np.max(np.abs(np.degrees(np.angle(ratio))))),
        }
    return out
