"""Permeability tensor of a voxel unit cell by the lattice Boltzmann method (paper eqs. 7-9).

D3Q19 two-relaxation-time (TRT) scheme with the "magic" parameter
Lambda = (tau+ - 1/2)(tau- - 1/2) = 3/16, halfway bounce-back at solid voxels,
a periodic cell driven by a body force (Guo forcing) and the linear (Stokes)
equilibrium.  With a fixed Lambda the steady Stokes solution, hence the
permeability, does not depend on tau, and Lambda = 3/16 puts the bounce-back
wall exactly halfway between nodes for plane Poiseuille flow.  Each load case j
(force along axis j) gives the column ``k[:, j] = mu <v> / (rho g_j)``, with
``<.>`` the superficial average over the whole cell (paper eq. 8).

With a level set of the wall (``wall_level``: the signed distance to the grains, or
a grey image minus its threshold) the solid links bounce back at the sub-voxel wall
instead, by Ginzburg's central linear interpolation (CLI), whose steady solution
also depends on Lambda only; on curved walls it is second-order accurate where the
voxel staircase is first order.

Only fluid nodes are stored (a neighbour-index table replaces the grid), in one array
that each time step rewrites in place (the AA pattern of Bailey et al. 2009), and
pore clusters that percolate in no direction are removed first: a load case
whose direction has no percolating path gets ``k[:, j] = 0`` exactly.

References
----------
Ginzburg, I., Verhaeghe, F. and d'Humieres, D. (2008), Two-relaxation-time lattice
Boltzmann scheme: about parametrization, velocity, pressure and mixed boundary
conditions, Commun. Comput. Phys. 3, 427-478.
Bailey, P., Myre, J., Walsh, S. D. C., Lilja, D. J. and Saar, M. O. (2009), Accelerating lattice
Boltzmann fluid flow simulations using graphics processors, Proc. ICPP 2009, 550-557 (the AA pattern).
Ginzburg, I. and d'Humieres, D. (2003), Multireflection boundary conditions for lattice
Boltzmann models, Phys. Rev. E 68, 066614 (the linear interpolations, CLI among them).
Guo, Z., Zheng, C. and Shi, B. (2002), Discrete lattice effects on the forcing term in
the lattice Boltzmann method, Phys. Rev. E 65, 046308.
Zick, A. A. and Homsy, G. M. (1982), Stokes flow through periodic arrays of spheres,
J. Fluid Mech. 115, 13-26.

Layout (private modules by job): ``_kernels`` (numba: lattice, tables, TRT steps, generated and
cached on disk by ``_cache``), ``_intrinsics`` (the steps' software prefetch), ``_solver`` (checks, time loop, :func:`permeability`),
``_distribute`` (cells over MPI ranks), ``_io`` (VTK), ``_plot`` (figures). The reference
geometries and validation cases (Zick & Homsy, slit) are in :mod:`multiscale.validation`, which
imports this package, never the reverse.
"""

from multiscale.lbm._distribute import permeability_cells
from multiscale.lbm._io import write_vtk
from multiscale.lbm._plot import plot_streamlines
from multiscale.lbm._solver import FLOAT32_TOL, PermeabilityResult, permeability

__all__ = ["PermeabilityResult", "permeability", "permeability_cells", "write_vtk", "plot_streamlines", "FLOAT32_TOL"]
