"""The closing summary of ``sysid run``: where the artifacts are and what they say.

It never fails on what a run may leave missing (a stage not run, a scenario
that did not settle, a metric absent from an older artifact): those read
"not run" or "-".  A result whose stage is stale is marked ``(stale)``, so an
old fit is never shown as if it were current.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from sysid.certification.certificates import check_failures
from sysid.pipeline.spec import PipelineSpec
from sysid.pipeline.stages import plan
from sysid.validation.verdict import STATUS_WORDS


def _load(path: Path):
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError, RecursionError):
        return None
    return doc if isinstance(doc, dict) else None


def _num(value, fmt: str, unit: str = "") -> str:
    """``value`` formatted, or ``-`` when it is missing or not a finite number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return "-"
    return f"{value:{fmt}}{unit}"


def render(spec: PipelineSpec, build_root: str | Path = "build", states: dict[str, str] | None = None) -> str:
    """A plain-text report of the latest artifacts of ``spec``.

    Parameters
    ----------
    states : {task name: 'fresh' | 'stale' | 'after' | ...} or None; results of
        stages that are not fresh are marked ``(stale)``
    """
    stages = {s.name: s for s in plan(spec, build_root)}
    states = states or {}

    def mark(name: str) -> str:
        state = states.get(name, "fresh")
        if state == "edited":
            return "  (edited by hand since written: not this stage's result)"
        return "" if state == "fresh" else "  (stale: re-run to update)"

    lines = []
    if "fleet" in stages:
        doc = _load(stages["fleet"].targets[0])
        if doc is None:
            lines.append("fleet: not run")
        else:
            vehicles = doc.get("vehicles") if isinstance(doc.get("vehicles"), dict) else {}
            outliers = doc.get("outliers") if isinstance(doc.get("outliers"), list) else []
            lines.append(f"fleet: {len(vehicles)} vehicles; outliers: {', '.join(map(str, outliers)) or 'none'}"
                         f"{mark('fleet')}")
            lines.append(f"fleet report: {stages['fleet'].targets[1]}")
    if "validate" not in stages:
        return "\n".join(lines)
    val = stages["validate"]
    metrics = _load(val.targets[0])
    if metrics is None:
        lines.append("validation: not run")
    else:
        lines += _validation_lines(metrics, mark)
        lines.append(f"report:   {val.targets[1]}")
    if "compare" in stages:  # [compare] models: the ranking of the pipeline's model among them
        doc = _load(stages["compare"].targets[0])
        ranking = doc.get("ranking") if isinstance(doc, dict) and isinstance(doc.get("ranking"), list) else None
        lines.append(("comparison (pooled mean fit): " + " > ".join(map(str, ranking)) if ranking
                      else "comparison: not run") + mark("compare"))
        if ranking:
            lines.append(f"compare report: {stages['compare'].targets[1]}")
    for g in spec.geofences:
        lines += _geofence_lines(g, stages, mark)
    for f in spec.flights:
        lines.append(_scenario_line(f"{f.name} ({f.geofence})", stages[f"scenarios:{f.name}"], mark))
    return "\n".join(lines)


