"""Readers of LIGGGHTS text dumps: grains (``dump custom``) and contacts (``compute pair/gran/local``).

Every problem of a file raises one ``ValueError`` (``FileNotFoundError`` for a missing file)
whose message starts with the file's path and says what is wrong with it: a truncated or
non-gzip ``.gz``, a missing ``ITEM:`` section, rows that are not numbers, no grains, ids
that repeat or are below 1, NaN coordinates, radii <= 0, contacts naming absent grains.
"""

from __future__ import annotations

import gzip
import zlib
from pathlib import Path

import numpy as np

from multiscale.dem.data import Contacts, Particles

__all__ = ["read_dump", "read_particles", "read_contacts"]


def _lines(path: Path) -> list[str]:
    """The text lines of a plain or gzip-compressed dump, or a ValueError naming the file."""
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, expected a LIGGGHTS dump file")
    if not path.is_file():
        raise FileNotFoundError(f"LIGGGHTS dump '{path}' not found")
    try:
        if path.suffix == ".gz":
            with gzip.open(path, "rt", encoding="utf-8") as f:
                return f.read().splitlines()
        return path.read_text(encoding="utf-8").splitlines()
    except EOFError:
        raise ValueError(f"{path}: the gzip file is truncated (it ends before its compressed stream does); "
                         "was it still being written or copied?") from None
    except (gzip.BadGzipFile, zlib.error) as exc:
        if str(exc).startswith("Not a gzipped file"):
            raise ValueError(f"{path}: not a valid gzip file ({exc}); a name ending in .gz must hold gzip data "
                             "(rename a plain text dump without .gz)") from None
        raise ValueError(f"{path}: corrupt gzip data ({exc}); the file was damaged while written or copied") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text dump (byte {exc.start} is not UTF-8 text); LIGGGHTS binary "
                         "dumps are not read") from None


def _integer(path: Path, block: list[str], i: int, what: str) -> int:
    try:
        return int(block[i].split()[0])
    except (IndexError, ValueError):
        got = repr(block[i]) if i < len(block) else "the end of the file"
        raise ValueError(f"{path}: expected the {what} (an integer) after {block[i - 1]!r}, found {got}") from None


def _box(path: Path, block: list[str], i: int) -> dict:
    item = block[i]
    tokens = item.split()[3:]
    if any(t in ("xy", "xz", "yz") for t in tokens):
        raise ValueError(f"{path}: a triclinic box ({item!r}); only orthogonal boxes are read")
    try:
        bounds = np.array([[float(v) for v in block[i + 1 + d].split()[:2]] for d in range(3)])
    except (IndexError, ValueError):
        raise ValueError(f"{path}: 'ITEM: BOX BOUNDS' must be followed by three lines 'lo hi'") from None
    if bounds.shape != (3, 2) or not np.all(np.isfinite(bounds)):
        raise ValueError(f"{path}: 'ITEM: BOX BOUNDS' must be followed by three lines of two finite numbers")
    flags = tokens[-3:] if len(tokens) >= 3 else []
    return {"box_lo": bounds[:, 0], "box_hi": bounds[:, 1],
            "periodic": np.array([f == "pp" for f in flags] if flags else [False] * 3)}


def _rows(path: Path, block: list[str], i: int, count: int, columns: list[str], first_line: int) -> np.ndarray:
    text = block[i + 1:i + 1 + count]
    if len(text) < count:
        raise ValueError(f"{path}: 'ITEM: NUMBER OF ...' says {count} rows, the file ends after {len(text)} "
                         "(truncated?)")
    try:
        rows = np.loadtxt(text, ndmin=2) if count else np.zeros((0, len(columns)))
    except ValueError as exc:
        raise ValueError(f"{path}: rows after line {first_line + i + 1} are not all numbers ({exc})") from None
    if rows.shape != (count, len(columns)):
        raise ValueError(f"{path}: expected {count} rows of {len(columns)} columns ({' '.join(columns)}), "
                         f"read {rows.shape[0]} rows of {rows.shape[1]}")
    if not np.all(np.isfinite(rows)):
        bad = int(np.count_nonzero(~np.isfinite(rows).all(axis=1)))
        raise ValueError(f"{path}: {bad} of {count} rows hold NaN or infinite values; allowed: finite numbers")
    return rows


