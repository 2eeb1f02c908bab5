"""Run directories: stages cached by their inputs, atomic, resumable after a kill, refusing other scenes."""

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from mpi4py import MPI

from multiscale import pipeline, scene
from multiscale.pipeline import PipelineError, Stage, StageFailed, StageNotAvailable

from conftest import ROOT, assert_collective


@pytest.fixture
def tiny():
    return scene.load(ROOT / "scenes" / "tiny.toml")


def counting_stages(log_file):
    """A three-stage registry whose stages write files and log each call."""

    def make(name):
        def function(ctx):
            if ctx.comm.rank == 0:
                with open(log_file, "a") as f:
                    f.write(name + "\n")
            upstream = {k: (v / "out.txt").read_text() for k, v in ctx.inputs.items()}
            (ctx.work_dir / "out.txt").write_text(f"{name}<-{sorted(upstream.items())}")
            return {"name": name}
        return function

    return (
        Stage("a", (), ("specimen.grains",), make("a")),
        Stage("b", ("a",), ("analysis.lbm_tol",), make("b")),
        Stage("c", ("b",), (), make("c")),
    )


def calls(log_file):
    return log_file.read_text().split() if log_file.exists() else []


def test_runs_then_reuses(tiny, tmp_path):
    log_file = tmp_path / "calls.txt"
    out = tmp_path / "run"
    stages = counting_stages(log_file)
    first = pipeline.run(tiny, out, stages=["c"], registry=stages)
    assert [r["action"] for r in first.values()] == ["run"] * 3
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["scene"]["hash"] == tiny.content_hash()
    assert set(manifest["stages"]) == {"a", "b", "c"}
    assert manifest["stages"]["a"]["summary"] == {"name": "a"} and manifest["stages"]["a"]["ranks"] == 1
    assert manifest["stages"]["b"]["inputs"] == {"a": manifest["stages"]["a"]["input_hash"]}
    assert manifest["seed"] == tiny.specimen.seed and manifest["versions"]["multiscale"]
    assert {n: r["version"] for n, r in manifest["stages"].items()} == {s.name: s.version for s in stages}
    mtime = (out / "c" / "out.txt").stat().st_mtime_ns
    second = pipeline.run(tiny, out, stages=["c"], registry=stages)
    assert [r["action"] for r in second.values()] == ["skip"] * 3
    assert calls(log_file) == ["a", "b", "c"]
    assert (out / "c" / "out.txt").stat().st_mtime_ns == mtime
    assert not list(out.glob(".tmp-*"))
    # a killed run's leftovers (a .tmp folder, its dead pid's lock) go also when every stage is reused
    (out / ".tmp-b-0123456789ab").mkdir()
    (out / ".lock").write_text(json.dumps({"pid": 2**22 + 12345, "host": os.uname().nodename}))
    third = pipeline.run(tiny, out, stages=["c"], registry=stages)
    assert [r["action"] for r in third.values()] == ["skip"] * 3 and calls(log_file) == ["a", "b", "c"]
    assert sorted(p.name for p in out.iterdir()) == ["a", "b", "c", "manifest.json"]


def test_wanted_stage_pulls_in_requirements_only(tiny, tmp_path):
    log_file = tmp_path / "calls.txt"
    pipeline.run(tiny, tmp_path / "run", stages=["b"], registry=counting_stages(log_file))
    assert calls(log_file) == ["a", "b"]
    with pytest.raises(PipelineError, match="unknown stage 'x'"):
        pipeline.run(tiny, tmp_path / "run", stages=["x"], registry=counting_stages(log_file))


