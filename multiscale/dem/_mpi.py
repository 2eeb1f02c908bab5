"""MPI helpers of the DEM stage: the ranks LIGGGHTS runs on, and waiting without spinning.

OpenMPI's blocking calls (``bcast``, ``barrier``) busy-poll: a rank waiting in one burns a whole
core. Ranks that wait for LIGGGHTS or for rank 0's file work poll a non-blocking barrier
(``Ibarrier``) with a sleep instead.
"""

from __future__ import annotations

import logging
from typing import Any

from multiscale.errors import InputDataError
from multiscale.mpi import collective, quiet_barrier, world

__all__ = ["quiet_barrier", "on_root", "check_ranks", "effective_ranks", "dem_communicator", "world"]

log = logging.getLogger(__name__)

#: Run on rank 0 while the other ranks sleep; its result (or its error) on every rank.
on_root = collective


def check_ranks(size: int, wanted: int) -> int:
    """``wanted`` (``run.dem_ranks``) as an int, refused above the job's ``size`` ranks.

    Parameters
    ----------
    size : int
        The job's ranks.
    wanted : int
        ``run.dem_ranks``.

    Returns
    -------
    int
        ``wanted``.

    Raises
    ------
    InputDataError
        ``wanted > size``: LIGGGHTS on fewer ranks would make another packing under the scene's
        input hash.

    Examples
    --------
    >>> check_ranks(2, 2)
    2
    """
    wanted = int(wanted)
    if wanted > size:
        raise InputDataError(
            f"run.dem_ranks = {wanted}: this job has {size} rank(s), and LIGGGHTS on fewer ranks would make "
            f"another packing than the scene's (the DEM is not bit-reproducible across rank counts). Hint: start "
            f"the same command as mpirun -n {wanted} python3 -m multiscale ..., or set run.dem_ranks = {size} "
            "in a copy of the scene")
    return wanted


def effective_ranks(comm: Any, wanted: int) -> int:
    """The ranks LIGGGHTS runs on in this job: ``run.dem_ranks``, which the job must hold; rank 0 says
    in one line when the job is larger or a single rank.

    LIGGGHTS is not bit-reproducible across rank counts, and the count is part of the DEM's input
    hash, so fewer ranks than ``run.dem_ranks`` (another packing, filed under the scene's count) are
    refused, not run.

    Parameters
    ----------
    comm : mpi4py.MPI.Comm
        The job's communicator (only its ``size`` and ``rank`` are read).
    wanted : int
        The ranks asked for (``run.dem_ranks``, >= 1).

    Returns
    -------
    int
        ``wanted``.

    Raises
    ------
    InputDataError
        ``wanted`` above ``comm.size`` (on every rank alike).

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> effective_ranks(SimpleNamespace(size=4, rank=1), 2)
    2
    """
    wanted = check_ranks(comm.size, wanted)
    if comm.rank == 0 and comm.size == 1:
        log.info("DEM: LIGGGHTS runs in this process on 1 rank (run.dem_ranks = 1); to use N ranks set "
                 "run.dem_ranks = N in a copy of the scene and start the run as: mpirun -n N python3 -m multiscale "
                 "run ...")
    elif comm.rank == 0 and wanted < comm.size:  # the other ranks wait for the DEM: say why
        log.info("DEM: LIGGGHTS runs on %d of the job's %d ranks (run.dem_ranks = %d; the others wait, and "
                 "the LBM and FEM use them all). Hint: set run.dem_ranks = %d in a copy of the scene to run the "
                 "DEM on all of them (another packing: LIGGGHTS differs across rank counts)",
                 wanted, comm.size, wanted, comm.size)
    return wanted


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
