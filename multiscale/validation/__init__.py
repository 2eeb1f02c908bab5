"""Numerical validation cases: each compares a computed value with an exact or published one.

``python3 -m multiscale validate`` runs every case in :data:`CASES` and prints a
table (case, value, reference, error, pass).  A case is a function returning a
:class:`CaseResult`; the modules of this package provide them in their own ``validation_cases``
function, listed here by module name so that nothing heavy is imported until a
case runs. The lattice-Boltzmann references (sphere arrays after Zick & Homsy, the Poiseuille
slit) and cases live in :mod:`multiscale.validation._lbm_cases`; this package imports the
numerics it checks, never the reverse.
"""

from __future__ import annotations

import difflib
import importlib
import logging
import math
from dataclasses import asdict, dataclass
from typing import Callable, Sequence

from multiscale._checks import brief
from multiscale.validation._lbm_cases import (ZICK_HOMSY, UntabulatedFraction, poiseuille_reference, poiseuille_slit,
                                              sphere_array, sphere_array_level, zick_homsy_permeability)

__all__ = ["CaseResult", "CASE_MODULES", "cases", "run_cases", "format_table", "ZICK_HOMSY", "UntabulatedFraction",
           "sphere_array", "sphere_array_level", "zick_homsy_permeability", "poiseuille_slit", "poiseuille_reference"]

#: The keys of a :func:`run_cases` row that :func:`format_table` prints.
ROW_KEYS = ("case", "value", "reference", "error", "tolerance", "relative", "pass")

log = logging.getLogger(__name__)

#: Modules whose ``validation_cases()`` return ``{name: callable}``.
CASE_MODULES = ("multiscale.validation._geometry_cases", "multiscale.validation._lbm_cases",
                "multiscale.validation._upscale_cases", "multiscale.validation._blocks")


@dataclass(frozen=True)
class CaseResult:
    """One validation result.

    ``error`` is relative to ``reference`` when ``relative`` else absolute; the
    case passes when ``error <= tolerance``.

    Examples
    --------
    >>> round(CaseResult(1.02, 1.0, 0.05).error, 12)
    0.02
    >>> round(CaseResult(0.003, 0.0, 0.01, relative=False).error, 12)
    0.003
    """

    value: float
    reference: float
    tolerance: float
    relative: bool = True
    source: str = ""

    @property
    def error(self) -> float:
        diff = abs(self.value - self.reference)
        if self.relative and self.reference != 0:
            return diff / abs(self.reference)
        return diff


def cases() -> dict[str, Callable[[], CaseResult]]:
    """Every registered case, ``name -> function``, in a stable order.

    Returns
    -------
    dict of str to callable
        The cases of the modules of :data:`CASE_MODULES`, in that order; each callable takes no
        argument and returns a :class:`CaseResult`.
    """
    out: dict[str, Callable[[], CaseResult]] = {}
    for module in CASE_MODULES:
        out.update(importlib.import_module(module).validation_cases())
    return out


def run_cases(names: Sequence[str] | None = None) -> list[dict]:
    """Run cases (all by default) and return one row dict per case.

    Parameters
    ----------
    names : sequence of str, optional
        Names of the cases to run (keys of :func:`cases`); all of them when ``None`` or empty.

    Returns
    -------
    list of dict
        One row per case, in order: ``case``, the fields of its :class:`CaseResult`, ``error``
        and ``pass`` (a finite error within the tolerance).

    Raises
    ------
    multiscale.errors.PipelineError
        A name that is not a registered case (the message lists the allowed ones), or one named twice.
    """
    available = cases()
    if names:
        _check_names(list(names), list(available))
    rows = []
    for name in names or list(available):
        result = available[name]()
        error = result.error
        rows.append({"case": name, **asdict(result), "error": error,
                     "pass": bool(math.isfinite(error) and error <= result.tolerance)})
        log.debug("case %s: %s", name, rows[-1])
    return rows


def _check_names(names: list, available: list[str]) -> None:
    """Refuse a name that is no registered case, or one named twice (it would run twice, as its own row)."""
    from multiscale.errors import PipelineError

    for name in names:
        if name not in available:
            near = difflib.get_close_matches(str(name), available, n=1)
            hint = f"did you mean '{near[0]}'?" if near else "leave --cases out to run every case"
            raise PipelineError(f"--cases: unknown case '{name}'; allowed: {', '.join(available)}. Hint: {hint}")
        if names.count(name) > 1:
            raise PipelineError(f"--cases: '{name}' is named {names.count(name)} times; each case runs once. Hint: "
                                "name it once")


def format_table(rows: Sequence[dict]) -> str:
    """Plain-text table of :func:`run_cases` rows.

    Parameters
    ----------
    rows : sequence of dict
        Rows as :func:`run_cases` returns them.

    Returns
    -------
    str
        One line per case under a header, and a last line counting the cases that pass.

    Raises
    ------
    ValueError
        ``rows`` that is not a sequence of dicts, or a row without one of the keys
        :data:`ROW_KEYS`.

    Examples
    --------
    >>> row = {"case": "slit", "value": 1.001, "reference": 1.0, "error": 1e-3, "tolerance": 0.01,
    ...        "relative": True, "pass": True}
    >>> print(format_table([row]))
    case  value  reference  error     tolerance  pass
    ----  -----  ---------  --------  ---------  ----
    slit  1.001  1          1.00e-03  1.0e-02    yes
    1 of 1 cases pass
    """
    if isinstance(rows, (str, bytes, dict)) or not isinstance(rows, Sequence):
        raise ValueError(f"rows = {brief(rows)}: a {type(rows).__name__}; allowed: a sequence of dicts. Hint: pass "
                         "the list run_cases returns")
    for i, row in enumerate(rows):
        missing = [k for k in ROW_KEYS if k not in row] if isinstance(row, dict) else list(ROW_KEYS)
        if missing:
            raise ValueError(f"rows[{i}]: a {type(row).__name__} without {', '.join(map(repr, missing))}; allowed: "
                             f"dicts with the keys {', '.join(ROW_KEYS)}. Hint: pass the rows run_cases returns")
    head = ("case", "value", "reference", "error", "tolerance", "pass")
    body = [(r["case"], f"{r['value']:.6g}", f"{r['reference']:.6g}",
             f"{r['error']:.2e}{'' if r['relative'] else ' abs'}", f"{r['tolerance']:.1e}",
             "yes" if r["pass"] else "NO") for r in rows]
    widths = [max(len(str(x)) for x in col) for col in zip(head, *body)]
    lines = ["  ".join(str(x).ljust(w) for x, w in zip(line, widths)) for line in (head, *body)]
    lines.insert(1, "  ".join("-" * w for w in widths))
    passed = sum(r["pass"] for r in rows)
    lines.append(f"{passed} of {len(rows)} cases pass")
    return "\n".join(lines)
