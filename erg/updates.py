"""Geofences that change in flight: run-time updates, moving obstacles and cells (numpy only).

:class:`DynamicGeofence` is the part of :class:`erg.Governor` that exists only once a
governor uses one of these features (an update, or a bundle with cells); a governor
that uses none never creates it, and its :meth:`~erg.Governor.step` is unchanged.

In force vs pending
-------------------
The constraints *in force* are the ones the governor's margins check (the bundle's
geofence, or the last applied update, plus the walls of the current cell).  A
*target* (an update, or the next cell on a route) becomes in force only when the
current state satisfies all of it: ``Gamma_i(v) - V_i(x, v) > 0`` (strictly) for every
constraint ``i`` of the target, at the last step's model state and reference.
Until then it is *pending*: the old constraints stay in force and the requested
position is replaced by a retreat point (:func:`erg.cells.project` of ``v`` at
``delta + RETREAT_EXTRA`` from the pending constraints and ``delta`` from the ones
in force, the offsets halved until a common point exists; none: ``v`` stays), which
the navigation field drives ``v`` to inside the old constraints.
At the retreat point the margin of every pending constraint is positive at rest
(``Gamma > 0`` at a positive distance, ``V -> 0`` as the state settles), so the
target is applied after a transient.  ``docs/governor.md`` states what this does
and does not guarantee.

Certificates of new constraints: a constraint identical to one in force keeps its
Lyapunov matrix; any other uses its family's (:class:`erg.bundle.Family`), so no
solver runs on board.  An update with a constraint no family certifies is refused
and changes nothing.

Moving obstacles: a cylinder given with a maximum speed ``s > 0`` [m/s] is kept in force as a
disk of radius ``r + s * reaction_time`` around its last fix (``reaction_time`` [s]: the longest
time until the next fix), which contains the obstacle until then.  Its fixes are applied at
once (never pending) and it is NOT one of the Lyapunov margins: it is enforced by the *pacing
rule* of :func:`pacing_constants` (``docs/governor.md``, "Moving obstacles"): while one is in
force every reference step moves the equilibrium position ``p_bar`` by at most ``U dt``
(``U`` = the largest declared speed), which keeps the state within a tube of radius
``c = sqrt(q) beta U dt_max / (1 - exp(-mu dt_max / 2))`` of ``p_bar``; a step of the
navigation field is accepted only if ``p_bar`` stays ``c + s tau`` clear of every moving disk,
and when it is not (the obstacle came closer) the governor instead *evades*: ``p_bar`` moves
straight away from that disk by ``U dt`` (checked against the static margins as any step).
"""

from __future__ import annotations

import math

import numpy as np

from .cells import cell_of, project, route
from .margins import Margins
from .navigation import NavigationField

MOVING_DT_MAX = 0.05
"""Longest step [s] the tube of the pacing rule covers (a longer ``dt`` voids its guarantee)."""

NORMAL_MIN, NORMAL_MAX = 1e-12, 1e12
"""Norms of an update's wall normal ``c`` that are normalised; outside, the wall is refused (as in C)."""

RETREAT_EXTRA = 0.05
"""Extra distance [m] beyond ``delta`` the retreat point keeps from pending constraints."""

UPDATE_STATUSES = ("ok", "pending", "refused")


class _Refusal(Exception):
    pass


def _as_float(x, what) -> float:
    if isinstance(x, (bool, str, bytes)):
        raise _Refusal(f"{what} must be a number, got {x!r}")
    try:
        v = float(x)
    except (TypeError, ValueError, OverflowError):
        raise _Refusal(f"{what} must be a finite number, got {str(x)[:40]!r}") from None
    if not math.isfinite(v):
        raise _Refusal(f"{what} must be finite, got {v!r}")
    return v


