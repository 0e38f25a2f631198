"""Merged-R identification: an N4SID fit over many logs that never moves raw samples.

The N4SID fit of :class:`sysid.identification.n4sid.N4SID` (given order and delay) touches
the samples twice, and both times only through a triangular factor that merges:

1. **Hankel factor** (round 1).  Each log's block-Hankel windows are absorbed by a
   streaming QR where the log is read (:func:`log_contribution`): an upper-triangular
   ``R_log`` (height x height, height = ``2 i (m + p) + 1``) and the window count
   ``J_log``, per identified block (one per axis in the decoupled structure).  Since
   ``H^T = [H_1^T; H_2^T; ...]`` and ``H_k^T = Q_k R_k``, the R of the stacked data is
   the R of the stacked ``R_k`` (:func:`merge`, any tree, any order).  The subspace step
   (``A``, ``C``, noise covariances, Kalman gain) runs on the merged factor alone
   (:func:`subspace_step`).
2. **B, D, offset and the initial states** (round 2).  With ``A`` and ``C`` fixed, the
   output of segment ``s`` is linear in the shared ``theta = (B, D, c)`` and in the
   segment's own ``x0_s``.  Each log eliminates its segments' ``x0_s`` locally -- per
   segment, the Schur complement of the ``x0`` block of its Gram matrix (the reduced
   normal equations) and, for the ill-conditioned case, the trailing block of the QR
   factor of ``[Phi_x0 | Phi_theta | y]`` -- and ships only the ``(q+1, q+1)`` reduced
   matrices, ``q = n m + p (+ p m)`` (:func:`bdx0_contribution`,
   :class:`sysid.identification.bdx0.ReducedBDX0`).  They merge by summation / stacked QR
   and :func:`finish` solves for ``theta`` exactly as :func:`sysid.identification.bdx0.fit_bdx0`
   does on all segments at once (same branch, same constraints).  The initial states are
   never shipped: each stays with its log (``x0s_`` of the result is empty) and
   :func:`sysid.identification.bdx0.estimate_x0_segment` recovers one from the final model
   where the log is read, if wanted.

So a fit needs two passes over the logs (the second needs round 1's ``A``, ``C``); each
pass reads every log where it is and returns a few small matrices.  The result equals
the single-process ``N4SID(...).fit`` on the same segments to rounding (eigenvalues and
Markov parameters to ~1e-12 relative; tests/sysid/identification/test_merged_identification.py), with
two documented restrictions, because the single-process choices need held-out raw data:

- ``order`` must be given (an integer or per-axis dict; 'auto' scores candidate orders by
  simulating held-out segments) and ``delay`` must be given (not 'auto');
- ``horizon`` None means the single-process default for long segments,
  ``max(n_max / p + 2, min(round(0.5 s / dt), 60))``, without the shrink for short ones:
  every segment must hold at least ``2 i`` samples, else the log is refused.

What a log ships in round 1 is its ``factorization`` (:func:`factor_kind`).  'auto', the merged
default, and 'correlation': its Gram matrix ``H H^T`` from the structured lagged correlations
(:func:`sysid.identification.hankel.hankel_gram`, ``O(N (m+p)^2 height)``); the Grams merge by
summation and the subspace step takes the Cholesky factor of their sum, as the single-process
correlation method does.  When a sum is not safely positive definite
(:func:`sysid.identification.hankel.gram_factor` gives None: :class:`~sysid.errors.GramNotDefinite`),
every model of the run takes the QR merge of the same logs instead (one more pass over the
segments, which a cluster's workers have kept; ``decisions['factorization_fallback']`` says why).
'qr', the careful choice: its streaming-QR factor (``2 J height^2`` per log), merged by a
stacked QR.

:func:`fit_merged` runs both rounds in this process; :func:`fit_dask` runs them on a
``dask.distributed`` cluster, and :func:`fit_fleet_dask` fits per-vehicle models and the fleet
model in the same two passes (each log contributes to its vehicle and, through the vehicles,
to the fleet).  On a cluster every step runs on the workers (one task per batch of logs and
step, :func:`hankel_batch`, :func:`bdx0_batch`; the subspace steps and the final solves where
the batch's factors are): what travels grows with the batches, not with the logs.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from sysid.data.dataset import Dataset, IOData, same_period
from sysid.errors import GramNotDefinite, IdentificationError, InputError
from sysid.identification.bdx0 import ReducedBDX0, reduce_bdx0, solve_reduced
from sysid.identification.delay import CONTINUOUS_APPROXIMATION, shift_segment
from sysid.identification.hankel import (
    StreamingR,
    gram_factor,
    hankel_gram,
    hankel_height,
    hankel_windows,
    n_windows,
)
from sysid.identification.n4sid import (
    HORIZON_SECONDS,
    N4SID,
    _axis,
    _check_excitation,
    _input_names,
    _input_spread,
    as_segments,
)
from sysid.identification.order import gap_order
from sysid.identification.subspace import Subspace

SPLIT_EVERY = 8
"""Contributions merged per task of the tree reduction."""


# -- options -------------------------------------------------------------------------------------
def estimator(options=None) -> N4SID:
    """The N4SID options of a merged fit (an N4SID, a dict of its parameters, or None = defaults
    with ``order=6``), checked for what a merged fit supports."""
    if options is None:
        est = N4SID(order=6)
    elif isinstance(options, N4SID):
        est = N4SID(**options.get_params())
    elif isinstance(options, dict):
        try:
            est = N4SID(**options)
        except TypeError as exc:
            raise IdentificationError("options", f"not an N4SID parameter: {exc}") from None
    else:
        raise IdentificationError("options", f"expected an N4SID, a dict of its parameters or None, "
                                  f"got {type(options).__name__}")
    est = N4SID(**est._validate().keywords())  # the values as converted, so that get_params() is what runs
    if est.offsets == "auto":  # its leave-one-segment-out scoring simulates raw segments
        est.offsets = "estimate"
    est._validate()
    if est.offsets == "per-segment":
        raise IdentificationError("offsets", "a merged fit estimates one shared offset ('estimate' or 'auto'): "
                                  "one per segment needs every segment's data in one process")
    if est.order == "auto":
        raise IdentificationError("order", "a merged fit needs a given order (an integer or per-axis dict): "
                                  "'auto' scores candidates by simulating held-out raw segments")
    if est.delay == "auto" or (isinstance(est.delay, dict) and est.structure != "decoupled"
                               and len(set(est.delay.values())) != 1):
        raise IdentificationError("delay", "a merged fit needs a given delay: 'auto' scores candidates "
                                  "on held-out raw segments")
    return est


def _layout(est: N4SID, m: int, p: int):
    """Blocks of the structure: ``(labels, input columns, output columns, orders, delays)``."""
    orders, delays = est._block_options(p)
    if est.structure == "decoupled":
        cols = [[a + k * p for k in range(m // p)] for a in range(p)]
        outs = [[a] for a in range(p)]
        labels = [_axis(a) for a in range(p)]
    else:
        cols, outs, labels = [list(range(m))], [list(range(p))], ["all"]
    return labels, cols, outs, orders, delays


def _horizon(est: N4SID, order, p_block: int, dt: float) -> int:
    if est.horizon is not None:
        return int(est.horizon)
    return max(int(order) // p_block + 2, min(int(round(HORIZON_SECONDS / dt)), 60))


def _block_segments(segs, cols, outs, delay):
    """One block's (u, y) pairs, shifted by its input delay."""
    out = []
    for s in segs:
        u, y = np.asarray(s.u, float)[:, cols], np.asarray(s.y, float)[:, outs]
        out.append(shift_segment(u, y, [delay] * len(cols)) if delay else (u, y))
    return out


