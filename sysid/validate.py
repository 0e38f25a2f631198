"""The validation stage: an identified model against flights it was not fitted on.

Convention: signals are arrays ``(n_samples, n_channels)``; input = reference
[m], output = measured position [m], one :class:`~sysid.dataset.IOData` per
segment; no statistic joins samples across segments.

By default only the held-out segments recorded in the model's provenance
(``provenance['split']['validation']``, names ``<dataset id>:<segment name>``)
are evaluated.  Evaluating the training segments needs ``on_training=True`` and
is labelled as such in every output.  A model without a recorded split (e.g. a
published, hand-written model) is evaluated on every segment given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import metrics as M
from .baselines import FirstOrderBaseline, fit_first_order, identity_response
from .dataset import Dataset, IOData
from .errors import DatasetError, ModelFormatError

PREDICTION_HORIZONS_S = (0.1, 1.0)
"""k-step-ahead prediction horizons [s] evaluated besides k = 1."""

MIN_STEP_WINDOW_S = 2.0
"""Steps followed by less than this much data [s] are not characterised."""

MODEL_STEP_HORIZON_S = 15.0
"""Length of the model's own unit step response [s]."""


# -- compatibility -----------------------------------------------------------------------


def check_compatible(model, datasets, model_source: str = "model", dataset_sources=None) -> None:
    """Refuse datasets whose channels or sample period do not match the model.

    Parameters
    ----------
    model : StateSpaceModel
    datasets : list of Dataset
    model_source : str, named in error messages (the model file)
    dataset_sources : list of str, one per dataset (the dataset directories)

    Raises
    ------
    DatasetError
        Naming the dataset and the mismatch (channel counts or sample rates).
    """
    sources = list(dataset_sources) if dataset_sources is not None else [f"dataset {ds.id}" for ds in datasets]
    for ds, src in zip(datasets, sources):
        m, p = ds.reference.shape[1], ds.position.shape[1]
        if (model.n_inputs, model.n_outputs) != (m, p):
            raise DatasetError(
                src,
                f"has {m} reference and {p} position channels, but model {model_source} has "
                f"{model.n_inputs} inputs {list(model.inputs)} and {model.n_outputs} outputs {list(model.outputs)}",
            )
        if model.dt is None and not math.isclose(ds.dt, datasets[0].dt, rel_tol=1e-6):
            raise DatasetError(
                src,
                f"sample period {ds.dt:.6g} s differs from the {datasets[0].dt:.6g} s of {sources[0]}; "
                "a continuous-only model is sampled at one rate",
            )
        if model.dt is not None and not math.isclose(ds.dt, model.dt, rel_tol=1e-6):
            raise DatasetError(
                src,
                f"sample period {ds.dt:.6g} s ({1.0 / ds.dt:.6g} Hz) differs from the {model.dt:.6g} s "
                f"({1.0 / model.dt:.6g} Hz) of model {model_source}; re-ingest at {1.0 / model.dt:.6g} Hz",
            )


def _with_dt(model, dt: float, model_source: str):
    """A continuous-only model sampled at the data rate (zero-order hold)."""
    if model.discrete is not None:
        return model
    import dataclasses

    from .model import Matrices
    from .realization import c2d_zoh

    c = model.continuous
    Ad, Bd = c2d_zoh(c.A, c.B, dt)
    try:
        return dataclasses.replace(model, dt=dt, discrete=Matrices(Ad, Bd, c.C, c.D))
    except ModelFormatError as exc:
        raise ModelFormatError(model_source, exc.problem) from None


# -- split -------------------------------------------------------------------------------


