"""Lattice Boltzmann speed against the machine's memory roofline, at 1 and 2 threads.

In one run:
(i)   for each thread count, the copy bandwidth of a numba ``prange`` copy of 400 MB run with that
      many threads (bytes read + bytes written), and the D3Q19 roofline in fluid-node updates/s =
      bandwidth / (2 x 19 x bytes per value) -- each update reads and writes 19 values;
(ii)  this solver's MFLUPS on a random sphere packing (porosity about 0.35, 128^3), float64 and
      float32, halfway and sub-voxel (interpolated) walls, 1 and 2 numba threads; ``--runs`` rounds
      that run each of the four once, each run beside its own bandwidth measurement with the same
      thread count, and the fraction of the roofline as the median of those pairs; the ratios of
      the goals (sub-voxel / halfway, float32 / float64) are medians of the ratios within a round
      (the shared host's bandwidth drifts between rounds, on two threads by up to 2x);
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


CONFIGS = tuple((walls, precision) for walls in ("halfway", "interpolated") for precision in ("float64", "float32"))


def _solve(image, level, walls: str, precision: str, steps: int, window: int = 100) -> float:
    """M fluid-node updates/s of ``steps`` steps of one load case (tol unreachable: max_steps ends it)."""
    return lbm.permeability(image, 1.0, directions=(0,), precision=precision, max_steps=steps, tol=1e-15,
                            window=window, wall_level=level if walls == "interpolated" else None).mflups


@unconverged_quietly()
def speed_rows(image, level, threads: int, runs: int, steps: int, configs=CONFIGS) -> tuple[list[dict], dict]:
    """MFLUPS of each (walls, precision) in ``configs``: ``runs`` rounds, each running every
    configuration once, beside a bandwidth and a move-ceiling measurement with the same thread count.

    The rounds interleave the configurations, so each ratio of two of them is also taken within
    each round (the ratio's median over the rounds): the shared host's bandwidth drifts between
    rounds by up to 2x on two threads, far more than it does within one.
    """
    halfway = _Lattice.build(~np.asarray(image, bool))
    numba.set_num_threads(threads)
    for walls, precision in configs:  # the first run compiles (or loads) the steps
        _solve(image, level, walls, precision, 20, window=20)
    runs_of = {c: {"mflups": [], "fractions": [], "ceilings": []} for c in configs}
    for _ in range(runs):
        for walls, precision in configs:
            r = runs_of[(walls, precision)]
            roof = roofline(bandwidth(threads, repeats=3), precision)
            r["ceilings"].append(move_ceiling(halfway, threads, precision))
            numba.set_num_threads(threads)
            r["mflups"].append(_solve(image, level, walls, precision, steps))
            r["fractions"].append(r["mflups"][-1] / roof)
    rows = [{"threads": threads, "walls": w, "precision": p, "mflups_median": statistics.median(r["mflups"]),
             "mflups_runs": r["mflups"], "fraction_of_roofline": statistics.median(r["fractions"]),
             "fraction_runs": r["fractions"], "move_ceiling_mflups_median": statistics.median(r["ceilings"]),
             "fraction_of_move_ceiling": statistics.median(m / c for m, c in zip(r["mflups"], r["ceilings"]))}
            for (w, p), r in runs_of.items()]
    return rows, _round_ratios(threads, {c: r["mflups"] for c, r in runs_of.items()})


def _round_ratios(threads: int, mflups: dict) -> dict:
    """Sub-voxel over halfway (each precision) and float32 over float64 (each wall rule), per round
    and as the median over the rounds, of the configurations measured in ``mflups``."""
    pairs = {f"interpolated_over_halfway_{p}": (("interpolated", p), ("halfway", p)) for p in ("float64", "float32")}
    pairs.update({f"float32_over_float64_{w}": ((w, "float32"), (w, "float64")) for w in ("halfway", "interpolated")})
    out = {}
    for name, (top, bottom) in pairs.items():
        if top in mflups and bottom in mflups:
            rounds = [a / b for a, b in zip(mflups[top], mflups[bottom])]
            out[name] = {"threads": threads, "median": statistics.median(rounds), "rounds": rounds}
    return out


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
    measured, ratios = speed_rows(image, level, 1, runs, steps, configs=(("halfway", "float64"), ("interpolated", "float64")))
    return {"run": str(run), "snapshot": label, "cell": c, "shape": list(image.shape),
            "porosity": float(1 - image.mean()), "wall_links_per_node": wall_links_per_node(image),
            "rows": {r["walls"]: r for r in measured},
            "interpolated_over_halfway": ratios["interpolated_over_halfway_float64"]["median"]}


def goals(rows: list[dict], ratios: dict, tensor_s: float) -> dict:
    """Each goal with its measured value and whether it is met; the ratio goals from the ratios
    within rounds (:func:`speed_rows`), the least over thread counts, precisions and wall rules."""
    speed = {(r["threads"], r["walls"], r["precision"]): r["mflups_median"] for r in rows}
    two = max(r["threads"] for r in rows)
    measured = {
        "halfway_float64_1_thread_mflups": speed[(1, "halfway", "float64")],
        "halfway_float64_2_threads_mflups": speed[(two, "halfway", "float64")],
        "interpolated_over_halfway_min": min(r["median"] for k, r in ratios.items() if k.startswith("interpolated")),
        "float32_over_float64_min": min(r["median"] for k, r in ratios.items() if k.startswith("float32")),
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
    rows, ratios = [], {}
    for threads in thread_counts:
        measured, within = speed_rows(image, level, threads, args.runs, args.steps)
        rows += measured
        ratios.update({f"{name}_{threads}_threads": r for name, r in within.items()})
        for r in measured:
            print(f"{threads} thread(s) {r['walls']:12s} {r['precision']}: {r['mflups_median']:6.1f} M/s "
                  f"({100 * r['fraction_of_roofline']:.0f} % of the roofline, "
                  f"{100 * r['fraction_of_move_ceiling']:.0f} % of the move ceiling "
                  f"{r['move_ceiling_mflups_median']:.1f} M/s)", flush=True)
        for name, r in within.items():
            print(f"{threads} thread(s) {name}: {r['median']:.2f} (median of the rounds' ratios, "
                  f"{min(r['rounds']):.2f}-{max(r['rounds']):.2f})", flush=True)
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
    checked = goals(rows, ratios, tensors["interpolated"]["seconds"])
    for name, goal in checked.items():
        print(f"goal {name}: {goal['measured']:.3g} (goal {goal['goal']:g}) {'met' if goal['met'] else 'NOT met'}")
    write_result("bench_lbm", {
        "rooflines": {str(t): r for t, r in rooflines.items()},
        "packing": {"shape": list(image.shape), "porosity": float(1 - image.mean()),
                    "wall_links_per_node": wall_links_per_node(image)},
        "dem_cell": dem_cell,
        "mflups": rows,
        "ratios_within_rounds": ratios,
        "goals": checked,
        "tensor": {"shape": list(cell.shape), "porosity": tensor.porosity, **tensors},
    })


if __name__ == "__main__":
    main()
