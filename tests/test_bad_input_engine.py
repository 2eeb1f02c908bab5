"""Run directories that cannot be used, and two runs into one: each ends in one clear line.

Table-driven: every case names what it sets up, the exit status of ``multiscale run`` and the
words its one-line message must hold. Nothing here runs a real stage (the plan refuses first, or
a registry of cheap stages is used), so the file belongs to the fast suite.
"""

import json
import os
import socket
import subprocess
from pathlib import Path

import pytest

from multiscale import cli, pipeline, scene
from multiscale.errors import PipelineError, RunDirLocked
from multiscale.pipeline import Stage

from conftest import ROOT

TINY = ROOT / "scenes" / "tiny.toml"


def cheap_stages():
    def write(name):
        def function(ctx):
            (ctx.work_dir / "out.txt").write_text(name)
            return {"name": name}
        return function

    return (Stage("a", (), ("specimen.grains",), write("a")), Stage("b", ("a",), (), write("b")))


def _file(tmp):
    (tmp / "f.txt").write_text("mine")
    return tmp / "f.txt"


def _under_file(tmp):
    return _file(tmp) / "run"


def _manifest(text):
    def make(tmp):
        (tmp / "run").mkdir()
        (tmp / "run" / "manifest.json").write_text(text)
        return tmp / "run"
    return make


def _lock(holder):
    def make(tmp):
        (tmp / "run").mkdir()
        (tmp / "run" / ".lock").write_text(json.dumps(holder(tmp)))
        return tmp / "run"
    return make


def _live_holder(tmp):
    sleeper = subprocess.Popen(["sleep", "60"])
    (tmp / "sleeper.pid").write_text(str(sleeper.pid))
    return {"pid": sleeper.pid, "host": socket.gethostname(), "started": "2026-12-13T12:00:00+00:00",
            "process_start": pipeline._process_start(sleeper.pid)}


CLI_CASES = {
    # name: (make the --out folder from tmp_path, exit status, words of the message)
    "out is a file": (_file, 2, ["--out", "f.txt", "is a file, expected a folder", "Hint"]),
    "out under a file": (_under_file, 2, ["f.txt is a file, so no folder can be made under it", "Hint"]),
    "out under /proc": (lambda tmp: Path("/proc/self/run"), 2, ["lies in /proc", "kernel file system", "Hint"]),
    "out under /sys": (lambda tmp: Path("/sys/kernel/run"), 2, ["lies in /sys", "Hint"]),
    "manifest is a list": (_manifest("[1, 2]"), 2, ["manifest.json holds a JSON array, expected a JSON object",
                                                    "Hint: use another --out"]),
    "manifest is a string": (_manifest('"run"'), 2, ["holds a JSON string, expected a JSON object"]),
    "manifest stages not an object": (_manifest('{"stages": [1]}'), 2, ["'stages' is not an object", "Hint"]),
    "manifest is not JSON": (_manifest("{"), 2, ["manifest.json is unreadable", "Hint: use another --out"]),
    "manifest scene a string": (_manifest('{"scene": "x"}'), 2, ["'scene' is a JSON string, expected a JSON object"]),
    "manifest scene content a list": (_manifest('{"scene_content": [1, 2]}'), 2,
                                      ["'scene_content' is a JSON array", "Hint: use another --out"]),
    "folder of something else": (lambda tmp: _file(tmp).parent, 2, ["not a multiscale run", "Hint"]),
    "run directory in use": (_lock(_live_holder), 2, ["is in use by pid", f"on host {socket.gethostname()}",
                                                      "since 2026-12-13T12:00:00", "Hint: wait"]),
    "in use from another host": (_lock(lambda tmp: {"pid": 1, "host": "elsewhere", "started": "yesterday"}), 2,
                                 ["in use by pid 1 on host elsewhere since yesterday", "only if that run is dead"]),
    "in use, no start time": (_lock(lambda tmp: {"pid": 1, "host": "elsewhere"}), 2,
                              ["in use by pid 1 on host elsewhere (", "Hint: wait"]),
}


