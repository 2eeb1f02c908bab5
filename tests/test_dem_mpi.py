"""LIGGGHTS in this process on the job's MPI ranks (run under ``mpirun -n 2``; collective tests).

The in-process engine must give the subprocess engine's results at the same rank count, bit for
bit: both run the same library code with the same processor grid. Across rank counts LIGGGHTS is
not bit-reproducible (the domain decomposition changes the order of the force sums); the tests
measure by how much the results of one and two ranks differ.
"""

import json
import resource
import time

import numpy as np
import pytest
from mpi4py import MPI

from multiscale import pipeline, scene
from multiscale.dem.stage import load_snapshot

from conftest import ROOT, assert_collective
from test_dem import _small_scene, check_read_back, read_back, run_engine

pytestmark = pytest.mark.mpi

COMM = MPI.COMM_WORLD
#: A 200-grain specimen 1.5 times taller than wide, sheared to 2 %: the smallest that loads.
GRAINS = 200


def _cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


@pytest.fixture(scope="module")
def small_runs(tmp_path_factory):
    """The 200-grain scene to 2 % strain: in this process on 2 ranks, as a nested ``mpirun -n 2``,
    and in this process on rank 0 alone (rank 1 waiting; its CPU time measured)."""
    tmp = COMM.bcast(str(tmp_path_factory.mktemp("small_mpi")) if COMM.rank == 0 else None)
    from pathlib import Path

    tmp = Path(tmp)
    s = COMM.bcast(_small_scene(tmp, grains=GRAINS) if COMM.rank == 0 else None)
    two = run_engine("library", s, tmp / "library2", 2)
    nested = run_engine("subprocess", s, tmp / "subprocess2", 2)
    wall, cpu = time.perf_counter(), _cpu_seconds()
    one = run_engine("library", s, tmp / "library1", 1)
    waiting = (_cpu_seconds() - cpu) / (time.perf_counter() - wall)
    return s, tmp, two, nested, one, waiting


def test_two_ranks_in_process_equal_a_nested_mpirun(small_runs):
    s, tmp, two, nested, _, _ = small_runs
    same = True
    if COMM.rank == 0:
        a, b = tmp / "library2", tmp / "subprocess2"
        same = json.loads((a / "curves.json").read_text()) == json.loads((b / "curves.json").read_text())
        for strain in s.loading.snapshot_strains:
            (pa, ca), (pb, cb) = load_snapshot(a, strain), load_snapshot(b, strain)
            same &= all(np.array_equal(getattr(pa, f), getattr(pb, f)) for f in ("ids", "x", "omega", "rotation"))
            same &= np.array_equal(ca.force, cb.force)
    assert_collective(same and two["ranks"] == nested["ranks"] == 2, "in-process and nested mpirun differ at 2 ranks")
    assert_collective(two == COMM.bcast(two), "every rank returns rank 0's summary")


def test_one_and_two_ranks_differ_only_by_the_decomposition(small_runs):
    """Not bit-reproducible across rank counts: the decomposition reorders the force sums and the
    grain dynamics amplify the round-off. Measured here (200 grains, 2 %): consolidated porosity
    1.0e-3 apart, peak stress ratio 11 % apart (a 200-grain specimen's stress ratio fluctuates by
    that much; tiny's 1,500 grains agree within 2 %, test_dem.py). Bounds: 5 and 2.3 times those."""
    _, _, two, _, one, _ = small_runs
    porosity = abs(two["consolidated_porosity"] - one["consolidated_porosity"])
    peak = abs(two["peak_stress_ratio"] / one["peak_stress_ratio"] - 1)
    if COMM.rank == 0:
        print(f"1 vs 2 ranks: porosity {porosity:.2e}, peak stress ratio {peak:.2e} (relative)")
    assert_collective(porosity <= 5e-3 and peak <= 0.25, f"porosity {porosity:.3g}, peak ratio {peak:.3g}")
    assert_collective(one["ranks"] == 1 and two["ranks"] == 2, "rank counts in the summary")


