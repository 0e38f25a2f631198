"""The Explicit Reference Governor runtime: ``v_dot = Delta(x, v) rho(p_des, v)``.

Dynamic safety margin (eq. 7, clamped):
``Delta = kappa * max(min_i (Gamma_i(v) - V_i(x, v)), 0)`` (see :mod:`erg.margins`);
navigation field ``rho`` (eqs. 13-17, corrected; see :mod:`erg.navigation`).

Safety guarantee of the discrete update
---------------------------------------
Each :meth:`Governor.step` proposes the Euler step ``v + h rho`` with
``h = dt * Delta`` (capped so the attraction never overshoots ``p_des``), checks
``Gamma_i(v_new) - V_i(x, v_new) > 0`` for every constraint ``i`` at the current
state, and halves ``h`` until it holds (at most ``max_bisections`` times); if no
trial passes it keeps ``v``.  Hence, for ANY ``dt``:

    if min_i(Gamma_i(v) - V_i(x, v)) > 0 before the step, the same holds for the
    returned ``v`` and the same ``x``.

The test is strict, and ``Gamma_i`` is signed (``<= 0`` when the equilibrium of
``v`` is on or outside constraint ``i``, :mod:`erg.margins`): a margin that is
not strictly positive never counts as satisfied, so a state resting exactly at
an inadmissible equilibrium (``Gamma = V = 0``) is held, never ``ok``.

The trial margins are the same equations evaluated along the step direction:
``x_bar(v + t rho) = x_bar(v) + t E rho`` and, for ``Gamma``, the affine image
``Margins.affine(v + t rho) = affine(v) + t H rho``, so one trial costs a
Lyapunov product and a pass over the constraints; the values differ from
evaluating ``Gamma_i(v_new)`` and ``V_i(x, v_new)`` from scratch only by rounding
(~1e-15 relative; ``tests/erg/test_governor_reference.py``), and the margins
reported in :attr:`Governor.diagnostics` are exactly the ones that were checked.
With ``Delta = 0`` (or a negative margin) no trial is evaluated.

On the linear model with ``v`` held between steps, ``V_i(x(t), v)`` is
non-increasing (``A^T P_i + P_i A <= 0``), so the state stays in the level set
``{V_i <= Gamma_i(v)}``, which lies inside constraint ``i``; by induction no
constraint is ever violated.  With a real plant the guarantee holds up to model
and estimation error; a step whose margin is already negative freezes ``v``.

Model state: ``x_model = S (x - offset)`` for a model on ``[p; p_dot]``.  A model in
another basis (``S = pinv([C; C A])``) sees the measured velocity as
``p_dot = C A x + C B v``, so its map subtracts the direct term of the reference in
force: ``x_model = S (x - offset - [0; C B v])`` (without it the state at rest is not
the equilibrium, ``V > 0`` there, and a model with ``C B != 0`` can hold at rest for
ever).  A model with more states (``S`` of rank 6 < n) has coordinates the
measurement does not determine; they are predicted by the model (see
:meth:`Governor._setup_observer`).

Robustness: a non-finite, implausibly large (>= 1e6) or ill-shaped ``x`` or
``p_des``, or ``dt`` not finite and positive, holds the last ``v`` (status
``"invalid-input"``); a margin not above zero (state outside a certified set,
or an equilibrium not strictly admissible) freezes ``v`` with ``Delta = 0`` (status ``"held"``, or ``"violation"`` when the
measured position itself is outside the geofence, e.g. an initial state
violating a constraint); a non-finite margin or an internal exception holds
``v`` (status ``"error"``).  Nothing raises inside :meth:`step` unless
``raise_on_error=True`` (then invalid input, violations and errors raise
:class:`GovernorError`).

Geofences that change in flight (:meth:`Governor.update_geofence`, moving
obstacles, bundles with cells) are :mod:`erg.updates`: a constraint comes in
force only when the current state satisfies it, so the guarantee above carries
over to every switch (``docs/governor.md``).  A governor that uses none of it
runs exactly the step above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from operator import sub as _sub

import numpy as np

from .delay import DelayPredictor
from .margins import Margins
from .navigation import NavigationField
from .updates import MOVING_DT_MAX, DynamicGeofence

_MAX_ABS = 1e6
"""Magnitude of a component of x [m, m/s] or p_des [m] beyond which the input is rejected."""

STATUSES = ("ok", "held", "violation", "invalid-input", "uninitialised", "error")

SUBSTEPS_MAX = 64
"""Most sub-steps of one :meth:`Governor.step` (see "Long steps" in the class docstring); the time
they do not cover is dropped: the reference lags, and every sub-step is checked."""

_QUIET = np.errstate(all="ignore")
"""The floating-point error state of every step and update, as a decorator (a non-finite value is a
status, not a raise: the caller's ``np.errstate(all="raise")`` must not reach the loop)."""


def _min(values: list) -> float:
    """``min`` of a list of floats as numpy's ``min`` gives it: NaN if any is NaN, inf if empty."""
    if not values:
        return math.inf
    g = min(values)
    total = sum(values)
    if total != total and any(a != a for a in values):
        return math.nan
    return g


class GovernorError(RuntimeError):
    """Raised by :meth:`Governor.step` (only with ``raise_on_error=True``) on bad input or a violation."""


@dataclass(frozen=True)
class Diagnostics:
    """What the last :meth:`Governor.step` saw and did (read-only).

    Attributes
    ----------
    status : str, ``"ok"``; ``"held"`` (margin below zero: state outside a certified
        level set, position still inside the geofence; v frozen); ``"violation"``
        (the measured position is outside the geofence; v frozen);
        ``"invalid-input"`` (v held); ``"uninitialised"`` (no v yet); ``"error"``
        (a non-finite margin or an internal exception; v held)
    reason : str, human-readable explanation ("" when ``ok``)
    v : ndarray (3,), the returned reference [m]
    delta : float, dynamic safety margin used for the step (>= 0)
    step_fraction : float, accepted fraction of the proposed Euler step (1 = full, 0 = held)
    names : tuple of str, constraint names (walls, then cylinders)
    gamma : ndarray (m,), Gamma_i at the returned v
    V : ndarray (m,), V_i(x, v) at the returned v
    margin : ndarray (m,), ``gamma - V``
    distance : ndarray (m,), signed distance of the measured position to each constraint [m]
    active : str or None, the constraint of smallest margin
    rho, attraction, repulsion, circulation : ndarray (3,), the navigation field and its parts
    x_model : ndarray (n,), the model state used (measured part plus predicted unmeasured part)
    update : str, status of the last :meth:`Governor.update_geofence`: ``""`` (none yet),
        ``"ok"`` (in force), ``"pending"`` (retreating until the state satisfies it) or ``"refused"``
    update_reason : str, its explanation (``"ok"``, or why it is pending or refused)
    pending : tuple of str, constraints waiting to come into force (update or next cell)
    cell : str or None, the cell in force (bundles with cells)
    evading : str or None, the moving cylinder the step evaded (pacing rule of :mod:`erg.updates`)
    """

    status: str
    reason: str
    v: np.ndarray
    delta: float
    step_fraction: float
    names: tuple
    gamma: np.ndarray
    V: np.ndarray
    margin: np.ndarray
    distance: np.ndarray
    active: str | None
    rho: np.ndarray
    attraction: np.ndarray
    repulsion: np.ndarray
    circulation: np.ndarray
    x_model: np.ndarray
    update: str = ""
    update_reason: str = ""
    pending: tuple = ()
    cell: str | None = None
    evading: str | None = None


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


_REAL_SCALARS = frozenset({float, int, np.float64, np.float32, np.float16, np.int64, np.int32, np.int16, np.int8,
                           np.uint64, np.uint32, np.uint16, np.uint8})
"""Types ``dt`` may have: real numbers, not a bool, a string, an array or a complex."""


def _not_real(value, name: str) -> str:
    """Why ``value`` is not an array of real numbers ('' when it is)."""
    kind = np.asarray(value).dtype.kind
    if kind in "fiu":
        return ""
    what = {"c": "complex", "b": "boolean", "U": "text", "S": "bytes", "O": "non-numeric"}.get(kind, kind)
    return f"{name} must hold real numbers, got {what} values"


class Governor:
    """Explicit Reference Governor for the geofence of a bundle.

    Parameters
    ----------
    bundle : erg.bundle.Bundle
    raise_on_error : bool, raise :class:`GovernorError` from :meth:`step` on bad
        input or a violation instead of holding ``v``
    circulation : float, gain of the tangential term around cylinders (0 = off)
    max_bisections : int, halvings of a step that fails the safety check before ``v`` is held

    Long steps: one Euler increment ``h = dt Delta`` is at most ``h_max = (zeta - delta) / 2``
    (half the width of the repulsion ramp, where the field's Euler map stops being monotone).
    A step whose ``dt Delta`` exceeds it is integrated in sub-steps of ``h_max``, each of
    ``h_max / Delta`` seconds with ``Delta`` recomputed at the new ``v`` and checked at the same
    measured state as a whole step (so the guarantee holds after each), until ``dt`` is used
    up or ``SUBSTEPS_MAX`` sub-steps are done.  At the usual frame rates ``dt Delta <= h_max``
    and a step is one Euler step, as before.  Without the bound, a long step (a lost frame,
    a stalled loop) oscillates around the field's rest point, and the C runtime and this one
    then amplify their different last bits into different references; ``erg.c`` takes the
    same path.

    Input delay (a bundle of schema 2, ``bundle.input_delay``): the ERG runs on the plant state
    predicted over the delay from the references already sent (:mod:`erg.delay`), and ``step``
    returns what flight code sends: each reference channel late by the largest delay less its
    own, so all reach the plant after the same delay.  :attr:`v` is the governor's reference.

    Examples
    --------
    >>> gov = Governor(bundle)                      # doctest: +SKIP
    >>> v = gov.step(np.r_[p, p_dot], p_des, 1/120)  # doctest: +SKIP
    """

    def __init__(self, bundle, *, raise_on_error: bool = False, circulation: float = 0.0,
                 max_bisections: int = 12):
        self.bundle = bundle
        self.raise_on_error = bool(raise_on_error)
        self.max_bisections = int(max_bisections)
        self.kappa = float(bundle.kappa)
        self.eta = float(bundle.eta)
        self.margins = Margins.from_bundle(bundle)
        self.field = NavigationField.from_bundle(bundle, circulation=circulation)
        self.S = np.asarray(bundle.S, dtype=float)
        self.offset = np.asarray(bundle.offset, dtype=float).reshape(6)
        self._identity_map = (self.S.shape == (6, 6) and np.array_equal(self.S, np.eye(6))
                              and not self.offset.any())
        self._has_offset = bool(self.offset.any())
        # p_dot = C A x + C B v: a model whose S inverts [C; C A] (not the position-velocity basis)
        # maps the measured velocity less C B v, v the reference in force (see "Model state")
        C = np.asarray(bundle.C, dtype=float)
        CB = C @ np.asarray(bundle.B, dtype=float)
        CAS = C @ np.asarray(bundle.A, dtype=float) @ self.S
        reads_CA = bool(np.allclose(CAS, np.hstack([np.zeros((3, 3)), np.eye(3)]), rtol=0.0, atol=1e-8))
        # (every loadable bundle with S != I has C A S = [0 I]: erg.bundle and erg_init check it)
        self._CB = CB if (not self._identity_map and reads_CA and CB.any()) else None
        self._h_max = 0.5 * (float(bundle.zeta) - float(bundle.delta))
        delay = getattr(bundle, "input_delay", None)
        # an input delay: the ERG runs on the plant state predicted over it (erg.delay)
        self._delay = (None if delay is None or not np.any(np.asarray(delay, dtype=float) > 0.0)
                       else DelayPredictor(bundle.A, bundle.E, bundle.e0, delay))
        self._sent = None  # what the last step returned (a delayed bundle sends some channels late)
        self._setup_observer(bundle)
        self._setup_kernel()
        G = self.margins.G
        self._G_inv = np.linalg.inv(G) if abs(np.linalg.det(G)) > 1e-9 else None
        self._v = None
        self._gamma_v = None
        nan_m = np.full(self.margins.n_constraints, np.nan)
        self._last = ("uninitialised", "no step yet", np.full(3, np.nan), 0.0, 0.0,
                      nan_m, nan_m, nan_m, None, *(np.zeros(3) for _ in range(4)),
                      np.full(self.S.shape[0], np.nan))
        self._diag = None
        self._diag_margins = None  # set by erg.updates while the last step's arrays belong to replaced constraints
        self._dynamic = None  # erg.updates.DynamicGeofence, created on the first update (or with cells)
        self._moving = None  # (pace, [(ox, oy, R, band, name)], tube) while moving cylinders are in force
        self._evading = None  # name of the moving cylinder the last step evaded
        if getattr(bundle, "cells", ()):
            self._dynamic = DynamicGeofence(self)

    @property
    def v(self) -> np.ndarray | None:
        """The current applied reference (3,) [m], or None before the first step/reset."""
        return None if self._v is None else self._v.copy()

    # The last step's status, delta, active constraint, cell and update, as :attr:`diagnostics`
    # holds them, read without building it (a loop that logs them at every frame: building the
    # diagnostics cost more than half a step).

    @property
    def status(self) -> str:
        """:attr:`Diagnostics.status` of the last step."""
        return self._last[0]

    @property
    def delta(self) -> float:
        """:attr:`Diagnostics.delta` of the last step."""
        return float(self._last[3])

    @property
    def active(self) -> str | None:
        """:attr:`Diagnostics.active` of the last step: the constraint of smallest margin."""
        margin = self._last[7]
        names = self._last_margins.names
        if not len(margin) or not all(map(math.isfinite, margin)):
            return None
        return names[min(range(len(margin)), key=margin.__getitem__)]

    @property
    def cell(self) -> str | None:
        """:attr:`Diagnostics.cell`: the cell in force (None without cells)."""
        return None if self._dynamic is None else self._dynamic.cell_name

    @property
    def update(self) -> str:
        """:attr:`Diagnostics.update`: the status of the last geofence update ("" before any)."""
        return "" if self._dynamic is None else self._dynamic.status

    @property
    def _last_margins(self) -> Margins:
        """The constraints the last step's arrays belong to (those replaced by an update since, if any)."""
        return self.margins if self._diag_margins is None else self._diag_margins

    @property
    def diagnostics(self) -> Diagnostics:
        """Diagnostics of the last :meth:`step` (built on first access)."""
        if self._diag is None:
            (status, reason, v, delta, fraction, gamma, V, margin, x,
             rho, rho_a, rep, circ, xm) = self._last
            mg = self._last_margins
            m = mg.n_constraints
            dist = mg.distance(x[:3]) if x is not None else np.full(m, np.nan)
            # every array is a read-only view of one buffer (loops that read the diagnostics at every
            # step paid more for ten small frozen copies than for the step itself)
            # (filled from one list: a slice assignment per part cost more than the list's conversion)
            flat, bounds = [], [0]
            for a in (v, gamma, V, margin, dist, rho, rho_a, rep, xm):
                flat += a.tolist() if isinstance(a, np.ndarray) else a
                bounds.append(len(flat))
            buf = np.array(flat, dtype=float)
            buf.flags.writeable = False  # the views below inherit it
            fv, fgamma, fV, fmargin, fdist, frho, frho_a, frep, fxm = (
                buf[i:j] for i, j in zip(bounds, bounds[1:]))
            fcirc = _frozen(circ)  # None (no circulation term on the scalar path): as np.array(None, float)
            dyn = self._dynamic
            extra = {} if dyn is None else {"update": dyn.status, "update_reason": dyn.reason,
                                             "pending": dyn.pending_names, "cell": dyn.cell_name,
                                             "evading": self._evading}
            self._diag = Diagnostics(
                status, reason, fv, float(delta), float(fraction), mg.names,
                fgamma, fV, fmargin, fdist, self.active, frho, frho_a, frep, fcirc, fxm, **extra,
            )
        return self._diag

    def reset(self, v0=None) -> None:
        """Set the applied reference to ``v0`` (3,) [m]; None = start from the next measured state.

        With ``v0=None`` the first :meth:`step` takes the reference whose
        equilibrium position is the measured position (``p_bar(v0) = p``).
        """
        if v0 is None:
            self._v = None
        else:
            v0 = np.array(v0, dtype=float).reshape(3)
            if not np.all(np.isfinite(v0)):
                raise ValueError(f"Governor.reset: v0 must be 3 finite numbers [m], got {v0!r}")
            self._v = v0
        self._gamma_v = None
        self._z = None
        self._sent = None
        if self._delay is not None:
            self._delay.reset(self._v)

    @_QUIET
    def step(self, x, p_des, dt) -> np.ndarray:
        """Advance the applied reference by one control period.

        Parameters
        ----------
        x : array (6,), measured state ``[p (m); p_dot (m/s)]``
        p_des : array (3,), requested position [m]
        dt : float, time since the previous step [s], > 0

        Returns
        -------
        v : ndarray (3,), the applied reference [m] (a new array)
        """
        self._evading = None  # a per-step note: only a step that evades sets it
        try:
            bad = _not_real(x, "x") or _not_real(p_des, "p_des")
            if not bad and (type(dt) not in _REAL_SCALARS):
                bad = f"dt must be a real number [s], got {type(dt).__name__} {dt!r}"[:120]
            if not bad:
                x = np.array(x, dtype=float)
                p_des = np.array(p_des, dtype=float)
                # exactly (6,) and (3,): a (3, 2) column_stack([p, p_dot]) must not be read row-major
                if x.shape != (6,) or p_des.shape != (3,):
                    bad = f"ill-shaped input: x must have shape (6,) and p_des (3,), got {x.shape} and {p_des.shape}"
                dt = float(dt)
        except (TypeError, ValueError, OverflowError) as exc:
            bad = f"ill-shaped input: {exc}"[:160]
        if not bad:
            vals = x.tolist() + p_des.tolist()
            # every |component| < _MAX_ABS, and no NaN (a NaN makes the sum NaN)
            if (math.isfinite(dt) and dt > 0.0 and max(map(abs, vals)) < _MAX_ABS
                    and math.isfinite(sum(vals))):
                vals = None
        if not bad and vals is not None:
            if not math.isfinite(dt) or dt <= 0.0:
                bad = f"dt must be finite and > 0, got {dt!r}"
            elif not np.isfinite(x).all():
                bad = "measured state x is not finite"
            elif not np.isfinite(p_des).all():
                bad = "requested position p_des is not finite"
            else:
                bad = f"x or p_des implausibly large (a component >= {_MAX_ABS:.0e})"
        if bad:
            return self._hold("invalid-input", bad)

        try:
            if self._dynamic is not None:
                return self._dynamic.step(x, p_des, dt)
            return self._advance(x, p_des, dt)
        except GovernorError:
            raise
        except Exception as exc:  # noqa: BLE001 - the control loop must not die
            return self._hold("error", f"internal error {type(exc).__name__}: {exc}")

    @_QUIET
    def update_geofence(self, walls=(), cylinders=(), *, reaction_time: float = 0.0) -> str:
        """Replace the geofence in flight (walls and vertical cylinders), with no solver on board.

        Parameters
        ----------
        walls : sequence of ``(c (3,), d)`` or ``(c, d, name)`` (or :class:`erg.bundle.Wall`),
            admissible ``c . p + d >= 0``
        cylinders : sequence of ``(center (2,), radius)``, ``(center, radius, name)`` or
            ``(center, radius, name, max_speed)`` [m, m, -, m/s] (or :class:`erg.bundle.Cylinder`);
            a moving obstacle (``max_speed > 0``) is put in force with its radius grown by
            ``max_speed * reaction_time``
        reaction_time : float, longest time [s] until the next update of a moving obstacle is applied

        Returns
        -------
        str
            ``"ok"``: the new geofence is in force (the current state satisfies it, so the
            guarantee of :meth:`step` carries over).  ``"pending: ..."``: it does not yet;
            the old constraints stay in force and the reference retreats inside them until
            it does, then the update is applied (see ``diagnostics.update``).
            ``"refused: ..."``: a constraint outside the bundle's certified families (or
            malformed input); nothing changes.  The lists replace the whole current
            geofence (the bundle's included); cells, if any, stay.
        """
        try:
            if self._dynamic is None:
                self._dynamic = DynamicGeofence(self)
            return self._dynamic.update(walls, cylinders, reaction_time)
        except Exception as exc:  # noqa: BLE001 - flight code gets a status, never an exception
            return f"refused: internal error {type(exc).__name__}: {exc}"[:300]

    def _advance(self, x: np.ndarray, p_des: np.ndarray, dt: float) -> np.ndarray:
        """One validated step (see :meth:`step`)."""
        mg = self.margins
        v = self._v
        if v is None:
            p = x[:3]
            v = self._G_inv @ (p - mg.g0) if self._G_inv is not None else p.copy()
            self._gamma_v = None
        dl = self._delay
        acting = v  # the reference that acts on the plant now
        if dl is not None:
            if dl.started():
                dl.push(dt, v)  # v was in force since the last step
            else:
                dl.start(v)  # the first step: at rest under v before it
            acting = dl.acting()
        if self._identity_map:
            xm = x
        else:
            y = x - self.offset if self._has_offset else x
            if self._CB is not None:
                y = np.concatenate((y[:3], y[3:] - self._CB @ acting))
            xm = self.S @ y if self._U is None else self._model_state(y, acting, dt)
        if dl is not None:
            xm = dl.predict(xm)  # the plant state when the reference chosen now reaches it
        # per-constraint values as lists of floats (tiny arrays cost more in numpy overhead)
        gamma = self._gamma_v if self._gamma_v is not None else mg.gamma(v).tolist()
        n, nz = self._n, self._nz
        e = V = None
        remaining = dt  # of the step's time not yet integrated (sub-steps: see the class docstring)
        for _ in range(SUBSTEPS_MAX):
            # one product for everything affine in v: [E v + e0; Margins.affine(v); field terms]
            lin = self._Lv @ v + self._lv
            if e is None:
                e = xm - lin[:n]  # x_model - x_bar(v), x_bar(v) = E v + e0
                V = (self._Pf @ (e[:, None] * e).ravel()).tolist()
            # after the first sub-step, e, gamma and V are the accepted trial's: the margins are
            # exactly the ones it checked
            lin = lin.tolist()
            margin = list(map(_sub, gamma, V))
            g = _min(margin)
            rho, rho_a, rep, circ, dist = self.field.components_list(v.tolist(), p_des.tolist(), lin[nz:])
            status, reason = "ok", ""
            fraction = 0.0
            delta = 0.0
            if not g >= 0.0 and not g < 0.0:
                status, reason = "error", "non-finite margin (Gamma or V); v held"
            elif not g > 0.0:
                k = margin.index(g)
                dist = mg.distance(x[:3])
                outside = [mg.names[i] for i in np.flatnonzero(dist < 0.0)]
                if gamma[k] > 0.0:
                    reason = (f"state outside the certified set of '{mg.names[k]}' "
                              f"(Gamma - V = {margin[k]:.3g}); v frozen")
                else:
                    reason = (f"the equilibrium of v is not strictly inside '{mg.names[k]}' "
                              f"(Gamma = {gamma[k]:.3g}: no certified set); v frozen")
                if outside:
                    status = "violation"
                    reason += f"; measured position violates {', '.join(outside)}"
                else:
                    status = "held"
            else:
                delta = self.kappa * g
                h, dt_sub = remaining * delta, remaining
                if h > self._h_max and delta < math.inf:  # a sub-step: the increment bounded (as erg.c)
                    h, dt_sub = self._h_max, self._h_max / delta
                remaining -= dt_sub
                h = min(h, dist if dist > self.eta else self.eta)
                if self._moving is not None:
                    v, gamma, V, margin, fraction, rho, reason, e = self._paced_step(
                        v, rho, h, dt_sub, e, lin[n:nz], gamma, V, margin)
                    reason = self._pace_note(reason, dt)
                elif h > 0.0:
                    trial = self._bisect(e, rho, lin[n:nz], h)
                    if trial is not None:
                        t, fraction, e, gamma, V, margin = trial
                        v = v + t * rho
            if status != "ok" or not fraction > 0.0 or not remaining > 0.0:
                break  # held, nothing more accepted at this state, or the whole dt integrated
        self._v = v
        self._gamma_v = gamma
        if self._U is not None:
            self._v_prev = v if dl is None else acting  # the plant's input until the next step
        self._last = (status, reason, v, delta, fraction, gamma, V, margin, x, rho, rho_a, rep, circ, xm)
        self._diag = None
        out = v.copy() if dl is None else dl.output(v)
        self._sent = out
        if status in ("violation", "error") and self.raise_on_error:
            raise GovernorError(reason)
        return out.copy()

    def _paced_step(self, v, rho, h, dt, e, z_v, gamma, V, margin):
        """The step while moving cylinders are in force (the pacing rule of :mod:`erg.updates`).

        Every accepted step moves ``p_bar`` by at most ``pace * dt``.  If ``p_bar`` is closer than
        ``band = tube + s tau`` to a moving disk, the step is an evasion: ``p_bar`` moves straight
        away from the closest one by ``pace * dt``; otherwise the field's step, accepted only if
        ``p_bar`` stays ``band`` clear of every moving disk.  Either is checked against the static
        margins and halved like :meth:`step`.  Returns ``(v, gamma, V, margin, fraction, rho, reason, e)``
        (``e = x_model - x_bar(v)`` at the returned ``v``).
        """
        pace, obs, _ = self._moving
        mg = self.margins
        G, g0 = mg.G, mg.g0
        pb = G @ v + g0
        worst, k = math.inf, -1
        for i, (ox, oy, R, band, _name) in enumerate(obs):
            d = math.hypot(pb[0] - ox, pb[1] - oy) - R - band
            if d < worst:
                worst, k = d, i
        self._evading = None
        reason = ""
        if worst < 0.0:
            ox, oy, _, _, name = obs[k]
            wx, wy = pb[0] - ox, pb[1] - oy
            nrm = math.hypot(wx, wy)
            away = np.array([wx / nrm, wy / nrm, 0.0]) if nrm > 0.0 else np.array([1.0, 0.0, 0.0])
            rho = self._G_inv @ away if self._G_inv is not None else away
            h = pace * dt
            clear = ()
            self._evading = name
            reason = f"evading moving cylinder '{name}'"
        else:
            speed = float(np.linalg.norm(G @ rho))
            if speed > 0.0:
                h = min(h, pace * dt / speed)
            clear = obs
        fraction = 0.0
        if not h > 0.0:
            return v, gamma, V, margin, fraction, rho, reason, e
        accept = None
        if clear:  # the field's step: p_bar must stay band clear of every moving disk
            step_p = G @ rho

            def accept(t):
                px, py = pb[0] + t * step_p[0], pb[1] + t * step_p[1]
                return all(math.hypot(px - ox, py - oy) - R >= band for ox, oy, R, band, _ in clear)

        trial = self._bisect(e, rho, z_v, h, accept)
        if trial is not None:
            t, frac, ec, gamma_c, V_c, margin_c = trial
            return v + t * rho, gamma_c, V_c, margin_c, frac, rho, reason, ec
        if self._evading is not None:
            reason += " (blocked by the static constraints: v held)"
        return v, gamma, V, margin, fraction, rho, reason, e

    def _bisect(self, e, rho, z_v, h, accept=None):
        """The trials ``v + t rho``, ``t = h, h/2, ...``: the first whose every margin is > 0 (and that
        ``accept(t)`` takes, if given), as ``(t, fraction, e, gamma, V, margin)`` at it; None if none.

        Along the step, ``x_bar`` moves by ``t E rho`` and ``Margins.affine`` by ``t H rho``
        (``z_v``: the affine image at ``v``), so one trial costs a Lyapunov product and one pass
        over the constraints."""
        n, mg = self._n, self.margins
        lr = self._Lr @ rho
        u, hr = lr[:n], lr[n:].tolist()
        frac = 1.0
        for _ in range(self.max_bisections + 1):
            t = h * frac
            ec = e - t * u
            V_c = (self._Pf @ (ec[:, None] * ec).ravel()).tolist()
            gamma_c, margin_c = mg.margins_along(z_v, hr, t, V_c)
            if _min(margin_c) > 0.0 and (accept is None or accept(t)):
                return t, frac, ec, gamma_c, V_c, margin_c
            frac *= 0.5
        return None

    @staticmethod
    def _pace_note(reason: str, dt: float) -> str:
        if dt > MOVING_DT_MAX:
            note = f"dt = {dt:.3g} s > {MOVING_DT_MAX} s: outside the moving obstacles' guarantee"
            return note if not reason else reason + "; " + note
        return reason

    def _setup_kernel(self) -> None:
        """Stack the affine maps of one step into two products: ``_Lv v + _lv`` =
        ``[x_bar(v) = E v + e0; Margins.affine(v); the field's affine part]`` and
        ``_Lr rho = [E rho; H rho]`` (their change along the step direction)."""
        mg, fld = self.margins, self.field
        E = np.asarray(mg.E, dtype=float)
        self._n = E.shape[0]
        Lf, lf = fld._affine
        self._Lv = np.vstack([E, mg._H, Lf])
        self._lv = np.concatenate([mg.e0, mg._h0, lf])
        self._nz = self._n + mg._H.shape[0]
        self._Lr = np.vstack([E, mg._H])
        self._Pf = mg._Pf

    def _setup_observer(self, bundle) -> None:
        """Prepare the prediction of model coordinates that [p; p_dot] does not determine.

        A model with more states than [p; p_dot] (e.g. an attitude-lag state per
        axis) has coordinates ``z = U^T x_model`` orthogonal to ``range(S)`` that
        the measurement does not fix.  They are predicted by the model itself,
        ``z' = A_uu z + U^T A S y + U^T B v`` (a reduced-order observer; it
        converges when ``A_uu = U^T A U`` is Hurwitz), discretised exactly over
        each ``dt`` with ``y`` and ``v`` held, and start at the equilibrium of
        ``v``.  If ``A_uu`` is not Hurwitz they are taken at the equilibrium
        ``U^T x_bar(v)``.
        """
        self._U = None
        self._z = None
        S = self.S
        if self._identity_map:
            return
        Us, sv, _ = np.linalg.svd(S, full_matrices=True)
        rank = int((sv > 1e-9 * max(sv.max(), 1e-300)).sum())
        if rank >= S.shape[0]:
            return
        U = Us[:, rank:]
        A = np.asarray(bundle.A, dtype=float)
        B = np.asarray(bundle.B, dtype=float)
        self._U = U
        self._UAS = U.T @ A @ S
        self._UB = U.T @ B
        self._UE = U.T @ np.asarray(bundle.E, dtype=float)
        self._Ue0 = U.T @ np.asarray(bundle.e0, dtype=float)
        lam, W = np.linalg.eig(U.T @ A @ U)
        self._obs = None
        if np.all(lam.real < 0) and np.linalg.cond(W) < 1e8:
            if np.all(lam.imag == 0):
                lam, W = lam.real, W.real
            Wi = np.linalg.inv(W)
            # modal coordinates q = W^-1 z: q' = lam q + W^-1 (U^T A S y + U^T B v);
            # F [y + y_prev; v_prev] = W^-1 (U^T A S (y + y_prev)/2 + U^T B v_prev), X [y; q] = x_model
            F = np.hstack([0.5 * (Wi @ self._UAS), Wi @ self._UB])
            self._obs = (lam, F, np.hstack([S, U @ W]), Wi)
        self._y_prev = None
        self._v_prev = None
        self._obs_dt = None  # the dt of the cached (exp(lam dt), (exp(lam dt) - 1) / lam, one-product map)
        self._obs_step = None

    def _model_state(self, y: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
        """Model state from ``y = x - offset`` (6,): measured part ``S y`` plus predicted ``U z``."""
        obs = self._obs
        if obs is None:
            self._z = z = self._UE @ v + self._Ue0
            return self.S @ y + self._U @ z
        lam, F, X, Wi = obs
        if self._z is None:
            q = Wi @ (self._UE @ v + self._Ue0)
        elif dt == self._obs_dt and self._obs_step[2] is not None:
            # the same dt again: [q'; x_model] = M [q; y; y_prev; v_prev] in one product
            out = self._obs_step[2] @ np.concatenate((self._z, y, self._y_prev, self._v_prev))
            k = lam.shape[0]
            self._z = out[:k]
            self._y_prev = y
            xm = out[k:]
            return xm if xm.dtype.kind == "f" else xm.real
        else:
            if dt != self._obs_dt:
                ed = np.exp(lam * dt)
                self._obs_step = (ed, (ed - 1.0) / lam, None)
                self._obs_dt = dt
            else:  # dt repeated: build the one-product map for the next steps at this dt
                ed, gain, _ = self._obs_step
                k = lam.shape[0]
                Fy, Fv = gain[:, None] * F[:, :6], gain[:, None] * F[:, 6:]
                Mq = np.hstack([np.diag(ed), Fy, Fy, Fv])
                Xy, Xq = X[:, :6], X[:, 6:]
                Mx = Xq @ Mq
                Mx[:, k : k + 6] += Xy
                self._obs_step = (ed, gain, np.vstack([Mq, Mx]))
            ed, gain, _ = self._obs_step
            q = ed * self._z + gain * (F @ np.concatenate((y + self._y_prev, self._v_prev)))
        self._z = q  # modal coordinates
        self._y_prev = y
        xm = X @ np.concatenate((y, q))
        return xm if xm.dtype.kind == "f" else xm.real

    def _hold(self, status: str, reason: str) -> np.ndarray:
        """Keep the last v; report why (the margins shown are those of the last valid step)."""
        if self._v is None:
            status, reason = "uninitialised", reason + "; no safe reference yet (call reset(v0))"
            v = np.full(3, np.nan)
        else:
            v = self._v.copy()
        sent = v if self._sent is None or self._delay is None else self._sent.copy()
        last = self._last
        self._last = (status, reason, v, 0.0, 0.0) + last[5:]
        self._diag = None
        if self.raise_on_error:
            raise GovernorError(reason)
        return sent.copy()
