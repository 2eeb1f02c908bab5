"""The package's import graph is one-way: no cycle (imports inside functions count), stage modules
import neither each other nor the engine, and the leaf modules import nothing of the package."""

import ast
import textwrap
from pathlib import Path

import pytest

from conftest import ROOT

PACKAGE = ROOT / "multiscale"
ENGINE = {"multiscale.pipeline", "multiscale.registry"}
LEAVES = {"multiscale.errors", "multiscale.atomic", "multiscale.mpi"}
#: The validation package checks the numerics, so only it and the drivers above it may import it.
VALIDATION, ABOVE_VALIDATION = "validation", {"cli", "tradeoff"}


def modules(root: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` under the package folder ``root``."""
    out = {}
    for path in root.rglob("*.py"):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def import_graph(root: Path) -> tuple[dict[str, dict[str, int]], dict[str, Path]]:
    """Module -> {imported module of the same package: first line}, every import statement counted
    (module level and inside functions); a module importing its own parent package is not an edge."""
    mods = modules(root)
    top = root.name

    def resolve(name):
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    edges = {m: {} for m in mods}
    for m, path in mods.items():
        pkg = m if path.name == "__init__.py" else m.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            for target in targets:
                r = resolve(target) if target.split(".")[0] == top else None
                if r and r != m and not m.startswith(r + "."):
                    edges[m].setdefault(r, node.lineno)
    return edges, mods


def cycles(edges: dict[str, dict[str, int]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, found, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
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
                found.append(sorted(comp))

    for v in edges:
        if v not in index:
            visit(v)
    return found


def reachable(edges, start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for w in edges[todo.pop()]:
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return seen


def stage_modules(mods: dict[str, Path]) -> set[str]:
    """Modules that declare a stage: a top-level ``STAGE = Stage(...)``."""
    out = set()
    for m, path in mods.items():
        for node in ast.parse(path.read_text()).body:
            if (isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "STAGE" for t in node.targets)
                    and isinstance(node.value, ast.Call) and getattr(node.value.func, "id", None) == "Stage"):
                out.add(m)
    return out


def layer_problems(root: Path) -> list[str]:
    """Everything that breaks the one-way layering, one line each (empty when none)."""
    edges, mods = import_graph(root)
    problems = [f"import cycle: {' <-> '.join(c)}" for c in cycles(edges)]
    stages = stage_modules(mods)
    for m in sorted(stages):
        for w in sorted(reachable(edges, m)):
            if w in stages or w in ENGINE:
                problems.append(f"stage module {m} imports {w} ({mods[m].name}:{edges[m].get(w, 'indirectly')})")
    for m in sorted(LEAVES & set(mods)):
        problems += [f"leaf module {m} imports {w}" for w in edges[m]]
    validation, above = f"{root.name}.{VALIDATION}", {f"{root.name}.{m}" for m in ABOVE_VALIDATION}
    for m in sorted(mods):
        if m != validation and not m.startswith(validation + ".") and m not in above:
            problems += [f"{m} imports {w}: the numerics never import the validation that checks them"
                         for w in edges[m] if w == validation or w.startswith(validation + ".")]
    for w in sorted(set(edges.get("multiscale.pipeline", {})) & stages):
        problems.append(f"the engine imports stage module {w}")
    return problems


def test_the_package_is_layered():
    assert layer_problems(PACKAGE) == []


def test_every_registered_stage_is_found_by_the_scan():
    from multiscale.registry import STAGES

    _, mods = import_graph(PACKAGE)
    found = stage_modules(mods)
    assert {s.function.__module__ for s in STAGES} == found
    assert len(found) == len(STAGES) == 6


@pytest.mark.parametrize("files, expected", [
    ({"a.py": "import pkg.b", "b.py": "def f():\n    from pkg import a"}, "import cycle: pkg.a <-> pkg.b"),
    ({"s1.py": "STAGE = Stage()\nfrom pkg import s2", "s2.py": "STAGE = Stage()"}, "stage module pkg.s1 imports pkg.s2"),
    ({"s1.py": "STAGE = Stage()\ndef run():\n    from pkg import h", "h.py": "import pkg.s2",
      "s2.py": "STAGE = Stage()"}, "stage module pkg.s1 imports pkg.s2 (s1.py:indirectly)"),
    ({"voxel.py": "def cases():\n    from pkg.validation import CaseResult", "validation.py": ""},
     "pkg.voxel imports pkg.validation"),
])
def test_the_checker_finds_what_it_forbids(tmp_path, files, expected):
    """A cycle made by a function-level import, stage-to-stage imports (direct or not) and numerics that
    import their validation are caught."""
    root = tmp_path / "pkg"
    root.mkdir()
    (root / "__init__.py").write_text("")
    for name, text in files.items():
        (root / name).write_text(textwrap.dedent(text) + "\n")
    assert any(p.startswith(expected) for p in layer_problems(root)), layer_problems(root)
