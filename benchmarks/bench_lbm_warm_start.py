"""Does a warm start save LBM steps? Two start fields against the solver's start from rest, on real DEM cells.

The issue asked for fewer steps at the same accuracy "where a better start field gives it (e.g. each
load case started from the previous snapshot's converged field of the same cell)". For every cell of
the last snapshot of a finished run directory this solves each load case three ways at the scene's
tau and ``--tol`` and compares steps and the error |k - k_ref| / |k_ref| (Frobenius) against a
tau = 1, tol = 1e-7 reference solved in the same process:

- ``cold``: from rest, as the solver does;
- ``snapshot``: from the converged velocity of the same cell and load case in the snapshot before
  (the cells are fixed boxes, so the grains in them move between snapshots; the fraction of voxels
  that changed phase is reported beside it);
- ``coarse``: from the flow of the same cell at half the resolution (level set averaged over 2^3
  voxels, solved to 10 tol), interpolated trilinearly; its own steps are counted at 1/8 of a fine step.

A start field sets the populations to the linear equilibrium of its velocity (density 1); the
solver's convergence check then runs unchanged. The solver itself starts from rest: this
benchmark is the measurement behind that choice. It uses the solver's private classes.

Run: ``python3 benchmarks/bench_lbm_warm_start.py [--run runs/demo] [--tol 1e-4] [--tau 0.65]``;
writes ``benchmarks/results/bench_lbm_warm_start_<run name>.json``.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import numpy as np

from multiscale.lbm import _kernels as K
from multiscale.lbm._solver import _Cell, _default_window, _drive, _Flow
from multiscale.rundir import cell_regions, load_cells, load_levels, stage_dir

from _common import write_result
from bench_lbm_convergence import REFERENCE

MAGIC = 3 / 16


def solve_case(lattice, axis: int, cell_voxels: int, tau: float, tol: float, start=None,
               keep: bool = False) -> tuple[np.ndarray, int, np.ndarray | None]:
    """Mean velocity per unit force (lattice units), steps, and with ``keep`` the (nx, ny, nz, 3)
    velocity per unit force, of one load case started from rest or from ``start`` (the same)."""
    flow = _Flow(lattice, axis, tau, MAGIC, np.float64, keep)
    if start is not None:
        u = start[tuple(lattice.coords.T)] * flow.g
        # populations at the linear equilibrium of u, to be collided (their velocity is u - F/2 + F/2)
        flow.start(3.0 * K.W[None, :] * ((u - 0.5 * flow.force) @ K.E.T.astype(float)))
    # the solver's own loop and check from this state
    case = _drive(flow, cell_voxels, tol, 200_000, _default_window(lattice.shape))
    return case.mean_u, case.steps, case.velocity


def solve_cell(solid, level, tau: float, tol: float, starts=None, keep: bool = False) -> dict:
    """The tensor (lattice units: nu <u> / g per column), steps per load case and the kept fields."""
    cell = _Cell(solid, level, "periodic")
    nu = (tau - 0.5) / 3.0
    k, steps, fields = np.zeros((3, 3)), [], []
    for axis in range(3):
        lattice, cell_voxels = cell.load_case(axis)
        if lattice is None:
            steps.append(0)
            fields.append(np.zeros(solid.shape + (3,)))
            continue
        mean_u, n, field = solve_case(lattice, axis, cell_voxels, tau, tol,
                                      None if starts is None else starts[axis], keep)
        k[:, axis] = nu * mean_u
        steps.append(n)
        fields.append(field)
    return {"k": k, "steps": steps, "fields": fields}


def coarsen(a: np.ndarray) -> np.ndarray:
    """Mean over blocks of 2 x 2 x 2 voxels (even sides)."""
    nx, ny, nz = a.shape
    return a.reshape(nx // 2, 2, ny // 2, 2, nz // 2, 2).mean(axis=(1, 3, 5))


def refine(u: np.ndarray) -> np.ndarray:
    """Trilinear, periodic interpolation from block centres to the voxels of a grid twice as fine."""
    for axis in range(3):
        before, after = np.roll(u, 1, axis=axis), np.roll(u, -1, axis=axis)
        fine = np.repeat(u, 2, axis=axis)
        index = [slice(None)] * u.ndim
        index[axis] = slice(0, None, 2)
        fine[tuple(index)] = 0.75 * u + 0.25 * before  # a fine voxel lies 1/4 coarse voxel off the centre
        index[axis] = slice(1, None, 2)
        fine[tuple(index)] = 0.75 * u + 0.25 * after
        u = fine
    return u


def error(k: np.ndarray, ref: np.ndarray) -> float:
    return float(np.linalg.norm(k - ref) / np.linalg.norm(ref))


def cell_row(before, now, level_before, level_now, tau: float, tol: float) -> dict:
    """Cold, snapshot and coarse starts of one cell against its reference."""
    ref = solve_cell(now, level_now, REFERENCE["tau"], REFERENCE["tol"])["k"]
    cold = solve_cell(now, level_now, tau, tol)
    previous = solve_cell(before, level_before, tau, tol, keep=True)
    snapshot = solve_cell(now, level_now, tau, tol, starts=previous["fields"])
    coarse_level = coarsen(level_now)
    coarse = solve_cell(coarse_level <= 0, coarse_level, tau, 10 * tol, keep=True)
    # per unit force, u ~ g L^2 / nu: twice the lattice length, four times the velocity
    from_coarse = solve_cell(now, level_now, tau, tol, starts=[4.0 * refine(f) for f in coarse["fields"]])
    cold_steps = sum(cold["steps"])
    return {"changed_voxels": float((before != now).mean()), "cold_steps": cold_steps,
            "cold_error": error(cold["k"], ref),
            "snapshot_steps": sum(snapshot["steps"]), "snapshot_error": error(snapshot["k"], ref),
            "snapshot_over_cold": sum(snapshot["steps"]) / cold_steps,
            "coarse_steps": sum(coarse["steps"]), "coarse_k_error": error(coarse["k"] * 4.0, ref),
            "coarse_start_steps": sum(from_coarse["steps"]), "coarse_start_error": error(from_coarse["k"], ref),
            "coarse_over_cold": (sum(from_coarse["steps"]) + sum(coarse["steps"]) / 8) / cold_steps}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=Path("runs/demo"))
    parser.add_argument("--tol", type=float, default=1e-4)
    parser.add_argument("--tau", type=float, default=0.65)
    args = parser.parse_args()
    cells_dir = stage_dir(args.run, "cells")
    meta, images = load_cells(cells_dir)
    levels = load_levels(cells_dir)
    before, now = meta["snapshots"][-2]["label"], meta["snapshots"][-1]["label"]
    rows, regions = [], cell_regions(meta["snapshots"][-1]["cells"])
    for c in range(len(images[now])):
        row = cell_row(images[before][c], images[now][c], levels[before][c], levels[now][c], args.tau, args.tol)
        rows.append({"cell": c, "region": regions[c], **row})
        print(f"cell {c}: {rows[-1]['changed_voxels']:.1%} voxels changed; steps cold {row['cold_steps']}, "
              f"snapshot {row['snapshot_over_cold']:.2f}x, coarse {row['coarse_over_cold']:.2f}x; errors "
              f"{row['cold_error']:.1e} / {row['snapshot_error']:.1e} / {row['coarse_start_error']:.1e}", flush=True)
    summary = {"snapshot_over_cold_median": statistics.median(r["snapshot_over_cold"] for r in rows),
               "coarse_over_cold_median": statistics.median(r["coarse_over_cold"] for r in rows),
               "largest_error": {k: max(r[f"{k}_error"] for r in rows) for k in ("cold", "snapshot", "coarse_start")}}
    write_result(f"bench_lbm_warm_start_{args.run.name}",
                        {"run": str(args.run), "snapshots": [before, now], "tau": args.tau, "tol": args.tol,
                         "reference": REFERENCE, "rows": rows, "summary": summary})


if __name__ == "__main__":
    main()
