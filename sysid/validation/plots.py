"""Validation plots: matplotlib figures (Agg, object-oriented API, one style).

Convention: signals are arrays ``(n_samples, n_channels)``, positions [m],
time [s].  Every function returns a :class:`matplotlib.figure.Figure` built
without pyplot (no global figure state); :func:`save_png` writes one.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from sysid.errors import ParameterError  # noqa: E402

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
AXIS_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#8c564b", "#17becf")
"""One colour per output axis (x, y, z, ...), the same in every plot."""
DIRECTIONS = {"x": "north", "y": "east", "z": "down"}
"""The paper's NED frame: x north, y east, z down."""
FRAME_NOTE = "frame: x north, y east, z down (NED, the paper's frame)"
FORMATS = ("png", "svg", "pdf")
"""Formats a figure can be written in (:func:`figure_bytes`)."""
BODE_FMAX_HZ = 25.0
"""Highest frequency shown on the Bode plot [Hz] (position loops are far slower; the estimate is noise there)."""
FIGSIZE = (11.0, 7.5)
"""Default figure size [in]; at :data:`DPI` a PNG of 1100 x 750 px."""
DPI = 100


def new_figure(nrows: int, ncols: int, figsize=FIGSIZE, **kw) -> tuple[Figure, np.ndarray]:
    """A figure of ``nrows`` x ``ncols`` axes (a 2-D array) in the validation style, constrained layout,
    on an Agg canvas of its own (no pyplot): every validate, compare and fleet figure starts here."""
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=figsize, layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def is_position_frame(axes_names) -> bool:
    """The outputs are the x, y, z positions of the paper's frame."""
    return tuple(axes_names)[:3] == ("x", "y", "z")


def axis_label(name: str, unit: str | None = "m", quantity: str = "") -> str:
    """``x [m] (north)``: the quantity with its unit, then the direction of a position axis."""
    head = f"{quantity} {name}".strip()
    text = f"{head} [{unit}]" if unit else head
    return text + (f" ({DIRECTIONS[name]})" if name in DIRECTIONS else "")


def _frame_title(fig: Figure, axes_names, title: str = "") -> None:
    """The figure title, stating the frame when the outputs are positions."""
    note = FRAME_NOTE if is_position_frame(axes_names) else ""
    text = "\n".join(t for t in (title, note) if t)
    if text:
        with matplotlib.rc_context(STYLE):
            fig.suptitle(text)


def encode_figure(fig: Figure, formats, dpi: int = DPI, rc: dict | None = None) -> dict:
    """``fig`` encoded in each of ``formats`` (png, svg, pdf): ``{fmt: bytes}``, its layout computed once.

    Matplotlib's ``savefig`` runs a figure's layout engine (the constrained layout of every figure
    here) in a full draw with drawing disabled before each format's real draw; here the engine runs
    once, at ``dpi``, and is taken off while the formats are drawn, so every format shows the axes
    where that one layout put them (and costs one real draw).  The engine is put back afterwards:
    a figure changed later is laid out again.  A figure without an engine (laid out by hand, e.g.
    ``tight_layout``) is drawn as it stands.  ``rc``: the rcParams in force while drawing (ticks are
    made at draw time), :data:`STYLE` unless given.  Vector formats carry no date, so equal figures
    give equal bytes.
    """
    formats = tuple(formats)
    for fmt in formats:
        if fmt not in FORMATS:
            raise ParameterError("formats", f"must name formats among {', '.join(FORMATS)}, got {fmt!r}")
    rc = STYLE if rc is None else rc
    out = {}
    with matplotlib.rc_context({**rc, "figure.autolayout": False, "figure.constrained_layout.use": False}):
        engine = fig.get_layout_engine()
        if formats and engine is not None:
            shown, fig.dpi = fig.dpi, dpi
            try:
                engine.execute(fig)
            except ValueError:
                pass  # as Figure.draw: a layout that cannot be made leaves the axes where they are
            finally:
                fig.dpi = shown
            fig.set_layout_engine(None)  # no layout engine: savefig draws once, at the positions just computed
        try:
            for fmt in formats:
                meta = {"png": None, "svg": {"Date": None}, "pdf": {"CreationDate": None}}[fmt]
                buf = io.BytesIO()
                with matplotlib.rc_context({"svg.hashsalt": "sysid"} if fmt == "svg" else {}):
                    fig.savefig(buf, format=fmt, dpi=dpi, metadata=meta)
                out[fmt] = buf.getvalue()
        finally:
            if engine is not None:
                fig.set_layout_engine(engine)
    return out


