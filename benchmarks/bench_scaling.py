"""How cost grows: measured exponents, and the paper scene extrapolated to this machine and N ranks.

In one run (each a median of ``--repeats`` where cheap):
(i)   LBM: time of one converged load case (tol 1e-4) vs cell voxels, sides 32 ... 160 at porosity
      0.35, with the paper scene's voxels per d50 as the grain diameter and its LBM settings (tau,
      wall rule, precision); and vs porosity at 64^3;
(ii)  FEM: time of the upscaling vs dofs, direct (MUMPS) and iterative (GMRES + AMG);
(iii) DEM: wall time of the DEM stage vs grain count (tiny-like scenes, 1 LIGGGHTS rank, 2 % shear);
(iv)  end to end: the whole pipeline vs grain count (tiny-like scenes, 12 % shear).
Exponents are least-squares slopes in log-log. The paper scene (scenes/paper.toml: 129,000 grains,
18 cells of 64^3 voxels, 7 snapshots) is extrapolated from them: DEM time = the largest 1-rank
run's seconds per particle-step x the paper's grains x its steps (packing as in that run, shear
scaled to the paper's strain and inertial number), LBM time = cells x snapshots x (time of a 64^3
tensor, measured here), split over ranks with the parallel fraction of
LIGGGHTS measured from 1 and 2 ranks (Amdahl) and ideal for the independent LBM cells. The
measured end-to-end run of the paper scene (``reproductions/paper``) is the check of this model.

Run: ``python3 benchmarks/bench_scaling.py [--quick]``; writes ``benchmarks/results/bench_scaling.json``
and ``bench_scaling.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from multiscale import DARCY, lbm, pipeline, scene
from multiscale.dem.liggghts import ENGINE_VARIABLE
from multiscale.dem.stage import run_dem
from multiscale.upscale import effective_permeability

from _common import RESULTS, write_result
from bench_lbm import boolean_packing

ROOT = Path(__file__).resolve().parent.parent


def slope(x, y) -> float:
    """Exponent b of y = a x^b (least squares in log-log)."""
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


PAPER = scene.load(ROOT / "scenes" / "paper.toml")
TINY = scene.load(ROOT / "scenes" / "tiny.toml")
DEM_STRAIN = 0.02  # shear strain of the DEM cases


def lbm_case(side: int, porosity: float, tol: float = 1e-4) -> dict:
    """One load case of a Boolean packing solved with the paper scene's LBM settings."""
    a = PAPER.analysis
    image, level = boolean_packing(side, float(a.voxels_per_d50), porosity, seed=side)
    start = time.perf_counter()
    result = lbm.permeability(image, 1.0, directions=(0,), tol=tol, tau=a.lbm_tau, precision=a.lbm_precision,
                              wall_level=level if a.lbm_walls == "interpolated" else None)
    seconds = time.perf_counter() - start
    return {"side": side, "voxels": side**3, "porosity": result.porosity, "seconds": seconds,
            "steps": result.steps[0], "mflups": result.mflups}


def fem_case(n: int, solver: str) -> dict:
    rng = np.random.default_rng(n)
    k = np.exp(rng.normal(0, 1, (n, n, n)))[..., None, None] * np.eye(3) * DARCY
    start = time.perf_counter()
    result = effective_permeability(k, 1e-3, solver=solver)
    return {"cells": n**3, "solver": solver, "dofs": result.dofs, "seconds": time.perf_counter() - start}


def dem_case(grains: int, ranks: int) -> dict:
    """The DEM stage of a tiny-like scene sheared 2 % on ``ranks`` LIGGGHTS ranks."""
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        summary = run_dem(tiny_like(grains, DEM_STRAIN), Path(tmp) / "dem", ranks=ranks)
        return {"grains": grains, "ranks": ranks, "seconds": time.perf_counter() - start,
                "steps": summary["steps"], "particle_steps_per_s": summary["particle_steps_per_s"]}


def tiny_like(grains: int, strain: float) -> scene.Scene:
    base = TINY
    snaps = (0.0, strain / 2, strain)
    return dataclasses.replace(base, specimen=dataclasses.replace(base.specimen, grains=grains),
                               loading=dataclasses.replace(base.loading, shear_strain=strain, snapshot_strains=snaps),
                               run=dataclasses.replace(base.run, dem_ranks=1))


def paper_dem_steps(dem_row: dict) -> dict:
    """Time steps per phase the paper scene's DEM is assumed to take, from a 2 %-shear tiny-like run:
    packing and consolidation as many as there (they end on criteria, assumed independent of the
    grain count), shear scaled to the paper's strain and inertial number (steps ~ strain / I)."""
    steps = dict(dem_row["steps"])
    steps["shear"] = int(round(steps["shear"] * PAPER.loading.shear_strain / DEM_STRAIN
                               * TINY.loading.inertial_number / PAPER.loading.inertial_number))
    return steps


