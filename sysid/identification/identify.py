"""The identify stage: datasets -> training/validation split -> N4SID -> model with provenance.

A pure function of its inputs: the same datasets and options give the same
model.  The split is the one every stage uses (:func:`sysid.data.dataset.split_segments`)
and is recorded in the model's provenance, so validation can refuse to score
a model on its own training data.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from sysid import __version__
from sysid.identification.bdx0 import estimate_x0_segment, simulate_segment
from sysid.data.dataset import INPUT_CHANNELS, Dataset, split_segments
from sysid.errors import MissingInputError, DatasetError
from sysid.identification.model import StateSpaceModel
from sysid.identification.n4sid import N4SID
from sysid.identification.order import nrmse_fit



INPUTS = ("position",)
"""Default identification inputs: the position reference alone."""


def normalize_inputs(inputs) -> tuple[str, ...]:
    """The reference channels of ``inputs`` in :data:`INPUT_CHANNELS` order, position first.

    Raises
    ------
    DatasetError
        Naming ``inputs``: an unknown channel, a repeated one, or no position
        reference (the governor commands a position).
    """
    names = [inputs] if isinstance(inputs, str) else list(inputs)
    unknown = [n for n in names if n not in INPUT_CHANNELS]
    if unknown:
        raise DatasetError("inputs", f"unknown input(s) {unknown}; expected some of {', '.join(INPUT_CHANNELS)}")
    if len(set(names)) != len(names):
        raise DatasetError("inputs", f"an input is named twice in {names}")
    if "position" not in names:
        raise DatasetError("inputs", f"must include 'position' (the reference the governor commands), got {names}")
    return tuple(k for k in INPUT_CHANNELS if k in names)


def dataset_paths(paths) -> list[Path]:
    """Dataset directories from stage arguments: a directory holding datasets (what
    ``sysid ingest --out DIR`` writes for several logs, ``DIR/<name>/dataset.json``) means all
    of them, in sorted order; a dataset directory means itself.

    Raises
    ------
    DatasetError
        Naming a path that is neither.
    """
    out: list[Path] = []
    for p in map(Path, paths):
        if (p / "dataset.json").is_file() or not p.is_dir():
            out.append(p)
            continue
        inner = sorted(q.parent for q in p.glob("*/dataset.json"))
        if not inner:
            raise DatasetError(str(p), "not a dataset directory and holds no datasets (no dataset.json, "
                               "no */dataset.json); run `sysid ingest` first")
        out.extend(inner)
    return out


def identify(datasets: list[Dataset], *, holdout: str = "last", paths=None, progress=None,
             inputs=INPUTS, **n4sid_options) -> StateSpaceModel:
    """Identify a model from ingested flights.

    Parameters
    ----------
    datasets : list of Dataset, one per flight
    holdout : {'last', 'none'}, see :func:`sysid.data.dataset.split_segments`
    inputs : sequence of str, reference channels the model is driven by (keys of
        :data:`sysid.data.dataset.INPUT_CHANNELS`; must include 'position'), e.g.
        ``('position', 'velocity')``: in the decoupled structure axis i gets (ref_i, ref_v_i)
    paths : list of str or None, where each dataset was read from (for provenance)
    progress : sysid.progress.ProgressSink, optional, reports the Hankel factorizations of long data
    **n4sid_options : options of :class:`sysid.identification.n4sid.N4SID` (a misspelt one is an error)

    Returns
    -------
    StateSpaceModel, with ``provenance`` {'datasets', 'split', 'parameters', 'version'}
    and, when something was held out, ``decisions['holdout_fit']`` [%] per output
    (measured samples only).  When a training segment has unmeasured outputs (gaps
    bridged by ingestion), N4SID runs inside :func:`sysid.identification.missing.fit_with_missing`
    and ``decisions['missing_outputs']`` records how; otherwise N4SID runs once, as given.
    """
    known = set(N4SID().get_params())
    unknown = sorted(set(n4sid_options) - known)
    if unknown:
        raise TypeError(f"identify() got unknown N4SID option(s) {unknown}; known: {sorted(known)}")
    datasets = list(datasets)
    inputs = normalize_inputs(inputs)
    paths = list(paths) if paths is not None else [None] * len(datasets)
    for ds, p in zip(datasets, paths):
        missing = [k for k in inputs if k not in ds.input_names()]
        if missing:
            src = p if p is not None else ds.metadata.get("source", f"dataset {ds.id}")
            raise MissingInputError(src, missing, inputs)
    _refuse_repeated_flights(datasets, paths)
    train, val = split_segments(datasets, holdout, inputs=inputs)
    missing = None
    if any(s.measured is not None for s in train):
        from sysid.identification.missing import fit_with_missing

        est, missing = fit_with_missing(train, n4sid_options, progress=progress)
    else:
        est = N4SID(**n4sid_options).fit(train, progress=progress)
    names = tuple(c for k in inputs for c in INPUT_CHANNELS[k])
    model = dataclasses.replace(est.model_, inputs=names)
    provenance = {
        "datasets": [
            {
                "path": str(p) if p is not None else str(ds.metadata.get("source", "")),
                "sha256": str(ds.metadata.get("sha256", "")),
                "id": ds.id,
                "frame": str((ds.metadata.get("frame") or {}).get("source", "ned")),
            }
            for ds, p in zip(datasets, paths)
        ],
        "split": {"training": [s.name for s in train], "validation": [s.name for s in val], "holdout": holdout},
        "parameters": {**est.model_.provenance["parameters"], "inputs": list(inputs)},  # as converted
        "version": __version__,
    }
    decisions = dict(model.decisions)
    decisions["feedforward"] = _feedforward_evidence(datasets, {s.name for s in train}, inputs)
    if missing is not None:
        decisions["missing_outputs"] = missing
    if val:
        decisions["holdout_fit"] = _holdout_fit(model, val)
    return dataclasses.replace(model, provenance=provenance, decisions=decisions)


def _feedforward_evidence(datasets, train: set, inputs) -> dict:
    """:func:`sysid.identification.feedforward.evidence` on the training segments (names ``train``)
    with both references (a flight without a velocity reference flew without feed-forward: zeros)."""
    from sysid.identification.feedforward import evidence

    segs = []
    for ds in datasets:
        if "velocity" in ds.input_names():
            segs += [s for s in ds.io_segments(inputs=("position", "velocity")) if s.name in train]
        else:  # no velocity reference: this flight flew without feed-forward
            segs += [dataclasses.replace(s, u=np.hstack([s.u, np.zeros_like(s.u)]))
                     for s in ds.io_segments() if s.name in train]
    return evidence(segs, has_velocity_input="velocity" in inputs)


def _refuse_repeated_flights(datasets, paths) -> None:
    """A flight given twice (the same log, or a copy of it, by content hash) would train
    twice, or be trained on and reported as held out: refuse it, naming both."""
    seen: dict[str, str] = {}
    for ds, p in zip(datasets, paths):
        digest = str(ds.metadata.get("sha256", ""))
        src = str(p if p is not None else ds.metadata.get("source", f"dataset {ds.id}"))
        if digest and digest in seen:
            raise DatasetError(src, f"is the same flight as {seen[digest]} (sha256 {digest[:12]} of the log); "
                                    f"give each flight once")
        seen[digest] = src


def _holdout_fit(model: StateSpaceModel, segments) -> dict:
    """Simulation fit [%] per output on held-out segments (x0 estimated per segment), pooled
    over measured samples (a segment with unmeasured outputs: x0 from its measured samples)."""
    d = model.discrete
    ys, yh = [], []
    for s in segments:
        if s.measured is not None:
            from sysid.identification.missing import simulate_from_measured

            ys.append(s.y[s.measured])
            yh.append(simulate_from_measured(model, s.u, s.y, s.measured)[s.measured])
            continue
        u = s.u - model.u0
        x0 = estimate_x0_segment(d.A, d.B, d.C, d.D, model.y0, u, s.y)
        ys.append(s.y)
        yh.append(simulate_segment(d.A, d.B, d.C, d.D, model.y0, u, x0))
    fit = nrmse_fit(np.vstack(ys), np.vstack(yh))
    return {name: float(f) for name, f in zip(model.outputs, fit)}


def identify_paths(paths, *, holdout: str = "last", progress=None, inputs=INPUTS,
                   **n4sid_options) -> StateSpaceModel:
    """:func:`identify` on dataset directories (read with :meth:`Dataset.load`); a directory
    holding several datasets means all of them (:func:`dataset_paths`)."""
    paths = dataset_paths(paths)
    return identify([Dataset.load(p) for p in paths], holdout=holdout, paths=paths, progress=progress,
                    inputs=inputs, **n4sid_options)