def figure_bytes(fig: Figure, fmt: str = "png", dpi: int = DPI) -> bytes:
    """``fig`` encoded as ``fmt`` (png, svg or pdf; :func:`encode_figure`)."""
    return encode_figure(fig, (fmt,), dpi)[fmt]


@dataclass(frozen=True)
class EncodedFigures:
    """Figures encoded for a report directory: ``files`` ``{(stem, fmt): bytes}`` to write as
    ``stem.fmt``, ``images`` ``{stem: bytes}`` in ``embed`` (png when asked for, else svg) for the
    page, and ``links`` ``{stem: [the other formats' file names]}``."""

    files: dict
    images: dict
    links: dict
    embed: str

    def listing(self, formats) -> dict:
        """The ``plots`` entry of a report's JSON: the formats and the files written."""
        return {"formats": list(formats), "files": [f"{s}.{f}" for s, f in self.files]}


def encoded_figures(figures: dict, formats) -> EncodedFigures:
    """``figures`` ``{stem: Figure}`` in each of ``formats`` (:func:`encode_figure`: one layout per
    figure for all its formats), as validate's and compare's report directories hold them."""
    formats = tuple(formats)
    files = {(stem, fmt): blob for stem, fig in figures.items() for fmt, blob in encode_figure(fig, formats).items()}
    embed = "png" if "png" in formats else "svg"
    return EncodedFigures(files, {stem: files[stem, embed] for stem in figures},
                          {stem: [f"{stem}.{fmt}" for fmt in formats if fmt != embed] for stem in figures}, embed)


def save_png(fig: Figure, path, dpi: int = DPI, rc: dict | None = None) -> Path:
    """Write ``fig`` as PNG to ``path`` (:func:`encode_figure`); returns the path."""
    path = Path(path)
    path.write_bytes(encode_figure(fig, ("png",), dpi, rc)["png"])
    return path


def png_bytes(fig: Figure, dpi: int = DPI) -> bytes:
    """The PNG encoding of ``fig`` (:func:`encode_figure`)."""
    return figure_bytes(fig, "png", dpi)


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


def _name_segments(ax, bounds, names) -> None:
    """Each segment's name (``flight-01.mcap:seg0``) above the axis, at the segment's start."""
    if not names:
        return
    trans = ax.get_xaxis_transform()
    for x, name in zip([0.0, *bounds], names):
        ax.text(x, 1.01, f" {name}", transform=trans, fontsize=8, ha="left", va="bottom", color="0.3",
                gid="segment-name")


def plot_tracking(segments, dt: float, axes_names=("x", "y", "z"), title="Held-out segments",
                  fit_percent=None, segment_names=None) -> Figure:
    """Per axis: reference, measured and model-simulated position (the seed paper's Fig. 6).

    Parameters
    ----------
    segments : list of (u, y, y_sim), arrays (n_i, p) [m]; laid end to end
    dt : float, sample period [s]
    axes_names : channel names
    title : str, figure title (says whether the data are held out)
    fit_percent : sequence (p,) or None, the model's simulation fit per axis [%], shown in each legend
    segment_names : sequence of str or None, each segment's name, written above the first axis at its start

    Returns
    -------
    Figure with p axes, each with 3 lines (reference, measured, model) and a legend
    """
    t, (u, y, ys), bounds = _join(segments, dt)
    p = y.shape[1]
    fig, axes = new_figure(p, 1, sharex=True)
    for j, ax in enumerate(axes[:, 0]):
        fit = None if fit_percent is None else fit_percent[j]
        label = "model (simulated)" + ("" if fit is None or not np.isfinite(fit) else f", fit {fit:.1f} %")
        ax.plot(t, u[:, j], color=COLORS["reference"], ls="--", label="reference")
        ax.plot(t, y[:, j], color=COLORS["measured"], label="measured")
        ax.plot(t, ys[:, j], color=COLORS["model"], ls="-", lw=1.0, label=label)
        for b in bounds:
            ax.axvline(b, color="0.7", lw=0.8)
        ax.set_ylabel(axis_label(axes_names[j]))
        ax.legend(loc="upper right", ncols=3)
    _name_segments(axes[0, 0], bounds, segment_names)
    axes[-1, 0].set_xlabel("time [s] (segments end to end)")
    _frame_title(fig, axes_names, title)
    return fig


