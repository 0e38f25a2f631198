"""The identified model artifact: an immutable linear state-space model and model.json.

Convention: signals are arrays ``(n_samples, n_channels)``.  The model maps
input deviations ``u - u0`` [m] to output deviations ``y - y0`` [m]; the state
is in deviation coordinates.  The discrete model (zero-order hold at ``dt``)
is the one that simulates and predicts; the continuous one, when present, is
what certificates and the governor use.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sysid.errors import ModelFormatError
from sysid.identification.options import STRUCTURES as IDENTIFIED_STRUCTURES

STRUCTURES = (*IDENTIFIED_STRUCTURES, "given")
"""A model's ``structure``: as identified (:data:`sysid.identification.options.STRUCTURES`), or given by hand."""


@dataclass(frozen=True)
class Matrices:
    """State-space matrices ``(A, B, C, D)``; shapes (n, n), (n, m), (p, n), (p, m)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray

    def __post_init__(self):
        for name in "ABCD":
            object.__setattr__(self, name, np.array(getattr(self, name), dtype=float, ndmin=2))

    @property
    def shape(self) -> tuple[int, int, int]:
        """(n states, m inputs, p outputs)."""
        return self.A.shape[0], self.B.shape[1], self.C.shape[0]

    def as_dict(self) -> dict:
        return {k: getattr(self, k).tolist() for k in "ABCD"}


def _check_matrices(mats: Matrices, what: str, source: str) -> None:
    A, B, C, D = mats.A, mats.B, mats.C, mats.D
    n = A.shape[0]
    if A.shape != (n, n):
        raise ModelFormatError(source, f"{what}.A must be square, got shape {A.shape}")
    if B.shape[0] != n or C.shape[1] != n or D.shape != (C.shape[0], B.shape[1]):
        raise ModelFormatError(
            source,
            f"{what} matrices are inconsistent: A {A.shape}, B {B.shape}, C {C.shape}, D {D.shape} "
            "(expected (n,n), (n,m), (p,n), (p,m))",
        )
    for k in "ABCD":
        if not np.all(np.isfinite(getattr(mats, k))):
            raise ModelFormatError(source, f"{what}.{k} holds non-finite numbers")


@dataclass(frozen=True)
class StateSpaceModel:
    """An identified (or hand-written) linear model of the pre-stabilised drone.

    Attributes
    ----------
    dt : float or None, sample period [s]; None only for a continuous-only model
    discrete : Matrices or None, (Ad, Bd, Cd, Dd) at ``dt`` (zero-order hold)
    continuous : Matrices or None, (A, B, C, D)
    K : ndarray (n, p) or None, steady-state Kalman gain (innovation form) of the discrete model
    noise_cov : ndarray (p, p) or None, innovation covariance [m^2]
    order : int, state dimension n
    structure : str, 'full' | 'decoupled' | 'given'
    inputs, outputs : tuple of str, channel names
    u0 : ndarray (m,), input offset [m];  y0 : ndarray (p,), output offset [m]
    state_basis : str, what the state means (e.g. 'position-velocity')
    singular_values : ndarray (k,) or None, of the subspace step (decoupled model: the union of the
        axes' values, sorted; per axis in ``decisions['per_axis'][axis]['singular_values']``)
    decisions : dict, order selection, stability enforcement, constraints ...
    provenance : dict, datasets, split, parameters, version
    delay : dict or None, input delay per axis ``{axis: {"samples": d, "seconds": d dt}}``
        already included in the matrices as states (see :mod:`sysid.identification.delay`); None: no delay
    """

    dt: float | None
    discrete: Matrices | None
    continuous: Matrices | None
    K: np.ndarray | None = None
    noise_cov: np.ndarray | None = None
    order: int | None = None
    structure: str = "given"
    inputs: tuple[str, ...] = ("x", "y", "z")
    outputs: tuple[str, ...] = ("x", "y", "z")
    u0: np.ndarray | None = None
    y0: np.ndarray | None = None
    state_basis: str = "as given"
    singular_values: np.ndarray | None = None
    decisions: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)
    delay: dict | None = None

    def __post_init__(self):
        src = "model"
        mats = self.discrete if self.discrete is not None else self.continuous
        if mats is None:
            raise ModelFormatError(src, "a model needs discrete or continuous matrices")
        for what in ("discrete", "continuous"):
            m = getattr(self, what)
            if m is not None:
                _check_matrices(m, what, src)
        if self.discrete is not None and self.continuous is not None:
            if self.discrete.shape != self.continuous.shape:
                raise ModelFormatError(
                    src, f"discrete {self.discrete.shape} and continuous {self.continuous.shape} shapes differ"
                )
        if self.discrete is not None and (self.dt is None or not self.dt > 0):
            raise ModelFormatError(src, f"a discrete model needs a positive dt, got {self.dt!r}")
        n, m, p = mats.shape
        if self.order is None:
            object.__setattr__(self, "order", n)
        elif int(self.order) != n:
            raise ModelFormatError(src, f"order {self.order} does not match the {n} states of the matrices")
        object.__setattr__(self, "order", int(self.order))
        if self.structure not in STRUCTURES:
            raise ModelFormatError(src, f"structure must be one of {STRUCTURES}, got {self.structure!r}")
        object.__setattr__(self, "inputs", tuple(self.inputs))
        object.__setattr__(self, "outputs", tuple(self.outputs))
        if len(self.inputs) != m or len(self.outputs) != p:
            raise ModelFormatError(
                src, f"{len(self.inputs)} input / {len(self.outputs)} output names for a {m}-input {p}-output model"
            )
        u0 = np.zeros(m) if self.u0 is None else np.asarray(self.u0, float).reshape(-1)
        y0 = np.zeros(p) if self.y0 is None else np.asarray(self.y0, float).reshape(-1)
        if u0.shape != (m,) or y0.shape != (p,):
            raise ModelFormatError(src, f"u0 must have shape ({m},) and y0 ({p},), got {u0.shape} and {y0.shape}")
        object.__setattr__(self, "u0", u0)
        object.__setattr__(self, "y0", y0)
        if self.K is not None:
            K = np.asarray(self.K, float).reshape(n, p) if np.size(self.K) == n * p else None
            if K is None:
                raise ModelFormatError(src, f"K must have shape ({n}, {p}), got {np.shape(self.K)}")
            object.__setattr__(self, "K", K)
        if self.noise_cov is not None:
            R = np.asarray(self.noise_cov, float)
            if R.shape != (p, p):
                raise ModelFormatError(src, f"noise_cov must have shape ({p}, {p}), got {R.shape}")
            object.__setattr__(self, "noise_cov", R)
        if self.singular_values is not None:
            object.__setattr__(self, "singular_values", np.asarray(self.singular_values, float).reshape(-1))

    # -- basic properties ----------------------------------------------------------
    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def n_outputs(self) -> int:
        return len(self.outputs)

    def input_kinds(self) -> tuple[str, ...] | None:
        """The reference channels the inputs are, as ``--inputs`` names (keys of
        :data:`sysid.data.dataset.INPUT_CHANNELS`), e.g. ``('position', 'velocity')``.

        Input names ``x, y, z`` (models written before inputs were named, and
        hand-written models without ``inputs``) mean the position reference.
        None when the names are not reference channels.
        """
        from sysid.data.dataset import INPUT_CHANNELS

        names = tuple(self.inputs)
        if names == ("x", "y", "z"):
            return ("position",)
        by_cols = {cols: kind for kind, cols in INPUT_CHANNELS.items()}
        kinds = []
        for k in range(0, len(names), 3):
            kind = by_cols.get(names[k : k + 3])
            if kind is None or kind in kinds:
                return None
            kinds.append(kind)
        return tuple(kinds) if kinds else None

    def position_columns(self) -> list[int]:
        """Indices of the position-reference inputs (x, y, z order); raises ModelFormatError if there are none."""
        from sysid.data.dataset import INPUT_CHANNELS

        names = tuple(self.inputs)
        if names == ("x", "y", "z"):
            return [0, 1, 2]
        try:
            return [names.index(c) for c in INPUT_CHANNELS["position"]]
        except ValueError:
            raise ModelFormatError(
                "model", f"inputs {list(names)} hold no position reference {list(INPUT_CHANNELS['position'])}"
            ) from None

    def reference_columns(self) -> list[int] | None:
        """The position-reference inputs of a 3-output model (a hand-written model of 3 unnamed
        inputs: all three), else None: what validation compares with "position = reference"."""
        if self.n_outputs != 3:
            return None
        try:
            return self.position_columns()
        except ModelFormatError:
            return [0, 1, 2] if self.n_inputs == 3 else None

    def position_model(self) -> "StateSpaceModel":
        """The model seen by a reference governor that sends zero feed-forward.

        Only the position-reference columns of ``B`` and ``D`` are kept (the
        other reference channels are held at zero): same states, same ``A``,
        ``C``, offsets and delay states.  A position-only model is returned as is.
        """
        import dataclasses

        from sysid.data.dataset import INPUT_CHANNELS

        cols = self.position_columns()
        if cols == list(range(self.n_inputs)):
            return self

        def cut(mats):
            return None if mats is None else Matrices(mats.A, mats.B[:, cols], mats.C, mats.D[:, cols])

        return dataclasses.replace(
            self, discrete=cut(self.discrete), continuous=cut(self.continuous),
            inputs=INPUT_CHANNELS["position"], u0=self.u0[cols],
        )

    def _discrete(self) -> Matrices:
        if self.discrete is None:
            raise ModelFormatError("model", "continuous-only model without dt: give dt to simulate or predict")
        return self.discrete

    def _check_signal(self, a, width: int, name: str) -> np.ndarray:
        a = np.asarray(a, float)
        if a.ndim == 1 and width == 1:
            a = a[:, None]
        if a.ndim != 2 or a.shape[1] != width:
            raise ValueError(f"{name} must have shape (n_samples, {width}), got {a.shape}")
        return a

    # -- simulation ----------------------------------------------------------------
    def simulate(self, u, x0=None) -> np.ndarray:
        """Simulate the discrete model.

        Parameters
        ----------
        u : ndarray (n_samples, m), input (reference) [m]
        x0 : ndarray (n,), initial state (deviation coordinates); zero if None

        Returns
        -------
        y : ndarray (n_samples, p), simulated output [m], offsets applied
        """
        from sysid.identification.bdx0 import simulate_segment

        d = self._discrete()
        u = self._check_signal(u, self.n_inputs, "u")
        x0 = np.zeros(self.order) if x0 is None else np.asarray(x0, float).reshape(self.order)
        return simulate_segment(d.A, d.B, d.C, d.D, self.y0, u - self.u0, x0)

    def estimate_x0(self, u, y) -> np.ndarray:
        """Initial state that best explains a segment (least squares on all samples).

        Parameters
        ----------
        u : ndarray (n_samples, m) [m];  y : ndarray (n_samples, p) [m]

        Returns
        -------
        x0 : ndarray (n,)
        """
        from sysid.identification.bdx0 import estimate_x0_segment

        d = self._discrete()
        u = self._check_signal(u, self.n_inputs, "u")
        y = self._check_signal(y, self.n_outputs, "y")
        if u.shape[0] != y.shape[0]:
            raise ValueError(f"u and y have different lengths: {u.shape[0]} and {y.shape[0]}")
        return estimate_x0_segment(d.A, d.B, d.C, d.D, self.y0, u - self.u0, y)

    def predict(self, u, y=None, k: int = 1, x0=None, *, horizon: int | None = None,
                start: str | None = None) -> np.ndarray:
        """k-step-ahead prediction with the steady-state Kalman predictor, or from the measured state.

        ``predict(u, y, k)``: ``y_hat[t]`` uses outputs up to ``t - k`` and inputs up to ``t``.
        Without a Kalman gain (``K is None``) this is plain simulation.

        ``predict(dataset, horizon=H, start="measured")``: at every sample the model starts from
        the measured position and velocity (the dataset's estimate) and rolls ``H`` samples ahead
        on the recorded references (:mod:`sysid.identification.prediction`); returns the predicted
        positions on the dataset's grid (NaN where no prediction starts inside a segment).

        Parameters
        ----------
        u : ndarray (n_samples, m) [m] (or a Dataset with ``start="measured"``);  y : ndarray (n_samples, p) [m]
        k : int >= 1, prediction horizon [samples]
        x0 : ndarray (n,), initial predictor state; zero if None
        horizon : int >= 1 [samples], with ``start="measured"``
        start : None (the Kalman predictor) or ``"measured"``

        Returns
        -------
        y_hat : ndarray (n_samples, p) [m]
        """
        if start is not None:
            if start != "measured":
                raise ValueError(f"start must be 'measured' (or None for the Kalman predictor), got {start!r}")
            return self._predict_measured(u, k if horizon is None else horizon)
        if y is None:
            raise ValueError("predict(u, y, k) needs the outputs y (or give start='measured' and a dataset)")
        if int(k) < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        k = int(k)
        d = self._discrete()
        u = self._check_signal(u, self.n_inputs, "u")
        y = self._check_signal(y, self.n_outputs, "y")
        if u.shape[0] != y.shape[0]:
            raise ValueError(f"u and y have different lengths: {u.shape[0]} and {y.shape[0]}")
        n = self.order
        x0 = np.zeros(n) if x0 is None else np.asarray(x0, float).reshape(n)
        du, dy = u - self.u0, y - self.y0
        K = np.zeros((n, self.n_outputs)) if self.K is None else self.K
        A, B, C, D = d.A, d.B, d.C, d.D
        # the predictor x[t+1] = (A - K C) x[t] + (B - K D) du[t] + K dy[t], run by the modal filters of
        # bdx0.simulate_segment (a state loop only for an ill-conditioned eigenbasis)
        from sysid.identification.bdx0 import simulate_segment

        Ak, Bk, w = A - K @ C, np.hstack([B - K @ D, K]), np.hstack([du, dy])
        if k == 1:
            return simulate_segment(Ak, Bk, C, np.hstack([D, np.zeros((C.shape[0], dy.shape[1]))]), self.y0, w, x0)
        X = simulate_segment(Ak, Bk, np.eye(n), np.zeros((n, w.shape[1])), np.zeros(n), w, x0)
        Bu = du @ B.T
        for _ in range(k - 1):
            Z = np.empty_like(X)
            Z[0] = x0
            Z[1:] = X[:-1] @ A.T + Bu[:-1]
            X = Z
        return X @ C.T + du @ D.T + self.y0

    def _predict_measured(self, dataset, horizon) -> np.ndarray:
        from sysid.identification.prediction import predict_from_measured

        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValueError(f"horizon must be a positive number of samples, got {horizon!r}")
        u = dataset.inputs(self.input_kinds() or ("position",))
        out = np.full((dataset.position.shape[0], self.n_outputs), np.nan)
        for s in dataset.segments:
            sl = slice(s.start, s.stop)
            out[sl] = predict_from_measured(self, u[sl], dataset.position[sl], dataset.velocity[sl], int(horizon),
                                            dataset.measured[sl])
        return out

    # -- steady state ----------------------------------------------------------------
    def dc_gain(self) -> np.ndarray:
        """Steady-state gain (p, m) from input to output [m/m]."""
        if self.continuous is not None:
            c = self.continuous
            return c.D - c.C @ np.linalg.solve(c.A, c.B)
        d = self.discrete
        return d.D + d.C @ np.linalg.solve(np.eye(self.order) - d.A, d.B)

    def equilibrium_map(self) -> tuple[np.ndarray, np.ndarray]:
        """Equilibrium state of a constant reference: ``x_bar(v) = E v + e0``.

        The state is shifted to absolute coordinates by ``C^+ y0`` so that
        ``C x_bar(v) + D v = dc_gain() (v - u0) + y0``; with ``C = [I 0]`` the
        position block of ``x_bar`` is the absolute position.

        Returns
        -------
        E : ndarray (n, m);  e0 : ndarray (n,)
        """
        if self.continuous is not None:
            c = self.continuous
            E = -np.linalg.solve(c.A, c.B)
        else:
            c = self.discrete
            E = np.linalg.solve(np.eye(self.order) - c.A, c.B)
        e0 = np.linalg.pinv(c.C) @ self.y0 - E @ self.u0
        return E, e0

    def eigenvalues(self, kind: str = "continuous") -> np.ndarray:
        """Eigenvalues of the continuous [1/s] or discrete state matrix."""
        mats = self.continuous if kind == "continuous" else self.discrete
        if mats is None:
            raise ModelFormatError("model", f"model has no {kind} matrices")
        return np.linalg.eigvals(mats.A)

    def to_control(self, kind: str = "discrete"):
        """The model as a :class:`control.StateSpace` (deviation coordinates)."""
        import control

        if kind not in ("discrete", "continuous"):
            raise ValueError(f"kind must be 'discrete' or 'continuous', got {kind!r}")
        mats = self.discrete if kind == "discrete" else self.continuous
        if mats is None:
            raise ModelFormatError("model", f"model has no {kind} matrices")
        names = dict(inputs=list(self.inputs), outputs=list(self.outputs))
        if kind == "discrete":
            return control.ss(mats.A, mats.B, mats.C, mats.D, self.dt, **names)
        return control.ss(mats.A, mats.B, mats.C, mats.D, **names)

    # -- persistence -------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The model.json content (plain JSON types)."""
        return {
            "format": "sysid-model",
            "dt": self.dt,
            "discrete": None if self.discrete is None else self.discrete.as_dict(),
            "continuous": None if self.continuous is None else self.continuous.as_dict(),
            "order": self.order,
            "structure": self.structure,
            "inputs": list(self.inputs),
            "outputs": list(self.outputs),
            "K": None if self.K is None else self.K.tolist(),
            "noise_cov": None if self.noise_cov is None else self.noise_cov.tolist(),
            "u0": self.u0.tolist(),
            "y0": self.y0.tolist(),
            "state_basis": self.state_basis,
            "singular_values": None if self.singular_values is None else self.singular_values.tolist(),
            "delay": None if self.delay is None else _jsonable(self.delay),
            "decisions": _jsonable(self.decisions),
            "provenance": _jsonable(self.provenance),
        }

    def save(self, path) -> Path:
        """Write model.json atomically (``path`` is the file, or a directory to hold it)."""
        from sysid.atomic import write_json

        path = Path(path)
        if path.is_dir():
            path = path / "model.json"
        return write_json(path, self.to_dict(), indent=2, allow_nan=False)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    return obj


def _matrix(value, name: str, source: str) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ModelFormatError(source, f"{name} is not a numeric matrix (nested lists of numbers)") from None
    if a.ndim == 1 and a.size == 0:
        a = a.reshape(0, 0)
    if a.ndim != 2:
        raise ModelFormatError(source, f"{name} must be a matrix (nested lists), got {a.ndim} dimension(s)")
    if not np.all(np.isfinite(a)):
        raise ModelFormatError(source, f"{name} holds non-finite numbers")
    return a


def _matrices(block, name: str, source: str, n_out_default: int | None = None) -> Matrices:
    if not isinstance(block, dict):
        raise ModelFormatError(source, f"{name} must be an object with A, B, C, D")
    missing = [k for k in "AB" if k not in block]
    if missing:
        raise ModelFormatError(source, f"{name} lacks {', '.join(missing)}")
    A = _matrix(block["A"], f"{name}.A", source)
    B = _matrix(block["B"], f"{name}.B", source)
    if "C" in block:
        C = _matrix(block["C"], f"{name}.C", source)
    else:
        raise ModelFormatError(source, f"{name} lacks C")
    D = _matrix(block["D"], f"{name}.D", source) if "D" in block else np.zeros((C.shape[0], B.shape[1]))
    mats = Matrices(A, B, C, D)
    _check_matrices(mats, name, source)
    return mats


BLOCK_RTOL = 1e-6
"""Relative disagreement allowed between the discrete block and the ZOH of the
continuous one (the d2c round trip of N4SID is good to about 1e-10)."""


def _check_blocks_agree(src: str, cont: "Matrices", disc: "Matrices", dt: float) -> None:
    """Refuse a model.json whose continuous and discrete blocks describe different systems.

    Validation scores the discrete block and synthesis certifies the continuous one,
    so they must be one system.  (Models with input-delay states are exempt: their
    continuous delay is a lag chain, not the ZOH of the discrete shift register.)
    """
    from sysid.identification.realization import c2d_zoh

    if cont.A.shape != disc.A.shape or cont.B.shape != disc.B.shape:
        raise ModelFormatError(src, f"continuous {cont.shape} and discrete {disc.shape} shapes differ")
    Ad, Bd = c2d_zoh(cont.A, cont.B, dt)
    for name, want, got in (("A", Ad, disc.A), ("B", Bd, disc.B), ("C", cont.C, disc.C), ("D", cont.D, disc.D)):
        err = float(np.max(np.abs(got - want)) / max(1.0, float(np.max(np.abs(want)))))
        if not err <= BLOCK_RTOL:
            raise ModelFormatError(src, f"discrete {name} is not the zero-order hold of the continuous model at "
                                        f"dt = {dt:g} s (relative error {err:.2g}); give one block only "
                                        f"(the other is derived)")


def load_model(path) -> StateSpaceModel:
    """Read a model.json (written by :meth:`StateSpaceModel.save` or by hand).

    A hand-written file may hold only ``continuous`` (and optionally ``dt``,
    then the discrete model is obtained by zero-order hold).

    Raises
    ------
    ModelFormatError
        Naming the file and the problem.
    """
    from sysid.identification.realization import c2d_zoh

    path = Path(path)
    if path.is_dir():
        path = path / "model.json"
    src = str(path)
    from sysid.jsonio import read_json

    raw = read_json(path, ModelFormatError, "model.json")
    if not isinstance(raw, dict):
        raise ModelFormatError(src, "top level must be a JSON object")
    dt = raw.get("dt")
    if dt is not None:
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt <= 0:
            raise ModelFormatError(src, f"dt must be a positive number of seconds, got {dt!r}")
        dt = float(dt)
    cont = raw.get("continuous")
    disc = raw.get("discrete")
    if cont is None and disc is None:
        raise ModelFormatError(src, "needs `continuous` or `discrete` matrices {A, B, C, D}")
    cont = None if cont is None else _matrices(cont, "continuous", src)
    disc = None if disc is None else _matrices(disc, "discrete", src)
    if disc is not None and dt is None:
        raise ModelFormatError(src, "`discrete` matrices need `dt`")
    if disc is None and cont is not None and dt is not None:
        Ad, Bd = c2d_zoh(cont.A, cont.B, dt)
        disc = Matrices(Ad, Bd, cont.C, cont.D)
    elif disc is not None and cont is not None and not raw.get("delay"):
        _check_blocks_agree(src, cont, disc, dt)
    mats = disc if disc is not None else cont
    n, m, p = mats.shape
    kwargs = {}
    for key in ("K", "noise_cov"):
        if raw.get(key) is not None:
            kwargs[key] = _matrix(raw[key], key, src)
    for key in ("u0", "y0", "singular_values"):
        if raw.get(key) is not None:
            try:
                kwargs[key] = np.array(raw[key], dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise ModelFormatError(src, f"{key} must be a list of numbers") from None
    for key in ("decisions", "provenance", "delay"):
        if raw.get(key) is not None:
            if not isinstance(raw[key], dict):
                raise ModelFormatError(src, f"{key} must be an object")
            kwargs[key] = raw[key]
    inputs = tuple(raw.get("inputs", ("x", "y", "z")[:m] if m <= 3 else [f"u{i}" for i in range(m)]))
    outputs = tuple(raw.get("outputs", ("x", "y", "z")[:p] if p <= 3 else [f"y{i}" for i in range(p)]))
    try:
        return StateSpaceModel(
            dt=dt,
            discrete=disc,
            continuous=cont,
            order=raw.get("order"),
            structure=raw.get("structure", "given"),
            inputs=inputs,
            outputs=outputs,
            state_basis=str(raw.get("state_basis", "as given")),
            **kwargs,
        )
    except ModelFormatError as exc:
        raise ModelFormatError(src, exc.marked) from None
    except (TypeError, ValueError) as exc:
        raise ModelFormatError(src, str(exc)) from None
