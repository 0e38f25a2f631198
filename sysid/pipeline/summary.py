"""The closing summary of ``sysid run``: where the artifacts are and what they say."""

from __future__ import annotations

import json
from pathlib import Path

from .engine import manifests
from .spec import PipelineSpec
from .stages import plan


def _load(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        return None


def render(spec: PipelineSpec, build_root: str | Path = "build") -> str:
    """A plain-text report of the latest artifacts of ``spec``."""
    stages = {s.name: s for s in plan(spec, build_root)}
    lines = []
    times = manifests(spec, build_root)
    if times:
        lines.append("stage times (last run of each stage):")
        lines += [f"   {name:<24} {m.get('duration_s', float('nan')):7.2f} s" for name, m in times.items()]
    val = stages["validate"]
    metrics = _load(val.targets[0])
    if metrics:
        fit = metrics.get("fit_percent", {})
        ident = metrics.get("baselines", {}).get("identity", {})
        lines.append("held-out simulation fit [%]      x        y        z")
        lines.append("   model                   " + "".join(f"{fit.get(a, float('nan')):9.2f}" for a in "xyz"))
        lines.append("   identity baseline       " + "".join(f"{ident.get(a, float('nan')):9.2f}" for a in "xyz"))
        lines.append(f"report:   {val.targets[1]}")
    for g in spec.geofences:
        certs = _load(stages[f"synthesize:{g.name}"].targets[0])
        if certs:
            entries = certs.get("certificates", certs) if isinstance(certs, dict) else certs
            for c in entries if isinstance(entries, list) else []:
                ch = c.get("checks", {})
                lines.append(
                    f"certificate {g.name}/{c.get('name')} ({c.get('kind')}): "
                    f"max eig(A'P+PA) = {ch.get('lyapunov_max_eig', float('nan')):.2e}, "
                    f"min eig(P - cc') = {ch.get('cover_min_eig', float('nan')):.2e}"
                )
        bundle = stages[f"bundle:{g.name}"].targets[0]
        if bundle.is_file():
            doc = _load(bundle) or {}
            lines.append(f"bundle {g.name}: {bundle}  (id {str(doc.get('bundle_id', '?'))[:16]})")
        scen = stages.get(f"scenarios:{g.name}")
        if scen is not None:
            m = _load(scen.targets[0])
            if m:
                margins = ", ".join(f"{k} {v:+.3f} m" for k, v in m.get("min_margin", {}).items())
                lines.append(
                    f"scenario {g.scenario}: min margin {margins}; final error {m.get('final_error', float('nan')):.3f} m;"
                    f" settle {m.get('settle_time', float('nan')):.1f} s; plots in {scen.targets[0].parent}"
                )
    return "\n".join(lines)
