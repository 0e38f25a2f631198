import io

from sysid.progress import Progress


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_plain_stream_gets_one_line_per_decile():
    out = io.StringIO()
    with Progress(total=100, label="study", stream=out) as bar:
        for _ in range(100):
            bar.advance()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("study: 0/100")
    assert lines[-1].startswith("study: 100/100 (100 %)")
    assert len(lines) == 11  # 0 %, 10 %, ..., 100 %
    assert "\r" not in out.getvalue()


def test_terminal_redraws_in_place():
    out = Tty()
    with Progress(total=5, label="ingest", stream=out) as bar:
        for _ in range(5):
            bar.advance()
    text = out.getvalue()
    assert text.startswith("\ringest [") and text.endswith("\n")
    assert "5/5" in text.rsplit("\r", 1)[1]


def test_quiet_writes_nothing():
    out = io.StringIO()
    with Progress(total=3, stream=out, quiet=True) as bar:
        bar.advance(3)
    assert out.getvalue() == ""


def test_progress_says_its_unit_and_rate():
    """'6042/37901' said nothing of what is counted: units and a rate, bytes in MB."""
    import re

    out = io.StringIO()
    with Progress(total=3_000_000, label="reading f.mcap", unit="bytes", stream=out) as bar:
        bar.advance(1_500_000)
    assert re.search(r"reading f\.mcap: 1\.5/3\.0 MB \(50 %\) [\d.]+ s, [\d.]+ MB/s", out.getvalue())
    out = io.StringIO()
    with Progress(total=200, label="identify", unit="windows", stream=out) as bar:
        bar.advance(200)
    last = out.getvalue().splitlines()[-1]
    assert re.fullmatch(r"identify: 200/200 windows \(100 %\) [\d.]+ s, \S+ windows/s", last)


def test_a_sink_passes_the_unit_through():
    from sysid.progress import ProgressSink, start

    out = io.StringIO()
    with start(ProgressSink(stream=out, delay=0.0), 10, "ingesting f.csv", unit="steps") as bar:
        bar.advance(10)
    assert "10/10 steps" in out.getvalue()


def test_every_progress_counts_something_named():
    """No progress line without its unit: every Progress(...) and progress start(...) in the code and
    the benchmarks names what it counts (issue 29: '6042/37901' said nothing)."""
    import ast
    from pathlib import Path

    from helpers.sources import walked

    root = Path(__file__).resolve().parents[2]
    unnamed = []
    for path in [*root.joinpath("sysid").rglob("*.py"), *root.joinpath("benchmarks").rglob("*.py")]:
        for node in walked(path):
            if not isinstance(node, ast.Call):
                continue
            name = getattr(node.func, "id", getattr(node.func, "attr", ""))
            if name == "Progress" or (name == "start" and len(node.args) >= 3):
                units = [k.value for k in node.keywords if k.arg == "unit"]
                if path.name != "progress.py" and not (units and isinstance(units[0], ast.Constant) and units[0].value):
                    unnamed.append(f"{path.relative_to(root)}:{node.lineno}")
    assert not unnamed, unnamed
