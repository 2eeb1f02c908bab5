"""Readers of LIGGGHTS text dumps: grains (``dump custom``) and contacts (``compute pair/gran/local``).

Every problem of a file raises one ``ValueError`` (``FileNotFoundError`` for a missing file)
whose message starts with the file's path and says what is wrong with it: a path that is not a
regular file (a device, a FIFO), a truncated or non-gzip ``.gz``, a missing ``ITEM:`` section, rows
that are not numbers, no grains, ids that repeat or are below 1, NaN coordinates, radii <= 0,
contacts naming absent grains, a contact listed twice.
"""

from __future__ import annotations

import gzip
import itertools
import os
import re
import stat
import zlib
from pathlib import Path

import numpy as np

from multiscale._checks import check_record, file_name, real_array
from multiscale.dem.data import Contacts, Particles

__all__ = ["read_dump", "read_particles", "read_contacts", "CPGL_WIDTHS", "CPGL_LAYOUTS", "POSITION_TOLERANCE",
           "POSITION_COLUMNS"]


#: What ``stat`` calls a path that is neither a regular file nor a folder (a FIFO would block a reader).
_NOT_FILES = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO (named "
              "pipe)"), (stat.S_ISSOCK, "a socket"))


def _open_text(path: Path):
    """The dump as a text stream (plain, or gzip for a ``.gz`` name), or a ValueError naming the file."""
    if path.is_dir():
        raise ValueError(f"{path}: is a directory, expected a LIGGGHTS dump file")
    if not path.is_file():
        if not path.exists():
            raise FileNotFoundError(f"LIGGGHTS dump '{path}' not found")
        mode = path.stat().st_mode
        what = next((name for test, name in _NOT_FILES if test(mode)), "not a regular file")
        raise ValueError(f"{path}: exists but is {what}, not a regular file; allowed: a LIGGGHTS dump file (plain "
                         "text, or gzip as .gz). Hint: pass the dump's own path (copy a stream into a file first)")
    if path.suffix == ".gz":
        return gzip.open(path, "rt", encoding="utf-8")
    return open(path, encoding="utf-8")


def _snapshot(path: Path, timestep: int | None) -> tuple[int, list[str], list[str]]:
    """The lines of the last snapshot (or the last one at ``timestep``: a run restarted into the same
    file repeats steps), its first line's number, and the time steps the file holds, read in one
    pass that keeps at most two snapshots in memory (a dump of many snapshots, as ``dump custom``
    writes without ``*`` in its name, may be larger than memory)."""
    steps, block, first, found, number = [], None, 0, None, -1
    try:
        with _open_text(path) as f:
            for number, line in enumerate(f):
                line = line.rstrip("\n")
                if line.startswith("ITEM: TIMESTEP"):
                    block, first = [line], number
                    continue
                if block is None:
                    continue
                block.append(line)
                if len(block) == 2:  # the time step's line
                    steps.append(block[1].split()[0] if block[1].split() else block[1])
                    if timestep is not None and steps[-1] == str(timestep):
                        found = (first, block)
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
    if block is None:
        raise ValueError(f"{path}: not a LIGGGHTS dump (no 'ITEM: TIMESTEP' line"
                         f"{'; the file is empty' if number < 0 else ''})")
    if timestep is not None and found is None:
        brief = ", ".join(steps if len(steps) <= 6 else steps[:3] + ["..."] + steps[-3:])
        raise ValueError(f"{path}: no snapshot at time step {timestep}; the file holds {len(steps)} (time steps "
                         f"{brief}). Hint: source.timesteps names the ITEM: TIMESTEP values")
    first, block = found if found is not None else (first, block)
    return first, block, steps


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


def _check_timestep(timestep) -> None:
    """Refuse a ``timestep`` that is neither None nor an int (a str, a float, a bool: matched as text,
    "13500" had passed and 13500.0 had found no snapshot)."""
    integer = isinstance(timestep, (int, np.integer)) and not isinstance(timestep, (bool, np.bool_))
    if timestep is not None and not integer:
        raise ValueError(f"timestep = {timestep!r}: a {type(timestep).__name__}; allowed: an int, the ITEM: TIMESTEP "
                         "value of a snapshot, or None (the file's last). Hint: e.g. timestep=13500 (an int, not "
                         "'13500' or 13500.0)")