def test_force_reruns_and_other_scene_is_refused(tiny, tmp_path):
    log_file = tmp_path / "calls.txt"
    out = tmp_path / "run"
    stages = counting_stages(log_file)
    pipeline.run(tiny, out, stages=["c"], registry=stages)
    other = scene.from_dict({**{k: v for k, v in tiny.content().items()},
                             "analysis": {**tiny.content()["analysis"], "lbm_tol": 1e-3}}, name="other")
    with pytest.raises(PipelineError, match=r"made by scene 'tiny'.*analysis.lbm_tol 0.0001 -> 0.001"):
        pipeline.run(other, out, stages=["c"], registry=stages)
    assert calls(log_file) == ["a", "b", "c"]
    # --force reruns the wanted stage; a's inputs are unchanged, so it is reused
    pipeline.run(other, out, stages=["b"], force=True, registry=stages)
    assert calls(log_file) == ["a", "b", "c", "b"]
    # the forced scene now owns the directory; c's input changed, so it reruns, a and b do not
    report = pipeline.run(other, out, stages=["c"], registry=stages)
    assert {k: r["action"] for k, r in report.items()} == {"a": "skip", "b": "skip", "c": "run"}


def test_refusal_names_the_stages_a_change_reruns(tiny, tmp_path):
    """A changed lbm_tol in a finished run's folder: the refusal's hint names the --stages that rerun
    only what the change touches, and with them --force reruns those and reuses the DEM and cells."""
    log_file = tmp_path / "calls.txt"
    names = {"a": "dem", "b": "lbm", "c": "report"}
    stages = [dataclasses.replace(s, name=names[s.name], requires=tuple(names[r] for r in s.requires))
              for s in counting_stages(log_file)]
    def cells(ctx):
        (ctx.work_dir / "out.txt").write_text("cells")
        return {}

    stages.insert(1, Stage("cells", ("dem",), (), cells))
    stages[2] = dataclasses.replace(stages[2], requires=("cells",))
    out = tmp_path / "run"
    sc = dataclasses.replace(tiny, run=dataclasses.replace(tiny.run, stages=("dem", "cells", "lbm", "report")))
    pipeline.run(sc, out, registry=stages)
    other = scene.from_dict({**sc.content(), "analysis": {**sc.content()["analysis"], "lbm_tol": 1e-3}}, name="other")
    hint = r"--force --stages lbm,report reruns only the stages this change touches and keeps dem, cells\)"
    with pytest.raises(PipelineError, match=hint):
        pipeline.run(other, out, registry=stages)
    # an explicit stage list: --force reruns what it names, so the hint says no more than that
    with pytest.raises(PipelineError, match=r"--force to rerun$"):
        pipeline.run(other, out, stages=["report"], registry=stages)
    report = pipeline.run(other, out, stages=["lbm", "report"], force=True, registry=stages)
    assert {k: r["action"] for k, r in report.items()} == {"dem": "skip", "cells": "skip", "lbm": "run",
                                                           "report": "run"}
    assert calls(log_file) == ["a", "b", "c", "b", "c"]  # the functions log their own names


def test_non_run_folder_is_refused(tiny, tmp_path):
    (tmp_path / "precious.txt").write_text("mine")
    with pytest.raises(PipelineError, match="not a multiscale run"):
        pipeline.run(tiny, tmp_path, stages=["a"], registry=counting_stages(tmp_path / "log"))


def test_failed_stage_keeps_its_files_until_the_next_run(tiny, tmp_path):
    def broken(ctx):
        (ctx.work_dir / "half.txt").write_text("half")
        raise RuntimeError(f"boom, see {ctx.work_dir / 'half.txt'}")

    stages = pipeline.replace_stage(counting_stages(tmp_path / "log"), "b", function=broken)
    with pytest.raises(StageFailed, match="stage 'b' failed: RuntimeError: boom") as excinfo:
        pipeline.run(tiny, tmp_path / "run", stages=["c"], registry=stages)
    assert (tmp_path / "run" / "a").is_dir() and not (tmp_path / "run" / "b").exists()
    assert set(json.loads((tmp_path / "run" / "manifest.json").read_text())["stages"]) == {"a"}
    # the file the error names is there to read (it was deleted with the stage's folder before)
    kept = list((tmp_path / "run").glob(".tmp-b-*"))
    assert len(kept) == 1 and (kept[0] / "half.txt").read_text() == "half"
    assert f"its files are kept in {kept[0]} until the next run" in str(excinfo.value)
    pipeline.run(tiny, tmp_path / "run", stages=["c"], registry=counting_stages(tmp_path / "log"))
    assert not list((tmp_path / "run").glob(".tmp-*")) and (tmp_path / "run" / "c").is_dir()


