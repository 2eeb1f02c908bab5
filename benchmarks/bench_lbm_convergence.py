"""Steps to a converged LBM tensor against the TRT relaxation time, on real DEM unit cells.

With the TRT "magic" parameter Lambda fixed, the steady permeability does not depend on tau
(Ginzburg et al. 2008); the number of steps to reach it does. For every chosen cell of a finished
run directory (the first and the last snapshot, a band and a host cell each) this solves the full
tensor at ``--tol`` for every tau of ``--taus``, and once at tau = 1, tol = 1e-7 as the reference,
in the same process; it reports steps, seconds and the error |k - k_ref| / |k_ref| (Frobenius) of
each, and per tau the median over cells of the steps relative to tau = 1. The scene's
``analysis.lbm_tau`` is chosen from this table.

Run: ``python3 benchmarks/bench_lbm_convergence.py [--run runs/demo] [--tol 1e-5] [--taus 0.55,0.6,...]``;
writes ``benchmarks/results/bench_lbm_convergence_<run name>.json``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from multiscale.lbm import permeability
from multiscale.rundir import cell_regions, load_cells, load_levels, stage_dir

from _common import machine, write_result

REFERENCE = {"tau": 1.0, "tol": 1e-7}


def chosen_cells(run: Path, last_only: bool) -> tuple[list[dict], float]:
    """A band and a host cell of the first and the last snapshot (or the last only): image, level set,
    where it is from."""
    meta, images = load_cells(stage_dir(run, "cells"))
    levels = load_levels(stage_dir(run, "cells"))
    cells = []
    for snap in meta["snapshots"][-1:] if last_only else (meta["snapshots"][0], meta["snapshots"][-1]):
        regions = cell_regions(snap["cells"])
        for region in ("band", "host"):
            if region in regions:
                c = regions.index(region)
                cells.append({"snapshot": snap["label"], "region": region, "cell": c, "solid": images[snap["label"]][c],
                              "level": levels[snap["label"]][c]})
    return cells, meta["voxel_size"]


def solve(cell: dict, voxel: float, tau: float, tol: float, window: int | None = None,
          repeats: int = 1) -> tuple[np.ndarray, int, float]:
    """k [m^2], total steps of the three load cases and seconds of one tensor (median of ``repeats``
    solves; ``window``: the solver's check interval, its default if None)."""
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = permeability(cell["solid"], voxel, tau=tau, tol=tol, wall_level=cell["level"], window=window)
        seconds.append(time.perf_counter() - start)
    return result.k, sum(result.steps.values()), statistics.median(seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=Path("runs/demo"), help="a finished run directory")
    parser.add_argument("--tol", type=float, default=1e-5)
    parser.add_argument("--taus", default="0.55,0.6,0.65,0.7,0.8,1.0", help="comma-separated; must include 1.0")
    parser.add_argument("--last-only", action="store_true", help="cells of the last snapshot only")
    args = parser.parse_args()
    taus = [float(t) for t in args.taus.split(",")]
    if 1.0 not in taus:
        parser.error(f"--taus {args.taus}: must include 1.0 (the steps are compared with tau = 1)")
    cells, voxel = chosen_cells(args.run, args.last_only)
    rows = []
    for cell in cells:
        k_ref, ref_steps, ref_s = solve(cell, voxel, REFERENCE["tau"], REFERENCE["tol"])
        where = {k: cell[k] for k in ("snapshot", "region", "cell")}
        rows.append({**where, **REFERENCE, "steps": ref_steps, "seconds": ref_s, "error": 0.0})
        for tau in taus:
            k, steps, seconds = solve(cell, voxel, tau, args.tol)
            error = float(np.linalg.norm(k - k_ref) / np.linalg.norm(k_ref))
            rows.append({**where, "tau": tau, "tol": args.tol, "steps": steps, "seconds": seconds, "error": error})
            print(f"{cell['snapshot']:>3} {cell['region']}: tau {tau:g} tol {args.tol:g}: {steps} steps, "
                  f"{seconds:.1f} s, error {error:.2e} (reference {ref_steps} steps)", flush=True)
    summary = {}
    # --taus includes 1.0 (checked above): the steps of each cell at tau = 1 and --tol
    base = {(r["snapshot"], r["region"]): r["steps"] for r in rows if r["tau"] == 1.0 and r["tol"] == args.tol}
    for tau in taus:
        mine = [r for r in rows if r["tau"] == tau and r["tol"] == args.tol]
        ratios = [r["steps"] / base[(r["snapshot"], r["region"])] for r in mine]
        summary[str(tau)] = {"steps_over_tau_1_median": statistics.median(ratios),
                             "error_max": max(r["error"] for r in mine)}
        print(f"tau {tau:g}: steps / tau-1 steps (median) {summary[str(tau)]['steps_over_tau_1_median']}, "
              f"largest error {summary[str(tau)]['error_max']:.2e}")
    write_result(f"bench_lbm_convergence_{args.run.name}", {"run": str(args.run), "voxel_size": voxel, "tol": args.tol,
                                           "reference": REFERENCE, "rows": rows, "summary": summary,
                                           "machine": machine()})


if __name__ == "__main__":
    main()
