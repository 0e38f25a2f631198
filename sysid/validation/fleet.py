"""Fleet statistics: which vehicle has drifted from the fleet?

Given one identified model per vehicle (and, optionally, each model's fit on that
vehicle's flights) and the fleet model (one model on every vehicle's logs), this
module reports per vehicle the simulation fit, the continuous poles, the DC gain,
and a distance from the fleet with a threshold; ``outliers`` lists the vehicles
beyond it.

The statistic (documented in ``fleet.json`` itself, key ``statistic``):

- Features, per output axis ``a`` of each vehicle's model: the real part [1/s] and the
  magnitude (natural frequency) [rad/s] of the axis's dominant continuous pole -- the
  pole of the transfer function reference_a -> position_a with the largest real part
  (the slowest), after cancelling the modes that input does not reach or that output does
  not see -- and the DC gain ``G_aa`` (position reference a to position a).
- For every feature ``f``: the fleet's median ``med_f`` and median absolute deviation
  ``MAD_f`` over the vehicles, and the robust z-score of vehicle ``v``,
  ``z = 0.6745 (f_v - med_f) / max(MAD_f, MAD_FLOOR |med_f|)``
  (Iglewicz and Hoaglin's modified z-score; 0.6745 makes it a standard normal score
  for Gaussian spread; the floor of 1 % of the median keeps a fleet whose vehicles
  agree to identification noise from flagging that noise).
- The distance of a vehicle is its largest ``|z|`` over the features, and the vehicle is
  an outlier when the distance exceeds :data:`THRESHOLD` = 3.5 (Iglewicz and Hoaglin's
  recommended cut).  With fewer than :data:`MIN_VEHICLES` vehicles no vehicle is flagged
  (a median of two says nothing).

:func:`write_fleet_json` writes the document atomically; :func:`write_fleet_report`
writes a self-contained HTML page (table plus embedded PNG plots) in the style of
:mod:`sysid.validation.report` and :mod:`sysid.validation.plots`.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import numpy as np

from sysid.atomic import atomic_file, write_json
from sysid.identification.bdx0 import estimate_x0_segment, simulate_segment
from sysid.validation.metrics import fit_percent
from sysid.validation.plots import AXIS_COLORS, COLORS, new_figure, png_bytes
from sysid.validation.report import CSS, _table

THRESHOLD = 3.5
"""Robust z-score beyond which a vehicle is an outlier."""
MAD_FLOOR = 0.01
"""Smallest MAD used, as a fraction of the feature's fleet median."""
MIN_VEHICLES = 3
Z_SCALE = 0.6745
FEATURES = ("pole_real", "pole_abs", "dc_gain")
FEATURE_TEXT = {
    "pole_real": "real part of the dominant continuous pole [1/s]",
    "pole_abs": "natural frequency |s| of the dominant continuous pole [rad/s]",
    "dc_gain": "DC gain, position reference to position",
}


def _matrices(model):
    c = model.continuous
    return np.asarray(c.A, float), np.asarray(c.B, float), np.asarray(c.C, float), np.asarray(c.D, float)


def axis_poles(model, axis: int) -> np.ndarray:
    """Continuous poles of reference ``axis`` -> position ``axis`` (the modes that input reaches
    and that output sees), sorted slowest first (largest real part)."""
    A, B, C, _ = _matrices(model)
    n = A.shape[0]
    lam, V = np.linalg.eig(A)
    W = np.linalg.inv(V)
    b = W @ B[:, axis]  # modal input gains
    c = C[axis] @ V  # modal output gains
    scale = max(np.max(np.abs(b * c)), 1e-300)
    keep = np.abs(b * c) > 1e-9 * scale
    poles = lam[keep] if keep.any() else lam
    if n == 0:
        return np.zeros(0, complex)
    return poles[np.lexsort((np.abs(poles.imag), -poles.real))]


def dc_gain(model) -> np.ndarray:
    """``G = D - C A^-1 B`` of the continuous model (p, m)."""
    A, B, C, D = _matrices(model)
    return D - C @ np.linalg.solve(A, B)


def features(model) -> dict:
    """Per axis: ``{axis: {"pole_real", "pole_abs", "dc_gain", "dominant_pole": [re, im]}}``."""
    G = dc_gain(model)
    out = {}
    for a, name in enumerate(model.outputs):
        p = axis_poles(model, a)[0]
        out[name] = {"pole_real": float(p.real), "pole_abs": float(abs(p)), "dc_gain": float(G[a, a]),
                     "dominant_pole": [float(p.real), float(abs(p.imag))]}
    return out


