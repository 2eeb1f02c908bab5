"""Steps and seconds to a converged LBM tensor against the convergence-check window, on real DEM cells.

The solver checks convergence every ``window`` steps: it estimates the remaining relative error of
the mean velocity from the last two changes (extrapolated geometrically) and stops below ``tol``.
A shorter window stops closer to the step where the estimate first falls below ``tol``, and costs
one check (about two time steps: two pulls, no collision, no field stored) per window. For each
chosen cell of a finished run directory (the first and the last snapshot, a band and a host cell
each) this solves the full tensor at the scene's ``lbm_tau`` and ``--tol`` with the window set to
each multiple of the cell's longest side in ``--windows`` (1: the default since solver 0.4; 2: the
window before it), and once at tau = 1, tol = 1e-7 as the reference, all in the same process; it
reports steps, seconds and the error |k - k_ref| / |k_ref| (Frobenius), and per window the median over
cells of the steps and seconds relative to the last window of ``--windows``.

Run: ``python3 benchmarks/bench_lbm_window.py [--run runs/demo] [--tol 1e-5] [--tau 0.65] [--windows 1,2]``;
writes ``benchmarks/results/bench_lbm_window_<run name>_tol<tol>.json``.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import numpy as np

from multiscale.lbm import permeability

from _common import machine, unconverged_quietly, write_result
from bench_lbm_convergence import REFERENCE, chosen_cells, solve


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=Path("runs/demo"), help="a finished run directory")
    parser.add_argument("--tol", type=float, default=1e-5)
    parser.add_argument("--tau", type=float, default=0.65, help="the scene's analysis.lbm_tau")
    parser.add_argument("--windows", default="1,2", help="comma-separated multiples of the cell's longest side")
    parser.add_argument("--repeats", type=int, default=3, help="solves per window and cell (median seconds)")
    args = parser.parse_args()
    multiples = [float(m) for m in args.windows.split(",")]
    cells, voxel = chosen_cells(args.run, last_only=False)
    # compile outside the timings (quietly: 4 steps do not converge)
    with unconverged_quietly():
        permeability(cells[0]["solid"], voxel, tau=args.tau, max_steps=4, window=2, wall_level=cells[0]["level"])
    rows = []
    for cell in cells:
        k_ref, ref_steps, _ = solve(cell, voxel, REFERENCE["tau"], REFERENCE["tol"], None)
        for multiple in multiples:
            window = int(round(multiple * max(cell["solid"].shape)))
            k, steps, seconds = solve(cell, voxel, args.tau, args.tol, window, args.repeats)
            error = float(np.linalg.norm(k - k_ref) / np.linalg.norm(k_ref))
            rows.append({"snapshot": cell["snapshot"], "region": cell["region"], "cell": cell["cell"],
                         "window": window, "multiple": multiple, "steps": steps, "seconds": seconds,
                         "error": error, "reference_steps": ref_steps})
            print(f"{cell['snapshot']:>3} {cell['region']}: window {window}: {steps} steps, {seconds:.1f} s, "
                  f"error {error:.2e} (tol {args.tol:g})", flush=True)
    base = {(r["snapshot"], r["region"]): r for r in rows if r["multiple"] == multiples[-1]}
    summary = {}
    for multiple in multiples:
        mine = [r for r in rows if r["multiple"] == multiple]
        key = lambda r: (r["snapshot"], r["region"])  # noqa: E731
        summary[f"{multiple:g}"] = {
            "steps_ratio_median": statistics.median(r["steps"] / base[key(r)]["steps"] for r in mine),
            "seconds_ratio_median": statistics.median(r["seconds"] / base[key(r)]["seconds"] for r in mine),
            "error_max": max(r["error"] for r in mine)}
        print(f"window {multiple:g} x side: steps {summary[f'{multiple:g}']['steps_ratio_median']:.2f}x, "
              f"seconds {summary[f'{multiple:g}']['seconds_ratio_median']:.2f}x of {multiples[-1]:g} x side "
              f"(median), largest error {summary[f'{multiple:g}']['error_max']:.2e}")
    write_result(f"bench_lbm_window_{args.run.name}_tol{args.tol:g}", {
        "run": str(args.run), "voxel_size": voxel, "tol": args.tol, "tau": args.tau, "reference": REFERENCE,
        "repeats": args.repeats,
        "rows": rows, "summary": summary, "machine": machine()})


if __name__ == "__main__":
    main()
