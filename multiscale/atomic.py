"""Atomic file writing: every file goes through one temporary-file-then-rename helper.

A reader (or a run killed half-way) sees either the old file or the whole new one, never a
half-written file. The temporary file lies in the destination's folder (a rename within one file
system is atomic), is flushed to disk before the rename, and is removed when writing fails (disk
full, read-only folder), leaving the old file untouched. New files get the usual permissions,
``0o666`` less the process umask (``tempfile.mkstemp`` would make them ``0o600``).

Example
-------
>>> import json, pathlib, tempfile
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> write_json_atomic(folder / "a.json", {"k": 1})
>>> json.loads((folder / "a.json").read_text())
{'k': 1}
>>> sorted(p.name for p in folder.iterdir())   # no temporary file left
['a.json']
"""

from __future__ import annotations

import json
import os
import uuid
from pathlib import Path
from typing import IO, Any, Callable

__all__ = ["write_atomic", "write_bytes_atomic", "write_text_atomic", "write_json_atomic", "write_npz_atomic",
           "json_text"]


def write_atomic(path: str | Path, write: Callable[[IO[bytes]], Any]) -> None:
    """Write ``path`` through ``write(f)`` on a temporary binary file, then rename it into place.

    Parameters
    ----------
    path : str or Path
        Destination; its folder must exist.
    write : callable
        Called with the open temporary file (binary mode); what it writes becomes the file.

    Raises
    ------
    OSError
        Whatever the file system raised (the temporary file is removed, ``path`` is unchanged).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`write_atomic`).

    Parameters
    ----------
    path : str or Path
        Destination; its folder must exist.
    data : bytes
        The file's whole content.
    """
    write_atomic(path, lambda f: f.write(data))


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`write_atomic`).

    Parameters
    ----------
    path : str or Path
        Destination, as for :func:`write_bytes_atomic`.
    text : str
        The whole content; it is written encoded as UTF-8.
    """
    write_bytes_atomic(path, text.encode("utf-8"))


def json_text(data: Any) -> str:
    """The JSON text every multiscale file uses: indented, keys sorted, newline-terminated.

    Parameters
    ----------
    data : object
        Anything :func:`json.dumps` accepts.

    Returns
    -------
    str
        The JSON text (two-space indent, sorted keys, a final newline).

    Raises
    ------
    TypeError
        ``data`` holds an object JSON cannot encode (raised by :func:`json.dumps`).

    Examples
    --------
    >>> print(json_text({"b": 1, "a": [2.5, None]}), end="")
    {
      "a": [
        2.5,
        null
      ],
      "b": 1
    }
    """
    return json.dumps(data, indent=2, sort_keys=True) + "\n"


def write_json_atomic(path: str | Path, data: Any) -> None:
    """Write ``data`` as JSON (:func:`json_text`) to ``path`` atomically.

    Parameters
    ----------
    path : str or Path
        The JSON file to (re)write; its folder must exist.
    data : object
        What :func:`json_text` formats (anything :func:`json.dumps` accepts); keys are sorted, so
        equal data give byte-identical files.
    """
    write_text_atomic(path, json_text(data))


def write_npz_atomic(path: str | Path, *, compressed: bool = False, **arrays: Any) -> None:
    """Write numpy arrays to an ``.npz`` archive atomically (``np.savez`` or ``np.savez_compressed``).

    Parameters
    ----------
    path : str or Path
        Destination (keep the ``.npz`` suffix: it is written as given); its folder must exist.
    compressed : bool
        Use ``np.savez_compressed`` instead of ``np.savez``.
    **arrays : array_like
        The archive's arrays, by name.
    """
    import numpy as np

    save = np.savez_compressed if compressed else np.savez
    write_atomic(path, lambda f: save(f, **arrays))