def fit_on(model, segments) -> dict:
    """Simulation fit [%] of ``model`` on ``segments`` (IOData or (u, y) pairs), initial state
    fitted per segment, pooled per axis: ``{axis: fit, "mean": mean}``.  A segment with unmeasured
    outputs (``IOData.measured``) counts its measured samples only."""
    d = model.discrete
    A, B, C, D = (np.asarray(M, float) for M in (d.A, d.B, d.C, d.D))
    c = np.asarray(model.y0, float)
    ys, yh = [], []
    for s in segments:
        u, y = (np.asarray(s.u, float), np.asarray(s.y, float)) if hasattr(s, "u") else map(np.asarray, s)
        measured = getattr(s, "measured", None)
        if measured is not None:
            from sysid.identification.missing import simulate_from_measured

            ys.append(y[measured])
            yh.append(simulate_from_measured(model, u, y, measured)[measured])
            continue
        x0 = estimate_x0_segment(A, B, C, D, c, u, y)
        ys.append(y)
        yh.append(simulate_segment(A, B, C, D, c, u, x0))
    f = fit_percent(ys, yh)
    out = {name: float(v) for name, v in zip(model.outputs, f)}
    out["mean"] = float(np.nanmean(f))
    return out


def _robust(values: np.ndarray):
    med = float(np.median(values))
    mad = float(np.median(np.abs(values - med)))
    return med, mad, max(mad, MAD_FLOOR * abs(med), 1e-12)


def fleet_statistics(models: dict, fleet_model, fits: dict | None = None, *, flights: dict | None = None,
                     threshold: float = THRESHOLD) -> dict:
    """The fleet document (what ``fleet.json`` holds).

    Parameters
    ----------
    models : dict {vehicle id: StateSpaceModel}, one per vehicle
    fleet_model : StateSpaceModel, identified on every vehicle's logs
    fits : dict {vehicle id: {axis: fit %, "mean": ...}} or None (see :func:`fit_on`)
    flights : dict {vehicle id: number of logs} or None
    threshold : float, robust z-score beyond which a vehicle is an outlier
    """
    if not models:
        raise ValueError("fleet_statistics: no vehicle models")
    ids = list(models)
    feats = {v: features(models[v]) for v in ids}
    axes = list(fleet_model.outputs)
    spread = {}
    for a in axes:
        spread[a] = {}
        for f in FEATURES:
            vals = np.array([feats[v][a][f] for v in ids])
            med, mad, used = _robust(vals)
            spread[a][f] = {"median": med, "mad": mad, "scale": used}
    vehicles, outliers = {}, []
    enough = len(ids) >= MIN_VEHICLES
    for v in ids:
        z = {a: {f: Z_SCALE * (feats[v][a][f] - spread[a][f]["median"]) / spread[a][f]["scale"] for f in FEATURES}
             for a in axes}
        dist = max(abs(x) for za in z.values() for x in za.values())
        worst = max(((a, f) for a in axes for f in FEATURES), key=lambda af: abs(z[af[0]][af[1]]))
        out = bool(enough and dist > threshold)
        poles = np.linalg.eigvals(_matrices(models[v])[0])
        vehicles[v] = {
            "flights": None if flights is None else int(flights.get(v, 0)),
            "fit_percent": None if fits is None else fits.get(v),
            "poles": [[float(p.real), float(p.imag)] for p in sorted(poles, key=lambda p: (-p.real, p.imag))],
            "dominant_pole": {a: feats[v][a]["dominant_pole"] for a in axes},
            "dc_gain": {a: feats[v][a]["dc_gain"] for a in axes},
            "natural_frequency": {a: feats[v][a]["pole_abs"] for a in axes},
            "z": z,
            "distance": float(dist),
            "worst_feature": f"{worst[1]} on axis {worst[0]}",
            "outlier": out,
        }
        if out:
            outliers.append(v)
    ffeat = features(fleet_model)
    fpoles = np.linalg.eigvals(_matrices(fleet_model)[0])
    return {
        "statistic": {
            "name": "robust z-score (modified z-score, Iglewicz and Hoaglin)",
            "definition": "z = 0.6745 (f - median_f) / max(MAD_f, 0.01 |median_f|) over the vehicles, per axis and "
                          "feature; distance = max |z| over the features; outlier when distance > threshold",
            "features": {f: FEATURE_TEXT[f] for f in FEATURES},
            "dominant_pole": "pole of reference_a -> position_a with the largest real part (slowest), after "
                             "cancelling modes that input does not reach or that output does not see",
            "threshold": float(threshold),
            "mad_floor": MAD_FLOOR,
            "min_vehicles": MIN_VEHICLES,
        },
        "fleet": {
            "poles": [[float(p.real), float(p.imag)] for p in sorted(fpoles, key=lambda p: (-p.real, p.imag))],
            "dominant_pole": {a: ffeat[a]["dominant_pole"] for a in axes},
            "dc_gain": {a: ffeat[a]["dc_gain"] for a in axes},
            "spread": spread,
        },
        "vehicles": vehicles,
        "outliers": outliers,
    }


