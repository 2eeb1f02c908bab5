"""The multiscale method against a direct solve: upscaled unit cells vs one LBM solve of the block (issue 14).

For blocks of 2 x 2 x 1 and 3 x 3 x 1 unit cells of a finished run's band and host (the cells
stage's cell size, band and cell heights, from ``<run>/cells/cells.json``; the grains of
``<run>/dem/snap_<strain>``), :func:`multiscale.validation._blocks.compare_block` voxelises the
block once, runs the LBM on each cell (periodic) and on the whole block at the same resolution
and tolerance, and upscales the cell tensors by FEM: the periodic block against FEM
``bc="periodic"``, the sealed block (mirrored, walled sides) against FEM ``bc="no-flow"``. The
blocks start at the lowest cell corner of their region (x, y) and at the region's cell height (z).

Reports per strain, region, block and pairing the relative error (upscaled - block) / block of
k_xx, k_yy, k_zz, both tensors' diagonals [m^2] and the seconds of each part.

Run: ``python3 benchmarks/bench_multiscale_blocks.py [--run DIR] [--strains 0.12 0] [--blocks 2 3]
[--voxels-per-d50 N] [--tol T] [--jobs J]``; writes ``benchmarks/results/bench_multiscale_blocks.json``.
Defaults: the run's resolution (``voxels_per_cell`` / cell in d50) and its LBM tolerance and walls.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from multiscale.rundir import load_snapshot
from multiscale.validation._blocks import DIRECTIONS, PAIRINGS, compare_block

from _common import write_result

DEMO = Path(__file__).resolve().parent.parent / "runs" / "demo"  # the run of `make demo`


def block_origin(snapshot: dict, region: str) -> np.ndarray:
    """Lowest corner of the region's cells in the cells stage's record of one snapshot."""
    los = np.array([c["lo"] for c in snapshot["cells"] if c["region"] == region])
    if not len(los):
        raise SystemExit(f"cells.json: no '{region}' cell in the snapshot at strain {snapshot['strain']}")
    return np.array([los[:, 0].min(), los[:, 1].min(), los[:, 2].min()])


def one_block(particles, origin, n: int, meta: dict, args) -> dict:
    start = time.perf_counter()
    result = compare_block(particles, origin, (n, n, 1), meta["cell_size"], voxels_per_d50=args.voxels_per_d50,
                           d50=meta["d50"], walls=args.walls, tol=args.tol, tau=args.tau, refine=args.refine)
    row = {"cells": [n, n, 1], "origin": result.origin.tolist(), "voxel_size": result.voxel_size,
           "voxels_per_cell": int(round(meta["cell_size"] / result.voxel_size)), "porosity": result.porosity,
           "cells_seconds": result.cells_seconds, "cells_converged": result.cells_converged,
           "k_cells_diag": [np.diag(k).tolist() for k in result.k_cells.reshape(-1, 3, 3)], "pairings": {}}
    for name, pair in result.results.items():
        row["pairings"][name] = {"fem_bc": pair.fem_bc, "errors": pair.errors, "max_error": pair.max_error,
                                 "k_block_diag": np.diag(pair.k_block).tolist(),
                                 "k_upscaled_diag": np.diag(pair.k_upscaled).tolist(),
                                 "block_converged": pair.converged, "lbm_block_seconds": pair.lbm_seconds,
                                 "fem_seconds": pair.fem_seconds}
    row["total_seconds"] = time.perf_counter() - start
    return row


def job(run: Path, strain: float, region: str, origin, n: int, meta: dict, args) -> dict:
    """One block in a worker process (blocks run side by side with ``--jobs``)."""
    particles, _ = load_snapshot(run / "dem", strain)
    row = {"strain": strain, "region": region}
    try:
        row.update(one_block(particles, origin, n, meta, args))
    except FloatingPointError as exc:  # an unstable LBM case: recorded, the other blocks go on
        row.update({"cells": [n, n, 1], "error": str(exc), "pairings": {}})
    print(table([row]), flush=True)
    return row


def table(rows: list) -> str:
    lines = ["strain  region  block  pairing (LBM block / FEM)   " + "  ".join(f"err {d:>3}" for d in DIRECTIONS)
             + "   seconds"]
    for r in rows:
        for name, p in r["pairings"].items():
            errs = "  ".join(f"{p['errors'][d]:+7.1%}" for d in DIRECTIONS)
            lines.append(f"{r['strain']:<6}  {r['region']:<6}  {r['cells'][0]}x{r['cells'][1]}x1  "
                         f"{name + ' / ' + p['fem_bc']:<26}  {errs}   {p['lbm_block_seconds']:.0f}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=DEMO, help="a finished run folder (dem/ and cells/)")
    parser.add_argument("--strains", type=float, nargs="+", default=[0.12])
    parser.add_argument("--regions", nargs="+", default=["band", "host"], choices=["band", "host"])
    parser.add_argument("--blocks", type=int, nargs="+", default=[2, 3], help="cells per side of the block")
    parser.add_argument("--voxels-per-d50", type=float, default=None, help="default: the run's")
    parser.add_argument("--tol", type=float, default=None, help="LBM tolerance; default: the run's")
    parser.add_argument("--walls", default=None, choices=["interpolated", "halfway"], help="default: the run's")
    parser.add_argument("--tau", type=float, default=1.0)
    parser.add_argument("--refine", type=int, default=4, help="FEM elements per cell edge")
    parser.add_argument("--jobs", type=int, default=1, help="blocks solved side by side (processes)")
    args = parser.parse_args()
    cells_json = json.loads((args.run / "cells" / "cells.json").read_text())
    lbm_json = json.loads((args.run / "lbm" / "lbm.json").read_text())
    meta = {"d50": cells_json["d50"], "cell_size": cells_json["cell_size"]}
    if args.voxels_per_d50 is None:
        args.voxels_per_d50 = cells_json["voxels_per_cell"] * cells_json["d50"] / cells_json["cell_size"]
    args.tol = lbm_json["tol"] if args.tol is None else args.tol
    args.walls = lbm_json["walls"] if args.walls is None else args.walls
    jobs = []
    for strain in args.strains:
        snapshot = min(cells_json["snapshots"], key=lambda s: abs(s["strain"] - strain))
        jobs += [(snapshot["strain"], region, block_origin(snapshot, region), n)
                 for region in args.regions for n in args.blocks]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(job, args.run, strain, region, origin, n, meta, args)
                   for strain, region, origin, n in jobs]
        rows = [f.result() for f in futures]
    print(table(rows))
    write_result("bench_multiscale_blocks", {
        "run": str(args.run), "d50": meta["d50"], "cell_size": meta["cell_size"],
        "voxels_per_d50": args.voxels_per_d50, "tol": args.tol, "walls": args.walls, "tau": args.tau,
        "fem_refine": args.refine, "pairings": list(PAIRINGS), "rows": rows, "table": table(rows).splitlines()})


if __name__ == "__main__":
    main()