def load_segments(source, inputs=("position",)) -> list[IOData]:
    """The training segments of ``source``: a log path (ingested with the defaults), a Dataset,
    a list of Datasets or of IOData.

    A segment with unmeasured outputs (mocap dropouts bridged by ingestion, ``IOData.measured``)
    is cut into its complete stretches of at least
    :data:`sysid.identification.missing.FIRST_STRETCH_S` (named ``<segment>@<first sample>``):
    the merged fit sees measured samples only, never the fill (the iterated refit of
    :func:`sysid.identification.missing.fit_with_missing` needs every log in one process)."""
    if isinstance(source, (str, Path)):
        from sysid.data.ingest import ingest_log  # heavy readers only where logs are read

        segs = ingest_log(source).io_segments(inputs=tuple(inputs))
    elif isinstance(source, Dataset):
        segs = source.io_segments(inputs=tuple(inputs))
    else:
        segs = as_segments(source)
    return measured_only(segs)


def measured_only(segments) -> list[IOData]:
    """``segments`` with each one that has unmeasured outputs replaced by its complete stretches."""
    if all(s.measured is None for s in segments):
        return list(segments)
    from sysid.identification.missing import FIRST_STRETCH_S, complete_stretches

    n = int(np.ceil(FIRST_STRETCH_S / float(segments[0].dt) - 1e-9))
    return complete_stretches(segments, n)


def _source_name(source) -> str:
    if isinstance(source, (str, Path)):
        return str(source)
    if isinstance(source, Dataset):
        return str(source.metadata.get("source", source.id))
    return ", ".join(s.name for s in as_segments(source))


# -- round 1: Hankel factors ---------------------------------------------------------------------
@dataclass
class Contribution:
    """The Hankel triangular factors of some logs (one log, or many merged).

    Attributes
    ----------
    factors : list of ndarray (height, height), one per identified block: upper triangular
        ``R`` with ``R^T R = H H^T`` of the block's windows (``kind`` 'qr'), or the Gram matrix
        ``H H^T`` itself (``kind`` 'gram')
    windows : list of int, Hankel columns per block
    horizons : list of int, block rows per block
    dt : float [s];  m, p : int, inputs and outputs of the data
    params : dict, the N4SID options the factors were computed for
    segments : list of str, names of the segments absorbed, in order
    spread : ndarray (m,), largest peak-to-peak of each input over the segments
    umax : float, largest |u|;  samples : int;  logs : int
    shortest : int, samples of the shortest segment
    kind : {'gram', 'qr'}, what ``factors`` are (see :func:`factor_kind`)
    """

    factors: list
    windows: list
    horizons: list
    dt: float
    m: int
    p: int
    params: dict
    segments: list = field(default_factory=list)
    spread: np.ndarray = None
    umax: float = 0.0
    samples: int = 0
    logs: int = 1
    shortest: int = 0
    kind: str = "qr"

    @property
    def nbytes(self) -> int:
        """Bytes of the matrices this contribution carries."""
        return int(sum(R.nbytes for R in self.factors))


