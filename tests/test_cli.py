"""The command line: one-line errors with exit 2, info, validate, scenes, dry runs, readable output."""

import json
import os
import re

import pytest

from conftest import ROOT, cli, copy_run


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

    from multiscale.lbm import _cache
    from multiscale.voxel.image import synthetic_rock

    np.save(tmp_path / "rock.npy", synthetic_rock((32, 32, 32), porosity=0.3, grain_radius=4, seed=2))
    (tmp_path / "rock.toml").write_text('[source]\nkind = "image"\npath = "rock.npy"\nthreshold = 125\n'
                                        'voxel_size = 1e-5\ncell_voxels = 16\nmax_cells = 2\n'
                                        '[analysis]\nlbm_tol = 1e-3\n')
    # a fresh FEM JIT cache: its build log (INFO:root:running build_ext, gcc lines) must shrink to one
    # line; the LBM kernels' cache stays this user's (a fresh one would add 40 s of numba compiling)
    kernels = _cache.cache_root()
    result = cli("run", str(tmp_path / "rock.toml"), "--out", str(tmp_path / "run"), umask=0o022,
                 env={"XDG_CACHE_HOME": str(tmp_path / "cache"), **({_cache.ENV: str(kernels)} if kernels else {})})
    assert result.returncode == 0, result.stderr
    assert f"report: {tmp_path / 'run' / 'report' / 'report.html'}" in result.stderr
    assert "ran cells, topology, lbm, upscale, report" in result.stderr
    assert result.stderr.count("compiling finite-element kernels, once for each kind of FEM solve") == 1, result.stderr
    for noise in ("INFO:root", "build_ext", "gcc", "\r", "{'"):  # no JIT log, no tqdm frames, no raw dicts
        assert noise not in result.stderr, (noise, result.stderr)
    assert len(result.stderr.splitlines()) < 30, result.stderr
    # under umask 022 a colleague can read every folder and file (mkdtemp/mkstemp would give 0700/0600)
    for path in [tmp_path / "run", *(tmp_path / "run").rglob("*")]:
        assert path.stat().st_mode & 0o777 == (0o755 if path.is_dir() else 0o644), path
    check_results_schema(json.loads((tmp_path / "run" / "report" / "results.json").read_text()))


def test_finished_stage_is_reused_by_a_rerun(tiny_dem_run, tmp_path):
    out = copy_run(tiny_dem_run, tmp_path / "run")  # a finished run, also once moved to another folder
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
    for name in ("multiscale", "dolfinx", "petsc4py", "numba", "numpy", "matplotlib", "gmsh", "liggghts", "mpi_size"):
        assert name in result.stdout
    assert "3.8.0" in result.stdout  # Debian's LIGGGHTS
    assert re.search(r"^gmsh +4\.\d", result.stdout, re.MULTILINE), result.stdout  # read from its module: no metadata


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


