"""The fastest inertial number of the shear: each candidate I against I / 4 (4x slower) in one run.

A shear is quasi-static when its results no longer change as it slows down. For each candidate I
the scene's DEM stage runs at I and at I / 4 (same packing seed) and the two are compared on the
peak and residual stress ratio, the final dilatancy and the band thickness; the tolerances are the
run-to-run scatter the README's trade-off table measured for the DEM knobs (peak 2 %, residual 3 %,
dilatancy 7 %, band one slab of 1 d50). The fastest I within all of them is reported.

With ``--seeds`` every comparison is made on the mean over packings of those seeds (one realization
per I decides nothing where a quantity's spread between realizations is as large as its tolerance,
as the residual's is), and each seed's values and the seeds' spread are recorded.

Run: ``python3 benchmarks/bench_dem_inertial.py [--scene tiny] [--candidates 2e-3,1e-3] [--seeds 1,2,3]``,
or under ``mpirun -n 2`` for LIGGGHTS on two ranks (the demo scene); writes
``benchmarks/results/bench_dem_inertial.json`` (tiny) or ``bench_dem_inertial_<scene>.json``, with
``--seeds`` ``..._seeds.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
from mpi4py import MPI

from multiscale import scene
from multiscale.dem.stage import run_dem

from _common import collective_tmpdir, write_result

ROOT = Path(__file__).resolve().parent.parent
#: Largest relative differences to the 4x slower run that count as "the same result".
TOLERANCE = {"peak_stress_ratio": 0.02, "residual_stress_ratio": 0.03, "final_volumetric_strain": 0.07}


def _run(s: scene.Scene, inertial: float, comm: MPI.Comm, seed: int | None = None) -> dict:
    """One DEM stage at ``inertial`` (and packing ``seed``, default the scene's) on every rank of
    ``comm`` (collective: one folder for all)."""
    loading = dataclasses.replace(s.loading, inertial_number=inertial, strain_rate=None)
    if seed is not None:
        s = dataclasses.replace(s, specimen=dataclasses.replace(s.specimen, seed=seed))
    with collective_tmpdir(comm, "bench_dem_inertial-") as tmp:
        comm.Barrier()
        start = time.perf_counter()
        summary = run_dem(dataclasses.replace(s, loading=loading), tmp / "dem", ranks=comm.size, comm=comm)
        seconds = time.perf_counter() - start
    out = {k: summary[k] for k in TOLERANCE}
    # the servo's largest stray from the normal stress while shearing: its lag grows with height x rate
    out.update(inertial_number=inertial, seed=s.seed, seconds=seconds, ranks=comm.size, shear_steps=summary["steps"]["shear"],
               normal_stress_max_rel_dev=summary["normal_stress_max_rel_dev"],
               packing_steps=sum(v for k, v in summary["steps"].items() if k.startswith("pack")),
               band_thickness_d50=summary["band"]["thickness"] / s.specimen.d50 if summary["band"] else None)
    if comm.rank == 0:
        print(out, flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="tiny")
    parser.add_argument("--candidates", default="2e-3,1e-3")
    parser.add_argument("--seeds", default="", help="packing seeds to average over (default: the scene's alone)")
    args = parser.parse_args()
    comm = MPI.COMM_WORLD
    s = scene.load(ROOT / "scenes" / f"{args.scene}.toml")
    seeds = [int(x) for x in args.seeds.split(",") if x] or [None]
    rows = []
    for inertial in sorted((float(c) for c in args.candidates.split(",")), reverse=True):
        runs = [(_run(s, inertial, comm, seed), _run(s, inertial / 4, comm, seed)) for seed in seeds]
        rows.append(_compare(inertial, runs))
    passing = [r["inertial_number"] for r in rows if r["within_tolerance"]]
    if comm.rank == 0:
        name = ("bench_dem_inertial" if args.scene == "tiny" else f"bench_dem_inertial_{args.scene}") \
            + ("_seeds" if args.seeds else "")
        write_result(name, {"scene": args.scene, "tolerance": TOLERANCE, "rows": rows, "seeds": seeds,
                            "fastest_within_tolerance": max(passing) if passing else None})


def _compare(inertial: float, runs: list) -> dict:
    """One candidate against its 4x slower shear, on the means over the seeds' runs ``(fast, slow)``
    (one seed: its values); with several, each seed's relative differences and their spread too."""
    def mean(side: int, key: str):
        values = [r[side][key] for r in runs]
        return None if None in values else float(np.mean(values))

    pairs = [{"fast": f, "slow": w} for f, w in runs]
    keys = list(TOLERANCE) + ["band_thickness_d50", "seconds"]
    fast, slow = ({k: mean(i, k) for k in keys} for i in (0, 1))
    errors = {k: abs(fast[k] - slow[k]) / abs(slow[k]) for k in TOLERANCE}
    band_ok = (fast["band_thickness_d50"] is not None and slow["band_thickness_d50"] is not None
               and abs(fast["band_thickness_d50"] - slow["band_thickness_d50"]) <= 1.0)
    row = {"inertial_number": inertial, "fast": runs[0][0] if len(runs) == 1 else fast,
           "slow": runs[0][1] if len(runs) == 1 else slow, "relative_errors": errors,
           "band_within_one_d50": band_ok, "speed_up": slow["seconds"] / fast["seconds"],
           "within_tolerance": band_ok and all(errors[k] <= TOLERANCE[k] for k in TOLERANCE)}
    if len(runs) > 1:
        each = [{k: (p["fast"][k] - p["slow"][k]) / abs(p["slow"][k]) for k in TOLERANCE} for p in pairs]
        spread = {side: {k: float(np.std([p[side][k] for p in pairs], ddof=1) / abs(mean(i, k))) for k in TOLERANCE}
                  for i, side in enumerate(("fast", "slow"))}
        row.update(seeds=pairs, relative_differences_by_seed=each, spread_between_seeds=spread)
    return row


if __name__ == "__main__":
    main()
