"""Lattice Boltzmann against Zick & Homsy (1982): error vs sphere diameter and its convergence order.

Simple-cubic sphere arrays at the five solid fractions of Zick & Homsy, diameters 8, 16, 32 and 64
voxels, with both wall rules: halfway bounce-back on the voxel staircase and the interpolated
(CLI) bounce-back at the sphere's sub-voxel surface (``wall_level`` = signed distance). tau = 2 (k does not depend on tau with the magic TRT parameter; a larger tau only makes
the flow settle in fewer steps), tol 1e-6. The observed order comes from the two finest diameters:
log(|e_coarse| / |e_fine|) / log(d_fine / d_coarse).

Run: ``python3 benchmarks/bench_lbm_validation.py [--max-diameter 32]``;
writes ``benchmarks/results/bench_lbm_validation.json``. The 64-voxel cases take tens of minutes.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from multiscale import lbm
from multiscale.validation import ZICK_HOMSY, sphere_array, sphere_array_level, zick_homsy_permeability

from _common import write_result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-diameter", type=int, default=64)
    parser.add_argument("--fractions", help="comma-separated subset of the solid fractions, e.g. 0.45,0.5236")
    parser.add_argument("--walls", default="halfway,interpolated", help="comma-separated wall rules to run")
    args = parser.parse_args()
    diameters = [d for d in (8, 16, 32, 64) if d <= args.max_diameter]
    fractions = [float(c) for c in args.fractions.split(",")] if args.fractions else list(ZICK_HOMSY)
    unknown = [c for c in fractions if c not in ZICK_HOMSY]
    if unknown:
        parser.error(f"--fractions: {unknown} not in Zick & Homsy's table {list(ZICK_HOMSY)}")
    walls = args.walls.split(",")
    if set(walls) - {"halfway", "interpolated"}:
        parser.error(f"--walls: {walls}: each must be 'halfway' or 'interpolated'")
    rows, orders = [], {wall: {} for wall in walls}
    for c in fractions:
        errors = {wall: [] for wall in walls}
        for d in diameters:
            image, radius = sphere_array(d, c)
            reference = zick_homsy_permeability(radius, c)
            for wall in walls:
                level = sphere_array_level(d, c) if wall == "interpolated" else None
                start = time.perf_counter()
                result = lbm.permeability(image, 1.0, directions=(0,), tau=2.0, tol=1e-6, wall_level=level)
                seconds = time.perf_counter() - start
                error = result.k[0, 0] / reference - 1
                errors[wall].append(error)
                rows.append({"solid_fraction": c, "diameter": d, "walls": wall, "cell": image.shape[0],
                             "k": result.k[0, 0], "k_zick_homsy": reference, "relative_error": error,
                             "steps": result.steps[0], "converged": result.converged[0], "seconds": seconds,
                             "mflups": result.mflups})
                print(rows[-1], flush=True)
        for wall in walls:
            if len(diameters) >= 2:  # from the two finest diameters (the coarsest are not asymptotic)
                e = errors[wall]
                orders[wall][str(c)] = float(np.log(abs(e[-2]) / abs(e[-1])) / np.log(diameters[-1] / diameters[-2]))
    tag = "" if args.fractions is None else "_" + args.fractions.replace(",", "_").replace(".", "p")
    write_result("bench_lbm_validation" + tag, {"cases": rows, "convergence_order": orders, "tolerance_at_32": 0.03})


if __name__ == "__main__":
    main()