def select_segments(model, datasets, on_training: bool = False) -> tuple[list[IOData], list[IOData], dict]:
    """Segments to evaluate and training segments, by the split the model records.

    Returns
    -------
    evaluated : list of IOData
    training : list of IOData (those of the model's training segments that were given)
    split : dict, ``training`` / ``validation`` names (as recorded), ``evaluated``
        names, ``evaluated_on`` ('held-out' | 'training' | 'unseen (no split recorded)'),
        ``missing`` (recorded names not found in the datasets)

    Raises
    ------
    DatasetError
        When none of the segments to evaluate is in the datasets given.
    """
    pool: dict[str, IOData] = {}
    for ds in datasets:
        for seg in ds.io_segments():
            pool.setdefault(seg.name, seg)
    recorded = (model.provenance or {}).get("split") or {}
    train_names = list(recorded.get("training") or [])
    val_names = list(recorded.get("validation") or [])
    training = [pool[n] for n in train_names if n in pool]
    if not recorded:
        if on_training:
            raise DatasetError(
                "--on-training", "the model records no training segments (no provenance split) to evaluate"
            )
        evaluated, label, wanted = list(pool.values()), "unseen (no split recorded)", list(pool)
    else:
        wanted = train_names if on_training else val_names
        label = "training" if on_training else "held-out"
        evaluated = [pool[n] for n in wanted if n in pool]
    for seg in evaluated:
        bad = ~(np.all(np.isfinite(seg.u), axis=1) & np.all(np.isfinite(seg.y), axis=1))
        if bad.any():
            raise DatasetError(
                seg.name, f"{int(bad.sum())} samples are not finite (first at sample {int(np.argmax(bad))}); re-ingest"
            )
    if not evaluated:
        what = "training" if on_training else "held-out validation"
        hint = "" if on_training else "; pass the held-out flight, or --on-training to evaluate on training data"
        raise DatasetError(
            ", ".join(sorted({ds.id for ds in datasets})) or "datasets",
            f"none of the model's {what} segments {wanted} is in the datasets given "
            f"(they hold {sorted(pool)}){hint}",
        )
    split = {
        "training": train_names,
        "validation": val_names,
        "holdout": recorded.get("holdout"),
        "evaluated": [s.name for s in evaluated],
        "evaluated_on": label,
        "missing": [n for n in wanted if n not in pool],
    }
    return evaluated, training, split


# -- results -----------------------------------------------------------------------------


@dataclass(frozen=True)
class SegmentEvaluation:
    """One evaluated segment.

    Attributes
    ----------
    name : str, ``<dataset id>:<segment name>``
    dt : float [s]
    u : ndarray (n, m), reference [m];  y : ndarray (n, p), measured position [m]
    x0 : ndarray (n_states,), initial state estimated on this segment (simulation errors)
    y_sim : ndarray (n, p), model simulation from ``x0`` [m]
    xp0 : ndarray (n_states,), initial predictor state (estimated on the prediction errors)
    y_pred : ndarray (n, p), one-step-ahead prediction from ``xp0`` [m]
    y_low : ndarray (n, p) or None, first-order baseline simulation [m]
    """

    name: str
    dt: float
    u: np.ndarray
    y: np.ndarray
    x0: np.ndarray
    y_sim: np.ndarray
    xp0: np.ndarray
    y_pred: np.ndarray
    y_low: np.ndarray | None

    @property
    def t(self) -> np.ndarray:
        """Time since the segment start (n,) [s]."""
        return np.arange(self.y.shape[0]) * self.dt

    @property
    def residuals(self) -> np.ndarray:
        """One-step prediction errors ``y - y_pred`` (n, p) [m]."""
        return self.y - self.y_pred


@dataclass(frozen=True)
class StepComparison:
    """One detected reference step: data vs model response on the same window.

    Attributes
    ----------
    segment : str;  axis : int, output channel
    index, stop : int, samples of the step and of the end of its window
    amplitude : float, reference change [m]
    data, model : metrics.StepCharacteristics
    """

    segment: str
    axis: int
    index: int
    stop: int
    amplitude: float
    data: M.StepCharacteristics
    model: M.StepCharacteristics


