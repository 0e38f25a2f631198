"""report.html renders offline in headless Chromium and every embedded image loads."""

from __future__ import annotations

import html as html_lib
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from helpers.validation_data import appendix_dataset, true_model, wrong_order_model

from sysid.validation.plots import png_bytes, validation_figures
from sysid.validation.report import render_report
from sysid.validation.validate import validate

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
HAVE_CHROMIUM = Path(CHROMIUM).is_file()
# Chromium is a system program the README's two commands cannot install (.ci/run apt-installs
# it): without it the browser tests skip on a developer's machine and are required under CI=true.
needs_chromium = pytest.mark.skipif(
    not HAVE_CHROMIUM and os.environ.get("CI") != "true",
    reason="needs Debian's chromium (apt-get install chromium); required when CI=true",
)
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]

# Appended to a copy of the report: after the load event, record what the browser made of each image.
PROBE = """<script>
window.addEventListener("load", function () {
  var out = [];
  document.querySelectorAll("img").forEach(function (im) {
    out.push({alt: im.alt, complete: im.complete, w: im.naturalWidth, h: im.naturalHeight});
  });
  var pre = document.createElement("pre");
  pre.id = "probe";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


def chromium(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    profile = tmp_path / "chromium-profile"
    profile.mkdir(exist_ok=True)
    return subprocess.run(
        [CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    flights = [appendix_dataset(41, n_segments=2, segment_s=30.0, name="ra"),
               appendix_dataset(42, n_segments=2, segment_s=30.0, name="rb")]
    # no disturbance LPs here: the identified report below shows w (and is checked for internal names with it)
    result = validate(true_model(flights), flights, disturbance_bound=False)
    images = {k: png_bytes(f) for k, f in validation_figures(result).items()}
    metrics = result.metrics()
    page = render_report(metrics, images, model=result.model, datasets=[(f"ds{i}", d) for i, d in enumerate(flights)])
    return page, images, metrics


@pytest.fixture(scope="module")
def rendered(report, tmp_path_factory):
    """The report (with the probe appended) loaded once by headless Chromium: its DOM after the load
    event and a 1280 x 1600 screenshot, from one browser run (each start costs seconds)."""
    page, _, _ = report
    root = tmp_path_factory.mktemp("chromium")
    probe = root / "report_probe.html"
    probe.write_text(page.replace("</body>", PROBE + "</body>"), encoding="utf-8")
    shot = root / "shot.png"
    proc = chromium(root, "--virtual-time-budget=10000", "--window-size=1280,1600", f"--screenshot={shot}",
                    "--dump-dom", probe.as_uri())
    return proc, shot


@needs_chromium
def test_every_image_loads_in_headless_chromium(report, rendered):
    _, images, _ = report
    proc, _ = rendered
    assert proc.returncode == 0, proc.stderr[-2000:]
    m = re.search(r'<pre id="probe">(.*?)</pre>', proc.stdout, re.S)
    assert m, "the probe did not run: " + proc.stdout[-500:]
    seen = json.loads(m.group(1).replace("&quot;", '"').replace("&amp;", "&"))
    assert sorted(s["alt"] for s in seen) == sorted(images)  # each plot in the section it illustrates
    for s in seen:
        assert s["complete"] and s["w"] > 0 and s["h"] > 0, s


@needs_chromium
def test_screenshot_renders(rendered):
    proc, shot = rendered
    assert proc.returncode == 0, proc.stderr[-2000:]
    from matplotlib import image as mpimg

    img = mpimg.imread(shot)
    assert img.shape[:2] == (1600, 1280)
    assert img[..., :3].std() > 0.05  # not a blank page


def test_report_is_self_contained_and_complete(report):
    page, images, metrics = report
    refs = re.findall(r'(?:src|href)="([^"]*)"', page)
    assert refs and all(r.startswith("data:image/png;base64,") for r in refs)
    assert "<link" not in page and "http://" not in page and "https://" not in page
    for stem in images:
        assert f'id="fig-{stem}"' in page
    assert "HELD-OUT" in page
    for seg in metrics["split"]["training"] + metrics["split"]["validation"]:
        assert metrics["labels"][seg] in page  # named by the log's file name and segment
    assert f"{metrics['fit_percent']['x']:.2f}" in page
    assert f"{metrics['baselines']['identity']['x']:.2f}" in page
    assert "true model" in page  # the model's decisions are shown


def test_training_report_is_labelled(report):
    flights = [appendix_dataset(43, n_segments=2, segment_s=20.0, name="ta"),
               appendix_dataset(44, n_segments=1, segment_s=20.0, name="tb")]
    result = validate(wrong_order_model(flights), flights, on_training=True, disturbance_bound=False)
    page = render_report(result.metrics(), {}, model=result.model)
    assert "TRAINING data" in page and 'class="banner training"' in page
    assert "HELD-OUT" not in page
    assert '<span class="fail">fail</span>' in page  # wrong order: residuals not white


INTERNAL = re.compile(
    r"decisions\[|\[\s*'|'\s*\]|input_rank|per_axis|\bref_v?[xyz]\b|low_order|\bNone\b|\bnull\b|\bTrue\b|\bFalse\b"
    r"|\bnan\b|\b\d+ of \d+\b(?! (?:lags|windows))"
)


def _visible_text(page: str) -> str:
    page = re.sub(r"<style>.*?</style>", " ", page, flags=re.S)
    page = re.sub(r'(src|href)="[^"]*"', " ", page)
    return html_lib.unescape(re.sub(r"<[^>]+>", " ", page))


@pytest.fixture(scope="module")
def identified_report():
    """A model as `sysid identify` writes it (decisions per axis, basis with C B, input rank), validated.

    Its page holds the figures whose captions only this page has: the step plot (its caption carries
    the model set's band note, the same as the Bode plot's) and the singular values per axis; the other
    captions are the same on the page of :func:`report`, which holds every figure (encoding a figure
    costs about a second of CPU; the page's text does not depend on the image)."""
    from sysid.identification.identify import identify

    flights = [appendix_dataset(45, n_segments=2, segment_s=30.0, name="ia"),
               appendix_dataset(46, n_segments=2, segment_s=30.0, name="ib")]
    result = validate(identify(flights, order=6), flights)
    figs = validation_figures(result)
    images = {k: png_bytes(figs[k]) for k in ("steps", "singular_values")}
    metrics = result.metrics()
    page = render_report(metrics, images, model=result.model, datasets=[(f"ds{i}", d) for i, d in enumerate(flights)])
    return page, metrics, result


def test_report_text_has_no_internal_names(identified_report, report):
    page, metrics, result = identified_report
    assert "input_rank" in json.dumps(result.model.decisions)  # the model does carry internals
    assert "decisions['basis']" in result.model.state_basis or "CB" in json.dumps(result.model.decisions)
    for p in (page, report[0]):
        text = _visible_text(p)
        bad = sorted({m.group(0) for m in INTERNAL.finditer(text)})
        assert not bad, bad
    text = _visible_text(page)
    assert "ref_x" in json.dumps(metrics) and "reference x" in text
    assert "input disturbance w" in text  # the disturbance bound's text is checked here (the other page has none)
    assert "confidence band from 2 refits" in text  # and the band note of the model set's captions
    assert 'id="fig-singular_values"' in page and 'id="fig-singular_values"' not in report[0]


def test_report_opens_with_the_verdict_and_states_the_frame(identified_report, report):
    for page, metrics in ((identified_report[0], identified_report[1]), (report[0], report[2])):
        status = metrics["verdict"]["status"]
        first = page.index('id="verdict-banner"')
        assert first < page.index('id="split-banner"') < page.index("<h2>Summary</h2>")
        assert f'class="banner verdict {status}"' in page
        assert "z down" in page and "x points north" in page
        # the split banner is information, never a green pass over failing tests
        assert re.search(r'class="banner heldout" id="split-banner"', page)
        assert "#e6f2e6" not in re.search(r"\.heldout \{[^}]*\}", page).group(0)
        for a, ax in metrics["verdict"]["axes"].items():
            if ax["status"] != "green":
                for m in ax["messages"]:
                    assert html_lib.escape(m) in page[first:page.index('id="split-banner"')]
    assert report[2]["verdict"]["status"] == "green"
    text = _visible_text(report[0])
    assert "PASS" in text[:400] and "Every check passes" in text[:600]
    # every figure of the report is there, and the '–' of a settling time is explained
    for stem in ("bode", "cross_correlation", "poles", "tracking"):
        assert f'id="fig-{stem}"' in report[0]
    assert "did not settle before the window ended" in report[0]
    assert 'id="frequency"' in report[0] and 'id="verdict"' in report[0]


def test_failing_model_gets_an_amber_or_red_banner():
    flights = [appendix_dataset(47, n_segments=2, segment_s=20.0, name="fa"),
               appendix_dataset(48, n_segments=1, segment_s=20.0, name="fb")]
    result = validate(wrong_order_model(flights), flights, disturbance_bound=False)
    metrics = result.metrics()
    page = render_report(metrics, {}, model=result.model)
    assert metrics["verdict"]["status"] in ("amber", "red")
    assert f'class="banner verdict {metrics["verdict"]["status"]}"' in page
    assert "model misses dynamics on x" in page and "order auto" in page
