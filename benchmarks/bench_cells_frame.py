"""Eulerian unit cells against cells that follow their grains: porosity, chi and stress of a finished run.

The ``cells`` stage places its boxes on the last (most sheared) snapshot and cuts the same boxes, fixed
in space, from every snapshot (Eulerian cells); the band's stress comes from a slab fixed in the same
way, the host's from the rest between each snapshot's platen layers. The specimen shears and dilates
(its top rises by 1.6 d50 from 0 to 12 % in the paper record's run), so the material in a fixed box drifts. For each
snapshot of a finished DEM run this also cuts each cell's box moved with its grains
(:func:`multiscale.band.follow_box`: translated by the mean displacement of the grains whose centres
lie in it at the last snapshot), and the last snapshot's band and host slabs moved along z with
theirs (clipped to the snapshot's platen layers, as the stage's slabs are), and reports per region,
in both frames:

- the cells' mean porosity, voxel chi (the topology stage's rule: 26-connected pores at the run's
  resolution) and exact chi of the union of balls (``--no-exact`` leaves it out);
- the slabs' stress ratio tau/sigma_n = sigma_xz / -sigma_zz and mean pressure [Pa];
- the change from the first snapshot to the last (the paper's figures), the two frames' difference
  in it with its paired standard error across the region's cells, and the report's verdicts on it
  (the band's porosity change above the host's beyond the 95 % Welch interval; the band's chi rising
  and the host's falling beyond the 95 % t interval of the paired change) in both frames.

At the last snapshot the two frames are the same boxes. The Eulerian values are computed again here
and checked against the run's ``cells.json`` and ``topology.json`` (the same rule, the same numbers).

Run: ``python3 benchmarks/bench_cells_frame.py --run DIR [--no-exact]`` (a DEM run with its ``cells``
stage; ``topology`` too for the check of chi); writes ``benchmarks/results/bench_cells_frame_<run name>.json``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from multiscale.band import follow_box
from multiscale.homogenize import region_slabs, slab_stress
from multiscale.report.text import _above, _trend  # the report's own checks, in both frames
from multiscale.rundir import cell_regions, load_cells, load_snapshot, stage_dir
from multiscale.topology import euler_characteristic, euler_exact_cell
from multiscale.voxel import porosity, voxelize

from _common import write_result


def _slab_values(particles, contacts, slabs) -> dict:
    """Stress ratio and mean pressure [Pa] of the volume-weighted Love-Weber stress of the slabs
    ``[(lo, hi), ...]`` along z together; None for both where every slab is empty (as the stage gives)."""
    total, volume = np.zeros((3, 3)), 0.0
    for a, b in slabs:
        if b > a:
            total += slab_stress(particles, contacts, a, b) * (b - a)
            volume += b - a
    if volume == 0:
        return {"stress_ratio": None, "pressure": None}
    sigma = total / volume
    return {"stress_ratio": float(sigma[0, 2] / -sigma[2, 2]), "pressure": float(-np.trace(sigma) / 3)}


def _z_shifts(last, particles, slabs) -> list:
    """How far [m] along z each slab ``(lo, hi)`` of the last snapshot moves with its grains into ``particles``."""
    lo, hi = last.box_lo.copy(), last.box_hi.copy()
    out = []
    for a, b in slabs:
        lo[2], hi[2] = a, b
        out.append(float(follow_box(last, particles, lo, hi)[0][2] - a))
    return out


def _cell_values(particles, lo, hi, voxel: float, exact: bool) -> dict:
    solid = voxelize(particles, lo, hi, voxel)
    return {"porosity": porosity(solid), "euler": int(euler_characteristic(~solid)),
            "euler_exact": int(euler_exact_cell(particles, lo, hi)) if exact else None}


def _snapshot(meta: dict, snap: dict, last, dem_dir: Path, exact: bool) -> dict:
    """Both frames' cell values and slab stresses of one snapshot."""
    particles, contacts = load_snapshot(dem_dir, snap["strain"])
    band, d50, voxel = meta["band"], meta["d50"], meta["voxel_size"]
    cells = []
    for row in snap["cells"]:
        lo, hi = np.asarray(row["lo"]), np.asarray(row["hi"])
        moved_lo, moved_hi, grains = follow_box(last, particles, lo, hi)
        cells.append({"eulerian": _cell_values(particles, lo, hi, voxel, exact),
                      "following": _cell_values(particles, moved_lo, moved_hi, voxel, exact),
                      "shift_d50": ((moved_lo - lo) / d50).tolist(), "grains": grains})
    now = region_slabs(particles, band["center"], band["thickness"], d50)
    then = region_slabs(last, band["center"], band["thickness"], d50)
    (bottom, top), = now["specimen"]
    stress = {}
    for region in ("band", "host") if contacts is not None else ():
        shifts = _z_shifts(last, particles, then[region])
        moved = [(max(a + dz, bottom), min(b + dz, top)) for (a, b), dz in zip(then[region], shifts)]
        stress[region] = {"eulerian": _slab_values(particles, contacts, now[region]),
                          "following": _slab_values(particles, contacts, moved),
                          "shift_d50": [dz / d50 for dz in shifts]}
    return {"strain": snap["strain"], "label": snap["label"], "cells": cells, "stress": stress}


