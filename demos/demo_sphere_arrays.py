# ---
# jupyter:
#   jupytext:
#     text_representation:
#       format_name: percent
# ---

# %% [markdown]
# # Lattice Boltzmann against Zick & Homsy's sphere arrays
#
# A simple-cubic array of spheres has an exact Stokes-flow drag (Zick & Homsy 1982, J. Fluid Mech.
# 115, 13-26): K = F / (6 pi mu a U) at solid fraction c, so k = 2 a^2 / (9 c K). We solve one
# periodic cell of the array with `multiscale.lbm.permeability` at a few resolutions and compare.
#
# ```
# python3 demos/demo_sphere_arrays.py --diameters 8 16 32
# ```

# %%
import argparse
import logging

import numpy as np

from multiscale.lbm import ZICK_HOMSY, permeability, sphere_array, zick_homsy_permeability

parser = argparse.ArgumentParser()
parser.add_argument("--diameters", type=int, nargs="+", default=[8, 16, 32], help="sphere diameters in voxels")
parser.add_argument("--fractions", type=float, nargs="+", default=sorted(ZICK_HOMSY), help="solid fractions c")
parser.add_argument("--plot", default="sphere_arrays.png", help="figure file ('' for none)")
args, _ = parser.parse_known_args()
logging.basicConfig(level=logging.WARNING)

# %% [markdown]
# ## Solve each cell
# The cell edge follows from the diameter and c; the voxel size is 1 (k comes out in voxel^2 and
# is compared with the exact value for the same radius). One load case suffices by symmetry.

# %%
rows = []
for c in args.fractions:
    for d in args.diameters:
        solid, radius = sphere_array(d, c)
        result = permeability(solid, 1.0, directions=(0,), tol=1e-6)
        exact = zick_homsy_permeability(radius, c)
        rows.append((c, d, result.k[0, 0], exact, result.k[0, 0] / exact - 1))
        print(f"c = {c:.4f}  d = {d:3d} voxels  k = {result.k[0, 0]:.5g}  exact {exact:.5g}  "
              f"error {100 * (result.k[0, 0] / exact - 1):+.2f} %")

# %% [markdown]
# ## Convergence
# Halfway bounce-back is second order for straight walls; on a staircase sphere the error falls
# roughly like 1/d, fastest at low c (the touching array c = 0.5236 is the hardest case).

# %%
if args.plot:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4), dpi=120)
    table = np.array(rows)
    for c in args.fractions:
        sel = table[:, 0] == c
        ax.loglog(table[sel, 1], np.abs(table[sel, 4]) * 100, "o-", label=f"c = {c:g}")
    ax.set_xlabel("sphere diameter [voxels]")
    ax.set_ylabel("|k / k_ZH - 1| [%]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.plot)
    print("figure:", args.plot)