def read_dump(path) -> tuple[dict, np.ndarray, list[str]]:
    """The last snapshot of a LAMMPS/LIGGGHTS text dump (plain, or gzip-compressed ``.gz``).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    header : dict
        ``timestep``; ``box_lo`` (3,), ``box_hi`` (3,), ``periodic`` (3,) bool when the
        snapshot has an ``ITEM: BOX BOUNDS`` section.
    rows : (N, C) float64 ndarray
    columns : list of str
        Column names from the ``ITEM: ATOMS`` / ``ITEM: ENTRIES`` line.

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Anything else (see the module doc), the message starting with the path.
    """
    path = Path(path)
    lines = _lines(path)
    starts = [i for i, line in enumerate(lines) if line.startswith("ITEM: TIMESTEP")]
    if not starts:
        raise ValueError(f"{path}: not a LIGGGHTS dump (no 'ITEM: TIMESTEP' line"
                         f"{'; the file is empty' if not lines else ''})")
    block = lines[starts[-1]:]
    header: dict = {"timestep": _integer(path, block, 1, "time step")}
    i, count = 2, None
    while i < len(block):
        item = block[i]
        if item.startswith("ITEM: NUMBER OF"):
            count = _integer(path, block, i + 1, "row count")
            i += 2
        elif item.startswith("ITEM: BOX BOUNDS"):
            header.update(_box(path, block, i))
            i += 4
        elif item.startswith("ITEM: ATOMS") or item.startswith("ITEM: ENTRIES"):
            if count is None:
                raise ValueError(f"{path}: no 'ITEM: NUMBER OF ATOMS/ENTRIES' line before {item.split(':')[1]!r}")
            columns = item.split()[2:]
            return header, _rows(path, block, i, count, columns, starts[-1]), columns
        else:
            i += 1
    raise ValueError(f"{path}: no 'ITEM: ATOMS' or 'ITEM: ENTRIES' section in the last snapshot")


def _column(rows: np.ndarray, columns: list[str], names: list[str], path) -> np.ndarray:
    missing = [n for n in names if n not in columns]
    if missing:
        raise ValueError(f"{path}: columns {missing} missing (has {columns})")
    return rows[:, [columns.index(n) for n in names]]


def _ids(values: np.ndarray, path, what: str) -> np.ndarray:
    """Atom ids as int64: whole numbers >= 1 (LIGGGHTS numbers atoms from 1)."""
    ids = values.astype(np.int64)
    if np.any(ids != values):
        raise ValueError(f"{path}: {what} must be whole numbers, found {values[ids != values][0]!r}")
    if ids.size and ids.min() < 1:
        raise ValueError(f"{path}: {what} must be >= 1 (LIGGGHTS numbers atoms from 1), found "
                         f"{int(np.count_nonzero(ids < 1))} below, e.g. {int(ids.min())}")
    return ids


