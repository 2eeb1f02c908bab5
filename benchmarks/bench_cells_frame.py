"""Eulerian unit cells against cells that follow their grains: porosity, chi and stress of a finished run.

The ``cells`` stage places its boxes on the last (most sheared) snapshot and cuts the same boxes, fixed
in space, from every snapshot (Eulerian cells), and the band's and the host's stresses come from slabs
fixed in the same way. The specimen dilates as it shears (the top platen rises by 2-3 d50 in the
paper's scene), so the material in a fixed box drifts. For each snapshot of a finished DEM run this
also cuts each cell's box moved with its grains (:func:`multiscale.band.follow_box`: translated by the
mean displacement of the grains whose centres lie in it at the last snapshot), and the band's and the
host's slabs moved along z in the same way (the host's clipped to the snapshot's platen layers, as the
stage's slabs are), and reports per region, in both frames:

- the cells' mean porosity, voxel chi (the topology stage's rule: 26-connected pores at the run's
  resolution) and exact chi of the union of balls (``--no-exact`` leaves it out);
- the slabs' stress ratio tau/sigma_n = sigma_xz / -sigma_zz and mean pressure [Pa];
- the change from the first snapshot to the last (the paper's figures), and the two frames'
  difference in it with its paired standard error across the region's cells.

At the last snapshot the two frames are the same boxes. The Eulerian values are computed again here
and checked against the run's ``cells.json`` and ``topology.json`` (the same rule, the same numbers).

Run: ``python3 benchmarks/bench_cells_frame.py --run DIR [--no-exact]`` (a DEM run with its ``cells``
stage; ``topology`` too for the check of chi); writes ``benchmarks/results/bench_cells_frame_<run name>.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
from pathlib import Path

import numpy as np

from multiscale.band import follow_box
from multiscale.homogenize import region_slabs, slab_stress
from multiscale.rundir import cell_regions, load_cells, load_snapshot, stage_dir
from multiscale.topology import euler_characteristic, euler_exact_cell
from multiscale.voxel import porosity, voxelize

from _common import write_result


def _ratio_and_pressure(sigma: np.ndarray) -> dict:
    return {"stress_ratio": float(sigma[0, 2] / -sigma[2, 2]), "pressure": float(-np.trace(sigma) / 3)}


def _slab_stress(particles, contacts, slabs) -> np.ndarray:
    """Volume-weighted Love-Weber stress [Pa] of the slabs ``[(lo, hi), ...]`` along z together."""
    total, volume = np.zeros((3, 3)), 0.0
    for a, b in slabs:
        if b > a:
            total += slab_stress(particles, contacts, a, b) * (b - a)
            volume += b - a
    return total / volume


def _followed_slabs(last, particles, slabs) -> list:
    """The slabs of the last snapshot moved along z with their grains into ``particles``, clipped to
    its specimen slab (between its platen layers, as region_slabs gives)."""
    lo, hi = last.box_lo.copy(), last.box_hi.copy()
    out = []
    for a, b in slabs:
        lo[2], hi[2] = a, b
        dz = follow_box(last, particles, lo, hi)[0][2] - a
        out.append((a + dz, b + dz))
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
        moved = [(max(a, bottom), min(b, top)) for a, b in _followed_slabs(last, particles, then[region])]
        stress[region] = {"eulerian": _ratio_and_pressure(_slab_stress(particles, contacts, now[region])),
                          "following": _ratio_and_pressure(_slab_stress(particles, contacts, moved)),
                          "shift_d50": [(m[0] - t[0]) / d50 for m, t in zip(moved, then[region])]}
    return {"strain": snap["strain"], "label": snap["label"], "cells": cells, "stress": stress}


def _paired(first: list, second: list) -> dict:
    """Mean of ``second - first`` and its standard error (paired, across cells)."""
    d = np.asarray(second, dtype=float) - np.asarray(first, dtype=float)
    se = float(np.std(d, ddof=1) / math.sqrt(len(d))) if len(d) > 1 else None
    return {"mean": float(d.mean()), "standard_error": se}


def _summary(rows: list, regions: list) -> dict:
    """Per region and quantity: the mean in both frames at each snapshot, the change first -> last in
    both, and their difference (following - Eulerian) with its paired standard error."""
    out = {}
    for region in ("band", "host"):
        idx = [i for i, r in enumerate(regions) if r == region]
        if not idx:
            continue
        out[region] = {}
        for key in ("porosity", "euler", "euler_exact"):
            if rows[0]["cells"][idx[0]]["eulerian"][key] is None:
                continue
            values = {frame: [[row["cells"][i][frame][key] for i in idx] for row in rows]
                      for frame in ("eulerian", "following")}
            change = {frame: _paired(v[0], v[-1]) for frame, v in values.items()}
            out[region][key] = {
                "mean": {frame: [float(np.mean(s)) for s in v] for frame, v in values.items()},
                "change_first_to_last": {frame: c["mean"] for frame, c in change.items()},
                # the last snapshot's boxes are the same in both frames: the difference is the first's
                # (following - Eulerian) of the change, paired; the last snapshot's boxes are the same in
                # both frames, so it is the Eulerian less the following value at the first snapshot
                "difference_of_change": _paired(values["following"][0], values["eulerian"][0])}
        shifts = [[row["cells"][i]["shift_d50"] for i in idx] for row in rows]
        out[region]["cell_shift_d50_first"] = {"z_mean": float(np.mean([s[2] for s in shifts[0]])),
                                               "x_mean": float(np.mean([s[0] for s in shifts[0]]))}
        for key in ("stress_ratio", "pressure") if rows[0]["stress"] else ():
            both = {frame: [row["stress"][region][frame][key] for row in rows] for frame in ("eulerian", "following")}
            # the ratio's absolute difference (it is near 0 before the shear), the pressure's relative
            differences = [abs(f - e) / (abs(e) if key == "pressure" else 1.0)
                           for e, f in zip(both["eulerian"], both["following"])]
            out[region][key] = {"by_snapshot": both, "largest_difference"
                                + ("_relative" if key == "pressure" else ""): max(differences)}
    if "band" in out and "host" in out:  # the band-against-host check of the report, in both frames
        change = {region: out[region]["porosity"]["change_first_to_last"] for region in ("band", "host")}
        out["band_less_host_porosity_change"] = {frame: change["band"][frame] - change["host"][frame]
                                                 for frame in ("eulerian", "following")}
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
    band = {row["label"]: row["stress"]["band"]["eulerian"]["stress_ratio"] for row in rows if row["stress"]}
    stated = {s["label"]: s["stress"]["band"] for s in meta["snapshots"] if s["stress"] and s["stress"]["band"]}
    out["band_stress_ratio_largest_difference"] = max(
        (abs(band[k] - v[0][2] / -v[2][2]) for k, v in stated.items()), default=None)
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
        shift = statistics.mean(c["shift_d50"][2] for c in band)
        print(f"strain {snap['strain']:.3f}: band cells' z shift {shift:+.2f} d50, "
              f"porosity {statistics.mean(c['eulerian']['porosity'] for c in band):.4f} (Eulerian) "
              f"{statistics.mean(c['following']['porosity'] for c in band):.4f} (following)", flush=True)
    regions = cell_regions(meta["snapshots"][0]["cells"])
    write_result(f"bench_cells_frame_{args.run.absolute().name}",
                 {"run": str(args.run), "d50": meta["d50"], "voxel_size": meta["voxel_size"],
                  "voxels_per_d50": meta["d50"] / meta["voxel_size"], "exact": not args.no_exact,
                  "check_against_run": _check_against_run(args.run, meta, rows),
                  "summary": _summary(rows, regions), "snapshots": rows})


if __name__ == "__main__":
    main()
