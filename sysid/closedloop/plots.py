"""Plots of a governed scenario flight, like the seed paper's Fig. 7 and Fig. 8."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from erg.bundle import Bundle

from sysid.closedloop.governed import ScenarioResult, scenario_bundle
from sysid.validation.topview import east_north, frame_top_view


def wall_line(ax, c, d, lo, hi, **kw) -> None:
    """The wall ``c[0] x + c[1] y + d = 0`` (paper frame) on a top view (east right, north up)."""
    if abs(c[0]) > 1e-9:
        gy = np.array([lo[1] - 1.0, hi[1] + 1.0])
        ax.plot(gy, -(c[1] * gy + d) / c[0], **kw)
    elif abs(c[1]) > 1e-9:
        ax.axvline(-d / c[1], **kw)


def top_view_figure(figsize=(8.0, 6.0)):
    """A figure and axis for a top view, built without pyplot (no global figure state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def finish_top_view(fig, ax, result, lo, hi, marks=(), sources=()):
    """Draw the flown path over a top view whose geofence is drawn and frame it (north up, east right).

    ``marks``: extra points ``(xy, style, size, label)`` drawn between the requests and the end point;
    ``sources``: the lab's frames (the bundle's ``frame.sources``), named in the axis labels.
    """
    p, v = east_north(result.p[:, :2]), east_north(result.v[:, :2])
    ax.plot(p[:, 0], p[:, 1], "b-", label="position p")
    ax.plot(v[:, 0], v[:, 1], "r--", lw=1, label="applied reference v")
    req = east_north(np.unique(result.p_des[:, :2], axis=0))
    ax.plot(req[:, 0], req[:, 1], "g*", ms=14, label="requested")
    for xy, style, size, label in marks:
        e, n = east_north(xy[:2])
        ax.plot(e, n, style, ms=size, label=label)
    ax.plot(p[-1, 0], p[-1, 1], "bo", ms=8, label="reached")
    frame_top_view(ax, lo, hi, sources)
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{result.name}: top view, north up, east right (paper frame: x north, y east, z down)",
                 fontsize=10)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.tight_layout()
    return fig


def save_top_view(fig, out_dir: Path) -> Path:
    """Write ``top_view.png``."""
    return save_figure(fig, Path(out_dir) / "top_view.png")


def save_figure(fig, path: Path, dpi: int | None = None) -> Path:
    """Write ``fig`` (laid out by ``tight_layout``, in matplotlib's default style) as PNG at ``dpi``
    (:data:`DPI` unless given) through :func:`sysid.validation.plots.save_png`, the one encoder."""
    from sysid.validation.plots import save_png

    return save_png(fig, path, dpi=DPI if dpi is None else dpi, rc={})


AXIS_NAMES = ("x (north)", "y (east)", "z (down)")
"""Axis labels of the paper frame (NED): altitude is negative z."""

DPI = 130
"""Resolution of the scenario plots (as legible as the validation plots)."""

WALL_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:olive", "tab:cyan", "tab:pink")