def factor_kind(options) -> str:
    """What a merged fit's logs ship for ``options`` (their ``factorization``): 'gram' for 'auto' and
    'correlation' (Gram matrices, merged by summation, the subspace step on the Cholesky factor of
    their sum), 'qr' for 'qr' (streaming-QR factors, merged by a stacked QR)."""
    return _kind(estimator(options))


def _kind(est: N4SID) -> str:
    return "qr" if est.factorization == "qr" else "gram"


def log_contribution(source, options=None, *, inputs=("position",), load=load_segments,
                     kind=None) -> Contribution:
    """Round 1 for one log: its Hankel factor per identified block, computed where it is read.

    Parameters
    ----------
    source : a log path, a Dataset, or a list of Datasets / IOData (see :func:`load_segments`)
    options : N4SID, dict of its parameters, or None (see :func:`estimator`)
    inputs : reference channels forming ``u`` (paths and Datasets only)
    load : callable(source, inputs) -> list of IOData
    kind : {'gram', 'qr'} or None (:func:`factor_kind` of ``options``): the Gram matrix or the QR factor
    """
    est = estimator(options)
    kind = _kind(est) if kind is None else kind
    if kind not in ("gram", "qr"):
        raise IdentificationError("kind", f"must be 'gram' or 'qr', got {kind!r}")
    segs = load(source, inputs)
    name = _source_name(source)
    if not segs:
        raise IdentificationError(name, "no segments to identify from")
    m, p = est._check_data(segs, excitation=False)
    dt = float(segs[0].dt)
    labels, cols, outs, orders, delays = _layout(est, m, p)
    const = est.offsets != "none"
    factors, windows, horizons = [], [], []
    for label, c, o, order, d in zip(labels, cols, outs, orders, delays):
        pairs = _block_segments(segs, c, o, d)
        i = _horizon(est, order, len(o), dt)
        k = hankel_height(i, len(c), len(o), const)
        for (u, y), s in zip(pairs, segs):
            if n_windows(u.shape[0], i) < 1:
                raise IdentificationError(name, f"segment {s.name} is too short for the horizon on axis "
                                          f"{label}: {u.shape[0]} samples, horizon {i} needs at least {2 * i}")
        if kind == "gram":
            G, J = hankel_gram(pairs, i, est.chunk, const)
            factors.append(G)
            windows.append(J)
        else:
            acc = StreamingR(k)
            for u, y in pairs:
                for start in range(0, n_windows(u.shape[0], i), est.chunk):
                    acc.add(hankel_windows(u, y, i, start, start + est.chunk, const))
            factors.append(acc.factor())
            windows.append(acc.rows)
        horizons.append(i)
    spread, umax = _input_spread(segs)
    return Contribution(factors, windows, horizons, dt, m, p, est.get_params(), [s.name for s in segs],
                        spread, umax, int(sum(np.shape(s.u)[0] for s in segs)), 1,
                        int(min(np.shape(s.u)[0] for s in segs)), kind)


def merge(contributions) -> Contribution:
    """The contribution of all the logs of ``contributions`` (R of the stacked factors).

    Associative: any grouping (a tree reduction) gives the same factor up to rounding."""
    items = list(contributions)
    if not items:
        raise IdentificationError("merge", "no contributions to merge")
    first = items[0]
    if len(items) == 1:
        return first
    for c in items[1:]:
        if (c.m, c.p, c.horizons, c.params, c.kind) != (first.m, first.p, first.horizons, first.params, first.kind):
            raise IdentificationError(
                ", ".join(c.segments[:1] + first.segments[:1]),
                f"contributions differ in channels/horizon/options: m={c.m}, p={c.p}, horizons {c.horizons}, "
                f"{c.kind} vs m={first.m}, p={first.p}, horizons {first.horizons}, {first.kind}",
            )
        if not same_period(c.dt, first.dt):
            raise IdentificationError(c.segments[0] if c.segments else "merge",
                                      f"sample period {c.dt} differs from {first.dt} of {first.segments[0]}")
    factors = []
    for b in range(len(first.factors)):
        if first.kind == "gram":  # Gram matrices: their sum
            factors.append(np.sum([c.factors[b] for c in items], axis=0))
            continue
        acc = StreamingR(first.factors[b].shape[0])
        for c in items:
            acc.add(c.factors[b])
        factors.append(acc.factor())
    return Contribution(
        factors=factors,
        windows=[sum(c.windows[b] for c in items) for b in range(len(first.factors))],
        horizons=list(first.horizons), dt=first.dt, m=first.m, p=first.p, params=first.params,
        segments=[name for c in items for name in c.segments],
        spread=np.max([c.spread for c in items], axis=0), umax=max(c.umax for c in items),
        samples=sum(c.samples for c in items), logs=sum(c.logs for c in items),
        shortest=min(c.shortest for c in items), kind=first.kind,
    )


