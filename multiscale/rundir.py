"""The run directory: every path in it, and a loader for every stage's output.

A run directory ``DIR`` holds::

    manifest.json              scene, versions, one record per finished stage (input hash, seconds, summary)
    .lock                      while a run is writing: pid, host, start time of the holder
    dem/       summary.json, curves.json, figures/, snap_<label>/{particles,contacts}.{npz,vtp}, {particles,contacts}.pvd
    cells/     cells.json, snap_<label>/solid.npz (arrays ``solid`` and ``level``)
    topology/  topology.json, cheeger_<label>.json, figures/
    lbm/       lbm.json, velocity_<region>.vtk, figures/
    upscale/   upscale.json, specimen.xdmf
    report/    results.json, report.md, report.html, figures/
    .tmp-<stage>-*             a stage being written (renamed to <stage>/ when it finished)

``<label>`` is the snapshot's shear strain in percent (``snap_12`` for 12 %), or ``image``.
Stages, the report, the trade-off sweep and the demos read stage output only through this
module; JSON files load as the dicts their writers document (the stage modules' docstrings),
snapshots as :class:`~multiscale.dem.data.Particles` and :class:`~multiscale.dem.data.Contacts`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

from multiscale.atomic import write_npz_atomic
from multiscale.errors import PipelineError

__all__ = ["MANIFEST", "LOCK", "TMP_PREFIX", "REGIONS", "stage_dir", "snapshot_label", "snapshot_dir",
           "snapshot_strains", "read_manifest", "read_json", "load_snapshot", "save_snapshot", "load_dem_summary",
           "load_curves", "load_cells", "load_cells_meta", "load_levels", "save_cells", "load_topology", "load_lbm", "load_upscale",
           "load_results", "region_indices", "cell_regions"]

MANIFEST = "manifest.json"
LOCK = ".lock"
#: Prefix of a stage folder being written (``.tmp-<stage>-<random>``) and of a replaced one.
TMP_PREFIX = ".tmp-"
#: Cell regions: in the shear band, in the host matrix around it, or a cell of an image.
REGIONS = ("band", "host", "image")


def stage_dir(out: str | Path, name: str) -> Path:
    """``DIR/<stage>``: the folder of a finished stage."""
    return Path(out) / name


def snapshot_label(strain: float | None) -> str:
    """Label of a snapshot: the strain in percent (``"12"``), or ``"image"`` for an image.

    >>> snapshot_label(0.12), snapshot_label(0.0), snapshot_label(None)
    ('12', '0', 'image')
    """
    return "image" if strain is None else f"{100 * strain:g}"


def snapshot_dir(folder: str | Path, strain: float | None) -> Path:
    """``folder/snap_<label>`` (e.g. ``snap_6`` for 6 %), in every stage that stores per-snapshot files."""
    return Path(folder) / f"snap_{snapshot_label(strain)}"


def snapshot_strains(scene) -> tuple:
    """The shear strains of a scene's snapshots (``(None,)`` for an image)."""
    if scene.source.kind == "image":
        return (None,)
    if scene.source.kind == "dump":
        return tuple(scene.source.strains)
    return tuple(scene.loading.snapshot_strains)


def read_json(path: str | Path, *, missing_ok: bool = False) -> Any:
    """A JSON file of a stage.

    Parameters
    ----------
    path : str or Path
    missing_ok : bool
        Return ``None`` for a missing file instead of raising.

    Returns
    -------
    object
        The parsed JSON.

    Raises
    ------
    FileNotFoundError
        The file is missing (and not ``missing_ok``).
    json.JSONDecodeError
        It is not JSON.
    """
    path = Path(path)
    if missing_ok and not path.is_file():
        return None
    return json.loads(path.read_text())


_JSON_TYPES = {list: "array", str: "string", int: "number", float: "number", bool: "boolean", type(None): "null"}


def read_manifest(out: str | Path) -> dict | None:
    """The manifest of a run directory, or ``None`` when there is none.

    Raises
    ------
    PipelineError
        The manifest is unreadable, not JSON, or not a JSON object.
    """
    path = Path(out) / MANIFEST
    if not path.is_file():
        return None
    hint = "Hint: remove it (the stages are then rerun) or use another --out"
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PipelineError(f"{path} is unreadable ({exc}). {hint}") from None
    if not isinstance(data, dict):
        raise PipelineError(f"{path} holds a JSON {_JSON_TYPES.get(type(data), type(data).__name__)}, expected a "
                            f"JSON object. {hint}")
    stages = data.get("stages", {})
    if not isinstance(stages, dict) or not all(isinstance(v, dict) for v in stages.values()):
        raise PipelineError(f"{path}: 'stages' is not an object of stage records. {hint}")
    return data


# --------------------------------------------------------------------------- dem


def save_snapshot(folder: str | Path, particles, contacts=None) -> None:
    """Write ``particles.npz`` (and ``contacts.npz``) of one snapshot into ``folder`` (created)."""
    folder = Path(folder)
    folder.mkdir(exist_ok=True)
    for name, obj in (("particles", particles), ("contacts", contacts)):
        if obj is not None:
            write_npz_atomic(folder / f"{name}.npz", **{k: getattr(obj, k) for k in obj.__dataclass_fields__})