def write_fleet_json(path, doc: dict) -> Path:
    """Write the fleet document atomically (nothing half-written on failure)."""
    return write_json(path, doc)


# -- report -------------------------------------------------------------------------------------
def _band(ax, med, scale, threshold, color):
    half = threshold * scale / Z_SCALE
    ax.axhspan(med - half, med + half, color=color, alpha=0.12, lw=0)
    ax.axhline(med, color=color, lw=0.8, ls="--")


def fleet_figures(doc: dict) -> dict:
    """Figures of the fleet report: ``{"poles", "dc_gain", "fit", "pole_map"}`` (matplotlib Figures)."""
    ids = list(doc["vehicles"])
    axes = list(doc["fleet"]["dc_gain"])
    thr = doc["statistic"]["threshold"]
    x = np.arange(len(ids))
    out_mask = np.array([doc["vehicles"][v]["outlier"] for v in ids])
    figs = {}

    fig, grid = new_figure(2, len(axes), figsize=(11.0, 6.5), sharex=True)
    for j, a in enumerate(axes):
        for r, (f, key, label) in enumerate((("pole_real", "dominant_pole", "Re dominant pole [1/s]"),
                                             ("pole_abs", "natural_frequency", "|dominant pole| [rad/s]"))):
            ax = grid[r, j]
            if key == "dominant_pole":
                vals = np.array([doc["vehicles"][v][key][a][0] for v in ids])
            else:
                vals = np.array([doc["vehicles"][v][key][a] for v in ids])
            s = doc["fleet"]["spread"][a][f]
            _band(ax, s["median"], s["scale"], thr, AXIS_COLORS[j])
            ax.plot(x[~out_mask], vals[~out_mask], "o", color=AXIS_COLORS[j], ms=5)
            ax.plot(x[out_mask], vals[out_mask], "X", color=COLORS["chosen"], ms=9, label="outlier")
            if r == 0:
                ax.set_title(f"axis {a}")
            ax.set_ylabel(label)
            if out_mask.any():
                ax.legend(loc="best")
    for ax in grid[-1]:
        ax.set_xticks(x, ids, rotation=90, fontsize=7)
    fig.suptitle(f"Dominant pole per vehicle; band: fleet median ± {thr:g} robust z (MAD units)")
    figs["poles"] = fig

    fig, grid = new_figure(1, len(axes), figsize=(11.0, 3.8))
    for j, a in enumerate(axes):
        ax = grid[0, j]
        vals = np.array([doc["vehicles"][v]["dc_gain"][a] for v in ids])
        s = doc["fleet"]["spread"][a]["dc_gain"]
        _band(ax, s["median"], s["scale"], thr, AXIS_COLORS[j])
        ax.plot(x[~out_mask], vals[~out_mask], "o", color=AXIS_COLORS[j], ms=5)
        ax.plot(x[out_mask], vals[out_mask], "X", color=COLORS["chosen"], ms=9)
        ax.set_title(f"DC gain, axis {a}")
        ax.set_xticks(x, ids, rotation=90, fontsize=7)
    figs["dc_gain"] = fig

    fig, grid = new_figure(1, 1, figsize=(11.0, 3.8))
    ax = grid[0, 0]
    width = 0.8 / max(len(axes), 1)
    for j, a in enumerate(axes):
        vals = [np.nan if not doc["vehicles"][v]["fit_percent"] else doc["vehicles"][v]["fit_percent"].get(a, np.nan)
                for v in ids]
        ax.bar(x + (j - (len(axes) - 1) / 2) * width, vals, width, color=AXIS_COLORS[j], label=f"axis {a}")
    ax.set_ylabel("simulation fit [%]")
    ax.set_xticks(x, ids, rotation=90, fontsize=7)
    ax.legend(loc="lower right", ncols=len(axes))
    ax.set_title("Fit per vehicle (its own model on its flights)")
    figs["fit"] = fig

    fig, grid = new_figure(1, 1, figsize=(7.5, 5.5))
    ax = grid[0, 0]
    for v in ids:
        p = np.array(doc["vehicles"][v]["poles"])
        bad = doc["vehicles"][v]["outlier"]
        ax.plot(p[:, 0], p[:, 1], "x", color=COLORS["chosen"] if bad else "0.55", ms=8 if bad else 5,
                label=f"{v} (outlier)" if bad else None)
    fp = np.array(doc["fleet"]["poles"])
    ax.plot(fp[:, 0], fp[:, 1], "+", color=COLORS["measured"], ms=11, mew=2, label="fleet model")
    ax.axvline(0, color="0.3", lw=0.8)
    ax.set_xlabel("Re s [1/s]")
    ax.set_ylabel("Im s [rad/s]")
    ax.set_title("Continuous poles: every vehicle (grey), outliers (red), the fleet model (blue)")
    ax.legend(loc="best")
    figs["pole_map"] = fig
    return figs


