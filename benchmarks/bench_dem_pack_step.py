"""The isotropic compaction (in.pack) at several time steps: steps, LIGGGHTS time and the packing made.

``loading.packing_timestep_fraction`` sets in.pack's step apart from the shear's. For every seed and
step fraction this packs the scene's specimen with the library's own plan (only the fraction
changed; the compaction drag has a time of its own, so the protocol is the same in physical time) and records the steps of each phase, LIGGGHTS's wall time on 2 ranks, the porosity,
the coordination number, the mean overlap and the contact fabric's anisotropy of the packing. A
step is as good as a smaller one when its packings differ from theirs by no more than packings of
different seeds differ from each other (the spread over seeds at each fraction is reported).

Run: ``python3 benchmarks/bench_dem_pack_step.py [--scene demo] [--fractions 0.1,0.2,0.3]
[--seeds 2013,4099,7919]`` (it starts ``mpirun -n 2 liggghts`` itself); writes
``benchmarks/results/bench_dem_pack_step.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from multiscale import scene
from multiscale.dem import liggghts
from multiscale.dem.io import read_particles
from multiscale.dem.stage import _markers, _pack_phase_steps

from _common import write_result

ROOT = Path(__file__).resolve().parent.parent


def _contacts(path: Path) -> dict:
    """Porosity, coordination, mean overlap [d50] and fabric anisotropy of a periodic packing."""
    p = read_particles(path)
    box = np.asarray(p.period, dtype=float)
    tree = cKDTree(np.mod(p.x - p.box_lo, box), boxsize=box)
    pairs = tree.query_pairs(2 * float(p.radius.max()), output_type="ndarray")
    branch = p.x[pairs[:, 1]] - p.x[pairs[:, 0]]
    branch -= box * np.round(branch / box)  # minimum image
    gap = np.linalg.norm(branch, axis=1)
    overlap = p.radius[pairs[:, 0]] + p.radius[pairs[:, 1]] - gap
    touching = overlap > 0
    normal = branch[touching] / gap[touching, None]
    fabric = normal.T @ normal / max(1, len(normal))  # trace 1; isotropic: 1/3 on the diagonal
    eig = np.linalg.eigvalsh(fabric)
    d50 = float(np.median(2 * p.radius))
    return {"porosity": 1.0 - p.solid_volume() / float(np.prod(box)),
            "coordination": 2.0 * int(touching.sum()) / len(p.radius),
            "mean_overlap_d50": float(overlap[touching].mean() / d50),
            "fabric_anisotropy": float((eig[-1] - eig[0]) * 3)}


def _pack(s, fraction: float, seed: int, work: Path) -> dict:
    variant = dataclasses.replace(s, specimen=dataclasses.replace(s.specimen, seed=seed),
                                  loading=dataclasses.replace(s.loading, packing_timestep_fraction=fraction))
    plan = liggghts.plan(variant)
    out = work / f"f{fraction:g}_s{seed}"
    seconds = liggghts.run_deck("in.pack", plan.pack_vars(variant, out), out, ranks=2,
                                done_marker="MULTISCALE pack done", engine="subprocess")
    marks = _markers(out / "in.pack.log")
    steps = _pack_phase_steps(plan, marks)
    row = {"fraction": fraction, "seed": seed, "timestep_s": plan.pack_timestep, "chunk_steps": plan.pack.chunk,
           "steps": steps, "steps_total": sum(steps.values()), "liggghts_seconds": seconds,
           "pressure_pa": marks["relaxed_pressure"], **_contacts(out / "packed.dump")}
    print(f"fraction {fraction:g} seed {seed}: {row['steps_total']} steps, {seconds:.1f} s, "
          f"porosity {row['porosity']:.5f}", flush=True)
    return row


def _summary(rows: list[dict], fractions: list[float], reference: float) -> dict:
    """Per fraction: means and seed spreads, and the ratios of steps and time to ``reference``."""
    def mean(f, key):
        return statistics.fmean(r[key] for r in rows if r["fraction"] == f)

    out = {}
    for f in fractions:
        mine = [r for r in rows if r["fraction"] == f]
        pairs = [(r, next(q for q in rows if q["fraction"] == reference and q["seed"] == r["seed"])) for r in mine]
        out[f"{f:g}"] = {
            "porosity_mean": mean(f, "porosity"), "porosity_seed_spread": statistics.pstdev(r["porosity"] for r in mine),
            "coordination_mean": mean(f, "coordination"), "mean_overlap_d50": mean(f, "mean_overlap_d50"),
            "fabric_anisotropy_mean": mean(f, "fabric_anisotropy"),
            "porosity_minus_reference_by_seed": [r["porosity"] - q["porosity"] for r, q in pairs],
            "steps_over_reference_median": statistics.median(r["steps_total"] / q["steps_total"] for r, q in pairs),
            "seconds_over_reference_median": statistics.median(r["liggghts_seconds"] / q["liggghts_seconds"]
                                                               for r, q in pairs)}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="demo")
    parser.add_argument("--fractions", default="0.1,0.2,0.3")
    parser.add_argument("--seeds", default="2013,4099,7919")
    parser.add_argument("--reference", type=float, default=0.2, help="the fraction the ratios are taken against")
    args = parser.parse_args()
    s = scene.load(ROOT / "scenes" / f"{args.scene}.toml")
    fractions = [float(f) for f in args.fractions.split(",")]
    seeds = [int(x) for x in args.seeds.split(",")]
    if args.reference not in fractions:
        parser.error(f"--reference {args.reference:g} must be one of --fractions {args.fractions}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_dem_pack_step_") as tmp:
        for seed in seeds:  # seed-major: a slow spell of the host spreads over every fraction
            for f in fractions:
                rows.append(_pack(s, f, seed, Path(tmp)))
    write_result("bench_dem_pack_step", {"scene": args.scene, "grains": s.specimen.grains, "ranks": 2,
                                         "reference_fraction": args.reference, "rows": rows,
                                         "by_fraction": _summary(rows, fractions, args.reference)})


if __name__ == "__main__":
    main()
