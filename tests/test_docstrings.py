"""Every public function of the package documents itself in numpydoc sections, and the examples in
the docstrings run (doctest).

Public: a function or method whose name has no leading underscore, defined in a module whose name
has none, or re-exported by its package's ``__all__`` (``multiscale.lbm.permeability`` lives in
``lbm/_solver.py``). Compiled numba kernels are internal and not counted. The rule follows the
numpydoc standard (https://numpydoc.readthedocs.io/en/latest/format.html): a ``Parameters``
section when the function takes arguments, ``Returns`` (or ``Yields``) when it returns a value,
``Raises`` when its own body raises.
"""

from __future__ import annotations

import ast
import doctest
import importlib
import inspect
import pkgutil
import textwrap

import numpy as np
import pytest

import multiscale


def _modules() -> list:
    names = [m.name for m in pkgutil.walk_packages(multiscale.__path__, "multiscale.")
             if "_generated" not in m.name and not m.name.endswith("__main__")]
    return [importlib.import_module(n) for n in sorted(names)]


def _exported(module) -> set:
    package = importlib.import_module(module.__name__.rpartition(".")[0]) if "." in module.__name__ else None
    return set(getattr(package, "__all__", ())) | set(getattr(module, "__all__", ()))


def _public_functions() -> list:
    out, seen = [], set()
    for module in _modules():
        private_module = module.__name__.rpartition(".")[2].startswith("_") and not module.__name__.endswith("__init__")
        exported = _exported(module)
        for name, obj in vars(module).items():
            if name.startswith("_") or (private_module and name not in exported):
                continue
            if inspect.isfunction(obj) and obj.__module__ == module.__name__:
                candidates = [(f"{module.__name__}.{name}", obj)]
            elif inspect.isclass(obj) and obj.__module__ == module.__name__:
                candidates = [(f"{module.__name__}.{name}.{m}", f) for m, f in vars(obj).items()
                              if not m.startswith("_") and inspect.isfunction(f)]
            else:
                continue
            for qualname, func in candidates:
                if id(func) not in seen:
                    seen.add(id(func))
                    out.append((qualname, func))
    return out


def _needs(func) -> set:
    """The sections numpydoc asks of ``func``, from its signature and its own body."""
    source = textwrap.dedent(inspect.getsource(func))
    tree = ast.parse(source).body[0]
    needs = set()
    params = [p for p in inspect.signature(func).parameters if p not in ("self", "cls")]
    if params:
        needs.add("Parameters")

    def own(node):  # statements of the function itself, not of functions nested in it
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
                continue
            yield child
            yield from own(child)

    nodes = list(own(tree))
    if any(isinstance(n, (ast.Yield, ast.YieldFrom)) for n in nodes):
        needs.add("Yields")
    elif any(isinstance(n, ast.Return) and n.value is not None and not (
            isinstance(n.value, ast.Constant) and n.value.value is None) for n in nodes):
        needs.add("Returns")
    if any(isinstance(n, ast.Raise) and n.exc is not None for n in nodes):
        needs.add("Raises")
    return needs


def _sections(doc: str) -> set:
    lines = inspect.cleandoc(doc).splitlines()
    return {a.strip() for a, b in zip(lines, lines[1:]) if b.strip() and set(b.strip()) == {"-"}
            and len(b.strip()) >= len(a.strip()) > 0}


def test_public_functions_have_numpydoc_sections():
    missing = []
    for qualname, func in _public_functions():
        doc = func.__doc__ or ""
        if not doc.strip():
            missing.append(f"{qualname}: no docstring")
            continue
        lack = _needs(func) - _sections(doc)
        if lack:
            missing.append(f"{qualname}: no {', '.join(sorted(lack))}")
    assert not missing, f"{len(missing)} public functions lack numpydoc sections:\n" + "\n".join(missing)


def test_docstring_examples_run():
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    examples = 0
    for module in _modules():
        for test in finder.find(module, extraglobs={"np": np}):
            examples += len(test.examples)
            runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} docstring examples failed (see above)"
    # the examples are part of the documentation: losing them (a renamed module, a broken finder) fails
    assert examples >= 150, f"only {examples} docstring examples found"