def test_force_never_writes_into_a_folder_that_is_not_a_run(tmp_path, capsys):
    """--force reruns a run's stages: a folder without a manifest keeps every file, and the message
    does not suggest --force."""
    out = tmp_path / "mine"
    (out / "cells").mkdir(parents=True)
    (out / "cells" / "important.txt").write_text("mine")
    (out / ".tmp-notes").mkdir()
    before = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    rc = cli.main(["run", str(TINY), "--out", str(out), "--stages", "dem", "--force"])
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert rc == 2 and len(err) == 1 and "not a multiscale run" in err[0], err
    assert "pass --force" not in err[0]
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == before


@pytest.mark.parametrize("case", sorted(CLI_CASES))
def test_bad_run_directory_is_one_line(case, tmp_path, capsys):
    make, status, words = CLI_CASES[case]
    out = make(tmp_path)
    before = sorted(p.name for p in out.iterdir()) if out.is_dir() else None
    try:
        # a held lock is met only when a stage runs: the scene's own stage list would start LIGGGHTS,
        # so the run asks for a stage that is unchanged nowhere and is refused at the lock
        rc = cli.main(["run", str(TINY), "--out", str(out), "--stages", "dem"])
    finally:
        if (tmp_path / "sleeper.pid").exists():
            os.kill(int((tmp_path / "sleeper.pid").read_text()), 9)
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert rc == status and len(err) == 1, err
    for word in words:
        assert word in err[0], (word, err[0])
    assert "Traceback" not in err[0] and "None" not in err[0]
    if before is not None:
        assert sorted(p.name for p in out.iterdir()) == before  # nothing written, the lock left alone


def test_stale_lock_of_a_dead_process_is_taken_over(tmp_path):
    dead = subprocess.Popen(["true"])
    dead.wait()
    out = tmp_path / "run"
    out.mkdir()
    (out / ".lock").write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname(), "started": "earlier"}))
    tiny = scene.load(TINY)
    report = pipeline.run(tiny, out, stages=["b"], registry=cheap_stages())
    assert [r["action"] for r in report.values()] == ["run", "run"] and not (out / ".lock").exists()


@pytest.mark.parametrize("text", ["[1, 2]", '"run"', "{}", '{"host": "elsewhere"}', '{"pid": "7", "host": "x"}', "{"])
def test_lock_that_names_no_process_is_taken_over(text, tmp_path, caplog):
    """Not a JSON object, or no integer pid: like an unreadable lock, stale (it was never written by a
    run), taken over once with a warning that names no 'pid None'."""
    out = tmp_path / "run"
    out.mkdir()
    (out / ".lock").write_text(text)
    with caplog.at_level("WARNING", logger="multiscale"):
        report = pipeline.run(scene.load(TINY), out, stages=["b"], registry=cheap_stages())
    assert [r["action"] for r in report.values()] == ["run", "run"] and not (out / ".lock").exists()
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1 and "which names no process" in warnings[0] and "None" not in warnings[0], warnings


def test_lock_of_a_reused_pid_is_stale(tmp_path):
    """The pid lives, but it is another process (its start time differs): the lock is taken over."""
    out = tmp_path / "run"
    out.mkdir()
    (out / ".lock").write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "started": "earlier",
                                           "process_start": "1"}))
    pipeline.run(scene.load(TINY), out, stages=["a"], registry=cheap_stages())
    assert (out / "a" / "out.txt").read_text() == "a" and not (out / ".lock").exists()


