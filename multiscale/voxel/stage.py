"""The ``cells`` pipeline stage: the band, unit cells in and out of it, their voxel images and stresses.

Output (``DIR/cells/``): ``cells.json`` (band, cell boxes, porosities, stresses per snapshot)
and ``snap_<label>/solid.npz`` (array ``solid``: the cells' solid masks, shape (cells, n, n, n);
array ``level``: a level set of the wall, > 0 in the pore -- the signed distance to the grains
in voxel edges, or for an image :func:`multiscale.voxel.image.grey_level` -- for the sub-voxel
walls of the lattice Boltzmann stage).
The cells are placed once, on the last (most sheared) snapshot, and the same boxes are cut from
every snapshot: each cell is the same box in space at every strain (Eulerian). Its grains drift as the
specimen shears and dilates (on the paper's run the band cells' grains 0.6 d50 along z and 2.8 d50
along x between 0 and 12 %); cells moved with their
grains (:func:`multiscale.band.follow_box`) change the record's porosity and chi changes within the
cells' own scatter (``benchmarks/bench_cells_frame.py``; README, "The report").
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from multiscale._checks import calibration_mismatch, edges_text
from multiscale._console import progress
from multiscale.atomic import write_json_atomic
from multiscale.rundir import (REGIONS, load_cells, load_dem_summary, load_levels, load_snapshot,  # noqa: F401
                               region_indices, save_cells, snapshot_label, snapshot_strains)
from multiscale.scene import InputDataError, Scene
from multiscale.stagedef import Stage, StageContext

__all__ = ["cells_stage", "load_cells", "load_levels", "snapshot_strains", "STAGE"]

log = logging.getLogger(__name__)


def _region_stresses(particles, contacts, band, d50: float, specimen) -> dict:
    """Love-Weber stress [Pa] of the specimen, the band slab and the host (the rest between the platens)."""
    from multiscale.homogenize import region_slabs, slab_stress, specimen_stress

    slabs = region_slabs(particles, band.center, band.thickness, d50)
    host, volume = np.zeros((3, 3)), 0.0
    for a, b in slabs["host"]:
        host += slab_stress(particles, contacts, a, b) * (b - a)
        volume += b - a
    sigma = np.asarray(specimen) if specimen is not None else specimen_stress(particles, contacts, d50)
    lo, hi = slabs["band"][0]  # empty where the band lies in a platen's layer: no band stress
    return {"specimen": sigma.tolist(), "band": slab_stress(particles, contacts, lo, hi).tolist() if hi > lo else None,
            "host": (host / volume).tolist() if volume > 0 else None}


def _check_calibration(src, stated) -> None:
    """Warn where the file's own voxel edges (``stated``, [m], see ``file_voxel_size``) differ from
    ``source.voxel_size`` or from one another: the scene's value is what the run uses."""
    found = calibration_mismatch(stated, src.voxel_size)
    if found is None:
        return
    k_factor, differs, cubic = found
    text = edges_text(stated)
    if differs:
        log.warning("source.voxel_size = %.4g m, but %s's own calibration states voxel edges of %s m (x, y, z): the "
                    "run uses the scene's value; with the file's edges k would be %.3g times as large. Hint: set "
                    "source.voxel_size to the scan's voxel edge, or mend the file's calibration", src.voxel_size,
                    Path(src.path).name, text, k_factor)
    if not cubic:
        log.warning("%s: its calibration states voxels of %s m (x, y, z), not cubes; the lattice Boltzmann and "
                    "topology stages take every voxel as a cube of source.voxel_size = %.4g m. Hint: resample the "
                    "image to cubic voxels", Path(src.path).name, text, src.voxel_size)


