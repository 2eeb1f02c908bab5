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
    """``DIR/<stage>``: the folder of a finished stage.

    Parameters
    ----------
    out : str or Path
        The run directory.
    name : str
        The stage's name (``"dem"``, ``"cells"``, ...).

    Returns
    -------
    Path
        ``out/name`` (not created, not checked).

    Examples
    --------
    >>> stage_dir("runs/demo", "lbm").as_posix()
    'runs/demo/lbm'
    """
    return Path(out) / name


def snapshot_label(strain: float | None) -> str:
    """Label of a snapshot: the strain in percent (``"12"``), or ``"image"`` for an image.

    Parameters
    ----------
    strain : float or None
        The snapshot's shear strain [-] (0.12 for 12 %); ``None`` for an image source.

    Returns
    -------
    str
        ``100 * strain`` in ``%g`` format, or ``"image"``.

    Examples
    --------
    >>> snapshot_label(0.12), snapshot_label(0.0), snapshot_label(None)
    ('12', '0', 'image')
    """
    return "image" if strain is None else f"{100 * strain:g}"


def snapshot_dir(folder: str | Path, strain: float | None) -> Path:
    """``folder/snap_<label>`` (e.g. ``snap_6`` for 6 %), in every stage that stores per-snapshot files.

    Parameters
    ----------
    folder : str or Path
        A stage's folder.
    strain : float or None
        The snapshot's shear strain [-]; ``None`` for an image source.

    Returns
    -------
    Path
        ``folder/snap_<label>`` with the label of :func:`snapshot_label` (not created).

    Examples
    --------
    >>> snapshot_dir("cells", 0.06).as_posix(), snapshot_dir("cells", None).as_posix()
    ('cells/snap_6', 'cells/snap_image')
    """
    return Path(folder) / f"snap_{snapshot_label(strain)}"


def snapshot_strains(scene) -> tuple:
    """The shear strains of a scene's snapshots (``(None,)`` for an image).

    Parameters
    ----------
    scene : Scene
        The run's scene (:class:`multiscale.scene.Scene`).

    Returns
    -------
    tuple of float or None
        Shear strains [-]: ``source.strains`` for a dump source, ``loading.snapshot_strains`` for
        a simulated one, ``(None,)`` for an image.
    """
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
    PipelineError
        It is not JSON (damaged or cut short): the message names it.
    """
    path = Path(path)
    if missing_ok and not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _damaged(path, exc) from None


def _damaged(path: Path, exc: BaseException) -> PipelineError:
    """The error for a stage file that cannot be read whole (cut short by a full disk, edited, ...),
    naming the stage whose folder (the one beside the run's manifest) holds it."""
    stage = next((p.name for p in path.parents if (p.parent / MANIFEST).is_file()), None)
    which = f"'{stage}'" if stage else "whose folder holds it"
    return PipelineError(f"{path}: damaged or cut short, it cannot be read ({type(exc).__name__}: {exc}). Hint: "
                         f"rerun the stage {which} and the stages after it (--force --stages "
                         f"{stage or '<that stage>'},...)")


def _read_npz(path: Path, names: Sequence[str] | None = None) -> dict:
    """The arrays ``names`` (default all) of a stage's ``.npz`` file, read whole (a damaged file is
    named, not a zip error)."""
    import zipfile
    import zlib

    import numpy as np

    try:
        with np.load(path) as f:
            return {k: f[k] for k in (f.files if names is None else names)}
    except (FileNotFoundError, PermissionError):  # not damage: the folder's own errors say so
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError) as exc:
        raise _damaged(path, exc) from None


_JSON_TYPES = {list: "array", str: "string", int: "number", float: "number", bool: "boolean", type(None): "null"}


def read_manifest(out: str | Path) -> dict | None:
    """The manifest of a run directory, or ``None`` when there is none.

    Parameters
    ----------
    out : str or Path
        The run directory.

    Returns
    -------
    dict or None
        The parsed ``manifest.json``; ``None`` when the file does not exist.

    Raises
    ------
    PipelineError
        The manifest is unreadable, not JSON, not a JSON object, or its ``stages``, ``scene`` or
        ``scene_content`` is not an object.
    """
    path = Path(out) / MANIFEST
    if not path.is_file():
        return None
    # without its manifest the folder is no run at all (its stages cannot be trusted): a new folder
    hint = "Hint: use another --out (every stage is then run there), or move this folder aside"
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
    for key in ("scene", "scene_content"):
        value = data.get(key, {})
        if not isinstance(value, dict):
            kind = _JSON_TYPES.get(type(value), type(value).__name__)
            raise PipelineError(f"{path}: '{key}' is a JSON {kind}, expected a JSON object. {hint}")
    return data


# --------------------------------------------------------------------------- dem


def save_snapshot(folder: str | Path, particles, contacts=None) -> None:
    """Write ``particles.npz`` (and ``contacts.npz``) of one snapshot into ``folder`` (created).

    Parameters
    ----------
    folder : str or Path
        The snapshot's folder (``dem/snap_<label>``); its parent must exist.
    particles : Particles
        One array per dataclass field, written atomically.
    contacts : Contacts, optional
        Written as ``contacts.npz`` when given.
    """
    folder = Path(folder)
    folder.mkdir(exist_ok=True)
    for name, obj in (("particles", particles), ("contacts", contacts)):
        if obj is not None:
            write_npz_atomic(folder / f"{name}.npz", **{k: getattr(obj, k) for k in obj.__dataclass_fields__})


