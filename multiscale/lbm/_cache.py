"""A file on disk for generated numba kernels, so that ``cache=True`` keeps their machine code.

numba caches a function's machine code next to its source file (``__pycache__``), or in the
user-wide cache when that folder is read-only, or under ``NUMBA_CACHE_DIR`` when set; code
built with ``exec`` from a string has no file, so it is compiled again in every process (10-30 s
for the TRT kernels). :func:`load_generated` writes the generated source once into a per-user
folder -- ``$MULTISCALE_CACHE_DIR``, else ``$XDG_CACHE_HOME/multiscale/kernels``
(``~/.cache/multiscale/kernels``), else ``<tmp>/multiscale-kernels-<uid>`` -- named by the hash
of its text, and executes it from there.
This module never writes into the package, so a read-only install (site-packages owned by root) works
the same. A folder is used only if this user owns it and nobody else may write to it, and the
code executed is always the string generated in this process, never the file's contents.
"""

from __future__ import annotations

import hashlib
import logging
import os
import stat
import sys
import tempfile
import types
from pathlib import Path

import numba as nb

from multiscale.atomic import write_text_atomic

__all__ = ["cache_root", "load_generated", "jit"]

log = logging.getLogger(__name__)

#: Environment variable naming the folder of the generated kernels.
ENV = "MULTISCALE_CACHE_DIR"


def _uid() -> int:
    return os.getuid() if hasattr(os, "getuid") else -1


def _candidates() -> list[Path]:
    out = []
    if os.environ.get(ENV):
        out.append(Path(os.environ[ENV]))
    xdg = os.environ.get("XDG_CACHE_HOME")
    try:
        out.append((Path(xdg) if xdg else Path.home() / ".cache") / "multiscale" / "kernels")
    except RuntimeError:  # no home directory
        pass
    # directly in the temporary folder: a parent made by another user could swap the folder
    out.append(Path(tempfile.gettempdir()) / f"multiscale-kernels-{_uid()}")
    return out


def _private(path: Path) -> bool:
    """Create ``path`` (mode 0700) if needed; True if this user owns it and only this user may write."""
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
        info = path.stat()
    except OSError:
        return False
    if hasattr(os, "getuid") and info.st_uid != _uid():
        return False
    return not info.st_mode & (stat.S_IWGRP | stat.S_IWOTH) and os.access(path, os.W_OK | os.X_OK)


def cache_root() -> Path | None:
    """The first usable folder for generated kernels, or None if there is none.

    Returns
    -------
    pathlib.Path or None
        ``$MULTISCALE_CACHE_DIR``, ``$XDG_CACHE_HOME/multiscale/kernels`` (default
        ``~/.cache/multiscale/kernels``) or ``<tmp>/multiscale-kernels-<uid>``: the first that
        exists or can be created, is owned by this user and is writable by nobody else.
    """
    for path in _candidates():
        if _private(path):
            return path
    return None


def _write_once(path: Path, source: str) -> None:
    """Write ``source`` to ``path`` unless it holds it already (a rewrite would change the file's
    time stamp and so invalidate numba's cache); atomic, so concurrent ranks are safe."""
    if path.is_file() and path.read_text() == source:
        return
    write_text_atomic(path, source)


def load_generated(name: str, source: str) -> dict:
    """Execute generated Python ``source`` from a file of the kernel cache; its namespace.

    Parameters
    ----------
    name : str
        Stem of the file; the file is ``<cache_root>/<name>_<sha256[:16]>.py``.
    source : str
        Module text; it must import what it uses.

    Returns
    -------
    dict
        The namespace of the module ``multiscale.lbm._generated_<name>`` (registered in
        ``sys.modules``). Its functions carry the file's name (``co_filename``), so numba can cache
        them; without a usable folder they carry ``<name>`` and are compiled per process.
    """
    digest = hashlib.sha256(source.encode()).hexdigest()[:16]
    root = cache_root()
    filename = f"<{name}>"
    if root is not None:
        path = root / f"{name}_{digest}.py"
        try:
            _write_once(path, source)
            filename = str(path)
        except OSError as exc:
            log.info("lbm: cannot write the generated kernels to %s (%s); compiling them per process", path, exc)
    else:
        log.info("lbm: no writable cache folder (set %s); compiling the generated kernels per process", ENV)
    # a module in sys.modules, not a bare namespace: numba records the functions' module and, when
    # it loads their machine code from the cache in a later process, imports it by that name
    module = types.ModuleType(f"multiscale.lbm._generated_{name}")
    module.__file__ = filename
    exec(compile(source, filename, "exec"), module.__dict__)  # noqa: S102 - our own generated text
    sys.modules[module.__name__] = module
    return module.__dict__


def jit(**options):
    """Decorator: ``numba.njit(cache=True, **options)``, or without the cache where numba finds no
    writable cache folder for the function (it would raise at decoration).

    Parameters
    ----------
    **options
        Passed to :func:`numba.njit` (e.g. ``parallel=True``, ``fastmath=True``).

    Returns
    -------
    callable
        The decorator: it takes a Python function and returns its numba dispatcher.
    """
    def decorate(func):
        try:
            return nb.njit(cache=True, **options)(func)
        except RuntimeError as exc:
            log.info("lbm: numba cannot cache %s (%s); it is compiled per process", func.__name__, exc)
            return nb.njit(cache=False, **options)(func)

    return decorate
