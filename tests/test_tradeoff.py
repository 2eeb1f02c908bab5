"""The tradeoff command and the fidelity presets."""

import json

import pytest

from multiscale import scene, tradeoff
from multiscale.scene import FIDELITY, SceneError

from conftest import ROOT, cli
from test_scene import edited


def test_tradeoff_writes_rows_table_and_pareto_plots(tmp_path, monkeypatch):
    # in this process, with lbm_tol swept down to 1e-5 only: its own reference, 1e-7, takes 100 of
    # the sweep's 150 s on this scene's probe cells (bench_lbm_tol measures the tolerances' errors)
    monkeypatch.setitem(tradeoff.KNOBS, "lbm_tol", {"values": (1e-3, 1e-4, 1e-5), "reference": 1e-5})
    out = tmp_path / "to"
    tradeoff.tradeoff(scene.load(ROOT / "scenes" / "from_dump.toml"), out,
                      ["lbm_tol", "fem_solver", "lbm_tau", "lbm_walls"])
    data = json.loads((out / "tradeoff.json").read_text())
    rows = data["rows"]
    assert {r["knob"] for r in rows} == {"lbm_tol", "fem_solver", "lbm_tau", "lbm_walls"}
    for r in rows:
        assert {"knob", "value", "seconds", "quantity", "measured", "error", "reference"} <= set(r)
        assert r["seconds"] > 0 and r["error"] >= 0
    tol = {r["value"]: r["error"] for r in rows if r["knob"] == "lbm_tol"}
    # the reference itself, and the loosest tolerance close to it: 4.8e-5 here (k_mean against tol
    # 1e-5; the LBM and the FEM are deterministic), where the stop promises 1e-3
    assert tol[1e-5] == 0 and tol[1e-3] < 2e-4
    solver = [r["error"] for r in rows if r["knob"] == "fem_solver" and r["value"] == "iterative"]
    assert max(solver) < 1e-6  # GMRES to rtol 1e-10 against LU
    tau = [r for r in rows if r["knob"] == "lbm_tau"]
    assert all(r["reference"].startswith("exact") for r in tau)
    # tau-independent to the stop at lbm_tol 1e-4 (1.3e-4 over 0.6..5 in reproductions/tradeoff_tiny, the
    # same sphere array and tol); the sub-voxel sphere at 16 voxels within 0.07 % of Zick & Homsy there
    assert max(r["measured"] for r in tau) / min(r["measured"] for r in tau) - 1 < 1e-3
    assert max(r["error"] for r in tau) < 2e-3
    walls = {r["value"]: r["error"] for r in rows if r["knob"] == "lbm_walls"}
    assert walls["interpolated"] == 0 and 0.01 < walls["halfway"] < 0.3  # the staircase at 8 voxels per d50
    assert (out / "figures" / "pareto_lbm_tol.png").is_file() and "| lbm_tol |" in (out / "tradeoff.md").read_text()
    md = (out / "tradeoff.md").read_text()
    # the scene's own setting marked, what the seconds time said, errors with their digits
    assert "| lbm_tol | 0.0001 *(scene)* |" in md and "- fem_solver: the FEM solve of the specimen's cell field" in md
    assert f"{100 * tol[1e-3]:.2g} %" in md


@pytest.mark.parametrize("knobs,message", [("lbm_tool", "unknown knob 'lbm_tool'"),
                                           ("FEM_BC", "did you mean 'fem_bc'?"),
                                           ("fem_bc,fem_bc", "'fem_bc' is named 2 times"),
                                           ("dem_stiffness", "'dem_stiffness' needs a DEM scene")])
def test_tradeoff_bad_knobs_exit_2(tmp_path, knobs, message):
    result = cli("tradeoff", "scenes/from_dump.toml", "--out", str(tmp_path / "to"), "--knobs", knobs)
    assert result.returncode == 2 and message in result.stderr


def test_tradeoff_never_writes_into_another_folder(tmp_path):
    """A folder with files of its own is refused even with --force, and a finished trade-off is not
    swept again without it; nothing runs and every file stays."""
    mine = tmp_path / "mine"
    (mine / "base").mkdir(parents=True)
    (mine / "notes.txt").write_text("mine")
    for force in ((), ("--force",)):
        result = cli("tradeoff", "scenes/from_dump.toml", "--out", str(mine), "--knobs", "lbm_tol", *force)
        err = [line for line in result.stderr.splitlines() if line.startswith("error:")]
        assert result.returncode == 2 and len(err) == 1 and "holds notes.txt, so it is not a trade-off folder" in err[0]
    assert sorted(p.name for p in mine.iterdir()) == ["base", "notes.txt"] and not any((mine / "base").iterdir())
    done = tmp_path / "done"
    done.mkdir()
    (done / "tradeoff.json").write_text("{}")
    result = cli("tradeoff", "scenes/from_dump.toml", "--out", str(done), "--knobs", "lbm_tol")
    assert result.returncode == 2 and "holds a finished trade-off" in result.stderr and "--force" in result.stderr
    assert [p.name for p in done.iterdir()] == ["tradeoff.json"]
    (done / ".tradeoff.json.0123456789ab.tmp").write_text("")  # a killed write's leftover is ours
    (done / "basement").mkdir()  # a name that merely begins like ours is not
    result = cli("tradeoff", "scenes/from_dump.toml", "--out", str(done), "--knobs", "lbm_tol")
    assert result.returncode == 2 and "holds basement, so" in result.stderr
    afile = tmp_path / "afile"
    afile.write_text("mine")
    result = cli("tradeoff", "scenes/from_dump.toml", "--out", str(afile), "--knobs", "lbm_tol")
    assert result.returncode == 2 and f"--out {afile}: is a file, not a folder" in result.stderr
    assert afile.read_text() == "mine"


@pytest.mark.parametrize("preset", sorted(FIDELITY))
def test_fidelity_presets_set_the_knobs_and_explicit_keys_win(preset):
    data = edited("run", "fidelity", f'"{preset}"')
    del data["analysis"]["voxels_per_d50"]
    s = scene.from_dict(data)
    for key, value in FIDELITY[preset]["analysis"].items():
        assert getattr(s.analysis, key) == value
    data = edited("run", "fidelity", f'"{preset}"')  # TINY sets voxels_per_d50 = 8 itself
    assert scene.from_dict(data).analysis.voxels_per_d50 == 8


def test_unknown_fidelity_is_refused():
    with pytest.raises(SceneError, match=r"run.fidelity = 'fastest': must be one of 'fast', 'balanced', 'accurate'"):
        scene.from_dict(edited("run", "fidelity", '"fastest"'))


def test_dem_timestep_knob_sets_the_step_of_both_decks():
    s = scene.load(ROOT / "scenes" / "tiny.toml")
    variant = tradeoff._dem_variant(s, "dem_timestep_fraction", 0.05)
    assert variant.loading.timestep_fraction == variant.loading.packing_timestep_fraction == 0.05
    assert s.loading.packing_timestep_fraction == 0.3 and s.loading.timestep_fraction == 0.2  # scene untouched


def test_tradeoff_of_a_scene_needing_more_ranks_is_refused_before_it_runs(tmp_path):
    """demo.toml gives LIGGGHTS 2 ranks: a serial sweep would make another packing (once: run on 1)."""
    result = cli("tradeoff", "demo", "--out", str(tmp_path / "t"), "--knobs", "lbm_tol")
    assert result.returncode == 2 and "run.dem_ranks = 2: this job has 1 rank(s)" in result.stderr
    assert not (tmp_path / "t").exists()
