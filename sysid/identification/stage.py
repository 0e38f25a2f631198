"""The identify stage: datasets in, ``model.json`` out.

:class:`IdentifyOptions` is the one definition of the stage's options (the
``sysid identify`` flags, the pipeline's ``[identify]`` keys, the keywords of
:func:`sysid.identify`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sysid.options import Options, ParameterError, boolean, integer, names, option, optional

AXES = ("x", "y", "z")


MAX_ORDER = 60
"""Largest state dimension of a whole model (20 per axis): beyond it the Hankel factor of a flight is
gigabytes and the realization overflows (``order=999`` ran 160 s into a LinAlgError)."""


def _per_axis(value, what: str, minimum: int, maximum: int | None = None) -> dict:
    if isinstance(value, str):
        items = {}
        for part in value.split(","):
            axis, _, v = part.partition("=")
            axis = axis.strip()
            if axis not in AXES or axis in items:
                raise ValueError(f"{what} per axis is written x=..,y=..,z=.., got {value!r}")
            items[axis] = v
        value = items
    if set(value) != set(AXES):
        raise ValueError(f"{what} per axis needs x, y and z, got {value!r}")
    out = {}
    for axis in AXES:
        try:
            out[axis] = integer(minimum=minimum, maximum=maximum)(value[axis])
        except ValueError as exc:
            raise ValueError(f"{what} of axis {axis} {exc}") from None
    return out


def _order(value):
    """``auto``, the whole model's state dimension ``N``, or per axis ``x=3,y=3,z=2``."""
    if value == "auto":
        return "auto"
    if isinstance(value, dict) or (isinstance(value, str) and "=" in value):
        return _per_axis(value, "order", 1, MAX_ORDER // len(AXES))
    try:
        return integer(minimum=1, maximum=MAX_ORDER)(value)
    except ValueError:
        raise ValueError(f"must be a positive integer (the model's state dimension, at most {MAX_ORDER}), "
                         f"x=..,y=..,z=.. or 'auto', got {value!r}") from None


def _delay(value):
    """``auto``, an input delay ``N`` [samples], or per axis ``x=2,y=2,z=3``."""
    if value == "auto":
        return "auto"
    if isinstance(value, dict) or (isinstance(value, str) and "=" in value):
        return _per_axis(value, "delay", 0)
    try:
        return integer(minimum=0)(value)
    except ValueError:
        raise ValueError(f"must be 'auto' or an integer >= 0 [samples], got {value!r}") from None


def _inputs(value):
    from sysid.data.dataset import INPUT_CHANNELS

    return names(INPUT_CHANNELS, required=("position",))(value)


@dataclass(frozen=True)
class IdentifyOptions(Options):
    """Options of the identify stage (N4SID and the training/held-out split)."""

    stage = "identify"
    order: object = option("auto", "state dimension of the whole model (without delay states), per axis as "
                                   "x=3,y=3,z=2, or auto", convert=_order, metavar="N|x=..,y=..,z=..|auto",
                           kind="int | table | \"auto\"")
    inputs: tuple = option(("position",), "reference channels driving the model; axis i gets (ref_i, ref_v_i)",
                           convert=_inputs, metavar="position[,velocity]")
    delay: object = option(0, "input delay [samples] per axis, added as states; auto estimates it on held-out fit",
                           convert=_delay, metavar="auto|N", kind="int | table | \"auto\"")
    structure: str = option("decoupled", "one model per axis (decoupled) or one MIMO model (full)",
                            choices=("decoupled", "full"))
    weight: str = option("moesp", "subspace weighting", choices=("moesp", "n4sid", "cva"))
    horizon: int | None = option(None, "block rows of the Hankel matrix (automatic when not given)",
                                 convert=optional(integer(minimum=2)), metavar="I")
    holdout: str = option("last", "hold out the last flight (or last segment) for validation",
                          choices=("last", "none"))
    dc_gain_identity: bool = option(False, "constrain the DC gain to the identity", convert=boolean)
    cb_zero: bool = option(False, "constrain C B = 0 so the second state block is exactly the velocity",
                           convert=boolean)
    enforce_stability: bool = option(True, "keep an unstable A as identified (off: reflect it inside the "
                                           "stability region)", convert=boolean, negated=True)

    def validated(self):
        new = super().validated()
        if isinstance(new.order, int) and new.structure == "decoupled" and new.order % 3:
            k = new.order // 3
            raise ParameterError(
                "order", f"{new.order} states (the whole model) do not split evenly over the 3 axes of the "
                f"decoupled structure; give per-axis orders, e.g. {{name}} x={k + 1},y={k + 1},z={max(k, 1)}")
        return new

    def n4sid_keywords(self) -> dict:
        return dict(order=self.order, delay=self.delay, structure=self.structure, weight=self.weight,
                    horizon=self.horizon, dc_gain_identity=self.dc_gain_identity, cb_zero=self.cb_zero,
                    enforce_stability=self.enforce_stability)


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