# -- the subspace step on the merged factor ------------------------------------------------------
@dataclass
class Stage:
    """Round 1's result: ``A``, ``C`` (and everything else that needs no samples) per block.

    ``request`` is what round 2 needs, and all a worker is sent: per block ``(A, C)``, the
    input/output columns, the delay and the least-squares layout.  A stage is small (a few
    kB): ``merged`` keeps the merged contribution's bookkeeping without its factors, and each
    block its subspace step's singular values, all the final solve reads of them."""

    est: N4SID
    merged: Contribution
    blocks: list  # (label, Spent, A, C, cov, cons, report, decisions, delay)
    request: dict


@dataclass(frozen=True)
class Spent:
    """What the final solve reads of a block's subspace step (:class:`sysid.identification.subspace.Subspace`)."""

    singular_values: np.ndarray


def subspace_step(merged: Contribution, options=None, *, fallback: str | None = None) -> Stage:
    """``A``, ``C``, noise covariances and constraints per block from a merged contribution.

    Gram matrices (``merged.kind`` 'gram') are factored by Cholesky of their normalised sum
    (:func:`sysid.identification.hankel.gram_factor`); when that sum is not safely positive
    definite, :class:`~sysid.errors.GramNotDefinite` is raised and the driver takes the QR merge
    of the same logs instead, calling again with ``fallback`` (why, recorded in the decisions)."""
    est = estimator(options if options is not None else merged.params)
    if est.get_params() != merged.params:
        raise IdentificationError("options", "differ from the options the contributions were computed for")
    m, p, dt = merged.m, merged.p, merged.dt
    _check_excitation(merged.segments, (merged.spread, merged.umax), m, p)
    labels, cols, outs, orders, delays = _layout(est, m, p)
    const = est.offsets != "none"
    blocks, req = [], []
    for b, (label, c, o, order, d) in enumerate(zip(labels, cols, outs, orders, delays)):
        i, R, J = merged.horizons[b], merged.factors[b], merged.windows[b]
        mb, pb = len(c), len(o)
        n = int(order)
        if d >= merged.shortest // 2:
            raise IdentificationError(f"delay={d}", f"longer than half the shortest segment ({merged.shortest} samples)")
        if pb * (i - 1) < n:
            raise IdentificationError(f"horizon={i}", f"order {n} needs a horizon of at least {n // pb + 2} block rows")
        height = hankel_height(i, mb, pb, const)
        if J < height:
            raise IdentificationError(
                f"{merged.logs} log(s)",
                f"too few samples for the horizon on axis {label}: {J} Hankel columns in all segments, "
                f"horizon {i} needs at least {height} (pass a smaller horizon or more data)",
            )
        used = "correlation" if merged.kind == "gram" else "qr"
        L = gram_factor(R / max(J, 1)) if used == "correlation" else R.T / np.sqrt(max(J, 1))
        if L is None:
            raise GramNotDefinite("factorization", f"the merged Gram matrix of axis {label} over "
                                  f"{merged.logs} log(s) is not safely positive definite")
        sub = Subspace(L, i, mb, pb, est.weight, constant=const)
        sub.factorization = used
        decisions = {"horizon": i, "weight": est.weight, "order": {"mode": "given", "chosen": n}}
        if fallback is not None:
            decisions["factorization_fallback"] = f"{fallback}: QR merge of the same logs"
        decisions["order"]["by_gap"] = gap_order(sub.singular_values, min(n, sub.max_order()))
        if n > sub.max_order():
            raise IdentificationError(f"order={n}", f"horizon {i} supports at most order {sub.max_order()}")
        decisions["input_rank"] = {"rank": sub.input_rank, "of": sub.input_rows}
        decisions["factorization"] = used
        A, C, cov = est._prepare(sub, n, dt, label, decisions)
        cons, report = est._constraints(A, C, mb, dt, label)
        blocks.append((label, Spent(sub.singular_values), A, C, cov, cons, report, decisions, d))
        req.append({"A": A, "C": C, "cols": c, "outs": o, "delay": d})
    request = {"blocks": req, "d_zero": bool(est.d_zero), "intercept": const, "chunk": est.chunk,
               "m": m, "p": p}
    return Stage(est, replace(merged, factors=[]), blocks, request)


# -- round 2: B, D, c with the initial states eliminated per segment -----------------------------
@dataclass
class BDX0Contribution:
    """Round 2 of some logs: per block, the x0-eliminated B/D/c reduction."""

    parts: list  # of ReducedBDX0
    segments: list

    @property
    def nbytes(self) -> int:
        return int(sum(r.H.nbytes + r.R.nbytes for r in self.parts))


