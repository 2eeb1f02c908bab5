"""Many unit cells over the MPI ranks: :func:`permeability_cells`."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from multiscale.lbm._solver import PermeabilityResult, permeability

__all__ = ["permeability_cells"]


def permeability_cells(images: Sequence[np.ndarray], voxel_size: float, *, comm=None,
                       wall_levels: Sequence[np.ndarray] | None = None, **kwargs) -> list[PermeabilityResult]:
    """:func:`~multiscale.lbm.permeability` of many independent unit cells, spread over the ranks of ``comm``.

    Cell i runs on rank ``i % size`` (numba threads inside each rank); every rank returns
    the full list, in order.  Results do not depend on the number of ranks.  Collective.

    Parameters
    ----------
    images : sequence of ndarray of bool
        The cells' solid masks (``True`` = solid).
    voxel_size : float
        Voxel edge [m], the same for every cell.
    comm : mpi4py communicator, optional
        Default ``MPI.COMM_WORLD``.
    wall_levels : sequence of ndarray, optional
        Each cell's ``wall_level`` (sub-voxel walls); one per image.
    **kwargs
        Passed to :func:`~multiscale.lbm.permeability`.

    Returns
    -------
    list of PermeabilityResult
        One per image, in order, on every rank.

    Raises
    ------
    ValueError
        On every rank, with the first failing cell's index and error, or when ``wall_levels``
        and ``images`` differ in length.
    """
    if wall_levels is not None and len(wall_levels) != len(images):
        raise ValueError(f"wall_levels: {len(wall_levels)} level sets for {len(images)} images")
    if comm is None:
        from mpi4py import MPI

        comm = MPI.COMM_WORLD
    from multiscale._console import progress
    from multiscale.mpi import quiet_barrier

    mine = {}
    error = None
    for i in progress(range(comm.rank, len(images), comm.size), "lbm cells", disable=comm.rank != 0):
        try:
            level = None if wall_levels is None else wall_levels[i]
            mine[i] = permeability(images[i], voxel_size, wall_level=level, **kwargs)
        except Exception as exc:  # noqa: BLE001 - raised on every rank below
            error = f"cell {i}: {type(exc).__name__}: {exc}"
            break
    quiet_barrier(comm)  # a rank done first sleeps here instead of spinning in the allgather
    errors = [e for e in comm.allgather(error) if e]
    if errors:
        raise ValueError(errors[0])
    merged = {}
    for part in comm.allgather(mine):
        merged.update(part)
    return [merged[i] for i in range(len(images))]