def plot_residuals(segments, dt: float, lags, acf, band: float, axes_names=("x", "y", "z"),
                   confidence: float = 0.99, kind: str = "residuals", segment_names=None) -> Figure:
    """Residuals over time and their autocorrelation with the confidence band.

    Parameters
    ----------
    segments : list of arrays (n_i, p), residuals [m]
    dt : float [s]
    lags : ndarray (L + 1,) [samples];  acf : ndarray (L + 1, p)
    band : float, half-width of the band;  confidence : float, its level
    kind : str, what the residuals are (for the title)
    segment_names : sequence of str or None, each segment's name, above the first axis at its start

    Returns
    -------
    Figure with p x 2 axes: residual [mm] vs time (1 line), autocorrelation
    (stems) vs lag with the +-band lines
    """
    t, (e,), bounds = _join([(s,) for s in segments], dt)
    p = e.shape[1]
    fig, axes = new_figure(p, 2, gridspec_kw={"width_ratios": [2, 1]})
    lag_s = np.asarray(lags) * dt
    for j in range(p):
        ax = axes[j, 0]
        ax.plot(t, 1e3 * e[:, j], color=COLORS["measured"], lw=0.7)
        for b in bounds:
            ax.axvline(b, color="0.7", lw=0.8)
        ax.set_ylabel(axis_label(axes_names[j], "mm", "residual"))
        ax = axes[j, 1]
        ax.vlines(lag_s, 0.0, acf[:, j], color=COLORS["measured"])
        ax.plot(lag_s, acf[:, j], "o", ms=3, color=COLORS["measured"])
        ax.axhline(band, color=COLORS["band"], ls="--", lw=1.0, label=f"{100 * confidence:g} % band")
        ax.axhline(-band, color=COLORS["band"], ls="--", lw=1.0)
        ax.set_ylabel(f"autocorrelation {axes_names[j]} [-]")
    _name_segments(axes[0, 0], bounds, segment_names)
    axes[-1, 0].set_xlabel("time [s] (segments end to end)")
    axes[-1, 1].set_xlabel("lag [s]")
    axes[0, 1].legend(loc="upper right")
    _frame_title(fig, axes_names, f"Residuals: {kind}")
    return fig


def _ref_text(name: str) -> str:
    if name.startswith("ref_v"):
        return f"velocity reference {name[5:]}"
    return f"reference {name[4:]}" if name.startswith("ref_") else f"reference {name}"


def plot_cross_correlation(lags, ccf, band: float, dt: float, input_names=("x", "y", "z"),
                           output_names=("x", "y", "z"), confidence: float = 0.99, independent=None,
                           tested=None) -> Figure:
    """Input-residual cross-correlation of every reference i with every residual j (the pairs the
    independence test grades), with the band.

    Parameters
    ----------
    lags : ndarray (2 L + 1,) [samples];  ccf : ndarray (2 L + 1, m, p)
    band : float;  dt : float [s]
    independent, tested : ndarrays (m, p) of bool or None, the test's verdict per pair (in the titles)

    Returns
    -------
    Figure with an m x p grid of axes (row: reference, column: residual), stems vs lag and the +-band
    """
    m, p = ccf.shape[1], ccf.shape[2]
    fig, axes = new_figure(m, p, figsize=(FIGSIZE[0], max(4.0, 2.3 * m)), sharex=True, sharey=True)
    lag_s = np.asarray(lags) * dt
    for i in range(m):
        for j in range(p):
            ax = axes[i, j]
            ok = None if independent is None else bool(independent[i, j])
            excited = True if tested is None else bool(tested[i, j])
            color = COLORS["measured"] if ok in (None, True) else COLORS["band"]
            ax.vlines(lag_s, 0.0, np.nan_to_num(ccf[:, i, j]), color=color)
            ax.axhline(band, color=COLORS["band"], ls="--", lw=1.0,
                       label=f"{100 * confidence:g} % band" if (i, j) == (0, 0) else None)
            ax.axhline(-band, color=COLORS["band"], ls="--", lw=1.0)
            ax.axvline(0.0, color="0.6", lw=0.6)
            word = "" if ok is None else (": not excited" if not excited else (": pass" if ok else ": FAIL"))
            ax.set_title(f"{_ref_text(input_names[i])} -> residual {output_names[j]}{word}", fontsize=9,
                         color="k" if ok in (None, True) else COLORS["band"])
            if i == m - 1:
                ax.set_xlabel("lag [s] (> 0: input leads)")
            if j == 0:
                ax.set_ylabel("cross-corr. [-]")
    axes[0, 0].legend(loc="upper right")
    fig.suptitle("Input-residual cross-correlation (lags >= 0, input leading, are tested)")
    return fig


