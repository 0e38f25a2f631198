"""Validation plots: matplotlib figures (Agg, object-oriented API, one style).

Convention: signals are arrays ``(n_samples, n_channels)``, positions [m],
time [s].  Every function returns a :class:`matplotlib.figure.Figure` built
without pyplot (no global figure state); :func:`save_png` writes one.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

STYLE = {
    "font.size": 10,
    "axes.titlesize": 11,
    "axes.labelsize": 10,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "legend.fontsize": 9,
    "legend.framealpha": 0.85,
    "lines.linewidth": 1.3,
    "figure.dpi": 100,
}
COLORS = {
    "reference": "0.45",
    "measured": "#1f4e9c",
    "model": "#e0701b",
    "baseline": "#6a9f3a",
    "band": "#c0392b",
    "chosen": "#c0392b",
}
FIGSIZE = (11.0, 7.5)
"""Default figure size [in]; at :data:`DPI` a PNG of 1100 x 750 px."""
DPI = 100


def _figure(nrows: int, ncols: int, figsize=FIGSIZE, **kw) -> tuple[Figure, np.ndarray]:
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=figsize, layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def save_png(fig: Figure, path, dpi: int = DPI) -> Path:
    """Write ``fig`` as PNG to ``path``; returns the path."""
    path = Path(path)
    with matplotlib.rc_context(STYLE):
        fig.savefig(path, format="png", dpi=dpi)
    return path


def png_bytes(fig: Figure, dpi: int = DPI) -> bytes:
    """The PNG encoding of ``fig``."""
    buf = io.BytesIO()
    with matplotlib.rc_context(STYLE):
        fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _join(segments, dt: float):
    """Segments laid end to end on one time axis, NaN between them: (t (N,), [arrays (N, c)], boundaries [s])."""
    t, cols, bounds, t0 = [], None, [], 0.0
    for arrays in segments:
        n = arrays[0].shape[0]
        t.append(t0 + np.arange(n) * dt)
        t.append([np.nan])
        cols = [[] for _ in arrays] if cols is None else cols
        for c, a in zip(cols, arrays):
            c.append(a)
            c.append(np.full((1, a.shape[1]), np.nan))
        t0 += n * dt
        bounds.append(t0)
    return np.concatenate(t), [np.concatenate(c) for c in cols], bounds[:-1]


def plot_tracking(segments, dt: float, axes_names=("x", "y", "z"), title="Held-out segments") -> Figure:
    """Per axis: reference, measured and model-simulated position (the seed paper's Fig. 6).

    Parameters
    ----------
    segments : list of (u, y, y_sim), arrays (n_i, p) [m]; laid end to end
    dt : float, sample period [s]
    axes_names : channel names
    title : str, figure title (says whether the data are held out)

    Returns
    -------
    Figure with p axes, each with 3 lines (reference, measured, model)
    """
    t, (u, y, ys), bounds = _join(segments, dt)
    p = y.shape[1]
    fig, axes = _figure(p, 1, sharex=True)
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(t, u[:, j], color=COLORS["reference"], ls="--", label="reference")
        ax.plot(t, y[:, j], color=COLORS["measured"], label="measured")
        ax.plot(t, ys[:, j], color=COLORS["model"], ls="-", lw=1.0, label="model (simulated)")
        for b in bounds:
            ax.axvline(b, color="0.7", lw=0.8)
        ax.set_ylabel(f"{axes_names[j]} [m]")
    axes[0, 0].legend(loc="upper right", ncols=3)
    axes[-1, 0].set_xlabel("time [s] (segments end to end)")
    fig.suptitle(title)
    return fig


def plot_residuals(segments, dt: float, lags, acf, band: float, axes_names=("x", "y", "z"),
                   confidence: float = 0.99, kind: str = "residuals") -> Figure:
    """Residuals over time and their autocorrelation with the confidence band.

    Parameters
    ----------
    segments : list of arrays (n_i, p), residuals [m]
    dt : float [s]
    lags : ndarray (L + 1,) [samples];  acf : ndarray (L + 1, p)
    band : float, half-width of the band;  confidence : float, its level
    kind : str, what the residuals are (for the title)

    Returns
    -------
    Figure with p x 2 axes: residual [mm] vs time (1 line), autocorrelation
    (stems) vs lag with the +-band lines
    """
    t, (e,), bounds = _join([(s,) for s in segments], dt)
    p = e.shape[1]
    fig, axes = _figure(p, 2, gridspec_kw={"width_ratios": [2, 1]})
    lag_s = np.asarray(lags) * dt
    for j in range(p):
        ax = axes[j, 0]
        ax.plot(t, 1e3 * e[:, j], color=COLORS["measured"], lw=0.7)
        for b in bounds:
            ax.axvline(b, color="0.7", lw=0.8)
        ax.set_ylabel(f"residual {axes_names[j]} [mm]")
        ax = axes[j, 1]
        ax.vlines(lag_s, 0.0, acf[:, j], color=COLORS["measured"])
        ax.plot(lag_s, acf[:, j], "o", ms=3, color=COLORS["measured"])
        ax.axhline(band, color=COLORS["band"], ls="--", lw=1.0, label=f"{100 * confidence:g} % band")
        ax.axhline(-band, color=COLORS["band"], ls="--", lw=1.0)
        ax.set_ylabel(f"autocorrelation {axes_names[j]} [-]")
    axes[-1, 0].set_xlabel("time [s] (segments end to end)")
    axes[-1, 1].set_xlabel("lag [s]")
    axes[0, 1].legend(loc="upper right")
    fig.suptitle(f"Residuals: {kind}")
    return fig


def plot_cross_correlation(lags, ccf, band: float, dt: float, input_names=("x", "y", "z"),
                           output_names=("x", "y", "z"), confidence: float = 0.99) -> Figure:
    """Input-residual cross-correlation of each input with its own output channel, with the band.

    Parameters
    ----------
    lags : ndarray (2 L + 1,) [samples];  ccf : ndarray (2 L + 1, m, p)
    band : float;  dt : float [s]

    Returns
    -------
    Figure with min(m, p) axes, stems vs lag and the +-band lines
    """
    k = min(ccf.shape[1], ccf.shape[2])
    fig, axes = _figure(1, k, figsize=(FIGSIZE[0], 3.5), sharey=True)
    lag_s = np.asarray(lags) * dt
    for j, ax in enumerate(axes[0]):
        ax.vlines(lag_s, 0.0, np.nan_to_num(ccf[:, j, j]), color=COLORS["measured"])
        ax.axhline(band, color=COLORS["band"], ls="--", lw=1.0, label=f"{100 * confidence:g} % band")
        ax.axhline(-band, color=COLORS["band"], ls="--", lw=1.0)
        ax.set_title(f"reference {input_names[j]} -> residual {output_names[j]}")
        ax.set_xlabel("lag [s] (> 0: input leads)")
    axes[0, 0].set_ylabel("cross-correlation [-]")
    axes[0, 0].legend(loc="upper right")
    return fig


def plot_singular_values(singular_values, order: int) -> Figure:
    """Singular values of the subspace step (log scale) with the chosen order marked.

    Returns
    -------
    Figure with one axis: the singular values (1 line), the chosen ones
    highlighted, and a vertical line between ``order`` and ``order + 1``
    """
    sv = np.asarray(singular_values, float)
    idx = np.arange(1, sv.size + 1)
    fig, axes = _figure(1, 1, figsize=(FIGSIZE[0], 4.5))
    ax = axes[0, 0]
    ax.semilogy(idx, sv, "o-", color=COLORS["measured"], label="singular values")
    ax.semilogy(idx[:order], sv[:order], "o", ms=8, mfc="none", color=COLORS["chosen"], label=f"kept (order {order})")
    ax.axvline(order + 0.5, color=COLORS["chosen"], ls="--", lw=1.0)
    ax.set_xlabel("index [-]")
    ax.set_ylabel("singular value [-]")
    ax.set_title(f"Subspace singular values; chosen order n = {order}")
    ax.legend(loc="upper right")
    return fig


def plot_steps(data_steps, model_steps, dt: float, unit_steps=None, axes_names=("x", "y", "z"),
               xmax: float = 15.0) -> Figure:
    """Normalised step responses, model vs data, per axis.

    Parameters
    ----------
    data_steps, model_steps : list (one per axis) of lists of arrays (n_k,),
        normalised responses ``(y - initial) / (final - initial)`` from each step
    dt : float [s]
    unit_steps : list (one per axis) of arrays, the model's own unit step
        divided by its DC gain, or None
    xmax : float, longest time shown after a step [s] (windows may run longer)

    Returns
    -------
    Figure with one axis per channel; data lines solid, model lines dashed
    """
    p = len(data_steps)
    fig, axes = _figure(1, p, figsize=(FIGSIZE[0], 4.0), sharey=True)
    for j, ax in enumerate(axes[0]):
        for i, (d, m) in enumerate(zip(data_steps[j], model_steps[j])):
            t = np.arange(d.size) * dt
            ax.plot(t, d, color=COLORS["measured"], lw=0.9, alpha=0.8, label="data" if i == 0 else None)
            ax.plot(t, m, color=COLORS["model"], lw=0.9, ls="--", label="model, same window" if i == 0 else None)
        if unit_steps is not None:
            us = unit_steps[j]
            ax.plot(np.arange(us.size) * dt, us, color="k", lw=1.6, label="model, from rest")
        ax.axhline(1.0, color="0.6", lw=0.8)
        ax.axhspan(0.98, 1.02, color="0.85", alpha=0.6, lw=0)
        longest = max([d.size for d in data_steps[j]] + [0 if unit_steps is None else unit_steps[j].size]) * dt
        ax.set_xlim(0.0, min(longest, xmax))
        ax.set_title(f"axis {axes_names[j]} ({len(data_steps[j])} steps)")
        ax.set_xlabel("time since step [s]")
    axes[0, 0].set_ylabel("normalised response [-]")
    axes[0, 0].legend(loc="lower right")
    return fig


def plot_poles(discrete_poles, continuous_poles, dt: float | None = None) -> Figure:
    """Poles of the discrete model (with the unit circle) and the continuous one (left half plane).

    Parameters
    ----------
    discrete_poles : ndarray (n,) complex, or None
    continuous_poles : ndarray (n,) complex [1/s], or None
    dt : float [s], for the title

    Returns
    -------
    Figure with 2 main axes (z plane, s plane) and, with discrete poles, an
    inset zooming on z = 1 (where fast-sampled poles cluster)
    """
    fig, axes = _figure(1, 2, figsize=(FIGSIZE[0], 5.0))
    ax = axes[0, 0]
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), color="0.5", lw=1.0, label="unit circle")
    if discrete_poles is not None:
        z = np.asarray(discrete_poles)
        ax.plot(z.real, z.imag, "x", ms=9, mew=2, color=COLORS["model"], label="poles")
        ax.set_title(f"discrete model (dt = {dt:.4g} s), max |z| = {np.max(np.abs(z)):.5f}" if dt else "discrete model")
        r = max(1e-3, 1.3 * np.max(np.abs(z - 1.0)))
        zoom = ax.inset_axes([0.08, 0.08, 0.38, 0.38])
        zoom.plot(np.cos(th), np.sin(th), color="0.5", lw=1.0)
        zoom.plot(z.real, z.imag, "x", ms=7, mew=1.5, color=COLORS["model"])
        zoom.set_xlim(1.0 - r, 1.0 + 0.3 * r)
        zoom.set_ylim(-r, r)
        zoom.set_title("zoom near z = 1", fontsize=8)
        zoom.tick_params(labelsize=7)
    ax.set_xlabel("Re z [-]")
    ax.set_ylabel("Im z [-]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="upper right")
    ax = axes[0, 1]
    if continuous_poles is not None:
        s = np.asarray(continuous_poles)
        span = max(1.0, 1.2 * np.max(np.abs(s)))
        ax.axvspan(-span, 0.0, color=COLORS["baseline"], alpha=0.08, lw=0, label="stable half plane")
        ax.plot(s.real, s.imag, "x", ms=9, mew=2, color=COLORS["model"], label="poles")
        ax.set_xlim(-span, 0.25 * span)
        ax.set_ylim(-span, span)
        ax.set_title(f"continuous model, max Re s = {np.max(s.real):.4f} 1/s")
    else:
        ax.set_title("continuous model: none")
    ax.axvline(0.0, color="0.5", lw=1.0)
    ax.set_xlabel("Re s [1/s]")
    ax.set_ylabel("Im s [rad/s]")
    ax.legend(loc="upper left")
    return fig


def _normalised(y, initial, final):
    return (np.asarray(y, float) - initial) / (final - initial)


def validation_figures(result) -> dict[str, Figure]:
    """Every figure of a :class:`sysid.validation.validate.ValidationResult`, keyed by file stem.

    On training data every figure says so in its title.
    """
    segs, model, names = result.segments, result.model, result.outputs
    dt = model.dt
    label = {
        "held-out": "Held-out segments (never seen by identification)",
        "unseen": "Unseen flights (never given to identification)",
        "held-out + unseen": "Held-out segments and unseen flights (never seen by identification)",
        "training": "TRAINING segments (not a held-out validation)",
    }.get(result.split["evaluated_on"], "Segments (model records no split)")
    figs = {
        "tracking": plot_tracking([(s.u, s.y, s.y_sim) for s in segs], dt, names, label),
        "residuals": plot_residuals(
            [s.residuals for s in segs], dt, result.whiteness.lags, result.whiteness.acf,
            result.whiteness.band, names, result.whiteness.confidence, result.residual_kind,
        ),
        "cross_correlation": plot_cross_correlation(
            result.independence.lags, result.independence.ccf, result.independence.band, dt,
            model.inputs, names, result.independence.confidence,
        ),
    }
    if model.singular_values is not None and model.singular_values.size:
        # the order of the subspace step (delay states are added after it)
        chosen = (model.decisions or {}).get("order", {}).get("chosen", model.order)
        figs["singular_values"] = plot_singular_values(model.singular_values, int(chosen))
    if result.steps:
        by_name = {s.name: s for s in segs}
        data = [[] for _ in names]
        sim = [[] for _ in names]
        for st in result.steps:
            s, j = by_name[st.segment], st.axis
            w = slice(st.index, st.stop)
            data[j].append(_normalised(s.y[w, j], st.data.initial, st.data.final))
            sim[j].append(_normalised(s.y_sim[w, j], st.model.initial, st.model.final))
        from sysid.validation.validate import model_unit_step

        gain = np.diag(model.dc_gain())
        unit = [model_unit_step(model, j)[:, j] / gain[j] for j in range(len(names))]
        figs["steps"] = plot_steps(data, sim, dt, unit, names)
    figs["poles"] = plot_poles(
        None if model.discrete is None else np.linalg.eigvals(model.discrete.A),
        None if model.continuous is None else np.linalg.eigvals(model.continuous.A),
        dt,
    )
    if result.on_training:
        for fig in figs.values():
            old = fig.get_suptitle()
            if "TRAINING" not in old:
                with matplotlib.rc_context(STYLE):
                    fig.suptitle((old + " " if old else "") + "(TRAINING data, not held out)", color=COLORS["band"])
    return figs
