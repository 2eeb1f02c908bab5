"""Every demo runs, in a tiny setting, as a user would start it (under mpirun where it says so)."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from multiscale._subprocess import mpi_free_env

from conftest import ROOT, cli, copy_run
from test_cli import check_results_schema
from test_stages import check_contract

MPIRUN = shutil.which("mpirun")


def run_demo(name, *args, ranks=1, timeout=600):
    command = [sys.executable, str(ROOT / "demos" / name), *args]
    if ranks > 1:
        command = [MPIRUN, "-n", str(ranks), *command]
    # one numba thread per rank: the ranks already fill the cores
    env = mpi_free_env({"PYTHONPATH": str(ROOT), "NUMBA_NUM_THREADS": "1" if ranks > 1 else "2"})
    if os.geteuid() == 0:  # CI and containers run as root, which OpenMPI refuses unless told
        env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    done = subprocess.run(command, capture_output=True, text=True, env=env, cwd=ROOT, timeout=timeout)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done.stdout


@pytest.mark.skipif(MPIRUN is None, reason="needs mpirun")
def test_demo_shear_band_tiny_end_to_end_then_reused(tiny_dem_run, tmp_path):
    # from the session's finished tiny DEM (the DEM stage itself is test_dem's and test_cli's)
    out = copy_run(tiny_dem_run, tmp_path / "tiny")
    first = run_demo("demo_shear_band.py", "--scene", "scenes/tiny.toml", "--out", str(out), ranks=2)
    assert "dem skip" in first and "cells run" in first and "report run" in first, first
    results = json.loads((out / "report" / "results.json").read_text())
    check_contract(results)
    check_results_schema(results)
    assert [s["strain"] for s in results["snapshots"]] == [0.0, 0.06, 0.12]
    # the rotation band is where the grains sheared: the shear-strain band lies mostly in it, and more of the
    # shear than of the height lies across it (tiny's weak band, at 2026-12-25: 80 % covered, 63 % of the
    # shear displacement and 62 % of the rise in 42 % of the height)
    loc = results["band"]["localisation"]
    assert loc["shear_strain_band"]["covers"] > 0.5 and loc["shear_share"] > loc["height_share"] < loc["rise_share"]
    assert "Where the grains sheared and dilated" in (out / "report" / "report.md").read_text()
    assert results["snapshots"][-1]["stress_ratio"] > 0.3
    for figure in ("stress_dilatancy.png", "rotation_12.png", "cheeger_12.png", "streamlines_band.png",
                   "streamlines_host.png", "evolution.png", "k_vs_porosity.png"):
        assert (out / "report" / "figures" / figure).is_file(), figure
    assert set(results["timings"]) == {"dem", "cells", "topology", "lbm", "upscale"}
    # the deck's own strain beside the nominal one (tiny: 0.0601 at 0.06, 0.1189 at 0.12, as its height changes)
    measured = [s["measured_strain"] for s in results["snapshots"]]
    assert abs(measured[0]) < 1e-12 and np.allclose(measured[1:], [0.06, 0.12], rtol=0.02, atol=0), measured
    assert measured[2] != 0.12
    band = results["snapshots"][-1]["band"]
    assert np.diag(band["k_fem_darcy"])[[0, 2]].tolist() == [band["k_parallel_darcy"], band["k_normal_darcy"]]
    # the contact fabric: isotropic at the start, anisotropic in the band by the end (the report's checks)
    from multiscale.report.text import fabric_checks

    verdicts = {key: ok for key, _, ok, _ in fabric_checks(results)}
    assert verdicts["start"] is True and verdicts["band"] is True, fabric_checks(results)
    assert "## Contact fabric" in (out / "report" / "report.md").read_text()
    _check_paraview_frames(out)
    # the report run again: its own time (now in the manifest) is not among the stages' before it
    done = cli("run", "scenes/tiny.toml", "--out", str(out), "--stages", "report", "--force")
    assert done.returncode == 0, done.stderr[-2000:]
    again = json.loads((out / "report" / "results.json").read_text())
    assert set(again["timings"]) == {"dem", "cells", "topology", "lbm", "upscale"}
    second = run_demo("demo_shear_band.py", "--scene", "scenes/tiny.toml", "--out", str(out), ranks=2)
    assert "run" not in second.split("stages:")[1].split("\n")[0], second


def _check_paraview_frames(out):
    """The LBM's and the FEM's ParaView files lie where their cells are among the DEM's grains: a cell's
    velocity image at its box's corner, the specimen's field on the specimen's box (cells.json)."""
    from dolfinx import io
    from mpi4py import MPI

    cells = json.loads((out / "cells" / "cells.json").read_text())
    lbm = json.loads((out / "lbm" / "lbm.json").read_text())
    voxel = cells["voxel_size"]
    for shown in lbm["streamlines"]:
        head = (out / "lbm" / shown["vtk"]).read_bytes()[:400].decode(errors="replace")
        origin = [float(v) for v in head.split("ORIGIN ")[1].split("\n")[0].split()]
        lo = cells["snapshots"][-1]["cells"][shown["cell"]]["lo"]
        assert np.allclose(origin, np.asarray(lo) + voxel / 2, rtol=0, atol=1e-15), (origin, lo)
        assert "12 % (the last snapshot), flow along x" in head
    with io.XDMFFile(MPI.COMM_SELF, str(out / "upscale" / "specimen.xdmf"), "r") as f:
        x = f.read_mesh(name="mesh").geometry.x
    assert np.allclose([x.min(axis=0), x.max(axis=0)], cells["specimen_box"], rtol=1e-12, atol=0)


def test_demo_sphere_arrays(tmp_path):
    text = run_demo("demo_sphere_arrays.py", "--diameters", "16", "--fractions", "0.45",
                    "--plot", str(tmp_path / "za.png"))
    errors = {line.split()[7]: float(line.split("error")[1].split("%")[0]) for line in text.splitlines()
              if line.startswith("c = ")}
    # d = 16: the staircase -6.1 %, the sub-voxel sphere +0.04 % (bench_lbm_validation)
    assert abs(errors["interpolated"]) < 1 < abs(errors["halfway"]) and (tmp_path / "za.png").is_file()


@pytest.mark.skipif(MPIRUN is None, reason="needs mpirun")
def test_demo_upscaling_layers_are_exact():
    text = run_demo("demo_upscaling.py", "--cells", "3", ranks=2)
    line = next(l for l in text.splitlines() if l.startswith("layers:"))
    assert "k_xx = 50.5 D (arithmetic 50.5)" in line and "k_zz = 1.9802 D (harmonic 1.9802)" in line


@pytest.mark.skipif(MPIRUN is None, reason="needs mpirun")
def test_demo_rock_image(tmp_path):
    text = run_demo("demo_rock_image.py", "--size", "32", "--cell", "16", "--out", str(tmp_path / "rock"), ranks=2)
    assert "k_eff diagonal [D]" in text and (tmp_path / "rock" / "report" / "report.html").is_file()