def extrapolate(data: dict) -> dict:
    """The paper scene's hours on N cores of this machine's speed, from the measurements in ``data``."""
    paper = PAPER
    tol_cost = data["exponents"]["lbm_tol_1e-6_over_1e-4_time"]
    largest = data["dem"][-1]  # one LIGGGHTS rank
    steps = paper_dem_steps(largest)
    per_particle_step = largest["seconds"] / (largest["grains"] * sum(largest["steps"].values()))
    dem_one_core = per_particle_step * paper.specimen.grains * sum(steps.values())
    speedup_2 = largest["seconds"] / data["dem_two_ranks"][0]["seconds"]
    parallel = min(1.0, max(0.0, 2 * (1 - 1 / speedup_2)))  # Amdahl: S2 = 1 / (1 - p + p / 2)
    cell_voxels = int(round(paper.analysis.cell_size_d50 * paper.analysis.voxels_per_d50))
    sizes = [r["voxels"] for r in data["lbm_size"]]
    one_case = np.interp(cell_voxels**3, sizes, [r["seconds"] for r in data["lbm_size"]])
    tensors = (paper.analysis.cells_in_band + paper.analysis.cells_in_host) * len(paper.loading.snapshot_strains)
    lbm_machine = tensors * 3 * one_case * tol_cost  # measured with numba on both cores
    cores = (2, 8, 32, 128)
    return {
        "assumptions": f"DEM: the {largest['grains']}-grain 1-rank run's seconds per particle-step, its packing "
                       f"steps, shear steps scaled to {paper.loading.shear_strain:g} strain at I = "
                       f"{paper.loading.inertial_number:g}, Amdahl parallel fraction from 1 vs 2 LIGGGHTS ranks; "
                       f"LBM = {tensors} tensors of {cell_voxels}^3 (3 load cases at tol {paper.analysis.lbm_tol:g}, "
                       f"from the measured tol 1e-4 time and the measured {paper.analysis.lbm_tol:g} / 1e-4 cost, "
                       f"tau {paper.analysis.lbm_tau:g}, {paper.analysis.lbm_walls} walls), cells spread evenly "
                       "over cores of this machine's speed; FEM and topology negligible",
        "dem_steps": steps,
        "dem_particle_steps_per_s_per_core": 1 / per_particle_step,
        "dem_speedup_two_ranks": speedup_2,
        "dem_parallel_fraction": parallel,
        "hours": {str(n): {"dem": dem_one_core * (1 - parallel + parallel / n) / 3600,
                           "lbm": lbm_machine * 2 / min(n, 3 * tensors) / 3600} for n in cores},
    }


def measured_paper(extrapolation: dict) -> dict | None:
    """The recorded end-to-end paper run on this machine's 2 cores (``reproductions/paper/timings.json``)
    beside the extrapolation to 2 cores; None if the record is missing."""
    path = ROOT / "reproductions" / "paper" / "timings.json"
    if not path.exists():
        return None
    record = json.loads(path.read_text())
    stages = {name: s["seconds"] for name, s in record["stages"].items()}
    hours = {"dem": stages["dem"] / 3600, "lbm": stages["lbm"] / 3600, "total": sum(stages.values()) / 3600}
    two = extrapolation["hours"]["2"]
    return {"record": str(path.relative_to(ROOT)), "hours": hours, "dem_steps": record["dem_steps"],
            "dem_particle_steps_per_s_per_core": record["dem_particle_steps_per_s_per_core"],
            "extrapolated_over_measured": {"dem": two["dem"] / hours["dem"], "lbm": two["lbm"] / hours["lbm"],
                                           "total": (two["dem"] + two["lbm"]) / hours["total"]}}