def read_dump(path, timestep: int | None = None) -> tuple[dict, np.ndarray, list[str]]:
    """One snapshot of a LAMMPS/LIGGGHTS text dump (plain, or gzip-compressed ``.gz``): the last, or
    the one at ``timestep``.

    Parameters
    ----------
    path : str or Path
    timestep : int, optional
        The ``ITEM: TIMESTEP`` value of the snapshot to read (default: the file's last snapshot).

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
        A ``path`` that is not a file name (str or Path), or that exists but is not a regular file (a
        device, a FIFO, a socket); a ``timestep`` that is not an int (a str, a float or a bool; the
        message names its type); anything else (see the module doc), the message starting with the
        path; no snapshot at ``timestep`` (with the steps the file holds).
    """
    file_name(path, "pass the LIGGGHTS dump's path, e.g. 'post/dump.liggghts'")
    _check_timestep(timestep)
    path = Path(path)
    first_line, block, _ = _snapshot(path, timestep)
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
            return header, _rows(path, block, i, count, columns, first_line), columns
        else:
            i += 1
    raise ValueError(f"{path}: no 'ITEM: ATOMS' or 'ITEM: ENTRIES' section in the snapshot read")


def _column(rows: np.ndarray, columns: list[str], names: list[str], path) -> np.ndarray:
    missing = [n for n in names if n not in columns]
    if missing:
        raise ValueError(f"{path}: columns {missing} missing (has {columns})")
    return rows[:, [columns.index(n) for n in names]]


#: The columns of a grain's centre that ``dump custom`` may write: wrapped, scaled to the box (what
#: ``dump atom`` writes), unwrapped (through periodic faces), scaled and unwrapped.
POSITION_COLUMNS = (("x", "y", "z"), ("xs", "ys", "zs"), ("xu", "yu", "zu"), ("xsu", "ysu", "zsu"))


def _centres(rows: np.ndarray, columns: list[str], header: dict, path) -> np.ndarray:
    """Grain centres [m] inside the box: scaled columns times the box, unwrapped ones wrapped back
    across the periodic faces (the stress and the cells see each grain once, in the box)."""
    names = next((n for n in POSITION_COLUMNS if all(c in columns for c in n)), None)
    if names is None:
        raise ValueError(f"{path}: no grain centres: columns {list(POSITION_COLUMNS[0])} missing (has {columns}); "
                         "allowed: x y z, xs ys zs, xu yu zu or xsu ysu zsu")
    x = rows[:, [columns.index(n) for n in names]]
    lo, hi = header["box_lo"], header["box_hi"]
    if names[0].startswith("xs"):
        x = lo + x * (hi - lo)
    if names[0].endswith("u"):
        wrap = header["periodic"]
        x[:, wrap] = lo[wrap] + np.mod(x[:, wrap] - lo[wrap], (hi - lo)[wrap])
    return x


def _radii(rows: np.ndarray, columns: list[str], path) -> np.ndarray:
    if "radius" in columns:
        radius = rows[:, columns.index("radius")]
        # relative only: numpy's default atol of 1e-8 would pass clay grains (radius 5e-8 m) up to 10 % apart
        agree = np.isclose(rows[:, columns.index("diameter")], 2 * radius, rtol=1e-5, atol=0) if "diameter" in columns \
            else np.ones(len(radius), bool)
        if not agree.all():
            raise ValueError(f"{path}: its diameter column is not twice its radius column (e.g. grain row "
                             f"{int(np.argmin(agree))}); allowed: one of them, or both agreeing. Hint: dump "
                             "radius alone")
        return radius
    if "diameter" in columns:
        return 0.5 * rows[:, columns.index("diameter")]
    raise ValueError(f"{path}: columns ['radius'] missing (has {columns}); allowed: radius or diameter")


