"""What a path the user gave is, in the words of an error message (a leaf: imports nothing of the package).

Examples
--------
>>> path_kind("/dev/null"), forbidden_root(Path("/proc/self/run")), forbidden_root(Path("/tmp"))
('a character device', PosixPath('/proc'), None)
"""

from __future__ import annotations

import errno
import os
import re
import stat
from pathlib import Path

__all__ = ["FORBIDDEN_ROOTS", "TIFF_SUFFIXES", "path_kind", "not_regular", "forbidden_root", "lookup_hint",
           "image_slices", "same_number"]

#: File name endings of TIFF images (any case).
TIFF_SUFFIXES = (".tif", ".tiff")

#: Kernel file systems, which hold no results (``--out``, ``--json`` under them are refused).
FORBIDDEN_ROOTS = (Path("/proc"), Path("/sys"), Path("/dev"))


def path_kind(path: str | Path) -> str:
    """What a path is, in the words an error message uses.

    Parameters
    ----------
    path : str or Path
        Any path; links are followed.

    Returns
    -------
    str
        ``"file"`` (a regular file, or a link to one), ``"directory"``, ``"missing"``, or what else
        it is: ``"a character device"``, ``"a FIFO (named pipe)"``, ``"a socket"``, ``"a block
        device"``, ``"a symlink loop"``, ``"a symlink to 'x', which does not exist"``.

    Raises
    ------
    OSError
        The path cannot be looked at (a name too long, a folder without search permission).
    """
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "a symlink loop"
        if exc.errno not in (errno.ENOENT, errno.ENOTDIR):
            raise
        try:
            return f"a symlink to '{os.readlink(path)}', which does not exist"
        except OSError:
            return "missing"
    if stat.S_ISREG(mode):
        return "file"
    if stat.S_ISDIR(mode):
        return "directory"
    kinds = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
             (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"))
    return next((words for test, words in kinds if test(mode)), "not a regular file")


def not_regular(kind: str) -> str:
    """The end of the sentence "PATH is ..." for a path that is no regular file.

    Parameters
    ----------
    kind : str
        What :func:`path_kind` said, neither ``"file"``, ``"directory"`` nor ``"missing"``.

    Returns
    -------
    str
        ``kind``, with ", not a regular file" unless it is a dangling link (which says what is missing).

    Examples
    --------
    >>> not_regular("a FIFO (named pipe)"), not_regular("a symlink to 'x', which does not exist")
    ('a FIFO (named pipe), not a regular file', "a symlink to 'x', which does not exist")
    """
    return kind if kind.startswith("a symlink to") else f"{kind}, not a regular file"


def forbidden_root(path: Path) -> Path | None:
    """The kernel file system of :data:`FORBIDDEN_ROOTS` that ``path`` lies in, or ``None``.

    Parameters
    ----------
    path : Path
        Any path (resolved here; a symlink loop raises ``RuntimeError`` or ``OSError``).

    Returns
    -------
    Path or None
    """
    resolved = path.resolve()
    return next((r for r in FORBIDDEN_ROOTS if resolved == r or r in resolved.parents), None)


def lookup_hint(exc: OSError, otherwise: str) -> str:
    """The hint for a path the file system could not look at: shorten a name that is too long,
    else ``otherwise``.

    Parameters
    ----------
    exc : OSError
        What looking at the path raised.
    otherwise : str
        The hint for any other error.

    Returns
    -------
    str
    """
    if getattr(exc, "errno", None) == errno.ENAMETOOLONG:
        return "shorten it (a file system allows at most 255 characters in one name)"
    return otherwise


def _natural_key(path: Path) -> list:
    # digits compare as numbers, so that slice_2 comes before slice_10 (unpadded numbering)
    # re.split with a group puts the runs of digits at the odd places
    return [(0, int(part), part) if k % 2 else (1, 0, part) for k, part in enumerate(re.split(r"(\d+)", path.name))]


def image_slices(folder: str | Path) -> list[Path]:
    """The 2-D TIFF slices of an image folder, in z order: its ``.tif`` / ``.tiff`` files (any case;
    hidden files, such as macOS's ``._`` copies, left out), numbers in the names compared as numbers.

    Parameters
    ----------
    folder : str or Path
        A folder of slices, one file per z, as micro-CT reconstructions and Fiji's "Image Sequence"
        export write them.

    Returns
    -------
    list of Path
        The slice files, the first one z = 0; empty when the folder holds none.

    Raises
    ------
    OSError
        The folder cannot be listed.

    Examples
    --------
    >>> sorted(["s10.tif", "s9.tif", "s010.tif"], key=lambda name: _natural_key(Path(name)))
    ['s9.tif', 's010.tif', 's10.tif']
    """
    folder = Path(folder)
    # a dangling link or a device named like a slice is listed too: left out, the image would lose a z plane
    files = [p for p in folder.iterdir() if p.suffix.lower() in TIFF_SUFFIXES and not p.name.startswith(".")
             and not p.is_dir()]
    return sorted(files, key=_natural_key)


def same_number(slices: list[Path]) -> tuple[Path, Path] | None:
    """Two slices whose names differ only in the zeros that pad their numbers (z1.tif, z01.tif): their
    order is no z order, so a folder of them holds more than one numbering.

    Parameters
    ----------
    slices : list of Path
        The folder's slices (:func:`image_slices`).

    Returns
    -------
    tuple of Path or None
        The first such pair, or None.

    Examples
    --------
    >>> same_number([Path("z1.tif"), Path("z01.tif"), Path("z2.tif")])
    (PosixPath('z1.tif'), PosixPath('z01.tif'))
    >>> same_number([Path("a1.tif"), Path("b1.tif"), Path("a10.tif")]) is None
    True
    """
    seen: dict = {}
    for path in slices:
        key = tuple(part[:2] if part[0] == 0 else part for part in _natural_key(path))  # numbers by value
        if key in seen:
            return seen[key], path
        seen[key] = path
    return None
