"""MPI helpers shared by the engine and the stages (a leaf: imports nothing of the package).

Under ``mpirun`` every rank runs the same program; work that only one rank should do (file
writes, a serial computation) goes through :func:`collective`, which runs it on rank 0 and gives
every rank its result -- or its exception, so that all ranks fail together instead of some
waiting forever in the next collective call.
"""

from __future__ import annotations

import time
from typing import Any, Callable

__all__ = ["world", "collective", "quiet_barrier", "allreduce_max", "gather_errors"]

#: Sleep between two polls of a waiting rank [s]: about 0.1 % of a core.
POLL = 0.05


def world() -> Any:
    """``mpi4py.MPI.COMM_WORLD`` (mpi4py is imported on first use).

    Returns
    -------
    mpi4py.MPI.Intracomm
        The world communicator (one rank outside ``mpirun``).
    """
    from mpi4py import MPI

    return MPI.COMM_WORLD


def quiet_barrier(comm: Any, poll: float = POLL) -> None:
    """A barrier whose waiting ranks sleep between polls of a non-blocking ``Ibarrier``.

    OpenMPI's blocking calls busy-poll: a rank waiting in ``bcast`` or ``barrier`` burns a whole core
    (measured 41 % of a core on 2 cores beside LIGGGHTS; with this barrier 0.2 %).

    Parameters
    ----------
    comm : mpi4py communicator
        The ranks that meet; a one-rank communicator returns at once.
    poll : float
        Sleep between two tests of the barrier [s].
    """
    if comm.size == 1:
        return
    request = comm.Ibarrier()
    while not request.Test():
        time.sleep(poll)


def collective(comm: Any, fn: Callable[[], Any]) -> Any:
    """Run ``fn`` on rank 0 and broadcast its result, re-raising its error on every rank.

    The other ranks wait in :func:`quiet_barrier` (sleeping, not spinning) until rank 0 is done.

    Parameters
    ----------
    comm : mpi4py communicator
    fn : callable
        Called without arguments on rank 0 only; its result must pickle.

    Returns
    -------
    object
        ``fn()``'s result, on every rank.

    Raises
    ------
    Exception
        The exception ``fn`` raised, on every rank.
    """
    result, error = None, None
    if comm.rank == 0:
        try:
            result = fn()
        except Exception as exc:  # noqa: BLE001 - re-raised on all ranks below
            error = exc
    quiet_barrier(comm)
    result, error = comm.bcast((result, error), root=0)
    if error is not None:
        raise error
    return result


def allreduce_max(comm: Any, value: float) -> float:
    """The largest of ``value`` over the ranks of ``comm``.

    Parameters
    ----------
    comm : mpi4py communicator
        The ranks; every one of them must call this.
    value : float
        This rank's value.

    Returns
    -------
    float
        The maximum over all ranks, on every rank.
    """
    from mpi4py import MPI

    return comm.allreduce(value, op=MPI.MAX)


def gather_errors(comm: Any, error: BaseException | None) -> list[str | None]:
    """Every rank's error as ``"Type: message"`` (``None`` where a rank had none), on every rank.

    Parameters
    ----------
    comm : mpi4py communicator
        The ranks; every one of them must call this.
    error : BaseException or None
        This rank's error, or ``None``.

    Returns
    -------
    list of str or None
        One entry per rank, in rank order.
    """
    return comm.allgather(None if error is None else f"{type(error).__name__}: {error}")
