"""The import rules of the layout (README, Architecture), read from the source.

- the packages form one stage order (:data:`ORDER`), and no module imports a later one, counting
  the imports inside functions; no two modules import each other, even through others;
- ``erg`` (flight side) imports nothing from ``sysid``;
- ``sysid.data`` (logs, datasets) imports nothing from the later stages;
- the log readers (``sysid.data.logs``) import no writer (``sysid.data.writers``);
- nothing outside ``sysid.cli`` imports ``sysid.cli``;
- the heavy libraries stay in their stage: cvxpy in certification, doit in the
  pipeline engine, dask in the pipeline executors and the fleet's merged identification.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest
from helpers.sources import walked

ROOT = Path(__file__).resolve().parents[1]
LATER = ("sysid.identification", "sysid.validation", "sysid.certification", "sysid.deploy",
         "sysid.closedloop", "sysid.pipeline", "sysid.cli")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> frozenset[str]:
    """Absolute names of every module a file imports (relative imports resolved); each file is
    parsed once (:func:`_parsed_imports`)."""
    return _parsed_imports(path, path.stat().st_mtime_ns)


@functools.lru_cache(maxsize=None)
def _parsed_imports(path: Path, mtime_ns: int) -> frozenset[str]:
    package = _module_name(path).rsplit(".", 1)[0] if path.name != "__init__.py" else _module_name(path)
    found: set[str] = set()
    for node in walked(path):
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
    return frozenset(found)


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


def test_log_readers_import_no_writer():
    # a writer may use its reader's layout (columns, frame, topic names), never the other way round
    assert _violations(_files("sysid.data.logs"), ["sysid.data.writers"]) == []


def test_only_the_cli_imports_the_cli():
    library = [p for p in _files("sysid") if not str(p.relative_to(ROOT)).startswith("sysid/cli/")
               and p.name != "__main__.py"]
    assert _violations(library, ["sysid.cli"]) == []


@pytest.mark.parametrize("library, home", [
    ("cvxpy", ("sysid/certification/",)),
    ("doit", ("sysid/pipeline/",)),
    ("dask", ("sysid/pipeline/", "sysid/identification/merged.py", "sysid/fleet/stage.py")),
    ("distributed", ("sysid/pipeline/", "sysid/identification/merged.py", "sysid/fleet/stage.py")),
])
def test_heavy_libraries_stay_in_their_stage(library, home):
    files = [p for p in _files("sysid") if not str(p.relative_to(ROOT)).startswith(home)]
    assert _violations(files, [library]) == []


ORDER = ("sysid", "erg", "sysid.data", "sysid.sim", "sysid.identification", "sysid.validation",
         "sysid.certification", "sysid.deploy", "sysid.closedloop", "sysid.experiment", "sysid.api", "sysid.fleet",
         "sysid.pipeline", "sysid.cli")
"""The layers, lowest first.  ``sysid`` is the top-level modules (errors, options, the stage book, the
``--out`` guard, ...); the flight side may use none of sysid's; the fleet stage runs the whole chain
through the front door; the pipeline runs every stage; the CLI is on top."""


def _layer(module: str) -> str | None:
    if module == "erg" or module.startswith("erg."):
        return "erg"
    if module != "sysid" and not module.startswith("sysid."):
        return None
    parts = module.split(".")
    name = ".".join(parts[:2])
    if name == "sysid.__main__":
        return "sysid.cli"
    return name if name in ORDER else "sysid"


def _modules() -> dict:
    return {_module_name(p): p for p in _files("sysid") + _files("erg")}


def test_no_module_imports_a_later_layer():
    rank = {name: i for i, name in enumerate(ORDER)}
    up = []
    for module, path in _modules().items():
        mine = _layer(module)
        for name in sorted(_imports(path)):
            theirs = _layer(name)
            if theirs is not None and rank[theirs] > rank[mine]:
                up.append(f"{module} ({mine}) imports {name} ({theirs})")
    assert up == []


def _cycles(graph: dict) -> list[list[str]]:
    """The strongly connected components of more than one node of ``graph`` {node: set of nodes}
    (iterative Tarjan)."""
    index, low, on, stack, cycles, counter = {}, {}, set(), [], [], [0]
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        cycles.append(sorted(comp))
    return cycles


def test_the_cycle_check_sees_cycles():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    """The module import graph (imports inside functions included) has no cycle."""
    mods = _modules()
    graph = {}
    for module, path in mods.items():
        deps = set()
        for name in _imports(path):
            while name and name not in mods:
                name = name.rpartition(".")[0]
            if name and name != module and name not in ("sysid", "erg") and not module.startswith(name + "."):
                deps.add(name)
        graph[module] = deps
    assert _cycles(graph) == []
