"""The ``upscale`` pipeline stage: effective permeability of the band, the host and the specimen.

Per snapshot and region (band, host; or the image), the cells' symmetric LBM tensors are laid
side by side in one layer (a near-square ``a x b x 1`` block, in placement order: the band is a
layer) and upscaled by the mixed FEM, beside their arithmetic, harmonic and geometric means and
Kozeny-Carman. The specimen's cell field tiles the whole specimen with cells of the unit-cell
size; a cell whose centre lies in the band takes the tensor of a band cell, any other that of a
host cell (drawn with the scene's seed), so the band sits in the host as in the specimen.
An image's cells are upscaled in their own grid. Cells without a percolating path (k = 0) are
given eigenvalues of :data:`FLOOR` times the field's largest (counted in ``floored_cells``); such
a field is solved again with the floor raised :data:`FLOOR_RAISE` times, and each diagonal value
that grows with it is flagged in ``floor_limited`` (the FEM and the means): no percolating path of
cells carries it, so it is an upper bound of a zero permeability, not a measurement.

Output (``DIR/upscale/``): ``upscale.json`` and, for the last snapshot, ``specimen.xdmf`` of the
specimen's or the image's field (K in m^2 and, per load case as time steps 0, 1, 2, pressure in Pa
and flux in m/s; ParaView).
"""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np

from multiscale import DARCY
from multiscale.atomic import write_json_atomic
from multiscale.mpi import collective
from multiscale.rundir import REGIONS, cell_regions, load_cells, load_lbm, region_indices
from multiscale.scene import InputDataError, Scene
from multiscale.stagedef import Stage, StageContext

__all__ = ["upscale_stage", "FLOOR", "FLOOR_RAISE", "FLOOR_LIMITED_SHARE", "floor_limited", "layer_shape",
           "field_counts", "specimen_field", "snapshot_field", "choose_solver"]

log = logging.getLogger(__name__)

#: Relative eigenvalue floor for impermeable cells.
FLOOR = 1e-9
#: A field with floored cells is upscaled again with the floor this many times higher: a value that
#: grows with it comes from the floor, not from a percolating path of the cells.
FLOOR_RAISE = 10.0
#: The part of a value that grows with the floor above which it is flagged ``floor_limited``. A value
#: carried by a percolating path of cells changes by about FLOOR relative; one set by the floor by 1.
FLOOR_LIMITED_SHARE = 1e-3

#: Fields with more FEM cells than this use the iterative solver (MUMPS LU is slow beyond).
DIRECT_LIMIT = 4096
#: Most FEM cells of a field that LU solves again where GMRES failed: LU took 8.5 s and 0.32 GB on 4,913,
#: 48 s and 0.79 GB on 13,824 (floored 17^3 and 24^3 fields, one rank), so about 3-4 min and 2 GB here.
LU_FALLBACK_LIMIT = 8 * DIRECT_LIMIT