def plot_singular_values(singular_values, order: int) -> Figure:
    """Singular values of one subspace step (log scale) with the chosen order marked.

    Returns
    -------
    Figure with one axis: the singular values (1 line), the chosen ones
    highlighted, and a vertical line between ``order`` and ``order + 1``
    """
    sv = np.asarray(singular_values, float)
    idx = np.arange(1, sv.size + 1)
    fig, axes = new_figure(1, 1, figsize=(FIGSIZE[0], 4.5))
    ax = axes[0, 0]
    ax.semilogy(idx, sv, "o-", color=COLORS["measured"], label="singular values")
    ax.semilogy(idx[:order], sv[:order], "o", ms=8, mfc="none", color=COLORS["chosen"], label=f"kept (order {order})")
    ax.axvline(order + 0.5, color=COLORS["chosen"], ls="--", lw=1.0)
    ax.set_xlabel("index [-]")
    ax.set_ylabel("singular value [-]")
    ax.set_title(f"Subspace singular values; chosen order n = {order}")
    ax.legend(loc="upper right")
    return fig


def plot_singular_values_per_axis(per_axis: dict, shown: int = 20) -> Figure:
    """The singular values of each axis's own subspace step, each with its own cut.

    Parameters
    ----------
    per_axis : dict {axis: (singular values (k,), chosen order)}
    shown : int, at most this many leading values are drawn

    Returns
    -------
    Figure with one axis per block: values (1 line, the axis colour), the kept ones circled,
    a dashed vertical line at the cut (between ``order`` and ``order + 1``)
    """
    names = list(per_axis)
    fig, axes = new_figure(1, len(names), figsize=(FIGSIZE[0], 4.0), sharey=True)
    for j, (ax, name) in enumerate(zip(axes[0], names)):
        sv, order = per_axis[name]
        sv = np.asarray(sv, float)[:shown]
        idx = np.arange(1, sv.size + 1)
        col = AXIS_COLORS[j % len(AXIS_COLORS)]
        ax.semilogy(idx, sv, "o-", ms=4, color=col, label="singular values")
        ax.semilogy(idx[:order], sv[:order], "o", ms=9, mfc="none", mew=1.5, color="k", label=f"kept ({order})")
        ax.axvline(order + 0.5, color=COLORS["chosen"], ls="--", lw=1.0, label="cut")
        if order < sv.size and sv[order] > 0:
            ax.annotate(f"gap x{sv[order - 1] / sv[order]:.0f}", (order + 0.5, np.sqrt(sv[order - 1] * sv[order])),
                        xytext=(6, 0), textcoords="offset points", fontsize=8, va="center")
        ax.set_title(f"axis {name}: order {order}")
        ax.set_xlabel("index [-]")
        ax.legend(loc="upper right")
    axes[0, 0].set_ylabel("singular value [-]")
    fig.suptitle("Subspace singular values per axis, each with its own cut")
    return fig


