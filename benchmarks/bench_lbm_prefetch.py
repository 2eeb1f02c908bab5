"""The software prefetch of the TRT step: the library's kernels against the same kernels without it.

The library's steps (``multiscale.lbm._kernels.trt_step`` and ``trt_step_interpolated``) ask for
the populations of the node at x + (1, 1, 0), ``PREFETCH_AHEAD`` nodes ahead, in float64
(``multiscale.lbm._intrinsics.prefetch_row``). The kernels without it are generated here from the
same generator (``_trt_source(..., prefetch=False)``) and compiled with the same options. Each
configuration runs ``--runs`` alternated pairs of ``--steps`` time steps from the same random
populations, and checks that both give the same bits; medians of each side and of the paired
ratios. Configurations: the 128^3 Boolean packing of ``bench_lbm.py`` (porosity 0.35), halfway and
sub-voxel walls, float64 and float32, 1 and 2 threads; and, one thread, the first band cell of the
last snapshot of each ``--run`` directory that has a cells stage (the demo's and the paper's DEM
cells).

With ``--cells DIR`` it measures a whole stage instead: the cells of the last snapshot of the
finished run DIR solved as its lbm stage solved them (``permeability_cells`` over the MPI ranks, the
stage's tol, tau, precision and walls), with the library's steps and with the steps without the
prefetch swapped in, ``--runs`` alternated pairs; every tensor must come out the same bits.

Run: ``python3 benchmarks/bench_lbm_prefetch.py [--runs N] [--steps N] [--run DIR ...]``; writes
``benchmarks/results/bench_lbm_prefetch.json``; ``mpirun -n 2 python3 benchmarks/bench_lbm_prefetch.py
--cells runs/paper --runs 2`` writes ``bench_lbm_prefetch_cells_<DIR name>.json``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numba
import numpy as np

from multiscale.lbm import _kernels as K
from multiscale.lbm._solver import _Lattice

from _common import write_result
from bench_lbm import band_cell, boolean_packing

_OPTIONS = {"parallel": True, "fastmath": True, "error_model": "numpy", "boundscheck": False}


def without_prefetch() -> dict:
    """The two TRT steps generated without the prefetch, compiled like the library's."""
    namespace = {"nb": numba}
    for interpolated in (False, True):
        exec(K._trt_source(interpolated, prefetch=False), namespace)  # noqa: S102 - the library's generator
    return {walls: numba.njit(**_OPTIONS)(namespace[name])
            for walls, name in (("halfway", "trt_step"), ("interpolated", "trt_step_interpolated"))}


def kernel_arguments(image, level, walls: str, precision: str) -> tuple:
    """The table arguments the solver passes a step of ``walls`` on ``image``: (src,) or (src, kappa, far)."""
    lattice = _Lattice.build(~np.asarray(image, bool), level if walls == "interpolated" else None)
    if walls == "halfway":
        return (lattice.src,)
    return lattice.src, lattice.kappa.astype(precision), lattice.far


def rate(step, h0: np.ndarray, tables: tuple, steps: int) -> tuple[float, np.ndarray]:
    """M fluid-node updates/s of ``steps`` steps of ``step`` from ``h0``, and the final populations."""
    a, b = h0.copy(), np.empty_like(h0)
    force = np.array([1e-5, 0.0, 0.0])
    start = time.perf_counter()
    for _ in range(steps):
        step(a, b, *tables, 1.2, 1.5, force)
        a, b = b, a
    return h0.shape[0] * steps / (time.perf_counter() - start) / 1e6, a


def pair(image, level, walls: str, precision: str, threads: int, plain, runs: int, steps: int) -> dict:
    """``runs`` alternated runs of the library's step and of ``plain`` on one configuration."""
    library = K.trt_step if walls == "halfway" else K.trt_step_interpolated
    tables = kernel_arguments(image, level, walls, precision)
    numba.set_num_threads(threads)
    h0 = (np.random.default_rng(0).standard_normal((tables[0].shape[0], 19)) * 1e-3).astype(precision)
    same = np.array_equal(rate(library, h0, tables, 3)[1], rate(plain, h0, tables, 3)[1])  # also compiles
    with_pf, without = [], []
    for _ in range(runs):
        without.append(rate(plain, h0, tables, steps)[0])
        with_pf.append(rate(library, h0, tables, steps)[0])
    return {"walls": walls, "precision": precision, "threads": threads, "nodes": int(tables[0].shape[0]),
            "same_bits": bool(same), "prefetch_mflups_median": statistics.median(with_pf),
            "plain_mflups_median": statistics.median(without), "prefetch_mflups_runs": with_pf,
            "plain_mflups_runs": without,
            "ratio_median": statistics.median(a / b for a, b in zip(with_pf, without))}