def _ids(values: np.ndarray, path, what: str) -> np.ndarray:
    """Atom ids as int64: whole numbers >= 1 (LIGGGHTS numbers atoms from 1)."""
    ids = values.astype(np.int64)
    if np.any(ids != values):
        raise ValueError(f"{path}: {what} must be whole numbers, found {values[ids != values][0]!r}")
    if ids.size and ids.min() < 1:
        raise ValueError(f"{path}: {what} must be >= 1 (LIGGGHTS numbers atoms from 1), found "
                         f"{int(np.count_nonzero(ids < 1))} below, e.g. {int(ids.min())}")
    return ids


def read_particles(path, rotation=None, timestep: int | None = None) -> Particles:
    """Grains of a ``dump custom`` file with ``id x y z radius`` (and, if present, ``vx vy vz
    omegax omegay omegaz``; zero otherwise). ``diameter`` may stand for ``radius``, and scaled or
    unwrapped centres (``xs ys zs``, ``xu yu zu``, ``xsu ysu zsu``) for ``x y z``: they are put back in
    the box.

    Rows are sorted by id. ``rotation`` (N, 3) [rad], ordered by id, defaults to zero.

    Parameters
    ----------
    path : str or Path
        The dump (plain text, or gzip-compressed ``.gz``).
    rotation : array_like (N, 3), optional
        Accumulated rotation vectors [rad] of the grains, ordered by id (default: zero).
    timestep : int, optional
        The snapshot to read, by its ``ITEM: TIMESTEP`` (default: the last); an int, not a str, a
        float or a bool.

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
        See :func:`read_dump` (also a path that is not a regular file, a ``timestep`` that is not an
        int); no box, no grains, ids repeated or below 1, NaN, radii <= 0, a ``rotation`` that is
        not (N, 3) finite real numbers.
    """
    header, rows, columns = read_dump(path, timestep)
    if "box_lo" not in header:
        raise ValueError(f"{path}: no 'ITEM: BOX BOUNDS' section in the snapshot read; a particle dump needs the "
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

    rot = np.zeros((n, 3)) if rotation is None else real_array(
        "rotation", rotation, "an (N, 3) array of rotation vectors [rad]", "pass a float array, one row per grain")
    try:
        particles = Particles(ids=ids, x=_centres(rows, columns, header, path), radius=_radii(rows, columns, path),
                              v=optional(["vx", "vy", "vz"]), omega=optional(["omegax", "omegay", "omegaz"]),
                              rotation=rot, box_lo=header["box_lo"], box_hi=header["box_hi"],
                              periodic=header["periodic"])
    except ValueError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ValueError(f"{path}: {exc}") from None
    _check_inside(path, particles)
    return particles


def _check_inside(path, particles: Particles) -> None:
    """Refuse grain centres beyond a non-periodic face of the dump's box by more than their diameter:
    LIGGGHTS writes none (a fixed face loses such an atom, a shrink-wrapped one encloses it), and one
    stray row at z = 1e30 m made the specimen 1e30 m tall, its cells beyond any count."""
    slack = 2.0 * particles.radius[:, None]
    beyond = ((particles.x < particles.box_lo - slack) | (particles.x > particles.box_hi + slack)) & ~particles.periodic
    if beyond.any():
        g, axis = np.argwhere(beyond)[0]
        name = "xyz"[axis]
        raise ValueError(f"{path}: {int(beyond.any(axis=1).sum())} grain(s) lie beyond the box's non-periodic "
                         f"faces by more than their diameter, e.g. id {int(particles.ids[g])} at {name} = "
                         f"{particles.x[g, axis]:.6g} m, the box {name} [{particles.box_lo[axis]:.6g}, "
                         f"{particles.box_hi[axis]:.6g}] m; allowed: centres within the box (LIGGGHTS writes no atom "
                         "outside a non-periodic box). Hint: a lost atom or a damaged row: drop it, or write the "
                         "dump again")


#: Where ``compute pair/gran/local`` puts its values: always in this order, each keyword's values only
#: when it is given (LIGGGHTS 3.8, compute_pair_gran_local.cpp; without keywords it writes pos, vel,
#: id, force, torque, history and contactArea).
CPGL_WIDTHS = (("pos", 6), ("vel", 6), ("id", 3), ("force", 3))
#: The keyword sets whose grain ids and forces the reader looks for, the documented one first.
CPGL_LAYOUTS = (("pos", "id", "force"), ("pos", "vel", "id", "force"), ("id", "force"), ("vel", "id", "force"))
#: A contact's grain positions and the particle dump's agree to this fraction of the box (both dumps
#: write 6 significant digits, LIGGGHTS's %g).
POSITION_TOLERANCE = 2e-5


def _compute_columns(columns: list[str]) -> list[int]:
    """The compute value (1-based) each column holds: ``c_NAME[k]`` names it; without such names
    the columns are taken as values 1, 2, ... in order (``index`` and other columns: 0)."""
    named = [re.fullmatch(r"c_[^\[\]]+\[(\d+)\]", name) for name in columns]
    if not any(named):
        return list(range(1, len(columns) + 1))
    return [int(m.group(1)) if m else 0 for m in named]


def _layout_columns(layout: tuple, values: list[int]) -> dict | None:
    """File columns of the layout's pos (6, or None), ids (2), periodic flag and force (3); None when
    the file lacks one of the ids', flag's or force's values."""
    offset, at = 1, {}
    for key, width in CPGL_WIDTHS:
        if key in layout:
            at[key] = [values.index(k) if k in values else None for k in range(offset, offset + width)]
            offset += width
    if None in at["id"] + at["force"]:
        return None
    pos = at.get("pos")
    return {"pos": pos if pos and None not in pos else None, "ids": at["id"][:2], "flag": at["id"][2],
            "force": at["force"], "name": " ".join(layout)}


def _contact_grains(path, rows: np.ndarray, where: dict, particles: Particles) -> tuple:
    """Indices i, j into ``particles`` of the ids in ``where["ids"]``, or a ValueError naming the layout."""
    names = f"columns {where['ids'][0] + 1} and {where['ids'][1] + 1}"
    ids = _ids(rows[:, where["ids"]], path, f"contact grain ids ({names}, read as '{where['name']}')")
    flags = rows[:, where["flag"]]
    if not np.all((flags == 0) | (flags == 1)):
        raise ValueError(f"{path}: column {where['flag'] + 1}, the periodic flag of '{where['name']}', holds "
                         f"{float(flags[(flags != 0) & (flags != 1)][0])!r}; allowed: 0 or 1")
    order = np.argsort(particles.ids)
    sorted_ids = particles.ids[order]
    pos = np.minimum(np.searchsorted(sorted_ids, ids), len(sorted_ids) - 1)
    absent = sorted_ids[pos] != ids
    if absent.any():
        raise ValueError(f"{path}: {int(np.count_nonzero(absent.any(axis=1)))} contacts name grains that are not "
                         f"in the particle dump, e.g. id {int(ids[absent][0])} ({names}, read as '{where['name']}')")
    return order[pos[:, 0]], order[pos[:, 1]]


def _largest_offset(rows: np.ndarray, cols: list, i, j, values: np.ndarray, wrap=None) -> np.ndarray:
    """Per contact, the largest difference of the six columns ``cols`` from ``values`` of grains i and j
    (with ``wrap``, the particles whose periodic faces the differences wrap across: x = lo and x = hi
    are one place)."""
    off = [rows[:, cols[:3]] - values[i], rows[:, cols[3:]] - values[j]]
    if wrap is not None:
        off = [wrap.minimum_image(d) for d in off]
    return np.abs(np.concatenate(off, axis=1)).max(axis=1)


def _check_positions(path, rows: np.ndarray, where: dict, i, j, particles: Particles) -> dict:
    """``where`` as read, or as 'vel id force' where its columns 1-6 hold the grains' velocities (the
    same places as 'pos id force''s positions); refuse positions that are not the grains' (another
    time step's or run's particle dump)."""
    cols = where["pos"]
    scale = float(np.max(np.abs(np.concatenate([particles.box_lo, particles.box_hi]))))
    tol = POSITION_TOLERANCE * max(scale, float(np.max(particles.period)))
    off = _largest_offset(rows, cols, i, j, particles.x, particles)
    if not np.any(off > tol):
        return where
    speed = float(np.abs(particles.v).max())
    if where["name"] == "pos id force" and speed > 0 and \
            _largest_offset(rows, cols, i, j, particles.v).max() <= POSITION_TOLERANCE * speed:
        return {**where, "pos": None, "name": "vel id force"}
    raise ValueError(f"{path}: the grain positions of {int(np.count_nonzero(off > tol))} of {len(rows)} contacts "
                     f"(columns {cols[0] + 1}-{cols[-1] + 1}, read as '{where['name']}') differ from the particle "
                     f"dump's by up to {float(off.max()):.3g} m (allowed {tol:.2g}): the dumps are of other time steps "
                     "or runs (or, with 12 columns, of 'vel id force', whose velocities sit there: dump vx vy vz with "
                     "the grains to tell). Hint: dump the particles and the contacts at the same step")


def _contact_layout(path, rows: np.ndarray, columns: list[str], particles: Particles) -> tuple:
    """The layout of :data:`CPGL_LAYOUTS` whose columns hold the particle dump's grain ids, and its i, j."""
    values = _compute_columns(columns)
    candidates = [w for w in (_layout_columns(layout, values) for layout in CPGL_LAYOUTS) if w is not None]
    if not candidates:
        raise ValueError(f"{path}: no grain ids and forces among its {len(columns)} columns: compute pair/gran/local "
                         "writes pos (6 values), vel (6), id (3: two grain ids, a periodic flag), force (3), ... in "
                         "this order, so 'pos id force' needs 12 columns. Hint: compute pair/gran/local pos id "
                         "force, and dump local all 12 of its values")
    errors = []
    for where in candidates:
        try:
            return where, _contact_grains(path, rows, where, particles)
        except ValueError as exc:
            errors.append(str(exc).removeprefix(f"{path}: "))
    short = "" if candidates[0]["name"] == "pos id force" else \
        f"; 'pos id force' needs 12 columns, the file has {len(columns)}"
    raise ValueError(f"{path}: no grain ids of the particle dump where compute pair/gran/local writes them: "
                     + "; ".join(errors) + short)


def _images_in_reach(particles: Particles, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per pair of grain indices ``a``, ``b``: how many periodic images of grain b (b itself included) lie
    within 1.5 (r_a + r_b) of grain a, the most contacts the pair can have: 1 unless the box is under
    about two grain diameters across, where a grain may touch another and one of its images too."""
    d = particles.minimum_image(particles.x[b] - particles.x[a])
    axes = np.flatnonzero(particles.periodic)
    shifts = np.array(list(itertools.product((-1, 0, 1), repeat=len(axes))), dtype=float)  # (3^k, k); (1, 0)
    offsets = np.zeros((len(shifts), 3))
    offsets[:, axes] = shifts * particles.period[axes]
    distance = np.linalg.norm(d[:, None, :] + offsets[None], axis=2)
    return np.count_nonzero(distance <= 1.5 * (particles.radius[a] + particles.radius[b])[:, None], axis=1)


def _check_listed_once(path, i: np.ndarray, j: np.ndarray, particles: Particles, step: int) -> None:
    """Refuse contacts (grain indices ``i``, ``j``) that list a grain pair more often than its grains can
    touch (:func:`_images_in_reach`: once, in a box of more than two grain diameters), as i-j and j-i or
    as the same row again: compute pair/gran/local writes each contact once, and a contact counted
    twice doubles its share of the stress without a word."""
    keys = np.minimum(i, j).astype(np.int64) * particles.n + np.maximum(i, j)  # < n^2 <= 1e16: no wrap
    pairs, first, counts = np.unique(keys, return_index=True, return_counts=True)
    many = np.flatnonzero(counts > 1)
    over = many[counts[many] > _images_in_reach(particles, i[first[many]], j[first[many]])]
    if not over.size:
        return
    both = np.unique(keys * 2 + (i > j))  # a pair written in both directions holds two of these
    reversed_ = int(np.count_nonzero(np.isin(pairs[over] * 2, both) & np.isin(pairs[over] * 2 + 1, both)))
    rows = np.flatnonzero(keys == pairs[over[0]])[:2]
    a, b = particles.ids[i[rows[0]]], particles.ids[j[rows[0]]]
    raise ValueError(f"{path}: {over.size} of {pairs.size} grain pairs are listed more than once at time step "
                     f"{step} ({reversed_} both as i-j and as j-i, {over.size - reversed_} as the same pair again), "
                     f"e.g. ids {int(a)} and {int(b)} in entries {rows[0] + 1} and {rows[1] + 1}; allowed: each "
                     "contact once (the pair i-j, not also j-i), as compute pair/gran/local writes it (twice only "
                     "where the grains touch across a periodic face too, in a box of under two grain diameters). "
                     "Hint: drop the repeated rows (a pair counted twice doubles its share of the stress); a dump "
                     "merged from two files, or written in both directions, lists them twice")


def read_contacts(path, particles: Particles, timestep: int | None = None) -> Contacts:
    """Contacts of a ``dump local`` of ``compute pair/gran/local``.

    The values are found where LIGGGHTS writes them (:data:`CPGL_WIDTHS`): pos (x1 y1 z1 x2 y2 z2),
    vel, id (id1 id2 periodic), force (fx fy fz, on grain 1), ...; the keyword sets of
    :data:`CPGL_LAYOUTS` are tried in turn ("pos id force" first; "pos vel id force" is what the
    compute writes without keywords) and the one whose id columns name the particle dump's grains is
    read. Columns named ``c_NAME[k]`` are value k of the compute, so a dump of some of its values, in
    any order, is read too. Where the positions are dumped they must be the grains' (the same time
    step). Each contact is listed once (the pair i-j, not also j-i), as the compute writes it; a pair
    is listed twice only where its grains touch directly and across a periodic face (a box under two
    grain diameters wide). The branch vector from 1 to 2 takes the minimum image across periodic faces.

    Parameters
    ----------
    path : str or Path
        The ``dump local`` file (plain text, or gzip-compressed ``.gz``).
    particles : Particles
        The grains of the same snapshot (from :func:`read_particles`), whose ids the contacts name.
    timestep : int, optional
        The snapshot to read, by its ``ITEM: TIMESTEP`` (default: the last).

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
        ``particles`` that is not a :class:`Particles` (e.g. the particle dump's path); see
        :func:`read_dump`; also no columns of ids and forces, no contacts, ids of absent grains
        (in every layout tried), a grain pair listed more than once (i-j and j-i, or one row twice;
        the message names the time step and how many pairs; a pair whose grains touch across a
        periodic face too, in a box under two grain diameters wide, may be listed once per contact),
        positions that are not the grains'.
    """
    if isinstance(particles, (str, os.PathLike)):  # a plausible mistake: the particle dump's name, not its grains
        hint = f"pass read_particles({str(particles)!r}), the grains that dump holds"
    else:
        hint = "pass the grains of the same snapshot, read_particles(particle_dump)"
    check_record("particles", particles, Particles, hint)
    header, rows, columns = read_dump(path, timestep)
    if len(rows) == 0:
        raise ValueError(f"{path}: holds no contacts ('ITEM: NUMBER OF ENTRIES' is 0), so no stress can be "
                         "computed; leave source.contacts out instead")
    where, (i, j) = _contact_layout(path, rows, columns, particles)
    _check_listed_once(path, i, j, particles, header["timestep"])
    branch = particles.minimum_image(particles.x[j] - particles.x[i])
    crossed = np.zeros(len(rows), dtype=bool)
    where = _check_positions(path, rows, where, i, j, particles) if where["pos"] is not None else where
    if where["pos"] is not None:
        pos = where["pos"]
        crossed = np.any(np.abs(rows[:, pos[3:]] - rows[:, pos[:3]] - branch) > 1e-9 + 1e-6 * particles.period,
                         axis=1)
    return Contacts(i=i, j=j, force=rows[:, where["force"]], branch=branch,
                    periodic=(rows[:, where["flag"]] != 0) | crossed)
