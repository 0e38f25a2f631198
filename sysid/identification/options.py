"""The identify stage's options, :class:`IdentifyOptions`: the one definition of the ``sysid identify``
flags, the pipeline's ``[identify]`` keys, the keywords of :func:`sysid.identify` and the defaults of
:class:`sysid.identification.n4sid.N4SID` (below the estimator and the stage, which both read it).
"""

from __future__ import annotations

from dataclasses import dataclass

from sysid.options import Options, ParameterError, boolean, integer, names, option, optional

AXES = ("x", "y", "z")
STRUCTURES = ("decoupled", "full")
"""How identification splits the model: one block per axis, or one MIMO block."""
WEIGHTS = ("moesp", "n4sid", "cva")
"""Subspace weightings."""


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
    unknown = [a for a in value if a not in AXES]
    if unknown or not value:  # which axes the data has is checked against the data (N4SID's fit)
        raise ValueError(f"{what} per axis names some of the axes x, y and z, got {value!r}")
    out = {}
    for axis in (a for a in AXES if a in value):
        try:
            out[axis] = integer(minimum=minimum, maximum=maximum)(value[axis])
        except ValueError as exc:
            raise ValueError(f"{what} of axis {axis} {exc}") from None
    return out


def split_order(order: int, axes) -> list[int]:
    """The states per axis of a decoupled model of ``order`` states in all: THE rule (an order that
    does not split evenly is refused, naming per-axis orders that would do)."""
    k, rest = divmod(int(order), len(axes))
    if rest:
        example = ",".join(f"{a}={max(1, k + (1 if i < rest else 0))}" for i, a in enumerate(axes))
        raise ParameterError(
            "order", f"{order} (the state dimension of the whole model) does not split evenly over the "
            f"{len(axes)} axes of the decoupled structure; give per-axis orders, e.g. {{name}} {example}")
    return [k] * len(axes)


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
                            choices=STRUCTURES)
    weight: str = option("moesp", "subspace weighting", choices=WEIGHTS)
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
        if isinstance(new.order, int) and new.structure == "decoupled":
            split_order(new.order, AXES)  # refused here, before any data is read
        return new

    def n4sid_keywords(self) -> dict:
        return dict(order=self.order, delay=self.delay, structure=self.structure, weight=self.weight,
                    horizon=self.horizon, dc_gain_identity=self.dc_gain_identity, cb_zero=self.cb_zero,
                    enforce_stability=self.enforce_stability)
