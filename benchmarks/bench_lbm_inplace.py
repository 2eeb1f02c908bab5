"""The in-place (AA-pattern) TRT steps against the two-array pull step they replaced, and their prefetch.

The library's steps (``multiscale.lbm._kernels.trt_even``/``trt_odd`` and their ``_interpolated``
variants) rewrite one array of populations (blocks of ``LANES`` nodes) where they read it,
alternating a local even step and an odd step through the slot table (``_kernels._inplace_source``).
Two references are generated here by the library's generator and compiled with the same options:
the two-array pull step (``_pull_source``, with its software prefetch: the library's step up to
commit d152ded, with today's collision arithmetic in one pass, its pulled values loaded once into
locals) and the odd in-place step without the prefetch. Each configuration runs ``--runs``
alternated triples of ``--steps`` time steps (an even number) from the same random populations,
and checks that the in-place populations equal the pull step's, and those with and without the
prefetch each other (relative to their largest value; round-off only: fastmath lets LLVM order a
collision's float operations differently in each compiled kernel). Configurations: the 128^3
Boolean packing of ``bench_lbm.py`` (porosity 0.35), halfway and sub-voxel walls, float64 and
float32, 1 and 2 threads; and, one thread, the first band cell of the last snapshot of each
``--run`` directory that has a cells stage (the demo's and the paper's DEM cells).

Run: ``python3 benchmarks/bench_lbm_inplace.py [--runs N] [--steps N] [--run DIR ...]``; writes
``benchmarks/results/bench_lbm_inplace.json``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numba
import numpy as np

from multiscale.lbm import _kernels as K
from multiscale.lbm._solver import _Flow, _Lattice

from _common import write_result
from bench_lbm import band_cell, boolean_packing

FORCE = np.array([1e-5, 0.0, 0.0])
OMEGA_PLUS, OMEGA_MINUS = 1.2, 1.5


def references() -> dict:
    """The two-array pull steps and the odd in-place steps without prefetch, compiled like the library's."""
    # the pull step is parallel (prange), the in-place steps serial over a node range (as the library's)
    pull = {"halfway": K.compile_source(K._pull_source(False), "trt_pull", parallel=True),
            "interpolated": K.compile_source(K._pull_source(True), "trt_interpolated_pull", parallel=True)}
    odd = {"halfway": K.compile_source(K._inplace_source(True, False, prefetch=False), "trt_odd"),
           "interpolated": K.compile_source(K._inplace_source(True, True, prefetch=False), "trt_odd_interpolated")}
    return {"pull": pull, "odd_without_prefetch": odd}


def streamed(h: np.ndarray, lattice: _Lattice) -> np.ndarray:
    """What the in-place array holds after an even number of steps, from the pull step's
    post-collision ``h``: the populations streamed to each node, the bounce-back value at a wall
    link, the CLI value at an interpolated one (``_kernels._inplace_source``)."""
    src, nodes, q = lattice.src, np.arange(lattice.nodes)[:, None], np.arange(19)[None, :]
    fluid = src >= 0
    out = np.where(fluid, h[np.where(fluid, src, nodes), q], h[nodes, K.OPPOSITE[q]])
    nodes, q = lattice.link_nodes, lattice.link
    out[nodes, q] += lattice.kappa.astype(h.dtype) * (h[lattice.far, K.OPPOSITE[q]] - h[nodes, q])
    return out


def pull_tables(lattice: _Lattice, dtype) -> tuple:
    """The pull step's tables: (src,) with halfway walls, or src with every wall link's kappa (0 at a
    halfway one) and far (the node itself at a halfway one), numbered as src numbers them."""
    if not lattice.interpolated:
        return (lattice.src,)
    nodes, q = np.nonzero(lattice.src < 0)  # every wall link, in src's order
    cli = np.searchsorted(nodes * 19 + q, lattice.link_nodes * 19 + lattice.link)
    kappa, far = np.zeros(len(nodes), dtype=dtype), nodes.astype(np.int32)
    kappa[cli], far[cli] = lattice.kappa, lattice.far
    return lattice.src, kappa, far


def run_inplace(lattice: _Lattice, h0: np.ndarray, steps: int, odd=None) -> tuple[float, np.ndarray]:
    """M fluid-node updates/s of ``steps`` in-place steps from the post-collision ``h0`` (the library's,
    or with ``odd`` as the odd step), and the final populations."""
    flow = _Flow(lattice, 0, 1.0 / OMEGA_PLUS, 3 / 16, h0.dtype.type)
    flow.omega_plus, flow.omega_minus, flow.force = OMEGA_PLUS, OMEGA_MINUS, FORCE
    flow.h[:] = K.to_blocks(streamed(h0, lattice))  # the pull step's state as the in-place steps hold it
    if odd is not None:
        flow.steps = {**K.STEPS, (lattice.interpolated, True): odd}
    seconds = flow.advance(steps)
    return lattice.nodes * steps / seconds / 1e6, flow.populations()