@dataclass(frozen=True)
class ValidationResult:
    """Everything the validation stage measured.

    Attributes
    ----------
    model : StateSpaceModel (sampled at the data rate)
    outputs : tuple of str, channel names
    split : dict, see :func:`select_segments`
    segments : tuple of SegmentEvaluation
    fit_percent : ndarray (p,), simulation fit, pooled over the evaluated segments [%]
    rmse : ndarray (p,), simulation RMSE [m]
    prediction_fit : dict {k [samples]: ndarray (p,)}, k-step-ahead prediction fit [%]
    residual_kind : str, what the whiteness test was applied to
    whiteness : metrics.WhitenessResult
    independence : metrics.CrossCorrelationResult
    steps : tuple of StepComparison
    model_steps : tuple of metrics.StepCharacteristics, the model's own unit step per axis
    baselines : dict {name: ndarray (p,)} fit [%] of each baseline
    baseline_rmse : dict {name: ndarray (p,)} [m]
    low_order : FirstOrderBaseline or None
    notes : tuple of str, what the reader must know (e.g. evaluated on training data)
    """

    model: object
    outputs: tuple[str, ...]
    split: dict
    segments: tuple[SegmentEvaluation, ...]
    fit_percent: np.ndarray
    rmse: np.ndarray
    prediction_fit: dict
    residual_kind: str
    whiteness: M.WhitenessResult
    independence: M.CrossCorrelationResult
    steps: tuple[StepComparison, ...]
    model_steps: tuple[M.StepCharacteristics, ...]
    baselines: dict
    baseline_rmse: dict
    low_order: FirstOrderBaseline | None
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def on_training(self) -> bool:
        return self.split["evaluated_on"] == "training"

    def _step_summary(self) -> dict:
        """Mean step characteristics per axis, data vs model (NaN-free means; null if none)."""
        out = {}
        for j, name in enumerate(self.outputs):
            steps = [s for s in self.steps if s.axis == j]
            if not steps:
                continue
            out[name] = {"n_steps": len(steps)}
            for key in ("rise_time", "overshoot_percent", "settling_time"):
                unit = "" if key.endswith("percent") else "_s"
                out[name][key + unit] = {
                    src: _num(_nanmean([getattr(getattr(s, src), key) for s in steps])) for src in ("data", "model")
                }
        return out

    @property
    def improvement(self) -> dict:
        """Fit of the model minus fit of each baseline, per channel [percentage points]."""
        return {name: self.fit_percent - fit for name, fit in self.baselines.items()}

    def metrics(self) -> dict:
        """The metrics.json content (plain JSON types; NaN becomes null)."""
        ax = self.outputs

        def per(a):
            return {n: _num(v) for n, v in zip(ax, np.asarray(a, float))}

        model = self.model
        w, c = self.whiteness, self.independence
        pairs = {
            f"{model.inputs[i]}->{ax[j]}": (i, j) for i in range(c.ccf.shape[1]) for j in range(c.ccf.shape[2])
        }
        dt = self.segments[0].dt
        return {
            "evaluated_on": self.split["evaluated_on"],
            "on_training": self.on_training,
            "split": self.split,
            "fit_percent": per(self.fit_percent),
            "fit_percent_mean": _num(np.nanmean(self.fit_percent)),
            "rmse_m": per(self.rmse),
            "rmse_m_overall": _num(np.sqrt(np.mean(self.rmse**2))),
            "prediction_fit_percent": {
                f"k={k}": {"horizon_s": _num(k * dt), **per(f)} for k, f in self.prediction_fit.items()
            },
            "baselines": {name: per(f) for name, f in self.baselines.items()},
            "baseline_rmse_m": {name: per(r) for name, r in self.baseline_rmse.items()},
            "baseline_details": {
                "identity": "position = reference (perfect tracking)",
                **({"low_order": self.low_order.as_dict()} if self.low_order is not None else {}),
            },
            "improvement_percent_points": {name: per(d) for name, d in self.improvement.items()},
            "whiteness": {
                "residuals": self.residual_kind,
                "max_lag": int(w.lags[-1]),
                "confidence": w.confidence,
                "band": w.band,
                "n_samples": w.n_samples,
                "lags_outside": {n: int(v) for n, v in zip(ax, w.outside)},
                "allowed_outside": w.allowed,
                "ljung_box_p": per(w.ljung_box_p),
                "white": {n: bool(v) for n, v in zip(ax, w.white)},
                "all_white": w.all_white,
            },
            "cross_correlation": {
                "max_lag": int(c.lags[-1]),
                "confidence": c.confidence,
                "band": c.band,
                "lags_outside": {k: int(c.outside[i, j]) for k, (i, j) in pairs.items()},
                "tested": {k: bool(c.tested[i, j]) for k, (i, j) in pairs.items()},
                "allowed_outside": c.allowed,
                "independent": {k: bool(c.independent[i, j]) for k, (i, j) in pairs.items()},
                "all_independent": c.all_independent,
            },
            "steps": [
                {
                    "segment": s.segment,
                    "axis": ax[s.axis],
                    "t_step_s": _num(s.index * dt),
                    "amplitude_m": _num(s.amplitude),
                    "data": {k: _num(v) for k, v in s.data.as_dict().items()},
                    "model": {k: _num(v) for k, v in s.model.as_dict().items()},
                }
                for s in self.steps
            ],
            "step_summary": self._step_summary(),
            "model_unit_step": {
                n: {k: _num(v) for k, v in ch.as_dict().items()} for n, ch in zip(ax, self.model_steps)
            },
            "segments": [
                {
                    "name": s.name,
                    "n_samples": int(s.y.shape[0]),
                    "duration_s": _num(s.y.shape[0] * s.dt),
                    "fit_percent": per(M.fit_percent(s.y, s.y_sim)),
                    "rmse_m": per(M.rmse(s.y, s.y_sim)),
                }
                for s in self.segments
            ],
            "model": {
                "order": model.order,
                "structure": model.structure,
                "dt": model.dt,
                "inputs": list(model.inputs),
                "outputs": list(ax),
            },
            "notes": list(self.notes),
        }


