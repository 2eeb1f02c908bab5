"""Lattice Boltzmann speed against the machine's memory roofline (issue: LBM permeability).

In one run:
(i)   memory bandwidth from a numpy copy of 400 MB, and the D3Q19 roofline in fluid-node
      updates/s = bandwidth / (2 x 19 x bytes per value) -- each update reads and writes 19 values;
(ii)  this solver's MFLUPS on a random sphere packing (porosity about 0.35, 128^3), float64 and
      float32, 1 and 2 numba threads; five runs each, each beside its own bandwidth measurement, and
      the fraction of the roofline as the median of those pairs (the shared host's bandwidth drifts);
(iii) the time to a converged 3-direction tensor of a 64^3 cell at porosity about 0.35.
Each with halfway walls (the kernel without a boundary table) and, at 2 threads, with the
sub-voxel walls of the pipeline (``wall_level`` from :func:`multiscale.voxel.wall_distance`).
Goals on the 2-core reference machine: >= 50 % of the roofline (stretch 70 %); 64^3 tensor <= 30 s.

Run: ``python3 benchmarks/bench_lbm.py [--quick]``; writes ``benchmarks/results/bench_lbm.json``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numba
import numpy as np

from multiscale import lbm
from multiscale.dem.data import Particles
from multiscale.voxel import voxelize, wall_distance

from _common import write_result


def bandwidth(megabytes: int = 400, repeats: int = 7) -> float:
    """Copy bandwidth in bytes/s, counting the bytes read and the bytes written (median)."""
    a = np.ones(megabytes * 1_000_000 // 8)
    b = np.empty_like(a)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        np.copyto(b, a)
        times.append(time.perf_counter() - start)
    return 2 * a.nbytes / statistics.median(times)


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="64^3 and 32^3 instead of 128^3 and 64^3")
    args = parser.parse_args()
    big, small = (64, 32) if args.quick else (128, 64)

    bw = bandwidth()
    roofline = {p: bw / (2 * 19 * np.dtype(p).itemsize) / 1e6 for p in ("float64", "float32")}
    image, level = boolean_packing(big, big / 8, 0.35, seed=1)
    rows = []
    for threads, walls in ((1, "halfway"), (2, "halfway"), (2, "interpolated")):
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        wall_level = level if walls == "interpolated" else None
        for precision in ("float64", "float32"):
            # a fixed number of steps: tol is unreachable, max_steps bounds the run
            lbm.permeability(image, 1.0, directions=(0,), precision=precision, max_steps=20, tol=1e-15,
                             wall_level=wall_level)
            # the machine's bandwidth drifts (shared host): measure it beside each run, pair by pair
            runs, fractions = [], []
            for _ in range(5):
                roof = bandwidth(repeats=3) / (2 * 19 * np.dtype(precision).itemsize) / 1e6
                runs.append(lbm.permeability(image, 1.0, directions=(0,), precision=precision, max_steps=300,
                                             tol=1e-15, window=100, wall_level=wall_level).mflups)
                fractions.append(runs[-1] / roof)
            mflups = statistics.median(runs)
            rows.append({"threads": numba.get_num_threads(), "walls": walls, "precision": precision,
                         "mflups_median": mflups,
                         "mflups_runs": runs, "roofline_mflups": roofline[precision],
                         "fraction_of_roofline": statistics.median(fractions), "fraction_runs": fractions})
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)

    cell, cell_level = boolean_packing(small, small / 6, 0.35, seed=2)
    tensors = {}
    for walls, wall_level in (("halfway", None), ("interpolated", cell_level)):
        start = time.perf_counter()
        tensor = lbm.permeability(cell, 1.0, tol=1e-6, wall_level=wall_level)
        seconds = time.perf_counter() - start
        tensors[walls] = {"seconds": seconds, "steps": tensor.steps, "converged": tensor.converged,
                          "meets_goal": seconds <= 30.0, "k_lattice": tensor.k.tolist(),
                          "asymmetry": tensor.asymmetry}
    write_result("bench_lbm", {
        "bandwidth_GBps": bw / 1e9,
        "roofline_mflups": roofline,
        "packing": {"shape": list(image.shape), "porosity": float(1 - image.mean())},
        "mflups": rows,
        "goal_fraction": 0.5,
        "tensor": {"shape": list(cell.shape), "porosity": tensor.porosity, "goal_s": 30.0, **tensors},
    })


if __name__ == "__main__":
    main()