def add_model(data: dict) -> dict:
    """``data`` with the paper extrapolation and the recorded paper run beside it."""
    data["paper_extrapolation"] = extrapolate(data)
    data["paper_measured"] = measured_paper(data["paper_extrapolation"])
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    parser.add_argument("--recompute", action="store_true",
                        help="no runs: recompute the extrapolation of the existing bench_scaling.json")
    args = parser.parse_args()
    if args.recompute:
        data = add_model(json.loads((RESULTS / "bench_scaling.json").read_text()))
        write_result("bench_scaling", {k: v for k, v in data.items() if k not in ("benchmark", "machine")})
        return
    sides = (32, 48, 64) if args.quick else (32, 48, 64, 96, 128, 160)
    fem_sizes = (4, 6, 8) if args.quick else (4, 8, 12, 16, 24)
    grain_counts = (500, 1000) if args.quick else (500, 1000, 2000, 4000)
    e2e_counts = (1500, 2250) if args.quick else (1500, 2250, 3000)

    lbm_case(16, 0.35, tol=1e-3)  # compile
    lbm_size = [lbm_case(s, 0.35) for s in sides]
    lbm_porosity = [lbm_case(64, p) for p in (0.25, 0.35, 0.45, 0.6)]
    tight = lbm_case(64, 0.35, tol=PAPER.analysis.lbm_tol)
    tol_cost = tight["seconds"] / next(r["seconds"] for r in lbm_size if r["side"] == 64)
    fem_case(2, "direct"), fem_case(2, "iterative")  # compile the forms
    fem = [fem_case(n, "direct") for n in fem_sizes if n <= 12] + [fem_case(n, "iterative") for n in fem_sizes]

    # LIGGGHTS as a child process (a nested mpirun for 2 ranks): in this one-rank process the
    # in-process engine would refuse 2 LIGGGHTS ranks
    os.environ[ENGINE_VARIABLE] = "subprocess"
    dem = [dem_case(grains, 1) for grains in grain_counts]
    dem_two = [dem_case(grain_counts[-1], 2)]
    del os.environ[ENGINE_VARIABLE]
    with tempfile.TemporaryDirectory() as tmp:  # warm-up, not measured: the topology kernels compile
        pipeline.run(tiny_like(e2e_counts[0], 0.12), Path(tmp) / "run")
    e2e = []
    for grains in e2e_counts:
        with tempfile.TemporaryDirectory() as tmp:
            steps = pipeline.run(tiny_like(grains, 0.12), Path(tmp) / "run")
            e2e.append({"grains": grains, "seconds": sum(s["seconds"] for s in steps.values()),
                        "stages": {k: v["seconds"] for k, v in steps.items()}})

    exponents = {
        "lbm_time_vs_voxels": slope([r["voxels"] for r in lbm_size], [r["seconds"] for r in lbm_size]),
        "lbm_steps_vs_side": slope([r["side"] for r in lbm_size], [r["steps"] for r in lbm_size]),
        "lbm_tol_1e-6_over_1e-4_time": tol_cost,
        "lbm_time_vs_porosity": slope([r["porosity"] for r in lbm_porosity], [r["seconds"] for r in lbm_porosity]),
        "fem_direct_time_vs_dofs": slope(*zip(*[(r["dofs"], r["seconds"]) for r in fem if r["solver"] == "direct"])),
        "fem_iterative_time_vs_dofs": slope(*zip(*[(r["dofs"], r["seconds"]) for r in fem
                                                   if r["solver"] == "iterative" and r["cells"] >= 512])),
        "dem_time_vs_grains": slope([r["grains"] for r in dem], [r["seconds"] for r in dem]),
        "end_to_end_time_vs_grains": slope([r["grains"] for r in e2e], [r["seconds"] for r in e2e]),
    }
    data = {"lbm_size": lbm_size, "lbm_porosity": lbm_porosity, "fem": fem, "dem": dem, "dem_two_ranks": dem_two,
            "end_to_end": e2e, "exponents": exponents}
    write_result("bench_scaling", add_model(data))
    plot(data, RESULTS / "bench_scaling.png")


def plot(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(16, 3.8), dpi=110)
    ax = axes[0]
    ax.loglog([r["voxels"] for r in data["lbm_size"]], [r["seconds"] for r in data["lbm_size"]], "o-")
    ax.set_xlabel("cell voxels")
    ax.set_ylabel("LBM one load case [s]")
    ax = axes[1]
    for solver in ("direct", "iterative"):
        rows = [r for r in data["fem"] if r["solver"] == solver]
        ax.loglog([r["dofs"] for r in rows], [r["seconds"] for r in rows], "o-", label=solver)
    ax.set_xlabel("FEM dofs")
    ax.set_ylabel("upscaling [s]")
    ax.legend()
    ax = axes[2]
    ax.loglog([r["grains"] for r in data["dem"]], [r["seconds"] for r in data["dem"]], "o-")
    ax.set_xlabel("grains")
    ax.set_ylabel("DEM stage, 2 % shear [s]")
    ax = axes[3]
    ax.loglog([r["grains"] for r in data["end_to_end"]], [r["seconds"] for r in data["end_to_end"]], "o-")
    ax.set_xlabel("grains")
    ax.set_ylabel("end to end [s]")
    for ax, key in zip(axes, ("lbm_time_vs_voxels", "fem_iterative_time_vs_dofs", "dem_time_vs_grains",
                              "end_to_end_time_vs_grains")):
        ax.set_title(f"slope {data['exponents'][key]:.2f}")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


if __name__ == "__main__":
    main()