def _validation_lines(metrics: dict, mark) -> list[str]:
    """The validation's lines of :func:`render`: held-out fits, the verdict, the acceptance thresholds."""
    lines = []
    fit = metrics.get("fit_percent") if isinstance(metrics.get("fit_percent"), dict) else {}
    base = metrics.get("baselines") if isinstance(metrics.get("baselines"), dict) else {}
    ident = base.get("identity") if isinstance(base.get("identity"), dict) else {}
    lines.append(f"held-out simulation fit [%]      x        y        z{mark('validate')}")
    lines.append("   model                   " + "".join(f"{_num(fit.get(a), '9.2f'):>9}" for a in "xyz"))
    lines.append("   identity baseline       " + "".join(f"{_num(ident.get(a), '9.2f'):>9}" for a in "xyz"))
    for role, r in (metrics.get("by_role") if isinstance(metrics.get("by_role"), dict) else {}).items():
        rf = r.get("fit_percent") if isinstance(r, dict) and isinstance(r.get("fit_percent"), dict) else {}
        lines.append(f"   model, {role:<16} " + "".join(f"{_num(rf.get(a), '9.2f'):>9}" for a in "xyz"))
    verdict = metrics.get("verdict")
    if isinstance(verdict, dict):
        axes = verdict.get("axes") if isinstance(verdict.get("axes"), dict) else {}
        statuses = {a: v.get("status") for a, v in axes.items() if isinstance(v, dict)}
        # per axis only when the axes differ: the headline names the axes of one status itself
        per_axis = ", ".join(f"{a} {STATUS_WORDS.get(st, '-')}" for a, st in statuses.items()) \
            if len(set(statuses.values())) > 1 else ""
        word = STATUS_WORDS.get(verdict.get("status"), "-")  # the word the report and the bundle use
        lines.append(f"   verdict: {word}: {verdict.get('headline', '-')}" + (f" ({per_axis})" if per_axis else ""))
        for a, v in axes.items():
            msgs = v.get("messages") if isinstance(v, dict) and v.get("status") != "green" else None
            for msg in msgs if isinstance(msgs, list) else []:
                lines.append(f"      {msg}")
    acc = metrics.get("acceptance")
    thresholds = acc.get("thresholds") if isinstance(acc, dict) else None
    if isinstance(thresholds, dict) and any(v is not None and v is not False for v in thresholds.values()):
        failures = acc.get("failures") if isinstance(acc.get("failures"), list) else []
        lines.append("   acceptance thresholds: " + ("met" if acc.get("passed") else
                                                     "NOT met: " + " ".join(map(str, failures))))
    return lines


def _geofence_lines(g, stages: dict, mark) -> list[str]:
    """A geofence's lines of :func:`render`: its certificates, its bundle, its scenarios."""
    lines = []
    synth = f"synthesize:{g.name}"
    certs = _load(stages[synth].targets[0])
    if certs is None:
        lines.append(f"certificates {g.name}: not run")
    else:
        entries = certs.get("certificates")
        for c in entries if isinstance(entries, list) else []:
            if not isinstance(c, dict):
                continue
            ch = c.get("checks") if isinstance(c.get("checks"), dict) else {}
            word = "FAIL" if check_failures(ch) else "pass"
            lines.append(
                f"certificate {g.name}/{c.get('name')} ({c.get('kind')}): {word}: "
                f"max eig(A'P+PA) = {_num(ch.get('lyapunov_max_eig'), '.2e')}, "
                f"min eig(P - cc') = {_num(ch.get('cover_min_eig'), '.2e')}{mark(synth)}"
            )
    name = f"bundle:{g.name}"
    bundle = stages[name].targets[0]
    doc = _load(bundle) if bundle.is_file() else None
    if doc is None:
        lines.append(f"bundle {g.name}: not built")
    else:
        lines.append(f"bundle {g.name}: {bundle}  (id {str(doc.get('bundle_id', '?'))[:16]}){mark(name)}")
    scen = stages.get(f"scenarios:{g.name}")
    if scen is not None:
        lines.append(_scenario_line(g.scenario, scen, mark))
    return lines


def _scenario_line(label: str, scen, mark) -> str:
    m = _load(scen.targets[0])
    if m is None:
        return f"scenario {label}: not flown"
    mm = m.get("min_margin") if isinstance(m.get("min_margin"), dict) else {}
    margins = ", ".join(f"{k} {_num(v, '+.3f', ' m')}" for k, v in mm.items()) or "-"
    settle = m.get("settle_time")
    settle_text = "did not settle" if settle is None else f"settled in {_num(settle, '.1f', ' s')}"
    counts = ""
    if "held_steps" in m:  # as `sysid scenario` says it (issue 23 item 5)
        arrival = m.get("arrival_time")
        counts = ("; never arrived" if arrival is None else f"; arrived in {_num(arrival, '.1f', ' s')}") + \
            f"; held {m.get('held_steps')}, violation {m.get('violation_steps')} of {m.get('frames')} frames"
    return (f"scenario {label}: min margin {margins}; final error {_num(m.get('final_error'), '.3f', ' m')}; "
            f"{settle_text}{counts}; plots in {scen.targets[0].parent}{mark(scen.name)}")
