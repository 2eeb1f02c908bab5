"""The ``topology`` pipeline stage: Euler characteristic of every cell's pore space, and the
Cheeger constant and the contact fabric of the contact network in and out of the band, at every
snapshot.

Output (``DIR/topology/``): ``topology.json`` and, per snapshot with contacts,
``cheeger_<label>.json`` (the sampled boxes) and ``figures/cheeger_<label>.png`` (the paper's Fig. 3).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from multiscale.atomic import write_json_atomic
from multiscale.rundir import cell_regions, load_cells, load_snapshot, region_indices
from multiscale.scene import Scene
from multiscale.stagedef import Stage, StageContext

__all__ = ["topology_stage", "cheeger_box_volumes", "compile_jobs"]

log = logging.getLogger(__name__)


#: Edges of the Cheeger sample boxes in d50: the paper's 1 to 512 mm^3 read with 1 mm = 1 d50.
CHEEGER_BOX_EDGES_D50 = tuple(range(1, 9))


def cheeger_box_volumes(d50: float, smallest_length: float) -> list[float]:
    """Sample-box volumes [m^3]: (k d50)^3 for k = 1 ... 8.

    The paper samples boxes of 1 to 512 mm^3; its lengths are consistent only when 1 mm of the
    paper is 1 d50 (README, "Reading the paper"), so its boxes are cubes of side 1 to 8 d50. Only
    edges shorter than the specimen's smallest length are kept.

    Parameters
    ----------
    d50 : float
        Median grain diameter [m].
    smallest_length : float
        The specimen's smallest horizontal period [m]; a box edge must stay below it.

    Returns
    -------
    list of float
        Box volumes [m^3], increasing.

    Examples
    --------
    >>> [round(v / 0.01**3) for v in cheeger_box_volumes(0.01, 0.055)]
    [1, 8, 27, 64, 125]
    """
    return [(k * d50) ** 3 for k in CHEEGER_BOX_EDGES_D50 if k * d50 < smallest_length]


def cheeger_by_size(samples, d50: float, particles=None, tile: float | None = None) -> list[dict]:
    """Per box size: edge [d50], mean grains and mean Cheeger quotient in the band and the host,
    and whether the band's mean lies below the host's (the paper's Fig. 3 read size by size).

    Parameters
    ----------
    samples : CheegerSamples
        The sampled boxes (:func:`multiscale.topology.cheeger_sampling`).
    d50 : float
        Median grain diameter [m], the unit of the box edges reported.
    particles : Particles, optional
        The grains, for their box: with ``tile`` and the boxes' centres, the tiles' jackknife below.
    tile : float, optional
        The smallest tile side [m] (the pipeline: a unit cell's edge, 4 d50).

    Returns
    -------
    list of dict
        One row per box volume, increasing: ``edge_d50``; per region (``band``, ``host``)
        ``<region>_samples``, ``<region>_grains_mean``, ``<region>_mean`` (``None`` without
        samples) and ``<region>_se``, the standard error of that mean over the sampled boxes (``None``
        under two): the Monte Carlo error of sampling this specimen, not the spread between specimens;
        and ``band_below_host`` (``None`` unless both regions have samples). With ``particles`` and
        ``tile``: ``tiles``, the x-y tiles of side ``max(tile, box edge)`` that hold a box centre
        (:func:`multiscale.homogenize.point_tiles`), ``<region>_tiles``, those that hold a box of the
        region, and the delete-one-tile jackknife errors ``<region>_se_tiles`` (over the region's
        tiles) and ``band_minus_host_se_tiles`` (over ``tiles``, the same tile left out of both
        regions): the error of the mean as a value of the material, from the specimen's finite
        extent, as if its tiles were independent (boxes near a tile's border overlap its
        neighbour's: if anything low), where the sampling's error treats overlapping boxes as
        independent and falls to 0 with more boxes; ``None`` under two tiles or where leaving one
        out empties a region.
    """
    rows = []
    for size in np.unique(samples.size):
        row = {"edge_d50": round(float(size) ** (1 / 3) / d50, 6)}
        for region, inside in (("band", True), ("host", False)):
            sel = (samples.size == size) & (samples.inside == inside)
            row[f"{region}_samples"] = int(sel.sum())
            row[f"{region}_grains_mean"] = float(samples.n_particles[sel].mean()) if sel.any() else None
            row[f"{region}_mean"] = float(samples.quotient[sel].mean()) if sel.any() else None
            row[f"{region}_se"] = (float(samples.quotient[sel].std(ddof=1) / np.sqrt(sel.sum())) if sel.sum() > 1
                                   else None)
        both = row["band_mean"] is not None and row["host_mean"] is not None
        row["band_below_host"] = bool(row["band_mean"] < row["host_mean"]) if both else None
        if particles is not None and tile is not None and samples.center is not None:
            row.update(_tile_errors(samples, samples.size == size, particles, max(tile, float(size) ** (1 / 3))))
        rows.append(row)
    return rows


def _tile_errors(samples, at_size: np.ndarray, particles, tile: float) -> dict:
    """The delete-one-tile jackknife errors of one box size's means (see :func:`cheeger_by_size`)."""
    from multiscale.homogenize import jackknife_error, point_tiles

    label = np.unique(point_tiles(particles, samples.center[at_size], tile), return_inverse=True)[1]
    g = int(label.max()) + 1
    inside, q = samples.inside[at_size], samples.quotient[at_size]
    left, out = {}, {"tiles": g}
    for region, side in (("band", inside), ("host", ~inside)):
        total, count = np.bincount(label, q * side, g), np.bincount(label, side.astype(float), g)
        rest = count.sum() - count
        left[region] = np.where(rest > 0, total.sum() - total, np.nan) / np.where(rest > 0, rest, 1.0)
        values = left[region][count > 0]  # the tiles this region has boxes in
        out[f"{region}_tiles"] = len(values)
        out[f"{region}_se_tiles"] = jackknife_error(values) if len(values) > 1 and np.isfinite(values).all() else None
    difference = left["band"] - left["host"]
    out["band_minus_host_se_tiles"] = jackknife_error(difference) if g > 1 and np.isfinite(difference).all() else None
    return out


def first_below_one(by_size: list[dict], region: str) -> dict | None:
    """The smallest box size at which the region's mean quotient is below 1 and stays below 1 for
    every larger size: ``{"edge_d50", "grains_mean"}``, or ``None`` when it never does.

    Parameters
    ----------
    by_size : list of dict
        Rows of :func:`cheeger_by_size`, by increasing box size.
    region : {"band", "host"}
        Which region's mean quotient to read.

    Returns
    -------
    dict or None
        ``{"edge_d50": float, "grains_mean": float}`` of that size, or ``None``.

    Examples
    --------
    >>> rows = [{"edge_d50": e, "band_mean": q, "band_grains_mean": 10.0 * e ** 3}
    ...         for e, q in ((1.0, 1.4), (2.0, 0.9), (3.0, 1.1), (4.0, 0.8), (5.0, 0.7))]
    >>> first_below_one(rows, "band")
    {'edge_d50': 4.0, 'grains_mean': 640.0}
    >>> first_below_one(rows[:3], "band") is None
    True
    """
    found = None
    for row in reversed(by_size):
        mean = row[f"{region}_mean"]
        if mean is None or mean >= 1:
            break
        found = {"edge_d50": row["edge_d50"], "grains_mean": row[f"{region}_grains_mean"]}
    return found


def _cheeger(particles, contacts, band: dict, d50: float, scene: Scene, tile: float) -> tuple[dict, dict]:
    """The Cheeger results of one snapshot (the jackknife's smallest tile ``tile`` [m]), and what
    :func:`_write_cheeger` writes of it."""
    from multiscale.topology import cheeger_bounds, cheeger_sampling, contact_graph

    graph = contact_graph(contacts, particles.n)
    z = particles.x[:, 2]
    margin = scene.analysis.platen_margin_d50 * d50
    inside = np.abs(z - band["center"]) <= band["thickness"] / 2
    away = (z >= z.min() + margin) & (z <= z.max() - margin)
    centers_in, centers_out = particles.x[inside], particles.x[~inside & away]
    if len(centers_in) == 0 or len(centers_out) == 0:
        raise ValueError(f"Cheeger sampling: {len(centers_in)} grain centres in the band and {len(centers_out)} in "
                         f"the host at least analysis.platen_margin_d50 = {scene.analysis.platen_margin_d50:g} d50 "
                         "from the platens. Hint: lower platen_margin_d50 or use a taller specimen")
    sizes = cheeger_box_volumes(d50, float(particles.period[:2].min()))
    samples = cheeger_sampling(graph, particles, centers_in, centers_out, sizes,
                               samples=scene.analysis.cheeger_samples, seed=scene.seed)
    bounds = cheeger_bounds(graph)
    largest = samples.size == max(sizes)

    def mean_of_largest(inside: bool):  # the quotient falls with |A|: its large-box value
        sel = largest & (samples.inside == inside)
        return float(samples.quotient[sel].mean()) if sel.any() else None

    by_size = cheeger_by_size(samples, d50, particles, tile)
    return ({"band_mean": samples.mean_quotient(True), "host_mean": samples.mean_quotient(False),
            "band_largest_boxes": mean_of_largest(True), "host_largest_boxes": mean_of_largest(False),
            "largest_box_edge_d50": max(sizes) ** (1 / 3) / d50, "by_size": by_size,
            "band_below_one": first_below_one(by_size, "band"), "host_below_one": first_below_one(by_size, "host"),
            "band_below_host_at_every_size": all(r["band_below_host"] for r in by_size),
            "samples": len(samples.quotient), "n_empty": samples.n_empty, "n_too_large": samples.n_too_large,
            "spectral": {"lambda2": bounds.lambda2, "conductance_lower": bounds.lower,
                         "conductance_upper": bounds.upper, "sweep_conductance": bounds.sweep.conductance,
                         "sweep_edge_expansion": bounds.sweep.edge_expansion, "n_components": bounds.n_components,
                         "n_isolated": bounds.n_isolated, "analysed_nodes": bounds.analysed_nodes}},
            {"sizes": sizes, "samples": samples, "d50": d50, "band_thickness": band["thickness"]})


def _fabric(particles, contacts, band: dict, d50: float, tile: float) -> dict:
    """Contact fabric and coordination of the specimen, the band and the host of one snapshot: per
    region ``None`` (fewer than two load-bearing contacts) or ``tensor``, ``deviator`` (phi_1 - phi_3),
    ``deviator_se`` (jackknife over x-y tiles of side ``tile`` [m]; ``None`` with one tile),
    ``angle_xz_deg``, ``contacts``, ``tiles`` (the jackknife's groups), ``coordination`` (load-bearing
    contacts per grain whose centre lies in the region) and ``strong``, the deviator, error, axis and contacts of the
    strong network alone (normal force above the region's mean; Radjai, Wolf, Jean and Moreau 1998,
    Bimodal character of stress transmission in granular packings, Phys. Rev. Lett. 80, 61-64).
    ``stress_fabric``: the anisotropies of normals, normal and tangential forces and the stress ratio
    they carry (:func:`_stress_fabric_row`).
    The regions are the slabs of the Love-Weber stresses
    (:func:`multiscale.homogenize.region_slabs`, the platens' layers of one d50 left out), a contact
    in the slab of its contact point. ``band_minus_host``: the band's phi_1 - phi_3 less the host's
    and its paired jackknife error over the same tiles (:func:`multiscale.homogenize.fabric_contrast`;
    ``se`` ``None`` with one tile) and their number ``tiles``, or ``None`` without both regions; its
    ``stress_fabric`` the same for each stress-force-fabric tensor (:func:`_stress_fabric_contrast`;
    ``None`` where a slab has no decomposition)."""
    from multiscale.homogenize import contact_fabric, fabric_contrast, region_slabs, slab_contacts, tile_groups

    groups = tile_groups(particles, contacts, tile)
    force = contacts.normal_force()
    bearing = force > 0
    degree = (np.bincount(contacts.i[bearing], minlength=particles.n)
              + np.bincount(contacts.j[bearing], minlength=particles.n))
    z = particles.x[:, 2]
    out, masks = {}, {}
    for region, slabs in region_slabs(particles, band["center"], band["thickness"], d50).items():
        mask, grains = np.zeros(contacts.m, dtype=bool), np.zeros(particles.n, dtype=bool)
        for lo, hi in slabs:
            if hi > lo:
                mask |= slab_contacts(particles, contacts, lo, hi)
                grains |= (z >= lo) & (z < hi)
        if np.count_nonzero(mask & bearing) < 2:
            out[region] = None
            continue
        masks[region] = mask
        f = contact_fabric(contacts, mask, groups)
        out[region] = {**_fabric_row(f), "tensor": f.tensor.tolist(),
                       "coordination": float(degree[grains].mean()) if grains.any() else None}
        # Radjai et al. (1998)'s strong network: the contacts whose normal force exceeds the region's mean
        strong = mask & (force > force[mask & bearing].mean())
        out[region]["strong"] = _fabric_row(contact_fabric(contacts, strong, groups)) if strong.sum() > 1 else None
        out[region]["stress_fabric"] = _stress_fabric_row(contacts, mask, region)
    out["band_minus_host"] = None
    if "band" in masks and "host" in masks:
        difference, se = fabric_contrast(contacts, masks["band"], masks["host"], groups)
        tiles = np.unique(groups[(masks["band"] | masks["host"]) & bearing]).size  # the jackknife's groups
        out["band_minus_host"] = {"difference": difference, "se": None if np.isnan(se) else se, "tiles": int(tiles),
                                  "stress_fabric": None}
        if out["band"]["stress_fabric"] and out["host"]["stress_fabric"]:
            out["band_minus_host"]["stress_fabric"] = _stress_fabric_contrast(contacts, masks, groups)
    return out


def _stress_fabric_contrast(contacts, masks: dict, groups) -> dict:
    """band - host of each stress-force-fabric tensor and its paired jackknife error over the same tiles
    (:func:`multiscale.homogenize.stress_fabric_contrast`) as JSON: ``difference`` and ``se``, each a
    dict of (3, 3) lists; ``se`` ``None`` with one tile, or where leaving a tile out leaves a slab under two
    load-bearing contacts or beyond the decomposition's expansion."""
    from multiscale.homogenize import stress_fabric_contrast

    difference, se = stress_fabric_contrast(contacts, masks["band"], masks["host"], groups)
    defined = not any(np.isnan(e).any() for e in se.values())
    return {"difference": {k: v.tolist() for k, v in difference.items()},
            "se": {k: v.tolist() for k, v in se.items()} if defined else None}


def _stress_fabric_row(contacts, mask, region: str) -> dict | None:
    """The stress-force-fabric decomposition of the contacts ``mask`` as JSON (:func:`multiscale.homogenize.
    stress_fabric`: ``contact``, ``normal``, ``tangential``, ``measured``, ``predicted``, ``model`` tensors
    and ``mean_normal_force`` [N]), or None where the fabric lies beyond its second-order expansion."""
    from multiscale.errors import BeyondExpansion
    from multiscale.homogenize import STRESS_FABRIC_TENSORS, stress_fabric

    try:
        sf = stress_fabric(contacts, mask)
    except BeyondExpansion as exc:
        log.warning("%s: the stress-force-fabric decomposition left out: %s", region, exc)
        return None
    return {**{k: getattr(sf, k).tolist() for k in STRESS_FABRIC_TENSORS}, "mean_normal_force": sf.mean_normal_force}


def _fabric_row(f) -> dict:
    """The JSON row of a :class:`multiscale.homogenize.Fabric`: deviator, its error, axis, contacts and
    the jackknife's tiles."""
    return {"deviator": f.deviator, "deviator_se": None if np.isnan(f.deviator_se) else f.deviator_se,
            "angle_xz_deg": f.angle_xz, "contacts": f.contacts, "tiles": f.groups}


def _write_cheeger(out: Path, label: str, files: dict, figure: bool) -> None:
    """``cheeger_<label>.json`` (the sampled boxes) and, with ``figure``, the paper's Fig. 3."""
    from multiscale.topology import plot_cheeger

    samples = files["samples"]
    write_json_atomic(out / f"cheeger_{label}.json", {"box_volumes_m3": files["sizes"], "samples": samples.rows(),
                                                       "n_empty": samples.n_empty, "n_too_large": samples.n_too_large})
    if figure:
        (out / "figures").mkdir(exist_ok=True)
        plot_cheeger(samples, out / "figures" / f"cheeger_{label}.png", d50=files["d50"],
                     band_thickness=files["band_thickness"],
                     title=f"Cheeger quotient vs grains, {label} % shear strain (boxes of 1-8 d50; labels: side in d50)")


def _snapshot(scene: Scene, meta: dict, solids, snap: dict, dem_dir: Path | None) -> tuple[dict, dict | None]:
    """The row of ``topology.json`` of one snapshot, and its Cheeger files (``None`` without contacts)."""
    from multiscale.topology import euler_characteristic, euler_exact_cell

    euler = [int(euler_characteristic(~solid)) for solid in solids]
    cheeger = exact = files = fabric = None
    if dem_dir is not None:
        particles, contacts = load_snapshot(dem_dir, snap["strain"])
        # the resolution-free value from the spheres themselves, beside the voxel count
        exact = [euler_exact_cell(particles, c["lo"], c["hi"]) for c in snap["cells"]]
        if contacts is not None and meta["band"] is not None:
            cheeger, files = _cheeger(particles, contacts, meta["band"], meta["d50"], scene, meta["cell_size"])
            fabric = _fabric(particles, contacts, meta["band"], meta["d50"], meta["cell_size"])
    return ({"strain": snap["strain"], "label": snap["label"], "euler_cells": euler, "euler_exact_cells": exact,
             "cheeger": cheeger, "fabric": fabric}, files)


def compile_jobs() -> list:
    """One call per group of the stage's numba kernels, on four overlapping grains with the argument
    types a snapshot passes, costliest first: the nerve kernels of the exact Euler characteristic, then
    the voxel count and the Cheeger boxes. Ranks that share a kernel cache compile one group each and
    load the other's from disk (numba ``cache=True``), as the lbm stage does, instead of every rank
    compiling all of them on a fresh cache.

    Returns
    -------
    list of callable
        Each compiles (or loads) one group of kernels when called; results are discarded.
    """
    from multiscale.dem.data import Contacts, Particles
    from multiscale.topology import cheeger_sampling, contact_graph, euler_characteristic, euler_exact_cell

    # every pair, triple and the four overlap, across the box's faces: every nerve kernel runs
    x = np.array([[0.2, 0.2, 0.5], [0.6, 0.3, 0.5], [0.4, 0.65, 0.5], [0.45, 0.4, 0.8]])
    grains = Particles.from_spheres(x, np.full(4, 0.3), [0, 0, 0], [1, 1, 1])
    pairs = np.array([[0, 1], [0, 2], [1, 2], [2, 3]])
    contacts = Contacts(i=pairs[:, 0], j=pairs[:, 1], force=np.zeros((4, 3)), branch=x[pairs[:, 1]] - x[pairs[:, 0]],
                        periodic=np.zeros(4, dtype=bool))

    def voxel_and_cheeger() -> None:
        euler_characteristic(np.zeros((2, 2, 2), dtype=bool))
        cheeger_sampling(contact_graph(contacts, grains.n), grains, x[:2], x[2:], [0.1], samples=2, seed=0)

    return [lambda: euler_exact_cell(grains, [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]), voxel_and_cheeger]


def topology_stage(scene: Scene, out: Path, cells_dir: Path, dem_dir: Path | None, comm=None) -> dict:
    """Run the ``topology`` stage into ``out``; returns its summary.

    The Euler-Poincare characteristic is that of each cell's pore space: the voxel count of the
    paper (26-connected pores, the cell padded with solid; :func:`multiscale.topology.euler_characteristic`)
    and, where the grains are known (DEM and dump sources), the exact value of the box minus the
    balls (:func:`multiscale.topology.euler_exact_cell`). The Cheeger
    quotients and the contact fabric (:func:`multiscale.homogenize.contact_fabric`, in the slabs of the
    band and the host) need contacts: for an image, or a dump without contact dumps, they are ``None``.
    Collective: the snapshots are spread over the ranks of ``comm`` (each is seeded alike, so the
    results do not depend on the number of ranks); rank 0 writes.

    Parameters
    ----------
    scene : Scene
        The run's scene (``analysis.platen_margin_d50``, ``analysis.cheeger_samples``, ``seed``).
    out : Path
        Folder to write ``topology.json``, the ``cheeger_<label>.json`` and the figure into.
    cells_dir : Path
        The ``cells`` stage's folder.
    dem_dir : Path or None
        The ``dem`` stage's folder (grains and contacts), ``None`` for an image.
    comm : mpi4py communicator, optional
        Default :func:`multiscale.mpi.world`.

    Returns
    -------
    dict
        Summary (on every rank): ``euler_<region>_last`` (and ``euler_exact_<region>_last``) for the
        last snapshot, and ``cheeger_band_last``, ``cheeger_host_last``, ``fabric_band_last``,
        ``fabric_host_last`` (phi_1 - phi_3 of the contact normals) where contacts are known.

    Raises
    ------
    ValueError
        When the band or the host holds no grain centre for the Cheeger sampling.
    """
    from multiscale._console import progress
    from multiscale.mpi import collective, round_robin, world

    comm = comm or world()
    out = Path(out)
    meta, images = load_cells(cells_dir)
    snaps = meta["snapshots"]
    # on a fresh kernel cache each rank compiles some kernels; an image has no grains: its snapshots
    # run the voxel count alone
    if dem_dir is not None and len(snaps) > 1 and comm.size > 1:
        jobs = compile_jobs()
        round_robin(comm, len(jobs), lambda i: jobs[i]())
    # snapshot k on rank k % size, the results on rank 0, which writes them
    done = round_robin(comm, len(snaps), lambda k: _snapshot(scene, meta, images[snaps[k]["label"]], snaps[k],
                                                             dem_dir),
                       root=0, loop=lambda items: progress(items, "topology", disable=comm.rank != 0))
    return collective(comm, lambda: _write(out, meta, done))


def _write(out: Path, meta: dict, done: list) -> dict:
    """Write ``topology.json`` and the Cheeger files of every snapshot; the stage's summary."""
    rows = [row for row, _ in done]
    for k, (row, files) in enumerate(done):
        if files is not None:
            _write_cheeger(out, row["label"], files, figure=k == len(done) - 1)
    vox = meta["d50"] / meta["voxel_size"] if meta.get("d50") else None
    write_json_atomic(out / "topology.json", {"connectivity": 26, "voxels_per_d50": vox, "snapshots": rows})
    regions = cell_regions(meta["snapshots"][-1]["cells"])
    summary = {"voxels_per_d50": vox} if vox else {}  # chi is a voxel measure: quoted with its resolution
    for region in sorted(set(regions)):
        idx = region_indices(regions, region)
        summary[f"euler_{region}_last"] = float(np.mean([rows[-1]["euler_cells"][i] for i in idx]))
        if rows[-1]["euler_exact_cells"] is not None:
            summary[f"euler_exact_{region}_last"] = float(np.mean([rows[-1]["euler_exact_cells"][i] for i in idx]))
    if rows[-1]["cheeger"] is not None:
        summary["cheeger_band_last"] = rows[-1]["cheeger"]["band_mean"]
        summary["cheeger_host_last"] = rows[-1]["cheeger"]["host_mean"]
    for region in ("band", "host"):
        fabric = (rows[-1]["fabric"] or {}).get(region)
        if fabric is not None:
            summary[f"fabric_{region}_last"] = fabric["deviator"]
    return summary


# --------------------------------------------------------------------------- the stage declaration


def run(ctx: StageContext) -> dict:
    """The ``topology`` stage (see the module doc).

    Parameters
    ----------
    ctx : StageContext
        Scene, work folder and the ``cells`` (and ``dem``) input folders.

    Returns
    -------
    dict
        The summary of :func:`topology_stage`.
    """
    return topology_stage(ctx.scene, ctx.work_dir, ctx.inputs["cells"], ctx.inputs.get("dem"), ctx.comm)


STAGE = Stage(name="topology", requires=("dem", "cells"),
              keys=("analysis.platen_margin_d50", "analysis.cheeger_samples"),
              upstream_keys=("specimen.seed",), function=run, collective=True,
              version="0.4.7")  # 0.3.0: Cheeger boxes of side 1-8 d50, exact Euler characteristic; 0.4.0: contact
    # fabric; 0.4.1: the Cheeger means' standard errors; 0.4.2: the strong network's fabric; 0.4.3: band - host
    # of the fabric with its paired jackknife error; 0.4.4: the stress-force-fabric decomposition; 0.4.5: its
    # model at all orders, a refusal on the whole sphere; 0.4.6: the Cheeger means' tile jackknife, the boxes' centres;
    # 0.4.7: band - host of the stress-force-fabric tensors with their paired jackknife errors, each region's
    # Cheeger tiles
