# ---
# jupyter:
#   jupytext:
#     text_representation:
#       format_name: percent
# ---

# %% [markdown]
# # Upscaling a field of cell tensors with mixed finite elements
#
# `multiscale.upscale.effective_permeability` solves Darcy's law on a box of unit cells, each
# with its own tensor (Raviart-Thomas flux, piecewise-constant pressure), and returns the
# effective tensor. Two checks a user can see:
#
# * **layers**: flow along layers gives the arithmetic mean, across them the harmonic mean,
#   exactly;
# * **a random field**: the effective value lies between the harmonic and arithmetic (Wiener)
#   bounds, near the geometric mean.
#
# ```
# mpirun -n 2 python3 demos/demo_upscaling.py
# ```

# %%
import argparse

import numpy as np
from mpi4py import MPI

from multiscale import DARCY
from multiscale._console import quiet_compilers
from multiscale.upscale import arithmetic_mean, effective_permeability, geometric_mean, harmonic_mean

quiet_compilers()  # one line instead of the FEM JIT's gcc log

parser = argparse.ArgumentParser()
parser.add_argument("--cells", type=int, default=6, help="cells per edge of the random field")
parser.add_argument("--sigma", type=float, default=1.0, help="log-normal spread of the random field")
args, _ = parser.parse_known_args()
rank = MPI.COMM_WORLD.rank

# %% [markdown]
# ## Layers along z: 1 D and 100 D alternating

# %%
k_layers = np.zeros((2, 2, 4, 3, 3))
for k in range(4):
    k_layers[:, :, k] = np.eye(3) * (1.0 if k % 2 else 100.0) * DARCY
layers = effective_permeability(k_layers, 1e-3)
values = np.array([1.0, 100.0])
if rank == 0:
    print(f"layers: k_xx = {layers.k_eff_darcy[0, 0]:.6g} D (arithmetic {values.mean():.6g}), "
          f"k_zz = {layers.k_eff_darcy[2, 2]:.6g} D (harmonic {1 / np.mean(1 / values):.6g})")

# %% [markdown]
# ## A log-normal random field of isotropic cells

# %%
rng = np.random.default_rng(7)
n = args.cells
k_random = np.exp(rng.normal(0, args.sigma, (n, n, n)))[..., None, None] * np.eye(3) * DARCY
field = effective_permeability(k_random, 1e-3, solver="iterative" if n > 10 else "direct")
if rank == 0:
    for name, tensor in (("harmonic", harmonic_mean(k_random)), ("geometric", geometric_mean(k_random)),
                         ("FEM", field.k_eff), ("arithmetic", arithmetic_mean(k_random))):
        print(f"{name:>10}: k_xx = {tensor[0, 0] / DARCY:.4g} D")
    print(f"{field.dofs} dofs, {field.solve_seconds:.2f} s")