def _image_cells(scene: Scene, out: Path) -> dict:
    from multiscale.voxel import porosity
    from multiscale.voxel.image import file_voxel_size, grey_level, read_image, segment, tile_cells

    src = scene.source
    try:
        grey = read_image(scene.resolve(src.path), src.shape or None, src.dtype, src.byte_order)
        solid = segment(grey, src.threshold, src.solid)
        grid, cells = tile_cells(solid, src.cell_voxels, src.max_cells)
    except (OSError, ValueError) as exc:
        text = str(exc).rstrip(".")
        if isinstance(exc, PermissionError):
            text += ". Hint: the run's user must be able to read the file (check its permissions and its folder's)"
        elif src.path.lower().endswith(".raw") and "threshold" in text and src.dtype != "bool":
            text += (f". The image was read as source.dtype = {src.dtype!r}, source.byte_order = {src.byte_order!r}: "
                     "a .raw file of another type with the same byte count, or of the other byte order, decodes to "
                     "other grey values")
        raise InputDataError(f"source.path = {src.path!r}: {text}") from None
    stated = file_voxel_size(scene.resolve(src.path))
    _check_calibration(src, stated)
    _, levels = tile_cells(grey_level(grey, src.threshold, src.solid), src.cell_voxels, src.max_cells)
    edge = src.cell_voxels * src.voxel_size
    rows = []
    for index, image in enumerate(cells):
        ijk = np.unravel_index(index, grid)
        lo = [edge * q for q in ijk]
        rows.append({"lo": lo, "hi": [v + edge for v in lo], "region": "image", "grid_index": [int(q) for q in ijk],
                     "porosity": porosity(image)})
    save_cells(out, None, np.stack(cells), np.stack(levels))
    return {"source": "image", "d50": src.grain_size, "cell_size": edge, "voxel_size": src.voxel_size,
            "file_voxel_size": list(stated) if stated else None, "voxels_per_cell": src.cell_voxels, "band": None,
            "grid": list(grid),
            "image_shape": list(solid.shape), "image_porosity": porosity(solid),
            "snapshots": [{"strain": None, "label": snapshot_label(None), "cells": rows, "stress": None}]}


def _detect_band(last, min_contrast: float, d50: float):
    """The band of the last snapshot; a specimen too thin for a rotation profile (fewer than 3 slabs of
    one grain diameter between the platens' layers) is named as the scene's, not as detect's arguments."""
    from multiscale import band as bandmod
    from multiscale.errors import TooFewSlabs

    try:
        return bandmod.detect(last, min_contrast=min_contrast)
    except TooFewSlabs as exc:
        height = float(np.ptp(last.x[:, 2])) / d50
        raise InputDataError(f"specimen: the sheared specimen's grain centres span {height:.3g} d50 along z, too thin "
                             f"to locate a band ({str(exc).split(';')[0]}); allowed: at least 5 slabs of one d50, "
                             "the platens' layers included. Hint: a taller specimen.aspect or more specimen.grains"
                             ) from None


def _grain_cells(scene: Scene, dem_dir: Path, out: Path) -> dict:
    from multiscale import band as bandmod
    from multiscale.voxel import grid_shape, porosity, voxelize, wall_distance

    a = scene.analysis
    dem_summary = load_dem_summary(dem_dir)
    strains = snapshot_strains(scene)
    last, _ = load_snapshot(dem_dir, strains[-1])
    d50 = scene.d50 if scene.d50 is not None else dem_summary["d50"]
    if scene.source.kind == "dump":
        src = scene.source
        band = bandmod.Band(center=src.band_center, thickness=src.band_thickness, normal=(0.0, 0.0, 1.0),
                            contrast=None)
    else:
        band = _detect_band(last, a.min_band_contrast, d50)
    cell = scene.cell_size(d50)
    try:
        cells = bandmod.place_cells(band, last, cell, a.cells_in_band, a.cells_in_host, d50=d50,
                                    platen_margin_d50=a.platen_margin_d50, host_gap=a.host_gap)
    except ValueError as exc:  # the scene asks for more cells than the specimen holds
        if not str(exc).startswith(("cells_in_band", "cells_in_host", "host_gap")):
            raise
        raise InputDataError(f"analysis.{exc}") from None
    n_vox = grid_shape(cells[0].lo, cells[0].hi, d50 / a.voxels_per_d50)[0][0]
    voxel = cell / n_vox
    specimen_stress = {round(s["strain"], 9): s["stress"] for s in dem_summary.get("snapshots", [])}
    snapshots = []
    for strain in progress(strains, "cells"):
        particles, contacts = load_snapshot(dem_dir, strain)
        images = np.stack([voxelize(particles, c.lo, c.hi, voxel) for c in cells])
        levels = np.stack([wall_distance(particles, c.lo, c.hi, voxel, img) / voxel for c, img in zip(cells, images)])
        label = snapshot_label(strain)
        save_cells(out, strain, images, levels)
        rows = [{"lo": list(c.lo), "hi": list(c.hi), "region": "band" if c.in_band else "host",
                 "porosity": porosity(img)} for c, img in zip(cells, images)]
        stress = None
        if contacts is not None:
            stress = _region_stresses(particles, contacts, band, d50, specimen_stress.get(round(strain, 9)))
        snapshots.append({"strain": strain, "label": label, "cells": rows, "stress": stress})
    box_lo, box_hi = last.box_lo.copy(), last.box_hi.copy()
    box_lo[2], box_hi[2] = float(last.x[:, 2].min()), float(last.x[:, 2].max())
    return {"source": scene.source.kind, "d50": d50, "cell_size": cell, "voxel_size": voxel,
            "voxels_per_cell": int(n_vox), "specimen_box": [box_lo.tolist(), box_hi.tolist()],
            "band": {"center": band.center, "thickness": band.thickness, "normal": list(band.normal),
                     "contrast": band.contrast, "detected_at_strain": strains[-1],
                     "given": scene.source.kind == "dump"},
            "snapshots": snapshots}


