"""Identification flights designed for a lab's room: ``sysid design --geofence FENCE --out DIR`` (Python: ``sysid.design``).

Writes setpoint CSVs (``t,x,y,z`` [s, m], with ``vx,vy,vz`` [m/s] when feed-forward is on) that a
Crazyflie (cflib) or PX4 offboard script streams at ``rate`` Hz, inside the geofence with a
margin, plus ``design.json``: the signals, amplitudes, bandwidth and the persistently exciting
order of each axis's reference (the rank test MATLAB users know from ``idinput`` / ``pexcit``).

Signals (one flight each, all three axes excited at once, the axes given disjoint frequency or
phase patterns so a coupled model can be told apart):

- ``multisine``: sum of sines on the frequency grid ``k / duration`` up to ``bandwidth`` [Hz],
  Schroeder phases (low crest factor), each axis its own interleaved subset of the grid; its
  velocity feed-forward is the exact derivative;
- ``prbs``: a pseudo-random binary sequence of ``+-amplitude`` held for ``1 / (2 bandwidth)`` s
  (a clock period so its power reaches ``bandwidth``); feed-forward zero (a jump has none);
- ``steps``: random levels in ``[-amplitude, amplitude]`` held 2-4 s (the seed paper's flights);
  feed-forward zero.

Each flight starts and ends at rest at the centre (the geofence's ``start``, or the point
farthest inside it that was given) with ``ramp`` seconds of take-in and take-out.  Positions
are in the bundle frame (ned: x north, y east, z down) unless ``frame = "enu"`` is asked for.
Arrays are ``(n_samples, n_channels)``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sysid.errors import InputError
from sysid.options import Options, boolean, integer, number, option

SIGNALS = ("multisine", "prbs", "steps")
FRAMES = ("ned", "enu")
PE_MAX = 60
"""Largest persistently exciting order tested (the block Hankel rank test)."""


def _signals(v):
    items = [a.strip() for a in v.split(",") if a.strip()] if isinstance(v, str) else list(v)
    for a in items:
        if a not in SIGNALS:
            raise ValueError(f"must be among {', '.join(SIGNALS)}, got {a!r}")
    if not items:
        raise ValueError("needs at least one signal")
    return tuple(dict.fromkeys(items))


def _center(v):
    if v is None:
        return None
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"must be 3 finite numbers [m], got {v!r}")
    return tuple(float(x) for x in a)


@dataclass(frozen=True)
class DesignOptions(Options):
    """How the identification flights are designed."""

    stage = "design"
    signals: tuple = option(SIGNALS, "signals, one flight each (multisine, prbs, steps), comma-separated",
                            convert=_signals, metavar="S[,S...]", kind="list of \"multisine\" | \"prbs\" | \"steps\"")
    amplitude: float = option(0.3, "peak excursion of each axis from the centre [m]",
                              convert=number(0.0, 5.0, strict_min=True), metavar="M")
    bandwidth: float = option(1.0, "highest excited frequency [Hz] (the closed loop's band; a Crazyflie's is ~1-2 Hz)",
                              convert=number(0.0, 20.0, strict_min=True), metavar="HZ")
    duration: float = option(30.0, "length of each flight's excitation [s]", convert=number(5.0, 3600.0),
                             metavar="S")
    rate: float = option(100.0, "setpoint rate [Hz]", convert=number(1.0, 1000.0), metavar="HZ")
    ramp: float = option(3.0, "rest at the centre before and after the excitation [s]", convert=number(0.0, 60.0),
                         metavar="S")
    margin: float = option(0.4, "smallest distance of every setpoint from every wall and cylinder [m]",
                           convert=number(0.0, 10.0), metavar="M")
    feedforward: bool = option(True, "velocity feed-forward columns vx,vy,vz (exact for multisine, zero for prbs "
                                     "and steps); off: position setpoints t,x,y,z only, the flights that "
                                     "determine the zero-feed-forward model the governor flies", convert=boolean)
    center: tuple | None = option(None, "centre of the excitation [m] (default the geofence's start)",
                                  convert=_center, metavar="x,y,z", kind="[x, y, z]")
    frame: str = option("ned", "frame of the CSVs: ned (the bundle's) or enu (x east, y north, z up)",
                        choices=FRAMES)
    seed: int = option(0, "seed of the random phases, bits and levels", convert=integer(minimum=0), metavar="N")
    axes_z: bool = option(True, "excite z too; off: hold the centre's altitude", convert=boolean)


# -- signals ----------------------------------------------------------------------------------


def multisine(t, duration, bandwidth, amplitude, axis: int, n_axes: int = 3):
    """Schroeder-phased multisine of axis ``axis``: positions (n,) [m] and their derivative (n,) [m/s].

    The grid ``k / duration``, ``k = 1 .. K`` (``K / duration <= bandwidth``) is dealt out to the
    axes in turn (axis ``a`` takes ``k = a + 1, a + 1 + n_axes, ...``), so each frequency excites one
    axis; the sum is scaled to peak at ``amplitude``.
    """
    K = max(int(np.floor(bandwidth * duration)), n_axes)
    ks = np.arange(axis + 1, K + 1, n_axes)
    f = ks / duration
    m = ks.size
    phases = -np.pi * np.arange(1, m + 1) * np.arange(m) / m  # Schroeder
    arg = 2.0 * np.pi * np.outer(t, f) + phases
    x = np.sin(arg).sum(axis=1)
    dx = (2.0 * np.pi * f * np.cos(arg)).sum(axis=1)
    scale = amplitude / max(float(np.abs(x).max()), 1e-12)
    return scale * x, scale * dx


def prbs(n, rate, bandwidth, amplitude, rng):
    """``+-amplitude`` bits held ``1 / (2 bandwidth)`` s each: (n,) [m]."""
    hold = max(1, int(round(rate / (2.0 * bandwidth))))
    bits = rng.integers(0, 2, size=n // hold + 2) * 2 - 1
    return amplitude * np.repeat(bits, hold)[:n].astype(float)


def steps(n, rate, amplitude, rng, hold=(2.0, 4.0)):
    """Random levels in ``[-amplitude, amplitude]`` held 2-4 s each: (n,) [m]."""
    out = np.empty(n)
    k = 0
    while k < n:
        length = int(round(rng.uniform(*hold) * rate))
        out[k : k + length] = rng.uniform(-amplitude, amplitude)
        k += length
    return out


def persistent_excitation_order(u, max_order: int = PE_MAX, rtol: float = 1e-9) -> int:
    """Largest ``n <= max_order`` with the ``n``-row Hankel matrix of ``u`` of full row rank.

    The input is persistently exciting of order ``n``: it can identify ``n`` parameters of its
    impulse response (Ljung, Sec. 13.2).  A non-zero constant gives 1, zero 0.  Numerical rank at relative
    tolerance ``rtol``: a lower bound of the exact order (a sum of ``m`` sines has ``2 m``).
    """
    u = np.asarray(u, dtype=float).reshape(-1)
    if not np.any(u):
        return 0
    best = 0
    for n in range(1, int(max_order) + 1):
        cols = u.size - n + 1
        if cols < n:
            break
        H = np.lib.stride_tricks.sliding_window_view(u, n)[:cols].T  # (n, cols)
        s = np.linalg.svd(H, compute_uv=False)
        if s.size < n or s[-1] <= rtol * max(float(s[0]), 1e-300):
            break
        best = n
    return best


# -- the room ---------------------------------------------------------------------------------


def _clearance(fence, p) -> np.ndarray:
    """Signed distance [m] (k,) of positions ``p`` (k, 3) to the nearest wall or cylinder of ``fence``."""
    def walls_min(walls):
        out = np.full(p.shape[0], np.inf)
        for w in walls:
            c = np.asarray(w.c, dtype=float)
            out = np.minimum(out, (p @ c + float(w.d)) / np.linalg.norm(c))
        return out

    d = walls_min(fence.walls)
    for cy in fence.cylinders:
        r = np.hypot(p[:, 0] - cy.center[0], p[:, 1] - cy.center[1]) - float(cy.radius)
        d = np.minimum(d, r)
    cells = getattr(fence, "cells", ())
    if cells:  # the arena is the union of the cells: the best cell's clearance counts
        d = np.minimum(d, np.max(np.stack([walls_min(c.walls) for c in cells]), axis=0))
    return d


def design(fence, options: DesignOptions | None = None) -> dict:
    """The flights (not written): ``{"flights": {name: array (n, 4 or 7)}, "design": dict}``.

    Raises InputError (naming the option) when the excitation does not fit inside the geofence
    with the margin, or the centre is not admissible; the message gives the amplitude that fits.
    """
    opts = (options or DesignOptions()).validated()
    center = opts.center if opts.center is not None else getattr(fence, "start", None)
    if center is None:
        raise InputError("center", "the geofence has no start: give the centre of the excitation (center = [x, y, z])")
    center = np.asarray(center, dtype=float)
    room = _clearance(fence, center[None, :])[0]
    if not np.isfinite(room):
        raise InputError("geofence", "has no wall, cylinder or cell: an unbounded room needs no design inside it; "
                                     "give the walls of the room")
    if not room > opts.margin:
        raise InputError("center", f"{center.tolist()} is {room:.3f} m from the nearest constraint, not more than "
                                   f"the margin {opts.margin:g} m: choose a centre inside the room")
    rng = np.random.default_rng(opts.seed)
    rate = float(opts.rate)
    n_ex = int(round(opts.duration * rate))
    n_ramp = int(round(opts.ramp * rate))
    t_ex = np.arange(n_ex) / rate
    n_axes = 3 if opts.axes_z else 2
    pe_step = max(1, int(rate // (10.0 * opts.bandwidth)))
    flights, signals = {}, []
    for i, sig in enumerate(opts.signals):
        pos = np.zeros((n_ex, 3))
        vel = np.zeros((n_ex, 3))
        for a in range(n_axes):
            if sig == "multisine":
                pos[:, a], vel[:, a] = multisine(t_ex, opts.duration, opts.bandwidth, opts.amplitude, a, n_axes)
            elif sig == "prbs":
                pos[:, a] = prbs(n_ex, rate, opts.bandwidth, opts.amplitude, rng)
            else:
                pos[:, a] = steps(n_ex, rate, opts.amplitude, rng)
        # the designed excitation's order (a sum of m sines: 2 m), before the fades, on samples
        # 1 / (10 bandwidth) apart: at the setpoint rate the lagged copies of a slow signal are
        # numerically collinear and the rank test would say less than the signal holds
        pe = {ax: persistent_excitation_order(pos[::pe_step, a]) for a, ax in enumerate("xyz")}
        # rest at the centre before and after; a multisine starts and ends near 0 but not at it: fade it in/out
        if sig == "multisine" and n_ex > 2:
            w = np.ones(n_ex)
            fade = min(int(rate * 2.0), n_ex // 4)
            if fade > 1:
                ramp = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, fade))
                dramp = 0.5 * np.sin(np.linspace(0.0, np.pi, fade)) * np.pi / ((fade - 1) / rate)
                w[:fade], w[-fade:] = ramp, ramp[::-1]
                dw = np.zeros(n_ex)
                dw[:fade], dw[-fade:] = dramp, -dramp[::-1]
                vel = vel * w[:, None] + pos * dw[:, None]
                pos = pos * w[:, None]
        full_p = np.vstack([np.zeros((n_ramp, 3)), pos, np.zeros((n_ramp, 3))]) + center
        full_v = np.vstack([np.zeros((n_ramp, 3)), vel, np.zeros((n_ramp, 3))])
        clearance = float(_clearance(fence, full_p).min())
        if clearance < opts.margin:
            room_left = float(room - opts.margin)
            raise InputError("amplitude", f"{opts.amplitude:g} m does not fit: the {sig} flight comes "
                                          f"{clearance:.3f} m from a constraint (margin {opts.margin:g} m); an "
                                          f"amplitude of at most {max(room_left, 0.0) / np.sqrt(n_axes):.3f} m fits "
                                          "around this centre")
        t = np.arange(full_p.shape[0]) / rate
        cols = [t[:, None], full_p] + ([full_v] if opts.feedforward else [])
        name = f"design-{i + 1:02d}-{sig}"
        flights[name] = np.hstack(cols)
        signals.append({"flight": name, "signal": sig, "samples": int(t.size), "seconds": float(t[-1]),
                        "excitation_s": float(opts.duration), "amplitude_m": float(opts.amplitude),
                        "bandwidth_hz": float(opts.bandwidth), "clearance_m": clearance,
                        "persistently_exciting_order": pe,
                        **({"sines_per_axis": int(np.ceil(max(int(np.floor(opts.bandwidth * opts.duration)), n_axes)
                                                          / n_axes))} if sig == "multisine" else {}),
                        "feedforward": ("exact derivative" if sig == "multisine" else "zero") if opts.feedforward
                        else "none"})
    meta = {"frame": opts.frame, "columns": ["t", "x", "y", "z"] + (["vx", "vy", "vz"] if opts.feedforward else []),
            "units": {"t": "s", "x": "m", "vx": "m/s"}, "center": center.tolist(), "rate_hz": rate,
            "margin_m": float(opts.margin), "options": _jsonable(opts.to_mapping()), "flights": signals,
            "pe_max_tested": PE_MAX, "pe_sample_s": pe_step / rate,
            "how_to_fly": "stream each row at rate_hz as a position setpoint (with the velocity as feed-forward "
                          "when present); then sysid ingest the logs and sysid identify them"}
    return {"flights": flights, "design": meta}


def _jsonable(d: dict) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def _to_frame(arr: np.ndarray, frame: str) -> np.ndarray:
    if frame == "ned":
        return arr
    from erg.frames import from_bundle

    out = arr.copy()
    for k in range(arr.shape[0]):
        out[k, 1:4] = from_bundle("enu", arr[k, 1:4])
        if arr.shape[1] > 4:
            out[k, 4:7] = from_bundle("enu", arr[k, 4:7])
    return out


def run(geofence, out, options: DesignOptions | None = None) -> dict:
    """Design the flights for ``geofence`` (a TOML path or a Geofence) and write ``out/`` atomically."""
    from sysid.atomic import atomic_dir
    from sysid.certification.geofence import load_geofence
    from sysid.outputs import check_out

    opts = (options or DesignOptions()).validated()
    check_out(out, stage="design", inputs=[str(geofence)] if isinstance(geofence, (str, Path)) else [])
    fence = load_geofence(geofence) if isinstance(geofence, (str, Path)) else geofence
    result = design(fence, opts)
    header = ",".join(result["design"]["columns"])
    with atomic_dir(Path(out)) as tmp:
        for name, arr in result["flights"].items():
            np.savetxt(tmp / f"{name}.csv", _to_frame(arr, opts.frame), delimiter=",", header=header, comments="",
                       fmt="%.6f")
        (tmp / "design.json").write_text(json.dumps(result["design"], indent=2, allow_nan=False) + "\n")
    return result
