"""Many unit cells over the MPI ranks: :func:`permeability_cells`."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from multiscale._checks import brief, check_sequence
from multiscale.lbm._solver import PermeabilityResult, permeability

__all__ = ["permeability_cells"]


def _check_sequence(name: str, value) -> None:
    check_sequence(name, value, "a sequence of 3-D arrays, one per cell", "pass a list, e.g. [solid] for one cell",
                   width=60)


def permeability_cells(images: Sequence[np.ndarray], voxel_size: float, *, comm=None,
                       wall_levels: Sequence[np.ndarray] | None = None, keep: Sequence[int] = (),
                       **kwargs) -> list[PermeabilityResult]:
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
    keep : sequence of int
        Indices of the images whose velocity fields are kept (``keep_velocity`` for those alone),
        e.g. the cells a figure shows: their flows need no second solve.
    **kwargs
        Passed to :func:`~multiscale.lbm.permeability`.

    Returns
    -------
    list of PermeabilityResult
        One per image, in order, on every rank.

    Raises
    ------
    ValueError
        On every rank, with the first failing cell's index and error; when ``images`` or
        ``wall_levels`` is not a sequence, when they differ in length, or when ``keep`` is not a
        sequence of ints naming images.
    """
    _check_sequence("images", images)
    if wall_levels is not None:
        _check_sequence("wall_levels", wall_levels)
    if wall_levels is not None and len(wall_levels) != len(images):
        raise ValueError(f"wall_levels: {len(wall_levels)} level sets for {len(images)} images")
    indices = list(keep) if np.iterable(keep) and not isinstance(keep, (str, bytes)) else [None]
    if any(isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)) for i in indices):
        raise ValueError(f"keep = {brief(keep, 60)}: must be a sequence of int indices of images. Hint: e.g. [0] keeps "
                         "the first cell's velocity field")
    keep = {int(i) for i in indices}
    if any(not 0 <= i < len(images) for i in keep):
        raise ValueError(f"keep = {sorted(keep)}: indices must lie in [0, {len(images)}) (one per image)")
    if keep and "keep_velocity" in kwargs:
        raise ValueError("keep and keep_velocity: pass one (keep_velocity keeps every image's field)")
    if comm is None:
        from mpi4py import MPI

        comm = MPI.COMM_WORLD
    from multiscale._console import progress
    from multiscale.lbm._kernels import compile_jobs
    from multiscale.mpi import round_robin

    # on a fresh kernel cache each rank compiles some kernels and loads the others' from disk
    precision = kwargs.get("precision", "float64")
    if precision in ("float64", "float32"):  # others fail in permeability, named by their cell
        # the lbm stage passes one None per cell for halfway walls: those solve with the plain step
        interpolated = wall_levels is not None and any(level is not None for level in wall_levels)
        jobs = compile_jobs(precision, interpolated)
        round_robin(comm, len(jobs), lambda i: jobs[i]())

    def solve(i: int) -> PermeabilityResult:
        try:
            level = None if wall_levels is None else wall_levels[i]
            kept = {"keep_velocity": True} if i in keep else {}
            return permeability(images[i], voxel_size, wall_level=level, **kept, **kwargs)
        except Exception as exc:  # noqa: BLE001 - named by its cell, raised on every rank
            raise ValueError(f"cell {i}: {type(exc).__name__}: {exc}") from None

    return round_robin(comm, len(images), solve,
                       loop=lambda items: progress(items, "lbm cells", disable=comm.rank != 0))
