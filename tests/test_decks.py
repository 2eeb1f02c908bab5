"""The "Run by hand" command in each deck's header runs as written and makes what the header promises.

The commands are taken from the deck files themselves (the comment lines after ``Run by hand``,
``\\`` continuations joined) and run with ``bash -e`` in an empty folder that links
``dem_inputs/``, in.pack first (in.shear reads its packing). The header's grain counts are small
(1,210 grains), so both take about as long as the tiny scene's DEM.
"""

import os
import re
import shutil
import subprocess

import pytest

from multiscale._subprocess import mpi_free_env

from conftest import ROOT

DECKS = ROOT / "dem_inputs"

pytestmark = pytest.mark.skipif(shutil.which("mpirun") is None or shutil.which("liggghts") is None,
                                reason="needs mpirun and liggghts (scripts/install.sh)")


def header_command(deck: str) -> str:
    """The shell command of a deck's ``Run by hand`` comment."""
    lines = (DECKS / deck).read_text().splitlines()
    start = next(k for k, line in enumerate(lines) if line.startswith("# Run by hand")) + 1
    command = []
    for line in lines[start:]:
        text = line[1:].strip() if line.startswith("#") else ""
        command.append(text.rstrip("\\").strip())
        if not text.endswith("\\"):
            break
    return " ".join(command)


def test_headers_are_commands_for_these_decks():
    for deck in ("in.pack", "in.shear"):
        command = header_command(deck)
        assert f"liggghts -in dem_inputs/{deck}" in command and "-var deck_dir dem_inputs" in command, command
        # every -var the deck reads is given (a missing one stops LIGGGHTS with "Substitution for illegal variable")
        used = set(re.findall(r"\$\{(\w+)\}|\bv_(\w+)", (DECKS / deck).read_text())) - {("", "")}
        given = set(re.findall(r"-var (\w+)", command))
        defined = set(re.findall(r"^variable\s+(\w+)", (DECKS / deck).read_text() + (DECKS / "settings.in").read_text(),
                                 re.M))
        missing = {a or b for a, b in used} - given - defined
        assert not missing, f"{deck}: the header gives no -var {sorted(missing)}"


def run(command, cwd):
    env = mpi_free_env({"OMPI_MCA_btl_base_warn_component_unused": "0"})
    if os.geteuid() == 0:  # CI and containers run as root, which OpenMPI refuses unless told
        env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    done = subprocess.run(["bash", "-e", "-c", command], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=1500)
    assert done.returncode == 0, f"{command}\n{done.stdout[-3000:]}{done.stderr[-3000:]}"


def test_header_commands_run_as_written(tmp_path):
    (tmp_path / "dem_inputs").symlink_to(DECKS)
    run(header_command("in.pack"), tmp_path)
    pack = tmp_path / "runs" / "pack"
    assert (pack / "packed.data").is_file() and (pack / "packed.dump").is_file()
    log = (pack / "in.pack.log").read_text()
    for phase in ("compacted", "relaxed"):
        assert re.search(rf"^MULTISCALE {phase} at step \d+ pressure \S+", log, re.M), phase
    dump = (pack / "packed.dump").read_text().splitlines()
    assert int(dump[dump.index("ITEM: NUMBER OF ATOMS") + 1]) == 600 + 360 + 250  # the header's counts

    command = header_command("in.shear")
    run(command, tmp_path)
    shear = tmp_path / "runs" / "shear"
    assert (shear / "curves.txt").is_file() and (shear / "omega_avg.dump").is_file()
    labels = re.search(r"-var snaps ((?:[\d.]+ ?)+)", command).group(1).split()
    assert len(labels) == 3
    for label in labels:  # the deck names each snapshot by its -var snaps word
        assert (shear / f"snap_{label}_particles.dump").is_file() and (shear / f"snap_{label}_contacts.dump").is_file()
    assert not (tmp_path / "log.liggghts").exists()  # -log names the log: nothing lands in the current folder
