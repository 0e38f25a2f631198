"""Validation plots are checked for content: axes, lines, labels with units, marked values."""

from __future__ import annotations

import dataclasses
import re

import matplotlib
import numpy as np
import pytest
from helpers.validation_data import appendix_dataset, true_model
from matplotlib import image as mpimg

from sysid.errors import ParameterError
from sysid.validation import plots
from sysid.validation.validate import validate


def labelled(ax):
    return [ln for ln in ax.get_lines() if not ln.get_label().startswith("_")]


def has_unit(label: str) -> bool:
    """A label of the form 'quantity [unit]' (optionally followed by a remark in parentheses)."""
    return re.match(r"^[^\[]+ \[[^\]]+\]( \(.*\))?$", label) is not None


@pytest.fixture(scope="module")
def result():
    # without the disturbance bound's linear programs: no figure draws w (test_error_bound.py tests them)
    flights = [appendix_dataset(31, n_segments=2, segment_s=30.0, name="pa"),
               appendix_dataset(32, n_segments=2, segment_s=30.0, name="pb")]
    m = dataclasses.replace(true_model(flights), singular_values=np.r_[np.logspace(0, -1, 6), np.logspace(-4, -5, 14)])
    return validate(m, flights, disturbance_bound=False)


@pytest.fixture(scope="module")
def figures(result):
    """The result's figures, built once for the tests that read them (none of them changes a figure)."""
    return plots.validation_figures(result)


def test_tracking_plot_has_reference_measured_model_per_axis(rng):
    segs = [(rng.standard_normal((50, 3)), rng.standard_normal((50, 3)), rng.standard_normal((50, 3))) for _ in range(2)]
    fig = plots.plot_tracking(segs, 0.01, title="Held-out segments", fit_percent=[91.25, 80.0, float("nan")])
    axes = fig.axes
    assert len(axes) == 3
    fits = ["model (simulated), fit 91.2 %", "model (simulated), fit 80.0 %", "model (simulated)"]
    for j, ax in enumerate(axes):
        assert [ln.get_label() for ln in labelled(ax)] == ["reference", "measured", fits[j]]
        assert [t.get_text() for t in ax.get_legend().get_texts()] == ["reference", "measured", fits[j]]
        assert ax.get_ylabel() == f"{'xyz'[j]} [m] ({('north', 'east', 'down')[j]})"
        assert has_unit(ax.get_ylabel())
        # both segments laid end to end with one NaN separator
        assert labelled(ax)[1].get_xdata().size == 102
    assert has_unit(axes[-1].get_xlabel())
    assert fig.get_suptitle() == "Held-out segments\n" + plots.FRAME_NOTE
    assert "z down" in plots.FRAME_NOTE and "x north" in plots.FRAME_NOTE


def test_residual_plot_shows_band_at_the_given_level(rng):
    e = [rng.standard_normal((400, 3)) * 1e-3]
    lags = np.arange(26)
    acf = np.vstack([np.ones(3), 0.01 * rng.standard_normal((25, 3))])
    fig = plots.plot_residuals(e, 0.01, lags, acf, 0.05, confidence=0.99)
    assert len(fig.axes) == 6
    for j in range(3):
        ts, ac = fig.axes[2 * j], fig.axes[2 * j + 1]
        assert ts.get_ylabel() == f"residual {'xyz'[j]} [mm] ({('north', 'east', 'down')[j]})"
        assert np.allclose(ts.get_lines()[0].get_ydata()[:-1], 1e3 * e[0][:, j])  # NaN closes the segment
        levels = sorted(ln.get_ydata()[0] for ln in ac.get_lines() if ln.get_linestyle() == "--")
        assert levels == pytest.approx([-0.05, 0.05])
        assert has_unit(ac.get_ylabel())
    assert fig.axes[1].get_legend().get_texts()[0].get_text() == "99 % band"
    assert fig.axes[-1].get_xlabel() == "lag [s]"


def test_singular_value_plot_marks_the_order():
    sv = np.logspace(0, -5, 12)
    fig = plots.plot_singular_values(sv, 4)
    (ax,) = fig.axes
    assert ax.get_yscale() == "log"
    kept = [ln for ln in labelled(ax) if ln.get_label().startswith("kept")]
    assert kept[0].get_ydata().tolist() == sv[:4].tolist()
    marks = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert marks[0].get_xdata()[0] == 4.5
    assert "n = 4" in ax.get_title()


