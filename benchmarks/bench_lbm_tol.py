"""The LBM stage's cost and error against its tolerance ``lbm_tol`` and precision, on every cell of a finished run.

The lbm stage solves the full tensor of every unit cell of every snapshot at the scene's
``lbm_tol``, ``lbm_precision``, ``lbm_tau`` and wall rule. This solves that same set of cells, spread
over the MPI ranks as the stage spreads them (:func:`multiscale.lbm.permeability_cells`), once per
precision of ``--precisions`` and tolerance of ``--tols``, and once in float64 at tol 1e-7 as the
reference (same tau and walls, so the difference is the stopping and rounding error alone), all in
the same job. Per row it reports the wall time of the whole set, the total steps, both relative to
the first row, the error of each cell |k - k_ref| / |k_ref| (Frobenius), largest and median, and the
same distance from the first row's k (e.g. float32 from float64 at one tolerance).

Run: ``mpirun -n 2 python3 benchmarks/bench_lbm_tol.py [--run runs/demo] [--tols 1e-4,1e-3]
[--precisions float64,float32] [--last]``; writes ``benchmarks/results/bench_lbm_tol_<run name>.json``
(``..._<run name>_float64_float32.json`` with ``--precisions``, ``..._last.json`` with ``--last``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

REFERENCE_TOL = 1e-7


def cells_of(run: Path, last_only: bool = False) -> tuple[list, list, float, dict]:
    """Every cell of every snapshot of ``run`` (of its last snapshot with ``last_only``; images, level
    sets or None) in the lbm stage's order, the voxel size and the stage's settings from its ``lbm.json``."""
    from multiscale.lbm.stage import cell_list
    from multiscale.rundir import load_cells, load_levels, stage_dir

    meta, images = load_cells(stage_dir(run, "cells"))
    settings = json.loads((stage_dir(run, "lbm") / "lbm.json").read_text())
    levels = load_levels(stage_dir(run, "cells")) if settings["walls"] == "interpolated" else None
    flat, flat_levels, where = cell_list(meta, images, levels)
    if last_only:
        last = len(meta["snapshots"]) - 1
        flat, flat_levels = ([x for x, (s, _) in zip(seq, where) if s == last] for seq in (flat, flat_levels))
    return flat, (None if levels is None else flat_levels), meta["voxel_size"], settings


def solve_all(comm, images, levels, voxel: float, settings: dict, tol: float, precision: str) -> dict:
    """The whole set at ``tol`` in ``precision``: wall seconds (all ranks), steps and tensors."""
    from multiscale.lbm import permeability_cells

    comm.barrier()
    start = time.perf_counter()
    results = permeability_cells(images, voxel, comm=comm, wall_levels=levels, tol=tol, tau=settings["tau"],
                                 precision=precision)
    comm.barrier()
    return {"seconds": time.perf_counter() - start, "steps": sum(sum(r.steps.values()) for r in results),
            "converged": sum(r.all_converged for r in results), "k": [r.k for r in results]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=Path("runs/demo"), help="a finished run directory")
    parser.add_argument("--tols", default="1e-4,1e-3", help="comma-separated; ratios are against the first row")
    parser.add_argument("--precisions", default=None,
                        help="comma-separated, e.g. float64,float32 (default: the run's lbm_precision)")
    parser.add_argument("--last", action="store_true", help="the cells of the last snapshot only")
    args = parser.parse_args()
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    tols = [float(t) for t in args.tols.split(",")]
    images, levels, voxel, settings = cells_of(args.run, args.last)
    precisions = args.precisions.split(",") if args.precisions else [settings["precision"]]
    for precision in dict.fromkeys([*precisions, "float64"]):  # the first solve compiles the kernels: not measured
        solve_all(comm, images[:comm.size], None if levels is None else levels[:comm.size], voxel, settings, 1e-2,
                  precision)
    rows = {(p, tol): solve_all(comm, images, levels, voxel, settings, tol, p) for p in precisions for tol in tols}
    reference = solve_all(comm, images, levels, voxel, settings, REFERENCE_TOL, "float64")
    if comm.rank != 0:
        return
    from _common import write_result

    first = next(iter(rows.values()))
    out = []
    for (precision, tol), row in rows.items():
        errors = [float(np.linalg.norm(k - r) / np.linalg.norm(r)) for k, r in zip(row["k"], reference["k"])]
        apart = [float(np.linalg.norm(k - r) / np.linalg.norm(r)) for k, r in zip(row["k"], first["k"])]
        out.append({"precision": precision, "tol": tol, "seconds": row["seconds"], "steps": row["steps"],
                    "converged_cells": row["converged"],
                    "seconds_ratio": row["seconds"] / first["seconds"], "steps_ratio": row["steps"] / first["steps"],
                    "error_max": max(errors), "error_median": statistics.median(errors),
                    "from_first_max": max(apart), "from_first_median": statistics.median(apart)})
        print(f"{precision} tol {tol:g}: {row['seconds']:.1f} s, {row['steps']} steps ({out[-1]['steps_ratio']:.2f}x), "
              f"error max {out[-1]['error_max']:.2e}, median {out[-1]['error_median']:.2e}; from the first row "
              f"max {out[-1]['from_first_max']:.2e}", flush=True)
    suffix = ("_" + "_".join(precisions) if args.precisions else "") + ("_last" if args.last else "")
    write_result(f"bench_lbm_tol_{args.run.name}{suffix}", {
        "run": str(args.run), "snapshots": "last" if args.last else "all", "cells": len(images), "ranks": comm.size,
        "voxel_size": voxel,
        "tau": settings["tau"], "walls": settings["walls"], "precision": settings["precision"],
        "reference": {"tol": REFERENCE_TOL, "precision": "float64", "seconds": reference["seconds"],
                      "steps": reference["steps"]},
        "rows": out})


if __name__ == "__main__":
    main()
