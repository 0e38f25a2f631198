"""N4SID: subspace identification of the pre-stabilised drone from step logs.

Pipeline for every identified block (the MIMO system, or one axis
``reference_i -> position_i`` when ``structure='decoupled'``):

0. input delay: given, or chosen on held-out fit; the plant is identified on
   inputs shifted by it, and the delay is added back as states (:mod:`sysid.identification.delay`);
1. block-Hankel matrix per segment, stacked column-wise; only its triangular
   factor, streamed over chunks (:mod:`sysid.identification.hankel`);
2. weighted SVD of the oblique projection, ``A`` and ``C`` by shift
   invariance, noise covariances from the state residuals (:mod:`sysid.identification.subspace`);
3. order: given, or chosen on held-out fit (:mod:`sysid.identification.order`);
4. stability check / enforcement (:func:`sysid.identification.realization.enforce_stability`);
5. ``B``, ``D``, output offset and every segment's initial state by one
   least-squares problem, optionally under unit-DC-gain / zero-``CB``
   constraints (:mod:`sysid.identification.bdx0`);
6. Kalman gain by DARE, continuous model by the exact inverse of ZOH,
   basis with ``C = [I 0]`` and velocity as second block.

Signals are arrays ``(n_samples, n_channels)``; inputs are references
(position [m], then optionally velocity [m/s] and acceleration [m/s^2], in
the column order of :data:`sysid.data.dataset.INPUT_CHANNELS`), outputs positions
[m], ``dt`` in seconds.  In the decoupled structure axis ``i`` is driven by
its own reference channels (``ref_i``, ``ref_v_i``, ...).
"""

from __future__ import annotations

import functools
import inspect
import numbers
from dataclasses import dataclass, replace

import numpy as np

from sysid import __version__
from sysid.identification import search
from sysid.identification.bdx0 import (MIN_LEAVE_ONE_OUT, OffsetProblem, estimate_x0_segment, fit_bdx0,
                                       fit_bdx0_each, modal_form, per_segment_offsets, simulate_segment)
from sysid.data.dataset import AXES, INPUT_CHANNELS, Dataset, IOData, same_period
from sysid.identification.delay import CONTINUOUS_APPROXIMATION, augment, shift_segment
from sysid.errors import IdentificationError, ParameterError
from sysid.identification.hankel import PIVOT, DelayedHankel, SegmentFactors, hankel_factor, n_windows
from sysid.identification.model import Matrices, StateSpaceModel
from sysid.identification.order import Candidate, aic, gap_order, heldout_fit
from sysid.progress import start
from sysid.identification.realization import (
    cb_zero_constraint,
    check_real_log,
    d2c_zoh,
    dc_gain_constraint,
    derivative_basis,
    enforce_stability,
    is_stable_discrete,
    kalman_gain,
    log_real,
)
from sysid.identification.options import STRUCTURES, IdentifyOptions, split_order  # noqa: F401  (STRUCTURES: re-exported)
from sysid.identification.subspace import Subspace
from sysid.options import Options, boolean, declared, integer, number, option, optional
from sysid.threads import blas_threads_for

OFFSETS = ("auto", "estimate", "per-segment", "none")
BASES = ("position-velocity", "none")
FACTORIZATIONS = ("auto", "qr", "correlation")
HORIZON_SECONDS = 0.5
MAX_DELAY_SECONDS = 0.08
"""Largest input delay tried by ``delay='auto'`` when ``max_delay`` is None [s]."""
OFFSETS_TOLERANCE = 0.1
"""``offsets='auto'`` takes one offset per segment for some outputs only when that assignment's
leave-one-segment-out fit (pooled over segments, mean over outputs) beats the shared offset's by more
than this many percentage points."""
OFFSETS_EXHAUSTIVE = 4
"""``offsets='auto'`` tries every assignment of shared / per-segment offsets to the outputs of a block
of at most this many outputs (``2^p`` joint solves); larger blocks choose one for all outputs."""


@dataclass(frozen=True)
class N4SIDOptions(Options):
    """Every option of :class:`N4SID`, each declared once: those the identify stage offers are
    :class:`sysid.identification.stage.IdentifyOptions`' own declarations (the same default and
    converter as ``sysid identify`` and the pipeline), the others are the estimator's.

    ``N4SIDOptions(**N4SID(...).get_params()).validated()`` converts and checks them all,
    raising :class:`sysid.errors.ParameterError` naming the option."""

    stage = "N4SID"
    order: object = declared(IdentifyOptions, "order")
    structure: str = declared(IdentifyOptions, "structure")
    weight: str = declared(IdentifyOptions, "weight")
    horizon: int | None = declared(IdentifyOptions, "horizon")
    d_zero: bool = option(True, "fix the feed-through D = 0", convert=boolean)
    offsets: str = option("auto", "constant output offset (hover trim, mocap origin): one shared (estimate), one "
                          "per segment (each flight's own trim), auto (whichever fits left-out flights "
                          "better), or none", choices=OFFSETS)
    enforce_stability: bool = declared(IdentifyOptions, "enforce_stability")
    dc_gain_identity: bool = declared(IdentifyOptions, "dc_gain_identity")
    cb_zero: bool = declared(IdentifyOptions, "cb_zero")
    basis: str = option("position-velocity", "state basis of the identified model", choices=BASES)
    max_order: int | None = option(None, "largest candidate order per identified block for order 'auto'",
                                   convert=optional(integer(minimum=1)))
    order_tolerance: float = option(0.1, "held-out fit [percentage points] given up for a smaller order",
                                    convert=number(minimum=0))
    factorization: str = option("auto", "how the Hankel triangular factor is computed", choices=FACTORIZATIONS)
    chunk: int = option(16384, "Hankel windows per streaming QR update", convert=integer(minimum=1))
    delay: object = declared(IdentifyOptions, "delay")
    max_delay: int | None = option(None, "largest delay tried by delay 'auto' [samples]",
                                   convert=optional(integer(minimum=0)))

    def keywords(self) -> dict:
        """The options as keywords of :class:`N4SID`, in its signature order."""
        return {f.name: getattr(self, f.name) for f in self.option_fields()}


_DEFAULT = N4SIDOptions()


def as_segments(data) -> list[IOData]:
    """Normalise a Dataset, a list of Datasets or a list of IOData to a list of IOData.

    Segments are kept apart (never joined)."""
    if isinstance(data, (Dataset, IOData)):
        data = [data]
    out: list[IOData] = []
    for item in list(data):
        if isinstance(item, Dataset):
            out.extend(item.io_segments())
        elif isinstance(item, IOData):
            out.append(item)
        else:
            raise TypeError(f"expected Dataset or IOData, got {type(item).__name__}")
    return out


@dataclass(frozen=True)
class _Block:
    """One identified block in the derivative basis (internal)."""

    Ad: np.ndarray
    Bd: np.ndarray
    Ac: np.ndarray
    Bc: np.ndarray
    C: np.ndarray
    D: np.ndarray
    c: np.ndarray
    K: np.ndarray | None
    Re: np.ndarray | None
    x0s: tuple
    labels: list
    singular_values: np.ndarray
    decisions: dict
    delay_labels: tuple = ()
    dc_loo: tuple = ()

    def delayed(self, d: int, dt: float, in_names) -> "_Block":
        """The block with ``d`` shift-register (discrete) / lag-chain (continuous) states per input
        (:func:`sysid.identification.delay.augment`), named after the inputs ``in_names``."""
        m = self.Bd.shape[1]
        Ad, Bd, Ac, Bc, C, D = augment(self.Ad, self.Bd, self.Ac, self.Bc, self.C, self.D, [d] * m, dt)
        extra = Ad.shape[0] - self.Ad.shape[0]
        K = None if self.K is None else np.vstack([self.K, np.zeros((extra, self.K.shape[1]))])
        labels = tuple(f"{name}[k-{lag}]" for name in in_names for lag in range(1, d + 1))
        return _Block(Ad=Ad, Bd=Bd, Ac=Ac, Bc=Bc, C=C, D=D, c=self.c, K=K, Re=self.Re,
                      x0s=(), labels=self.labels, singular_values=self.singular_values,
                      decisions=self.decisions, delay_labels=labels, dc_loo=self.dc_loo)