def stage_pairs(run: Path, plain: dict, runs: int) -> None:
    """``runs`` alternated solves of the last snapshot's cells of ``run``, without and with the prefetch."""
    from mpi4py import MPI

    from bench_lbm_tol import cells_of, solve_all

    comm = MPI.COMM_WORLD
    images, levels, voxel, settings = cells_of(run, last_only=True)
    library = {"halfway": K.trt_step, "interpolated": K.trt_step_interpolated}

    def solve(kernels: dict, tol: float, count: int | None = None) -> dict:
        K.trt_step, K.trt_step_interpolated = kernels["halfway"], kernels["interpolated"]
        try:
            return solve_all(comm, images[:count], None if levels is None else levels[:count], voxel, settings,
                             tol, settings["precision"])
        finally:
            K.trt_step, K.trt_step_interpolated = library["halfway"], library["interpolated"]

    for kernels in (plain, library):  # compiles both: not measured
        solve(kernels, 1e-2, comm.size)
    rows = []
    for _ in range(runs):
        without, with_pf = solve(plain, settings["tol"]), solve(library, settings["tol"])
        same = all(np.array_equal(a, b) for a, b in zip(without["k"], with_pf["k"]))
        rows.append({"prefetch_s": with_pf["seconds"], "plain_s": without["seconds"], "steps": with_pf["steps"],
                     "same_bits": same, "ratio": with_pf["seconds"] / without["seconds"]})
        if comm.rank == 0:
            print(f"{run} last snapshot, {len(images)} cells: prefetch {with_pf['seconds']:.1f} s, without "
                  f"{without['seconds']:.1f} s ({rows[-1]['ratio']:.2f}x), {with_pf['steps']} steps, same bits "
                  f"{same}", flush=True)
    if comm.rank == 0:
        write_result(f"bench_lbm_prefetch_cells_{run.name}", {
            "run": str(run), "snapshots": "last", "cells": len(images), "ranks": comm.size,
            **{key: settings[key] for key in ("tol", "tau", "precision", "walls")}, "rows": rows,
            "prefetch_s_median": statistics.median(r["prefetch_s"] for r in rows),
            "plain_s_median": statistics.median(r["plain_s"] for r in rows),
            "ratio_median": statistics.median(r["ratio"] for r in rows)})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="alternated pairs of runs per configuration")
    parser.add_argument("--steps", type=int, default=100, help="time steps per run")
    parser.add_argument("--run", type=Path, nargs="*", default=[Path("runs/demo"), Path("runs/paper")],
                        help="finished run directories whose band cell is measured too (skipped without cells)")
    parser.add_argument("--cells", type=Path, default=None,
                        help="instead: the whole lbm stage of this finished run's last snapshot (under mpirun)")
    args = parser.parse_args()
    plain = without_prefetch()
    if args.cells is not None:
        stage_pairs(args.cells, plain, args.runs)
        return
    cases = []
    image, level = boolean_packing(128, 16.0, 0.35, seed=1)
    for threads in sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)}):
        cases += [("packing 128^3", image, level, walls, precision, threads)
                  for walls in ("halfway", "interpolated") for precision in ("float64", "float32")]
    for run in args.run:
        found = band_cell(run)
        if found is None:
            print(f"{run}: no cells stage, skipped")
            continue
        label, c, cell, cell_level = found
        cases += [(f"{run} {label} cell {c}", cell, cell_level, walls, precision, 1)
                  for walls in ("halfway", "interpolated") for precision in ("float64", "float32")]
    rows = []
    for name, img, lvl, walls, precision, threads in cases:
        row = {"lattice": name, "shape": list(img.shape),
               **pair(img, lvl, walls, precision, threads, plain[walls], args.runs, args.steps)}
        rows.append(row)
        print(f"{name:32s} {walls:12s} {precision} {threads} thread(s): prefetch "
              f"{row['prefetch_mflups_median']:5.1f} M/s, without {row['plain_mflups_median']:5.1f} M/s, "
              f"ratio {row['ratio_median']:.2f}, same bits {row['same_bits']}", flush=True)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    write_result("bench_lbm_prefetch", {"prefetch_ahead_nodes": K.PREFETCH_AHEAD, "runs": args.runs,
                                        "steps": args.steps, "rows": rows})


if __name__ == "__main__":
    main()