def read_particles(path, rotation=None) -> Particles:
    """Grains of a ``dump custom`` file with ``id x y z radius`` (and, if present, ``vx vy vz
    omegax omegay omegaz``; zero otherwise).

    Rows are sorted by id. ``rotation`` (N, 3) [rad], ordered by id, defaults to zero.

    Parameters
    ----------
    path : str or Path
        The dump (plain text, or gzip-compressed ``.gz``); its last snapshot is read.
    rotation : array_like (N, 3), optional
        Accumulated rotation vectors [rad] of the grains, ordered by id (default: zero).

    Returns
    -------
    Particles
        The grains sorted by id: centres [m], radii [m], velocities [m/s], angular velocities
        [rad/s], the dump's box [m] and its periodic flags (``pp`` bounds).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        See :func:`read_dump`; also no box, no grains, ids repeated or below 1, NaN, radii <= 0.
    """
    header, rows, columns = read_dump(path)
    if "box_lo" not in header:
        raise ValueError(f"{path}: no 'ITEM: BOX BOUNDS' section in the last snapshot; a particle dump needs the "
                         "box (dump custom writes it)")
    if len(rows) == 0:
        raise ValueError(f"{path}: holds no grains ('ITEM: NUMBER OF ATOMS' is 0)")
    ids = _ids(_column(rows, columns, ["id"], path)[:, 0], path, "atom ids")
    order = np.argsort(ids, kind="stable")
    ids, rows = ids[order], rows[order]
    repeated = np.unique(ids[1:][ids[1:] == ids[:-1]])
    if repeated.size:
        raise ValueError(f"{path}: repeated atom ids ({repeated.size} of them occur more than once, e.g. "
                         f"{repeated[:5].tolist()}); each grain needs its own id")
    get = lambda names: _column(rows, columns, names, path)  # noqa: E731
    n = len(rows)

    def optional(names: list[str]) -> np.ndarray:  # velocities are not needed downstream
        return get(names) if all(c in columns for c in names) else np.zeros((n, 3))

    rot = np.zeros((n, 3)) if rotation is None else np.asarray(rotation, dtype=float)
    try:
        return Particles(ids=ids, x=get(["x", "y", "z"]), radius=get(["radius"])[:, 0],
                         v=optional(["vx", "vy", "vz"]), omega=optional(["omegax", "omegay", "omegaz"]),
                         rotation=rot, box_lo=header["box_lo"], box_hi=header["box_hi"], periodic=header["periodic"])
    except ValueError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ValueError(f"{path}: {exc}") from None


def read_contacts(path, particles: Particles) -> Contacts:
    """Contacts of a ``dump local`` of ``compute pair/gran/local pos id force``.

    Expected columns (in this order): x1 y1 z1 x2 y2 z2, id1 id2 periodic, fx fy fz (force on
    grain 1). The branch vector from 1 to 2 takes the minimum image across periodic faces.

    Parameters
    ----------
    path : str or Path
        The ``dump local`` file (plain text, or gzip-compressed ``.gz``); its last snapshot is read.
    particles : Particles
        The grains of the same snapshot (from :func:`read_particles`), whose ids the contacts name.

    Returns
    -------
    Contacts
        Indices into ``particles``, force on grain 1 [N], branch vectors [m] (minimum image), and
        whether each contact crosses a periodic face (its flag, or positions that disagree with
        the branch).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        See :func:`read_dump`; also fewer than 12 columns, no contacts, ids of absent grains.
    """
    _, rows, _ = read_dump(path)
    if rows.shape[1] < 12:
        raise ValueError(f"{path}: a contact dump needs 12 columns (pos, id, force), has {rows.shape[1]}")
    if len(rows) == 0:
        raise ValueError(f"{path}: holds no contacts ('ITEM: NUMBER OF ENTRIES' is 0), so no stress can be "
                         "computed; leave source.contacts out instead")
    ids = _ids(rows[:, 6:8], path, "contact grain ids (columns 7 and 8)")
    order = np.argsort(particles.ids)
    sorted_ids = particles.ids[order]
    pos = np.minimum(np.searchsorted(sorted_ids, ids), len(sorted_ids) - 1)
    absent = sorted_ids[pos] != ids
    if absent.any():
        raise ValueError(f"{path}: {int(np.count_nonzero(absent.any(axis=1)))} contacts name grains that are not "
                         f"in the particle dump, e.g. id {int(ids[absent][0])}")
    i, j = order[pos[:, 0]], order[pos[:, 1]]
    branch = particles.x[j] - particles.x[i]
    period = particles.period
    for d in range(3):
        if particles.periodic[d]:
            branch[:, d] -= np.rint(branch[:, d] / period[d]) * period[d]
    crossed = np.any(np.abs(rows[:, 3:6] - rows[:, 0:3] - branch) > 1e-9 + 1e-6 * period, axis=1)
    return Contacts(i=i, j=j, force=rows[:, 9:12], branch=branch, periodic=(rows[:, 8] != 0) | crossed)
