"""Held-out search for the order and the input delay of one identified block.

The estimator fits, this module decides.  A search is given a callable that fits one
candidate on the fitting part of a fold and scores it on the part held out,
``score(fold, order)`` (or ``score(fold, order, delay)``) returning a
:class:`sysid.identification.order.Candidate`, and never looks inside a model:

- folds (:func:`folds`): each of the last ``MAX_FOLDS`` training segments held out in turn,
  or the last quarter of a single segment;
- order (:func:`choose_order`): every candidate order scored on every fold, the held-out fit
  averaged over the folds (:func:`pooled`), chosen by
  :func:`sysid.identification.order.select_order`;
- delay (:func:`choose_delay`): the order chosen as above for every candidate delay, then the
  smallest delay whose held-out error (100 - fit) is within ``DELAY_TOLERANCE`` of the best;
- the model (:func:`first_buildable`): the ranked orders fitted on all the training data,
  ``build(order)``, the first that can be built and is stable.

Segments are pairs ``(u, y)`` of arrays ``(n_samples, n_channels)``; folds are pairs of index
lists into the pieces of the training data, ``(fit, val)``.
"""

from __future__ import annotations

import numpy as np

from sysid.errors import IdentificationError, ParameterError
from sysid.identification.hankel import n_windows
from sysid.identification.order import Candidate, select_order

MAX_FOLDS = 3
"""Training segments held out in turn (the last ones)."""
DELAY_TOLERANCE = 0.02
"""``delay='auto'`` takes the smallest delay whose held-out error (100 - fit) is within this
fraction of the best delay's."""
WHY_NOT_SMALLER = ("positions and velocities must determine the state (the governor's state map); "
                   "give the order explicitly to fit fewer states")


def folds(segs, horizon: int, max_folds: int = MAX_FOLDS):
    """The pieces of the training data and the folds over them, as index lists: ``(pieces, [(fit, val)])``.

    Each of the last ``max_folds`` segments held out in turn, or the last quarter of a single
    segment (no fold if either part is too short for a window of ``horizon`` block rows)."""
    if len(segs) >= 2:
        k = min(max_folds, len(segs))
        return list(segs), [([j for j in range(len(segs)) if j != h], [h]) for h in range(len(segs) - k, len(segs))]
    u, y = segs[0]
    cut = int(0.75 * u.shape[0])
    if n_windows(cut, horizon) < 1 or u.shape[0] - cut < 2 * horizon:
        return list(segs), []
    return [(u[:cut], y[:cut]), (u[cut:], y[cut:])], [([0], [1])]


def order_folds(segs, horizon: int):
    """:func:`folds` for the order search; too short to hold anything out: one fold that fits
    every piece and holds out none (its candidates have no held-out fit)."""
    pieces, held = folds(segs, horizon)
    return pieces, held or [(list(range(len(pieces))), [])]


