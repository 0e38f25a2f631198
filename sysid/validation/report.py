"""report.html: one self-contained validation report (images embedded, no network).

The report states where the data came from, what identification decided
(order, structure, stability enforcement), the metric tables with their
baselines, and every plot as an embedded base64 PNG, so it reads offline in
any browser.
"""

from __future__ import annotations

import base64
import html
import json
import math

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto; max-width: 1180px;
       color: #222; line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: 0.2em; }
table { border-collapse: collapse; margin: 0.6em 0 1.2em; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f2f2f2; } td.l, th.l { text-align: left; }
.banner { padding: 0.6em 1em; border-radius: 4px; font-weight: 600; margin: 0.8em 0; }
.heldout { background: #e6f2e6; border: 1px solid #7fb77f; }
.training { background: #fde2e2; border: 1px solid #d9534f; }
.unseen { background: #fff5d6; border: 1px solid #e0b84c; }
.pass { color: #1d7a1d; font-weight: 600; } .fail { color: #b52a2a; font-weight: 600; }
figure { margin: 1em 0 2em; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #555; }
pre { background: #f7f7f7; padding: 0.6em; overflow-x: auto; font-size: 0.85em; }
table.tree, table.matrix { margin: 0.1em 0; font-size: 0.95em; } td.key { font-weight: 600; background: #fafafa; }
details > summary { cursor: pointer; font-weight: 600; margin: 0.4em 0; }
"""

CAPTIONS = {
    "tracking": "Reference, measured and model-simulated position per axis (initial state estimated per segment).",
    "residuals": "Residuals and their autocorrelation with the confidence band.",
    "cross_correlation": "Cross-correlation of each reference channel with its own residual, with the band.",
    "singular_values": "Singular values of the subspace identification; the chosen order is marked.",
    "steps": "Normalised step responses: data and model on the same windows, and the model's own step from rest.",
    "poles": "Poles of the discrete model (unit circle) and of the continuous model (left half plane).",
}


def _e(x) -> str:
    return html.escape(str(x))


def _f(v, digits=2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "&ndash;"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return f"{v:.{digits}f}"
    return _e(v)


def _verdict(ok: bool) -> str:
    return '<span class="pass">pass</span>' if ok else '<span class="fail">fail</span>'


def _table(header, rows, left=1) -> str:
    th = "".join(f'<th class="{"l" if i < left else ""}">{_e(h)}</th>' for i, h in enumerate(header))
    body = "".join(
        "<tr>" + "".join(f'<td class="{"l" if i < left else ""}">{c}</td>' for i, c in enumerate(r)) + "</tr>"
        for r in rows
    )
    return f"<table><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>"


def _scalar(v) -> str:
    if isinstance(v, bool) or v is None:
        return _e(json.dumps(v))
    if isinstance(v, float):
        return _e(f"{v:.6g}")
    return _e(v)


def _is_scalar(v) -> bool:
    return v is None or isinstance(v, (bool, int, float, str))


def _tree(obj, depth: int = 0, max_items: int = 12) -> str:
    """Nested JSON-like content as nested HTML tables (scalars inline, lists of records as a table)."""
    if _is_scalar(obj):
        return _scalar(obj)
    if isinstance(obj, dict):
        if not obj:
            return "<em>none</em>"
        rows = "".join(
            f'<tr><td class="l key">{_e(k)}</td><td class="l">{_tree(v, depth + 1, max_items)}</td></tr>'
            for k, v in obj.items()
        )
        return f'<table class="tree">{rows}</table>'
    items = list(obj)
    if not items:
        return "<em>none</em>"
    if all(_is_scalar(v) for v in items):
        more = f" &hellip; ({len(items)} items)" if len(items) > max_items else ""
        return "[" + ", ".join(_scalar(v) for v in items[:max_items]) + "]" + more
    if all(isinstance(v, list) and all(_is_scalar(x) for x in v) for v in items):
        rows = "".join("<tr>" + "".join(f"<td>{_scalar(x)}</td>" for x in r) + "</tr>" for r in items[:max_items])
        return f'<table class="matrix">{rows}</table>'
    if all(isinstance(v, dict) for v in items):
        keys = list(dict.fromkeys(k for v in items for k in v))
        head = "".join(f"<th>{_e(k)}</th>" for k in keys)
        rows = "".join(
            "<tr>" + "".join(f'<td class="l">{_tree(v.get(k, ""), depth + 1, max_items)}</td>' for k in keys) + "</tr>"
            for v in items
        )
        return f'<table class="tree"><tr>{head}</tr>{rows}</table>'
    return "<br>".join(_tree(v, depth + 1, max_items) for v in items[:max_items])


def _kv(d: dict) -> str:
    return _tree(d) if d else "<p>none recorded</p>"


def _find(d, *path):
    for k in path:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def _decision_summary(dec: dict) -> str:
    """The decisions a reader looks for first: order per axis, stability enforcement, constraints."""
    rows = []
    per_axis = dec.get("per_axis") if isinstance(dec.get("per_axis"), dict) else {}
    for axis, d in per_axis.items():
        order = _find(d, "order", "chosen")
        rule = _find(d, "order", "rule")
        stab = _find(d, "stability")
        changed = stab.get("changed") if isinstance(stab, dict) else None
        delay = _find(d, "delay", "chosen")
        rows.append(
            [_e(axis), _scalar(order), _scalar(delay), _e(rule or ""),
             "&ndash;" if changed is None else ("yes" if changed else "no"), _tree(_find(d, "constraints") or {})]
        )
    table = _table(["block", "order (states)", "input delay [samples]", "order rule",
                    "stability enforcement changed the model", "constraints"], rows)
    top = {k: v for k, v in dec.items()
           if k != "per_axis" and (_is_scalar(v) or k in ("order", "delay", "stable", "dc_gain"))}
    return (table if rows else "") + (_tree(top) if top else ("" if rows else "<p>none recorded</p>"))


def _delay_text(delay) -> str:
    """Input delay per axis, e.g. 'x 3 samples (30 ms), ...'; 'none' without one."""
    if not delay:
        return "none"
    return _e(", ".join(f"{a} {d['samples']} samples ({1e3 * d['seconds']:.0f} ms)" for a, d in delay.items())
              + " (as states; see decisions['delay'])")


def _summary(metrics: dict, axes: list, on: str) -> str:
    w = metrics["whiteness"]
    k1 = metrics["prediction_fit_percent"].get("k=1", {})
    rows = []
    for a in axes:
        rows.append(
            [_e(a), _f(metrics["fit_percent"][a]), _f(k1.get(a))]
            + [_f(metrics["baselines"][b][a]) for b in metrics["baselines"]]
            + [_f(1e3 * metrics["rmse_m"][a]) if metrics["rmse_m"][a] is not None else "&ndash;",
               _verdict(w["white"][a])]
        )
    header = ["axis", f"simulation fit [%] ({on})", "1-step prediction fit [%]"]
    header += [f"{b} baseline fit [%]" for b in metrics["baselines"]] + ["RMSE [mm]", "residuals white"]
    return "<h2>Summary</h2>" + _table(header, rows)


def render_report(metrics: dict, images: dict[str, bytes], model=None, datasets=None, title="Model validation") -> str:
    """The report as one HTML string.

    Parameters
    ----------
    metrics : dict, the metrics.json content (:meth:`ValidationResult.metrics`)
    images : dict {stem: PNG bytes}, embedded in this order
    model : StateSpaceModel or None, for provenance, settings and decisions
    datasets : list of (source name, Dataset) or None, for the data provenance
    title : str

    Returns
    -------
    str, a complete HTML document with no external resources
    """
    axes = list(metrics["fit_percent"])
    on = metrics["evaluated_on"]
    cls = {"held-out": "heldout", "training": "training"}.get(on, "unseen")
    banner = {
        "held-out": "Evaluated on HELD-OUT segments never seen by identification.",
        "unseen": "Evaluated on UNSEEN flights: identification never saw these flights.",
        "held-out + unseen": "Evaluated on the model's HELD-OUT segments and on UNSEEN flights identification "
                             "never saw (fits per role below).",
        "training": "Evaluated on TRAINING data (--on-training): these numbers are NOT a held-out validation.",
    }.get(on, "The model records no training/validation split: every segment given is assumed unseen.")
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{_e(title)}</title><style>{CSS}</style></head><body>",
        f"<h1>{_e(title)}</h1>",
        f'<div class="banner {cls}" id="split-banner">{_e(banner)}</div>',
    ]
    for note in metrics.get("notes", []):
        parts.append(f"<p><strong>Note:</strong> {_e(note)}</p>")
    parts.append(_summary(metrics, axes, on))
    if metrics.get("by_role"):
        rows = []
        for role, r in metrics["by_role"].items():
            rows.append([_e(role), str(len(r["segments"]))] + [_f(r["fit_percent"][a]) for a in axes]
                        + [_f(r["baselines"].get("identity", {}).get(a)) for a in axes])
        parts.append("<h3 id=\"by-role\">Fit by role (held-out split vs unseen flights)</h3>" + _table(
            ["role", "segments"] + [f"model {a} [%]" for a in axes] + [f"identity {a} [%]" for a in axes], rows, 1))

    # -- provenance
    parts.append("<h2>Data provenance</h2>")
    split = metrics["split"]
    parts.append(
        _table(
            ["role", "segments"],
            [
                ["training (identification)", _e(", ".join(split.get("training") or []) or "none recorded")],
                ["validation (held out)", _e(", ".join(split.get("validation") or []) or "none recorded")],
                [f"evaluated here ({_e(on)})", _e(", ".join(split.get("evaluated") or []))],
                ["unseen flights (never given to identification)", _e(", ".join(split.get("unseen") or []) or "none")],
                ["training segments skipped", _e(", ".join(split.get("skipped_training") or []) or "none")],
            ],
            left=2,
        )
    )
    if datasets:
        rows = []
        for src, ds in datasets:
            meta = ds.metadata
            rows.append(
                [
                    _e(src),
                    _e(ds.id),
                    _e(meta.get("source", "")),
                    f"<code>{_e(str(meta.get('sha256', ''))[:16])}</code>",
                    _f(1.0 / ds.dt, 1),
                    str(ds.t.size),
                    _e(", ".join(f"{s.name} [{s.start}:{s.stop}]" for s in ds.segments)),
                ]
            )
        parts.append(_table(["dataset", "id", "source log", "sha256", "rate [Hz]", "samples", "segments"], rows, 4))
    if model is not None and model.provenance:
        prov = {k: v for k, v in model.provenance.items() if k not in ("split", "parameters")}
        if prov:
            parts.append("<h3>Model provenance</h3>" + _kv(prov))

    # -- identification
    parts.append("<h2>Identification settings and decisions</h2>")
    m = metrics["model"]
    parts.append(
        _table(
            ["item", "value"],
            [
                ["order (state dimension of the whole model, delay states included)", _e(m["order"])],
                ["structure", _e(m["structure"])],
                ["sample period [s]", _f(m["dt"], 6)],
                ["inputs / outputs", _e(f"{m['inputs']} -> {m['outputs']}")],
                ["input delay", _delay_text(m.get("delay"))],
                ["state basis", _e(getattr(model, "state_basis", ""))],
            ],
            left=2,
        )
    )
    if model is not None:
        parts.append("<h3>Parameters</h3>" + _kv(dict((model.provenance or {}).get("parameters") or {})))
        parts.append("<h3>Decisions (order selection, stability enforcement, constraints)</h3>")
        parts.append(_decision_summary(dict(model.decisions or {})))
        parts.append("<details><summary>All recorded decisions</summary>")
        parts.append(_kv(dict(model.decisions or {})) + "</details>")

    # -- metrics
    parts.append("<h2>Fit on the evaluated segments</h2>")
    rows = [["model, simulation"] + [_f(metrics["fit_percent"][a]) for a in axes]]
    for k, d in metrics["prediction_fit_percent"].items():
        rows.append([f"model, {k}-step prediction ({_f(d['horizon_s'], 3)} s)"] + [_f(d[a]) for a in axes])
    for name, d in metrics["baselines"].items():
        rows.append([f"baseline: {name}"] + [_f(d[a]) for a in axes])
    for name, d in metrics["improvement_percent_points"].items():
        rows.append([f"improvement over {name} [points]"] + [_f(d[a]) for a in axes])
    parts.append(_table(["NRMSE fit [%]"] + axes, rows))
    rows = [["model, simulation"] + [_f(1e3 * metrics["rmse_m"][a]) for a in axes]]
    for name, d in metrics["baseline_rmse_m"].items():
        rows.append([f"baseline: {name}"] + [_f(1e3 * d[a]) if d[a] is not None else "&ndash;" for a in axes])
    parts.append(_table(["RMSE [mm]"] + axes, rows))
    details = metrics.get("baseline_details", {})
    if details:
        parts.append("<h3>Baselines</h3>" + _kv(details))
    if metrics.get("segments"):
        rows = [
            [_e(s["name"]), _f(s["duration_s"], 1)] + [_f(s["fit_percent"][a]) for a in axes]
            for s in metrics["segments"]
        ]
        parts.append("<h3>Per segment (simulation fit [%])</h3>" + _table(["segment", "duration [s]"] + axes, rows, 2))

    parts.append("<h2>Residual tests</h2>")
    w = metrics["whiteness"]
    parts.append(
        f"<p>Residuals: {_e(w['residuals'])}. Lags 1..{w['max_lag']}, {100 * w['confidence']:g} % band "
        f"&plusmn;{w['band']:.4f}, at most {w['allowed_outside']} lags outside allowed, and Ljung-Box p &ge; "
        f"{1 - w['confidence']:.2g}.</p>"
    )
    rows = [
        ["lags outside band"] + [str(w["lags_outside"][a]) for a in axes],
        ["Ljung-Box p-value"] + [_f(w["ljung_box_p"][a], 4) for a in axes],
        ["white"] + [_verdict(w["white"][a]) for a in axes],
    ]
    parts.append(_table(["whiteness"] + axes, rows))
    c = metrics["cross_correlation"]
    inputs = metrics["model"]["inputs"]

    def cell(k):
        if not c["tested"][k]:
            return "not excited"
        return f"{c['lags_outside'][k]} lags outside, {_verdict(c['independent'][k])}"

    rows = [[f"reference {_e(i)}"] + [cell(f"{i}->{a}") for a in axes] for i in inputs]
    parts.append(
        f"<p>Input-residual cross-correlation, lags 0..{c['max_lag']} (input leading), band &plusmn;{c['band']:.4f}, "
        f"at most {c['allowed_outside']} lags outside allowed.</p>"
        + _table(["input \\ residual"] + axes, rows)
    )

    parts.append("<h2>Step responses</h2>")
    if metrics["steps"]:
        rows = []
        for s in metrics["steps"]:
            d, mo = s["data"], s["model"]
            rows.append(
                [_e(s["segment"]), _e(s["axis"]), _f(s["t_step_s"], 2), _f(s["amplitude_m"], 3)]
                + [_f(d["rise_time_s"]), _f(mo["rise_time_s"]), _f(d["overshoot_percent"], 1),
                   _f(mo["overshoot_percent"], 1), _f(d["settling_time_s"]), _f(mo["settling_time_s"])]
            )
        parts.append(
            _table(
                ["segment", "axis", "t [s]", "step [m]", "rise data [s]", "rise model [s]", "overshoot data [%]",
                 "overshoot model [%]", "settling data [s]", "settling model [s]"],
                rows,
                2,
            )
        )
    else:
        parts.append("<p>No reference step long enough to characterise.</p>")
    if metrics.get("step_summary"):
        rows = []
        for a, d in metrics["step_summary"].items():
            rows.append(
                [_e(a), str(d["n_steps"])]
                + [_f(d[k][src], 1 if k.startswith("overshoot") else 2)
                   for k in ("rise_time_s", "overshoot_percent", "settling_time_s") for src in ("data", "model")]
            )
        parts.append(
            "<h3>Mean over the detected steps</h3>"
            + _table(["axis", "steps", "rise data [s]", "rise model [s]", "overshoot data [%]", "overshoot model [%]",
                      "settling data [s]", "settling model [s]"], rows)
        )
    if metrics.get("model_unit_step"):
        rows = [
            [_e(a), _f(ch["rise_time_s"]), _f(ch["overshoot_percent"], 1), _f(ch["settling_time_s"]), _f(ch["final_m"], 4)]
            for a, ch in metrics["model_unit_step"].items()
        ]
        parts.append(
            "<h3>Model unit step from rest</h3>"
            + _table(["axis", "rise 10-90 % [s]", "overshoot [%]", "settling 2 % [s]", "DC gain [m/m]"], rows)
        )

    parts.append("<h2>Plots</h2>")
    for stem, png in images.items():
        b64 = base64.b64encode(png).decode("ascii")
        parts.append(
            f'<figure id="fig-{_e(stem)}"><img alt="{_e(stem)}" src="data:image/png;base64,{b64}">'
            f"<figcaption>{_e(CAPTIONS.get(stem, stem))}</figcaption></figure>"
        )
    parts.append("</body></html>")
    return "\n".join(parts)