def test_unbuilt_stage_says_so_and_writes_nothing(tiny, tmp_path):
    stages = pipeline.replace_stage(counting_stages(tmp_path / "log"), "b", function=None,
                                    pending="b is not written yet")
    with pytest.raises(StageNotAvailable, match="stage 'b' is not available yet: b is not written yet"):
        pipeline.run(tiny, tmp_path / "run", stages=["c"], registry=stages)
    assert not (tmp_path / "run").exists() and not calls(tmp_path / "log")


def test_stages_a_scene_does_not_need_are_left_out(tmp_path):
    image = scene.from_dict({"source": {"kind": "image", "path": str(ROOT / "scenes/data/rock.tif"),
                                        "voxel_size": 1e-5, "threshold": 125}}, name="rock")
    steps = pipeline.plan(image, tmp_path / "run")
    assert [s.name for s in steps] == ["cells", "topology", "lbm", "upscale", "report"]
    assert [s.name for s in pipeline.plan(image, tmp_path / "run", stages=["lbm"])] == ["cells", "lbm"]
    with pytest.raises(PipelineError, match="nothing to run for a source.kind = 'image' scene"):
        pipeline.plan(image, tmp_path / "run", stages=["dem"])


def test_report_reads_only_the_stages_that_run(tiny, tmp_path):
    names = lambda wanted: [s.name for s in pipeline.plan(tiny, tmp_path / "run", stages=wanted)]  # noqa: E731
    assert names(["report"]) == ["dem", "cells", "report"]
    assert names(["topology", "report"]) == ["dem", "cells", "topology", "report"]
    full = {s.name: s.input_hash for s in pipeline.plan(tiny, tmp_path / "run")}
    part = {s.name: s.input_hash for s in pipeline.plan(tiny, tmp_path / "run", stages=["report"])}
    assert part["cells"] == full["cells"] and part["report"] != full["report"]


KILLED_RUN = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    from multiscale import pipeline, scene
    from multiscale.pipeline import Stage
    out, marker = Path(sys.argv[1]), Path(sys.argv[2])

    def write(name):
        def f(ctx):
            (ctx.work_dir / "x").write_text(name)
            with open(marker.with_suffix(".log"), "a") as log:
                log.write(name + "\\n")
            if name == "b" and not marker.exists():
                marker.write_text("killed once")
                os.kill(os.getpid(), signal.SIGKILL)
            return {}
        return f

    stages = (Stage("a", (), (), write("a")), Stage("b", ("a",), (), write("b")), Stage("c", ("b",), (), write("c")))
    report = pipeline.run(scene.load(sys.argv[3]), out, stages=["c"], registry=stages)
    print(",".join(f"{k}:{v['action']}" for k, v in report.items()))
