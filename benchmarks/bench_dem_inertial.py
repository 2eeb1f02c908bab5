"""The fastest inertial number of the shear: each candidate I against I / 4 (4x slower) in one run.

A shear is quasi-static when its results no longer change as it slows down. For each candidate I
the scene's DEM stage runs at I and at I / 4 (same packing seed) and the two are compared on the
peak and residual stress ratio, the final dilatancy and the band thickness; the tolerances are the
run-to-run scatter the README's trade-off table measured for the DEM knobs (peak 2 %, residual 3 %,
dilatancy 7 %, band one slab of 1 d50). The fastest I within all of them is reported.

Run: ``python3 benchmarks/bench_dem_inertial.py [--scene tiny] [--candidates 2e-3,1e-3]``;
writes ``benchmarks/results/bench_dem_inertial.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

from multiscale import scene
from multiscale.dem.stage import run_dem

from _common import write_result

ROOT = Path(__file__).resolve().parent.parent
#: Largest relative differences to the 4x slower run that count as "the same result".
TOLERANCE = {"peak_stress_ratio": 0.02, "residual_stress_ratio": 0.03, "final_volumetric_strain": 0.07}


def _run(s: scene.Scene, inertial: float) -> dict:
    loading = dataclasses.replace(s.loading, inertial_number=inertial, strain_rate=None)
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        summary = run_dem(dataclasses.replace(s, loading=loading), Path(tmp) / "dem", ranks=1)
        seconds = time.perf_counter() - start
    out = {k: summary[k] for k in TOLERANCE}
    out.update(inertial_number=inertial, seconds=seconds, shear_steps=summary["steps"]["shear"],
               band_thickness_d50=summary["band"]["thickness"] / s.specimen.d50 if summary["band"] else None)
    print(out, flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="tiny")
    parser.add_argument("--candidates", default="2e-3,1e-3")
    args = parser.parse_args()
    s = scene.load(ROOT / "scenes" / f"{args.scene}.toml")
    rows = []
    for inertial in sorted((float(c) for c in args.candidates.split(",")), reverse=True):
        fast, slow = _run(s, inertial), _run(s, inertial / 4)
        errors = {k: abs(fast[k] - slow[k]) / abs(slow[k]) for k in TOLERANCE}
        band_ok = (fast["band_thickness_d50"] is not None and slow["band_thickness_d50"] is not None
                   and abs(fast["band_thickness_d50"] - slow["band_thickness_d50"]) <= 1.0)
        rows.append({"inertial_number": inertial, "fast": fast, "slow": slow, "relative_errors": errors,
                     "band_within_one_d50": band_ok, "speed_up": slow["seconds"] / fast["seconds"],
                     "within_tolerance": band_ok and all(errors[k] <= TOLERANCE[k] for k in TOLERANCE)})
    passing = [r["inertial_number"] for r in rows if r["within_tolerance"]]
    write_result("bench_dem_inertial", {"scene": args.scene, "tolerance": TOLERANCE, "rows": rows,
                                        "fastest_within_tolerance": max(passing) if passing else None})


if __name__ == "__main__":
    main()