def test_pole_plot_places_poles_and_unit_circle(result):
    m = result.model
    zp, sp = np.linalg.eigvals(m.discrete.A), np.linalg.eigvals(m.continuous.A)
    fig = plots.plot_poles(zp, sp, m.dt)  # without per-axis modes: one colour, no zeros
    z_ax, s_ax = fig.axes[0], fig.axes[1]
    assert len(fig.axes) == 2 and len(z_ax.child_axes) == 1  # z plane (with a zoom near z = 1), s plane
    zoom_poles = z_ax.child_axes[0].get_lines()[1]
    assert sorted(zoom_poles.get_xdata()) == pytest.approx(sorted(zp.real))
    circle = next(ln for ln in z_ax.get_lines() if ln.get_label() == "unit circle")
    assert np.allclose(np.hypot(circle.get_xdata(), circle.get_ydata()), 1.0)
    poles = next(ln for ln in s_ax.get_lines() if ln.get_label() == "poles")
    assert sorted(poles.get_xdata()) == pytest.approx(sorted(sp.real))
    assert s_ax.get_xlabel() == "Re s [1/s]" and s_ax.get_ylabel() == "Im s [rad/s]"
    assert np.all(poles.get_xdata() < 0)


def test_validation_figures_of_a_result(result, figures, tmp_path):
    figs = figures
    assert set(figs) == {"tracking", "residuals", "cross_correlation", "bode", "singular_values", "steps", "poles",
                         "top_view"}
    steps = figs["steps"]
    assert len(steps.axes) == 3
    for j, ax in enumerate(steps.axes):
        n_steps = sum(s.axis == j for s in result.steps)
        data = [ln for ln in ax.get_lines() if ln.get_color() == plots.COLORS["measured"]]
        assert n_steps >= 1 and len(data) == n_steps
        assert f"({n_steps} steps)" in ax.get_title()
        assert has_unit(ax.get_xlabel())
        # normalised: every data response starts near 0 and ends near 1
        for ln in data:
            y = ln.get_ydata()
            assert abs(y[0]) < 0.05 and abs(np.mean(y[-10:]) - 1) < 0.05
    # the tracking plot shows exactly the held-out data
    y_plotted = labelled(figs["tracking"].axes[0])[1].get_ydata()
    held = np.concatenate([np.r_[s.y[:, 0], np.nan] for s in result.segments])
    assert np.allclose(y_plotted, held, equal_nan=True)
    assert figs["tracking"].get_suptitle().startswith("Held-out")
    # the fit of each axis is in its legend
    for j, ax in enumerate(figs["tracking"].axes):
        assert f"fit {result.fit_percent[j]:.1f} %" in ax.get_legend().get_texts()[2].get_text()
    # every figure with positions states the frame
    for name in ("tracking", "residuals", "bode", "steps"):
        assert plots.FRAME_NOTE in figs[name].get_suptitle(), name
    path = plots.save_png(figs["tracking"], tmp_path / "t.png")
    h, w = mpimg.imread(path).shape[:2]
    assert w >= 1000 and h >= 700


def test_every_figure_says_training_when_evaluated_on_training(figures):
    flights = [appendix_dataset(33, n_segments=2, segment_s=20.0, name="pc"),
               appendix_dataset(34, n_segments=1, segment_s=20.0, name="pd")]
    r = validate(true_model(flights), flights, on_training=True, disturbance_bound=False)
    figs = plots.validation_figures(r)
    assert len(figs) >= 5
    # a model without singular values (the true model's) gets no singular value plot; the result's has one
    assert r.model.singular_values is None and "singular_values" not in figs and "singular_values" in figures
    for name, fig in figs.items():
        assert "TRAINING" in fig.get_suptitle(), name
    assert all("TRAINING" not in fig.get_suptitle() for fig in figures.values())


def _svg_axes_boxes(svg: str) -> list:
    """Each axes' background rectangle in an SVG matplotlib wrote: (x0, y0, x1, y1) [pt], y down."""
    pat = (r'<g id="axes_\d+">\s*<g id="patch_\d+">\s*<path d="M ([-\d.]+) ([-\d.]+) \s*L ([-\d.]+) [-\d.]+ '
           r'\s*L [-\d.]+ ([-\d.]+) ')
    return sorted((float(a), float(d), float(c), float(b)) for a, b, c, d in re.findall(pat, svg))