def room_polygon(walls, window_lo, window_hi) -> np.ndarray:
    """The horizontal cross-section of the walls' admissible side, clipped to a window: (k, 2) vertices.

    Walls with a vertical normal component (floors, ceilings) are skipped; ``c . p + d >= 0`` is admissible.
    """
    (x0, y0), (x1, y1) = window_lo, window_hi
    poly = [np.array(v, float) for v in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
    for w in walls:
        c = np.asarray(w.c, dtype=float)
        if np.linalg.norm(c[:2]) < 1e-9:
            continue
        f = lambda q: c[0] * q[0] + c[1] * q[1] + w.d  # noqa: E731  (the wall's z-free part)
        out = []
        for a, b in zip(poly, poly[1:] + poly[:1]):
            fa, fb = f(a), f(b)
            if fa >= 0:
                out.append(a)
            if (fa >= 0) != (fb >= 0):
                out.append(a + (b - a) * fa / (fa - fb))
        poly = out
        if not poly:
            break
    return np.array(poly).reshape(-1, 2)


def geofence_frame(walls, cylinders, delta, points, pad: float = 0.3):
    """Axis limits that show the whole room when it is bounded near the flight, else the flight and the
    obstacles (an open half-space cannot be shown whole)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    for cy in cylinders:
        r = cy.radius + delta
        lo = np.minimum(lo, np.asarray(cy.center) - r)
        hi = np.maximum(hi, np.asarray(cy.center) + r)
    far = room_polygon(walls, lo - 20.0, hi + 20.0)
    if far.size and np.all(far.min(axis=0) > lo - 6.0) and np.all(far.max(axis=0) < hi + 6.0):
        lo, hi = np.minimum(lo, far.min(axis=0)), np.maximum(hi, far.max(axis=0))  # a room: all of it
    else:
        lo, hi = lo - 0.5, hi + 0.5
    return lo - pad, hi + pad


def draw_geofence(ax, walls, cylinders, delta, lo, hi) -> None:
    """The admissible area shaded, each wall in its own colour with its delta offset dotted, every
    cylinder with its delta ring; one legend entry per thing drawn (top view: east right, north up)."""
    from matplotlib.patches import Circle, Polygon

    poly = room_polygon(walls, lo - 1.0, hi + 1.0)
    if poly.shape[0] >= 3:
        ax.add_patch(Polygon(east_north(poly), closed=True, color="tab:green", alpha=0.07, label="admissible (walls)"))
    first_offset = True
    for k, w in enumerate(walls):
        c = np.asarray(w.c, dtype=float)
        if np.linalg.norm(c[:2]) < 1e-9:
            continue
        color = WALL_COLORS[k % len(WALL_COLORS)]
        for off in (0.0, delta):
            dd = w.d - off * np.linalg.norm(c)
            kw = dict(color=color, lw=2.0 if off == 0 else 1.0, ls="-" if off == 0 else ":")
            label = w.name if off == 0 else ("delta offset (dotted)" if first_offset else None)
            if off:
                first_offset = False
            wall_line(ax, c, dd, lo, hi, label=label, **kw)
    for cy in cylinders:
        ax.add_patch(Circle(east_north(cy.center), cy.radius, color="0.35", label=cy.name))
        ax.add_patch(Circle(east_north(cy.center), cy.radius + delta, fill=False, ls=":", color="0.35",
                            label=f"{cy.name} + delta"))


def static_top_view(result: ScenarioResult, bundle: Bundle):
    """The top view of a governed flight: the geofence, requested and reached points, p and v."""
    bundle = scenario_bundle(bundle, result.name)
    p = result.p
    pts = np.vstack([p[:, :2], result.v[:, :2], result.p_des[:, :2]])
    lo, hi = geofence_frame(bundle.walls, bundle.cylinders, bundle.delta, pts)
    fig, ax = top_view_figure()
    draw_geofence(ax, bundle.walls, bundle.cylinders, bundle.delta, lo, hi)
    sources = [s.get("frame") for s in ((bundle.frame or {}).get("sources") or []) if isinstance(s, dict)]
    return finish_top_view(fig, ax, result, lo, hi, marks=(
        (p[0, :2], "ks", 8, "take-off"), (result.target[:2], "mx", 10, "closest admissible")), sources=sources)


def write_plots(result: ScenarioResult, bundle: Bundle, out_dir) -> list:
    """PNG plots like the paper's Fig. 7/8; returns the written paths.

    ``top_view.png``: wall(s), obstacle(s) with their offset ``delta``, requested
    and reached points, trajectory of p and of v.  ``time_series.png``: p, v and
    p_des per axis.  ``margin.png``: Delta and the active constraint over time.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    paths = [save_top_view(static_top_view(result, bundle), out_dir)]
    p, v, t = result.p, result.v, result.t

    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(t, p[:, i], "b-", label="p")
        ax.plot(t, v[:, i], "r--", label="v")
        ax.plot(t, result.p_des[:, i], "g:", label="p_des")
        ax.set_ylabel(f"{AXIS_NAMES[i]} [m]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, ncol=3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{result.name}: position, applied and requested reference")
    fig.tight_layout()
    paths.append(out_dir / "time_series.png")
    save_figure(fig, paths[-1])
    plt.close(fig)

    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(7.5, 6.5), sharex=True)
    a1.plot(t, result.delta, "k-")
    a1.set_ylabel("Delta")
    a1.grid(True, alpha=0.3)
    names = list(result.names)
    idx = np.array([names.index(a) if a in names else -1 for a in result.active])
    a2.step(t, idx, where="post")
    a2.set_yticks(range(len(names)), names)
    a2.set_ylabel("active")
    for i, n in enumerate(names):
        a3.plot(t, result.distance[:, i], label=n)
    a3.axhline(0.0, color="r", lw=1)
    a3.set_ylabel("distance [m]")
    a3.set_xlabel("t [s]")
    a3.legend(fontsize=8)
    a3.grid(True, alpha=0.3)
    fig.suptitle(f"{result.name}: dynamic safety margin and active constraint")
    fig.tight_layout()
    paths.append(out_dir / "margin.png")
    save_figure(fig, paths[-1])
    plt.close(fig)
    return paths