""")


def test_killed_run_resumes(tmp_path):
    script = tmp_path / "killed.py"
    script.write_text(KILLED_RUN)
    args = [sys.executable, str(script), str(tmp_path / "run"), str(tmp_path / "marker"),
            str(ROOT / "scenes" / "tiny.toml")]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    first = subprocess.run(args, capture_output=True, text=True, env=env)
    assert first.returncode == -9, first.stderr
    assert list((tmp_path / "run").glob(".tmp-b-*")), "the killed stage's temp folder should be left"
    assert not (tmp_path / "run" / "b").exists()
    second = subprocess.run(args, capture_output=True, text=True, env=env)
    assert second.returncode == 0, second.stderr
    assert second.stdout.strip() == "a:skip,b:run,c:run"
    assert (tmp_path / "marker.log").read_text().split() == ["a", "b", "b", "c"]
    assert not list((tmp_path / "run").glob(".tmp-*"))


@pytest.mark.mpi
def test_pipeline_is_collective(tiny, shared_tmp):
    comm = MPI.COMM_WORLD
    log_file = shared_tmp / "calls.txt"
    out = shared_tmp / "run"

    def gather(ctx):
        ranks = ctx.comm.allgather(ctx.comm.rank)
        if ctx.comm.rank == 0:
            (ctx.work_dir / "ranks.json").write_text(json.dumps(ranks))
            (ctx.work_dir / "out.txt").write_text("b")
        return {"size": ctx.comm.size}

    stages = pipeline.replace_stage(counting_stages(log_file), "b", function=gather, collective=True)
    pipeline.run(tiny, out, stages=["c"], registry=stages)
    again = pipeline.run(tiny, out, stages=["c"], registry=stages)
    ranks = json.loads((out / "b" / "ranks.json").read_text())
    assert_collective(ranks == list(range(comm.size)), f"ranks {ranks}")
    assert_collective(all(r["action"] == "skip" for r in again.values()), "second run should reuse")
    assert_collective(calls(log_file) == ["a", "c"], f"calls {calls(log_file)}")


def test_optional_input_finished_earlier_is_read(tiny, tmp_path):
    """`--stages report` after a full run: the report reads the finished stages outside its plan."""
    log_file = tmp_path / "calls.txt"
    base = counting_stages(log_file)
    stages = base + (dataclasses.replace(base[2], name="r", requires=("a",), optional=("b", "c")),)
    pipeline.run(tiny, tmp_path / "run", stages=["c", "r"], registry=stages)
    full = (tmp_path / "run" / "r" / "out.txt").read_text()  # the stage writes what it read
    assert "('a'" in full and "('b'" in full and "('c'" in full
    steps = pipeline.plan(tiny, tmp_path / "run", stages=["r"], registry=stages)
    assert [(s.name, s.action) for s in steps] == [("a", "skip"), ("r", "skip")]  # same inputs: reused
    assert steps[-1].inputs == ("a", "b", "c")
    pipeline.run(tiny, tmp_path / "run", stages=["r"], force=True, registry=stages)
    assert (tmp_path / "run" / "r" / "out.txt").read_text() == full
    fresh = pipeline.plan(tiny, tmp_path / "other", stages=["r"], registry=stages)
    assert fresh[-1].inputs == ("a",)  # nothing finished there: only what the plan runs


# --------------------------------------------------------------------------- hashes, leaves, versions

#: Input hashes of today's declarations. The paper scene's DEM (an hour of LIGGGHTS) is found again by
#: its hash: a change here reruns it, so change these only with the method (and bump the stage version).
PINNED = {
    "paper": {"dem": "5e36c8f6fd1f93218ac29140f0944829386e3295e5c1553f21051070d567b67e"},
    "tiny": {"dem": "9503284e81bd6104cf8bd77de687dba04025780e7e7a1b42375e3970bf8f1de2",
             "cells": "ee554b3b1caded0b98b3f35a9f09556285d25bca44a3ddc156415dad641c9d00",
             "topology": "dc71664ed879e9ec273758fb467150dbfc6ea6257c06cb751843d6d90f42ef04",
             "lbm": "7e8728a0a6328d38377850e5781aecb24cace14a9f97f9e49957807d976ddffa",
             "upscale": "c76c2c12560f8c73290bdfc3801c2c43601a06ffa32bb95a881e65aa83c26cad",
             "report": "9373612bc3a38498fc0b83a4690694b012261426ad45b677a74e86646f25b4dc"},
}


@pytest.mark.parametrize("name", sorted(PINNED))
def test_input_hashes_are_pinned(name, tmp_path):
    sc = scene.load(ROOT / "scenes" / f"{name}.toml")
    planned = {s.name: s.input_hash for s in pipeline.plan(sc, tmp_path / "run")}
    assert {k: planned[k] for k in PINNED[name]} == PINNED[name]
    assert pipeline.stage_hashes(sc) == planned  # a full plan reads every stage: the same hashes


def test_old_import_locations_are_the_same_classes():
    from multiscale import atomic, errors, mpi
    from multiscale.dem import liggghts

    assert scene.SceneError is errors.SceneError and pipeline.PipelineError is errors.PipelineError
    assert pipeline.StageFailed is errors.StageFailed and pipeline.StageNotAvailable is errors.StageNotAvailable
    assert liggghts.DemError is errors.DemError
    assert pipeline.write_json_atomic is atomic.write_json_atomic and pipeline.collective is mpi.collective


def test_atomic_files_honour_the_umask_and_leave_no_temporary(tmp_path):
    from multiscale.atomic import write_json_atomic, write_npz_atomic, write_text_atomic

    old = os.umask(0o027)
    try:
        write_text_atomic(tmp_path / "a.txt", "x")
        write_json_atomic(tmp_path / "b.json", {"k": [1, 2]})
        write_npz_atomic(tmp_path / "c.npz", compressed=True, a=np.arange(3))
    finally:
        os.umask(old)
    assert {p.name: p.stat().st_mode & 0o777 for p in tmp_path.iterdir()} == {
        "a.txt": 0o640, "b.json": 0o640, "c.npz": 0o640}
    assert json.loads((tmp_path / "b.json").read_text()) == {"k": [1, 2]}
    with np.load(tmp_path / "c.npz") as f:
        assert f["a"].tolist() == [0, 1, 2]


def test_a_failed_write_keeps_the_old_file(tmp_path):
    from multiscale.atomic import write_atomic

    (tmp_path / "m.json").write_text("good")

    def half(f):
        f.write(b"half")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space"):
        write_atomic(tmp_path / "m.json", half)
    assert (tmp_path / "m.json").read_text() == "good" and [p.name for p in tmp_path.iterdir()] == ["m.json"]


def test_versions_are_cached_and_leave_no_liggghts_log(tmp_path, monkeypatch):
    from multiscale import versions as v

    monkeypatch.chdir(tmp_path)
    v.liggghts_version.cache_clear()
    v._versions.cache_clear()
    first = v.versions()
    calls = []
    monkeypatch.setattr(v.subprocess, "run", lambda *a, **k: calls.append(a))
    assert v.versions() == first and not calls  # cached: LIGGGHTS is not asked again
    assert list(tmp_path.iterdir()) == []  # `liggghts -h` ran in a temporary folder
    if shutil.which("liggghts"):
        assert first["liggghts"]


@pytest.mark.parametrize("module", ["atomic", "rundir", "stagedef", "registry"])
def test_doctests(module):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(f"multiscale.{module}"))
    assert result.attempted > 0 and result.failed == 0


def test_a_damaged_stage_file_is_named_with_the_stage_to_rerun(tmp_path):
    """A truncated solid.npz gave "BadZipFile: File is not a zip file", a broken JSON file a bare
    JSONDecodeError: the stage reading it now names the file and the stage that wrote it."""
    from multiscale import rundir

    (tmp_path / "manifest.json").write_text("{}")
    cells = tmp_path / "cells"
    cells.mkdir()
    rundir.save_cells(cells, 0.12, np.zeros((1, 2, 2, 2), bool), np.ones((1, 2, 2, 2)))
    (cells / "cells.json").write_text(json.dumps({"snapshots": [{"strain": 0.12, "label": "12"}]}))
    meta, solids = rundir.load_cells(cells)
    assert solids["12"].shape == (1, 2, 2, 2)
    npz = rundir.snapshot_dir(cells, 0.12) / "solid.npz"
    npz.write_bytes(npz.read_bytes()[:40])
    with pytest.raises(PipelineError, match=r"solid.npz: damaged or cut short, it cannot be read \(BadZipFile: .*"
                                            r"Hint: rerun the stage 'cells' and the stages after it \(--force "
                                            r"--stages cells,\.\.\.\)"):
        rundir.load_cells(cells)
    (cells / "cells.json").write_text('{"snapshots": [')
    with pytest.raises(PipelineError, match=r"cells.json: damaged or cut short.*JSONDecodeError.*'cells'"):
        rundir.load_cells(cells)
