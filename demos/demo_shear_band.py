# ---
# jupyter:
#   jupytext:
#     text_representation:
#       format_name: percent
# ---

# %% [markdown]
# # A dilatant shear band, from grains to permeability
#
# This demo runs the whole pipeline of the seed paper on one scene:
#
# 1. **DEM** (LIGGGHTS): pack the grains, consolidate them under the normal stress, shear them
#    between rough platens to 12 % and keep snapshots;
# 2. **cells**: find the shear band from where grains rotate (the paper's Fig. 2), place unit cells
#    inside and outside it, voxelise their pore space, and homogenise the stress (Love-Weber);
# 3. **topology**: Euler characteristic of each cell's pores and the Cheeger quotient of the contact
#    network (Fig. 3);
# 4. **lbm**: the permeability tensor of each cell by lattice Boltzmann (Fig. 4);
# 5. **upscale**: mixed finite elements turn the cell tensors into the band's, the host's and the
#    specimen's effective permeability;
# 6. **report**: `results.json`, `report.md`, `report.html` and the figures.
#
# Run it with
#
# ```
# mpirun -n 2 python3 demos/demo_shear_band.py --scene scenes/tiny.toml
# ```
#
# Every rank runs this script; the LBM cells and the FEM solves are shared by the ranks, LIGGGHTS
# runs with the scene's `run.dem_ranks`. A second run reuses every finished stage.

# %%
import argparse
import logging
from pathlib import Path

from mpi4py import MPI

from multiscale import pipeline, rundir, scene
from multiscale._console import quiet_compilers

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--scene", default="scenes/demo.toml", help="scene file (tests use scenes/tiny.toml)")
parser.add_argument("--out", help="run directory (default runs/<scene name>)")
args, _ = parser.parse_known_args()
logging.basicConfig(level=logging.INFO if MPI.COMM_WORLD.rank == 0 else logging.WARNING,
                    format="%(message)s")
quiet_compilers()  # one line instead of the FEM JIT's gcc log; numba compilation announced

# %% [markdown]
# ## Load the scene and run every stage
# A scene is a TOML file validated into frozen dataclasses (SI units); a mistake gives a one-line
# error naming the key.

# %%
sc = scene.load(args.scene)
out = Path(args.out) if args.out else Path("runs") / sc.name
steps = pipeline.run(sc, out)

# %% [markdown]
# ## What came out
# `results.json` is the contract other scripts read: per snapshot the stress, and for the band and
# the host the porosity, Euler characteristic, Cheeger quotient and the permeability normal and
# parallel to the band.

# %%
if MPI.COMM_WORLD.rank == 0:
    results = rundir.load_results(rundir.stage_dir(out, "report"))
    print(f"{'strain':>7} {'phi band':>9} {'phi host':>9} {'k_n band':>10} {'k_n host':>10}  [D]")
    for snap in results["snapshots"]:
        band, host = snap["band"], snap["host"]
        print(f"{100 * snap['strain']:6.1f}% {band['porosity']:9.4f} {host['porosity']:9.4f} "
              f"{band['k_normal_darcy']:10.4g} {host['k_normal_darcy']:10.4g}")
    print("stages:", ", ".join(f"{k} {v['action']}" for k, v in steps.items()))
    print("report:", (out / "report" / "report.html").resolve())
