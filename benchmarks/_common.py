"""Shared helpers of the benchmark scripts: timing by medians, JSON results, machine facts."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import platform
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Callable

from multiscale.atomic import write_json_atomic
from multiscale.versions import versions

RESULTS = Path(__file__).resolve().parent / "results"


def median_seconds(fn: Callable[[], object], repeats: int = 5, warmup: int = 1) -> dict:
    """Run ``fn`` ``warmup`` + ``repeats`` times; wall-clock median, min and max of the counted runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return {"median_s": statistics.median(times), "min_s": min(times), "max_s": max(times), "repeats": repeats}


@contextlib.contextmanager
def collective_tmpdir(comm, prefix: str):
    """A scratch folder that every rank of ``comm`` shares (collective): rank 0 makes it, and removes
    it once every rank is done with it, or at once if a rank raised."""
    path = Path(comm.bcast(tempfile.mkdtemp(prefix=prefix) if comm.rank == 0 else None))
    try:
        yield path
        comm.Barrier()
    finally:
        if comm.rank == 0:
            shutil.rmtree(path, ignore_errors=True)


@contextlib.contextmanager
def unconverged_quietly():
    """Runs stopped at ``max_steps`` on purpose (speed runs, compile runs): their "did not converge"
    warnings say nothing, so the ``multiscale.lbm`` logger passes only errors meanwhile."""
    logger = logging.getLogger("multiscale.lbm")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def machine() -> dict:
    """Facts that make a timing comparable."""
    return {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
            "numba_threads": int(os.environ.get("NUMBA_NUM_THREADS", os.cpu_count() or 1)),
            "versions": versions(liggghts=False)}


def write_result(name: str, data: dict) -> Path:
    """Write ``benchmarks/results/<name>.json`` atomically and return its path."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    write_json_atomic(path, {"benchmark": name, "machine": machine(), **data})
    print(json.dumps(data, indent=2))
    print(f"wrote {path}")
    return path
