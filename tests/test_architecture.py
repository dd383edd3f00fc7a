"""The shape of the codebase (docs/ARCHITECTURE.md): packages form a DAG with `coquad` at the
bottom, no module imports itself round a cycle, and every command of the table loads.

The import graph is read from the source (ast), not from what happens to be imported at run time:
imports inside functions (the lazy ones) count, and so does `importlib.import_module("literal")`.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("coquad", "sim_scenes", "calibration", "methods", "baselines", "interop", "leaderboard", "pipelines")
#: What each package may import (besides itself). The core imports none of the others; the
#: stages import the core (baselines also build on CoRef-GS's maps); orchestration sits on top.
ALLOWED = {
    "coquad": set(),
    "sim_scenes": {"coquad"},
    "calibration": {"coquad"},
    "methods": {"coquad"},
    "interop": {"coquad"},
    "leaderboard": {"coquad"},
    "baselines": {"coquad", "methods"},
    "pipelines": set(PACKAGES) - {"pipelines"},
}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The module of ours that `name` (a module or `module.attribute`) refers to, if any."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(mod: str, path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = mod.split(".")
                base = base if is_pkg else base[:-1]
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            names = [f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in MODULES else prefix for a in node.names]
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            names = [node.args[0].value]
        for n in names:
            r = _resolve(n)
            if r is not None and r != mod:
                out.add(r)
    return out


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def test_packages_form_the_declared_dag():
    bad = []
    for mod, deps in GRAPH.items():
        pkg = mod.split(".")[0]
        for d in deps:
            dp = d.split(".")[0]
            if dp != pkg and dp not in ALLOWED[pkg]:
                bad.append(f"{mod} imports {d}")
    assert not bad, "imports against the layering:\n" + "\n".join(sorted(bad))


def test_no_import_cycle_between_modules():
    # Tarjan's strongly connected components over the module graph
    index, low, stack, on, sccs = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                sccs.append(sorted(comp))

    import sys

    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))
    for v in GRAPH:
        if v not in index:
            visit(v)
    assert not sccs, "import cycles:\n" + "\n".join(" ↔ ".join(c) for c in sccs)


def test_the_graph_sees_lazy_imports():
    """The check is not vacuous: imports inside functions are in the graph."""
    assert "coquad.dataset" in GRAPH["coquad.commands"]  # imported inside the command bodies only
    assert "coquad.geometry" in GRAPH["coquad.dataset.records"]


def _command_table() -> dict[str, str]:
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    return meta["project"]["entry-points"]["coquad.commands"]


@pytest.mark.parametrize("name, target", sorted(_command_table().items()))
def test_every_command_in_the_table_is_a_command(name, target):
    import importlib

    from coquad.clikit import Command

    module, _, attr = target.partition(":")
    assert module in MODULES, f"{name}: {module} is not a module of the project"
    obj = getattr(importlib.import_module(module), attr)
    assert isinstance(obj, Command) and obj.help and callable(obj.run) and callable(obj.add_arguments)


def test_the_installed_command_table_is_the_one_in_pyproject():
    """An editable install keeps the entry points it was installed with: a stale table would hide
    a command (reinstall with `pip install -e .` after editing pyproject.toml)."""
    from coquad.cli import command_table

    installed = {f"{top}.{sub}" if sub else top for top, subs in command_table().items() for sub in subs}
    assert installed == set(_command_table())


def test_every_docs_section_the_code_cites_exists():
    """Docstrings cite the repository's docs (`docs/FORMAT.md §9.1`), never notes outside it; each
    cited file exists and each cited section is a heading of it."""
    import re

    cite = re.compile(r"docs/([A-Za-z_]+\.md)(?: §(\d+(?:\.\d+)*))?")
    outside = re.compile(r"\.\./shared|DESIGN §|DESIGN\.md|(?:metrics|method|generation|calibration|feasibility)\.md §")
    bad, n = [], 0
    for path in [*MODULES.values(), *sorted((ROOT / "bench").glob("*.py"))]:
        text = path.read_text(encoding="utf-8")
        rel = path.relative_to(ROOT)
        if outside.search(text):
            bad.append(f"{rel}: cites a document outside the repository ({outside.search(text).group(0)})")
        for m in cite.finditer(text):
            n += 1
            doc = ROOT / "docs" / m.group(1)
            if not doc.is_file():
                bad.append(f"{rel}: docs/{m.group(1)} does not exist")
                continue
            if m.group(2):
                heading = re.compile(rf"^#+ {re.escape(m.group(2))}[. ]", re.M)
                if not heading.search(doc.read_text(encoding="utf-8")):
                    bad.append(f"{rel}: docs/{m.group(1)} has no section §{m.group(2)}")
    assert n > 50  # the check reads the citations
    assert not bad, "\n".join(bad)


def test_only_the_executor_imports_ray():
    """Ray is an optional extra (`coquad[ray]`): one module of ours imports it (docs/SCALING.md)."""
    users = []
    for mod, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and not node.level:
                names = [node.module or ""]
            if any(n == "ray" or n.startswith("ray.") for n in names):
                users.append(mod)
    assert sorted(set(users)) == ["coquad.executor"]
