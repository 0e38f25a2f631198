"""The import rules of the layout (README, Architecture), read from the source.

- ``erg`` (flight side) imports nothing from ``sysid``;
- ``sysid.data`` (logs, datasets) imports nothing from the later stages;
- nothing outside ``sysid.cli`` imports ``sysid.cli``;
- the heavy libraries stay in their stage: cvxpy in certification, doit in the
  pipeline engine, dask in the pipeline executors and the fleet's merged identification.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LATER = ("sysid.identification", "sysid.validation", "sysid.certification", "sysid.deploy",
         "sysid.closedloop", "sysid.pipeline", "sysid.cli")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Absolute names of every module a file imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = _module_name(path).rsplit(".", 1)[0] if path.name != "__init__.py" else _module_name(path)
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            found.update(f"{mod}.{alias.name}" for alias in node.names)
    return found


def _files(package: str) -> list[Path]:
    return sorted((ROOT / package.replace(".", "/")).rglob("*.py"))


def _violations(files, forbidden) -> list[str]:
    return [f"{p.relative_to(ROOT)} imports {name}" for p in files for name in sorted(_imports(p))
            if any(name == f or name.startswith(f + ".") for f in forbidden)]


def test_the_rules_see_imports():
    # the checker itself: it finds a known import, or every rule below passes vacuously
    assert "sysid.data.dataset" in _imports(ROOT / "sysid/identification/identify.py")
    assert "numpy" in _imports(ROOT / "erg/governor.py")


def test_erg_imports_nothing_from_sysid():
    assert _violations(_files("erg"), ["sysid"]) == []


def test_data_imports_no_later_stage():
    assert _violations(_files("sysid.data"), LATER) == []


def test_only_the_cli_imports_the_cli():
    library = [p for p in _files("sysid") if not str(p.relative_to(ROOT)).startswith("sysid/cli/")
               and p.name != "__main__.py"]
    assert _violations(library, ["sysid.cli"]) == []


@pytest.mark.parametrize("library, home", [
    ("cvxpy", ("sysid/certification/",)),
    ("doit", ("sysid/pipeline/",)),
    ("dask", ("sysid/pipeline/", "sysid/identification/merged.py", "sysid/identification/fleet.py")),
    ("distributed", ("sysid/pipeline/", "sysid/identification/merged.py", "sysid/identification/fleet.py")),
])
def test_heavy_libraries_stay_in_their_stage(library, home):
    files = [p for p in _files("sysid") if not str(p.relative_to(ROOT)).startswith(home)]
    assert _violations(files, [library]) == []
