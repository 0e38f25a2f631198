"""Figures of a model comparison (:mod:`sysid.validation.compare`): one colour per model in every one.

- ``fit``: the pooled simulation fit per axis, a bar per model, with each model's baselines;
- ``tracking-<flight>``: per flight and axis, the reference, the measured position and every
  model's simulation (segments end to end);
- ``poles``: each model's poles (x) and zeros (o) in the s plane, coloured by axis, on shared axes;
- ``bode``: gain and phase per axis, every model overlaid on the flights' H1 estimate.

Matplotlib's object-oriented API (no pyplot), in validate's style (:mod:`sysid.validation.plots`).
"""

from __future__ import annotations

import re

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from sysid.validation.plots import (AXIS_COLORS, BODE_FMAX_HZ, COLORS, DIRECTIONS, FIGSIZE, FRAME_NOTE, STYLE,
                                    axis_label, is_position_frame, new_figure)

MODEL_COLORS = ("#e0701b", "#1f77b4", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                "#bcbd22", "#17becf", "#393b79", "#637939")
"""One colour per model, in the order given (as many as :data:`sysid.validation.compare.MAX_MODELS`)."""


MODEL_LINES = ("-", "--", "-.", ":")
"""Line styles cycled over the models, so models that coincide still show each line."""


def model_color(i: int) -> str:
    return MODEL_COLORS[i % len(MODEL_COLORS)]


def model_line(i: int) -> dict:
    """Colour, style and width of model ``i``'s lines (earlier models wider, drawn below later ones)."""
    return {"color": model_color(i), "ls": MODEL_LINES[i % len(MODEL_LINES)], "lw": max(0.9, 2.0 - 0.3 * i)}


def _title(fig: Figure, outputs, title: str) -> None:
    note = FRAME_NOTE if is_position_frame(outputs) else ""
    with matplotlib.rc_context(STYLE):
        fig.suptitle("\n".join(t for t in (title, note) if t))


