"""The command line: one-line errors with exit 2, info, validate, unbuilt stages."""

import json
import os
import subprocess
import sys

import pytest

from conftest import ROOT

ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "multiscale", *args], capture_output=True, text=True, env=ENV,
                          cwd=cwd or ROOT, timeout=300)


def test_missing_scene_exits_2_with_one_line(tmp_path):
    result = cli("run", str(tmp_path / "missing.toml"))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "missing.toml" in lines[0] and "not found" in lines[0], result.stderr


def test_negative_friction_names_the_key(tmp_path):
    text = (ROOT / "scenes" / "tiny.toml").read_text().replace("friction = 0.5", "friction = -1")
    (tmp_path / "bad.toml").write_text(text)
    result = cli("run", str(tmp_path / "bad.toml"))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert "material.friction = -1" in result.stderr


def test_run_prints_where_the_report_is(tmp_path):
    import numpy as np

    from multiscale.voxel.image import synthetic_rock

    np.save(tmp_path / "rock.npy", synthetic_rock((32, 32, 32), porosity=0.3, grain_radius=4, seed=2))
    (tmp_path / "rock.toml").write_text('[source]\nkind = "image"\npath = "rock.npy"\nthreshold = 125\n'
                                        'voxel_size = 1e-5\ncell_voxels = 16\nmax_cells = 2\n'
                                        '[analysis]\nlbm_tol = 1e-3\n')
    result = cli("run", str(tmp_path / "rock.toml"), "--out", str(tmp_path / "run"))
    assert result.returncode == 0, result.stderr
    assert f"report: {tmp_path / 'run' / 'report' / 'report.html'}" in result.stderr
    assert "ran cells, topology, lbm, upscale, report" in result.stderr


def test_finished_stage_is_reused_by_a_rerun(tmp_path):
    out = tmp_path / "run"
    first = cli("run", "scenes/tiny.toml", "--out", str(out), "--stages", "dem")
    assert first.returncode == 0, first.stderr
    manifest = (out / "manifest.json").read_text()
    summary_mtime = (out / "dem" / "summary.json").stat().st_mtime_ns
    again = cli("run", "scenes/tiny.toml", "--out", str(out), "--stages", "dem")
    assert again.returncode == 0 and "nothing to do" in again.stderr
    assert (out / "dem" / "summary.json").stat().st_mtime_ns == summary_mtime
    assert json.loads((out / "manifest.json").read_text())["stages"] == json.loads(manifest)["stages"]
    other = (ROOT / "scenes" / "tiny.toml").read_text().replace("friction = 0.5", "friction = 0.4")
    (tmp_path / "other.toml").write_text(other)
    refused = cli("run", str(tmp_path / "other.toml"), "--out", str(out), "--stages", "dem")
    assert refused.returncode == 2 and "material.friction 0.5 -> 0.4" in refused.stderr


def test_unknown_stage_on_the_command_line(tmp_path):
    result = cli("run", "scenes/tiny.toml", "--out", str(tmp_path / "run"), "--stages", "dem,lmb")
    assert result.returncode == 2 and "unknown stage 'lmb'" in result.stderr


def test_info_lists_versions():
    result = cli("info")
    assert result.returncode == 0, result.stderr
    for name in ("multiscale", "dolfinx", "petsc4py", "numba", "numpy", "liggghts", "mpi_size"):
        assert name in result.stdout
    assert "3.8.0" in result.stdout  # Debian's LIGGGHTS


def test_validate_prints_table_and_json(tmp_path):
    # the quick cases; the Zick & Homsy arrays take minutes and are run by `make validate`
    cases = "voxel_sphere_volume_r20,euler_torus,cheeger_two_cliques,lbm_poiseuille_slit,fem_layers_harmonic"
    result = cli("validate", "--json", str(tmp_path / "v.json"), "--cases", cases)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "case" in result.stdout and "cases pass" in result.stdout
    rows = json.loads((tmp_path / "v.json").read_text())["cases"]
    assert rows and all({"case", "value", "reference", "error", "pass"} <= set(r) for r in rows)
    assert [r["case"] for r in rows] == cases.split(",") and all(r["pass"] for r in rows)


def test_validate_unknown_case():
    result = cli("validate", "--cases", "nope")
    assert result.returncode == 2 and "unknown case 'nope'" in result.stderr


@pytest.mark.mpi
def test_info_under_mpi_prints_once_and_spawns_liggghts_cleanly(capsys):
    # LIGGGHTS is an MPI program: started from a rank with mpirun's variables it would hang
    from mpi4py import MPI

    from multiscale.cli import main
    from conftest import assert_collective

    assert main(["info"]) == 0
    out = capsys.readouterr().out
    if MPI.COMM_WORLD.rank == 0:
        size_line = next((line for line in out.splitlines() if line.startswith("mpi_size")), "")
        ok = size_line.split()[-1:] == [str(MPI.COMM_WORLD.size)] and "3.8.0" in out
    else:
        ok = out == ""
    assert_collective(ok, out)