def bdx0_contribution(source, request, *, inputs=("position",), load=load_segments) -> BDX0Contribution:
    """Round 2 for one log: ``request`` is :attr:`Stage.request` (A, C per block)."""
    segs = load(source, inputs)
    parts = []
    for blk in request["blocks"]:
        pairs = _block_segments(segs, blk["cols"], blk["outs"], blk["delay"])
        parts.append(reduce_bdx0(blk["A"], blk["C"], pairs, d_zero=request["d_zero"],
                                 intercept=request["intercept"], chunk=max(request["chunk"], 1)))
    return BDX0Contribution(parts, [s.name for s in segs])


def merge_bdx0(contributions) -> BDX0Contribution:
    """Round-2 contributions of all the logs (associative, like :func:`merge`)."""
    items = list(contributions)
    if len(items) == 1:
        return items[0]
    parts = []
    for b in range(len(items[0].parts)):
        red: ReducedBDX0 = items[0].parts[b]
        for c in items[1:]:
            red = red.merge(c.parts[b])
        parts.append(red)
    return BDX0Contribution(parts, [n for c in items for n in c.segments])


def finish(stage: Stage, bdx0: BDX0Contribution) -> N4SID:
    """The fitted estimator (``model_``, ``A_`` ...; ``x0s_`` empty) from both rounds."""
    est, merged = stage.est, stage.merged
    if bdx0.segments != merged.segments:
        missing = sorted(set(merged.segments) - set(bdx0.segments))
        extra = sorted(set(bdx0.segments) - set(merged.segments))
        if missing or extra:
            raise IdentificationError("merge", f"round 2 saw other segments than round 1: missing {missing[:3]}, "
                                      f"extra {extra[:3]}")
    m, p, dt = merged.m, merged.p, merged.dt
    labels, cols, outs, _, _ = _layout(est, m, p)
    names = _input_names(m, p)
    blocks = []
    for (label, sub, A, C, cov, cons, report, decisions, d), red, c in zip(stage.blocks, bdx0.parts, cols):
        r = solve_reduced(red, cons or None)
        block = est._finish(sub, A, C, cov, r, report, dt, label, decisions)
        delay_dec = {"mode": "given", "chosen": d, "seconds": d * dt}
        if d:
            delay_dec["continuous"] = CONTINUOUS_APPROXIMATION
        block.decisions["delay"] = delay_dec
        blocks.append(block.delayed(d, dt, [names[j] for j in c]) if d else block)
    est._assemble(blocks, None, dt, m, p, cols, names=merged.segments)
    est.model_.decisions["merged"] = {
        "logs": merged.logs, "segments": len(merged.segments), "samples": merged.samples,
        "hankel_windows": list(merged.windows),
        "method": ("Hankel Gram matrix per log, summed" if merged.kind == "gram" else
                   "Hankel R per log merged by tree reduction")
                  + "; B, D, offset by per-segment x0-eliminated reductions (sysid.identification.merged)",
        "initial_states": "eliminated where each log is read; not shipped",
    }
    return est


# -- drivers ------------------------------------------------------------------------------------
def _tree(items, combine, split_every=SPLIT_EVERY):
    items = list(items)
    while len(items) > 1:
        items = [combine(items[k : k + split_every]) for k in range(0, len(items), split_every)]
    return items[0]


def _with_fallback(run, opts):
    """``run(kind, fallback)`` with the factor kind of ``opts``; again with the QR merge of the same
    logs when a merged Gram matrix of the run is not safely positive definite (every model of a run
    then takes the QR merge: a vehicle's factors are part of the fleet's)."""
    kind = factor_kind(opts)
    try:
        return run(kind, None)
    except GramNotDefinite as exc:
        if kind == "qr":  # pragma: no cover - QR factors are never Cholesky-factored
            raise
        return run("qr", str(exc))


def fit_merged(sources, options=None, *, inputs=("position",), load=load_segments,
               split_every=SPLIT_EVERY) -> N4SID:
    """Both rounds in this process, log by log (each log is read twice, never stacked; a third
    time when the Gram merge falls back to the QR merge)."""
    sources = list(sources)
    if not sources:
        raise IdentificationError("sources", "no logs to identify from")
    opts = estimator(options).get_params()

    def solve(kind, why):
        contribs = [log_contribution(s, opts, inputs=inputs, load=load, kind=kind) for s in sources]
        return subspace_step(_tree(contribs, merge, split_every), opts, fallback=why)

    stage = _with_fallback(solve, opts)
    parts = [bdx0_contribution(s, stage.request, inputs=inputs, load=load) for s in sources]
    return finish(stage, _tree(parts, merge_bdx0, split_every))


def _fold(items, combine, split_every=SPLIT_EVERY):
    """``combine`` of all ``items`` (an iterable, consumed as it goes: at most ``split_every`` held)."""
    acc = []
    for item in items:
        acc.append(item)
        if len(acc) == split_every:
            acc = [combine(acc)]
    return combine(acc)