def plot_bode(emp, f_model, H_model, axes_names=("x", "y", "z"), threshold: float = 0.9, band=None) -> Figure:
    """Per axis: the model's frequency response (reference j -> position j) against the H1 estimate
    from the data, with the coherence.

    Parameters
    ----------
    emp : sysid.validation.frequency.EmpiricalResponse
    f_model : ndarray (k,) [Hz];  H_model : ndarray (k, p) complex, the model at ``f_model``
    threshold : float, coherence from which estimate points are drawn solid (fainter below)
    band : dict or None, the model set's confidence band at ``f_model``
        (:meth:`sysid.identification.uncertainty.ModelSet.bode_band`), drawn shaded

    Returns
    -------
    Figure with 3 rows (gain [dB], phase [deg], coherence [-]) x p columns, log frequency axis
    """
    p = H_model.shape[1]
    fig, axes = new_figure(3, p, figsize=(FIGSIZE[0], 8.0), sharex=True, gridspec_kw={"height_ratios": [3, 2, 1.2]})
    for j in range(p):
        col = AXIS_COLORS[j % len(AXIS_COLORS)]
        ok = emp.coherence[:, j] >= threshold
        g_e = 20 * np.log10(np.maximum(np.abs(emp.H[:, j]), 1e-12))
        ph_e = np.degrees(np.angle(emp.H[:, j]))
        g_m = 20 * np.log10(np.maximum(np.abs(H_model[:, j]), 1e-12))
        ph_m = np.degrees(np.unwrap(np.angle(H_model[:, j])))
        # the estimate's phase on the model's branch (wrapped to within 180 deg of it)
        ph_mi = np.interp(emp.f, f_model, ph_m)
        ph_e = ph_mi + (ph_e - ph_mi + 180.0) % 360.0 - 180.0
        a_g, a_p, a_c = axes[0, j], axes[1, j], axes[2, j]
        a_g.semilogx(emp.f[~ok], g_e[~ok], ".", ms=3, color="0.65", label=f"data, coherence < {threshold:g} (unreliable)")
        a_g.semilogx(emp.f[ok], g_e[ok], ".", ms=5, color=col, label="data (H1 estimate)")
        if band is not None:
            lab = f"model, {100 * band['level']:g} % confidence band"
            a_g.fill_between(f_model, band["gain_db_lower"][:, j], band["gain_db_upper"][:, j], color="0.55",
                             alpha=0.35, lw=0, label=lab)
            shift = ph_m - band["phase_deg"][:, j]  # the band on the plotted branch
            a_p.fill_between(f_model, band["phase_deg_lower"][:, j] + shift, band["phase_deg_upper"][:, j] + shift,
                             color="0.55", alpha=0.35, lw=0)
        a_g.semilogx(f_model, g_m, "-", color="k", lw=1.4, label="model")
        a_p.semilogx(emp.f[~ok], ph_e[~ok], ".", ms=3, color="0.65")
        a_p.semilogx(emp.f[ok], ph_e[ok], ".", ms=5, color=col)
        a_p.semilogx(f_model, ph_m, "-", color="k", lw=1.4)
        a_c.semilogx(emp.f, emp.coherence[:, j], "-", color=col, lw=1.0)
        a_c.axhline(threshold, color=COLORS["band"], ls="--", lw=0.8)
        a_c.set_ylim(0.0, 1.05)
        lo = emp.f[0]
        hi = min(f_model[-1], BODE_FMAX_HZ)
        a_g.set_xlim(lo, hi)
        shown = (f_model >= lo) & (f_model <= hi)
        ph_rng = np.r_[ph_m[shown], ph_e[ok & (emp.f <= hi)]]
        a_p.set_ylim(np.nanmin(ph_rng) - 45.0, np.nanmax(ph_rng) + 45.0)
        finite = g_m[np.isfinite(g_m)]
        a_g.set_ylim(max(-60.0, min(finite.min(), np.nanmin(g_e[ok]) if ok.any() else 0.0) - 5.0),
                     max(finite.max(), np.nanmax(g_e[ok]) if ok.any() else 0.0) + 5.0)
        a_g.set_title(f"reference {axes_names[j]} -> position {axes_names[j]}"
                      + (f" ({DIRECTIONS[axes_names[j]]})" if axes_names[j] in DIRECTIONS else ""))
        a_c.set_xlabel("frequency [Hz]")
        if j == 0:
            a_g.set_ylabel("gain [dB]")
            a_p.set_ylabel("phase [deg]")
            a_c.set_ylabel("coherence [-]")
    axes[0, 0].legend(loc="lower left")
    _frame_title(fig, axes_names, f"Frequency response: model vs data (Welch H1, {emp.windows} windows of "
                                  f"{emp.nperseg} samples)")
    return fig


def plot_steps(data_steps, model_steps, dt: float, unit_steps=None, axes_names=("x", "y", "z"),
               xmax: float = 15.0, unit_band=None) -> Figure:
    """Normalised step responses, model vs data, per axis.

    Parameters
    ----------
    data_steps, model_steps : list (one per axis) of lists of arrays (n_k,),
        normalised responses ``(y - initial) / (final - initial)`` from each step
    dt : float [s]
    unit_steps : list (one per axis) of arrays, the model's own unit step
        divided by its DC gain, or None
    xmax : float, longest time shown after a step [s] (windows may run longer)
    unit_band : dict or None, ``lower``, ``upper`` (k, p) and ``level``: the model set's confidence band
        of the unit step, normalised as ``unit_steps``, drawn shaded

    Returns
    -------
    Figure with one axis per channel; data lines solid, model lines dashed
    """
    p = len(data_steps)
    fig, axes = new_figure(1, p, figsize=(FIGSIZE[0], 4.0), sharey=True)
    for j, ax in enumerate(axes[0]):
        for i, (d, m) in enumerate(zip(data_steps[j], model_steps[j])):
            t = np.arange(d.size) * dt
            ax.plot(t, d, color=COLORS["measured"], lw=0.9, alpha=0.8, label="data" if i == 0 else None)
            ax.plot(t, m, color=COLORS["model"], lw=0.9, ls="--", label="model, same window" if i == 0 else None)
        if unit_band is not None:
            tb = np.arange(unit_band["lower"].shape[0]) * dt
            ax.fill_between(tb, unit_band["lower"][:, j], unit_band["upper"][:, j], color="0.55", alpha=0.35, lw=0,
                            label=f"model, {100 * unit_band['level']:g} % confidence band")
        if unit_steps is not None:
            us = unit_steps[j]
            ax.plot(np.arange(us.size) * dt, us, color="k", lw=1.6, label="model, from rest")
        ax.axhline(1.0, color="0.6", lw=0.8)
        ax.axhspan(0.98, 1.02, color="0.85", alpha=0.6, lw=0)
        longest = max([d.size for d in data_steps[j]] + [0 if unit_steps is None else unit_steps[j].size]) * dt
        ax.set_xlim(0.0, min(longest, xmax))
        direction = f", {DIRECTIONS[axes_names[j]]}" if axes_names[j] in DIRECTIONS else ""
        ax.set_title(f"axis {axes_names[j]}{direction} ({len(data_steps[j])} steps)")
        ax.set_xlabel("time since step [s]")
    axes[0, 0].set_ylabel("normalised response [-]")
    axes[0, 0].legend(loc="lower right")
    _frame_title(fig, axes_names, "Normalised step responses")
    return fig


