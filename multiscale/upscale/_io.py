"""XDMF output of one upscaling load case (pressure, flux and permeability, for ParaView)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["XdmfLoads", "check_h5"]


def check_h5(path) -> None:
    """Refuse an XDMF ``path`` whose ``.h5`` beside it cannot be created, before HDF5 tries (its refusal
    prints a page of HDF5-DIAG lines): opened for appending (no byte written) and, where it was not
    there, removed again, so that a later refusal of the other arguments leaves no file. Every rank
    opens it, so on a shared folder every rank refuses alike.

    Parameters
    ----------
    path : str or Path
        The ``.xdmf`` file; its data file is the same name with ``.h5``.

    Raises
    ------
    ValueError
        One line naming the ``.h5`` file and why it cannot be created.
    """
    h5 = Path(path).with_suffix(".h5")
    existed = h5.exists()
    try:
        with open(h5, "ab"):
            pass
        if not existed:
            h5.unlink(missing_ok=True)  # another rank may have removed it first
    except OSError as exc:
        raise ValueError(f"xdmf = {str(path)!r}: its data file '{h5}' cannot be created ({exc.strerror or exc}). "
                         "Hint: write into a folder of your own") from None


class XdmfLoads:
    """XDMF output of the three load cases of one upscaling, for ParaView.

    One file holds the mesh, the permeability ``permeability_m2`` [m^2] (written once) and, for each
    load case, the pressure ``pressure_Pa`` [Pa] and the cell-mean flux ``flux_m_per_s`` [m/s] as a
    time series whose "time" is the load case: 0, 1, 2 = the mean pressure gradient along x, y, z
    (ParaView's time slider steps through them). Units are in the names, so that ParaView shows them.

    Parameters
    ----------
    path : str or Path
        The ``.xdmf`` file (an ``.h5`` file is written beside it).
    mesh : dolfinx.mesh.Mesh
    kinv_fn : dolfinx.fem.Function
        The DG0 tensor field (K / k_ref)^-1.
    k_ref : float
        The scale [m^2] the problem was solved in; flux and K are written in SI units.
    comm : mpi4py communicator
        Collective.
    origin : array_like (3,)
        Offset [m] of the written mesh (the box's corner in the caller's frame). The mesh is moved for
        the write only and then given back its coordinates exactly, so the solves never see it.
    """

    def __init__(self, path, mesh, kinv_fn, k_ref: float, comm: Any, origin=(0.0, 0.0, 0.0)) -> None:
        from dolfinx import fem
        from dolfinx.io import XDMFFile

        self.mesh, self.k_ref = mesh, k_ref
        self.file = XDMFFile(comm, str(path), "w")
        x = mesh.geometry.x
        kept = x.copy()  # x + o - o need not be x in floating point: the copy is
        x[:, :3] += np.asarray(origin, dtype=float)
        try:
            self.file.write_mesh(mesh)
        finally:
            x[:] = kept
        perm = fem.Function(kinv_fn.function_space, name="permeability_m2")
        values = kinv_fn.x.array.reshape(-1, 3, 3)
        perm.x.array[:] = (np.linalg.inv(values) * k_ref).reshape(-1)
        self.file.write_function(perm, 0.0)

    def write(self, solution, axis: int, gradient: np.ndarray | None = None) -> None:
        """Write load case ``axis`` (the mixed flux/pressure ``solution``, solved for K / k_ref). For a
        periodic solve ``gradient`` is the imposed mean gradient G [Pa/m]: the pressure written is then
        the total p = -G.x + p' (at the cell midpoints) instead of the periodic fluctuation p'.

        Parameters
        ----------
        solution : dolfinx.fem.Function
            The mixed (flux, pressure) solution of the problem scaled by ``k_ref``.
        axis : int
            Load case 0, 1 or 2 (the direction of the mean gradient); the "time" of its step.
        gradient : ndarray (3,), optional
            The mean pressure gradient G [Pa/m] of a periodic solve, ``None`` otherwise.
        """
        import ufl
        from dolfinx import fem

        tet = self.mesh.ufl_cell()
        flux = fem.Function(fem.FunctionSpace(self.mesh, ufl.VectorElement("DG", tet, 0)), name="flux_m_per_s")
        flux.interpolate(fem.Expression(solution.sub(0) * self.k_ref,
                                        flux.function_space.element.interpolation_points()))
        pressure = solution.sub(1).collapse()
        pressure.name = "pressure_Pa"
        if gradient is not None:
            mean = fem.Function(pressure.function_space)
            mean.interpolate(lambda x: -np.asarray(gradient, float) @ x)
            pressure.x.array[:] += mean.x.array
        self.file.write_function(pressure, float(axis))
        self.file.write_function(flux, float(axis))

    def close(self) -> None:
        """Close the XDMF file (collective); call it once after the last :meth:`write`."""
        self.file.close()