def batches(items, n: int) -> list:
    """``items`` in at most ``n`` contiguous slices of near-equal length, order kept, none empty."""
    items = list(items)
    n = max(1, min(int(n), len(items)))
    q, r = divmod(len(items), n)
    out, k = [], 0
    for b in range(n):
        out.append(items[k : k + q + (b < r)])
        k += q + (b < r)
    return out


def _n_batches(client, n_batches):
    if n_batches is not None:
        if int(n_batches) < 1:
            raise IdentificationError("batches", f"must be at least 1, got {n_batches}")
        return int(n_batches)
    return max(1, sum(client.nthreads().values()))


def _given(segments, _inputs):
    return segments


KEPT_BATCHES = 4
"""Batches of read segments a process keeps between the two rounds (oldest dropped first)."""
_kept: dict = {}


def hankel_batch(pairs, options, *, inputs=("position",), load=load_segments, split_every=SPLIT_EVERY,
                 keep=None, kind=None) -> dict:
    """Round 1 of a batch of ``(key, source)`` pairs, where they are read: ``{key: merged Contribution}``
    (each key's logs merged in their order, at most ``split_every`` contributions held at a time).

    ``keep`` (a token): the segments read stay in this process under that token, for the
    :func:`bdx0_batch` of the same token (round 2 then reads no log again), and for a second
    round 1 of the same token (the QR merge after a Gram merge that was not safely positive
    definite); at most :data:`KEPT_BATCHES` batches are kept.  ``kind``: see :func:`log_contribution`."""
    groups: dict = {}
    for k, (key, src) in enumerate(pairs):
        groups.setdefault(key, []).append((k, src))
    kept = _kept.get(keep) if keep is not None else None
    read = [None] * len(pairs) if keep is not None and kept is None else None

    def contributions(srcs):
        for k, src in srcs:
            segs = kept[k] if kept is not None else load(src, inputs)
            if read is not None:
                read[k] = segs  # in pair order, as bdx0_batch takes them
            yield log_contribution(src, options, load=lambda _src, _inputs, segs=segs: segs, kind=kind)

    out = {key: _fold(contributions(srcs), merge, split_every) for key, srcs in groups.items()}
    if read is not None:
        while len(_kept) >= KEPT_BATCHES:
            _kept.pop(next(iter(_kept)))
        _kept[keep] = read
    return out


def bdx0_batch(pairs, requests: dict, shared=None, *, inputs=("position",), load=load_segments,
               split_every=SPLIT_EVERY, keep=None):
    """Round 2 of a batch of ``(key, source)`` pairs from one read of each log: ``({key: merged
    BDX0Contribution for requests[key]}, merged BDX0Contribution of every pair for ``shared``
    or None)``.  ``keep``: the token of the :func:`hankel_batch` of the same pairs; its segments
    are used (and dropped) when this process kept them, else the logs are read again."""
    own: dict = {}
    common = []
    kept = _kept.pop(keep, None) if keep is not None else None
    for k, (key, src) in enumerate(pairs):
        segs = kept[k] if kept is not None else load(src, inputs)
        own.setdefault(key, []).append(bdx0_contribution(segs, requests[key], load=_given))
        if shared is not None:
            common.append(bdx0_contribution(segs, shared, load=_given))
    merged_own = {key: _tree(parts, merge_bdx0, split_every) for key, parts in own.items()}
    return merged_own, (_tree(common, merge_bdx0, split_every) if common else None)


def _gather(client, futures, what):
    try:
        return client.gather(futures)
    except InputError:
        raise
    except Exception as exc:  # a worker-side failure other than bad input (e.g. lost workers)
        raise RuntimeError(f"{what} failed on the cluster: {type(exc).__name__}: {exc}") from exc


def _tokens(n: int) -> list:
    import uuid

    run = uuid.uuid4().hex
    return [f"{run}-{k}" for k in range(n)]


def _holders(client, futures) -> list:
    """Per future, the workers holding its result (round 2 of a batch goes where its logs were read)."""
    who = client.who_has(futures)
    return [list(who.get(f.key, ())) or None for f in futures]


# the small steps of a cluster fit, each run on a worker (module-level: workers import them by name)
def _pick(result: dict, key):
    return result[key]


def _total(contribs: dict, split_every=SPLIT_EVERY) -> Contribution:
    return _fold(contribs.values(), merge, split_every)


def _solve_keys(contribs: dict, keys, opts, fallback=None) -> dict:
    return {k: subspace_step(contribs[k], opts, fallback=fallback) for k in keys}


def _solve_pieces(pieces, opts, fallback=None, split_every=SPLIT_EVERY) -> Stage:
    return subspace_step(_tree(pieces, merge, split_every), opts, fallback=fallback)


def _requests(stages: dict) -> dict:
    return {k: st.request for k, st in stages.items()}


def _keyed_request(stage: Stage, key) -> dict:
    return {key: stage.request}


def _request(stage: Stage) -> dict:
    return stage.request


def _round_two(pairs, request_dicts, shared, **kw):
    requests = {}
    for d in request_dicts:
        requests.update(d)
    return bdx0_batch(pairs, requests, shared, **kw)


