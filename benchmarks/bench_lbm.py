"""Lattice Boltzmann speed against the machine's memory roofline, at 1 and 2 threads.

In one run:
(i)   for each thread count, the copy bandwidth of a numba ``prange`` copy of 400 MB run with that
      many threads (bytes read + bytes written), and the D3Q19 roofline in fluid-node updates/s =
      bandwidth / (2 x 19 x bytes per value) -- each update reads and writes 19 values;
(ii)  this solver's MFLUPS on a random sphere packing (porosity about 0.35, 128^3), float64 and
      float32, halfway and sub-voxel (interpolated) walls, 1 and 2 numba threads; ``--runs`` runs
      each, each beside its own bandwidth measurement with the same thread count, and the fraction
      of the roofline as the median of those pairs (the shared host's bandwidth drifts);
(iii) the time to a converged 3-direction tensor of a 64^3 cell at porosity about 0.35;
(iv)  beside each run of (ii), the move ceiling: the library's halfway steps with the collision
      taken out (each node writes back what it read, into the slots the step writes; the same code,
      prefetch and thread pool), with the same thread count and precision -- the speed no collision
      can beat in this data layout;
(v)   with ``--run`` (default ``runs/demo`` when it exists), halfway against sub-voxel walls on the
      first band cell of its last snapshot, one thread: the resolution (12 voxels per d50) and the
      wall-link density of the DEM cells the scenes solve, which the Boolean packing does not have.
Goals (issue: the paper scene in under an hour): >= 35 M fluid-node updates/s on one thread and
>= 60 M/s on two (float64, halfway walls, 128^3); the interpolated kernel within 15 % of the
halfway one; float32 >= 1.6x float64; 64^3 tensor <= 30 s.

Run: ``python3 benchmarks/bench_lbm.py [--quick] [--runs N]``; prints the rooflines and a table,
and writes ``benchmarks/results/bench_lbm.json``.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import time
from pathlib import Path

import numba
import numpy as np

from multiscale import lbm
from multiscale.dem.data import Particles
from multiscale.lbm._solver import _Flow, _Lattice
from multiscale.voxel import voxelize, wall_distance

from _common import unconverged_quietly, write_result

GOALS = {"halfway_float64_1_thread_mflups": 35.0, "halfway_float64_2_threads_mflups": 60.0,
         "interpolated_over_halfway_min": 0.85, "float32_over_float64_min": 1.6, "tensor_64_s": 30.0}


@numba.njit(parallel=True, cache=True)
def _copy(a, b):  # pragma: no cover - compiled
    for i in numba.prange(a.shape[0]):
        b[i] = a[i]


def bandwidth(threads: int, megabytes: int = 400, repeats: int = 5) -> float:
    """Copy bandwidth in bytes/s with ``threads`` numba threads, bytes read + written (median)."""
    numba.set_num_threads(threads)
    a = np.ones(megabytes * 1_000_000 // 8)
    b = np.empty_like(a)
    _copy(a, b)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        _copy(a, b)
        times.append(time.perf_counter() - start)
    return 2 * a.nbytes / statistics.median(times)


@functools.lru_cache(maxsize=None)
def _move_steps() -> dict:
    """The library's halfway in-place steps (``multiscale.lbm._kernels._inplace_source``, with their
    prefetch) with the collision taken out (``collide=False``): each node writes back the
    populations it read, into the slots the step writes them to. Compiled in this process with the
    library's options, as ``_Flow.steps`` (keyed by interpolated walls, odd step)."""
    from multiscale.lbm import _kernels as K

    return {(False, odd): K.compile_source(K._inplace_source(odd, False, collide=False), name)
            for odd, name in ((False, "trt_even"), (True, "trt_odd"))}