def _nanmean(values) -> float:
    a = np.asarray(values, float)
    return float(np.mean(a[np.isfinite(a)])) if np.isfinite(a).any() else float("nan")


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


# -- the stage ---------------------------------------------------------------------------


def validate(
    model,
    datasets: list[Dataset],
    *,
    on_training: bool = False,
    max_lag: int = 25,
    confidence: float = 0.99,
    min_step: float = 0.05,
    model_source: str = "model",
    dataset_sources=None,
) -> ValidationResult:
    """Validate ``model`` on the segments of ``datasets`` it was not identified on.

    Parameters
    ----------
    model : StateSpaceModel
    datasets : list of Dataset (typically the same flights given to identify)
    on_training : bool, evaluate the training segments instead (labelled so)
    max_lag : int, lags of the residual tests [samples]
    confidence : float, level of the residual-test bands
    min_step : float, smallest reference jump characterised as a step [m]
    model_source, dataset_sources : names used in error messages

    Returns
    -------
    ValidationResult

    Raises
    ------
    DatasetError, ModelFormatError
        Channel-count or sample-rate mismatch; no segment to evaluate.
    """
    if not datasets:
        raise DatasetError("--data", "no dataset given")
    check_compatible(model, datasets, model_source, dataset_sources)
    notes = []
    if model.discrete is None:
        model = _with_dt(model, datasets[0].dt, model_source)
        notes.append(f"continuous-only model sampled by zero-order hold at the data period {model.dt:.6g} s")
    evaluated, training, split = select_segments(model, datasets, on_training)
    if split["evaluated_on"] == "training":
        notes.append("EVALUATED ON TRAINING DATA: these numbers are not a held-out validation")
    elif split["evaluated_on"].startswith("unseen"):
        notes.append("the model records no split: every segment given is assumed unseen by its identification")
    if split["missing"]:
        notes.append(f"recorded segments not in the datasets given: {split['missing']}")
    dt = model.dt
    per_axis = model.n_inputs == model.n_outputs

    low = None
    if per_axis:
        fit_on = training if training and not on_training else evaluated
        low = fit_first_order([(s.name, s.u, s.y) for s in fit_on], dt)
        if fit_on is evaluated:
            notes.append(
                "first-order baseline fitted on the evaluated segments (training segments not given): "
                "optimistic for the baseline"
            )

    segs = []
    for s in evaluated:
        x0 = model.estimate_x0(s.u, s.y)
        xp = predictor_x0(model, s.u, s.y)
        segs.append(
            SegmentEvaluation(
                name=s.name,
                dt=dt,
                u=s.u,
                y=s.y,
                x0=x0,
                y_sim=model.simulate(s.u, x0),
                xp0=xp,
                y_pred=model.predict(s.u, s.y, 1, xp),
                y_low=None if low is None else low.simulate(s.u, s.y[0]),
            )
        )
    ys = [s.y for s in segs]
    fit = M.fit_percent(ys, [s.y_sim for s in segs])
    horizons = sorted({1} | {max(1, int(round(h / dt))) for h in PREDICTION_HORIZONS_S})
    pred = {1: M.fit_percent(ys, [s.y_pred for s in segs])}
    for k in horizons[1:]:
        pred[k] = M.fit_percent(ys, [model.predict(s.u, s.y, k, s.xp0) for s in segs])

    baselines, baseline_rmse = {}, {}
    if per_axis:
        ident = [identity_response(s.u) for s in segs]
        baselines["identity"] = M.fit_percent(ys, ident)
        baseline_rmse["identity"] = M.rmse(ys, ident)
        baselines["low_order"] = M.fit_percent(ys, [s.y_low for s in segs])
        baseline_rmse["low_order"] = M.rmse(ys, [s.y_low for s in segs])

    residuals = [s.residuals for s in segs]
    kind = (
        "one-step-ahead prediction errors (Kalman predictor)"
        if model.K is not None
        else "simulation errors (the model has no noise model, K is None)"
    )
    return ValidationResult(
        model=model,
        outputs=tuple(model.outputs),
        split=split,
        segments=tuple(segs),
        fit_percent=fit,
        rmse=M.rmse(ys, [s.y_sim for s in segs]),
        prediction_fit=pred,
        residual_kind=kind,
        whiteness=M.whiteness_test(residuals, max_lag, confidence),
        independence=M.independence_test([s.u for s in segs], residuals, max_lag, confidence),
        steps=tuple(_step_comparisons(segs, min_step)) if per_axis else (),
        model_steps=tuple(model_unit_steps(model)) if per_axis else (),
        baselines=baselines,
        baseline_rmse=baseline_rmse,
        low_order=low,
        notes=tuple(notes),
    )