def test_second_run_is_refused_while_the_first_holds_the_lock(tmp_path):
    tiny, out = scene.load(TINY), tmp_path / "run"
    seen = {}

    def second_run(ctx):
        with pytest.raises(RunDirLocked) as info:
            pipeline.run(tiny, out, stages=["b"], force=True, registry=cheap_stages())
        seen["message"] = str(info.value)
        (ctx.work_dir / "out.txt").write_text("a")
        return {}

    stages = pipeline.replace_stage(cheap_stages(), "a", function=second_run)
    pipeline.run(tiny, out, stages=["b"], registry=stages)
    assert f"is in use by pid {os.getpid()} on host {socket.gethostname()}" in seen["message"]
    assert (out / "b" / "out.txt").read_text() == "b"  # the first run was not disturbed


def test_finished_run_with_nothing_to_do_writes_nothing(tmp_path, monkeypatch):
    """Also in a read-only folder: the manifest is not rewritten, no lock is taken."""
    tiny, out = scene.load(TINY), tmp_path / "run"
    pipeline.run(tiny, out, stages=["b"], registry=cheap_stages())
    listing = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}

    def read_only(*args, **kwargs):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr("multiscale.atomic.os.open", read_only)
    monkeypatch.setattr("multiscale.pipeline.os.link", read_only)
    report = pipeline.run(tiny, out, stages=["b"], registry=cheap_stages())
    assert [r["action"] for r in report.values()] == ["skip", "skip"]
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == listing


def test_read_only_folder_with_work_to_do_is_one_line(tmp_path, monkeypatch):
    def read_only(*args, **kwargs):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr("multiscale.atomic.os.open", read_only)
    with pytest.raises(PipelineError, match=r"^--out .*run: cannot write there \(Read-only file system\)\. Hint"):
        pipeline.run(scene.load(TINY), tmp_path / "run", stages=["a"], registry=cheap_stages())


def test_manifest_write_that_fails_keeps_the_last_good_manifest(tmp_path, monkeypatch):
    """Disk full after stage a: a one-line error, the manifest written before the stage is intact,
    and the next run resumes."""
    from multiscale import atomic

    tiny, out = scene.load(TINY), tmp_path / "run"
    real, writes = atomic.write_atomic, []

    def full_disk(path, write):
        writes.append(Path(path).name)
        if Path(path).name == "manifest.json" and writes.count("manifest.json") == 2:
            raise OSError(28, "No space left on device")
        real(path, write)

    monkeypatch.setattr(atomic, "write_atomic", full_disk)
    with pytest.raises(PipelineError, match=r"manifest.json could not be written after stage 'a' \(No space left "
                                            r"on device\); the last good manifest is kept\. Hint"):
        pipeline.run(tiny, out, stages=["b"], registry=cheap_stages())
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["scene"]["hash"] == tiny.content_hash() and manifest["stages"] == {}
    assert not (out / ".lock").exists()
    monkeypatch.setattr(atomic, "write_atomic", real)
    report = pipeline.run(tiny, out, stages=["b"], registry=cheap_stages())
    assert [r["action"] for r in report.values()] == ["run", "run"]


def test_empty_stage_list_is_refused(tmp_path):
    with pytest.raises(PipelineError, match="--stages is empty. Hint: name one or more of a, b"):
        pipeline.plan(scene.load(TINY), tmp_path / "run", stages=[], registry=cheap_stages())


def test_bad_data_found_inside_a_stage_keeps_its_own_message(tmp_path, capsys):
    """A SceneError (e.g. a dump that cannot be read) raised by a stage is bad input: exit 2, its
    own line, not wrapped as a failure of the stage; nothing of the stage is kept."""
    def bad_dump(ctx):
        raise scene.InputDataError("source.particles[0] = 'x.dump': no ITEM: ATOMS section. Hint: ...")

    tiny, out = scene.load(TINY), tmp_path / "run"
    stages = pipeline.replace_stage(cheap_stages(), "b", function=bad_dump)
    with pytest.raises(scene.InputDataError, match=r"^source.particles\[0\] = 'x.dump': no ITEM"):
        pipeline.run(tiny, out, stages=["b"], registry=stages)
    assert sorted(p.name for p in out.iterdir()) == ["a", "manifest.json"]