def _own_part(result, key) -> BDX0Contribution:
    return result[0][key]


def _shared_part(result) -> BDX0Contribution:
    return result[1]


def _finish_keys(stages: dict, result) -> dict:
    return {k: finish(st, result[0][k]) for k, st in stages.items()}


def _finish_pieces(stage: Stage, parts, split_every=SPLIT_EVERY) -> N4SID:
    return finish(stage, _tree(parts, merge_bdx0, split_every))


def _cluster_pass(client, groups, tokens, keys, opts, kind, fallback, where, *, fleet, inputs, load,
                  split_every, retries):
    """One cluster fit of every key's model (and the fleet's), all its steps on the workers.

    Per batch ``b`` of ``groups``: round 1 (:func:`hankel_batch`) where its logs are read; the
    subspace step of each key whose logs are all in ``b``, on that worker; round 2
    (:func:`bdx0_batch`) on that worker, from the segments it kept; the final solve of those keys
    there too.  A key whose logs span batches, and the fleet, merge the batches' pieces on one
    worker.  The driver only submits and, at the end, receives the fitted estimators: what
    travels is a contribution per batch boundary a key crosses (and per batch for the fleet),
    the small (A, C) requests and the models, never a factor per log or per vehicle."""
    from distributed import wait

    def at(b):
        return {"workers": where[b], "allow_other_workers": True} if where[b] else {}

    task = {"retries": retries, "pure": False}
    H = [client.submit(hankel_batch, g, opts, inputs=inputs, load=load, split_every=split_every, keep=t,
                       kind=kind, **task, **at(b)) for b, (g, t) in enumerate(zip(groups, tokens))]
    wait(H)
    where[:] = _holders(client, H)
    owners = {k: sorted({b for b, g in enumerate(groups) for kk, _ in g if kk == k}) for k in keys}
    whole = [[k for k in keys if owners[k] == [b]] for b in range(len(groups))]
    split = [k for k in keys if len(owners[k]) > 1]

    S = [client.submit(_solve_keys, H[b], whole[b], opts, fallback, **task, **at(b)) for b in range(len(groups))]
    S_split = {k: client.submit(_solve_pieces, [client.submit(_pick, H[b], k, **task, **at(b)) for b in owners[k]],
                                opts, fallback, split_every, **task) for k in split}
    F = None
    if fleet:
        totals = [client.submit(_total, H[b], split_every, **task, **at(b)) for b in range(len(groups))]
        F = client.submit(_solve_pieces, totals, opts, fallback, split_every, **task)
    Q = [client.submit(_requests, S[b], **task, **at(b)) for b in range(len(groups))]
    Q_split = {k: client.submit(_keyed_request, S_split[k], k, **task) for k in split}
    QF = client.submit(_request, F, **task) if fleet else None
    R2 = [client.submit(_round_two, groups[b], [Q[b], *(Q_split[k] for k in split if b in owners[k])], QF,
                        inputs=inputs, load=load, split_every=split_every, keep=tokens[b], **task, **at(b))
          for b in range(len(groups))]
    done = [client.submit(_finish_keys, S[b], R2[b], **task, **at(b)) for b in range(len(groups))]
    done += [client.submit(_finish_pieces, S_split[k],
                           [client.submit(_own_part, R2[b], k, **task, **at(b)) for b in owners[k]],
                           split_every, **task) for k in split]
    if fleet:
        done.append(client.submit(_finish_pieces, F, [client.submit(_shared_part, R2[b], **task, **at(b))
                                                      for b in range(len(groups))], split_every, **task))
    results = _gather(client, done, "the merged fit")
    models = {}
    for r in results[: len(groups)]:
        models.update(r)
    models.update(zip(split, results[len(groups) : len(groups) + len(split)]))
    return {k: models[k] for k in keys}, (results[-1] if fleet else None)


def _fit_cluster(client, logs_by_key: dict, options, *, fleet, inputs, load, split_every, retries, n_batches):
    opts = estimator(options).get_params()
    keys = list(logs_by_key)
    groups = batches([(k, s) for k in keys for s in logs_by_key[k]], _n_batches(client, n_batches))
    tokens, where = _tokens(len(groups)), [None] * len(groups)

    def run(kind, why):
        return _cluster_pass(client, groups, tokens, keys, opts, kind, why, where, fleet=fleet, inputs=inputs,
                             load=load, split_every=split_every, retries=retries)

    return _with_fallback(run, opts)


