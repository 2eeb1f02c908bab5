"""Test set-up shared by the serial and the MPI suites.

Under ``mpirun -n 2`` every rank runs the same tests; an assertion that fails on
one rank only would leave the other waiting in the next collective, so MPI tests
use :func:`assert_collective`, and every test ends with a garbage collection and
a barrier (as DOLFINx's own conftest does).
"""

import gc
import sys
from pathlib import Path

import pytest
from mpi4py import MPI

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # the checkout, also when install.sh has not run
    sys.path.insert(0, str(ROOT))


def assert_collective(condition, message="", comm=MPI.COMM_WORLD):
    """Assert ``condition`` on every rank together: fails everywhere when it fails anywhere."""
    ok = comm.allreduce(bool(condition), op=MPI.LAND)
    ranks = comm.allgather(bool(condition))
    assert ok, f"{message} (failed on ranks {[r for r, c in enumerate(ranks) if not c]})"


@pytest.fixture(autouse=True)
def _collective_teardown():
    yield
    gc.collect()
    MPI.COMM_WORLD.barrier()


@pytest.fixture
def shared_tmp(tmp_path):
    """A temporary folder that is the same on every MPI rank (rank 0's ``tmp_path``)."""
    return Path(MPI.COMM_WORLD.bcast(str(tmp_path), root=0))


@pytest.fixture(scope="session")
def root():
    """The checkout's top folder."""
    return ROOT
