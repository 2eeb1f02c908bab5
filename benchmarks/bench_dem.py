"""DEM stage under ``mpirun -n 2``, both ways: a nested ``mpirun`` (before) and LIGGGHTS in-process.

Before: rank 0 starts ``mpirun -n 2 liggghts`` (the ``subprocess`` engine) while rank 1 waits in
the pipeline's blocking ``bcast`` (OpenMPI spins there). After: LIGGGHTS runs in the two Python
ranks on the job's communicator, and a rank that waits (for rank 0's post-processing) polls a
non-blocking barrier with a sleep. Reported per way: the stage's wall time, the time steps of each
phase of the protocol (they end on criteria: packing stress and kinetic energy, consolidation
stress), LIGGGHTS's particle-steps per second per core (2 cores), the CPU use and peak memory of
each Python rank, and for the waiting rank its CPU while it waits (goal < 5 %). The machine's load
average is recorded before and after.

Run: ``python3 benchmarks/bench_dem.py [--scene demo]`` (it starts ``mpirun -n 2`` itself);
writes ``benchmarks/results/bench_dem.json``.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
WAIT_GOAL = 0.05  # fraction of a core


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (the nested mpirun)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


class _WaitMeter:
    """Wall and CPU seconds spent in the DEM's quiet waits (wraps ``_mpi.quiet_barrier``)."""

    def __init__(self):
        from multiscale.dem import _mpi

        self.module, self.original, self.wall, self.cpu = _mpi, _mpi.quiet_barrier, 0.0, 0.0
        _mpi.quiet_barrier = self

    def __call__(self, comm, *args):
        wall, cpu = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF)
        self.original(comm, *args)
        after = resource.getrusage(resource.RUSAGE_SELF)
        self.wall += time.perf_counter() - wall
        self.cpu += (after.ru_utime + after.ru_stime) - (cpu.ru_utime + cpu.ru_stime)

    def close(self) -> None:
        self.module.quiet_barrier = self.original


def _one_way(way: str, s, out: Path) -> dict:
    """One DEM stage, all ranks; this rank's numbers."""
    from mpi4py import MPI

    from multiscale.dem import liggghts
    from multiscale.dem.stage import run_dem
    from multiscale.mpi import collective

    comm = MPI.COMM_WORLD
    comm.barrier()
    meter = _WaitMeter()
    wall, cpu = time.perf_counter(), _cpu()
    try:
        if way == "nested":  # before: rank 0 alone, a nested mpirun; rank 1 in a blocking bcast
            os.environ[liggghts.ENGINE_VARIABLE] = "subprocess"
            summary = collective(comm, lambda: run_dem(s, out, ranks=2, comm=MPI.COMM_SELF))
        else:
            os.environ[liggghts.ENGINE_VARIABLE] = "library"
            summary = run_dem(s, out, ranks=2, comm=comm)
    finally:
        meter.close()
    wall, cpu = time.perf_counter() - wall, _cpu() - cpu
    return {"rank": comm.rank, "stage_seconds": wall, "cpu_fraction": cpu / wall,
            "waiting_seconds": meter.wall, "waiting_cpu_fraction": meter.cpu / meter.wall if meter.wall else None,
            "liggghts_seconds": summary["liggghts_seconds"], "steps": summary["steps"],
            "particle_steps_per_s": summary["particle_steps_per_s"],
            "particle_steps_per_s_per_core": summary["particle_steps_per_s"] / 2,
            "peak_stress_ratio": summary["peak_stress_ratio"], "consolidated_porosity": summary["consolidated_porosity"],
            "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def worker(name: str) -> None:
    """Under ``mpirun -n 2``: both ways on the same scene, one after the other."""
    from mpi4py import MPI

    from multiscale import scene

    comm = MPI.COMM_WORLD
    s = scene.load(name if name.endswith(".toml") else ROOT / "scenes" / f"{name}.toml")
    from _common import collective_tmpdir, write_result

    rows = {}
    with collective_tmpdir(comm, "bench_dem_") as tmp:
        for way in ("nested", "in_process"):
            ranks = comm.gather(_one_way(way, s, tmp / way), root=0)
            rows[way] = ranks
            if comm.rank == 0:
                print(way, ranks, flush=True)
    if comm.rank == 0:

        before, after = rows["nested"], rows["in_process"]
        write_result("bench_dem", {
            "scene": name, "grains": s.specimen.grains, "mpi_ranks": 2, "ways": rows,
            "steps_per_phase": after[0]["steps"], "steps_total": sum(after[0]["steps"].values()),
            "particle_steps_per_s_per_core": after[0]["particle_steps_per_s_per_core"],
            "speedup_stage": before[0]["stage_seconds"] / after[0]["stage_seconds"],
            "speedup_particle_steps_per_core": after[0]["particle_steps_per_s_per_core"]
            / before[0]["particle_steps_per_s_per_core"],
            "waiting_rank_cpu_before": before[1]["cpu_fraction"],
            "waiting_rank_cpu_after": after[1]["waiting_cpu_fraction"],
            "waiting_goal": WAIT_GOAL,
            "meets_waiting_goal": (after[1]["waiting_cpu_fraction"] or 0.0) < WAIT_GOAL,
            "load_average_before": float(os.environ.get("BENCH_LOAD_BEFORE", "nan")),
            "load_average_after": os.getloadavg()[0],
        })


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="demo", help="shipped scene name or a .toml path (default demo)")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.scene)
        return
    env = {**os.environ, "OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "benchmarks"), os.environ.get("PYTHONPATH", "")]),
           "BENCH_LOAD_BEFORE": str(os.getloadavg()[0])}
    command = [shutil.which("mpirun") or "mpirun", "-n", "2", sys.executable, __file__, "--worker", "--scene", args.scene]
    sys.exit(subprocess.call(command, env=env))


if __name__ == "__main__":
    main()
