"""Plots of a governed scenario flight, like the seed paper's Fig. 7 and Fig. 8."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from erg.bundle import Bundle

from sysid.closedloop.governed import ScenarioResult, scenario_bundle


def finish_top_view(fig, ax, result, lo, hi, out_dir: Path, marks=()) -> Path:
    """Draw the flown path over a top view whose geofence is drawn, frame it, save ``top_view.png``.

    ``marks``: extra points ``(xy, style, size, label)`` drawn between the requests and the end point.
    """
    import matplotlib.pyplot as plt

    p, v = result.p, result.v
    ax.plot(p[:, 0], p[:, 1], "b-", label="position p")
    ax.plot(v[:, 0], v[:, 1], "r--", lw=1, label="applied reference v")
    req = np.unique(result.p_des, axis=0)
    ax.plot(req[:, 0], req[:, 1], "g*", ms=14, label="requested")
    for xy, style, size, label in marks:
        ax.plot(xy[0], xy[1], style, ms=size, label=label)
    ax.plot(p[-1, 0], p[-1, 1], "bo", ms=8, label="reached")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{result.name}: top view")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    path = Path(out_dir) / "top_view.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
    bundle = scenario_bundle(bundle, result.name)
    paths = []
    p, v, t = result.p, result.v, result.t
    pts = np.vstack([p[:, :2], v[:, :2], result.p_des[:, :2]])
    lo, hi = pts.min(axis=0) - 0.5, pts.max(axis=0) + 0.5

    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    gx = np.linspace(lo[0], hi[0], 2)
    for w in bundle.walls:
        c = np.asarray(w.c, dtype=float)
        nrm = np.linalg.norm(c[:2])
        if nrm < 1e-9:
            continue
        for off, style in ((0.0, "k-"), (bundle.delta, "k:")):
            dd = w.d - off * np.linalg.norm(c)
            if abs(c[1]) > 1e-9:
                ax.plot(gx, -(c[0] * gx + dd) / c[1], style, lw=2 if off == 0 else 1,
                        label=f"{w.name}" if off == 0 else f"{w.name} + delta")
            else:
                ax.axvline(-dd / c[0], color="k", ls="-" if off == 0 else ":")
    for cy in bundle.cylinders:
        ax.add_patch(plt.Circle(cy.center, cy.radius, color="tab:gray", label=cy.name))
        ax.add_patch(plt.Circle(cy.center, cy.radius + bundle.delta, fill=False, ls=":", color="tab:gray"))
    paths.append(finish_top_view(fig, ax, result, lo, hi, out_dir, marks=(
        (p[0, :2], "ks", 8, "take-off"), (result.target[:2], "mx", 10, "closest admissible"))))

    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.0), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(t, p[:, i], "b-", label="p")
        ax.plot(t, v[:, i], "r--", label="v")
        ax.plot(t, result.p_des[:, i], "g:", label="p_des")
        ax.set_ylabel(f"{'xyz'[i]} [m]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, ncol=3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{result.name}: position, applied and requested reference")
    fig.tight_layout()
    paths.append(out_dir / "time_series.png")
    fig.savefig(paths[-1], dpi=110)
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
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths
