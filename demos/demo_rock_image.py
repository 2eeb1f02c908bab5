# ---
# jupyter:
#   jupytext:
#     text_representation:
#       format_name: percent
# ---

# %% [markdown]
# # Permeability of a rock image (entry point c)
#
# No grains and no DEM: a 3-D image is thresholded into pore and solid, tiled into unit cells,
# and each cell goes through the Euler characteristic, lattice Boltzmann and the FEM upscaling,
# like the paper's Aztec sandstone. Here the image is synthetic (overlapping grains); put the path
# of your `.npy`, `.raw` or TIFF stack in a scene like `scenes/rock_image.toml` instead.
#
# ```
# mpirun -n 2 python3 demos/demo_rock_image.py --size 64 --cell 32
# ```

# %%
import argparse
import logging
from pathlib import Path

import numpy as np
from mpi4py import MPI

from multiscale import pipeline, rundir, scene
from multiscale._console import quiet_compilers
from multiscale.voxel.image import synthetic_rock

parser = argparse.ArgumentParser()
parser.add_argument("--size", type=int, default=64, help="image edge [voxels]")
parser.add_argument("--cell", type=int, default=32, help="unit-cell edge [voxels]")
parser.add_argument("--out", default="runs/demo_rock_image", help="run directory")
args, _ = parser.parse_known_args()
comm = MPI.COMM_WORLD
logging.basicConfig(level=logging.INFO if comm.rank == 0 else logging.WARNING, format="%(message)s")
quiet_compilers()  # one line instead of the FEM JIT's gcc log; numba compilation announced

# %% [markdown]
# ## A synthetic image
# Grey 200 for grains, 50 for pores, porosity about 0.25, 10 um voxels.

# %%
out = Path(args.out)
image_file = out.parent / f"{out.name}_image.npy"
if comm.rank == 0:
    image_file.parent.mkdir(parents=True, exist_ok=True)
    np.save(image_file, synthetic_rock((args.size,) * 3, porosity=0.25, grain_radius=args.size / 10, seed=1))
comm.barrier()

# %% [markdown]
# ## The scene, written as a dict (the same keys as a TOML file)

# %%
sc = scene.from_dict({
    "source": {"kind": "image", "path": str(image_file.resolve()), "threshold": 125, "voxel_size": 1e-5,
               "cell_voxels": args.cell, "grain_size": 1e-5 * args.size / 5},
    "analysis": {"lbm_tol": 1e-5},
}, name="demo_rock_image")
pipeline.run(sc, out, force=True)

# %%
if comm.rank == 0:
    results = rundir.load_results(rundir.stage_dir(out, "report"))
    image = results["snapshots"][0]["image"]
    k = results["snapshots"][0]["specimen"]["k_eff_darcy"]  # off-diagonal entries null: no-flow walls
    print(f"porosity {image['porosity']:.3f}, mean Euler characteristic {image['euler_mean']:.1f}")
    print(f"k_eff diagonal [D]: {[round(k[i][i], 3) for i in range(3)]}; Kozeny-Carman {image['k_kozeny_carman_darcy']:.3g} D")
    print("report:", (out / "report" / "report.html").resolve())
