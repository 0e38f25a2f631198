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
