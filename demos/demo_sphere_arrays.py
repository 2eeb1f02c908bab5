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
# periodic cell of the array with `multiscale.lbm.permeability` at a few resolutions and compare,
# once with the walls on the voxel staircase (halfway bounce-back) and once at the sphere's
# sub-voxel surface (`wall_level`: the signed distance to the sphere, interpolated bounce-back).
#
# ```
# python3 demos/demo_sphere_arrays.py --diameters 8 16 32
# ```

# %%
import argparse
import logging
from pathlib import Path


from multiscale.lbm import permeability
from multiscale.validation import ZICK_HOMSY, sphere_array, sphere_array_level, zick_homsy_permeability

parser = argparse.ArgumentParser()
parser.add_argument("--diameters", type=int, nargs="+", default=[8, 16, 32], help="sphere diameters in voxels")
parser.add_argument("--fractions", type=float, nargs="+", default=sorted(ZICK_HOMSY), help="solid fractions c")
FIGURE = Path(__file__).resolve().parent.parent / "runs" / "demos" / "sphere_arrays.png"  # never the current folder
parser.add_argument("--plot", default=str(FIGURE),
                    help="figure file (default runs/demos/ of the checkout, never the current folder; '' for none)")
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
        exact = zick_homsy_permeability(radius, c)
        for walls, level in (("halfway", None), ("interpolated", sphere_array_level(d, c))):
            k = permeability(solid, 1.0, directions=(0,), tol=1e-6, wall_level=level).k[0, 0]
            rows.append((c, d, walls, k / exact - 1))
            print(f"c = {c:.4f}  d = {d:3d} voxels  {walls:12s}  k = {k:.5g}  exact {exact:.5g}  "
                  f"error {100 * (k / exact - 1):+.2f} %")

# %% [markdown]
# ## Convergence
# Halfway bounce-back is exact for straight walls halfway between nodes, but on a staircase sphere
# the error falls only like 1/d; the interpolated walls follow the sphere and their error falls
# like 1/d^2 (the touching array c = 0.5236, with its sub-voxel gaps at the contacts, is the
# hardest case for both).

# %%
if args.plot:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 4), dpi=120)
    for c in args.fractions:
        for walls, style in (("halfway", "o--"), ("interpolated", "s-")):
            sel = [(d, abs(e) * 100) for cc, d, w, e in rows if cc == c and w == walls]
            ax.loglog(*zip(*sel), style, label=f"c = {c:g}, {walls}")
    ax.set_xlabel("sphere diameter [voxels]")
    ax.set_ylabel("|k / k_ZH - 1| [%]")
    ax.legend(fontsize=7)
    fig.tight_layout()
    Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.plot)
    print("figure:", args.plot)
