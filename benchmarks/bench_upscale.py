"""Finite-element upscaling cost: dofs, time and peak memory for the direct and iterative solvers.

Log-normal K fields (sigma = 1) of 18 (3x3x2), 1,000 (10^3), 27,000 (30^3) and 262,144 (64^3)
unit cells, ``refine`` 1 and 2, on 1 and 2 MPI ranks, bc = no-flow (three loads; ``--bc`` picks
linear or periodic, and ``--cells 64`` a 4x4x4 field for a quick comparison of the conditions). Each
configuration runs in its own ``mpirun`` so that peak memory (max resident set per rank, summed
over ranks) belongs to it alone; a run is stopped at ``--timeout`` seconds and limited to
``--memory-gb`` of address space per rank, and is then reported as "timeout" or "out of memory"
rather than taking the machine down. The iterative solver is checked against LU where both ran.
Goals on 2 ranks: 27,000 cells <= 10 s end to end; 262,144 cells <= 5 min with the iterative
solver in <= 16 GB.

Run: ``python3 benchmarks/bench_upscale.py [--quick] [--bc periodic] [--cells 64]``; writes
``benchmarks/results/bench_upscale[_<bc>][_<cells>].json``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

SIZES = {18: (3, 3, 2), 64: (4, 4, 4), 1000: (10, 10, 10), 27000: (30, 30, 30), 262144: (64, 64, 64)}
DEFAULT_SIZES = (18, 1000, 27000, 262144)


def child(cells: int, refine: int, solver: str, bc: str) -> None:
    """One configuration, under mpirun: prints one JSON line on rank 0."""
    from mpi4py import MPI

    from multiscale import upscale

    comm = MPI.COMM_WORLD
    shape = SIZES[cells]
    rng = np.random.default_rng(0)
    k = np.exp(rng.normal(0.0, 1.0, shape))[..., None, None] * np.eye(3) * 1e-10
    start = time.perf_counter()
    result = upscale.effective_permeability(k, 0.004, bc=bc, refine=refine, solver=solver, comm=comm)
    total = time.perf_counter() - start
    rss_gb = comm.allreduce(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, op=MPI.SUM)
    if comm.rank == 0:
        print("RESULT " + json.dumps({
            "cells": cells, "refine": refine, "solver": solver, "bc": bc, "ranks": comm.size, "dofs": result.dofs,
            "total_s": total, "mesh_s": result.mesh_seconds, "solve_s": result.solve_seconds,
            "peak_memory_gb": rss_gb, "k_eff_diag": np.diag(result.k_eff).tolist(),
            "iterations": [load["iterations"] for load in result.solver_info["loads"]]}), flush=True)


def run_one(cells, refine, solver, ranks, timeout, memory_gb, bc) -> dict:
    env = {**os.environ, "OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "OMP_NUM_THREADS": "1"}
    limit = int(memory_gb * 1024**2)  # KiB for ulimit -v
    command = (f"ulimit -v {limit}; exec mpirun -n {ranks} {sys.executable} {Path(__file__).resolve()} "
               f"--child {cells} {refine} {solver} {bc}")
    row = {"cells": cells, "refine": refine, "solver": solver, "bc": bc, "ranks": ranks}
    try:
        out = subprocess.run(["bash", "-c", command], capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        subprocess.run(["pkill", "-f", f"--child {cells} {refine} {solver} {bc}"], check=False)
        return {**row, "status": f"timeout after {timeout} s"}
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            return {**row, **json.loads(line[len("RESULT "):]), "status": "ok"}
    text = (out.stdout + out.stderr).lower()
    reason = (f"out of memory (limit {memory_gb:g} GB per rank)" if "out of memory" in text
              else f"failed (exit {out.returncode})")
    return {**row, "status": reason, "log_tail": (out.stdout + out.stderr)[-600:]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--child", nargs=4, metavar=("CELLS", "REFINE", "SOLVER", "BC"), help=argparse.SUPPRESS)
    parser.add_argument("--bc", default="no-flow", choices=("no-flow", "linear", "periodic"))
    parser.add_argument("--quick", action="store_true", help="only 18 and 1,000 cells")
    parser.add_argument("--timeout", type=float, default=600.0)
    parser.add_argument("--memory-gb", type=float, default=10.0, help="address-space limit per rank")
    parser.add_argument("--cells", help="comma-separated subset of the cell counts, e.g. 262144")
    args = parser.parse_args()
    if args.child:
        child(int(args.child[0]), int(args.child[1]), args.child[2], args.child[3])
        return
    from _common import write_result

    plan = []
    sizes = [int(c) for c in args.cells.split(",")] if args.cells else list(DEFAULT_SIZES if not args.quick
                                                                             else (18, 1000))
    for cells in sizes:
        for refine in (1, 2):
            if cells == 262144 and refine == 2:
                continue  # about 37 M dofs: beyond this 24 GB machine for either solver
            for ranks in (1, 2):
                for solver in ("direct", "iterative"):
                    if cells == 262144 and ranks == 1:
                        continue
                    plan.append((cells, refine, solver, ranks))
    rows = []
    for cells, refine, solver, ranks in plan:
        row = run_one(cells, refine, solver, ranks, args.timeout, args.memory_gb, args.bc)
        print(json.dumps({k: v for k, v in row.items() if k != "log_tail"}), flush=True)
        rows.append(row)
    for row in rows:  # iterative against direct on the same configuration
        if row["solver"] == "iterative" and row.get("status") == "ok":
            twin = next((r for r in rows if r.get("status") == "ok" and r["solver"] == "direct" and
                         (r["cells"], r["refine"], r["ranks"]) == (row["cells"], row["refine"], row["ranks"])), None)
            if twin:
                row["max_rel_diff_vs_direct"] = float(np.max(np.abs(np.subtract(row["k_eff_diag"],
                                                                                twin["k_eff_diag"]))
                                                             / np.abs(twin["k_eff_diag"])))
    name = "bench_upscale" + (f"_{args.bc}" if args.bc != "no-flow" else "")
    write_result(name + (f"_{args.cells.replace(',', '_')}" if args.cells else ""), {"runs": rows})


if __name__ == "__main__":
    main()
