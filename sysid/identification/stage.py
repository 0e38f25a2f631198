"""The identify stage: datasets in, ``model.json`` out.

:class:`IdentifyOptions` (:mod:`sysid.identification.options`) is the one definition of the stage's
options (the ``sysid identify`` flags, the pipeline's ``[identify]`` keys, the keywords of
:func:`sysid.identify`).
"""

from __future__ import annotations

from pathlib import Path

from sysid.identification.options import IdentifyOptions


def run(datasets, out, options: IdentifyOptions | None = None, *, progress=None):
    """Identify a model from ``datasets`` (dataset directories) and write ``out/model.json``; returns the model."""
    from sysid.identification.identify import identify_paths
    from sysid.outputs import check_out, written

    options = (options or IdentifyOptions()).validated()
    datasets = [str(p) for p in ([datasets] if isinstance(datasets, (str, Path)) else datasets)]
    check_out(out, stage="identify", inputs=datasets)
    model = identify_paths(datasets, holdout=options.holdout, inputs=options.inputs, progress=progress,
                           **options.n4sid_keywords())
    model.save(Path(out) / "model.json")
    written(Path(out) / "model.json")  # sysid's own: the next run may replace it, a hand edit not
    return model


def summary_lines(model, out) -> list[str]:
    import numpy as np

    eig = np.linalg.eigvals(model.continuous.A)
    fit = model.decisions.get("holdout_fit")
    fit_text = ", ".join(f"{k} {v:.1f} %" for k, v in fit.items()) if fit else "none held out"
    delay = model.delay or {}
    delay_text = (", delay " + ", ".join(f"{a} {d['samples']} ({1e3 * d['seconds']:.0f} ms)" for a, d in delay.items())
                  if delay else "")
    missing = model.decisions.get("missing_outputs")
    missing_text = "" if not missing else (
        f"; {100 * missing['missing_fraction']:.1f} % of the training outputs missing (bridged gaps): "
        f"{missing['iterations']} fits, {'converged' if missing['converged'] else 'not converged'}")
    lines = [f"wrote {Path(out) / 'model.json'}: order {model.order} ({model.structure}; inputs "
             f"{', '.join(model.inputs)}{delay_text}), held-out fit {fit_text}{missing_text}",
             "continuous eigenvalues: " + ", ".join(f"{z.real:.4f}{z.imag:+.4f}j" for z in eig)]
    offsets = model.decisions.get("offsets")
    if isinstance(offsets, dict) and offsets.get("summary"):
        lines.append(str(offsets["summary"]))
    ff = model.decisions.get("feedforward")
    if isinstance(ff, dict) and ff.get("zero_feedforward_model") not in (None, "direct"):
        from sysid.identification.feedforward import problem

        lines.append(problem(ff) or "zero-feed-forward model (what the governor flies): determined by "
                     + (", ".join(ff.get("flights_that_give_it") or []) or "the flights"))
    return lines