def plot_top_view(segments, names=None, sources=(), title="Held-out segments") -> Figure:
    """The evaluated flights seen from above, north up and east right: reference, measured and
    model-simulated horizontal position (the paper frame's x, y).

    Parameters
    ----------
    segments : list of (u, y, y_sim), arrays (n_i, >= 2) [m], paper frame (x north, y east)
    names : sequence of str or None, each segment's name, written at its start
    sources : the lab's frames the data came from (dataset ``frame.source``), named in the axis labels
    title : str

    Returns
    -------
    Figure with one axis: 3 lines (reference, measured, model; segments NaN-separated), a marker
    and a name at each segment's start, the compass
    """
    from sysid.validation.topview import east_north, frame_top_view

    fig, axes = new_figure(1, 1, figsize=(FIGSIZE[0], 7.5))
    ax = axes[0, 0]
    gap = np.full((1, 2), np.nan)
    joined = [np.vstack([np.vstack([east_north(seg[k][:, :2]), gap]) for seg in segments]) for k in range(3)]
    for xy, style, label in zip(joined, (("--", COLORS["reference"]), ("-", COLORS["measured"]),
                                         ("-", COLORS["model"])), ("reference", "measured", "model (simulated)")):
        ax.plot(xy[:, 0], xy[:, 1], ls=style[0], color=style[1], lw=1.0, label=label)
    starts = np.array([east_north(seg[1][0, :2]) for seg in segments])
    ax.plot(starts[:, 0], starts[:, 1], "ks", ms=6, label="segment start")
    for k, ((e, n), name) in enumerate(zip(starts, names or [])):  # stacked: flights often start at one point
        ax.annotate(name, (e, n), xytext=(8, -4 - 11 * k), textcoords="offset points", fontsize=8, color="0.3",
                    va="top", gid="segment-name")
    pts = np.vstack([seg[k][:, :2] for seg in segments for k in range(3)])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.1 * max(float(np.max(hi - lo)), 0.5)
    frame_top_view(ax, lo - pad, hi + pad, sources)
    ax.legend(loc="upper right")
    with matplotlib.rc_context(STYLE):
        fig.suptitle(f"Top view, north up, east right: {title[:1].lower()}{title[1:]}\n{FRAME_NOTE}")
    return fig


def _plot_pz(ax, modes, transform=None, ms=9):
    """Poles (x) and zeros (o) per axis, each in its axis colour; later axes drawn smaller so shared
    modes show every colour."""
    for j, m in enumerate(modes):
        col = AXIS_COLORS[j % len(AXIS_COLORS)]
        size = ms - 2.0 * j
        pz = m.poles if transform is None else transform(m.poles)
        zz = m.zeros if transform is None else transform(m.zeros)
        ax.plot(pz.real, pz.imag, "x", ms=size, mew=2, color=col, label=f"poles {m.axis}")
        if zz.size:
            ax.plot(zz.real, zz.imag, "o", ms=size - 1, mfc="none", mew=1.5, color=col, label=f"zeros {m.axis}")