def check_results_schema(results):
    """results.json against the schema shipped in the package (multiscale/report/results.schema.json)."""
    import jsonschema

    schema = json.loads((ROOT / "multiscale" / "report" / "results.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.Draft202012Validator(schema).validate(results)
    assert results["format_version"] == schema["properties"]["format_version"]["const"]


def test_results_schema_refuses_what_breaks_the_contract():
    import jsonschema

    good = {"format_version": 2, "scene": {"name": "s", "hash": "0" * 64, "source": "image"},
            "snapshots": [{"strain": None, "stress": None, "stress_ratio": None,
                           "specimen": {"k_eff_darcy": [[1.0, None, None], [None, 1.0, None], [None, None, 1.0]]}}],
            "band": None, "d50": None, "cell_size": 1e-3, "voxel_size": 1e-5, "timings": {"cells": 1.0},
            "versions": {"multiscale": "0.2.0"}}
    check_results_schema(good)
    for broken in ({**good, "format_version": 1}, {k: v for k, v in good.items() if k != "snapshots"},
                   {**good, "snapshots": [{**good["snapshots"][0], "specimen": {"k_eff_darcy": [[1.0, 0]]}}]},
                   {**good, "band": {"center": 0.1, "thickness": -1.0, "normal": [0, 0, 1]}},
                   {**good, "band": {"center": 0.1, "thickness": 0.1, "normal": [0, 0, 1], "localisation": {
                       "shear_strain_band": {"center": 0.1, "thickness": 0.1, "contrast": None, "covers": 1.5},
                       "dilation_band": {"center": 0.1, "thickness": 0.1, "contrast": 2.0, "covers": 1.0},
                       "shear_share": 0.5, "rise_share": 0.5, "height_share": 0.2, "strains": [0.0, 0.12]}}},
                   {**good, "cheeger": {"strain": 0.12, "by_size": [{"edge_d50": 1.0}], "band_below_one": None,
                                        "host_below_one": None, "band_below_host_at_every_size": True,
                                        "largest_box_edge_d50": 8.0}}):
        with pytest.raises(jsonschema.ValidationError):
            check_results_schema(broken)


def test_version_and_console_script():
    from multiscale import __version__

    result = cli("--version")
    assert result.returncode == 0 and result.stdout.strip() == f"multiscale {__version__}"
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert 'multiscale = "multiscale.cli:main"' in pyproject and 'dynamic = ["version"]' in pyproject
    assert "0.2" not in pyproject  # one version string: multiscale/__init__.py


def test_scenes_lists_every_shipped_scene_in_one_line_each(tmp_path):
    result = cli("scenes", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    names = sorted(p.stem for p in (ROOT / "scenes").glob("*.toml"))
    assert [line.split()[0] for line in lines] == names
    tiny = next(line for line in lines if line.startswith("tiny "))
    assert "1,500 grains" in tiny and "the smallest scene that exercises every stage" in tiny
    assert "1,500 grains" in next(line for line in lines if line.startswith("from_dump "))  # read from the dump
    assert "image" in next(line for line in lines if line.startswith("rock_image "))


def test_dry_run_prints_the_plan_and_why_without_running(tmp_path):
    out = tmp_path / "run"
    first = cli("run", "tiny", "--dry-run", "--out", str(out), cwd=tmp_path)  # a shipped scene, by name
    assert first.returncode == 0, first.stderr
    assert not out.exists()
    lines = first.stdout.strip().splitlines()
    assert lines[0] == f"plan for scene 'tiny' in {out}:" and "nothing was run" in lines[-1]
    assert [line.split()[:3] for line in lines[1:-1]] == [[n, "run", "not"] for n in
                                                           ("dem", "cells", "topology", "lbm", "upscale", "report")]
    # a dump scene with its data beside it: the DEM stage imports the dumps in seconds
    scene_file = tmp_path / "dump.toml"
    scene_file.write_text((ROOT / "scenes" / "from_dump.toml").read_text())
    (tmp_path / "data").symlink_to(ROOT / "scenes" / "data")
    assert cli("run", str(scene_file), "--stages", "dem", "--out", str(out)).returncode == 0
    plan = cli("run", str(scene_file), "--stages", "cells", "--dry-run", "--out", str(out))
    assert plan.returncode == 0, plan.stderr
    rows = {line.split()[0]: line.split(None, 2) for line in plan.stdout.splitlines()[1:-1]}
    assert rows["dem"][1] == "reuse" and "unchanged" in rows["dem"][2]
    assert rows["cells"][1:] == ["run", "not run yet"]
    # another DEM input, forced: the DEM reruns because of the key, cells because the DEM does
    scene_file.write_text(scene_file.read_text().replace("band_center = 0.069", "band_center = 0.07"))
    forced = cli("run", str(scene_file), "--stages", "cells", "--dry-run", "--force", "--out", str(out))
    rows = {line.split()[0]: line.split(None, 2) for line in forced.stdout.splitlines()[1:-1]}
    assert rows["dem"][1] == "run" and "source.band_center 0.069 -> 0.07" in rows["dem"][2], forced.stdout
    assert rows["cells"][1:] == ["run", "--force"]
    assert json.loads((out / "manifest.json").read_text())["scene_content"]["source"]["band_center"] == 0.069
    # the cells read the first DEM; a DEM rerun alone with another input leaves them behind: said after
    # the run, and named as the reason in the next plan (it once said "its method version changed")
    original = scene_file.read_text().replace("band_center = 0.07", "band_center = 0.069")
    scene_file.write_text(original)
    assert cli("run", str(scene_file), "--stages", "cells", "--out", str(out)).returncode == 0
    assert json.loads((out / "manifest.json").read_text())["stages"]["cells"]["inputs"].keys() == {"dem"}
    scene_file.write_text(original.replace("band_center = 0.069", "band_center = 0.07"))
    again = cli("run", str(scene_file), "--stages", "dem", "--force", "--out", str(out))
    assert again.returncode == 0, again.stderr
    assert "warning: not finished for these inputs (not in --stages): cells, topology, lbm, upscale, report; --stages " \
           "cells,topology,lbm,upscale,report brings them up to date" in " ".join(again.stderr.split())
    plan = cli("run", str(scene_file), "--stages", "cells", "--dry-run", "--out", str(out))
    rows = {line.split()[0]: line.split(None, 2) for line in plan.stdout.splitlines()[1:-1]}
    assert rows["cells"][1:] == ["run", "dem was rerun with other inputs since it read it"], plan.stdout


def test_progress_is_plain_log_lines_off_a_terminal(monkeypatch, caplog):
    import logging
    import time

    from multiscale._console import progress, summary_line

    monkeypatch.setenv("MULTISCALE_PROGRESS_SECONDS", "0.05")
    with caplog.at_level(logging.INFO, logger="multiscale"):
        for _ in progress(range(4), "lbm cells"):  # pytest's stderr is not a terminal
            time.sleep(0.06)
    lines = [r.getMessage() for r in caplog.records]
    assert lines and all(line.startswith("lbm cells: ") and " of 4 " in line and "\r" not in line for line in lines)
    assert "lbm cells: 1 of 4 (25 %)" in lines[0] and len(lines) == 3  # none for the last item: the stage says done
    assert summary_line({"cells": 4, "band": {"center": 0.06912345}}) == "cells 4, band (center 0.06912 m)"
    assert summary_line({"k_specimen_darcy_last": [1.0, 2.0]}) == "k specimen last [1, 2] D"
    assert summary_line({"band": {"thickness": None}}) == "band (thickness none)"


def _deep(text):
    def make(tmp):
        (tmp / "deep.toml").write_text(f"[specimen]\nx = {text}\n")
        return ["run", str(tmp / "deep.toml"), "--dry-run"]
    return make


def _linked(target, name="link.toml"):
    def make(tmp):
        (tmp / name).symlink_to(target if target != "itself" else tmp / name)
        return tmp / name
    return make


def _fifo(tmp):
    os.mkfifo(tmp / "pipe.toml")
    return tmp / "pipe.toml"


def _another_scenes_base(tmp):
    (tmp / "to" / "base").mkdir(parents=True)
    (tmp / "to" / "base" / "manifest.json").write_text(json.dumps({"scene": {"name": "other", "hash": "0"}}))
    return ["tradeoff", str(TINY), "--out", str(tmp / "to"), "--knobs", "lbm_tol"]


TINY = ROOT / "scenes" / "tiny.toml"
RUN = ["run", str(TINY), "--dry-run"]
LONG = "a" * 300

ARG_CASES = {
    # name: (the arguments, made from tmp_path; words of the one-line message)
    "scene name too long": (lambda t: ["run", f"{LONG}.toml", "--dry-run"],
                            [f"scene file '{LONG}.toml' cannot be looked up (File name too long)", "Hint: shorten"]),
    "scene nested lists": (_deep("[" * 5000 + "]" * 5000), ["deep.toml' is nested too deeply", "Hint"]),
    "scene nested inline tables": (_deep("{a=" * 5000 + "1" + "}" * 5000), ["deep.toml' is nested too deeply"]),
    "scene /dev/null": (lambda t: ["run", "/dev/null"], ["'/dev/null' is a character device, not a regular file",
                                                          "Hint: presets in scenes/"]),
    "scene a FIFO": (lambda t: ["run", str(_fifo(t))], ["pipe.toml' is a FIFO (named pipe), not a regular file"]),
    "scene a symlink loop": (lambda t: ["run", str(_linked("itself")(t))], ["link.toml' is a symlink loop", "Hint"]),
    "scene a dangling link": (lambda t: ["run", str(_linked("gone.toml")(t))],
                              ["link.toml' is a symlink to 'gone.toml', which does not exist. Hint"]),
    "scene name empty": (lambda t: ["run", ""], ["scene file '': the name is empty", "Hint: presets in scenes/"]),
    "out name too long": (lambda t: RUN + ["--out", str(t / LONG)],
                          [f"{LONG}: cannot be looked up (File name too long)", "Hint: shorten"]),
    "out under a name too long": (lambda t: RUN + ["--out", str(t / LONG / "run")], ["File name too long", "Hint"]),
    "out a symlink loop": (lambda t: RUN + ["--out", str(_linked("itself")(t))],
                           ["link.toml: is a symlink loop", "not a folder", "Hint"]),
    "out empty": (lambda t: RUN + ["--out", ""], ["--out '': the folder name is empty", "runs/tiny"]),
    "out blank": (lambda t: RUN + ["--out", " "], ["--out ' ': the folder name is only spaces", "Hint"]),
    "tradeoff out empty": (lambda t: ["tradeoff", str(TINY), "--out", ""], ["--out '': the folder name is empty"]),
    "knobs only a comma": (lambda t: ["tradeoff", str(TINY), "--out", str(t / "to"), "--knobs", ","],
                           ["--knobs ',': names no knob", "allowed: comma-separated names from voxels_per_d50",
                            "Hint: e.g. --knobs lbm_tol,fem_bc, or leave --knobs out"]),
    "knobs empty": (lambda t: ["tradeoff", str(TINY), "--out", str(t / "to"), "--knobs", ""],
                    ["--knobs '': names no knob"]),
    "knobs an empty name": (lambda t: ["tradeoff", str(TINY), "--out", str(t / "to"), "--knobs", "lbm_tol,,fem_bc"],
                            ["--knobs 'lbm_tol,,fem_bc': holds an empty name"]),
    "cases empty": (lambda t: ["validate", "--cases", ""], ["--cases '': names no case", "euler_torus", "Hint"]),
    "cases an empty name": (lambda t: ["validate", "--cases", "euler_torus,"], ["holds an empty name"]),
    "stages a name twice": (lambda t: RUN + ["--stages", "dem,dem"],
                            ["--stages 'dem,dem': stage 'dem' is named 2 times; allowed: each once", "Hint"]),
    "json under a file": (lambda t: _validate_json(_file(t) / "x.json"),
                          ["f.txt/x.json: its folder", "f.txt is a file, so the file cannot be written", "Hint"]),
    "json a directory": (lambda t: _validate_json(t), ["is a directory, expected a file", "Hint: e.g. --json"]),
    "json in /proc": (lambda t: _validate_json("/proc/x.json"), ["--json /proc/x.json: lies in /proc", "Hint"]),
    "json a device": (lambda t: _validate_json("/dev/null"), ["--json /dev/null: is a character device", "Hint"]),
    "json in a missing folder": (lambda t: _validate_json(t / "no" / "x.json"),
                                 ["its folder", "does not exist", "Hint: make the folder first"]),
    "json name too long": (lambda t: _validate_json(t / f"{LONG}.json"), ["File name too long", "Hint: shorten"]),
    "json empty": (lambda t: _validate_json(""), ["--json '': the file name is empty", "Hint"]),
}


def _file(tmp):
    (tmp / "f.txt").write_text("mine")
    return tmp / "f.txt"


def _validate_json(path):
    return ["validate", "--cases", "euler_torus", "--json", str(path)]


def _nothing_may_run(monkeypatch):
    """Bad input is refused before any stage, sweep or validation case runs."""
    from multiscale import pipeline, validation

    def refuse(*args, **kwargs):
        raise AssertionError("ran although the input is bad")

    monkeypatch.setattr(pipeline, "run", refuse)
    monkeypatch.setattr(validation, "run_cases", refuse)


@pytest.mark.parametrize("case", sorted(ARG_CASES))
def test_bad_argument_is_one_line(case, tmp_path, capsys, monkeypatch):
    from multiscale.cli import main

    make, words = ARG_CASES[case]
    _nothing_may_run(monkeypatch)
    monkeypatch.chdir(tmp_path)
    rc = main(make(tmp_path))
    captured = capsys.readouterr()
    assert rc == 2 and captured.err.count("\n") == 1 and captured.err.startswith("error: "), captured.err[-2000:]
    for word in words:
        assert word in captured.err, (word, captured.err)
    assert "Traceback" not in captured.err and not captured.out


def test_tradeoff_has_the_force_its_hint_names(tmp_path, capsys, monkeypatch):
    """A base/ made by another scene: the hint names --force, which tradeoff takes and passes on as
    run's --force for base/."""
    from multiscale import pipeline
    from multiscale.cli import main

    args = _another_scenes_base(tmp_path)
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "was made by scene 'other'" in err and "Hint: use another --out, or --force to rerun" in err
    seen = {}

    def run(scene, out, **kwargs):
        seen.update(out=out, **kwargs)
        raise pipeline.PipelineError("stop here")

    monkeypatch.setattr(pipeline, "run", run)
    assert main(args + ["--force"]) == 2
    assert seen["out"] == tmp_path / "to" / "base" and seen["force"] is True and seen["stages"] == ["upscale"]


def test_sigterm_ends_a_run_with_one_line_and_exit_143(tmp_path):
    """SIGTERM (what mpirun passes on for a Ctrl-C, and a batch system's cancel) once ended a run with
    exit 1 and no word; now as Ctrl-C does: the line, the lock released, the next run resumes."""
    import signal
    import subprocess
    import sys
    import time

    scene_file = tmp_path / "dump.toml"
    scene_file.write_text((ROOT / "scenes" / "from_dump.toml").read_text())
    (tmp_path / "data").symlink_to(ROOT / "scenes" / "data")
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "multiscale", "run", str(scene_file), "--out", str(out)],
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    deadline = time.monotonic() + 120
    while not (out / ".lock").exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "terminated (SIGTERM); rerun the same command to resume"
    assert not (out / ".lock").exists() and not (out / "report").exists()
    again = cli("run", str(scene_file), "--out", str(out), cwd=tmp_path)  # resumes where it stopped
    assert again.returncode == 0 and (out / "report" / "report.html").is_file(), again.stderr


def test_the_rank_refusal_spares_dump_scenes_and_dry_runs(tmp_path):
    """A dump scene runs no LIGGGHTS, so its dem_ranks needs no job of that size; a dry run prints
    its plan and says that the run itself would stop."""
    scene_file = tmp_path / "dump.toml"
    scene_file.write_text((ROOT / "scenes" / "from_dump.toml").read_text() + "\n[run]\ndem_ranks = 2\n")
    (tmp_path / "data").symlink_to(ROOT / "scenes" / "data")
    dump = cli("run", str(scene_file), "--stages", "dem", "--out", str(tmp_path / "run"))
    assert dump.returncode == 0, dump.stderr
    dry = cli("run", "demo", "--dry-run", "--out", str(tmp_path / "demo"))
    assert dry.returncode == 0 and dry.stdout.splitlines()[0].startswith("plan for scene 'demo'"), dry.stderr
    assert "note: the run itself would stop: run.dem_ranks = 2: this job has 1 rank(s)" in dry.stdout
    assert not (tmp_path / "demo").exists()


def test_a_fem_mesh_too_large_is_refused_before_the_dem_runs(tmp_path, caplog):
    """The paper's field (10 x 10 x 15 cells in its recorded run) at fem_refine 16 is 3.7e7 tetrahedra,
    which the upscale stage refuses after the DEM and LBM: the run is refused before any stage, with
    nothing written, and a dry run says so. Only what the smallest box the DEM can make (porosity 0.2)
    would not mesh is refused; the message names the largest fem_refine for the expected box, which
    the recorded box's field meshes and one more does not (that one is warned of); a run whose
    stages leave the upscale stage out is not checked."""
    import logging

    from multiscale import pipeline, scene
    from multiscale.upscale._solver import MAX_ELEMENTS, _tetrahedra
    from multiscale.upscale.stage import DENSEST_POROSITY, check_mesh

    text = (ROOT / "scenes" / "paper.toml").read_text()
    text = re.sub(r"fem_refine = \d+", "fem_refine = 16", text).replace("dem_ranks = 2", "dem_ranks = 1")
    (tmp_path / "p16.toml").write_text(text)
    out = tmp_path / "run"
    refused = cli("run", str(tmp_path / "p16.toml"), "--out", str(out))
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1, refused.stderr
    for words in ("analysis.fem_refine = 16", "before the DEM runs", "(about 1500 cells)", "Hint"):
        assert words in refused.stderr, refused.stderr
    assert not out.exists()
    dry = cli("run", str(tmp_path / "p16.toml"), "--out", str(out), "--dry-run")  # the plan, then the refusal
    assert dry.returncode == 2 and dry.stdout.startswith("plan for scene") and not out.exists(), dry.stdout
    assert dry.stderr.strip().splitlines() == refused.stderr.strip().splitlines(), dry.stderr
    most = int(re.search(r"fem_refine <= (\d+)", refused.stderr).group(1))
    assert _tetrahedra((10, 10, 15), most) <= MAX_ELEMENTS < _tetrahedra((10, 10, 15), most + 1)
    s = scene.load(tmp_path / "p16.toml")
    s = scene.from_dict({**s.content(), "analysis": {**s.content()["analysis"], "fem_refine": most + 1}})
    with caplog.at_level(logging.WARNING, logger="multiscale"):
        check_mesh(s)  # the smallest box would still mesh: a warning, not a refusal
    assert any("will likely refuse" in r.getMessage() for r in caplog.records)
    shrink = ((1 - s.loading.target_porosity) / (1 - DENSEST_POROSITY)) ** (1 / 3)
    assert _tetrahedra(tuple(max(1, round(shrink * n / s.cell_size())) for n in s.specimen_size()),
                       most + 1) <= MAX_ELEMENTS
    pipeline.precheck(scene.load(tmp_path / "p16.toml"), pipeline.plan(scene.load(tmp_path / "p16.toml"),
                                                                         out, ["dem"], False))