def _residual_figure(seed: int = 7):
    """Six axes in a grid, with legends and a title: a figure the constrained layout moves every axes of."""
    rng = np.random.default_rng(seed)
    acf = np.vstack([np.ones(3), 0.01 * rng.standard_normal((25, 3))])
    return plots.plot_residuals([rng.standard_normal((400, 3)) * 1e-3], 0.01, np.arange(26), acf, 0.05)


def test_every_format_is_drawn_from_one_layout(tmp_path):
    fig = _residual_figure()
    engine = fig.get_layout_engine()
    runs = []
    engine.execute = lambda f, run=engine.execute: runs.append(1) or run(f)
    blobs = plots.encode_figure(fig, plots.FORMATS)
    assert len(runs) == 1 and fig.get_layout_engine() is engine  # one layout for three formats; the engine back
    # the PNG is matplotlib's own savefig of the same figure, pixel for pixel
    own = _residual_figure()
    with matplotlib.rc_context(plots.STYLE):
        own.savefig(tmp_path / "own.png", dpi=plots.DPI)
    (tmp_path / "ours.png").write_bytes(blobs["png"])
    ours, theirs = mpimg.imread(tmp_path / "ours.png"), mpimg.imread(tmp_path / "own.png")
    assert ours.shape == theirs.shape == (round(fig.get_figheight() * plots.DPI), round(fig.get_figwidth() * plots.DPI), 4)
    assert np.mean(np.any(np.abs(ours - theirs) > 1e-6, axis=-1)) < 1e-3
    # the SVG shows every axes where that layout put it (the PNG's positions), not at its own layout's
    # (matplotlib's svg save lays the figure out at 72 dpi: axes up to ~1 pt elsewhere)
    w, h = fig.get_figwidth() * 72, fig.get_figheight() * 72
    frozen = sorted((b.x0 * w, (1 - b.y1) * h, b.x1 * w, (1 - b.y0) * h) for b in (ax.get_position() for ax in fig.axes))
    drawn = _svg_axes_boxes(blobs["svg"].decode())
    assert len(drawn) == len(fig.axes) == 6
    assert np.allclose(drawn, frozen, atol=0.01)
    assert re.search(rb"/MediaBox \[ 0 0 %d %d \]" % (round(w), round(h)), blobs["pdf"])


def _small_figure(title: str):
    """One linear axes with a line, a legend and a title: cheap to draw, laid out by the same engine."""
    fig, axes = plots.new_figure(1, 1, figsize=(4.0, 3.0))
    axes[0, 0].plot(np.arange(20.0), np.sin(np.arange(20.0)), label="sin")
    axes[0, 0].set_title(title)
    axes[0, 0].legend()
    return fig


def test_png_is_embedded_the_other_formats_linked_and_equal_figures_give_equal_bytes():
    every = plots.encoded_figures({"a": _small_figure("t"), "b": _small_figure("t")}, plots.FORMATS)
    assert set(every.files) == {(s, f) for s in "ab" for f in plots.FORMATS}
    assert every.embed == "png" and every.images == {s: every.files[s, "png"] for s in "ab"}
    assert every.links == {s: [f"{s}.svg", f"{s}.pdf"] for s in "ab"}
    assert every.listing(plots.FORMATS) == {"formats": ["png", "svg", "pdf"],
                                           "files": ["a.png", "a.svg", "a.pdf", "b.png", "b.svg", "b.pdf"]}
    # equal figures give equal bytes in every format (no date, a fixed SVG salt)
    assert all(every.files["a", f] == every.files["b", f] for f in plots.FORMATS)
    # without png the SVG is embedded and the rest linked; the vector files are the same as with png
    vector = plots.encoded_figures({"a": _small_figure("t")}, ("svg", "pdf"))
    assert vector.embed == "svg" and vector.images == {"a": vector.files["a", "svg"]}
    assert vector.links == {"a": ["a.pdf"]}
    assert vector.files == {k: every.files[k] for k in (("a", "svg"), ("a", "pdf"))}


def test_unknown_format_is_refused():
    with pytest.raises(ParameterError, match="formats"):
        plots.encode_figure(_residual_figure(), ("png", "jpeg"))