FRAMES = ("eulerian", "following")
#: The sign of the paper's claim on each region's chi (the band's rises, the host's falls), as the report checks it
CHI_SIGN = {"band": 1, "host": -1}


def _paired(first: list, second: list) -> dict:
    """Mean of ``second - first`` and its standard error (paired, across cells)."""
    d = np.asarray(second, dtype=float) - np.asarray(first, dtype=float)
    se = float(np.std(d, ddof=1) / math.sqrt(len(d))) if len(d) > 1 else None
    return {"mean": float(d.mean()), "standard_error": se}


def _changes(rows: list, idx: list, key: str) -> dict:
    """Each frame's per-cell values of ``key`` at the first and the last snapshot."""
    return {frame: ([rows[0]["cells"][i][frame][key] for i in idx], [rows[-1]["cells"][i][frame][key] for i in idx])
            for frame in FRAMES}


def _region_summary(rows: list, idx: list, region: str) -> dict:
    """One region's cell quantities (the change first -> last in both frames, their paired difference
    following - Eulerian, and the report's chi verdict in both) and slab stresses."""
    out = {}
    for key in ("porosity", "euler", "euler_exact"):
        if rows[0]["cells"][idx[0]]["eulerian"][key] is None:
            continue
        ends = _changes(rows, idx, key)
        change = {frame: [b - a for a, b in zip(*ends[frame])] for frame in FRAMES}
        out[key] = {"mean": {frame: [float(np.mean([row["cells"][i][frame][key] for i in idx])) for row in rows]
                             for frame in FRAMES},
                    "change_first_to_last": {frame: float(np.mean(change[frame])) for frame in FRAMES},
                    "difference_of_change": _paired(change["eulerian"], change["following"])}
        if key != "porosity":  # the paper's chi claims, judged as the report judges them
            out[key]["verdict"] = {frame: dict(zip(("holds", "text"), _trend(*ends[frame], CHI_SIGN[region], None)))
                                   for frame in FRAMES}
    first = [rows[0]["cells"][i]["shift_d50"] for i in idx]
    out["cell_shift_d50_first"] = {"z_mean": float(np.mean([s[2] for s in first])),
                                   "x_mean": float(np.mean([s[0] for s in first]))}
    stressed = [row for row in rows if row["stress"]]
    for key in ("stress_ratio", "pressure") if stressed else ():
        both = {frame: [row["stress"][region][frame][key] for row in stressed] for frame in FRAMES}
        pairs = [(e, f) for e, f in zip(*both.values()) if e is not None and f is not None]
        out[key] = {"by_snapshot": both, "strains": [row["strain"] for row in stressed]}
        if key == "pressure":
            out[key]["largest_difference_relative"] = max(abs(f - e) / abs(e) for e, f in pairs)
        else:  # the ratio is near 0 before the shear: its absolute difference
            out[key]["largest_difference"] = max(abs(f - e) for e, f in pairs)
    return out