def move_ceiling(lattice: _Lattice, threads: int, precision: str, steps: int = 50) -> float:
    """M fluid-node updates/s of the in-place steps' data movement alone: pairs of even and odd
    steps that read and rewrite exactly the slots the library's halfway steps do, with the same
    code, prefetch and thread pool (``_Flow.advance``) but no collision (median of 3 runs of ``steps``)."""
    numba.set_num_threads(threads)
    flow = _Flow(lattice, 0, 1.0, 3 / 16, np.dtype(precision).type)
    flow.steps = _move_steps()
    flow.advance(2)
    return statistics.median(lattice.nodes * 2 * (steps // 2) / flow.advance(2 * (steps // 2)) / 1e6
                             for _ in range(3))


def roofline(bytes_per_s: float, precision: str) -> float:
    """Fluid-node updates/s [M/s] that move 2 x 19 values of ``precision`` per update at ``bytes_per_s``."""
    return bytes_per_s / (2 * 19 * np.dtype(precision).itemsize) / 1e6


def boolean_packing(side: int, diameter: float, porosity: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping spheres at random (a Boolean model, porosity exp(-n v) on average): the image
    and its wall level set."""
    volume = np.pi / 6 * diameter**3
    n = int(round(-np.log(porosity) * side**3 / volume))
    rng = np.random.default_rng(seed)
    grains = Particles.from_spheres(rng.uniform(0, side, (n, 3)), np.full(n, diameter / 2), [0, 0, 0],
                                    [side] * 3, (True, True, True))
    image = voxelize(grains, [0, 0, 0], [side] * 3, 1.0)
    return image, wall_distance(grains, [0, 0, 0], [side] * 3, 1.0, image)


@unconverged_quietly()
def speed_row(image, level, threads: int, walls: str, precision: str, runs: int, steps: int) -> dict:
    """MFLUPS of ``runs`` runs of ``steps`` steps, each paired with a bandwidth and a move-ceiling measurement."""
    wall_level = level if walls == "interpolated" else None
    halfway = _Lattice.build(~np.asarray(image, bool))
    # a fixed number of steps: tol is unreachable, max_steps bounds the run; the first run compiles
    numba.set_num_threads(threads)
    lbm.permeability(image, 1.0, directions=(0,), precision=precision, max_steps=20, tol=1e-15,
                     wall_level=wall_level)
    mflups, fractions, ceilings = [], [], []
    for _ in range(runs):
        roof = roofline(bandwidth(threads, repeats=3), precision)
        ceilings.append(move_ceiling(halfway, threads, precision))
        numba.set_num_threads(threads)
        mflups.append(lbm.permeability(image, 1.0, directions=(0,), precision=precision, max_steps=steps,
                                       tol=1e-15, window=100, wall_level=wall_level).mflups)
        fractions.append(mflups[-1] / roof)
    return {"threads": threads, "walls": walls, "precision": precision, "mflups_median": statistics.median(mflups),
            "mflups_runs": mflups, "fraction_of_roofline": statistics.median(fractions), "fraction_runs": fractions,
            "move_ceiling_mflups_median": statistics.median(ceilings),
            "fraction_of_move_ceiling": statistics.median(m / c for m, c in zip(mflups, ceilings))}


def wall_links_per_node(image) -> float:
    """Mean number of the 18 D3Q19 links of a pore voxel that end in the solid (periodic)."""
    from multiscale.lbm import _kernels as K

    solid = np.asarray(image, bool)
    count = sum(np.roll(solid, tuple(e), axis=(0, 1, 2))[~solid].sum() for e in K.E[1:])
    return float(count) / float((~solid).sum())


def band_cell(run) -> tuple[str, int, np.ndarray, np.ndarray] | None:
    """The first band cell of the last snapshot of the finished run directory ``run``: snapshot
    label, cell index, image and wall level set (None if it has no cells stage)."""
    from multiscale.rundir import cell_regions, load_cells, load_levels, stage_dir

    cells = stage_dir(run, "cells")
    if not (cells / "cells.json").exists():
        return None
    meta, images = load_cells(cells)
    snap = meta["snapshots"][-1]
    c = cell_regions(snap["cells"]).index("band")
    return snap["label"], c, images[snap["label"]][c], load_levels(cells)[snap["label"]][c]


def dem_cell_rows(run, runs: int, steps: int) -> dict | None:
    """Halfway against sub-voxel walls, float64, one thread, on the first band cell of the last
    snapshot of the finished run directory ``run`` (None if it has no cells stage)."""
    found = band_cell(run)
    if found is None:
        return None
    label, c, image, level = found
    rows = {walls: speed_row(image, level, 1, walls, "float64", runs, steps) for walls in ("halfway", "interpolated")}
    return {"run": str(run), "snapshot": label, "cell": c, "shape": list(image.shape),
            "porosity": float(1 - image.mean()), "wall_links_per_node": wall_links_per_node(image),
            "rows": rows, "interpolated_over_halfway": rows["interpolated"]["mflups_median"]
            / rows["halfway"]["mflups_median"]}


def goals(rows: list[dict], tensor_s: float) -> dict:
    """Each goal with its measured value and whether it is met."""
    speed = {(r["threads"], r["walls"], r["precision"]): r["mflups_median"] for r in rows}
    two = max(r["threads"] for r in rows)
    measured = {
        "halfway_float64_1_thread_mflups": speed[(1, "halfway", "float64")],
        "halfway_float64_2_threads_mflups": speed[(two, "halfway", "float64")],
        "interpolated_over_halfway_min": min(speed[(t, "interpolated", p)] / speed[(t, "halfway", p)]
                                             for t, _, p in speed),
        "float32_over_float64_min": min(speed[(t, w, "float32")] / speed[(t, w, "float64")] for t, w, _ in speed),
        "tensor_64_s": tensor_s,
    }
    return {name: {"goal": GOALS[name], "measured": value,
                   "met": value <= GOALS[name] if name == "tensor_64_s" else value >= GOALS[name]}
            for name, value in measured.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="64^3 and 32^3 instead of 128^3 and 64^3")
    parser.add_argument("--runs", type=int, default=5, help="runs per configuration (median)")
    parser.add_argument("--steps", type=int, default=300, help="time steps per run")
    parser.add_argument("--run", type=Path, default=Path("runs/demo"),
                        help="finished run directory whose DEM cell is measured too (skipped if it has none)")
    args = parser.parse_args()
    big, small = (64, 32) if args.quick else (128, 64)
    thread_counts = sorted({1, min(2, numba.config.NUMBA_NUM_THREADS)})

    rooflines = {}
    for threads in thread_counts:
        bw = bandwidth(threads)
        rooflines[threads] = {"bandwidth_GBps": bw / 1e9, **{p: roofline(bw, p) for p in ("float64", "float32")}}
        print(f"{threads} thread(s): copy bandwidth {bw / 1e9:.1f} GB/s -> D3Q19 roofline "
              f"{rooflines[threads]['float64']:.1f} M/s float64, {rooflines[threads]['float32']:.1f} M/s float32",
              flush=True)
    image, level = boolean_packing(big, big / 8, 0.35, seed=1)
    rows = []
    for threads in thread_counts:
        for walls in ("halfway", "interpolated"):
            for precision in ("float64", "float32"):
                rows.append(speed_row(image, level, threads, walls, precision, args.runs, args.steps))
                r = rows[-1]
                print(f"{threads} thread(s) {walls:12s} {precision}: {r['mflups_median']:6.1f} M/s "
                      f"({100 * r['fraction_of_roofline']:.0f} % of the roofline, "
                      f"{100 * r['fraction_of_move_ceiling']:.0f} % of the move ceiling "
                      f"{r['move_ceiling_mflups_median']:.1f} M/s)", flush=True)
    dem_cell = dem_cell_rows(args.run, args.runs, args.steps)
    if dem_cell is None:
        print(f"{args.run}: no cells stage, DEM cell not measured")
    else:
        print(f"DEM cell {dem_cell['shape']} ({dem_cell['wall_links_per_node']:.1f} wall links per pore voxel), "
              f"1 thread float64: halfway {dem_cell['rows']['halfway']['mflups_median']:.1f} M/s, sub-voxel "
              f"{dem_cell['rows']['interpolated']['mflups_median']:.1f} M/s "
              f"({dem_cell['interpolated_over_halfway']:.2f}x)", flush=True)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)

    cell, cell_level = boolean_packing(small, small / 6, 0.35, seed=2)
    tensors = {}
    for walls, wall_level in (("halfway", None), ("interpolated", cell_level)):
        start = time.perf_counter()
        tensor = lbm.permeability(cell, 1.0, tol=1e-6, wall_level=wall_level)
        tensors[walls] = {"seconds": time.perf_counter() - start, "steps": tensor.steps,
                          "converged": tensor.converged, "k_lattice": tensor.k.tolist(), "asymmetry": tensor.asymmetry}
    checked = goals(rows, tensors["interpolated"]["seconds"])
    for name, goal in checked.items():
        print(f"goal {name}: {goal['measured']:.3g} (goal {goal['goal']:g}) {'met' if goal['met'] else 'NOT met'}")
    write_result("bench_lbm", {
        "rooflines": {str(t): r for t, r in rooflines.items()},
        "packing": {"shape": list(image.shape), "porosity": float(1 - image.mean()),
                    "wall_links_per_node": wall_links_per_node(image)},
        "dem_cell": dem_cell,
        "mflups": rows,
        "goals": checked,
        "tensor": {"shape": list(cell.shape), "porosity": tensor.porosity, **tensors},
    })


if __name__ == "__main__":
    main()