def cells_stage(scene: Scene, out: Path, dem_dir: Path | None) -> dict:
    """Run the ``cells`` stage into ``out``; returns its summary (``cells.json`` is written too).

    Parameters
    ----------
    scene : Scene
        The scene (its ``source`` and ``analysis`` settings).
    out : Path
        The stage's folder (``cells.json`` and ``snap_<label>/solid.npz``).
    dem_dir : Path or None
        The ``dem`` stage's folder (its snapshots and summary); ``None`` for an image scene.

    Returns
    -------
    dict
        ``cells``, ``voxels_per_cell``, ``voxel_size`` [m], the mean porosity [-] of each region
        of the last snapshot (``porosity_<region>_last``) and, with a band, its ``center`` and
        ``thickness`` [m] and ``contrast``.

    Raises
    ------
    InputDataError
        Cells that do not fit, or an unreadable or unusable image -- with the scene key to change.
    ValueError
        No band (its contrast is below ``analysis.min_band_contrast``).
    """
    out = Path(out)
    meta = _image_cells(scene, out) if scene.source.kind == "image" else _grain_cells(scene, Path(dem_dir), out)
    write_json_atomic(out / "cells.json", meta)
    last = meta["snapshots"][-1]["cells"]
    summary = {"cells": len(last), "voxels_per_cell": meta["voxels_per_cell"], "voxel_size": meta["voxel_size"]}
    for region in REGIONS:
        values = [last[i]["porosity"] for i in region_indices(last, region)]
        if values:
            summary[f"porosity_{region}_last"] = float(np.mean(values))
    if meta["band"] is not None:
        summary["band"] = {k: meta["band"][k] for k in ("center", "thickness", "contrast")}
    return summary


# --------------------------------------------------------------------------- the stage declaration


def run(ctx: StageContext) -> dict:
    """The ``cells`` stage (see the module doc).

    Parameters
    ----------
    ctx : StageContext
        The scene, the stage's work folder and the ``dem`` stage's folder (``inputs["dem"]``).

    Returns
    -------
    dict
        The summary of :func:`cells_stage`.
    """
    return cells_stage(ctx.scene, ctx.work_dir, ctx.inputs.get("dem"))


STAGE = Stage(name="cells", requires=("dem",),
              keys=("source", "analysis.cell_size_d50", "analysis.cells_in_band", "analysis.cells_in_host",
                    "analysis.voxels_per_d50", "analysis.min_band_contrast", "analysis.host_gap",
                    "analysis.platen_margin_d50"),
              upstream_keys=("specimen.d50", "loading.snapshot_strains"), function=run, collective=False,
              version="0.2.0")