def plot_poles(discrete_poles, continuous_poles, dt: float | None = None, discrete_modes=None,
               continuous_modes=None) -> Figure:
    """Poles and zeros of the discrete model (with the unit circle) and the continuous one.

    Parameters
    ----------
    discrete_poles : ndarray (n,) complex, or None
    continuous_poles : ndarray (n,) complex [1/s], or None
    dt : float [s], for the title
    discrete_modes, continuous_modes : list of sysid.validation.modes.AxisModes or None: poles and zeros
        per axis (coloured by axis); without them every pole is drawn in one colour, and no zero

    Returns
    -------
    Figure with 2 main axes (z plane, s plane).  The z plane has an inset zooming on z = 1 (where
    fast-sampled poles cluster); the s plane frames the dominant modes and lists, in a box, the poles
    and zeros outside the view.
    """
    from sysid.validation.modes import dominant_span

    fig, axes = new_figure(1, 2, figsize=(FIGSIZE[0], 5.5))
    ax = axes[0, 0]
    th = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(th), np.sin(th), color="0.5", lw=1.0, label="unit circle")
    if discrete_poles is not None:
        z = np.asarray(discrete_poles)
        if discrete_modes:
            ax.plot(z.real, z.imag, ".", ms=4, color="0.6", label="all poles")
            _plot_pz(ax, discrete_modes)
        else:
            ax.plot(z.real, z.imag, "x", ms=9, mew=2, color=COLORS["model"], label="poles")
        ax.set_title(f"discrete model (dt = {dt:.4g} s)\nmax |z| = {np.max(np.abs(z)):.5f}" if dt else "discrete model")
        dom = z
        if discrete_modes:
            dom = np.array([p for m in discrete_modes for p, w in zip(m.poles, m.weights) if w >= 0.05] or list(z))
        r = max(1e-3, 1.3 * np.max(np.abs(dom - 1.0)))
        zoom = ax.inset_axes([0.06, 0.06, 0.4, 0.4])
        zoom.plot(np.cos(th), np.sin(th), color="0.5", lw=1.0)
        zoom.plot(z.real, z.imag, "x", ms=7, mew=1.5, color=COLORS["model"] if not discrete_modes else "0.6")
        if discrete_modes:
            _plot_pz(zoom, discrete_modes, ms=7)
        zoom.set_xlim(1.0 - r, 1.0 + 0.3 * r)
        zoom.set_ylim(-r, r)
        zoom.set_title("zoom near z = 1 (dominant poles)", fontsize=8)
        zoom.tick_params(labelsize=7)
        ax.set_xlim(-1.35, 1.35)
        ax.set_ylim(-1.35, 1.35)
        _off_view_box(ax, discrete_modes, z, lambda v: abs(v.real) <= 1.35 and abs(v.imag) <= 1.35, "")
    ax.set_xlabel("Re z [-]")
    ax.set_ylabel("Im z [-]")
    ax.set_aspect("equal", adjustable="box")
    ax.legend(loc="upper right", fontsize=7, ncols=2)
    ax = axes[0, 1]
    if continuous_poles is not None:
        s = np.asarray(continuous_poles)
        if continuous_modes:
            span = 1.3 * dominant_span(continuous_modes)
        else:
            span = 1.2 * np.max(np.abs(s))
        span = max(span, 1e-3)
        ax.axvspan(-10 * span, 0.0, color=COLORS["baseline"], alpha=0.08, lw=0, label="stable half plane")
        if continuous_modes:
            ax.plot(s.real, s.imag, ".", ms=4, color="0.6", label="all poles")
            _plot_pz(ax, continuous_modes)
        else:
            ax.plot(s.real, s.imag, "x", ms=9, mew=2, color=COLORS["model"], label="poles")
        ax.set_xlim(-span, 0.3 * span)
        ax.set_ylim(-span, span)
        inside = lambda v: abs(v.imag) <= span and -span <= v.real <= 0.3 * span  # noqa: E731
        _off_view_box(ax, continuous_modes, s, inside, "1/s")
        ax.set_title(f"continuous model, max Re s = {np.max(s.real):.4f} 1/s\n(view framed on the dominant modes)")
    else:
        ax.set_title("continuous model: none")
    ax.axvline(0.0, color="0.5", lw=1.0)
    ax.set_xlabel("Re s [1/s]")
    ax.set_ylabel("Im s [rad/s]")
    if continuous_poles is not None:
        ax.legend(loc="upper left", fontsize=7, ncols=2)
    per_axis = bool(discrete_modes or continuous_modes)
    fig.suptitle("Poles (x) and zeros (o), coloured by axis" if per_axis else
                 "Poles (x) of the model (no position reference per axis: one colour, no zeros)")
    return fig


def _complex_text(v, unit: str = "1/s") -> str:
    u = f" {unit}" if unit else ""
    if abs(v.imag) < 1e-9:
        return f"{v.real:.4g}{u}"
    return f"{v.real:.4g} +- {abs(v.imag):.4g}j{u}"


def _off_view_box(ax, modes, poles, inside, unit: str) -> None:
    """List, in a box in the lower right corner, the poles and zeros outside the view (one of each
    conjugate pair)."""
    off = []
    shown = np.concatenate([m.poles for m in modes]) if modes else np.zeros(0, complex)
    for m in modes or []:
        for kind, vals in (("pole", m.poles), ("zero", m.zeros)):
            off += [f"{kind} {m.axis}: {_complex_text(v, unit)}" for v in vals
                    if not inside(v) and v.imag >= -1e-9]
    # poles of no axis channel (uncontrollable or unobservable from it), or every pole without modes
    for v in np.asarray(poles):
        if not inside(v) and v.imag >= -1e-9 and not np.any(np.abs(shown - v) <= 1e-9 * max(1.0, abs(v))):
            off.append(f"pole: {_complex_text(v, unit)}")
    off = sorted(set(off))
    if off:
        ax.text(0.98, 0.02, "outside this view:\n" + "\n".join(off[:8]) + ("\n..." if len(off) > 8 else ""),
                transform=ax.transAxes, fontsize=8, va="bottom", ha="right",
                bbox={"fc": "white", "ec": "0.6", "alpha": 0.9})