def delay_folds(segs, horizon: int, max_delay: int, source: str):
    """:func:`folds` for the delay search, whose windows hold ``2 horizon + max_delay`` samples;
    raises :class:`sysid.errors.IdentificationError` naming ``source`` when nothing can be held out."""
    pieces, held = folds(segs, horizon + (max_delay + 1) // 2)
    if not held:
        raise IdentificationError(source, "delay='auto' needs training data to hold out (a longer segment)")
    return pieces, held


def internal_validation(n_folds: int, n_segments: int) -> str:
    """How the candidates were held out, for ``decisions``."""
    return (f"{n_folds}-fold cross-validation over training segments" if n_segments > 1
            else "last quarter of the single training segment")


def candidate_orders(order, top: int, p: int) -> list[int]:
    """The orders scored for a block of ``p`` outputs whose horizon supports orders up to ``top``.

    ``order='auto'``: from ``2 p`` (positions and velocities must determine the state, or the
    governor cannot use the model: issue 23 item 4) up to ``top``; ``top`` alone when the horizon
    supports fewer.  Smaller orders are fitted only when given explicitly: a given ``order`` is
    the one candidate (none beyond ``top``)."""
    if order == "auto":
        return list(range(min(2 * p, top), top + 1))
    return [n for n in [int(order)] if n <= top]


def pooled(per_fold) -> list[Candidate]:
    """Candidates averaged over folds (``per_fold[k][j]``: order ``j`` on fold ``k``): usable and
    stable only if in every fold."""
    top = min(len(f) for f in per_fold)
    out = []
    for j in range(top):
        cs = [f[j] for f in per_fold]
        usable = all(c.usable for c in cs)
        out.append(Candidate(
            order=cs[0].order,
            fit=float(np.mean([c.fit for c in cs])) if usable else float("nan"),
            criterion=float(np.mean([c.criterion for c in cs])),
            stable=all(c.stable for c in cs),
            usable=usable,
            note="; ".join(c.note for c in cs if c.note),
        ))
    return out


def order_candidates(score, n_folds: int, orders) -> list[Candidate]:
    """Every order of ``orders`` scored on every fold, ``score(fold, order) -> Candidate``
    (the orders of a fold in turn), pooled over the folds."""
    return pooled([[score(k, n) for n in orders] for k in range(n_folds)])


def choose_order(score, n_folds: int, orders, *, tolerance: float, allow_unstable: bool, validation: str):
    """The order by held-out fit over ``n_folds`` folds (:func:`order_candidates`,
    :func:`sysid.identification.order.select_order`).

    Returns ``(order, decision)``; the decision's ``ranking`` is the order in which
    :func:`first_buildable` tries them on all the data.  Raises :class:`sysid.errors.ParameterError`
    naming ``order`` when the training data leave nothing to hold out, and
    :class:`sysid.errors.IdentificationError` when no candidate could be scored."""
    if n_folds == 0:
        raise ParameterError("order", "'auto' scores each candidate order on held-out data, and the training "
                                      "data leave none (one segment, too short to split for a fit and a check); "
                                      "give the order, or fly more or longer segments")
    cands = order_candidates(score, n_folds, orders)
    try:
        return _order_decision(cands, tolerance=tolerance, allow_unstable=allow_unstable, validation=validation)
    except ValueError:
        notes = sorted({c.note for c in cands if c.note}) or ["no held-out fit could be computed"]
        raise IdentificationError("order", f"'auto': no candidate order {', '.join(map(str, orders))} gives a "
                                           f"usable model ({'; '.join(notes)})") from None


def _order_decision(cands, *, tolerance: float, allow_unstable: bool, validation: str):
    """``(order, decision)`` of :func:`choose_order` from the pooled candidates ``cands``; raises
    ValueError when none is usable."""
    n, dec = select_order(cands, tolerance=tolerance, allow_unstable=allow_unstable)
    dec["mode"] = "auto"
    dec["smallest_considered"] = min(c.order for c in cands) if cands else None
    dec["why_not_smaller"] = WHY_NOT_SMALLER
    dec["internal_validation"] = validation
    return n, dec


def choose_delay(score, n_folds: int, delays, orders, *, tolerance: float, allow_unstable: bool,
                 source: str, validation: str):
    """The input delay [samples] with the best held-out fit over ``n_folds`` folds.

    For every delay of ``delays`` the order is chosen as by :func:`choose_order` from
    ``score(fold, order, delay) -> Candidate``; the delay taken is the smallest whose held-out
    error (100 - fit) is within ``DELAY_TOLERANCE`` of the best delay's.  Returns
    ``(delay, decision, (order, order decision))``, the last as :func:`choose_order` returns it for the
    chosen delay (its candidates those the delay was chosen by); raises
    :class:`sysid.errors.IdentificationError` naming ``source`` when no delay gives a usable model."""
    scored, chosen_orders = [], {}
    for d in delays:
        cands = order_candidates(lambda k, n, d=d: score(k, n, d), n_folds, orders)
        try:
            n, dec = _order_decision(cands, tolerance=tolerance, allow_unstable=allow_unstable,
                                     validation=validation)
        except ValueError:
            scored.append({"delay": d, "order": None, "heldout_fit": float("nan")})
            continue
        chosen_orders[d] = (n, dec)
        scored.append({"delay": d, "order": n, "heldout_fit": next(c.fit for c in cands if c.order == n)})
    usable = [c for c in scored if np.isfinite(c["heldout_fit"])]
    if not usable:
        raise IdentificationError(source, f"no delay candidate gives a usable model: {scored}")
    best = max(c["heldout_fit"] for c in usable)
    # relative to the best held-out error: a delay of tens of ms changes a fit of 99.8 % by
    # hundredths of a point, far less than an absolute tolerance would resolve
    limit = (100.0 - best) * (1.0 + DELAY_TOLERANCE)
    chosen = min(c["delay"] for c in usable if 100.0 - c["heldout_fit"] <= limit)
    return chosen, {
        "mode": "auto",
        "rule": "smallest delay whose held-out error (100 - fit) is within "
                f"{100 * DELAY_TOLERANCE:g} % of the best over the training folds "
                "(order chosen per delay as for 'order')",
        "best_fit": best,
        "internal_validation": validation,
        "candidates": scored,
    }, chosen_orders[chosen]


def first_buildable(build, ranking, stable, source: str):
    """The first order of ``ranking`` whose model on all the training data, ``build(order)``,
    can be built (no :class:`sysid.errors.IdentificationError`) and is ``stable(model)``; if every
    one that can be built is unstable, the first of those.

    Returns ``(order, model, decision)``, the decision to add to the order's: ``chosen`` and the
    orders rejected on all data with why (``rejected_on_all_data``), and a ``warning`` when the model
    is unstable.  Raises :class:`sysid.errors.IdentificationError` naming ``source`` when none can
    be built."""
    failures, unstable = {}, None
    for n in ranking:
        try:
            model = build(n)
        except IdentificationError as exc:
            failures[str(n)] = exc.problem
            continue
        if not stable(model):
            failures[str(n)] = "unstable on all training data"
            unstable = unstable or (n, model)
            continue
        return n, model, {"chosen": n, **({"rejected_on_all_data": failures} if failures else {})}
    if unstable is not None:
        n, model = unstable
        return n, model, {"chosen": n, "rejected_on_all_data": failures,
                          "warning": "every usable order is unstable; enforcement is off"}
    raise IdentificationError(source, f"no candidate order gives a usable model: {failures}")