def test_waiting_rank_sleeps(small_runs):
    """Rank 1 waits while LIGGGHTS runs on rank 0 alone: under 20 % of a core (OpenMPI's blocking
    bcast would spin at 100 %). Under 5 % on a quiet machine; 5.9 % was seen with another job on
    the same two cores, so the bound leaves room for load and still tells sleeping from spinning."""
    waiting = small_runs[-1]
    assert_collective(COMM.rank == 0 or waiting < 0.2, f"rank {COMM.rank} used {100 * waiting:.1f} % of a core")


def test_atoms_and_contacts_gathered_from_two_ranks(small_runs, shared_tmp):
    s, tmp, _, _, _, _ = small_runs
    result = read_back(COMM, s, tmp / "library2" / "pack" / "packed.data", shared_tmp)
    ok, message = True, ""
    if COMM.rank == 0:
        try:
            check_read_back(result, GRAINS)
        except AssertionError as exc:
            ok, message = False, str(exc)
    assert_collective(ok and (COMM.rank == 0 or result is None), message)


def test_tiny_pipeline_dem_to_report(shared_tmp):
    """The whole pipeline under ``mpirun -n 2``: the DEM in this process on both ranks (tiny with
    run.dem_ranks = 2), the cells and the topology's snapshots over both ranks, dolfinx on both,
    one report. The topology's files are those of one rank alone, the LBM's cells the same bits as one
    rank's, the FEM's k within MUMPS's rounding of one rank's."""
    import dataclasses

    s = scene.load(ROOT / "scenes" / "tiny.toml")
    s = dataclasses.replace(s, run=dataclasses.replace(s.run, dem_ranks=2))
    run = shared_tmp / "run"
    report = pipeline.run(s, run)
    ok = all(report[name]["action"] == "run" for name in s.run.stages)
    message = f"pipeline report {report}, or topology, LBM or FEM results that differ from one rank's"
    if COMM.rank == 0:
        try:  # rank 0 alone: an error here must fail the test on both ranks, not leave rank 1 waiting
            ok &= _matches_one_rank(s, run, shared_tmp / "one_rank")
        except Exception as exc:  # noqa: BLE001 - reported through assert_collective
            ok, message = False, repr(exc)
    assert_collective(ok, message)


def _matches_one_rank(s, run, alone) -> bool:
    """The two-rank run's report line, and its topology, LBM and FEM results against one rank's reruns."""
    from multiscale.lbm.stage import lbm_stage
    from multiscale.topology.stage import topology_stage
    from multiscale.upscale.stage import upscale_stage

    ok = bool(json.loads((run / "report" / "results.json").read_text()))
    # the report says how well the servo held the normal stress (the summary's largest stray)
    stray = json.loads((run / "dem" / "summary.json").read_text())["normal_stress_max_rel_dev"]
    ok &= f"the platen stress within {stray:.1%} of the normal stress" in (run / "report" / "report.md").read_text()
    for name in ("topology", "lbm", "upscale"):
        (alone / name).mkdir(parents=True)
    topology_stage(s, alone / "topology", run / "cells", run / "dem", comm=MPI.COMM_SELF)
    for name in ["topology.json"] + [p.name for p in (run / "topology").glob("cheeger_*.json")]:
        ok &= json.loads((alone / "topology" / name).read_text()) == json.loads((run / "topology" / name).read_text())
    lbm_stage(s, alone / "lbm", run / "cells", MPI.COMM_SELF)
    upscale_stage(s, alone / "upscale", run / "cells", alone / "lbm", MPI.COMM_SELF)
    cells = lambda folder: [[c["k"] for c in snap["cells"]]  # noqa: E731
                            for snap in json.loads((folder / "lbm.json").read_text())["snapshots"]]
    ok &= cells(alone / "lbm") == cells(run / "lbm")  # the cells spread over ranks: each solved alike
    fem = lambda folder: [np.asarray(snap["specimen"]["k_eff"])  # noqa: E731
                          for snap in json.loads((folder / "upscale.json").read_text())["snapshots"]]
    one, two = fem(alone / "upscale"), fem(run / "upscale")
    # MUMPS on two ranks orders its sums otherwise: 5.7e-10 relative seen (README)
    return ok and len(one) == len(two) == len(s.loading.snapshot_strains) and all(
        np.allclose(a, b, rtol=1e-8, atol=0) for a, b in zip(one, two))