def _normalised(y, initial, final):
    return (np.asarray(y, float) - initial) / (final - initial)


def _per_axis_singular_values(model) -> dict | None:
    """{axis: (values, chosen order)} from a decoupled model's decisions, or None."""
    per = (model.decisions or {}).get("per_axis")
    if not isinstance(per, dict) or not per:
        return None
    out = {}
    for axis, d in per.items():
        sv = d.get("singular_values") if isinstance(d, dict) else None
        chosen = ((d.get("order") or {}).get("chosen") if isinstance(d, dict) else None)
        if not sv or not isinstance(chosen, int):
            return None
        out[axis] = (np.asarray(sv, float), chosen)
    return out


def validation_figures(result) -> dict[str, Figure]:
    """Every figure of a :class:`sysid.validation.validate.ValidationResult`, keyed by file stem.

    On training data every figure says so in its title.
    """
    from sysid.validation.modes import axis_modes

    segs, model, names = result.segments, result.model, result.outputs
    dt = model.dt
    mset = getattr(result, "model_set", None)
    label = {
        "held-out": "Held-out segments (never seen by identification)",
        "unseen": "Unseen flights (never given to identification)",
        "held-out + unseen": "Held-out segments and unseen flights (never seen by identification)",
        "training": "TRAINING segments (not a held-out validation)",
    }.get(result.split["evaluated_on"], "Segments (model records no split)")
    ind = result.independence
    seg_names = [getattr(result, "labels", {}).get(s.name, s.name) for s in segs]
    figs = {
        "tracking": plot_tracking([(s.u, s.y, s.y_sim) for s in segs], dt, names, label, result.fit_percent,
                                  seg_names),
        "residuals": plot_residuals(
            [s.residuals for s in segs], dt, result.whiteness.lags, result.whiteness.acf,
            result.whiteness.band, names, result.whiteness.confidence, result.residual_kind, seg_names,
        ),
        "cross_correlation": plot_cross_correlation(
            ind.lags, ind.ccf, ind.band, dt, model.inputs, names, ind.confidence, ind.independent, ind.tested,
        ),
    }
    pos = model.reference_columns()
    if is_position_frame(names) and pos is not None:
        figs["top_view"] = plot_top_view([(s.u[:, pos], s.y, s.y_sim) for s in segs], seg_names,
                                         getattr(result, "sources", ()), label)
    fr = getattr(result, "frequency", None)
    if fr is not None:
        from sysid.validation.frequency import COHERENT, model_response

        f_model = np.logspace(np.log10(fr.f[0]), np.log10(0.5 / dt), 400)
        band = None if mset is None else mset.bode_band(f_model)
        figs["bode"] = plot_bode(fr, f_model, model_response(model, f_model, pos), names, COHERENT, band)
    per_axis = _per_axis_singular_values(model)
    if per_axis:
        figs["singular_values"] = plot_singular_values_per_axis(per_axis)
    elif model.singular_values is not None and model.singular_values.size:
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
        unit_band = None
        if mset is not None:
            sb = mset.step_band()
            g = np.diag(mset.nominal.dc_gain()[:, pos]) if pos is not None else gain
            unit_band = {"lower": sb["lower"] / g, "upper": sb["upper"] / g, "level": sb["level"]}
        figs["steps"] = plot_steps(data, sim, dt, unit, names, unit_band=unit_band)
    dmodes = cmodes = None
    if pos is not None:
        if model.discrete is not None:
            d = model.discrete
            dmodes = axis_modes(d.A, d.B, d.C, d.D, names, pos, continuous=False)
        if model.continuous is not None:
            c = model.continuous
            cmodes = axis_modes(c.A, c.B, c.C, c.D, names, pos, continuous=True)
    figs["poles"] = plot_poles(
        None if model.discrete is None else np.linalg.eigvals(model.discrete.A),
        None if model.continuous is None else np.linalg.eigvals(model.continuous.A),
        dt, dmodes, cmodes,
    )
    if result.on_training:
        for fig in figs.values():
            old = fig.get_suptitle()
            if "TRAINING" not in old:
                with matplotlib.rc_context(STYLE):
                    fig.suptitle((old + " " if old else "") + "(TRAINING data, not held out)", color=COLORS["band"])
    return figs
