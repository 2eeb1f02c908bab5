"""Exact Euler characteristic of unit cells against the paper's voxel chi (issue 14).

On 4-d50 cells of a DEM packing (the demo's LIGGGHTS snapshot when one is at ``--particles``,
otherwise a jittered FCC packing with 0.4 % contact overlaps) the 26-connected voxel chi of the
pore is computed at 6 ... 32 (``--fine``: 48, 64) voxels per d50 and compared with
:func:`multiscale.topology.euler_exact_cell`:

* (a) resolvable: the cell's grains with radii grown by 0.06 d50 (contact overlaps ~0.12 d50,
  4 voxels at 32 per d50), thinned by :func:`multiscale.topology.exact.stable_subset` to a
  nerve stable within +-0.05 d50 (1.6 voxels at 32 per d50) -- the voxel chi should converge;
* (a') resolvable, regular: a jittered cubic lattice (spacing d50, radii 0.57-0.60 d50, axis
  neighbours overlapping by 0.14-0.2 d50) around a 4-d50 cell, thinned the same way;
* (b) as packed: the tiny DEM overlaps (necks far below a voxel) -- it does not.

It reports the chi error per resolution and the time of ``euler_exact_cell`` per cell.

Run: ``python3 benchmarks/bench_euler_exact.py [--quick] [--fine] [--particles PATH]``; writes
``benchmarks/results/bench_euler_exact.json``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from multiscale.dem.data import Particles
from multiscale.topology import euler_characteristic, euler_exact_cell
from multiscale.topology.exact import _euler_terms, periodic_images, stable_subset
from multiscale.voxel import voxelize

from _common import median_seconds, write_result

# the demo run of `make demo` (its 0 % snapshot), else a synthetic packing
DEMO = Path(__file__).resolve().parent.parent / "runs" / "demo" / "dem" / "snap_0" / "particles.npz"


def fcc_packing(cells: int = 6, d50: float = 0.01, overlap: float = 0.004, seed: int = 0) -> Particles:
    """FCC grains of diameter ``d50 (1 + overlap)`` at nearest-neighbour spacing d50, jittered by
    3e-4 d50: 12 contacts per grain, each overlapping by ~``overlap`` d50; periodic in x and y."""
    a = np.sqrt(2.0) * d50
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    sites = (np.indices((cells,) * 3).reshape(3, -1).T[:, None, :] + basis).reshape(-1, 3) * a
    rng = np.random.default_rng(seed)
    x = sites + rng.normal(0.0, 3e-4 * d50, sites.shape)
    radius = np.full(len(x), 0.5 * d50 * (1.0 + overlap))
    return Particles.from_spheres(x, radius, [0, 0, 0], [cells * a] * 3, (True, True, False))


def cells_of(p: Particles, d50: float, count: int) -> list:
    """4-d50 cells: the specimen's centre, then straddling the periodic x face, then x and y."""
    mid = 0.5 * (p.box_lo + p.box_hi)
    mid[2] = 0.5 * (p.x[:, 2].min() + p.x[:, 2].max())
    half = 2.0 * d50
    centres = [mid, np.array([p.box_lo[0], mid[1], mid[2]]), np.array([p.box_lo[0], p.box_lo[1], mid[2]])]
    return [(c - half, c + half) for c in centres[:count]]


def voxel_chis(grains: Particles, lo, hi, d50: float, resolutions) -> dict:
    return {n: euler_characteristic(~voxelize(grains, lo, hi, d50 / n), 26) for n in resolutions}


def errors(voxel: dict, exact: int) -> dict:
    return {str(n): {"voxel": v, "error": v - exact, "relative": (v - exact) / abs(exact) if exact else None}
            for n, v in voxel.items()}


def resolvable(p: Particles, lo, hi, d50: float) -> tuple[Particles, int]:
    """Case (a): the cell's grains (and images) grown by 0.06 d50 and thinned to a stable nerve."""
    centers, radii = periodic_images(p, lo, hi)
    radii = radii + 0.06 * d50
    keep = stable_subset(centers, radii, lo, hi, 0.05 * d50)
    grains = Particles.from_spheres(centers[keep], radii[keep], lo - d50, hi + d50, (False,) * 3)
    return grains, int(keep.sum())


def lattice_case(resolutions) -> dict:
    """Case (a'): a jittered cubic lattice of overlapping balls (d50 = 1) around the cell [0, 4]^3."""
    rng = np.random.default_rng(11)
    centers = np.indices((6, 6, 6)).reshape(3, -1).T - 0.9 + rng.normal(0.0, 0.02, (216, 3))
    radii = rng.uniform(0.57, 0.60, 216)
    lo, hi = np.zeros(3), np.full(3, 4.0)
    keep = stable_subset(centers, radii, lo, hi, 0.05)
    grains = Particles.from_spheres(centers[keep], radii[keep], lo - 1, hi + 1, (False,) * 3)
    exact = euler_exact_cell(grains, lo, hi)
    return {"exact": exact, "grains_kept": int(keep.sum()), "of": len(radii),
            "per_d50": errors(voxel_chis(grains, lo, hi, 1.0, resolutions), exact)}


def one_cell(p: Particles, lo, hi, d50: float, resolutions, repeats: int) -> dict:
    cpu = time.process_time()
    exact = euler_exact_cell(p, lo, hi)
    cpu = time.process_time() - cpu
    centers, radii = periodic_images(p, lo, hi)
    terms = _euler_terms(centers, radii, lo, hi)
    timing = median_seconds(lambda: euler_exact_cell(p, lo, hi), repeats)
    grown, kept = resolvable(p, lo, hi, d50)
    exact_a = euler_exact_cell(grown, lo, hi)
    return {"lo": list(lo), "hi": list(hi), "balls_meeting_cell": terms["balls"],
            "cliques_per_size": [row[0] for row in terms["simplices"]],
            "resolvable": {"exact": exact_a, "grains_kept": kept, "of": len(radii),
                           "per_d50": errors(voxel_chis(grown, lo, hi, d50, resolutions), exact_a)},
            "as_packed": {"exact": exact, "per_d50": errors(voxel_chis(p, lo, hi, d50, resolutions), exact)},
            "euler_exact_cell": {**timing, "process_s": cpu}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one cell, one repeat, up to 24 voxels per d50")
    parser.add_argument("--fine", action="store_true", help="add 48 and 64 voxels per d50")
    parser.add_argument("--particles", type=Path, default=DEMO, help="particles.npz of a DEM snapshot")
    args = parser.parse_args()
    if args.particles.is_file():
        with np.load(args.particles) as f:
            p, source = Particles(**{k: f[k] for k in f.files}), str(args.particles)
    else:
        p, source = fcc_packing(), "synthetic FCC, 0.4 % overlaps"
    d50 = 2.0 * float(np.median(p.radius))
    resolutions = [6, 8, 12, 16, 24] + ([] if args.quick else [32]) + ([48, 64] if args.fine else [])
    euler_exact_cell(p, *cells_of(p, d50, 1)[0])  # compiles the kernels
    rows = [one_cell(p, lo, hi, d50, resolutions, 1 if args.quick else 3)
            for lo, hi in cells_of(p, d50, 1 if args.quick else 3)]
    write_result("bench_euler_exact", {
        "packing": source, "grains": p.n, "d50": d50, "cell_d50": 4, "voxels_per_d50": resolutions,
        "note": "process_s is the CPU time of one call; wall times depend on the machine's load",
        "load_average": os.getloadavg()[0],
        "lattice": lattice_case(resolutions), "cells": rows})


if __name__ == "__main__":
    main()