def predictor_x0(model, u, y) -> np.ndarray:
    """Initial state of the Kalman predictor that minimises the one-step prediction errors.

    The predictor ``x[t+1] = (A - K C) x[t] + (B - K D) du[t] + K dy[t]`` is
    linear in its initial state, so the least-squares ``x0`` follows from its
    free response ``C (A - K C)^t``, truncated once that has decayed.  Without a
    noise model this is :meth:`StateSpaceModel.estimate_x0`.

    Parameters
    ----------
    model : StateSpaceModel;  u : ndarray (n_samples, m) [m];  y : ndarray (n_samples, p) [m]

    Returns
    -------
    x0 : ndarray (n_states,)
    """
    if model.K is None:
        return model.estimate_x0(u, y)
    d = model.discrete
    Ak = d.A - model.K @ d.C
    e = (y - model.predict(u, y, 1)).reshape(-1)
    n = model.order
    rows, CA = [], d.C.copy()
    for _ in range(y.shape[0]):
        rows.append(CA)
        CA = CA @ Ak
        if np.max(np.abs(CA)) < 1e-12:
            break
    O = np.vstack(rows)
    x0, *_ = np.linalg.lstsq(O, e[: O.shape[0]], rcond=None)
    return x0.reshape(n)


def _step_comparisons(segs, min_step: float) -> list[StepComparison]:
    out = []
    for s in segs:
        for st in M.detect_steps(s.u, min_step):
            if (st.stop - st.index) * s.dt < MIN_STEP_WINDOW_S:
                continue
            j, w = st.channel, slice(st.index, st.stop)
            out.append(
                StepComparison(
                    segment=s.name,
                    axis=j,
                    index=st.index,
                    stop=st.stop,
                    amplitude=st.amplitude,
                    data=M.step_characteristics(s.y[w, j], s.dt),
                    model=M.step_characteristics(s.y_sim[w, j], s.dt),
                )
            )
    return out


def model_unit_step(model, channel: int, horizon_s: float = MODEL_STEP_HORIZON_S) -> np.ndarray:
    """The model's response (n, p) [m] to a 1 m step of input ``channel``, from rest (deviations)."""
    n = int(round(horizon_s / model.dt)) + 1
    u = np.tile(model.u0, (n, 1))
    u[:, channel] += 1.0
    return model.simulate(u) - model.y0


def model_unit_steps(model, horizon_s: float = MODEL_STEP_HORIZON_S) -> list[M.StepCharacteristics]:
    """Characteristics of the model's own unit step per axis (final value = DC gain)."""
    gain = model.dc_gain()
    return [
        M.step_characteristics(model_unit_step(model, j, horizon_s)[:, j], model.dt, initial=0.0, final=gain[j, j])
        for j in range(model.n_outputs)
    ]
