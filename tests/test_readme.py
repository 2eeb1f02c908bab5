"""Every code block of README.md runs as written (or says why not).

Each fenced block is preceded by a marker line: ``<!-- readme-test: run -->`` (run by the fast
suite), ``<!-- readme-test: slow -->`` (run with ``-m slow``: minutes), or
``<!-- readme-test: skip (why) -->``. A block without a marker fails the test, so a new example
is either run or explained. ``python`` blocks run with the system Python, the others with
``bash -e`` (one command a line, ``#`` comments allowed), in an empty folder holding links to the
checkout's ``scenes/``, ``demos/`` and ``dem_inputs/``: the relative paths of the README work and
whatever a block writes lands in that folder.
"""

import os
import re
import subprocess
import sys

import pytest

from multiscale._subprocess import mpi_free_env

from conftest import ROOT

MARKER = re.compile(r"<!-- readme-test: (run|slow|skip)\b(.*?)-->")


def readme_blocks():
    """``(line, marker, language, code)`` of every fenced block of README.md."""
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    blocks, k = [], 0
    while k < len(lines):
        if lines[k].startswith("```"):
            start, language = k, lines[k][3:].strip()
            end = next(j for j in range(k + 1, len(lines)) if lines[j].startswith("```"))
            previous = next((lines[j] for j in range(start - 1, -1, -1) if lines[j].strip()), "")
            found = MARKER.search(previous)
            blocks.append((start + 1, found.group(1) if found else None, language, "\n".join(lines[start + 1:end])))
            k = end
        k += 1
    return blocks


def test_every_block_is_marked():
    blocks = readme_blocks()
    assert len(blocks) >= 5
    unmarked = [line for line, marker, _, _ in blocks if marker is None]
    assert not unmarked, f"README.md blocks at lines {unmarked} need a <!-- readme-test: run|slow|skip (why) --> line"
    assert [m for _, m, _, _ in blocks].count("run") >= 2


def run_block(tmp_path, language, code):
    for name in ("scenes", "demos", "dem_inputs"):
        (tmp_path / name).symlink_to(ROOT / name)
    env = mpi_free_env({"PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"})
    if os.geteuid() == 0:
        env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    # `multiscale` and `python3` as the README means them (also for mpirun): this checkout's command, the system Python
    bin_dir = tmp_path / ".bin"
    bin_dir.mkdir()
    (bin_dir / "python3").symlink_to(sys.executable)
    (bin_dir / "multiscale").write_text(f'#!/bin/sh\nexec "{sys.executable}" -m multiscale "$@"\n')
    (bin_dir / "multiscale").chmod(0o755)
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    command = [sys.executable, "-c", code] if language == "python" else ["bash", "-e", "-c", code]
    done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done


def _params(kind):
    return [pytest.param(language, code, id=f"line{line}") for line, marker, language, code in readme_blocks()
            if marker == kind]


@pytest.mark.parametrize("language, code", _params("run"))
def test_block_runs(tmp_path, language, code):
    run_block(tmp_path, language, code)


@pytest.mark.slow
@pytest.mark.parametrize("language, code", _params("slow"))
def test_slow_block_runs(tmp_path, language, code):
    run_block(tmp_path, language, code)
