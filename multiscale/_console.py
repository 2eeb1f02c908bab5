"""What a run prints: progress that suits a terminal and a log file, one-line summaries, and one
line where a compiler would print dozens.

* :func:`progress` wraps a loop: a tqdm bar when stderr is a terminal, otherwise a plain
  ``logging`` line at most every :data:`INTERVAL` seconds (no ``\\r`` frames in log files).
* :func:`summary_line` turns a stage summary (a JSON-able dict) into one readable line.
* :func:`quiet_compilers` replaces the FEM JIT's build log (``INFO:root:running build_ext`` and
  the gcc command lines that dolfinx/ffcx/cffi send through distutils to the root logger) by
  one line, and announces each numba kernel module the first time it compiles (numba caches
  the machine code on disk, so both happen once per machine).
"""

from __future__ import annotations

import logging
import os
import sys
import time
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping

__all__ = ["progress", "summary_line", "quiet_compilers", "INTERVAL"]

log = logging.getLogger("multiscale")

#: Seconds between two progress lines when stderr is not a terminal (``MULTISCALE_PROGRESS_SECONDS``
#: overrides it, as for the DEM's live progress).
INTERVAL = 10.0


def _interval() -> float:
    try:
        return float(os.environ.get("MULTISCALE_PROGRESS_SECONDS", INTERVAL))
    except ValueError:
        return INTERVAL


def _is_terminal(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def progress(iterable: Iterable, desc: str, total: int | None = None, disable: bool = False) -> Iterator:
    """Iterate over ``iterable`` and show how far the loop is.

    Parameters
    ----------
    iterable : iterable
    desc : str
        What is counted, e.g. ``"lbm cells"``; starts every line.
    total : int, optional
        Number of items (default ``len(iterable)`` where it has one).
    disable : bool
        Show nothing (e.g. on MPI ranks other than 0).

    Yields
    ------
    The items of ``iterable``.

    Notes
    -----
    On a terminal: a tqdm bar that disappears when done. Otherwise a line such as
    ``lbm cells: 3 of 9 (33 %) after 41 s, about 82 s left`` at most every :data:`INTERVAL`
    seconds; a loop shorter than that prints nothing.
    """
    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)
    if disable:
        yield from iterable
        return
    if _is_terminal(sys.stderr):
        from tqdm import tqdm

        yield from tqdm(iterable, desc=desc, total=total, leave=False, file=sys.stderr)
        return
    start = last = time.monotonic()
    every, done = _interval(), 0
    for item in iterable:
        yield item
        done += 1
        now = time.monotonic()
        if now - last >= every and (total is None or done < total):
            last = now
            log.info("%s", _progress_text(desc, done, total, now - start))


def _progress_text(desc: str, done: int, total: int | None, elapsed: float) -> str:
    if not total:
        return f"{desc}: {done} done after {elapsed:.0f} s"
    left = elapsed / done * (total - done)
    return f"{desc}: {done} of {total} ({100 * done / total:.0f} %) after {elapsed:.0f} s, about {left:.0f} s left"


def _value(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return str(value).lower() if value is not None else "none"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, Mapping):
        return "(" + ", ".join(_pair(k, v) for k, v in value.items()) + ")"
    if isinstance(value, (list, tuple)):
        shown = ", ".join(_value(v) for v in value[:4])
        return f"[{shown}{', ...' if len(value) > 4 else ''}]"
    return str(value)


#: Units of the summary keys that carry one (SI; a key with ``_darcy`` in its name is in darcy)
UNITS = {"voxel_size": "m", "center": "m", "thickness": "m", "d50": "m",
         "median_mflups": "M fluid-node updates/s per rank"}
#: Names shown for summary keys whose own name is jargon
NAMES = {"median_mflups": "median LBM speed", "start_stress_ratio_xx_zz": "start sigma_xx / sigma_zz",
         "start_stress_ratio_yy_zz": "start sigma_yy / sigma_zz",
         "rotation_band_over_host": "mean rotation of the band's grains / the host's",
         "love_weber_vs_platen_max_rel_err": "Love-Weber vs platen stress (largest relative difference)",
         "euler_band_last": "chi band last", "euler_host_last": "chi host last",
         "euler_exact_band_last": "chi exact band last", "euler_exact_host_last": "chi exact host last",
         # the mean over every sampled box, 1-grain boxes to the largest: not the paper's largest-box value
         "cheeger_band_last": "cheeger band last (all box sizes)", "cheeger_host_last": "cheeger host last (all box sizes)"}


def summary_line(summary: Mapping[str, Any]) -> str:
    """One readable line of a stage summary: ``key value`` pairs, numbers to 4 digits, with the unit of a
    key that has one (:data:`UNITS`; ``_darcy`` leaves the key's name for a trailing ``D``).

    Parameters
    ----------
    summary : mapping
        A stage's JSON-able summary.

    Returns
    -------
    str

    Examples
    --------
    >>> summary_line({"cells": 4, "voxel_size": 0.00125, "band": {"center": 0.0712, "contrast": 1.306}})
    'cells 4, voxel size 0.00125 m, band (center 0.0712 m, contrast 1.306)'
    >>> summary_line({"k_band_darcy_last": [710.2, 903.4, 682.7]})
    'k band last [710.2, 903.4, 682.7] D'
    """
    return ", ".join(_pair(k, v) for k, v in summary.items())


def _pair(key: str, value: Any) -> str:
    """``key value unit`` of one summary entry (see :func:`summary_line`)."""
    unit = "D" if "_darcy" in key else UNITS.get(key)
    name = NAMES.get(key) or key.replace("_darcy", "").replace("_", " ")
    return f"{name} {_value(value)}" + (f" {unit}" if unit and value is not None and not isinstance(value, Mapping)
                                         else "")


class _JitLine(logging.Filter):
    """On the root logger: drops distutils' build log (records of the root logger itself below
    WARNING; the package's own loggers are not affected) and says once what it is."""

    said = False

    def filter(self, record: logging.LogRecord) -> bool:
        if record.name != "root" or record.levelno >= logging.WARNING:
            return True
        if not _JitLine.said and "build_ext" in record.getMessage():
            _JitLine.said = True
            cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "fenics"
            log.info("compiling finite-element kernels, once for each kind of FEM solve (cached in %s)", cache)
        return False


def _numba_listener() -> Any:
    from numba.core import event

    class Announce(event.Listener):
        """Says which kernel module numba compiles, once per module and process."""

        seen: set = set()

        def on_start(self, ev: Any) -> None:
            module = getattr(getattr(ev.data.get("dispatcher"), "py_func", None), "__module__", "") or ""
            if module.startswith("multiscale") and module not in self.seen:
                self.seen.add(module)
                log.info("compiling the numba kernels of %s, once per machine (cached on disk)", module)

        def on_end(self, ev: Any) -> None:
            pass

    return Announce()


_installed = False


def quiet_compilers() -> None:
    """Replace the FEM JIT's build log and numba's silent compile pauses by one line each (idempotent).

    Call it once from an entry point (the command line, a demo) after logging is set up; the
    lines go to the ``multiscale`` logger at INFO.
    """
    global _installed
    if _installed:
        return
    _installed = True
    logging.getLogger().addFilter(_JitLine())
    try:
        from numba.core import event
    except ImportError:  # numba missing: nothing compiles
        return
    event.register("numba:compile", _numba_listener())