def run_pull(step, lattice: _Lattice, h0: np.ndarray, steps: int) -> tuple[float, np.ndarray]:
    """M fluid-node updates/s of ``steps`` two-array pull steps from ``h0``, and the final populations."""
    a, b = h0.copy(), np.empty_like(h0)
    tables = pull_tables(lattice, h0.dtype)
    start = time.perf_counter()
    for _ in range(steps):
        step(a, b, *tables, OMEGA_PLUS, OMEGA_MINUS, FORCE)
        a, b = b, a
    return lattice.nodes * steps / (time.perf_counter() - start) / 1e6, a


def triple(image, level, walls: str, precision: str, threads: int, refs: dict, runs: int, steps: int) -> dict:
    """``runs`` alternated runs of the library's in-place steps, the pull step and the unprefetched odd step."""
    lattice = _Lattice.build(~np.asarray(image, bool), level if walls == "interpolated" else None)
    numba.set_num_threads(threads)
    h0 = (np.random.default_rng(0).standard_normal((lattice.nodes, 19)) * 1e-3).astype(precision)
    pull, odd = refs["pull"][walls], refs["odd_without_prefetch"][walls]
    _, reference = run_pull(pull, lattice, h0, 4)  # each first call also compiles
    _, library = run_inplace(lattice, h0, 4)
    _, plain = run_inplace(lattice, h0, 4, odd)
    expected = streamed(reference, lattice).astype(np.float64)
    deviation = float(np.abs(library - expected).max() / np.abs(expected).max())
    rates = {"inplace": [], "pull": [], "inplace_without_prefetch": []}
    for _ in range(runs):
        rates["pull"].append(run_pull(pull, lattice, h0, steps)[0])
        rates["inplace_without_prefetch"].append(run_inplace(lattice, h0, steps, odd)[0])
        rates["inplace"].append(run_inplace(lattice, h0, steps)[0])
    row = {"walls": walls, "precision": precision, "threads": threads, "nodes": lattice.nodes,
           "interpolated_links": len(lattice.kappa),
           "max_relative_deviation_from_pull": deviation,
           "prefetch_same_bits": bool(np.array_equal(library, plain)),
           "prefetch_max_relative_deviation": float(np.abs(library - plain).max() / np.abs(expected).max()),
           "population_bytes_inplace": lattice.nodes * 19 * h0.itemsize,  # one array, no copy
           "population_bytes_pull": 2 * lattice.nodes * 19 * h0.itemsize}
    for name, values in rates.items():
        row[f"{name}_mflups_median"], row[f"{name}_mflups_runs"] = statistics.median(values), values
    row["inplace_over_pull_median"] = statistics.median(a / b for a, b in zip(rates["inplace"], rates["pull"]))
    row["prefetch_ratio_median"] = statistics.median(
        a / b for a, b in zip(rates["inplace"], rates["inplace_without_prefetch"]))
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="alternated triples of runs per configuration")
    parser.add_argument("--steps", type=int, default=100, help="time steps per run (even)")
    parser.add_argument("--run", type=Path, nargs="*", default=[Path("runs/demo"), Path("runs/paper")],
                        help="finished run directories whose band cell is measured too (skipped without cells)")
    args = parser.parse_args()
    if args.steps < 2 or args.steps % 2:
        parser.error(f"--steps {args.steps}: must be even and >= 2 (the in-place steps come in pairs)")
    refs = references()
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
        rows.append({"lattice": name, "shape": list(img.shape),
                     **triple(img, lvl, walls, precision, threads, refs, args.runs, args.steps)})
        r = rows[-1]
        print(f"{name:32s} {walls:12s} {precision} {threads} thread(s): in place {r['inplace_mflups_median']:5.1f} "
              f"M/s, pull {r['pull_mflups_median']:5.1f} ({r['inplace_over_pull_median']:.2f}x), prefetch "
              f"{r['prefetch_ratio_median']:.2f}x, deviation {r['max_relative_deviation_from_pull']:.1e}, "
              f"with and without prefetch {r['prefetch_max_relative_deviation']:.1e}", flush=True)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    write_result("bench_lbm_inplace", {"prefetch_ahead_nodes": K.PREFETCH_AHEAD, "runs": args.runs,
                                       "steps": args.steps, "rows": rows})


if __name__ == "__main__":
    main()
