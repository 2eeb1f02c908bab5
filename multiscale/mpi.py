"""MPI helpers shared by the engine and the stages (a leaf: imports nothing of the package).

Under ``mpirun`` every rank runs the same program; work that only one rank should do (file
writes, a serial computation) goes through :func:`collective`, which runs it on rank 0 and gives
every rank its result -- or its exception, so that all ranks fail together instead of some
waiting forever in the next collective call.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Iterable

__all__ = ["world", "collective", "round_robin", "quiet_barrier", "allreduce_max", "gather_errors"]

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


def round_robin(comm: Any, n: int, work: Callable[[int], Any], *, root: int | None = None,
                loop: Callable[[range], Iterable[int]] | None = None) -> list | None:
    """``work(k)`` for k = 0 .. n-1, item k on rank ``k % size``; the results in order.

    A rank stops at its first error; after every rank is done (those done first sleep in
    :func:`quiet_barrier`) the error of the lowest such rank is raised on every rank, so that no
    rank waits forever in a later collective call.

    Parameters
    ----------
    comm : mpi4py communicator
        The ranks; every one of them must call this.
    n : int
        Number of items.
    work : callable
        ``work(k)`` computes item k on the rank that owns it; its result and its errors must pickle.
    root : int, optional
        The rank that gets the results (the others get ``None``); every rank by default.
    loop : callable, optional
        Wraps this rank's ``range`` of items, e.g. in a progress bar.

    Returns
    -------
    list or None
        ``[work(0), ..., work(n - 1)]`` on every rank, or on ``root`` only.

    Raises
    ------
    Exception
        The first error ``work`` raised (lowest rank), on every rank.

    Examples
    --------
    >>> class One:  # a one-rank communicator
    ...     rank, size = 0, 1
    ...     def allgather(self, value):
    ...         return [value]
    >>> round_robin(One(), 3, lambda k: k * k)
    [0, 1, 4]
    """
    mine, error = {}, None
    items = range(comm.rank, n, comm.size)
    for k in items if loop is None else loop(items):
        try:
            mine[k] = work(k)
        except Exception as exc:  # noqa: BLE001 - raised on every rank below
            error = exc
            break
    quiet_barrier(comm)  # ranks done first sleep here instead of spinning in the gather
    first = next((e for e in comm.allgather(error) if e is not None), None)
    if first is not None:
        raise first
    if root is None:
        parts = comm.allgather(mine)
    else:
        parts = comm.gather(mine, root=root)
        if comm.rank != root:
            return None
    merged = {k: v for part in parts for k, v in part.items()}
    return [merged[k] for k in range(n)]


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