def stem(prefix: str, name: str) -> str:
    """A file stem for a figure of ``name`` (a flight's): ``tracking-flight-01``."""
    return f"{prefix}-" + (re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_.") or "flight")


def plot_fit(result) -> Figure:
    """Bars of each model's pooled simulation fit per axis [%], with its baselines (perfect tracking:
    a dash, first-order lag: a dot) on its bar."""
    outputs, models = result.outputs, result.models
    fig, axes = new_figure(1, 1, figsize=(FIGSIZE[0], 4.5))
    ax = axes[0, 0]
    width = 0.8 / len(models)
    x = np.arange(len(outputs))
    low = -10.0
    for i, m in enumerate(models):
        fit = np.asarray(m.result.fit_percent, float)
        pos = x - 0.4 + (i + 0.5) * width
        ax.bar(pos, np.maximum(fit, low), width * 0.9, color=model_color(i), label=m.name)
        for k, (name, marker) in enumerate((("identity", "_"), ("low_order", "."))):
            base = m.result.baselines.get(name)
            if base is not None:
                ax.plot(pos, np.maximum(np.asarray(base, float), low), marker, ms=14 if marker == "_" else 8,
                        mew=2, color="k", ls="none",
                        label=(None if i else ("perfect-tracking baseline" if k == 0 else "first-order-lag baseline")))
        for p, v in zip(pos, fit):
            ax.annotate(f"{v:.1f}", (p, max(v, low)), xytext=(0, 2), textcoords="offset points", ha="center",
                        fontsize=7)
    ax.set_xticks(x, [axis_label(a, None) for a in outputs])
    ax.set_ylim(low, 105.0)
    ax.set_ylabel("simulation fit [%] (NRMSE)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncols=min(6, len(models) + 2))
    _title(fig, outputs, "Simulation fit on the compared segments, per model and axis")
    return fig


def _join(arrays_per_segment, dt: float):
    """Segments end to end, NaN between them: (t (N,), [arrays (N, c)], boundaries [s])."""
    t, cols, bounds, t0 = [], None, [], 0.0
    for arrays in arrays_per_segment:
        n = arrays[0].shape[0]
        t += [t0 + np.arange(n) * dt, [np.nan]]
        cols = [[] for _ in arrays] if cols is None else cols
        for c, a in zip(cols, arrays):
            c += [a, np.full((1, a.shape[1]), np.nan)]
        t0 += n * dt
        bounds.append(t0)
    return np.concatenate(t), [np.concatenate(c) for c in cols], bounds[:-1]


def plot_tracking(result, flight: str) -> Figure:
    """Per axis, on ``flight``'s compared segments: reference, measured and each model's simulation,
    each legend entry with the model's fit on that flight."""
    outputs, models = result.outputs, result.models
    runs = [m.by_flight[flight] for m in models]
    segs = runs[0].segments
    dt = segs[0].dt
    pos = models[0].model.reference_columns()
    arrays = [(s.u[:, pos] if pos is not None else s.u[:, :len(outputs)], s.y,
               *[r.segments[k].y_sim for r in runs]) for k, s in enumerate(segs)]
    t, cols, bounds = _join(arrays, dt)
    u, y, sims = cols[0], cols[1], cols[2:]
    fig, axes = new_figure(len(outputs), 1, figsize=(FIGSIZE[0], 2.4 * len(outputs) + 1.0), sharex=True)
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(t, u[:, j], color=COLORS["reference"], ls="--", lw=1.0, label="reference")
        ax.plot(t, y[:, j], color="k", lw=1.4, label="measured")
        for i, (m, r, ys) in enumerate(zip(models, runs, sims)):
            fit = float(r.fit_percent[j])
            ax.plot(t, ys[:, j], **model_line(i),
                    label=f"{m.name}" + ("" if not np.isfinite(fit) else f", fit {fit:.1f} %"))
        for b in bounds:
            ax.axvline(b, color="0.7", lw=0.8)
        ax.set_ylabel(axis_label(outputs[j]))
        ax.legend(loc="upper right", ncols=min(4, len(models) + 2), fontsize=8)
    axes[-1, 0].set_xlabel("time [s] (segments end to end)")
    _title(fig, outputs, f"Flight {flight}: measured against every model's simulation")
    return fig


def _s_plane_modes(model, outputs):
    """Per axis (poles, zeros) [1/s] of ``model``: its continuous matrices, else the discrete ones
    mapped by s = ln(z) / dt; None per axis when its modes cannot be told apart."""
    from sysid.validation.modes import axis_modes

    pos = model.reference_columns()
    if pos is None:
        return None
    if model.continuous is not None:
        c = model.continuous
        return axis_modes(c.A, c.B, c.C, c.D, outputs, pos, continuous=True), None
    d = model.discrete
    modes = axis_modes(d.A, d.B, d.C, d.D, outputs, pos, continuous=False)
    return modes, model.dt


def _to_s(values, dt):
    v = np.asarray(values, complex)
    if dt is None:
        return v
    v = v[np.abs(v) > 1e-9]
    return np.log(v) / dt


def plot_poles(result) -> Figure:
    """Each model's poles (x) and zeros (o) per axis in the s plane, one panel per model on the same
    axes (framed on the dominant modes of all of them; the count outside the view is in each title)."""
    from sysid.validation.modes import dominant_span

    outputs, models = result.outputs, result.models
    n = len(models)
    ncols = min(n, 3)
    nrows = -(-n // ncols)
    fig, axes = new_figure(nrows, ncols, figsize=(FIGSIZE[0], 3.8 * nrows + 0.8), sharex=True, sharey=True)
    found = [_s_plane_modes(m.model, outputs) for m in models]
    spans = [dominant_span([_mapped(md, dt) for md in modes]) for modes, dt in (f for f in found if f and f[0])]
    span = max(spans) if spans else max(float(np.max(np.abs(_to_s(m.discrete_poles, m.model.dt)))) for m in models)
    r = 1.3 * max(span, 1e-3)
    for i, (m, ax) in enumerate(zip(models, axes.flat)):
        modes = found[i][0] if found[i] else None
        dt = found[i][1] if found[i] else m.model.dt
        outside = 0
        if modes:
            for j, md in enumerate(modes):
                col = AXIS_COLORS[j % len(AXIS_COLORS)]
                p, z = _to_s(md.poles, dt), _to_s(md.zeros, dt)
                size = 9 - 2 * j
                ax.plot(p.real, p.imag, "x", ms=size, mew=2, color=col, label=f"poles {md.axis}")
                if z.size:
                    ax.plot(z.real, z.imag, "o", ms=size - 1, mfc="none", mew=1.5, color=col, label=f"zeros {md.axis}")
                outside += int(np.sum(np.abs(p) > r)) + int(np.sum(np.abs(z) > r))
        else:  # modes not separable by axis: every pole in the model's colour
            p = m.continuous_poles if m.continuous_poles is not None else _to_s(m.discrete_poles, m.model.dt)
            ax.plot(p.real, p.imag, "x", ms=9, mew=2, color=model_color(i), label="poles")
            outside += int(np.sum(np.abs(p) > r))
        ax.axvline(0.0, color="0.5", lw=0.8)
        ax.axhline(0.0, color="0.5", lw=0.8)
        ax.set_xlim(-r, 0.3 * r)
        ax.set_ylim(-r, r)
        ax.set_title(f"{m.name} (order {m.model.order})" + (f"; {outside} outside the view" if outside else ""),
                     color=model_color(i), fontsize=10)
        ax.set_xlabel("Re s [1/s]")
        ax.set_ylabel("Im s [rad/s]")
        ax.legend(loc="upper left", fontsize=7, ncols=2)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    fig.suptitle("Poles (x) and zeros (o) per model, coloured by axis, continuous time (s = ln z / dt where the "
                 "model has no continuous form)")
    return fig


def _mapped(md, dt):
    """An AxisModes with its poles in the s plane (for framing)."""
    import dataclasses

    return dataclasses.replace(md, poles=_to_s(md.poles, dt)) if dt is not None else md


def plot_bode(result) -> Figure:
    """Gain [dB] and phase [deg] per axis (position reference j -> position j): every model's line
    on the shared grid, over the flights' H1 estimate (reliable points black, others grey)."""
    from sysid.validation.frequency import COHERENT

    outputs, models, emp = result.outputs, result.models, result.frequency
    p = len(outputs)
    fig, axes = new_figure(2, p, figsize=(FIGSIZE[0], 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    f = models[0].f
    hi = min(f[-1], BODE_FMAX_HZ)
    for j in range(p):
        a_g, a_p = axes[0, j], axes[1, j]
        ranges = []
        ref_phase = np.degrees(np.unwrap(np.angle(models[0].H[:, j])))
        for i, m in enumerate(models):
            g = 20 * np.log10(np.maximum(np.abs(m.H[:, j]), 1e-12))
            ph = np.degrees(np.unwrap(np.angle(m.H[:, j])))
            ph += 360.0 * np.round((ref_phase[0] - ph[0]) / 360.0)  # every model on the first one's branch
            a_g.semilogx(f, g, **model_line(i), label=m.name)
            a_p.semilogx(f, ph, **model_line(i))
            ranges.append(ph[f <= hi])
        if emp is not None:
            ok = emp.coherence[:, j] >= COHERENT
            g_e = 20 * np.log10(np.maximum(np.abs(emp.H[:, j]), 1e-12))
            ph_e = np.degrees(np.angle(emp.H[:, j]))
            ref = np.interp(emp.f, f, ref_phase)
            ph_e = ref + (ph_e - ref + 180.0) % 360.0 - 180.0
            a_g.semilogx(emp.f[~ok], g_e[~ok], ".", ms=3, color="0.7",
                         label=f"data, coherence < {COHERENT:g}" if j == 0 else None)
            a_g.semilogx(emp.f[ok], g_e[ok], ".", ms=5, color="k", label="data (H1 estimate)" if j == 0 else None)
            a_p.semilogx(emp.f[ok], ph_e[ok], ".", ms=5, color="k")
            ranges.append(ph_e[ok & (emp.f <= hi)])
        a_g.set_xlim(f[0], hi)
        a_g.set_ylim(bottom=max(-60.0, a_g.get_ylim()[0]))
        ph_all = np.concatenate([r for r in ranges if r.size]) if any(r.size for r in ranges) else np.zeros(1)
        a_p.set_ylim(np.nanmin(ph_all) - 30.0, np.nanmax(ph_all) + 30.0)
        name = outputs[j]
        a_g.set_title(f"reference {name} -> position {name}" + (f" ({DIRECTIONS[name]})" if name in DIRECTIONS else ""))
        a_p.set_xlabel("frequency [Hz]")
        if j == 0:
            a_g.set_ylabel("gain [dB]")
            a_p.set_ylabel("phase [deg]")
    axes[0, 0].legend(loc="lower left", fontsize=8)
    _title(fig, outputs, "Frequency response per axis: every model against the flights' estimate")
    return fig


def tracking_stems(result) -> dict[str, str]:
    """{flight name: the file stem of its tracking figure} (``tracking-<flight>``, unique)."""
    out: dict[str, str] = {}
    for name, _, _ in result.flights:
        s = stem("tracking", name)
        while s in out.values() or s in ("fit", "poles", "bode"):
            s += "_"
        out[name] = s
    return out


def comparison_figures(result) -> dict[str, Figure]:
    """Every figure of a :class:`sysid.validation.compare.CompareResult`, keyed by file stem."""
    figs = {"fit": plot_fit(result)}
    for name, s in tracking_stems(result).items():
        figs[s] = plot_tracking(result, name)
    figs["poles"] = plot_poles(result)
    figs["bode"] = plot_bode(result)
    return figs