def _summary(rows: list, regions: list) -> dict:
    """Per region: :func:`_region_summary`; with both regions, the report's band-against-host porosity
    check (band less host of the change, against the 95 % Welch interval of the cells) in both frames."""
    idx = {region: [i for i, r in enumerate(regions) if r == region] for region in ("band", "host")}
    out = {region: _region_summary(rows, i, region) for region, i in idx.items() if i}
    if idx["band"] and idx["host"]:
        ends = {region: _changes(rows, i, "porosity") for region, i in idx.items()}
        out["band_less_host_porosity_change"] = {}
        for frame in FRAMES:
            band, host = ([b - a for a, b in zip(*ends[region][frame])] for region in ("band", "host"))
            holds, text = _above(float(np.mean(band) - np.mean(host)), band, host)
            out["band_less_host_porosity_change"][frame] = {"difference": float(np.mean(band) - np.mean(host)),
                                                           "holds": holds, "text": text}
    return out


def _check_against_run(run: Path, meta: dict, rows: list) -> dict:
    """The Eulerian values against the run's own: porosity (cells.json), voxel chi (topology.json)."""
    porosity_error = max(abs(c["eulerian"]["porosity"] - r["porosity"])
                         for row, snap in zip(rows, meta["snapshots"]) for c, r in zip(row["cells"], snap["cells"]))
    out = {"porosity_largest_difference": porosity_error}
    topology = stage_dir(run, "topology") / "topology.json"
    if topology.exists():
        snaps = json.loads(topology.read_text())["snapshots"]
        out["euler_cells_differ"] = sum(c["eulerian"]["euler"] != e for row, snap in zip(rows, snaps)
                                        for c, e in zip(row["cells"], snap["euler_cells"]))
    for region in ("band", "host"):
        mine = {row["label"]: row["stress"][region]["eulerian"]["stress_ratio"] for row in rows if row["stress"]}
        stated = {s["label"]: s["stress"][region] for s in meta["snapshots"] if s["stress"] and s["stress"][region]}
        out[f"{region}_stress_ratio_largest_difference"] = max(
            (abs(mine[k] - v[0][2] / -v[2][2]) for k, v in stated.items()), default=None)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=Path("runs/demo"), help="a finished DEM run directory")
    parser.add_argument("--no-exact", action="store_true", help="leave out the exact chi of the union of balls")
    args = parser.parse_args()
    meta, _ = load_cells(stage_dir(args.run, "cells"))
    if meta["band"] is None:
        raise SystemExit(f"{args.run}: an image run has no snapshots to follow; allowed: a DEM or dump run")
    dem_dir = stage_dir(args.run, "dem")
    last, _ = load_snapshot(dem_dir, meta["snapshots"][-1]["strain"])
    rows = []
    for snap in meta["snapshots"]:
        rows.append(_snapshot(meta, snap, last, dem_dir, not args.no_exact))
        band = [c for c, r in zip(rows[-1]["cells"], cell_regions(snap["cells"])) if r == "band"]
        shift = np.mean([c["shift_d50"][2] for c in band])
        print(f"strain {snap['strain']:.3f}: band cells' z shift {shift:+.2f} d50, "
              f"porosity {np.mean([c['eulerian']['porosity'] for c in band]):.4f} (Eulerian) "
              f"{np.mean([c['following']['porosity'] for c in band]):.4f} (following)", flush=True)
    regions = cell_regions(meta["snapshots"][0]["cells"])
    write_result(f"bench_cells_frame_{args.run.absolute().name}",
                 {"run": str(args.run), "d50": meta["d50"], "voxel_size": meta["voxel_size"],
                  "voxels_per_d50": meta["d50"] / meta["voxel_size"], "exact": not args.no_exact,
                  "check_against_run": _check_against_run(args.run, meta, rows),
                  "summary": _summary(rows, regions), "snapshots": rows})


if __name__ == "__main__":
    main()
