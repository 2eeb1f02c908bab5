"""MPI helpers of the DEM stage: the ranks LIGGGHTS runs on, and waiting without spinning.

OpenMPI's blocking calls (``bcast``, ``barrier``) busy-poll: a rank waiting in one burns a whole
core. Ranks that wait for LIGGGHTS or for rank 0's file work poll a non-blocking barrier
(``Ibarrier``) with a sleep instead.
"""

from __future__ import annotations

import logging
from typing import Any

from multiscale.mpi import collective, quiet_barrier, world

__all__ = ["quiet_barrier", "on_root", "effective_ranks", "dem_communicator", "world"]

log = logging.getLogger(__name__)

#: Run on rank 0 while the other ranks sleep; its result (or its error) on every rank.
on_root = collective


def effective_ranks(comm: Any, wanted: int) -> int:
    """``run.dem_ranks`` capped at the job's size; rank 0 says in one line what it chose.

    Parameters
    ----------
    comm : mpi4py.MPI.Comm
        The job's communicator (only its ``size`` and ``rank`` are read).
    wanted : int
        The ranks asked for (``run.dem_ranks``).

    Returns
    -------
    int
        ``wanted`` clipped to ``1 .. comm.size``.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> job = SimpleNamespace(size=4, rank=1)
    >>> effective_ranks(job, 8), effective_ranks(job, 2), effective_ranks(job, 0)
    (4, 2, 1)
    """
    ranks = max(1, min(int(wanted), comm.size))
    if comm.rank == 0 and comm.size == 1:
        log.info("DEM: LIGGGHTS runs in this process on 1 rank (run.dem_ranks = %d); to use N ranks set "
                 "run.dem_ranks = N and start the run as: mpirun -n N python3 -m multiscale run ...", wanted)
    elif comm.rank == 0 and wanted > comm.size:
        log.info("DEM: run.dem_ranks = %d is more than the job's %d ranks: LIGGGHTS runs on %d", wanted,
                 comm.size, ranks)
    elif comm.rank == 0 and wanted < comm.size:  # the other ranks wait for the DEM: say why
        log.info("DEM: LIGGGHTS runs on %d of the job's %d ranks (run.dem_ranks = %d; the others wait, and "
                 "the LBM and FEM use them all). Hint: run.dem_ranks = %d in a copy of the scene for all",
                 ranks, comm.size, wanted, comm.size)
    return ranks


def dem_communicator(comm: Any, ranks: int) -> Any:
    """The first ``ranks`` ranks of ``comm`` as a new communicator, ``None`` on the ranks left out
    (collective over ``comm``; free it after use).

    Parameters
    ----------
    comm : mpi4py.MPI.Comm
        The communicator to split.
    ranks : int
        How many of its first ranks LIGGGHTS runs on.

    Returns
    -------
    mpi4py.MPI.Comm or None
        The sub-communicator on ranks ``0 .. ranks - 1``, ``None`` on the others.
    """
    sub = comm.Split(0 if comm.rank < ranks else 1, comm.rank)
    if comm.rank >= ranks:
        sub.Free()
        return None
    return sub
