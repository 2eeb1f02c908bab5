"""The ``lbm`` pipeline stage: the permeability tensor of every unit cell of every snapshot.

All cells of all snapshots go to :func:`multiscale.lbm.permeability_cells` at once, spread over
the MPI ranks. Output (``DIR/lbm/``): ``lbm.json`` (per snapshot and cell: k, symmetric part,
porosity, percolation, convergence, Mach number), and for the first band and the first host
cell of the last snapshot (or the first two cells of an image) the velocity field of the flow
along x as VTK (``velocity_<region>.vtk``, ParaView) and ``figures/streamlines_<region>.png``
(the paper's Fig. 4).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from multiscale import DARCY
from multiscale.atomic import write_json_atomic
from multiscale.errors import InputDataError
from multiscale.mpi import collective
from multiscale.rundir import cell_regions, load_cells, load_levels
from multiscale.rundir import load_lbm as load_tensors
from multiscale.scene import Scene
from multiscale.stagedef import Stage, StageContext

__all__ = ["lbm_stage", "cell_list", "load_tensors", "STAGE"]

log = logging.getLogger(__name__)

#: Flow direction of the streamline figures (x: the shear direction).
STREAMLINE_AXIS = 0


def _row(result) -> dict:
    return {"k": result.k.tolist(), "k_sym": result.k_sym.tolist(), "porosity": result.porosity,
            "percolating": list(result.percolating), "isolated_porosity": result.isolated_porosity,
            "converged": all(result.converged.values()), "steps": {str(a): s for a, s in result.steps.items()},
            "mach_max": result.mach_max, "asymmetry": result.asymmetry, "mflups": result.mflups}


def _log_outcome(results, tol: float) -> int:
    """One line for the cells whose isolated pores were removed, one warning for those short of ``tol``;
    the number of the latter."""
    isolated = [r.isolated_porosity for r in results if r.isolated_porosity > 0]
    if isolated:
        log.info("lbm: %d of %d cells hold pore voxels that percolate in no direction (at most porosity %.3g); "
                 "removed before solving (isolated_porosity in lbm.json)", len(isolated), len(results), max(isolated))
    unconverged = sum(not r.all_converged for r in results)
    if unconverged:
        log.warning("lbm: %d of %d cells did not converge to tol %g within max_steps (flagged in lbm.json)",
                    unconverged, len(results), tol)
    return unconverged


def cell_list(meta: dict, images: dict, levels: dict | None) -> tuple[list, list, list]:
    """Every cell of every snapshot of a ``cells`` stage in the order the lbm stage solves them.

    Parameters
    ----------
    meta, images : dict
        ``cells.json`` and the solid masks per snapshot label (:func:`multiscale.rundir.load_cells`).
    levels : dict or None
        The wall level sets per snapshot label (:func:`multiscale.rundir.load_levels`), or None for
        halfway walls.

    Returns
    -------
    tuple of list
        The solid masks, their level sets (None each without ``levels``) and (snapshot index, cell index)
        of each.
    """
    flat, flat_levels, where = [], [], []
    for s, snap in enumerate(meta["snapshots"]):
        for c, solid in enumerate(images[snap["label"]]):
            flat.append(solid)
            flat_levels.append(None if levels is None else levels[snap["label"]][c])
            where.append((s, c))
    return flat, flat_levels, where


def refuse_open_cells(meta: dict, flat: list, where: list) -> None:
    """Refuse a cell without a solid voxel before any cell is solved: a periodic cell of fluid alone has
    no steady flow under a body force, so its k is unbounded.

    Parameters
    ----------
    meta : dict
        ``cells.json`` (:func:`multiscale.rundir.load_cells`).
    flat, where : list
        The solid masks and their (snapshot index, cell index), as :func:`cell_list` returns them.

    Raises
    ------
    InputDataError
        Naming the first such cell: its snapshot, region and box [m].
    """
    for solid, (s, c) in zip(flat, where):
        if np.any(solid):
            continue
        snap, cell = meta["snapshots"][s], meta["snapshots"][s]["cells"][c]
        box = (" – ".join("(" + ", ".join(f"{x:.4g}" for x in cell[end]) + ")" for end in ("lo", "hi")) + " m"
               if "lo" in cell and "hi" in cell else f"#{c}")
        image = cell.get("region") == "image"
        hint = ("cells of more voxels (source.cell_voxels), so that each holds solid, or an image without a "
                "cavity as large as a cell" if image else
                "keep the cells inside the packing: a larger analysis.platen_margin_d50 or analysis.host_gap, "
                "or a larger specimen (the cells stage placed this one where no grain lies)")
        where_from = "" if image else f" of snapshot {snap['label']!r}"
        raise InputDataError(f"cells: the {cell.get('region', 'image')} cell {box}{where_from} holds no solid "
                             "voxel (porosity 1); allowed: cells with solid in "
                             f"them, since a periodic cell of fluid alone has no steady flow (k unbounded). Hint: "
                             f"{hint}")


def _shown_cells(cells: list, regions: list) -> list[tuple[str, int]]:
    """(name, cell index) of the streamline figures: each region's cell of median porosity (of an even
    count the lower middle one), or the first two cells where no cell is band or host."""
    chosen = []
    for region in ("band", "host"):
        order = sorted((c for c, r in enumerate(regions) if r == region), key=lambda c: (cells[c]["porosity"], c))
        if order:
            chosen.append((region, order[(len(order) - 1) // 2]))
    return chosen or [(f"cell{c}", c) for c in range(min(2, len(regions)))]


def _streamline_files(out: Path, chosen: list, solids: list, flows: list, last: dict, voxel: float,
                      d50: float | None) -> list[dict]:
    """The VTK file and the streamline figure of each shown cell, into ``out`` and ``out/figures``;
    their rows of ``lbm.json``.

    Parameters
    ----------
    out : Path
        The stage's folder.
    chosen : list of (str, int)
        Each shown cell's name and index in the last snapshot (:func:`_shown_cells`).
    solids : list of ndarray of bool
        Their images.
    flows : list of PermeabilityResult
        Their solves, with the velocity along :data:`STREAMLINE_AXIS` kept.
    last : dict
        The last snapshot's row of ``cells.json``.
    voxel : float
        Voxel edge [m].
    d50 : float or None
        The grains' d50 [m] (``cells.json``): the figures' axes in d50, or in mm without it.
    """
    from multiscale.lbm import plot_streamlines, write_vtk

    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    length = (voxel / d50, "d50") if d50 else (voxel * 1e3, "mm")  # grain diameters where the scene has them
    # one colour scale for the pair, so that band and host compare: the 99th percentile of their
    # fluid voxels' speeds (a few throats' peaks would leave the rest dark)
    tops = [float(np.percentile(np.linalg.norm(f.velocity[STREAMLINE_AXIS][~sol], axis=-1), 99))
            for f, sol in zip(flows, solids) if (~sol).any()]
    top = max(tops) if tops and max(tops) > 0 else None
    rows = []
    for (name, c), solid, flow in zip(chosen, solids, flows):
        velocity = flow.velocity[STREAMLINE_AXIS]
        region = name in ("band", "host")
        what = f"{name + ' ' if region else ''}cell {c}, {last['label']}{'' if last['strain'] is None else ' %'}"
        # at the cell's corner in the specimen, so that it lies among the DEM's grains in ParaView
        write_vtk(out / f"velocity_{name}.vtk", solid, velocity, voxel, origin=last["cells"][c].get("lo", (0, 0, 0)),
                  title=f"{what}{'' if last['strain'] is None else ' (the last snapshot)'}, flow along x")
        k = flow.k[STREAMLINE_AXIS, STREAMLINE_AXIS] / DARCY
        which = f"the {name} cell of median porosity" if region else "one of the first cells"
        plot_streamlines(figures / f"streamlines_{name}.png", solid, velocity, STREAMLINE_AXIS, vmax=top, length=length,
                         title=f"{what}: flow along x, porosity {flow.porosity:.3f}, k_xx {k:.3g} D "
                               f"({which}; the figures share one colour scale)")
        rows.append({"region": name, "cell": c, "figure": f"figures/streamlines_{name}.png",
                     "vtk": f"velocity_{name}.vtk"})
    return rows


def solver_options(scene: Scene) -> dict:
    """The scene's options of every LBM solve, as the stage hands them to
    :func:`multiscale.lbm.permeability` (the walls follow ``analysis.lbm_walls``: a wall level given,
    or none).

    Parameters
    ----------
    scene : Scene
        The run's scene (``analysis.lbm_tol``, ``analysis.lbm_precision``, ``analysis.lbm_tau``).

    Returns
    -------
    dict
        ``tol`` (relative), ``precision`` (``"float32"`` or ``"float64"``) and ``tau`` (lattice units).
    """
    a = scene.analysis
    return {"tol": a.lbm_tol, "precision": a.lbm_precision, "tau": a.lbm_tau}


def lbm_stage(scene: Scene, out: Path, cells_dir: Path, comm) -> dict:
    """Run the ``lbm`` stage into ``out`` (collective over ``comm``); returns its summary.

    Parameters
    ----------
    scene : Scene
        The run's scene (``analysis.lbm_tol``, ``analysis.lbm_precision``, ``analysis.lbm_tau``,
        ``analysis.lbm_walls``).
    out : Path
        Folder to write ``lbm.json``, the VTK files and the streamline figures into.
    cells_dir : Path
        The ``cells`` stage's folder.
    comm : mpi4py communicator
        The ranks the cells are spread over.

    Returns
    -------
    dict
        ``cells_solved``, ``unconverged`` (cells short of ``tol``), ``median_mflups`` and ``max_mach``,
        on every rank.
    """
    from multiscale.lbm import permeability_cells

    out = Path(out)
    walls = scene.analysis.lbm_walls
    meta, images = collective(comm, lambda: load_cells(cells_dir))
    levels = collective(comm, lambda: load_levels(cells_dir)) if walls == "interpolated" else None
    flat, flat_levels, where = cell_list(meta, images, levels)
    refuse_open_cells(meta, flat, where)
    options = solver_options(scene)
    tol = options["tol"]
    voxel = meta["voxel_size"]
    last_s = len(meta["snapshots"]) - 1
    last = meta["snapshots"][last_s]
    regions = cell_regions(last["cells"])
    chosen = _shown_cells(last["cells"], regions)
    # the figures' cells keep their fields in the one solve of every cell
    shown = [where.index((last_s, c)) for _, c in chosen]
    results = permeability_cells(flat, voxel, wall_levels=flat_levels, keep=shown, comm=comm, **options)
    solids = [flat[i] for i in shown]
    flows = [results[i] for i in shown]

    def write() -> dict:
        snapshots = [{"strain": snap["strain"], "label": snap["label"], "cells": []} for snap in meta["snapshots"]]
        for (s, _), result in zip(where, results):
            snapshots[s]["cells"].append(_row(result))
        streamlines = _streamline_files(out, chosen, solids, flows, last, voxel, meta.get("d50"))
        unconverged = _log_outcome(results, tol)
        write_json_atomic(out / "lbm.json", {"voxel_size": voxel, "tol": tol, "precision": options["precision"],
                                             "walls": walls, "tau": options["tau"], "snapshots": snapshots,
                                             "streamlines": streamlines})
        return {"cells_solved": len(results), "unconverged": unconverged,
                "median_mflups": float(np.median([r.mflups for r in results])),
                "max_mach": float(max(r.mach_max for r in results))}

    return collective(comm, write)


# --------------------------------------------------------------------------- the stage declaration


def run(ctx: StageContext) -> dict:
    """The ``lbm`` stage (see the module doc); every rank calls it.

    Parameters
    ----------
    ctx : StageContext
        Scene, work folder, the ``cells`` input folder and the communicator.

    Returns
    -------
    dict
        The summary of :func:`lbm_stage`.
    """
    return lbm_stage(ctx.scene, ctx.work_dir, ctx.inputs["cells"], ctx.comm)


STAGE = Stage(name="lbm", requires=("cells",),
              keys=("analysis.lbm_tol", "analysis.lbm_precision", "analysis.lbm_walls", "analysis.lbm_tau"),
              function=run, collective=True, version="0.4.1")  # 0.4.1: the check averages three time levels