def layer_shape(n: int) -> tuple[int, int, int]:
    """The near-square ``(a, b, 1)`` block of ``n`` cells (``a >= b``, ``a b = n``).

    Parameters
    ----------
    n : int
        Number of cells, >= 1.

    Returns
    -------
    tuple of int
        ``(a, b, 1)`` with ``b`` the largest divisor of ``n`` not above sqrt(n).

    Examples
    --------
    >>> layer_shape(12), layer_shape(16), layer_shape(7)
    ((4, 3, 1), (4, 4, 1), (7, 1, 1))
    """
    b = max(d for d in range(1, int(math.isqrt(n)) + 1) if n % d == 0)
    return (n // b, b, 1)


def field_counts(lengths, cell: float) -> np.ndarray:
    """Cells per axis of a field that tiles a box of edge ``lengths`` [m] with cells of about ``cell`` [m]:
    ``max(1, round(length / cell))`` (rounding half to even).

    Parameters
    ----------
    lengths : array_like (3,)
        Box edge lengths [m].
    cell : float
        Target cell edge [m].

    Returns
    -------
    ndarray of int (3,)
        Cells along each axis, at least 1.

    Examples
    --------
    >>> field_counts([2.0, 2.4, 0.3], 1.0).tolist()
    [2, 2, 1]
    """
    return np.maximum(1, np.rint(np.asarray(lengths, float) / cell)).astype(int)


def specimen_field(box_lo, box_hi, cell: float, band: dict, band_k, host_k, seed: int):
    """Tensor field (nx, ny, nz, 3, 3) tiling the specimen box, and its cell edge lengths (3,).

    Counts per axis ``max(1, round(length / cell))``; a cell whose centre lies in the band
    (``|z - center| <= thickness / 2``) takes a tensor drawn from ``band_k``, else from ``host_k``.

    Parameters
    ----------
    box_lo, box_hi : array_like (3,)
        Corners of the specimen box [m].
    cell : float
        Target cell edge [m] (the unit-cell size).
    band : dict
        ``{"center": float, "thickness": float}`` of the band along z [m].
    band_k, host_k : sequence of ndarray (3, 3)
        The tensors [m^2] to draw from for band and host cells.
    seed : int
        Seed of the random draws.

    Returns
    -------
    field : ndarray (nx, ny, nz, 3, 3)
        Cell tensors [m^2].
    size : ndarray (3,)
        Cell edge lengths [m] (the box divided by the counts).
    inside : ndarray (nz,) of bool
        Which layers of cells lie in the band.

    Examples
    --------
    >>> field, size, inside = specimen_field([0, 0, 0], [2, 2, 3], 1.0, {"center": 1.5, "thickness": 1.0},
    ...                                      [2 * np.eye(3)], [np.eye(3)], seed=0)
    >>> field.shape, size, inside
    ((2, 2, 3, 3, 3), array([1., 1., 1.]), array([False,  True, False]))
    >>> field[0, 0, :, 0, 0]
    array([1., 2., 1.])
    """
    lo, hi = np.asarray(box_lo, float), np.asarray(box_hi, float)
    counts = field_counts(hi - lo, cell)
    size = (hi - lo) / counts
    z = lo[2] + size[2] * (np.arange(counts[2]) + 0.5)
    inside = np.abs(z - band["center"]) <= band["thickness"] / 2
    rng = np.random.default_rng(seed)
    field = np.empty(tuple(counts) + (3, 3))
    for k in range(counts[2]):
        pool = band_k if inside[k] else host_k
        picks = rng.integers(0, len(pool), size=(counts[0], counts[1]))
        field[:, :, k] = np.asarray(pool)[picks]
    return field, size, inside


#: Densest porosity taken for the smallest box the DEM can make: below random close packing (0.36) and
#: the crystal packings (0.26), so that :func:`check_mesh` refuses only fields that this stage would
#: refuse after the DEM
DENSEST_POROSITY = 0.2


def check_mesh(scene: Scene) -> None:
    """Refuse, before the DEM runs, an ``analysis.fem_refine`` at which the specimen's field (its box
    tiled by unit cells, :func:`field_counts`), or a band or host layer, would mesh into more
    than ``MAX_ELEMENTS`` tetrahedra even in the smallest box the DEM can make; warn where only the
    box expected at the target porosity would (this stage refuses it after the DEM and the LBM).

    Parameters
    ----------
    scene : Scene
        A DEM scene (dump and image scenes are not checked: their fields are known only to the
        cells stage).

    Raises
    ------
    InputDataError
        The one-line refusal, with the largest fem_refine for the expected box.
    """
    from multiscale.upscale._solver import MAX_ELEMENTS, REFINE_HINT, _tetrahedra

    if scene.source.kind != "dem":
        return
    a, size, cell = scene.analysis, scene.specimen_size(), scene.cell_size()
    shrink = ((1.0 - scene.loading.target_porosity) / (1.0 - DENSEST_POROSITY)) ** (1.0 / 3.0)

    def cells(scale: float) -> int:
        field = int(np.prod(field_counts([scale * n for n in size], cell)))
        return max(field, a.cells_in_band, a.cells_in_host)

    least, expected = cells(shrink), cells(1.0)
    at_least, at_expected = _tetrahedra((least,), a.fem_refine), _tetrahedra((expected,), a.fem_refine)
    most = math.floor((MAX_ELEMENTS / (6 * expected)) ** (1.0 / 3.0) + 1e-9)
    allowed = (f"fem_refine <= {most} for the box expected at porosity {scene.loading.target_porosity:g} (about "
               f"{expected} cells)" if most >= 1 else "no fem_refine: fewer or larger cells")
    if at_least <= MAX_ELEMENTS:
        if at_expected > MAX_ELEMENTS:
            log.warning("analysis.fem_refine = %d: the upscale stage will likely refuse the specimen's field "
                        "after the DEM and the LBM (%.3g tetrahedra, above %.0e); allowed: %s", a.fem_refine,
                        at_expected, MAX_ELEMENTS, allowed)
        return
    raise InputDataError(
        f"analysis.fem_refine = {a.fem_refine}: the specimen's field of at least {least} unit cells of {cell:.3g} m "
        f"would mesh into {at_least:.3g} tetrahedra or more (6 per cube, fem_refine^3 cubes a cell; checked before "
        f"the DEM runs); allowed: at most {MAX_ELEMENTS:.0e}, {allowed}. Hint: {REFINE_HINT}; or larger cells "
        "(analysis.cell_size_d50)")


def choose_solver(cells: int, refine: int) -> str:
    """MUMPS LU up to :data:`DIRECT_LIMIT` FEM cells (cells x refine^3), GMRES + AMG above.

    Parameters
    ----------
    cells : int
        Number of cells of the tensor field.
    refine : int
        Hexahedral subdivisions per cell edge (``analysis.fem_refine``).

    Returns
    -------
    str
        ``"direct"`` or ``"iterative"`` (the ``solver`` of :func:`multiscale.upscale.effective_permeability`).

    Examples
    --------
    >>> choose_solver(64, 4), choose_solver(65, 4)
    ('direct', 'iterative')
    """
    return "direct" if cells * refine**3 <= DIRECT_LIMIT else "iterative"


def snapshot_field(meta: dict, k_sym, regions, seed: int):
    """The specimen's tensor field of one snapshot (see :func:`specimen_field`), from ``cells.json``
    (``meta``), the cells' tensors and their regions; ``None`` where the snapshot lacks band or host cells.

    Parameters
    ----------
    meta : dict
        ``cells.json`` (``band``, ``specimen_box`` [m], ``cell_size`` [m]).
    k_sym : sequence of ndarray (3, 3)
        The symmetric LBM tensor [m^2] of every cell of the snapshot.
    regions : sequence of str
        Region of each cell (:func:`multiscale.rundir.cell_regions`).
    seed : int
        Seed of the draws (:func:`specimen_field`).

    Returns
    -------
    tuple or None
        ``(field, size, inside)`` of :func:`specimen_field`, or ``None``.
    """
    band = [k_sym[i] for i in region_indices(regions, "band")]
    host = [k_sym[i] for i in region_indices(regions, "host")]
    if meta["band"] is None or not band or not host:
        return None
    return specimen_field(*meta["specimen_box"], meta["cell_size"], meta["band"], band, host, seed)


def floor_limited(value, raised) -> list[bool]:
    """Which diagonal values of an upscaled or mean tensor the impermeable cells' floor sets.

    Parameters
    ----------
    value, raised : array_like, shape (3, 3)
        The tensor [m^2] of the field floored at :data:`FLOOR` and at ``FLOOR_RAISE * FLOOR``.

    Returns
    -------
    list of 3 bool
        Per axis, whether more than :data:`FLOOR_LIMITED_SHARE` of the value grows with the floor:
        no percolating path of cells carries it, so it is an upper bound of a zero permeability.

    Examples
    --------
    >>> floor_limited(np.diag([2e-12, 1e-21, 3e-12]), np.diag([2e-12, 1e-20, 3e-12 * (1 + 1e-8)]))
    [False, True, False]
    """
    a, b = np.diag(np.asarray(value, dtype=float)), np.diag(np.asarray(raised, dtype=float))
    return [bool(b_i - a_i > FLOOR_LIMITED_SHARE * (FLOOR_RAISE - 1) * a_i) for a_i, b_i in zip(a, b)]


def _upscale(k_field, size, scene: Scene, comm, xdmf=None, origin=(0.0, 0.0, 0.0)) -> tuple[dict, np.ndarray,
                                                                                          np.ndarray | None]:
    """FEM upscaling of a field: its JSON record, the floored tensors and, where cells were floored,
    the field with a raised floor (solved again, to tell which values the floor sets; else None).
    ``origin`` [m] places the field's mesh in the ``xdmf`` file (the specimen's corner)."""
    from multiscale.upscale import MAX_ELEMENTS, check_tensors, effective_permeability
    from multiscale.upscale._solver import REFINE_HINT, _tetrahedra

    values = np.linalg.eigvalsh(check_tensors(k_field, positive=False).reshape(-1, 3, 3))
    if values.max() <= 0:  # no cell percolates: k = 0 exactly, nothing to solve (a floor needs a largest k)
        log.info("upscale: no cell of a %s field percolates: k_eff = 0 (no specimen.xdmf)",
                 "x".join(map(str, np.shape(k_field)[:3])))
        return {"k_eff": np.zeros((3, 3)).tolist(), "cells": list(np.shape(k_field)[:3]),
                "cell_size": np.asarray(size).tolist(), "floored_cells": len(values), "floor_limited": [False] * 3,
                "solver": None, "dofs": 0, "seconds": 0.0}, np.zeros(np.shape(k_field)), None
    floored = check_tensors(k_field, FLOOR)
    if _tetrahedra(floored.shape[:3], scene.analysis.fem_refine) > MAX_ELEMENTS:  # named by the scene's key
        raise InputDataError(f"analysis.fem_refine = {scene.analysis.fem_refine}: the field of {floored.shape[:3]} "
                             f"cells would mesh into more than {MAX_ELEMENTS:.0e} tetrahedra. Hint: a lower fem_refine "
                             f"({REFINE_HINT})")
    n_floored = int(np.count_nonzero(values.min(axis=1) < FLOOR * values.max()))
    refine = scene.analysis.fem_refine
    solve = _Solves(lambda k, out, solver: effective_permeability(
        k, size, bc=scene.analysis.fem_bc, refine=refine, solver=solver, comm=comm, xdmf=out, origin=origin),
        choose_solver(int(np.prod(floored.shape[:3])), refine), floored.shape[:3], refine)
    result = solve(floored, xdmf)
    seconds = result.mesh_seconds + result.solve_seconds
    limited, raised = [False] * 3, None
    if n_floored:
        # only the floored eigenvalues raised: a cell's real small ones (above the floor) stay
        raised = check_tensors(k_field, FLOOR, lift=FLOOR_RAISE * FLOOR)
        again = solve(raised)
        limited, seconds = floor_limited(result.k_eff, again.k_eff), seconds + again.mesh_seconds + again.solve_seconds
    return {"k_eff": result.k_eff.tolist(), "cells": list(floored.shape[:3]), "cell_size": np.asarray(size).tolist(),
            "floored_cells": n_floored, "floor_limited": limited, "solver": solve.solver, "dofs": result.dofs,
            "seconds": seconds + solve.lost}, floored, raised


def _brief(exc: Exception) -> str:
    """An upscale error's message without its prefix and hint, to quote inside another."""
    return str(exc).split(". Hint")[0].removeprefix("upscale: ")


class _Solves:
    """The FEM solves of one field: ``run(k, out, solver)`` with the chosen solver; after a failed GMRES
    (which can stall on floored cells), LU for that solve and the later ones, up to
    :data:`LU_FALLBACK_LIMIT` FEM cells; ``lost`` counts the failed attempts' seconds."""

    def __init__(self, run, solver: str, cells: tuple, refine: int):
        self.run, self.solver, self.cells, self.lost = run, solver, tuple(cells), 0.0
        self.fem_cells = int(np.prod(self.cells)) * refine**3

    def __call__(self, k, out=None):
        start = time.perf_counter()
        try:
            return self.run(k, out, self.solver)
        except RuntimeError as exc:
            if self.solver != "iterative":
                raise
            self.lost += time.perf_counter() - start
            hint = ("Hint: a lower analysis.fem_refine (a smaller field for LU), or fewer impermeable cells "
                    "(larger cells: analysis.cell_size_d50)")
            if self.fem_cells > LU_FALLBACK_LIMIT:
                raise RuntimeError(f"upscale: {_brief(exc)}; the field's {self.fem_cells} FEM cells are more than "
                                   f"LU solves instead ({LU_FALLBACK_LIMIT}). {hint}") from None
            log.warning("upscale: %s; solving the %s field again with the direct solver (MUMPS LU: more memory)",
                        _brief(exc), "x".join(map(str, self.cells)))
            self.solver = "direct"
            try:
                return self.run(k, out, "direct")
            except RuntimeError as again:
                raise RuntimeError(f"upscale: {_brief(exc)}, and then {_brief(again)}. {hint}") from None


def _region(k_cells, porosities, d50, scene, comm, shape=None, size=1.0, xdmf=None) -> dict:
    from multiscale.upscale import arithmetic_mean, geometric_mean, harmonic_mean, kozeny_carman

    k_cells = np.asarray(k_cells)
    shape = shape or layer_shape(len(k_cells))
    field = k_cells.reshape(tuple(shape) + (3, 3))
    # the cell edge cancels in k_eff of a uniform-size block: a layer of band or host cells (placed side by
    # side, not where they lie) takes 1 m; an image's grid, written for ParaView, its own cells' edge
    fem, floored, raised = _upscale(field, size, scene, comm, xdmf=xdmf)
    porosity = float(np.mean(porosities))
    means = {"arithmetic": arithmetic_mean, "harmonic": harmonic_mean, "geometric": geometric_mean}
    out = {"fem": fem, "porosity": porosity, "kozeny_carman": None, "floor_limited": {"fem": fem["floor_limited"]}}
    impermeable = fem["solver"] is None  # every cell k = 0: so are the means
    for name, mean in means.items():
        value = np.zeros((3, 3)) if impermeable else mean(floored)
        out[name] = value.tolist()
        out["floor_limited"][name] = floor_limited(value, mean(raised)) if raised is not None else [False] * 3
    if d50 is not None and 0 < porosity < 1:
        out["kozeny_carman"] = float(kozeny_carman(porosity, d50))
    return out


def _warn_floor_limited(row: dict, comm) -> None:
    fields = {f"{region} cells": r["fem"] for region, r in row["regions"].items()}
    if row["specimen"] is not None and "image" not in row["regions"]:
        fields["specimen"] = row["specimen"]
    for name, fem in fields.items():
        axes = [axis for axis, limited in zip("xyz", fem["floor_limited"]) if limited]
        if axes and (comm is None or comm.rank == 0):
            log.warning("upscale: %s%s: k_eff along %s is set by the floor given to impermeable cells (no percolating "
                        "path of cells; %d of %d floored): an upper bound, read it as 0", name,
                        "" if row["strain"] is None else f" at {100 * row['strain']:g} % strain", ", ".join(axes),
                        fem["floored_cells"], int(np.prod(fem["cells"])))


def upscale_stage(scene: Scene, out: Path, cells_dir: Path, lbm_dir: Path, comm) -> dict:
    """Run the ``upscale`` stage into ``out`` (collective over ``comm``); returns its summary.

    Parameters
    ----------
    scene : Scene
        The run's scene (``analysis.fem_refine``, ``analysis.fem_bc``, ``seed``).
    out : Path
        Folder to write ``upscale.json`` and ``specimen.xdmf`` into.
    cells_dir, lbm_dir : Path
        The ``cells`` and ``lbm`` stages' folders.
    comm : mpi4py communicator
        The ranks that share the FEM solves.

    Returns
    -------
    dict
        ``k_<region>_darcy_last`` and ``k_specimen_darcy_last``: diagonals of the effective tensors
        of the last snapshot [darcy], on every rank.
    """
    out = Path(out)
    meta = collective(comm, lambda: load_cells(cells_dir)[0])
    tensors = collective(comm, lambda: load_lbm(lbm_dir))
    rows = []
    for s, (snap, lbm) in enumerate(zip(meta["snapshots"], tensors["snapshots"])):
        regions = cell_regions(snap["cells"])
        k_sym = [np.asarray(c["k_sym"]) for c in lbm["cells"]]
        row = {"strain": snap["strain"], "label": snap["label"], "regions": {}, "specimen": None}
        last = s == len(meta["snapshots"]) - 1
        for region in REGIONS:
            idx = region_indices(regions, region)
            if not idx:
                continue
            image = {"shape": tuple(meta["grid"]), "size": meta["cell_size"],
                     "xdmf": str(out / "specimen.xdmf") if last else None} if region == "image" else {}
            row["regions"][region] = _region([k_sym[i] for i in idx], [lbm["cells"][i]["porosity"] for i in idx],
                                             meta["d50"], scene, comm, **image)
        specimen = snapshot_field(meta, k_sym, regions, scene.seed)
        if specimen is not None:
            field, size, inside = specimen
            xdmf = str(out / "specimen.xdmf") if last else None
            # in the grains' frame, where ParaView shows dem/particles.pvd
            row["specimen"] = _upscale(field, size, scene, comm, xdmf=xdmf, origin=meta["specimen_box"][0])[0]
            row["specimen"]["band_layers"] = [bool(b) for b in inside]
        elif "image" in row["regions"]:
            row["specimen"] = row["regions"]["image"]["fem"]
        _warn_floor_limited(row, comm)
        rows.append(row)

    def write() -> dict:
        write_json_atomic(out / "upscale.json", {"bc": scene.analysis.fem_bc, "refine": scene.analysis.fem_refine,
                                                 "floor": FLOOR, "snapshots": rows})
        last = rows[-1]
        summary = {f"k_{r}_darcy_last": (np.diag(v["fem"]["k_eff"]) / DARCY).tolist()
                   for r, v in last["regions"].items()}
        if last["specimen"] is not None:
            summary["k_specimen_darcy_last"] = (np.diag(last["specimen"]["k_eff"]) / DARCY).tolist()
        return summary

    return collective(comm, write)


# --------------------------------------------------------------------------- the stage declaration


def run(ctx: StageContext) -> dict:
    """The ``upscale`` stage (see the module doc); every rank calls it.

    Parameters
    ----------
    ctx : StageContext
        Scene, work folder, the ``cells`` and ``lbm`` input folders and the communicator.

    Returns
    -------
    dict
        The summary of :func:`upscale_stage`.
    """
    return upscale_stage(ctx.scene, ctx.work_dir, ctx.inputs["cells"], ctx.inputs["lbm"], ctx.comm)


STAGE = Stage(name="upscale", requires=("cells", "lbm"), keys=("analysis.fem_refine", "analysis.fem_bc"),
              upstream_keys=("specimen.seed",), function=run, collective=True, precheck=check_mesh,
              # 0.3.0: floor_limited, k_eff = 0 without a percolating cell, an image's xdmf; 0.3.1: the
              # specimen's xdmf at the specimen's place among the grains
              version="0.3.1")
