"""XDMF output of one upscaling load case (pressure, flux and permeability, for ParaView)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["write_xdmf"]


def write_xdmf(path, mesh, solution, kinv_fn, k_ref: float, comm: Any, gradient: np.ndarray | None = None) -> None:
    """Write the pressure [Pa], the cell-mean flux [m/s] and K [m^2] of a solved load case.

    Parameters
    ----------
    path : str or Path
        The ``.xdmf`` file (an ``.h5`` file is written beside it).
    mesh : dolfinx.mesh.Mesh
    solution : dolfinx.fem.Function
        The mixed (flux, pressure) solution, solved for K / ``k_ref``.
    kinv_fn : dolfinx.fem.Function
        The DG0 tensor field (K / k_ref)^-1.
    k_ref : float
        The scale [m^2] the problem was solved in; flux and K are written in SI units.
    comm : mpi4py communicator
        Collective.
    gradient : ndarray (3,), optional
        For a periodic solve, the imposed mean gradient G [Pa/m]: the pressure written is the total
        p = -G.x + p' (at the cell midpoints) instead of the periodic fluctuation p'.
    """
    import ufl
    from dolfinx import fem
    from dolfinx.io import XDMFFile

    tet = mesh.ufl_cell()
    flux = fem.Function(fem.FunctionSpace(mesh, ufl.VectorElement("DG", tet, 0)), name="flux")
    flux.interpolate(fem.Expression(solution.sub(0) * k_ref, flux.function_space.element.interpolation_points()))
    pressure = solution.sub(1).collapse()
    pressure.name = "pressure"
    if gradient is not None:
        mean = fem.Function(pressure.function_space)
        mean.interpolate(lambda x: -np.asarray(gradient, float) @ x)
        pressure.x.array[:] += mean.x.array
    perm = fem.Function(kinv_fn.function_space, name="permeability")
    values = kinv_fn.x.array.reshape(-1, 3, 3)
    perm.x.array[:] = (np.linalg.inv(values) * k_ref).reshape(-1)
    with XDMFFile(comm, str(path), "w") as f:
        f.write_mesh(mesh)
        f.write_function(pressure)
        f.write_function(flux)
        f.write_function(perm)
