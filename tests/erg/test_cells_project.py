"""erg.cells.project, the cyclic projections of the retreat point: its stop at a fixed point of
conflicting constraints (a pass that leaves q where the pass before left it) gives what every
pass up to ``iterations`` gives, bit for bit.  The C twin (erg/c/erg.c, project) stops the same
way; tests/erg/test_c_updates.py compares the two runtimes on flights that retreat."""

from __future__ import annotations

import math

import numpy as np

from erg.cells import project


def _passes(p, walls, cylinders, n):
    """``n`` passes, one call each: no stop but the one of a pass that moves nothing."""
    q = np.array(p, dtype=float)
    for _ in range(n):
        q = project(q, walls, cylinders, iterations=1)
    return q


def _violation(q, walls, cylinders) -> float:
    v = [off - (float(np.dot(c, q)) + d) for c, d, off in walls]
    v += [r + off - math.hypot(q[0] - x[0], q[1] - x[1]) for x, r, off in cylinders]
    return max(v, default=0.0)


def test_a_box_inside_a_pillar_stops_at_the_corner_pushed_out():
    """Walls keep q in [-0.2, 0.2] x [-0.3, 0.3], a pillar of radius 0.5 at the origin fills it: each
    pass takes q to the corner (0.2, 0.3), then out to the circle, the same point every pass."""
    walls = [(np.array([0.0, 1.0, 0.0]), 0.3, 0.0), (np.array([0.0, -1.0, 0.0]), 0.3, 0.0),
             (np.array([1.0, 0.0, 0.0]), 0.2, 0.0), (np.array([-1.0, 0.0, 0.0]), 0.2, 0.0)]
    pillar = [(np.array([0.0, 0.0]), 0.5, 0.0)]
    q = project([0.1, 0.2, -1.0], walls, pillar)
    np.testing.assert_allclose(q, [0.5 * 0.2 / math.hypot(0.2, 0.3), 0.5 * 0.3 / math.hypot(0.2, 0.3), -1.0],
                               rtol=0, atol=1e-15)
    assert q.tobytes() == _passes([0.1, 0.2, -1.0], walls, pillar, 100).tobytes()
    assert _violation(q, walls, pillar) > 0.05  # they conflict: q stays outside the box


def test_the_stop_changes_no_result():
    """Random rooms as a retreat sees them (a box of walls turned about z, a random tilted wall,
    pillars inside, offsets): the result equals 100 passes run one by one, bit for bit, whether
    the constraints are met, conflict to a fixed point, or drift (never still)."""
    rng = np.random.default_rng(27)
    kinds = {"met": 0, "fixed point": 0, "drift": 0}
    for _ in range(300):
        a = rng.uniform(0.0, np.pi)
        walls = []
        for c, half in [((math.cos(a), math.sin(a), 0.0), rng.uniform(0.1, 1.0)),
                        ((-math.sin(a), math.cos(a), 0.0), rng.uniform(0.1, 1.0))]:
            c = np.array(c)
            walls += [(c, half, float(rng.uniform(0.0, 0.2))), (-c, half, float(rng.uniform(0.0, 0.2)))]
        tilted = rng.standard_normal(3)
        walls.append((tilted / np.linalg.norm(tilted), float(rng.uniform(0.0, 1.0)), 0.0))
        cyls = [(rng.uniform(-0.5, 0.5, 2), float(rng.uniform(0.05, 0.8)), float(rng.uniform(0.0, 0.2)))
                for _ in range(rng.integers(1, 4))]
        p = rng.uniform(-1.0, 1.0, 3)
        q = project(p, walls, cyls)
        assert q.tobytes() == _passes(p, walls, cyls, 100).tobytes()
        if _violation(q, walls, cyls) <= 1e-9:
            kinds["met"] += 1
        elif project(q, walls, cyls, iterations=1).tobytes() == q.tobytes():
            kinds["fixed point"] += 1
        else:
            kinds["drift"] += 1
    assert min(kinds.values()) >= 5, kinds  # every case is exercised
