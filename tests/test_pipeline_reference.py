"""docs/pipeline.md is generated from the one definition of every option, and is current."""

from __future__ import annotations

from pathlib import Path

from sysid.pipeline.reference import render
from sysid.pipeline.spec import stage_options

DOC = Path(__file__).resolve().parents[1] / "docs" / "pipeline.md"


def test_docs_pipeline_md_is_what_the_options_generate():
    assert DOC.read_text(encoding="utf-8") == render(), "regenerate: python -m sysid.pipeline.reference > docs/pipeline.md"


def test_every_option_of_every_stage_is_documented_with_its_default():
    text = render()
    for stage, cls in stage_options().items():
        for row in cls.describe():
            line = next((ln for ln in text.splitlines() if ln.startswith(f"| `{row['key']}` |")
                         and f"`{row['flag']}`" in ln), None)
            assert line is not None, (stage, row["key"])
            assert f"`{row['default']}`" in line.replace("\\|", "|"), (stage, row["key"], line)