class N4SID:
    """Subspace identification (N4SID / MOESP / CVA weighting), scikit-learn style.

    ``__init__`` only stores the options; ``fit`` (and ``set_params``) converts and checks
    them by their one declaration, :class:`N4SIDOptions` (for those the identify stage offers,
    :class:`sysid.identification.stage.IdentifyOptions`' own): the same converters as
    ``sysid identify`` and the pipeline, so the text forms they read (``'true'``, ``'6'``)
    mean what they say there, and a bad value (``cb_zero='no'``, ``horizon=True``,
    ``order_tolerance=nan``) raises :class:`sysid.errors.ParameterError` naming the option.
    Booleans are ``True``/``False``; integers are not bools; numbers are finite.

    Parameters
    ----------
    order : int, dict or 'auto'
        State dimension of the whole model (MATLAB ``n4sid`` / SLICOT
        convention), not counting delay states; with ``structure='decoupled'``
        an integer is split evenly over the axes (6 -> 2 per axis; one that
        does not split evenly is refused) and a dict gives each of the axes
        x, y, z its own, e.g. ``{'x': 3, 'y': 3, 'z': 2}``.  'auto': chosen per
        identified block on held-out fit.
    structure : {'decoupled', 'full'}
        'decoupled': one model per axis (axis i's reference channels ->
        position_i), assembled block-diagonally; 'full': one MIMO model.
    delay : int, dict or 'auto'
        Input delay [samples] per axis (the same for every reference channel of
        the axis), added to the model as states (:mod:`sysid.identification.delay`); a dict
        per axis, or 'auto': chosen per axis on held-out fit inside the
        training data, like the order ('full' structure: one delay for all).
    weight : {'n4sid', 'moesp', 'cva'}
    horizon : int or None
        Block rows ``i`` of the past and the future; None: about 0.5 s of samples
        (at most 60), at least ``max_order / p + 2``.
    d_zero : bool, fix the feed-through ``D = 0``
    offsets : {'auto', 'estimate', 'per-segment', 'none'}
        'auto' (default): per output, 'estimate' or 'per-segment', the assignment to the outputs
        of an identified block (solved jointly: they share ``B``) with the best
        leave-one-segment-out fit over the training segments (each segment left out of the
        B/D/offset least squares in turn, its initial state estimated and its output predicted,
        as validation does on a new flight); one offset per segment for any output only when it
        is better than the shared offset by more than ``OFFSETS_TOLERANCE`` points, and never
        with fewer than 3 segments.  The figures and the choice are in
        ``decisions['offsets']``.  Order and delay selection use 'estimate'.
        'estimate': a constant output offset ``y0`` (hover trim, mocap origin) is
        estimated -- a row of ones in the Hankel matrix (a future-input instrument)
        and an intercept in the B/D/x0 least squares; the model has ``u0 = 0``.
        'per-segment': the same row of ones, but every segment (flight) has its own
        offset in the least squares (each flight's trim); ``y0`` is their sample-weighted
        mean.  With flights kept apart whose trims differ, a shared offset leaves the
        difference to slow modes' initial states, which corrupts ``B``; but one offset per
        flight also discards what the flights' different places in the room say about the
        steady-state gain, which is why neither is always better.
    enforce_stability : bool, reflect unstable discrete eigenvalues inside the unit circle
    dc_gain_identity : bool, constrain the DC gain to the identity (re-estimating B)
    cb_zero : bool, constrain ``C B = 0`` (continuous), making the second state block exactly the velocity
    basis : {'position-velocity', 'none'}
    max_order : int or None, largest candidate for 'auto' per identified block (default 4 per axis
        decoupled, 9 full)
    max_delay : int or None, largest delay tried by ``delay='auto'`` [samples]
        (default: ``MAX_DELAY_SECONDS`` of samples)
    order_tolerance : float >= 0, held-out fit [percentage points] given up for a smaller order
        (a smaller delay: see :data:`sysid.identification.search.DELAY_TOLERANCE`)
    factorization : {'auto', 'qr', 'correlation'}
        How the Hankel triangular factor is computed (:func:`sysid.identification.hankel.hankel_factor`):
        streaming QR, or Cholesky of the structure-exploiting correlation matrix
        (fast for long logs); 'auto' uses the correlation factor where it is well conditioned and
        QR elsewhere.
    chunk : int, Hankel windows per streaming QR update

    Attributes
    ----------
    A_, B_, C_, D_ : ndarray, discrete model in the final basis, (n, n), (n, m), (p, n), (p, m)
    K_ : ndarray (n, p) or None, Kalman gain (innovation form)
    x0s_ : list of ndarray (n,), initial state of every training segment, in input order
    singular_values_ : ndarray, of the subspace step (see :class:`sysid.identification.model.StateSpaceModel`)
    order_ : int, total state dimension (delay states included)
    delay_ : dict {axis: int}, input delay per axis [samples]
    model_ : StateSpaceModel, everything above plus continuous model, offsets and decisions
    """

    def __init__(
        self,
        order=_DEFAULT.order,
        structure=_DEFAULT.structure,
        weight=_DEFAULT.weight,
        horizon=_DEFAULT.horizon,
        d_zero=_DEFAULT.d_zero,
        offsets=_DEFAULT.offsets,
        enforce_stability=_DEFAULT.enforce_stability,
        dc_gain_identity=_DEFAULT.dc_gain_identity,
        cb_zero=_DEFAULT.cb_zero,
        basis=_DEFAULT.basis,
        max_order=_DEFAULT.max_order,
        order_tolerance=_DEFAULT.order_tolerance,
        factorization=_DEFAULT.factorization,
        chunk=_DEFAULT.chunk,
        delay=_DEFAULT.delay,
        max_delay=_DEFAULT.max_delay,
    ):
        self.order = order
        self.structure = structure
        self.weight = weight
        self.horizon = horizon
        self.d_zero = d_zero
        self.offsets = offsets
        self.enforce_stability = enforce_stability
        self.dc_gain_identity = dc_gain_identity
        self.cb_zero = cb_zero
        self.basis = basis
        self.max_order = max_order
        self.order_tolerance = order_tolerance
        self.factorization = factorization
        self.chunk = chunk
        self.delay = delay
        self.max_delay = max_delay

    # -- learned attributes -------------------------------------------------------------
    def _fitted(self, name):
        if "_model_" not in self.__dict__:
            raise AttributeError(f"N4SID.{name} is not available: call fit(data) first")
        return self.__dict__["_" + name]

    A_ = property(lambda self: self._fitted("A_"))
    B_ = property(lambda self: self._fitted("B_"))
    C_ = property(lambda self: self._fitted("C_"))
    D_ = property(lambda self: self._fitted("D_"))
    K_ = property(lambda self: self._fitted("K_"))
    x0s_ = property(lambda self: self._fitted("x0s_"))
    singular_values_ = property(lambda self: self._fitted("singular_values_"))
    order_ = property(lambda self: self._fitted("order_"))
    delay_ = property(lambda self: self._fitted("delay_"))
    model_ = property(lambda self: self._fitted("model_"))

    # -- options --------------------------------------------------------------------------
    def _validate(self) -> N4SIDOptions:
        """The options converted and checked by their declarations (:class:`N4SIDOptions`), kept for
        the fit (the parameters themselves stay as given); raises :class:`ParameterError` naming one."""
        self._opts = N4SIDOptions(**self.get_params()).validated()
        return self._opts

    def _check_data(self, segs: list[IOData], excitation: bool = True):
        """Shapes, finiteness and sample period of every segment; with ``excitation``, also that
        no input is constant in every segment.  Returns ``(m, p)``."""
        if not segs:
            raise IdentificationError("data", "no segments to identify from")
        m, p = np.shape(segs[0].u)[-1], np.shape(segs[0].y)[-1]
        for s in segs:
            u, y = _real_array(s.u, s.name, "reference"), _real_array(s.y, s.name, "position")
            if u.ndim != 2 or y.ndim != 2:
                raise IdentificationError(s.name, f"u and y must be 2-D (n_samples, channels), got {u.shape} and {y.shape}")
            if u.shape[0] != y.shape[0]:
                raise IdentificationError(
                    s.name, f"mismatched lengths: {u.shape[0]} input samples but {y.shape[0]} output samples"
                )
            if u.shape[1] != m or y.shape[1] != p:
                raise IdentificationError(s.name, f"channel counts {u.shape[1]}/{y.shape[1]} differ from {m}/{p}")
            for what, a in (("reference", u), ("position", y)):
                bad = _first_nonfinite(a)
                if bad is not None:
                    raise IdentificationError(
                        s.name, f"{what} on axis {_axis(bad[1])} is not finite (NaN/inf) at sample {bad[0]}"
                    )
            _sample_period(s.dt, s.name, "sample period ")
            if not same_period(s.dt, segs[0].dt):  # one mocap rate, estimated per log
                raise IdentificationError(s.name, f"sample period {s.dt} differs from {segs[0].dt} of {segs[0].name}")
        if self._opts.structure == "decoupled" and (m % p or m // p > len(INPUT_CHANNELS)):
            raise IdentificationError(
                "data", f"structure 'decoupled' needs 1 to {len(INPUT_CHANNELS)} reference channels per output, "
                f"got {m} inputs for {p} outputs"
            )
        if excitation:
            _check_excitation([s.name for s in segs], _input_spread(segs), m, p)
        return m, p

    def _block_options(self, p: int):
        """Order and delay of each identified block (per axis, or the one MIMO block)."""
        blocks = [_axis(a) for a in range(p)] if self._opts.structure == "decoupled" else ["all"]
        return _per_block(self._opts.order, "order", blocks, p, self._opts.structure), \
            _per_block(self._opts.delay, "delay", blocks, p, self._opts.structure)

    # -- fit -----------------------------------------------------------------------------
    def fit(self, data, y=None, *, dt=None, progress=None) -> "N4SID":
        """Identify the model from a Dataset, a list of Datasets, or a list of IOData segments,
        or from plain arrays: ``fit(u, y, dt=...)`` or lists of them (one segment per pair).

        Parameters
        ----------
        data : Dataset, list of Dataset, list of IOData, or the input array(s) ``u (N, m)``
            (a 1-D array is one channel)
        y : array ``(N, p)`` or list of arrays, the outputs; only with arrays for ``data``
        dt : float [s], the sample period, a positive finite real number; only with arrays
        progress : sysid.progress.ProgressSink, optional
            Reports the Hankel factorizations of each identified block (by Hankel
            windows, once per chunk) when the block's data is long.

        Returns
        -------
        self

        Raises
        ------
        sysid.errors.ParameterError
            An option has a bad value (or one the data cannot take, e.g. a per-axis order
            for other axes); the message names the option.
        sysid.errors.IdentificationError
            Bad data, naming the argument (``u``, ``y[1]``, ``dt``) or the segment: arrays must
            hold finite real numbers (integers or floats; not complex, bool, text or objects).
        """
        self._validate()
        if y is None and dt is None:
            segs = as_segments(data)
        elif y is None:
            raise IdentificationError("y", "fit(u, y, dt=...) needs the output array(s) y")
        else:
            segs = _arrays_to_segments(data, y, dt)
        m, p = self._check_data(segs)
        dt = float(segs[0].dt)
        names = [s.name for s in segs]
        orders, delays = self._block_options(p)
        if self._opts.structure == "decoupled":
            cols = [[a + k * p for k in range(m // p)] for a in range(p)]
            groups = [[(np.asarray(s.u, float)[:, c], np.asarray(s.y, float)[:, [a]]) for s in segs]
                      for a, c in enumerate(cols)]
            labels = [_axis(a) for a in range(p)]
        else:
            cols = [list(range(m))]
            groups = [[(np.asarray(s.u, float), np.asarray(s.y, float)) for s in segs]]
            labels = ["all"]
        in_names = _input_names(m, p)
        # one BLAS thread for a short log, every core for a long one (sysid.threads; issue 28)
        with blas_threads_for(sum(np.shape(s.u)[0] for s in segs)):
            blocks = [self._fit_block(g, names, lab, dt, n, d, [in_names[j] for j in c], progress)
                      for g, lab, n, d, c in zip(groups, labels, orders, delays, cols)]
            self._assemble(blocks, segs, dt, m, p, cols)
        return self

    def _horizon(self, n_max: int, p: int, segs, dt: float) -> int:
        """Block rows: about 0.5 s of data (slow modes need a window that sees curvature),
        at least ``n_max / p + 2``, shrunk for short segments."""
        if self._opts.horizon is not None:
            return int(self._opts.horizon)
        low = n_max // p + 2
        i = max(low, min(int(round(HORIZON_SECONDS / dt)), 60))
        shortest = min(u.shape[0] for u, _ in segs)
        while i > low and n_windows(shortest, i) < 4 * i:
            i -= 1
        return i

    def _fit_block(self, segs, names, label, dt, order, delay, in_names, progress=None) -> _Block:
        m, p = segs[0][0].shape[1], segs[0][1].shape[1]
        if order == "auto":
            n_max = self._opts.max_order or (4 if self._opts.structure == "decoupled" else 9)
        else:
            n_max = int(order)
        if delay == "auto":
            top = int(round(MAX_DELAY_SECONDS / dt)) if self._opts.max_delay is None else int(self._opts.max_delay)
            delay_candidates = list(range(0, top + 1))
        else:
            delay_candidates = [int(delay)]
        shortest = min(u.shape[0] for u, _ in segs)
        if max(delay_candidates) >= shortest // 2:
            raise IdentificationError(f"delay={max(delay_candidates)}",
                                      f"longer than half the shortest segment ({shortest} samples)")
        i = self._horizon(n_max, p, [shift_segment(u, y, [max(delay_candidates)] * m) for u, y in segs], dt)
        if p * (i - 1) < n_max:
            raise IdentificationError(
                f"horizon={i}", f"order {n_max} needs a horizon of at least {n_max // p + 2} block rows"
            )
        for (u, _), name in zip(segs, names):
            if n_windows(u.shape[0], i) < 1:
                raise IdentificationError(
                    name,
                    f"too few samples for the horizon on axis {label}: {u.shape[0]} samples, "
                    f"horizon {i} needs at least {2 * i}",
                )
        columns = sum(n_windows(u.shape[0], i) for u, _ in segs)
        height = 2 * i * (m + p) + 1
        if columns < height:
            raise IdentificationError(
                ", ".join(names),
                f"too few samples for the horizon on axis {label}: {columns} Hankel columns in all segments, "
                f"horizon {i} needs at least {height} (pass a smaller horizon or more data)",
            )
        # every segment's Hankel factor is formed once (SegmentFactors); one training segment cut
        # into its two order-selection pieces is factorized as those (SegmentFactors.joined)
        work = columns
        if len(delay_candidates) > 1:
            work += sum(max(0, u.shape[0] - 2 * i - max(delay_candidates) + 1) for u, _ in segs)
        what = "identify" if label == "all" else f"identify, axis {label}"
        with start(progress, work, what, items=sum(u.shape[0] for u, _ in segs), unit="windows") as bar:
            d, delay_dec, searched = self._choose_delay(segs, label, dt, i, n_max, order, delay_candidates,
                                                        bar.advance)
            shifted = [shift_segment(u, y, [d] * m) for u, y in segs]
            block = self._identify_block(shifted, label, dt, i, n_max, order, bar.advance, searched)
        delay_dec.update(chosen=d, seconds=d * dt)
        if d:
            delay_dec["continuous"] = CONTINUOUS_APPROXIMATION
        block.decisions["delay"] = delay_dec
        return block.delayed(d, dt, in_names) if d else block

    def _choose_delay(self, segs, label, dt, i, n_max, order, candidates, advance):
        """The input delay [samples] with the best held-out fit over the training folds
        (:func:`sysid.identification.search.choose_delay`), its decision, and what the model at that
        delay takes from the search (:meth:`_identify_block`'s ``searched``; None when nothing).

        Each fold's Hankel factor for every candidate delay comes from one Gram matrix (or, with
        ``factorization='qr'``, one streaming QR) per segment
        (:class:`sysid.identification.hankel.DelayedHankel`): every delay is scored on the same
        windows.  A delay whose Gram matrix is not well conditioned takes the fold's QR, formed on
        first need.  When the folds hold out whole segments (those of the order search at the chosen
        delay), the model at that delay takes its order from the candidates the delay was chosen by,
        and each aligned segment's Gram matrix from the extended one and its few leading windows
        (:meth:`~sysid.identification.hankel.DelayedHankel.delay_gram`): ``{"order": (order,
        decision), "grams": [per segment (G, J)], or None with 'qr'}``."""
        if len(candidates) == 1:
            return candidates[0], {"mode": "given"}, None
        src = f"axis {label}" if label != "all" else "data"
        m, p = segs[0][0].shape[1], segs[0][1].shape[1]
        top = max(candidates)
        pieces, folds = search.delay_folds(segs, i, top, src)
        const = self._opts.offsets != "none"
        hk = DelayedHankel(i, m, p, top, constant=const)
        method = self._opts.factorization
        grams = [hk.segment_gram(u, y, advance) for u, y in pieces] if method != "qr" else None
        fold_grams = [(sum(grams[j][0] for j in fit), sum(grams[j][1] for j in fit))
                      for fit, _ in folds] if grams else None
        piece_qr: dict = {}  # each piece's streaming QR, on first need (every fold with 'qr')
        fold_qr: dict = {}

        def qr(k):
            for j in folds[k][0]:
                if j not in piece_qr:
                    piece_qr[j] = hk.segment_factor(*pieces[j], self._opts.chunk, None if grams else advance)
            if k not in fold_qr:
                fold_qr[k] = hk.combine([piece_qr[j] for j in folds[k][0]])
            return fold_qr[k]

        def fold(k, d):
            fit, val = folds[k]
            L = hk.gram_factor(*fold_grams[k], d, PIVOT[method]) if fold_grams else None
            L = hk.factor(*qr(k), d) if L is None else L
            sub = Subspace(L, i, m, p, self._opts.weight, constant=const)
            return sub, *([shift_segment(*pieces[j], [d] * m) for j in part] for part in (fit, val))

        orders = _orders(order, n_max, i, p)
        validation = search.internal_validation(len(folds), len(segs))
        d, dec, chosen = search.choose_delay(self._scorer(fold, dt, label, orders), len(folds), candidates, orders,
                                             tolerance=self._opts.order_tolerance,
                                             allow_unstable=self._opts.enforce_stability, source=src,
                                             validation=validation)
        if len(pieces) != len(segs):  # one segment cut in two: the order search cuts the aligned one
            return d, dec, None
        at_d = [hk.delay_gram(G, J, d, hk.lead(u, y, d)) for (G, J), (u, y) in zip(grams, pieces)] if grams else None
        return d, dec, {"order": chosen, "grams": at_d}

    def _identify_block(self, segs, label, dt, i, n_max, order, advance, searched=None) -> _Block:
        """Order selection (:func:`sysid.identification.search.choose_order` on the folds of
        :func:`sysid.identification.search.order_folds` when 'auto') and the model at the chosen
        order; ``advance(windows)`` is told of every Hankel chunk absorbed.

        ``searched`` (:meth:`_choose_delay`'s, when it searched the delay of ``segs``): the order and
        its decision from the candidates the delay was chosen by (the same folds, on the windows
        common to every candidate delay), and each segment's Gram matrix, so neither is formed again."""
        m, p = segs[0][0].shape[1], segs[0][1].shape[1]
        decisions = {"horizon": i, "weight": self._opts.weight}
        pieces, folds = search.order_folds(segs, i) if order == "auto" else (segs, [])
        grams = searched["grams"] if searched else None
        factors = self._factors(pieces, i, advance, grams=grams)
        if order == "auto" and searched:
            n, decisions["order"] = searched["order"]
        elif order == "auto":
            def fold(k):
                fit, val = folds[k]
                return (self._subspace([pieces[j] for j in fit], i, m, p, factors=factors, which=fit),
                        [pieces[j] for j in fit], [pieces[j] for j in val])

            # unstable-as-identified candidates were stabilised before scoring when enforcement is on
            orders = _orders(order, n_max, i, p)
            n, decisions["order"] = search.choose_order(
                self._scorer(fold, dt, label, orders), len(folds), orders,
                tolerance=self._opts.order_tolerance,
                allow_unstable=self._opts.enforce_stability,
                validation=search.internal_validation(len(folds), len(segs)))
        else:
            n = int(order)
            decisions["order"] = {"mode": "given", "chosen": n}
        if len(pieces) == len(segs):
            sub = self._subspace(segs, i, m, p, factors=factors)
        else:  # one segment cut in two for the folds: its factor from the pieces' (no second pass)
            sub = self._subspace(segs, i, m, p, factors=factors, joined=True)
        decisions["order"]["by_gap"] = gap_order(sub.singular_values, min(n_max, sub.max_order()))
        if n > sub.max_order():
            raise IdentificationError(f"order={n}", f"horizon {i} supports at most order {sub.max_order()}")
        decisions["input_rank"] = {"rank": sub.input_rank, "of": sub.input_rows}
        decisions["factorization"] = sub.factorization
        if order != "auto":
            return self._build(sub, n, segs, dt, label, decisions)
        _, block, chosen = search.first_buildable(
            lambda n: self._build(sub, n, segs, dt, label, dict(decisions)),
            [n for n in decisions["order"]["ranking"] if n <= sub.max_order()],
            lambda block: is_stable_discrete(block.Ad),  # only unstable with enforcement off
            f"axis {label}" if label != "all" else "data")
        block.decisions["order"].update(chosen)
        return block

    def _scorer(self, fold, dt, label, orders=None):
        """``score(k, order[, delay]) -> Candidate``, the fit callable of :mod:`sysid.identification.search`:
        the candidate fitted on fold ``k``'s fitting pieces and scored on its held-out ones
        (:meth:`_candidate`), from ``fold(k[, delay]) -> (subspace, fitting pieces, held-out pieces)``,
        which is kept for the fold's next order (the searches score a fold's orders in turn).  With the
        search's ``orders``, a fold's candidates (at a delay) are scored together on its first order
        (:meth:`_candidates`: one pass over the fitting pieces for all of them), each with its AIC (the
        delay search's candidates at the chosen delay give the model's order there)."""
        fold = functools.lru_cache(maxsize=1)(fold)
        scored: dict = {}

        def score(k, n, *delay):
            sub, fit_segs, val_segs = fold(k, *delay)
            if orders is None or n not in orders:
                return self._candidate(sub, n, fit_segs, val_segs, dt, label)
            if (k, *delay) not in scored:
                scored.clear()
                scored[(k, *delay)] = self._candidates(sub, orders, fit_segs, val_segs, dt, label)
            return scored[(k, *delay)][n]

        return score

    def _candidates(self, sub, orders, fit_segs, val_segs, dt, label) -> dict:
        """``{n: Candidate}``: :meth:`_candidate` for each order of ``orders``, their B/D least squares
        (unconstrained, one shared or no offset) from one pass over ``fit_segs``
        (:func:`sysid.identification.bdx0.fit_bdx0_each`: the same solutions); any other case, or a
        failure of the joint pass, order by order."""
        mode = self._opts.offsets
        if mode == "per-segment" or self._opts.dc_gain_identity or self._opts.cb_zero:
            return {n: self._candidate(sub, n, fit_segs, val_segs, dt, label) for n in orders}
        out, ready = {}, {}
        for n in orders:
            A, C, stable = self._candidate_ac(sub, n)
            try:
                check_real_log(A, source=f"axis {label}")
            except (IdentificationError, np.linalg.LinAlgError, ValueError) as exc:
                out[n] = Candidate(n, float("nan"), float("inf"), stable, False, str(exc))
                continue
            ready[n] = (A, C, stable)
        modals = [modal_form(A, C) for A, C, _ in ready.values()]
        try:
            fitted = fit_bdx0_each([(A, C) for A, C, _ in ready.values()], fit_segs, d_zero=self._opts.d_zero,
                                   intercept=mode in ("estimate", "auto"), modals=modals)
        except (IdentificationError, np.linalg.LinAlgError, ValueError):
            return {n: self._candidate(sub, n, fit_segs, val_segs, dt, label) for n in orders}
        for (n, (A, C, stable)), r, modal in zip(ready.items(), fitted, modals):
            out[n] = self._scored(n, A, C, stable, r, fit_segs, val_segs, modal)
        return {n: out[n] for n in orders}

    def _factors(self, segs, i, advance=None, grams=None) -> SegmentFactors:
        """Each segment's Hankel factor, formed once (:class:`sysid.identification.hankel.SegmentFactors`;
        ``grams``: the segments' Gram matrices, when already formed)."""
        return SegmentFactors(segs, i, method=self._opts.factorization, chunk=self._opts.chunk,
                              constant=self._opts.offsets != "none", progress=advance, grams=grams)

    def _subspace(self, segs, i, m, p, advance=None, *, factors=None, which=None, joined=False) -> Subspace:
        """The subspace step on ``segs`` (or on the segments ``which`` of ``factors``, or on all of
        them joined end to end: the pieces of one segment)."""
        const = self._opts.offsets != "none"
        if factors is None:
            L, _, used = hankel_factor(segs, i, method=self._opts.factorization, chunk=self._opts.chunk,
                                       constant=const, progress=advance)
        elif joined:
            L, _, used = factors.joined()
        else:
            L, _, used = factors.factor(which)
        sub = Subspace(L, i, m, p, self._opts.weight, constant=const)
        sub.factorization = used
        return sub

    def _ls(self, Ad, C, segs, dt, label, leave_one_out=False, mode=None):
        """B, D, c, x0s under the configured constraints (and, with ``leave_one_out``, the solutions
        without each segment) with the offsets ``mode`` (default: the option; 'auto' is 'estimate');
        returns (BDX0, constraint report)."""
        cons, report = self._constraints(Ad, C, segs[0][0].shape[1], dt, label)
        mode = mode or self._opts.offsets
        if mode == "per-segment":
            return per_segment_offsets(Ad, C, segs, self._opts.d_zero, cons, leave_one_out), report
        r = fit_bdx0(Ad, C, segs, d_zero=self._opts.d_zero, intercept=mode in ("estimate", "auto"),
                     constraints=cons or None, leave_one_out=leave_one_out)
        return r, report

    def _choose_offsets(self, Ad, C, segs, dt, label):
        """``offsets='auto'``: per output of the block, the shared offset or one per segment, by
        leave-one-segment-out fit.

        Every assignment of the two to the block's outputs (``2^p`` of them; with more than
        ``OFFSETS_EXHAUSTIVE`` outputs only the two uniform ones) is solved jointly, since the
        outputs share ``B``, by :class:`sysid.identification.bdx0.OffsetProblem`.  Each left-out
        segment is scored as validation scores a new flight: its initial state estimated with the
        model fixed, its output predicted from the reference.  The fit pools the segments' errors (as
        :func:`sysid.validation.metrics.fit_percent` does), so a short segment weighs by its
        samples, not as much as a whole flight.  The assignment with the best fit (mean over
        outputs) is taken if it beats the shared offset by more than ``OFFSETS_TOLERANCE``
        points.  Returns ``(BDX0, constraint report, decision)``."""
        p = C.shape[0]
        names = [label] if p == 1 and label != "all" else [_axis(i) for i in range(p)]
        if len(segs) < MIN_LEAVE_ONE_OUT:
            shared, report = self._ls(Ad, C, segs, dt, label, leave_one_out=True, mode="estimate")
            return shared, report, {"chosen": {a: "estimate" for a in names},
                                    "reason": f"{len(segs)} segment(s): leave-one-out needs at least "
                                    f"{MIN_LEAVE_ONE_OUT}"}
        cons, report = self._constraints(Ad, C, segs[0][0].shape[1], dt, label)
        # every assignment, the shared offset too, from the same Gram matrices: one pass over the data
        prob = OffsetProblem(Ad, C, segs, self._opts.d_zero, cons)
        if p <= OFFSETS_EXHAUSTIVE:
            assignments = [tuple(bool(k >> i & 1) for i in range(p)) for k in range(2 ** p)]
        else:
            assignments = [(False,) * p, (True,) * p]
        results = {own: prob.solve(own) for own in assignments}
        scores = {own: prob.leave_one_out_fit(r) for own, r in results.items()}
        best = max(scores, key=lambda own: (float(np.mean(scores[own])), -sum(own)))
        if float(np.mean(scores[best]) - np.mean(scores[(False,) * p])) <= OFFSETS_TOLERANCE:
            best = (False,) * p

        def modes(own):
            return {a: "per-segment" if o else "estimate" for a, o in zip(names, own)}

        fit = {"estimate": scores[(False,) * p].tolist(), "per-segment": scores[(True,) * p].tolist(),
               "chosen": scores[best].tolist()}
        dec = {
            "chosen": modes(best),
            "leave_one_segment_out_fit": fit,
            "candidates": [{"chosen": modes(own), "fit": scores[own].tolist()} for own in assignments],
            "rule": "per output, one shared offset or one per segment: of every assignment to the outputs "
                    "(solved jointly), the one with the best leave-one-segment-out fit (errors pooled over "
                    "the left-out segments, mean over outputs) if it is more than "
                    f"{OFFSETS_TOLERANCE:g} points above the shared offset's",
        }
        return results[best], report, dec

    def _constraints(self, Ad, C, m, dt, label):
        """The linear equality constraints on (B, D) the options ask for, and their report."""
        p = C.shape[0]
        cons, report = [], {}
        if self._opts.dc_gain_identity:
            if m < p:
                raise IdentificationError("dc_gain_identity", f"needs a position reference per output, got {m} "
                                          f"inputs for {p} outputs")
            # the position-reference columns (the first p) get the identity; other channels are free
            target = np.hstack([np.eye(p), np.zeros((p, m - p))])
            EB, ED, f = dc_gain_constraint(Ad, C, target, with_d=not self._opts.d_zero)
            rows = [r * m + b for r in range(p) for b in range(p)]
            cons.append((EB[rows], None if ED is None else ED[rows], f[rows]))
            report["dc_gain_identity"] = True if m == p else "position-reference columns"
        if self._opts.cb_zero:
            if Ad.shape[0] >= 2 * p:
                cons.append(cb_zero_constraint(log_real(Ad, dt, source=f"axis {label}"), C, dt, m))
                report["cb_zero"] = True
            else:  # refused, never silently not applied (issue 23 item 4)
                raise ParameterError("cb_zero", f"needs a velocity block: {2 * p} states on axis {label}, got "
                                     f"order {Ad.shape[0]}; give at least 2 states per axis or drop cb_zero")
        return cons, report

    def _candidate_ac(self, sub, n):
        """A candidate's (A, C) of order ``n`` from the subspace step, A moved inside the unit circle
        when unstable and the options ask for it, and whether it was stable as found."""
        A, C = sub.ac(n)
        stable = is_stable_discrete(A)
        if not stable and self._opts.enforce_stability:
            A, _ = enforce_stability(A)
        return A, C, stable

    def _candidate(self, sub, n, fit_segs, val_segs, dt, label) -> Candidate:
        """Order ``n`` fitted on ``fit_segs`` and scored on ``val_segs`` (:func:`heldout_fit`)."""
        A, C, stable = self._candidate_ac(sub, n)
        try:
            check_real_log(A, source=f"axis {label}")
            r, _ = self._ls(A, C, fit_segs, dt, label)
        except (IdentificationError, np.linalg.LinAlgError, ValueError) as exc:
            return Candidate(n, float("nan"), float("inf"), stable, False, str(exc))
        return self._scored(n, A, C, stable, r, fit_segs, val_segs)

    def _scored(self, n, A, C, stable, r, fit_segs, val_segs, modal=None) -> Candidate:
        """The candidate of order ``n`` with the least squares ``r`` on ``fit_segs``: its held-out fit on
        ``val_segs`` and its AIC on the fitting pieces (``modal``: ``(A, C)``'s
        :func:`sysid.identification.bdx0.modal_form`, when formed)."""
        ss, count = (r.residual_ss or 0.0), sum(y.size for _, y in fit_segs)
        if r.residual_ss is None:
            modal = modal or modal_form(A, C)
            for (u, y), x0 in zip(fit_segs, r.x0s):
                ss += float(np.sum((y - simulate_segment(A, r.B, C, r.D, r.c, u, x0, modal)) ** 2))
        m, p = fit_segs[0][0].shape[1], C.shape[0]
        aic_value = aic(ss, count, n * (m + p) + (0 if self._opts.d_zero else p * m) + n * len(fit_segs))
        fits = [heldout_fit(A, r.B, C, r.D, r.c, u, y, modal) for u, y in val_segs]
        fit = float(np.nanmean(fits)) if fits and np.isfinite(fits).any() else float("nan")
        return Candidate(n, fit, aic_value, stable)

    def _build(self, sub, n, segs, dt, label, decisions) -> _Block:
        A, C, cov = self._prepare(sub, n, dt, label, decisions)
        if self._opts.offsets == "auto":
            r, cons, decisions["offsets"] = self._choose_offsets(A, C, segs, dt, label)
        else:
            r, cons = self._ls(A, C, segs, dt, label, leave_one_out=True)
            decisions["offsets"] = {"chosen": self._opts.offsets}  # the same for every output
        return self._finish(sub, A, C, cov, r, cons, dt, label, decisions)

    def _prepare(self, sub, n, dt, label, decisions):
        """``(A, C, noise covariance)`` of order ``n`` after the stability check (records it in ``decisions``)."""
        src = f"axis {label}" if label != "all" else "model"
        A, C = sub.ac(n)
        cov = sub.noise_covariances(A, C)
        stable = is_stable_discrete(A)
        if stable:
            decisions["stability"] = {"stable_as_identified": True, "changed": False}
        elif self._opts.enforce_stability:
            A, rep = enforce_stability(A)
            decisions["stability"] = {"stable_as_identified": False, **rep}
        else:
            decisions["stability"] = {"stable_as_identified": False, "changed": False,
                                      "warning": "A is unstable and enforcement is off"}
        log_real(A, dt, source=src)
        return A, C, cov

    def _finish(self, sub, A, C, cov, r, cons, dt, label, decisions) -> _Block:
        """The block from ``(A, C)`` and the least-squares ``r`` (B, D, c, x0s): continuous model,
        Kalman gain, basis."""
        src = f"axis {label}" if label != "all" else "model"
        n = A.shape[0]
        decisions["constraints"] = cons
        Ac, Bc = d2c_zoh(A, r.B, dt, source=src)
        try:
            K, Re = kalman_gain(A, C, cov)
            decisions["kalman"] = {"method": "DARE on state-residual covariances"}
        except (np.linalg.LinAlgError, ValueError) as exc:
            K, Re = None, None
            decisions["kalman"] = {"method": "none", "reason": f"DARE failed: {exc}"}
        if self._opts.basis == "position-velocity":
            T, labels = derivative_basis(Ac, C)
        else:
            T, labels = np.eye(n), [(None, j) for j in range(n)]
        Ti = np.linalg.inv(T)
        steady = np.linalg.inv(np.eye(n) - A)
        return _Block(
            Ad=T @ A @ Ti, Bd=T @ r.B, Ac=T @ Ac @ Ti, Bc=T @ Bc, C=C @ Ti, D=r.D, c=r.c,
            K=None if K is None else T @ K, Re=Re, x0s=tuple(T @ x for x in r.x0s), labels=labels,
            singular_values=sub.singular_values, decisions=decisions,
            dc_loo=tuple(C @ steady @ B + D for B, D in r.leave_one_out),
        )

    # -- assembly ---------------------------------------------------------------------------
    def _assemble(self, blocks, segs, dt, m, p, cols, names=None):
        """The model from its blocks; ``segs`` None (merged identification): ``names`` are the
        training segments, whose initial states stay with their logs (``x0s_`` is empty)."""
        sizes = [b.Ad.shape[0] for b in blocks]
        n = sum(sizes)
        Ad, Ac = np.zeros((n, n)), np.zeros((n, n))
        Bd, Bc = np.zeros((n, m)), np.zeros((n, m))
        C, D = np.zeros((p, n)), np.zeros((p, m))
        K = np.zeros((n, p))
        Re = np.zeros((p, p))
        c = np.zeros(p)
        keys, texts, o = [], [], 0
        have_k = all(b.K is not None for b in blocks)
        for a, b in enumerate(blocks):
            s = slice(o, o + sizes[a])
            rows = slice(0, p) if len(blocks) == 1 else slice(a, a + 1)
            cc = cols[a]
            Ad[s, s], Ac[s, s] = b.Ad, b.Ac
            Bd[s, cc], Bc[s, cc] = b.Bd, b.Bc
            C[rows, s] = b.C
            D[rows, cc] = b.D
            c[rows] = b.c
            if have_k:
                K[s, rows] = b.K
                Re[rows, rows] = b.Re
            for lev, out in b.labels:
                axis = out if len(blocks) == 1 else a
                keys.append((np.inf if lev is None else lev, axis))
                texts.append(f"x{len(texts)}" if lev is None else f"d{lev}/dt{lev} y_{_axis(axis)}")
            for text in b.delay_labels:
                keys.append((np.inf, a))
                texts.append(text)
            o += sizes[a]
        perm = sorted(range(n), key=lambda j: (keys[j][0], keys[j][1], j))
        P = np.eye(n)[perm]
        Ad, Ac, Bd, Bc, C = P @ Ad @ P.T, P @ Ac @ P.T, P @ Bd, P @ Bc, C @ P.T
        K = P @ K if have_k else None
        x0s = []
        for u, y in ((np.asarray(s.u, float), np.asarray(s.y, float)) for s in segs or []):
            x0s.append(estimate_x0_segment(Ad, Bd, C, D, c, u, y) if any(b.delay_labels for b in blocks)
                       else None)
        if segs is not None and all(x is None for x in x0s):
            x0s = [P @ np.concatenate([b.x0s[j] for b in blocks]) for j in range(len(segs))]
        names = [s.name for s in segs] if segs is not None else list(names or [])
        labels = [keys[j] for j in perm]
        texts = [texts[j] for j in perm]
        basis, basis_dec = _describe_basis(labels, texts, Ac, Bc, C, p, self._opts.basis)
        self._A_, self._B_, self._C_, self._D_ = Ad, Bd, C, D
        self._K_ = K
        self._x0s_ = x0s
        sv = [b.singular_values for b in blocks]
        # one block: its singular values; decoupled: the union of the axes' values, sorted
        # (each axis's own values are in decisions['per_axis'][axis]['singular_values'])
        self._singular_values_ = sv[0] if len(sv) == 1 else np.sort(np.concatenate(sv))[::-1]
        self._order_ = n
        dyn = [size - len(b.delay_labels) for size, b in zip(sizes, blocks)]
        if len(blocks) == 1:
            decisions = dict(blocks[0].decisions)
            decisions["order"] = {**decisions["order"], "states": n, "delay_states": n - dyn[0]}
            d = int(blocks[0].decisions["delay"]["chosen"])
            delay = {_axis(a): d for a in range(p)}
        else:
            decisions = {"per_axis": {_axis(a): {**b.decisions, "singular_values": b.singular_values.tolist()}
                                      for a, b in enumerate(blocks)}}
            decisions["order"] = {"chosen": sum(dyn), "per_axis": {_axis(a): k for a, k in enumerate(dyn)},
                                  "mode": "auto" if self._opts.order == "auto" else "given",
                                  "states": n, "delay_states": n - sum(dyn)}
            delay = {_axis(a): int(b.decisions["delay"]["chosen"]) for a, b in enumerate(blocks)}
        self._delay_ = delay
        decisions["delay"] = {**decisions.get("delay", {}), "mode": "auto" if self._opts.delay == "auto" else "given",
                              "per_axis": {a: {"samples": k, "seconds": k * dt} for a, k in delay.items()},
                              **({"continuous": CONTINUOUS_APPROXIMATION} if any(delay.values()) else {})}
        decisions["basis"] = basis_dec
        decisions["offsets"] = _offsets_decision(self._opts.offsets, blocks, p, c, m)
        decisions["d_zero"] = bool(self._opts.d_zero)
        G = -C @ np.linalg.solve(Ac, Bc) + D
        decisions["dc_gain"] = {"value": G.tolist(), "constrained_to_identity": bool(self._opts.dc_gain_identity),
                                **_dc_spread(blocks, cols, G, m, p, names)}
        decisions["stable"] = bool(is_stable_discrete(Ad))
        self._model_ = StateSpaceModel(
            dt=dt,
            discrete=Matrices(Ad, Bd, C, D),
            continuous=Matrices(Ac, Bc, C, D),
            K=K,
            noise_cov=Re if have_k else None,
            order=n,
            structure=self._opts.structure,
            inputs=_input_names(m, p),
            outputs=tuple(_axis(j) for j in range(p)),
            u0=np.zeros(m),
            y0=c,
            state_basis=basis,
            singular_values=self._singular_values_,
            decisions=decisions,
            provenance={"segments": names, "parameters": self._opts.keywords(),
                        "version": __version__},
            delay={a: {"samples": k, "seconds": k * dt} for a, k in delay.items()} if any(delay.values()) else None,
        )

    # -- scikit-learn estimator protocol --------------------------------------------------
    @classmethod
    def _param_names(cls) -> tuple[str, ...]:
        """The constructor parameters, in signature order (the only options; no ``**kwargs``)."""
        return _constructor_parameters(cls.__init__)

    def get_params(self, deep: bool = True) -> dict:
        """The constructor options (scikit-learn convention).

        ``deep`` is accepted for the protocol; no option holds an estimator, so it changes nothing.
        Dict-valued options (per-axis ``order`` / ``delay``) are returned as they were given."""
        return {k: getattr(self, k) for k in self._param_names()}

    def set_params(self, **params) -> "N4SID":
        """Set options by name and return self (scikit-learn convention).

        Unknown names and invalid values raise :class:`sysid.errors.ParameterError` naming the
        option, and leave the estimator unchanged.  Values are stored as given (``fit`` converts
        them again, by the same declarations).  A learned model is not refitted: call ``fit``."""
        names = self._param_names()
        unknown = sorted(set(params) - set(names))
        if unknown:
            raise ParameterError(unknown[0], f"unknown parameter(s) {', '.join(unknown)} of N4SID; "
                                 f"valid: {', '.join(names)}")
        trial = type(self)(**{**self.get_params(), **params})
        trial._validate()
        for k, v in params.items():
            setattr(self, k, v)
        return self

    def set_records(self, *, decisions: dict | None = None, parameters: dict | None = None) -> "N4SID":
        """Replace what the fitted model records about how it was made, keeping all it learned.

        For a procedure that fits through this estimator in several steps and answers for the
        whole: :func:`sysid.identification.missing.fit_with_missing` refits with the delay an
        earlier fit searched given, and the model it returns says that the delay was searched
        (``decisions['delay']``) and that the parameters asked for ``delay='auto'``.

        Parameters
        ----------
        decisions : dict, optional, the model's ``decisions`` in whole (None: kept)
        parameters : dict, optional, options whose recorded values (``provenance['parameters']``)
            are replaced

        Returns
        -------
        self, its ``model_`` the fitted model with those records: its matrices, order, delay and
        every other learned attribute unchanged

        Raises
        ------
        AttributeError
            Before ``fit``.
        sysid.errors.ParameterError
            ``parameters`` names no option of :class:`N4SID`.
        """
        model = self.model_
        unknown = sorted(set(parameters or {}) - set(self._param_names()))
        if unknown:
            raise ParameterError(unknown[0], f"not an option of N4SID: {', '.join(unknown)}")
        provenance = {**model.provenance, "parameters": {**model.provenance["parameters"], **(parameters or {})}}
        self._model_ = replace(model, decisions=model.decisions if decisions is None else decisions,
                              provenance=provenance)
        return self

    def __repr__(self) -> str:
        defaults = {k: p.default for k, p in inspect.signature(type(self).__init__).parameters.items()
                    if k != "self"}
        changed = [f"{k}={v!r}" for k, v in self.get_params().items() if not _same(v, defaults[k])]
        return f"{type(self).__name__}({', '.join(changed)})"


@functools.lru_cache(maxsize=None)
def _constructor_parameters(init) -> tuple[str, ...]:
    """The parameter names of a constructor, ``self`` left out (read once per class: inspecting a
    signature costs more than the rest of checking the options)."""
    return tuple(name for name in inspect.signature(init).parameters if name != "self")


def _offsets_decision(mode, blocks, p, c, m) -> dict:
    """``decisions['offsets']``: the option, what each axis got (``chosen`` {axis: mode}), the
    leave-one-segment-out figures behind an 'auto' choice (``per_block``: per identified block, its
    outputs' modes and the fit of every assignment tried), and one line saying it."""
    axes = [_axis(a) for a in range(p)]
    labels = ["all"] if len(blocks) == 1 else axes
    fixed = "estimate" if mode == "auto" else mode
    detail = {}
    for lab, b in zip(labels, blocks):
        outs = axes if lab == "all" else [lab]
        detail[lab] = b.decisions.get("offsets") or {"chosen": {a: fixed for a in outs}}
        if not isinstance(detail[lab]["chosen"], dict):  # a given mode: the same for every output
            detail[lab] = {**detail[lab], "chosen": {a: detail[lab]["chosen"] for a in outs}}
    chosen = {a: md for d in detail.values() for a, md in d["chosen"].items()}
    out = {"mode": mode, "chosen": chosen, "y0": c.tolist(), "u0": [0.0] * m}
    if mode != "auto":
        return out
    out["per_block"] = detail
    words = {"estimate": "one shared offset", "per-segment": "one offset per segment"}
    parts = []
    for lab, d in detail.items():
        cv = d.get("leave_one_segment_out_fit")
        modes = set(d["chosen"].values())
        if len(modes) == 1:
            text = f"{lab}: {words[modes.pop()]}"
        else:
            text = f"{lab}: " + ", ".join(f"{a} {words[md]}" for a, md in d["chosen"].items())
        if cv and len(d["chosen"]) == 1:
            text += (f" (left-out fit {np.mean(cv['per-segment']):.1f} % per segment vs "
                     f"{np.mean(cv['estimate']):.1f} % shared)")
        elif cv:
            text += (f" (left-out fit {np.mean(cv['chosen']):.1f} % as chosen, {np.mean(cv['estimate']):.1f} % "
                     f"all shared, {np.mean(cv['per-segment']):.1f} % all per segment)")
        else:
            text += f" ({d.get('reason', '')})"
        parts.append(text)
    out["summary"] = "offsets auto: " + "; ".join(parts)
    return out


def _same(a, b) -> bool:
    """Equal option values (``1 == True`` does not count: types must match too)."""
    return type(a) is type(b) and a == b


def _arrays_to_segments(data, y, dt) -> list[IOData]:
    """``fit(u, y, dt=...)`` with arrays, or lists of arrays (one segment each), as IOData."""
    if dt is None:
        raise IdentificationError("dt", "fit(u, y) with arrays needs the sample period dt [s]")
    dt = _sample_period(dt, "dt")
    single = isinstance(data, np.ndarray) or (isinstance(data, (list, tuple)) and data
                                             and np.ndim(data[0]) <= 1 and not isinstance(data[0], np.ndarray))
    us = [data] if single else list(data)
    ys = [y] if single else list(y)
    if len(us) != len(ys):
        raise IdentificationError("y", f"{len(us)} input arrays but {len(ys)} output arrays")
    if not us:
        raise IdentificationError("u", "no segments to identify from")
    out = []
    for k, (u_k, y_k) in enumerate(zip(us, ys)):
        arrays = []
        for arg, a in (("u", u_k), ("y", y_k)):
            name = arg if single else f"{arg}[{k}]"
            a = np.asarray(_real_array(a, name), dtype=float)  # no copy of float arrays
            a = a[:, None] if a.ndim == 1 else a
            bad = _first_nonfinite(a)
            if bad is not None:
                raise IdentificationError(name, f"is not finite (NaN/inf) at sample {bad[0]}, channel {bad[1]}")
            arrays.append(a)
        out.append(IOData(name=f"segment{k}", u=arrays[0], y=arrays[1], dt=dt))
    return out


_KINDS = {"c": "complex", "b": "bool", "U": "str", "S": "bytes", "O": "object", "M": "datetime",
          "m": "timedelta", "V": "raw (void)"}


def _real_array(a, source: str, what: str = "") -> np.ndarray:
    """``a`` as an array of real numbers (integers or floats, not converted), else an
    IdentificationError naming ``source`` (the argument or the segment) and ``what`` it holds:
    complex values would lose their imaginary part, bools and text are no signal."""
    prefix = f"{what} " if what else ""
    try:
        arr = np.asarray(a)
    except (TypeError, ValueError):
        raise IdentificationError(source, f"{prefix}is not a rectangular array of numbers "
                                  "(n_samples, channels)") from None
    if arr.dtype.kind not in "iuf":
        kind = _KINDS.get(arr.dtype.kind, arr.dtype.kind)
        raise IdentificationError(source, f"{prefix}must hold real numbers (integers or floats), "
                                  f"got {kind} values (dtype {arr.dtype})")
    return arr


def _first_nonfinite(a: np.ndarray):
    """``(sample, channel)`` of the first NaN/inf of a 2-D array, or None.

    A finite sum proves every value finite (NaN and inf propagate into it), in one reduction and
    without a boolean copy of the array; only a sum that is not finite (a NaN, an inf, or finite
    values summing past the largest float) is searched."""
    with np.errstate(over="ignore", invalid="ignore"):
        if np.isfinite(np.sum(a)):
            return None
    bad = ~np.isfinite(a)
    return tuple(int(i) for i in np.argwhere(bad)[0]) if bad.any() else None


def _sample_period(dt, source: str, what: str = "") -> float:
    """``dt`` [s] as a float if it is a positive finite real number (not a bool, not text)."""
    if isinstance(dt, numbers.Real) and not isinstance(dt, bool) and np.isfinite(dt) and dt > 0:
        return float(dt)
    raise IdentificationError(source, f"{what}must be a positive number of seconds, got {dt!r}")


def _input_spread(segs) -> tuple[np.ndarray, float]:
    """``(largest peak-to-peak of each input over the segments (m,), largest |u|)``: what the
    excitation check needs, and what merges over logs (elementwise max)."""
    m = np.shape(segs[0].u)[1]
    spread, umax = np.zeros(m), 0.0
    for s in segs:
        u = np.asarray(s.u)
        for j in range(m):  # column by column: a reduction over axis 0 of (N, 3) is 20x slower
            hi, lo = float(u[:, j].max()), float(u[:, j].min())
            spread[j] = max(spread[j], hi - lo)
            umax = max(umax, abs(hi), abs(lo))
    return spread, umax


def _check_excitation(names, spread, m: int, p: int) -> None:
    """Refuse an input that is constant in every segment (``spread`` from :func:`_input_spread`)."""
    spread, umax = spread
    scale = max(1.0, umax)
    labels = _input_names(m, p)
    for j in range(m):
        if spread[j] <= 1e-9 * scale:
            raise IdentificationError(
                ", ".join(names),
                f"input {labels[j]} (axis {_axis(j % p)}) is constant in every segment: "
                "it does not excite the system",
            )


def _axis(j: int) -> str:
    return AXES[j] if j < len(AXES) else str(j)


def _input_names(m: int, p: int) -> tuple[str, ...]:
    """Channel names of ``m`` inputs: the reference channels of :data:`INPUT_CHANNELS` in order
    (``ref_x, ref_y, ref_z`` then ``ref_vx, ...``) when ``m`` is a multiple of 3 outputs, else ``u0, u1, ...``."""
    kinds = list(INPUT_CHANNELS.values())
    if p == len(AXES) and m % p == 0 and m // p <= len(kinds):
        return tuple(name for cols in kinds[: m // p] for name in cols)
    return tuple(f"u{j}" for j in range(m))


def _per_block(value, what: str, blocks: list, p: int, structure: str) -> list:
    """``order`` / ``delay`` (already converted by :class:`N4SIDOptions`: an integer, 'auto' or a
    per-axis dict of integers) of each block, checked against the data's ``p`` axes and the structure."""
    if value == "auto":
        return ["auto"] * len(blocks)
    if isinstance(value, dict):
        axes = [_axis(a) for a in range(p)]
        unknown = sorted(set(map(str, value)) - set(axes))
        missing = [a for a in axes if a not in value]
        if unknown or missing:
            raise ParameterError(what, f"per-axis {what} needs exactly the axes {axes} of the data; "
                                 f"unknown {unknown}, missing {missing}")
        if structure != "decoupled":
            if what == "order":
                raise ParameterError(what, "per-axis orders need structure 'decoupled'; "
                                     "give the total state dimension for 'full'")
            if len(set(value.values())) != 1:
                raise ParameterError(what, f"structure 'full' takes one delay for all axes, got {dict(value)}")
            return [next(iter(value.values()))]
        return [value[a] for a in axes]
    if what == "delay" or structure != "decoupled":
        return [value] * len(blocks)
    return split_order(value, blocks)


def _orders(order, n_max: int, i: int, p: int) -> list[int]:
    """The orders the searches score for a block of ``p`` outputs
    (:func:`sysid.identification.search.candidate_orders`): up to ``n_max`` and to what a horizon
    of ``i`` block rows supports (``Subspace.max_order``, ``p (i - 1)``)."""
    return search.candidate_orders(order, min(n_max, p * (i - 1)), p)


DC_UNDETERMINED = 0.5
"""A DC gain whose leave-one-segment-out standard error exceeds this fraction of its magnitude
(zero within two standard errors: not even its sign is determined) is listed as undetermined;
the magnitude is taken at least ``DC_NEGLIGIBLE`` times the largest gain of the same input
(a cross-axis gain known to be about zero is determined)."""
DC_NEGLIGIBLE = 0.1


def _dc_spread(blocks, cols, G, m, p, names) -> dict:
    """What each training segment contributes to the DC gain: the gain identified without each
    segment in turn (jackknife), its standard error and the gains it leaves undetermined.

    A gain the segments cannot pin down -- typically a velocity feed-forward that is nearly a
    filtered copy of the position reference, so its steady-state gain never shows in the data --
    swings (often in sign) when one flight is left out; the model records that instead of
    presenting a noise-driven number as a finding.  Empty with fewer than
    :data:`sysid.identification.bdx0.MIN_LEAVE_ONE_OUT` segments (or none from merged logs)."""
    k = len(blocks[0].dc_loo)
    if k == 0 or any(len(b.dc_loo) != k for b in blocks):
        return {}
    loo = np.zeros((k, p, m))
    for a, b in enumerate(blocks):
        rows = list(range(p)) if len(blocks) == 1 else [a]
        for j, g in enumerate(b.dc_loo):
            loo[j][np.ix_(rows, cols[a])] = g
    se = np.sqrt((k - 1) / k * np.sum((loo - loo.mean(axis=0)) ** 2, axis=0))
    ins = _input_names(m, p)
    size = np.maximum(np.abs(G), DC_NEGLIGIBLE * np.abs(G).max(axis=0, keepdims=True))
    undetermined = [f"{ins[b]} -> {_axis(a)}" for a in range(p) for b in range(m)
                    if se[a, b] > DC_UNDETERMINED * size[a, b]]
    return {"leave_one_segment_out": {
        "segments": list(names),
        "value": loo.tolist(),
        "standard_error": se.tolist(),
        "undetermined": undetermined,
        "rule": f"standard error (jackknife over the training segments) above {DC_UNDETERMINED:g} x |gain| "
                f"(|gain| at least {DC_NEGLIGIBLE:g} x the largest gain of its input)",
    }}


def _describe_basis(labels, texts, Ac, Bc, C, p, basis):
    if basis != "position-velocity":
        if any("[k-" in t for t in texts):
            return ("subspace basis (no transformation), then the input delay states ["
                    + ", ".join(t for t in texts if "[k-" in t) + "]"), {"kind": "subspace", "labels": texts}
        return "subspace basis (no transformation)", {"kind": "subspace"}
    levels = [lev for lev, _ in labels]
    n = len(labels)
    CB = C @ Bc
    dec = {"kind": "derivative", "labels": list(texts), "CB": CB.tolist()}
    if n == 2 * p and levels == [0] * p + [1] * p:
        scale = max(float(np.abs(Bc).max()), 1e-300)
        if float(np.abs(CB).max()) <= 1e-9 * scale:
            return "position-velocity", dec
        dec["velocity_offset"] = "x[p:] = dp/dt - (C B) u"
        return "position-velocity: x = [p; dp/dt - CB u] with CB = decisions['basis']['CB'] (C = [I 0])", dec
    return ("derivative basis: x = [" + ", ".join(dec["labels"]) + "] minus input feed terms (C = [I 0] on "
            "the position states)"), dec
