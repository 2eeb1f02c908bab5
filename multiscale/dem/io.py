"""Readers of LIGGGHTS text dumps: grains (``dump custom``) and contacts (``compute pair/gran/local``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from multiscale.dem.data import Contacts, Particles

__all__ = ["read_dump", "read_particles", "read_contacts"]


def read_dump(path) -> tuple[dict, np.ndarray, list[str]]:
    """The last snapshot of a LAMMPS/LIGGGHTS text dump (plain, or gzip-compressed ``.gz``).

    Returns
    -------
    header : dict
        ``timestep``, ``box_lo`` (3,), ``box_hi`` (3,), ``periodic`` (3,) bool.
    rows : (N, C) float64 ndarray
    columns : list of str
        Column names from the ``ITEM: ATOMS`` / ``ITEM: ENTRIES`` line.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"LIGGGHTS dump '{path}' not found")
    if path.suffix == ".gz":
        import gzip

        with gzip.open(path, "rt") as f:
            lines = f.read().splitlines()
    else:
        lines = path.read_text().splitlines()
    starts = [i for i, line in enumerate(lines) if line.startswith("ITEM: TIMESTEP")]
    if not starts:
        raise ValueError(f"{path}: not a LIGGGHTS dump (no 'ITEM: TIMESTEP' line)")
    block = lines[starts[-1]:]
    header: dict = {"timestep": int(block[1])}
    i = 2
    count = 0
    while i < len(block):
        item = block[i]
        if item.startswith("ITEM: NUMBER OF"):
            count = int(block[i + 1])
            i += 2
        elif item.startswith("ITEM: BOX BOUNDS"):
            flags = item.split()[3:6]
            bounds = np.array([[float(v) for v in block[i + 1 + d].split()[:2]] for d in range(3)])
            header.update(box_lo=bounds[:, 0], box_hi=bounds[:, 1],
                          periodic=np.array([f == "pp" for f in flags] if flags else [False] * 3))
            i += 4
        elif item.startswith("ITEM: ATOMS") or item.startswith("ITEM: ENTRIES"):
            columns = item.split()[2:]
            text = "\n".join(block[i + 1:i + 1 + count])
            rows = np.loadtxt(text.splitlines(), ndmin=2) if count else np.zeros((0, len(columns)))
            if rows.shape != (count, len(columns)):
                raise ValueError(f"{path}: expected {count} rows of {len(columns)} columns, read {rows.shape}")
            return header, rows, columns
        else:
            i += 1
    raise ValueError(f"{path}: no 'ITEM: ATOMS' or 'ITEM: ENTRIES' section in the last snapshot")


def _column(rows: np.ndarray, columns: list[str], names: list[str], path) -> np.ndarray:
    missing = [n for n in names if n not in columns]
    if missing:
        raise ValueError(f"{path}: columns {missing} missing (has {columns})")
    return rows[:, [columns.index(n) for n in names]]


def read_particles(path, rotation=None) -> Particles:
    """Grains of a ``dump custom`` file with ``id x y z radius`` (and, if present, ``vx vy vz
    omegax omegay omegaz``; zero otherwise).

    Rows are sorted by id. ``rotation`` (N, 3) [rad], ordered by id, defaults to zero.
    """
    header, rows, columns = read_dump(path)
    order = np.argsort(_column(rows, columns, ["id"], path)[:, 0])
    rows = rows[order]
    get = lambda names: _column(rows, columns, names, path)  # noqa: E731
    n = len(rows)

    def optional(names: list[str]) -> np.ndarray:  # velocities are not needed downstream
        return get(names) if all(c in columns for c in names) else np.zeros((n, 3))

    rot = np.zeros((n, 3)) if rotation is None else np.asarray(rotation, dtype=float)
    return Particles(ids=get(["id"])[:, 0].astype(np.int64), x=get(["x", "y", "z"]), radius=get(["radius"])[:, 0],
                     v=optional(["vx", "vy", "vz"]), omega=optional(["omegax", "omegay", "omegaz"]), rotation=rot,
                     box_lo=header["box_lo"], box_hi=header["box_hi"], periodic=header["periodic"])


def read_contacts(path, particles: Particles) -> Contacts:
    """Contacts of a ``dump local`` of ``compute pair/gran/local pos id force``.

    Expected columns (in this order): x1 y1 z1 x2 y2 z2, id1 id2 periodic, fx fy fz (force on
    grain 1). The branch vector from 1 to 2 takes the minimum image across periodic faces.
    """
    header, rows, columns = read_dump(path)
    if rows.shape[1] < 12:
        raise ValueError(f"{path}: a contact dump needs 12 columns (pos, id, force), has {rows.shape[1]}")
    ids = rows[:, 6:8].astype(np.int64)
    index = np.full(int(particles.ids.max()) + 1, -1, dtype=np.int64)
    index[particles.ids] = np.arange(particles.n)
    if ids.size and (ids.max() >= len(index) or (index[ids] < 0).any()):
        raise ValueError(f"{path}: contacts name grains that are not in the particle dump")
    i, j = index[ids[:, 0]], index[ids[:, 1]]
    branch = particles.x[j] - particles.x[i]
    period = particles.period
    for d in range(3):
        if particles.periodic[d]:
            branch[:, d] -= np.rint(branch[:, d] / period[d]) * period[d]
    crossed = np.any(np.abs(rows[:, 3:6] - rows[:, 0:3] - branch) > 1e-9 + 1e-6 * period, axis=1)
    return Contacts(i=i, j=j, force=rows[:, 9:12], branch=branch, periodic=(rows[:, 8] != 0) | crossed)
