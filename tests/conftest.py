"""Test set-up shared by the serial and the MPI suites.

Under ``mpirun -n 2`` every rank runs the same tests; an assertion that fails on
one rank only would leave the other waiting in the next collective, so MPI tests
use :func:`assert_collective`, and every test ends with a garbage collection and
a barrier (as DOLFINx's own conftest does).
"""

import gc
import os
import shutil
import subprocess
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


def cli(*args, cwd=None, env=None, umask=None):
    """``python3 -m multiscale ARGS`` as a user runs it, from the checkout (or ``cwd``); the finished
    process, its output captured."""
    return subprocess.run([sys.executable, "-m", "multiscale", *args], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}, cwd=cwd or ROOT, timeout=600,
                          preexec_fn=None if umask is None else lambda: os.umask(umask))


@pytest.fixture(scope="session")
def tiny_dem_run(tmp_path_factory):
    """A run folder whose DEM stage is the tiny scene's, run once per session as a user runs it
    (``python3 -m multiscale run scenes/tiny.toml --stages dem``, one LIGGGHTS rank, about a minute):
    the tests that need a finished tiny DEM share it. Read it, or copy it with :func:`copy_run`
    before changing it."""
    out = tmp_path_factory.mktemp("tiny_dem") / "run"
    done = cli("run", "scenes/tiny.toml", "--out", str(out), "--stages", "dem")
    assert done.returncode == 0, done.stderr[-3000:]
    return out


def copy_run(run: Path, to: Path) -> Path:
    """A copy of the run folder ``run`` at ``to`` (times kept: a finished stage stays finished)."""
    shutil.copytree(run, to, symlinks=True)
    return to


def pytest_collection_modifyitems(config, items):
    """``make test`` runs the serial suite on two pytest-xdist workers (``--dist loadgroup``): the
    tests that read the session's tiny DEM go to one of them, so that it is run once."""
    for item in items:
        if "tiny_dem_run" in item.fixturenames:
            item.add_marker(pytest.mark.xdist_group("tiny_dem"))