CAPTIONS = {
    "poles": "Dominant continuous pole of each axis per vehicle (real part, natural frequency); the band is the "
             "fleet median plus or minus the threshold in robust z (MAD units); red crosses are outliers.",
    "dc_gain": "DC gain (position reference to position) per vehicle and axis, against the fleet's band.",
    "fit": "Simulation fit of each vehicle's model on its own flights (initial state fitted per segment).",
    "pole_map": "Every vehicle's continuous poles in the complex plane, with the fleet model's.",
}


NO_PLOTS = '<p class="explain">No plots (plots off): the table alone.</p>'


def render_fleet_report(doc: dict, images: dict, title: str = "Fleet report") -> str:
    """The self-contained HTML page (images: {name: PNG bytes})."""
    e = html.escape
    axes = list(doc["fleet"]["dc_gain"])
    header = ["vehicle", "flights", *[f"fit {a} [%]" for a in axes],
              *[f"pole {a} [1/s]" for a in axes], *[f"DC {a}" for a in axes], "distance", "worst", "outlier"]
    rows = []
    for v, d in doc["vehicles"].items():
        fit = d["fit_percent"] or {}
        cells = [e(v), "" if d["flights"] is None else str(d["flights"])]
        cells += [f"{fit[a]:.2f}" if a in fit else "" for a in axes]
        cells += [f"{d['dominant_pole'][a][0]:.3f} &plusmn; {d['dominant_pole'][a][1]:.3f}j" for a in axes]
        cells += [f"{d['dc_gain'][a]:.4f}" for a in axes]
        cells += [f"{d['distance']:.2f}", e(d["worst_feature"]),
                  '<span class="fail">outlier</span>' if d["outlier"] else '<span class="pass">ok</span>']
        rows.append(cells)
    st = doc["statistic"]
    outl = ", ".join(doc["outliers"]) or "none"
    figs = "".join(
        f'<figure id="fig-{e(k)}"><img alt="{e(k)}" src="data:image/png;base64,'
        f'{base64.b64encode(images[k]).decode("ascii")}"><figcaption>{e(CAPTIONS.get(k, ""))}</figcaption></figure>'
        for k in images
    )
    return (
        f"<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>{e(title)}</title><style>{CSS}</style></head>"
        f"<body><h1>{e(title)}</h1>"
        f'<div class="banner verdict {"red" if doc["outliers"] else "green"}">Outliers: {e(outl)} '
        f"({len(doc['vehicles'])} vehicles)</div>"
        f"<p class=\"explain\">Distance from the fleet: {e(st['definition'])}; threshold {st['threshold']:g}. "
        f"Features: {e('; '.join(st['features'].values()))}. Dominant pole: {e(st['dominant_pole'])}.</p>"
        f"<h2>Vehicles</h2>{_table(header, rows)}<h2>Plots</h2>{figs or NO_PLOTS}</body></html>"
    )


def write_fleet_report(path, doc: dict, title: str = "Fleet report") -> Path:
    """Render the figures and write the self-contained HTML report atomically."""
    images = {k: png_bytes(f) for k, f in fleet_figures(doc).items()}
    text = render_fleet_report(doc, images, title)
    path = Path(path)
    with atomic_file(path, "w") as fh:
        fh.write(text)
    return path
