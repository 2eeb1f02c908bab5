"""Finite-element upscaling of unit-cell permeability tensors (paper eq. 10, White et al. 2006).

The specimen is a box made of ``nx x ny x nz`` unit cells, each with a uniform
permeability tensor K.  A mixed Darcy problem -- flux u in Raviart-Thomas RT1,
pressure p in DG0, mu = 1 --

    (K^-1 u, v) - (p, div v) = -<p_D, v.n>_Gamma_D ,     (div u, q) = 0,

is solved on a gmsh tetrahedral mesh aligned with the cells (``refine`` elements
per cell edge), and the effective tensor follows from the volume-averaged flux.
The boundary condition ``bc`` decides what the three load cases give:

* ``"no-flow"`` (the paper's, a permeameter): a pressure drop along axis j, u.n = 0 on
  the four other faces (essential on the RT space). Gives the diagonal only,
  k_jj = <u_j> L_j / dp (the paper's normal/parallel values); each k_jj lies within the
  Wiener bounds (harmonic <= k_jj <= arithmetic) and is exact across and along layers.
* ``"linear"``: p = -G.x on the whole boundary for G = e_1, e_2, e_3. Gives the full tensor
  from k_eff G = <u>; exact for a homogeneous K, but the imposed linear pressure on the side
  faces short-circuits layers, so it over-estimates flow across them.
* ``"periodic"``: p = -G.x + p' with the flux u and the fluctuation p' periodic on opposite
  faces (dolfinx_mpc multi-point constraints), the mean gradient -G imposed. Gives the full
  tensor k_eff G = <u>, exact for a periodic medium of which the box is one period (the
  homogeneous and the layered cases, any full SPD tensors). It is the usual choice for a
  full tensor (Durlofsky 1991; Renard & de Marsily 1997) and the one OPM's upscaler
  ``upscale_perm`` offers as ``-bc p`` beside ``f`` (fixed, its default) and ``l`` (linear).

Only this package touches dolfinx. Private modules by job: ``_tensors`` (input checks,
means, Kozeny-Carman), ``_mesh`` (gmsh), ``_periodic`` (the constraint), ``_solver`` (the
mixed solve), ``_io`` (XDMF), ``_validation`` (exact reference fields and the
``validate`` cases, which import the numerics, never the reverse).

References
----------
White, J. A., Borja, R. I. and Fredrich, J. T. (2006), Calculating the effective
permeability of sandstone with multiscale lattice Boltzmann/finite element simulations,
Acta Geotechnica 1, 195-209.
Boffi, D., Brezzi, F. and Fortin, M. (2013), Mixed Finite Element Methods and
Applications, Springer, ch. 7 (RT-DG0 for Darcy).
Durlofsky, L. J. (1991), Numerical calculation of equivalent grid block permeability tensors
for heterogeneous porous media, Water Resources Research 27, 699-708.
Renard, P. and de Marsily, G. (1997), Calculating equivalent permeability: a review,
Advances in Water Resources 20, 253-278.
OPM (2022), upscale_perm(1): "-bc  Which boundary conditions to use. Possible values are
p (periodic), f (fixed) or l (linear)", opm-upscaling, https://github.com/OPM/opm-upscaling.
"""

from multiscale.upscale._mesh import FACE_TAGS
from multiscale.upscale._solver import (BOUNDARY_CONDITIONS, CELL_ASPECT_LIMIT, CELL_SIZE_RANGE, ITERATIVE_RTOL,
                                        MAX_ELEMENTS, MAX_PERMEABILITY, MIN_EIGENVALUE_RATIO, MIN_PERMEABILITY,
                                        RESIDUAL_LIMIT, SOLVERS, UpscaleResult, effective_permeability)
from multiscale.upscale._tensors import (arithmetic_mean, averages_table, check_tensors, geometric_mean,
                                         harmonic_mean, kozeny_carman)

__all__ = ["UpscaleResult", "effective_permeability", "arithmetic_mean", "harmonic_mean", "geometric_mean",
           "kozeny_carman", "check_tensors", "averages_table", "BOUNDARY_CONDITIONS", "SOLVERS", "ITERATIVE_RTOL",
           "CELL_SIZE_RANGE", "CELL_ASPECT_LIMIT", "MIN_EIGENVALUE_RATIO", "MIN_PERMEABILITY", "MAX_PERMEABILITY",
           "MAX_ELEMENTS", "RESIDUAL_LIMIT"]
