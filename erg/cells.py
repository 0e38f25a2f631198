"""Geometry for geofences that change in flight: projections and the cell graph (numpy only).

- :func:`project`: a point near ``p`` at distance >= an offset from a set of walls
  (inside) and vertical cylinders (outside), by cyclic projections.  Exact for one
  constraint; for several walls it converges to a point of their (convex)
  intersection; with cylinders it is a nearby admissible point, not necessarily
  the closest.  At most a fixed number of passes: no solver.
- :func:`cell_of`: the cell containing a point (the current one first).
- :func:`route`: the next cell on the shortest path over the overlaps, by Dijkstra on
  the overlaps' portal points (a few cells: a few microseconds).
"""

from __future__ import annotations

import math

import numpy as np


def project(p, walls=(), cylinders=(), iterations: int = 100) -> np.ndarray:
    """A point near ``p`` (3,) [m] satisfying every offset constraint.

    Parameters
    ----------
    p : array (3,) [m]
    walls : sequence of (c_hat (3,), d_hat, offset): keep ``c_hat . q + d_hat >= offset`` [m]
    cylinders : sequence of (center (2,), radius, offset): keep ``||q_xy - center|| >= radius + offset``
    iterations : int, at most this many passes over the constraints

    Returns
    -------
    ndarray (3,), the last iterate (it satisfies every constraint up to 1e-9 m unless they
    conflict, e.g. an obstacle filling a narrow corridor).  The passes stop when one moves
    nothing, or leaves ``q`` exactly where the pass before left it: conflicting constraints
    pushing it back and forth to a fixed point, which every further pass would return again
    (the same result as running all ``iterations``)
    """
    q = np.array(p, dtype=float).reshape(3)
    # in Python floats, the C runtime's operations in its order (erg/c/erg.c, project)
    x, y, z = float(q[0]), float(q[1]), float(q[2])
    ws = [(float(c[0]), float(c[1]), float(c[2]), float(d), float(off)) for c, d, off in walls]
    cs = [(float(center[0]), float(center[1]), float(r) + float(off)) for center, r, off in cylinders]
    for _ in range(iterations):
        x0, y0, z0 = x, y, z
        moved = False
        for cx, cy, cz, d, off in ws:
            s = cx * x + cy * y + cz * z + d
            if s < off - 1e-12:
                t = off - s
                x, y, z = x + t * cx, y + t * cy, z + t * cz
                moved = True
        for ox, oy, need in cs:
            dx, dy = x - ox, y - oy
            dist = math.hypot(dx, dy)
            if dist < need - 1e-12:
                ux, uy = (dx / dist, dy / dist) if dist > 0 else (1.0, 0.0)
                x, y = ox + need * ux, oy + need * uy
                moved = True
        if not moved or (x == x0 and y == y0 and z == z0):
            break
    return np.array([x, y, z])


def cell_margin(cell, p) -> float:
    """Smallest signed distance [m] of ``p`` (3,) to the walls of ``cell`` (>= 0 inside)."""
    p = np.asarray(p, dtype=float)
    return min(float(w.c @ p + w.d) / float(np.linalg.norm(w.c)) for w in cell.walls)


def cell_of(cells, p, current: int | None = None) -> tuple[int, bool]:
    """Index of a cell containing ``p``, and whether one does.

    The current cell wins when it contains ``p``; otherwise the first containing cell;
    if none does, the cell whose walls ``p`` violates least (and False).
    """
    if current is not None and cell_margin(cells[current], p) >= 0.0:
        return current, True
    margins = [cell_margin(c, p) for c in cells]
    best = int(np.argmax(margins))
    return best, margins[best] >= 0.0


def route(cells, overlaps, start: int, goal: int, p_from, p_to) -> int | None:
    """The overlap (index into ``overlaps``) to cross first on the shortest path from cell ``start``
    at ``p_from`` to cell ``goal`` at ``p_to`` (lengths: straight segments between portals);
    None when ``start == goal`` or ``goal`` is unreachable."""
    if start == goal:
        return None
    p_from, p_to = np.asarray(p_from, dtype=float), np.asarray(p_to, dtype=float)
    k = len(overlaps)
    dist = [math.inf] * k
    first = [-1] * k
    done = [False] * k
    for i, o in enumerate(overlaps):
        if start in o.cells:
            dist[i] = float(np.linalg.norm(o.portal - p_from))
            first[i] = i
    best, best_first = math.inf, None
    while True:
        i = min((j for j in range(k) if not done[j]), key=lambda j: dist[j], default=None)
        if i is None or not math.isfinite(dist[i]):
            break
        done[i] = True
        o = overlaps[i]
        if goal in o.cells:
            total = dist[i] + float(np.linalg.norm(p_to - o.portal))
            if total < best:
                best, best_first = total, first[i]
        for j, oj in enumerate(overlaps):
            if done[j] or not (set(o.cells) & set(oj.cells)):
                continue
            alt = dist[i] + float(np.linalg.norm(oj.portal - o.portal))
            if alt < dist[j]:
                dist[j], first[j] = alt, first[i]
    return best_first