def _as_vector(x, k, what) -> np.ndarray:
    if isinstance(x, (str, bytes, dict)) or (isinstance(x, (list, tuple)) and any(isinstance(a, bool) for a in x)):
        raise _Refusal(f"{what} must be {k} numbers, got {str(x)[:60]!r}")
    try:
        a = np.array(x, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise _Refusal(f"{what} must be {k} numbers, got {str(x)[:60]!r}") from None
    if a.shape != (k,) or a.dtype.kind != "f":
        raise _Refusal(f"{what} must be {k} numbers, got {x!r}")
    if not np.all(np.isfinite(a)):
        raise _Refusal(f"{what} must be finite, got {a.tolist()}")
    return a


def moving_constants(A, C, E, P) -> dict:
    """Constants of the pacing rule for a Lyapunov matrix ``P`` (n, n) of the model ``(A, C, E)``.

    ``mu``: decay rate, ``V' <= -mu V`` with ``v`` held (``min eig`` of ``-(A^T P + P A)`` relative
    to ``P``); ``q = max eig(C_xy P^-1 C_xy^T)`` (``|p_xy - p_bar_xy| <= sqrt(q V)``); ``beta``: the
    largest jump of ``sqrt(V)`` per metre the equilibrium position moves (``||E G^-1 d||_P`` over unit
    ``d``, ``G = C E``); ``k(dt) = sqrt(q) beta dt / (1 - exp(-mu dt / 2))`` [s]: the tube radius per
    m/s of pace (:func:`tube_radius`).  ``mu <= 0`` (no decay) gives ``k = inf``.
    """
    A, C, E, P = (np.asarray(a, dtype=float) for a in (A, C, E, P))
    P = 0.5 * (P + P.T)
    Li = np.linalg.inv(np.linalg.cholesky(P))
    Q = -(A.T @ P + P @ A)
    mu = float(np.min(np.linalg.eigvalsh(Li @ (0.5 * (Q + Q.T)) @ Li.T)))
    q = float(np.max(np.linalg.eigvalsh(C[:2] @ np.linalg.solve(P, C[:2].T))))
    R = E @ np.linalg.inv(C @ E)
    beta = math.sqrt(max(float(np.max(np.linalg.eigvalsh(R.T @ P @ R))), 0.0))
    return {"mu": mu, "q": q, "beta": beta}


def lyapunov_identity(A) -> np.ndarray:
    """``P`` with ``A^T P + P A = -I`` (one linear solve; the model's A must be Hurwitz)."""
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    eye = np.eye(n)
    K = np.kron(eye, A.T) + np.kron(A.T, eye)
    P = np.linalg.solve(K, -eye.reshape(-1)).reshape(n, n)
    return 0.5 * (P + P.T)


def pacing_constants(A, C, E, candidates=()) -> dict:
    """The :func:`moving_constants` of the candidate giving the narrowest tube per unit pace.

    Candidates: ``P`` with ``A^T P + P A = -I`` (:func:`lyapunov_identity`), then ``candidates``
    (e.g. the bundle's cylinder family).  Any positive definite ``P`` with a decay rate ``mu > 0``
    serves the tube (the moving obstacle is not one of the margins); a candidate that is not
    (e.g. a non-Hurwitz A) is skipped.  Adds ``k`` = :func:`tube_radius` per m/s; ``k = inf`` when
    none decays.  The same function runs offline (:mod:`sysid.certification.moving`).
    """
    best = {"mu": 0.0, "q": math.inf, "beta": math.inf, "k": math.inf}
    cands = []
    try:
        cands.append(lyapunov_identity(A))
    except np.linalg.LinAlgError:
        pass
    cands += [np.asarray(P, dtype=float) for P in candidates]
    for P in cands:
        try:
            c = moving_constants(A, C, E, P)
        except np.linalg.LinAlgError:
            continue
        if not all(math.isfinite(c[key]) for key in ("mu", "q", "beta")):
            continue
        c["k"] = tube_radius(c, 1.0)
        if c["k"] < best["k"]:
            best = c
    return best


def tube_radius(consts, pace, dt_max=MOVING_DT_MAX) -> float:
    """Radius [m] of the tube around ``p_bar`` the state stays in when ``p_bar`` moves at most ``pace`` [m/s].

    ``sqrt(q) beta pace dt_max / (1 - exp(-mu dt_max / 2))`` (``docs/governor.md``): with steps of at
    most ``dt_max`` [s], each a jump of ``sqrt(V)`` by at most ``beta pace dt`` followed by a decay by
    ``exp(-mu dt / 2)``, ``sqrt(V)`` never exceeds that fixed point once below it.
    """
    mu = consts["mu"]
    if not mu > 0:
        return math.inf
    return math.sqrt(consts["q"]) * consts["beta"] * pace * dt_max / (1.0 - math.exp(-0.5 * mu * dt_max))


def _satisfies(q, walls, cylinders, tol: float = 1e-6) -> bool:
    """Whether ``q`` (3,) keeps every offset of :func:`erg.cells.project`'s constraints (to ``tol`` [m])."""
    for c, d, off in walls:
        if float(c @ q + d) < off - tol:
            return False
    for center, r, off in cylinders:
        if math.hypot(float(q[0] - center[0]), float(q[1] - center[1])) < r + off - tol:
            return False
    return True


class _Con:
    """One constraint with its certificate: kind, name, geometry, P, and the obstacle's speed."""

    __slots__ = ("kind", "name", "c", "d", "center", "radius", "speed", "grown", "P", "_geometry", "_unit")

    def __init__(self, kind, name, *, c=None, d=0.0, center=None, radius=0.0, speed=0.0, grown=0.0, P=None):
        self.kind, self.name = kind, name
        self.c, self.d, self.center, self.radius = c, d, center, radius
        self.speed, self.grown, self.P = speed, grown, P
        # what same_geometry compares and offset_form returns, once (both run at every step while an
        # update or a cell switch is pending); a constraint is never changed after it is made
        if kind == "wall":
            nrm = float(np.linalg.norm(c))
            self._geometry = (kind, np.shape(c), tuple(np.ravel(c).tolist()), d)
            self._unit = (c / nrm, d / nrm)
        else:
            self._geometry = (kind, np.shape(center), tuple(np.ravel(center).tolist()), radius + grown)
            self._unit = (center, radius + grown)

    def same_geometry(self, other) -> bool:
        """Same kind, and the same normal and offset (walls) or centre and grown radius (cylinders)."""
        a, b = self._geometry, other._geometry
        # element by element as numpy compares (a NaN equals nothing, itself included)
        return a[:2] == b[:2] and a[3] == b[3] and all(x == y for x, y in zip(a[2], b[2]))

    def offset_form(self, off):
        """For :func:`erg.cells.project`: ``(c_hat, d_hat, off)`` or ``(center, radius, off)``."""
        return (*self._unit, off)


class DynamicGeofence:
    """Run-time geofence of a :class:`erg.Governor` (created on first use; see the module docstring).

    Parameters
    ----------
    gov : erg.Governor
    """

    def __init__(self, gov):
        b = gov.bundle
        self.gov = gov
        self.families = tuple(getattr(b, "families", ()))
        self.cells = tuple(getattr(b, "cells", ()))
        self.overlaps = tuple(getattr(b, "overlaps", ()))
        Ps = [c.P for c in b.certificates]
        nw = len(b.walls)
        self.fence = [_Con("wall", w.name, c=np.asarray(w.c, float), d=float(w.d), P=Ps[i])
                      for i, w in enumerate(b.walls)]
        self.fence += [_Con("cylinder", c.name, center=np.asarray(c.center, float), radius=float(c.radius),
                            P=Ps[nw + j]) for j, c in enumerate(b.cylinders)]
        self.cell = None  # index of the cell in force
        self.target_fence = None  # pending update (list of _Con) or None
        self.target_cell = None  # pending cell index or None
        self.status, self.reason = "", ""
        self.switches = 0  # cell switches so far
        self._cache = None  # (constraint ids, Margins) of the last pending check
        self.moving = []  # moving cylinders in force (pacing rule; not in the margins)
        self._new_moving = []
        self._mconsts = None
        self._route_cache = None
        self._cell_walls = {}
        if self.cells:
            wall_fam = [f for f in self.families if f.kind == "wall"]
            for k, cell in enumerate(self.cells):
                cons = []
                for w in cell.walls:
                    fam = next(f for f in wall_fam if f.covers_wall(w.c))
                    cons.append(_Con("wall", w.name, c=np.asarray(w.c, float), d=float(w.d), P=fam.P))
                self._cell_walls[k] = cons
            self.cell = None  # chosen at the first step from the measured position

    # ------------------------------------------------------------------ updates
    def update(self, walls, cylinders, reaction_time) -> str:
        """See :meth:`erg.Governor.update_geofence`."""
        try:
            tau = _as_float(reaction_time, "reaction_time")
            if tau < 0:
                raise _Refusal(f"reaction_time must be >= 0 [s], got {tau}")
            if walls is None or cylinders is None or isinstance(walls, (dict, str)) or isinstance(cylinders, (dict, str)):
                raise _Refusal("walls and cylinders must be sequences (use () for none)")
            new = self._parse(walls, cylinders, tau)
        except (_Refusal, TypeError, ValueError, OverflowError, ArithmeticError) as exc:  # malformed items too
            why = str(exc) if isinstance(exc, _Refusal) else f"malformed walls or cylinders ({str(exc)[:80]})"
            self.status, self.reason = "refused", f"refused: {why}; the geofence in force is unchanged"
            self.gov._diag = None
            return self.reason
        self._set_moving(self._new_moving, tau)
        self.target_fence = new
        return self._decide()

    def _moving_consts(self, P) -> dict:
        """:func:`pacing_constants` of the model with the cylinder family's ``P`` as a candidate (once)."""
        if self._mconsts is None or self._mconsts[0] is not P:
            b = self.gov.bundle
            self._mconsts = (P, pacing_constants(b.A, b.C, b.E, (P,)))
        return self._mconsts[1]

    def _set_moving(self, moving, tau) -> None:
        """Put the moving cylinders of an update in force at once (they bypass the margins; pacing rule)."""
        gov = self.gov
        self.moving = list(moving)
        if not moving:
            gov._moving = None
            return
        pace = max(c.speed for c in moving)
        clear = self._moving_consts(moving[0].P)["k"] * pace
        obs = [(float(c.center[0]), float(c.center[1]), c.radius + c.grown, clear + c.speed * tau, c.name)
               for c in moving]
        gov._moving = (pace, obs, clear)
        gov._diag = None

    def _family(self, kind, c=None):
        for f in self.families:
            if kind == "cylinder" and f.kind == "cylinder":
                return f
            if kind == "wall" and f.covers_wall(c):
                return f
        return None

    def _parse(self, walls, cylinders, tau) -> list:
        out, names = [], set()
        known = "; ".join(f"{f.kind}/{f.normals}" if f.kind == "wall" else "cylinder" for f in self.families)
        known = known or "none: the bundle certifies no family"
        for i, item in enumerate(list(walls)):
            if hasattr(item, "c") and hasattr(item, "d"):
                c, d, name = item.c, item.d, getattr(item, "name", None)
            else:
                item = tuple(item)
                if len(item) not in (2, 3):
                    raise _Refusal(f"wall #{i} must be (c, d) or (c, d, name), got {item!r}")
                c, d = item[0], item[1]
                name = item[2] if len(item) == 3 else None
            c = _as_vector(c, 3, f"wall #{i} c")
            nrm = math.sqrt(sum(a * a for a in c.tolist()))  # as erg.c: inf when it overflows
            if not NORMAL_MIN < nrm <= NORMAL_MAX:
                raise _Refusal(f"wall #{i}: normal c = {c.tolist()} cannot be normalised (its norm must be in "
                               f"({NORMAL_MIN:g}, {NORMAL_MAX:g}])")
            d = _as_float(d, f"wall #{i} d")
            name = self._name(name, f"wall{i}", names)
            fam = self._family("wall", c)
            if fam is None:
                raise _Refusal(f"wall '{name}' (c = {c.tolist()}) is in no certified family (certified: {known})")
            out.append(_Con("wall", name, c=c, d=d, P=fam.P))
        for i, item in enumerate(list(cylinders)):
            speed = 0.0
            if hasattr(item, "center") and hasattr(item, "radius"):
                center, radius, name = item.center, item.radius, getattr(item, "name", None)
                speed = getattr(item, "speed", 0.0)
            else:
                item = tuple(item)
                if len(item) not in (2, 3, 4):
                    raise _Refusal(f"cylinder #{i} must be (center, radius[, name[, max_speed]]), got {item!r}")
                center, radius = item[0], item[1]
                name = item[2] if len(item) >= 3 else None
                speed = item[3] if len(item) == 4 else 0.0
            center = _as_vector(center, 2, f"cylinder #{i} center")
            radius = _as_float(radius, f"cylinder #{i} radius")
            if not radius > 0:
                raise _Refusal(f"cylinder #{i}: radius must be > 0 [m], got {radius}")
            speed = _as_float(speed, f"cylinder #{i} max_speed")
            if speed < 0:
                raise _Refusal(f"cylinder #{i}: max_speed must be >= 0 [m/s], got {speed}")
            name = self._name(name, f"cylinder{i}", names)
            fam = self._family("cylinder")
            if fam is None:
                raise _Refusal(f"cylinder '{name}' is in no certified family (certified: {known})")
            out.append(_Con("cylinder", name, center=center, radius=radius, speed=speed, grown=speed * tau, P=fam.P))
        moving = [c for c in out if c.kind == "cylinder" and c.speed > 0.0]
        out = [c for c in out if not (c.kind == "cylinder" and c.speed > 0.0)]
        if moving:
            consts = self._moving_consts(moving[0].P)
            if not math.isfinite(consts["k"]):
                raise _Refusal(f"moving cylinder '{moving[0].name}': no Lyapunov matrix of the model gives a "
                               "decay rate, so no pace keeps it clear")
        self._new_moving = moving
        for con in out:  # a constraint already in force keeps its own certificate
            for old in self.fence:
                if con.same_geometry(old):
                    con.P = old.P
                    break
        return out

    @staticmethod
    def _name(name, default, names) -> str:
        name = default if name is None else name
        if not isinstance(name, str) or not name or not name.isprintable():
            raise _Refusal(f"constraint name {name!r} must be a non-empty printable string")
        if name in names:
            raise _Refusal(f"constraint name '{name}' given twice")
        names.add(name)
        return name

    # --------------------------------------------------------------- the step
    def step(self, x, p_des, dt) -> np.ndarray:
        """One governor step with cells, pending targets and retreat (see the module docstring)."""
        gov = self.gov
        if self.cells and self.cell is None:
            ref = x[:3] if gov._v is None else gov.margins.equilibrium_position(gov._v)
            self.cell, _ = cell_of(self.cells, ref)
            self._rebuild()
        p_eff = p_des
        if self.cells:
            p_eff = self._route(p_des)
        if self.target_fence is not None:
            p_eff = self._retreat_point(p_eff)
        v = gov._advance(x, p_eff, dt)
        gov._diag_margins = None
        if self._pending():
            self._decide()
        return v

    def _route(self, p_des) -> np.ndarray:
        """Choose the next cell towards ``p_des``; returns the reference to steer to.

        Cells hold positions; a request is a reference whose equilibrium position
        ``p_bar(p_des)`` is where the drone settles, so cell membership and the route use
        ``p_bar``, and the point to steer to is turned back into a reference.
        """
        gov = self.gov
        mg = gov.margins
        key = (self.cell, tuple(p_des.tolist()))
        if self._route_cache is not None and self._route_cache[0] == key:
            goal, p_des, k = self._route_cache[1]
        else:
            p_goal = mg.equilibrium_position(p_des)
            goal, inside = cell_of(self.cells, p_goal, self.cell)
            if not inside:
                p_goal = project(p_goal, [_Con("wall", "", c=np.asarray(w.c, float), d=float(w.d)).offset_form(0.0)
                                          for w in self.cells[goal].walls])
                p_des = self._reference(p_goal)
            k = None
            if goal != self.cell:
                p_from = mg.equilibrium_position(gov._v) if gov._v is not None else p_goal
                k = route(self.cells, self.overlaps, self.cell, goal, p_from, p_goal)
            self._route_cache = (key, (goal, p_des, k))
        if goal == self.cell or k is None:
            self._set_target_cell(None)
            return p_des
        p_from = mg.equilibrium_position(gov._v) if gov._v is not None else mg.equilibrium_position(p_des)
        o = self.overlaps[k]
        nxt = o.cells[1] if o.cells[0] == self.cell else o.cells[0]
        self._set_target_cell(nxt)
        inset = min(gov.bundle.delta + RETREAT_EXTRA, 0.5 * float(o.clearance))
        walls = [w.offset_form(inset) for w in self._cell_walls[self.cell] + self._cell_walls[nxt]]
        return self._reference(project(p_from, walls))

    def _reference(self, position) -> np.ndarray:
        """The reference whose equilibrium position is ``position`` (3,) (itself if that map is singular)."""
        gov = self.gov
        return gov._G_inv @ (position - gov.margins.g0) if gov._G_inv is not None else np.array(position, float)

    def _set_target_cell(self, k) -> None:
        self.target_cell = k

    def _pending(self) -> bool:
        return self.target_fence is not None or self.target_cell is not None

    def _retreat_point(self, p_des) -> np.ndarray:
        """Where to steer while an update is pending: ``v`` moved clear of the pending constraints.

        Returns the reference whose equilibrium position is the retreat point (``p_des``
        before the first step)."""
        gov = self.gov
        if gov._v is None:
            return p_des
        delta = gov.bundle.delta
        now = self._in_force()
        pending = [c for c in self._target() if not any(c.same_geometry(o) for o in now)]
        start = gov.margins.equilibrium_position(gov._v)
        # offsets shrink until the projections find a common point (a narrow gap may not leave
        # delta on each side); if none exists, the reference stays where it is
        for scale in (1.0, 0.5, 0.25, 0.0):
            walls = [c.offset_form(scale * (delta + RETREAT_EXTRA)) for c in pending if c.kind == "wall"]
            walls += [c.offset_form(scale * delta) for c in now if c.kind == "wall"]
            cyls = [c.offset_form(scale * (delta + RETREAT_EXTRA)) for c in pending if c.kind == "cylinder"]
            cyls += [c.offset_form(scale * delta) for c in now if c.kind == "cylinder"]
            goal = project(start, walls, cyls)
            if _satisfies(goal, walls, cyls):
                return self._reference(goal)
        return gov._v.copy()

    # ------------------------------------------------------------ in force
    def _in_force(self) -> list:
        out = list(self.fence)
        if self.cell is not None:
            out += self._cell_walls[self.cell]
        return out

    def _target(self) -> list:
        out = list(self.fence if self.target_fence is None else self.target_fence)
        cell = self.cell if self.target_cell is None else self.target_cell
        if cell is not None:
            out += self._cell_walls[cell]
        return out

    def _margins_of(self, cons) -> Margins:
        b = self.gov.bundle
        walls = [c for c in cons if c.kind == "wall"]
        cyls = [c for c in cons if c.kind == "cylinder"]
        return Margins(b.C, b.E, b.e0, b.offset, [(c.c, c.d) for c in walls],
                       [(c.center, c.radius + c.grown) for c in cyls],
                       [c.P for c in walls + cyls], [c.name for c in walls + cyls])

    def _satisfied(self, cons):
        """Margins object of ``cons`` and ``Gamma_i - V_i`` (m,) at the last step's model state and reference."""
        gov = self.gov
        key = tuple(id(c) for c in cons)
        if self._cache is None or self._cache[0] != key:
            self._cache = (key, self._margins_of(cons), list(cons))  # the list keeps the ids alive
        pm = self._cache[1]
        xm = np.asarray(gov._last[-1], dtype=float)
        return pm, pm.gamma(gov._v) - pm.lyapunov(xm, gov._v)

    def _decide(self) -> str:
        """Apply each target (update, next cell) the current state satisfies; keep the others pending."""
        gov = self.gov
        if gov._v is None or gov._last[0] == "uninitialised":
            if self.target_fence is not None:
                self.status = "pending"
                self.reason = "pending: no state yet; decided after the first step"
                gov._diag = None
            return self.reason
        cell_walls = [] if self.cell is None else self._cell_walls[self.cell]
        if self.target_fence is not None:
            pm, margin = self._satisfied(self.target_fence + cell_walls)
            if margin.size == 0 or bool(np.all(margin > 0.0)):
                self.fence, self.target_fence = self.target_fence, None
                self.status, self.reason = "ok", "ok"
                self._rebuild(pm if self.target_cell is None else None)
            else:
                bad = [f"'{pm.names[i]}' ({margin[i]:.3g})" for i in np.flatnonzero(~(margin > 0.0))]
                self.status = "pending"
                self.reason = ("pending: the current state does not satisfy " + ", ".join(bad[:4])
                               + ("" if len(bad) <= 4 else f" and {len(bad) - 4} more")
                               + " (Gamma - V); retreating inside the constraints in force until it does")
                gov._diag = None
        if self.target_cell is not None:
            pm, margin = self._satisfied(self.fence + self._cell_walls[self.target_cell])
            if margin.size == 0 or bool(np.all(margin > 0.0)):
                self.cell, self.target_cell = self.target_cell, None
                self.switches += 1
                self._rebuild(pm if self.target_fence is None else None)
        return self.reason

    def _rebuild(self, margins=None) -> None:
        """Put the in-force constraints into the governor's margins, field and one-step kernel."""
        gov = self.gov
        cons = self._in_force()
        old = gov.margins
        mg = margins if margins is not None else self._margins_of(cons)
        b = gov.bundle
        walls = [c for c in cons if c.kind == "wall"]
        cyls = [c for c in cons if c.kind == "cylinder"]
        c = np.array([w.c for w in walls], dtype=float).reshape(-1, 3)
        norms = np.linalg.norm(c, axis=1)
        d = np.array([w.d for w in walls], dtype=float)
        field = NavigationField(
            c / norms[:, None], d / norms,
            np.array([y.center for y in cyls], dtype=float).reshape(-1, 2),
            np.array([y.radius + y.grown for y in cyls], dtype=float),
            eta=b.eta, zeta=b.zeta, delta=b.delta, circulation=gov.field.circulation)
        gov.margins, gov.field = mg, field
        gov._setup_kernel()
        gov._gamma_v = None
        if old.names != mg.names:
            gov._diag_margins = old  # the last step's arrays belong to the old constraints
        gov._diag = None

    @property
    def cell_name(self):
        return None if self.cell is None else self.cells[self.cell].name

    @property
    def pending_names(self) -> tuple:
        if not self._pending():
            return ()
        now = self._in_force()
        return tuple(c.name for c in self._target() if not any(c.same_geometry(o) for o in now))