def fit_dask(client, sources, options=None, *, inputs=("position",), load=load_segments,
             split_every=SPLIT_EVERY, retries=2, n_batches=None) -> N4SID:
    """Both rounds on a ``distributed.Client``, every step on the workers (:func:`fit_fleet_dask`
    with one vehicle and no fleet model).

    The logs are cut into ``n_batches`` contiguous batches (default: one per worker thread);
    each task reads its batch's logs (paths, ideally, so workers read their own files) and
    merges their contributions where it runs (the worker keeps the segments it read for the
    batch's round 2, which is sent to it: each log is read once).  The batches' factors merge on
    one worker, whose subspace step sends each batch the small (A, C) request; the batches'
    round-2 reductions merge there for the final solve: what travels and what the scheduler
    handles grow with the batches, not the logs.  A worker lost mid-run is recovered by Dask
    (its tasks are recomputed from their inputs, ``retries`` times); bad input raises its
    :class:`~sysid.errors.InputError` naming the log."""
    sources = list(sources)
    if not sources:
        raise IdentificationError("sources", "no logs to identify from")
    models, _ = _fit_cluster(client, {0: sources}, options, fleet=False, inputs=inputs, load=load,
                             split_every=split_every, retries=retries, n_batches=n_batches)
    return models[0]


def _bdx0_both(source, requests, inputs, load):
    """Round 2 of one log for its vehicle's stage and the fleet's, from one read."""
    segs = load(source, inputs)
    return [bdx0_contribution(segs, r, load=_given) for r in requests]


def fit_fleet_dask(client, logs_by_vehicle: dict, options=None, *, inputs=("position",), load=load_segments,
                   split_every=SPLIT_EVERY, retries=2, n_batches=None):
    """Per-vehicle models and the fleet model from the same two passes over the logs, every
    step on the workers.

    The fleet's logs, in vehicle order, are cut into ``n_batches`` contiguous batches
    (default: one per worker thread), one task per batch and round.  Round 1 merges each
    batch's logs per vehicle where they are read; a vehicle whose logs are all in one batch
    gets its subspace step, its round 2 and its final solve on that worker (its factor never
    travels); a vehicle split over batches, and the fleet (each batch's sum over its vehicles),
    merge their pieces on one worker.  Round 2 runs on the worker that read the batch and kept
    its segments (each log is read once).  So the bytes sent are about one contribution per
    batch for the fleet and one per batch boundary inside a vehicle, plus the (A, C) requests
    and the fitted models, whatever the number of logs and vehicles; the driver computes nothing.

    Parameters
    ----------
    client : distributed.Client
    logs_by_vehicle : dict {vehicle id: list of sources}
    n_batches : int or None, tasks per round (None: the cluster's worker threads)

    Returns
    -------
    (dict {vehicle id: N4SID}, N4SID of the fleet)
    """
    if not logs_by_vehicle or not all(logs_by_vehicle.values()):
        raise IdentificationError("logs", "every vehicle needs at least one log")
    return _fit_cluster(client, logs_by_vehicle, options, fleet=True, inputs=inputs, load=load,
                        split_every=split_every, retries=retries, n_batches=n_batches)


def fit_fleet_local(logs_by_vehicle: dict, options=None, *, inputs=("position",), load=load_segments,
                    split_every=SPLIT_EVERY):
    """:func:`fit_fleet_dask` in this process (the same merges, no cluster)."""
    if not logs_by_vehicle or not all(logs_by_vehicle.values()):
        raise IdentificationError("logs", "every vehicle needs at least one log")
    opts = estimator(options).get_params()

    def solve(kind, why):
        contrib = {v: [log_contribution(s, opts, inputs=inputs, load=load, kind=kind) for s in srcs]
                   for v, srcs in logs_by_vehicle.items()}
        merged_v = {v: _tree(c, merge, split_every) for v, c in contrib.items()}
        stages = {v: subspace_step(mv, opts, fallback=why) for v, mv in merged_v.items()}
        return stages, subspace_step(_tree(list(merged_v.values()), merge, split_every), opts, fallback=why)

    stages, fleet_stage = _with_fallback(solve, opts)
    vparts, fparts = {}, []
    for v, srcs in logs_by_vehicle.items():
        both = [_bdx0_both(s, [stages[v].request, fleet_stage.request], inputs, load) for s in srcs]
        vparts[v] = _tree([b[0] for b in both], merge_bdx0, split_every)
        fparts.append(_tree([b[1] for b in both], merge_bdx0, split_every))
    models = {v: finish(stages[v], vparts[v]) for v in logs_by_vehicle}
    return models, finish(fleet_stage, _tree(fparts, merge_bdx0, split_every))


def _pickled_size(obj) -> int:
    import pickle

    try:
        return len(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))
    except (pickle.PicklingError, TypeError, AttributeError):  # a size estimate never fails a task
        return 1024


def _register_sizeof():
    """Tell dask the real size of the contributions (its default for unknown objects is
    ``sys.getsizeof``, a few dozen bytes), so its memory accounting and transfer counters
    (``Worker.transfer_outgoing_bytes_total``) count the matrices."""
    try:
        from dask.sizeof import sizeof
    except ImportError:  # pragma: no cover - dask is a dependency
        return
    sizeof.register(Contribution)(lambda c: c.nbytes + 64 * (len(c.segments) + 8))
    sizeof.register(BDX0Contribution)(lambda c: c.nbytes + 64 * (len(c.segments) + 4))
    sizeof.register(Stage)(_pickled_size)
    sizeof.register(N4SID)(_pickled_size)  # a fitted model sent back to the driver


_register_sizeof()