def load_snapshot(dem_dir: str | Path, strain: float):
    """Particles and contacts the ``dem`` stage saved for one snapshot strain.

    Parameters
    ----------
    dem_dir : str or Path
        The ``dem`` stage's folder.
    strain : float
        The snapshot's shear strain [-] (as in ``loading.snapshot_strains`` or ``source.strains``).

    Returns
    -------
    particles : Particles
    contacts : Contacts or None
        ``None`` for a dump source without contact dumps.
    """
    import numpy as np

    from multiscale.dem.data import Contacts, Particles

    folder = snapshot_dir(dem_dir, strain)
    with np.load(folder / "particles.npz") as p:
        particles = Particles(**{k: p[k] for k in p.files})
    if not (folder / "contacts.npz").is_file():
        return particles, None
    with np.load(folder / "contacts.npz") as c:
        contacts = Contacts(**{k: c[k] for k in c.files})
    return particles, contacts


def load_dem_summary(dem_dir: str | Path) -> dict:
    """``dem/summary.json``: porosities, stress ratios, band, timings, per-snapshot specimen stress."""
    return read_json(Path(dem_dir) / "summary.json")


def load_curves(dem_dir: str | Path) -> dict | None:
    """``dem/curves.json`` (shear strain, stress ratio, ... per sample), ``None`` for a dump source."""
    return read_json(Path(dem_dir) / "curves.json", missing_ok=True)


# --------------------------------------------------------------------------- cells


def save_cells(cells_dir: str | Path, strain: float | None, solid, level) -> None:
    """Write ``snap_<label>/solid.npz`` of one snapshot (compressed, atomically).

    Parameters
    ----------
    cells_dir : str or Path
        The ``cells`` stage's (temporary) folder.
    strain : float or None
        The snapshot's shear strain; ``None`` for an image.
    solid : (cells, n, n, n) bool ndarray
        Solid masks of the cells.
    level : (cells, n, n, n) ndarray
        Level sets of the wall, > 0 in the pore [voxel edges]; stored as float32.
    """
    folder = snapshot_dir(cells_dir, strain)
    folder.mkdir(exist_ok=True)
    write_npz_atomic(folder / "solid.npz", compressed=True, solid=solid, level=level.astype("float32"))


def _load_cells(cells_dir: str | Path, array: str) -> tuple[dict, dict]:
    import numpy as np

    meta = read_json(Path(cells_dir) / "cells.json")
    out = {}
    for snap in meta["snapshots"]:
        with np.load(snapshot_dir(cells_dir, snap["strain"]) / "solid.npz") as f:
            out[snap["label"]] = f[array]
    return meta, out


def load_cells(cells_dir: str | Path) -> tuple[dict, dict]:
    """``cells.json`` and the cells' solid masks.

    Parameters
    ----------
    cells_dir : str or Path
        The ``cells`` stage's folder.

    Returns
    -------
    meta : dict
        ``cells.json`` (see :func:`load_cells_meta`).
    solids : dict
        Snapshot label -> (cells, n, n, n) bool ndarray.
    """
    return _load_cells(cells_dir, "solid")


def load_cells_meta(cells_dir: str | Path) -> dict:
    """``cells.json`` alone: band, cell size, voxel size, per snapshot the cell boxes, porosities, stresses."""
    return read_json(Path(cells_dir) / "cells.json")


def load_levels(cells_dir: str | Path) -> dict:
    """Per snapshot label, the (cells, n, n, n) level sets of the wall (> 0 in the pore, voxel edges)."""
    return _load_cells(cells_dir, "level")[1]


def cell_regions(cells: Sequence[dict]) -> list[str]:
    """The region of each cell row of ``cells.json`` (one of :data:`REGIONS`)."""
    return [c["region"] for c in cells]


def region_indices(cells: Sequence[dict] | Sequence[str], region: str) -> list[int]:
    """Indices of the cells (rows of ``cells.json``, or their regions) that lie in ``region``.

    >>> region_indices([{"region": "band"}, {"region": "host"}, {"region": "band"}], "band")
    [0, 2]
    """
    if region not in REGIONS:
        raise ValueError(f"region = {region!r}: must be one of {', '.join(REGIONS)}")
    return [i for i, c in enumerate(cells) if (c if isinstance(c, str) else c["region"]) == region]


# --------------------------------------------------------------------------- later stages


def load_topology(topology_dir: str | Path) -> dict:
    """``topology.json``: per snapshot the cells' Euler characteristics and the Cheeger statistics."""
    return read_json(Path(topology_dir) / "topology.json")


def load_lbm(lbm_dir: str | Path) -> dict:
    """``lbm.json``: per snapshot and cell the permeability tensor [m^2] and the solver's diagnostics."""
    return read_json(Path(lbm_dir) / "lbm.json")


def load_upscale(upscale_dir: str | Path) -> dict:
    """``upscale.json``: per snapshot and region the FEM-upscaled tensor and the means."""
    return read_json(Path(upscale_dir) / "upscale.json")


def load_results(report_dir: str | Path) -> dict:
    """``report/results.json``: the run's results (a contract, see :mod:`multiscale.report`)."""
    return read_json(Path(report_dir) / "results.json")
