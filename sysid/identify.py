"""The identify stage: datasets -> training/validation split -> N4SID -> model with provenance.

A pure function of its inputs: the same datasets and options give the same
model.  The split is the one every stage uses (:func:`sysid.dataset.split_segments`)
and is recorded in the model's provenance, so validation can refuse to score
a model on its own training data.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from . import __version__
from .bdx0 import estimate_x0_segment, simulate_segment
from .dataset import Dataset, split_segments
from .model import StateSpaceModel
from .n4sid import N4SID
from .order import nrmse_fit


def identify(datasets: list[Dataset], *, holdout: str = "last", paths=None, progress=None,
             **n4sid_options) -> StateSpaceModel:
    """Identify a model from ingested flights.

    Parameters
    ----------
    datasets : list of Dataset, one per flight
    holdout : {'last', 'none'}, see :func:`sysid.dataset.split_segments`
    paths : list of str or None, where each dataset was read from (for provenance)
    progress : sysid.progress.ProgressSink, optional, reports the Hankel factorizations of long data
    **n4sid_options : options of :class:`sysid.n4sid.N4SID` (a misspelt one is an error)

    Returns
    -------
    StateSpaceModel, with ``provenance`` {'datasets', 'split', 'parameters', 'version'}
    and, when something was held out, ``decisions['holdout_fit']`` [%] per output.
    """
    known = set(N4SID().get_params())
    unknown = sorted(set(n4sid_options) - known)
    if unknown:
        raise TypeError(f"identify() got unknown N4SID option(s) {unknown}; known: {sorted(known)}")
    datasets = list(datasets)
    train, val = split_segments(datasets, holdout)
    est = N4SID(**n4sid_options).fit(train, progress=progress)
    model = est.model_
    paths = list(paths) if paths is not None else [None] * len(datasets)
    provenance = {
        "datasets": [
            {
                "path": str(p) if p is not None else str(ds.metadata.get("source", "")),
                "sha256": str(ds.metadata.get("sha256", "")),
                "id": ds.id,
            }
            for ds, p in zip(datasets, paths)
        ],
        "split": {"training": [s.name for s in train], "validation": [s.name for s in val], "holdout": holdout},
        "parameters": est.get_params(),
        "version": __version__,
    }
    decisions = dict(model.decisions)
    if val:
        decisions["holdout_fit"] = _holdout_fit(model, val)
    return dataclasses.replace(model, provenance=provenance, decisions=decisions)


def _holdout_fit(model: StateSpaceModel, segments) -> dict:
    """Simulation fit [%] per output on held-out segments (x0 estimated per segment)."""
    d = model.discrete
    ys, yh = [], []
    for s in segments:
        u = s.u - model.u0
        x0 = estimate_x0_segment(d.A, d.B, d.C, d.D, model.y0, u, s.y)
        ys.append(s.y)
        yh.append(simulate_segment(d.A, d.B, d.C, d.D, model.y0, u, x0))
    fit = nrmse_fit(np.vstack(ys), np.vstack(yh))
    return {name: float(f) for name, f in zip(model.outputs, fit)}


def identify_paths(paths, *, holdout: str = "last", progress=None, **n4sid_options) -> StateSpaceModel:
    """:func:`identify` on dataset directories (read with :meth:`Dataset.load`)."""
    paths = [Path(p) for p in paths]
    return identify([Dataset.load(p) for p in paths], holdout=holdout, paths=paths, progress=progress,
                    **n4sid_options)