def load_snapshot(dem_dir: str | Path, strain: float, contacts: bool = True):
    """Particles and contacts the ``dem`` stage saved for one snapshot strain.

    Parameters
    ----------
    dem_dir : str or Path
        The ``dem`` stage's folder.
    strain : float
        The snapshot's shear strain [-] (as in ``loading.snapshot_strains`` or ``source.strains``).
    contacts : bool
        Read the contacts too (False: the particles alone, contacts ``None``).

    Returns
    -------
    particles : Particles
    contacts : Contacts or None
        ``None`` for a dump source without contact dumps.
    """
    from multiscale.dem.data import Contacts, Particles

    folder = snapshot_dir(dem_dir, strain)
    particles = Particles(**_read_npz(folder / "particles.npz"))
    if not contacts or not (folder / "contacts.npz").is_file():
        return particles, None
    return particles, Contacts(**_read_npz(folder / "contacts.npz"))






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
    meta = read_json(Path(cells_dir) / "cells.json")
    out = {snap["label"]: _read_npz(snapshot_dir(cells_dir, snap["strain"]) / "solid.npz", [array])[array]
           for snap in meta["snapshots"]}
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


def load_levels(cells_dir: str | Path) -> dict:
    """Per snapshot label, the (cells, n, n, n) level sets of the wall (> 0 in the pore, voxel edges).

    Parameters
    ----------
    cells_dir : str or Path
        The folder :func:`load_cells` reads; the level sets lie beside the solid masks.

    Returns
    -------
    dict
        Snapshot label -> (cells, n, n, n) float32 ndarray [voxel edges].
    """
    return _load_cells(cells_dir, "level")[1]


def cell_regions(cells: Sequence[dict]) -> list[str]:
    """The region of each cell row of ``cells.json`` (one of :data:`REGIONS`).

    Parameters
    ----------
    cells : sequence of dict
        Cell rows of ``cells.json``, each with a ``"region"`` key.

    Returns
    -------
    list of str
        The rows' regions, in order.

    Examples
    --------
    >>> cell_regions([{"region": "band"}, {"region": "host"}])
    ['band', 'host']
    """
    return [c["region"] for c in cells]


def region_indices(cells: Sequence[dict] | Sequence[str], region: str) -> list[int]:
    """Indices of the cells (rows of ``cells.json``, or their regions) that lie in ``region``.

    Parameters
    ----------
    cells : sequence of dict or sequence of str
        Cell rows of ``cells.json`` (each with a ``"region"`` key), or their regions.
    region : str
        One of :data:`REGIONS`.

    Returns
    -------
    list of int
        Positions of the cells in ``region``, ascending.

    Raises
    ------
    ValueError
        ``region`` is not one of :data:`REGIONS`.

    Examples
    --------
    >>> region_indices(["host", "band", "host"], "host")
    [0, 2]
    >>> region_indices([{"region": "band"}, {"region": "host"}, {"region": "band"}], "band")
    [0, 2]
    """
    if region not in REGIONS:
        raise ValueError(f"region = {region!r}: must be one of {', '.join(REGIONS)}")
    return [i for i, c in enumerate(cells) if (c if isinstance(c, str) else c["region"]) == region]


# --------------------------------------------------------------------------- later stages


def _json_loader(name: str, stage: str, filename: str, what: str, returns: str, missing_ok: bool = False):
    """The function ``name`` that loads one stage's JSON file ``<stage dir>/<filename>``, documented from
    the arguments (one definition for seven loaders that differ only in their file)."""

    def load(folder: str | Path):
        return read_json(Path(folder) / filename, missing_ok=missing_ok)

    load.__name__ = load.__qualname__ = name
    load.__doc__ = f"""``{stage}/{filename}``: {what}

    Parameters
    ----------
    folder : str or Path
        The ``{stage}`` stage's folder.

    Returns
    -------
    {returns}
    """
    return load


_MEAN = "\n        "  # the indent of a Returns description
load_dem_summary = _json_loader(
    "load_dem_summary", "dem", "summary.json", "porosities, stress ratios, band, timings, per-snapshot specimen stress.",
    f"dict{_MEAN}The parsed summary (stresses in [Pa], lengths in [m], times in [s]).")
load_curves = _json_loader(
    "load_curves", "dem", "curves.json", "shear strain, stress ratio, ... per sample; ``None`` for a dump source.",
    f"dict or None{_MEAN}Column name -> list of samples; ``None`` when the file is missing (a dump source).",
    missing_ok=True)
load_cells_meta = _json_loader(
    "load_cells_meta", "cells", "cells.json",
    "band, cell size, voxel size, per snapshot the cell boxes, porosities, stresses (without the images).",
    f"dict{_MEAN}Lengths in [m], stresses in [Pa].")
load_topology = _json_loader(
    "load_topology", "topology", "topology.json",
    "per snapshot and region the Euler characteristics and the Cheeger samples.", "dict")
load_lbm = _json_loader(
    "load_lbm", "lbm", "lbm.json", "per snapshot and cell the permeability tensor and the solver's diagnostics.",
    f"dict{_MEAN}Permeabilities in [m^2].")
load_upscale = _json_loader(
    "load_upscale", "upscale", "upscale.json", "per snapshot and region the FEM-upscaled tensor and the means.",
    f"dict{_MEAN}Permeabilities in [m^2].")
load_results = _json_loader(
    "load_results", "report", "results.json", "the run's results (a contract, see :mod:`multiscale.report`).", "dict")
