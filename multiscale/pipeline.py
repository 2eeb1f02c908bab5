"""Run directories: stages in order, cached by their inputs, written atomically, resumable.

A run directory ``DIR`` holds ``manifest.json`` and one folder per finished
stage.  Each stage is written to a temporary folder and renamed into place
only when it finished, so a killed run leaves no half-written stage; the next
run cleans the leftovers and resumes at the first stage whose recorded input
hash is missing or differs.  A directory made by a different scene is refused
unless ``force=True``, which also reruns every requested stage.

Only this module knows the order of the stages.  Under MPI every rank calls
:func:`run`; rank 0 alone touches the file system, the stage functions
themselves are collective.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import tempfile
import time
import uuid
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from multiscale import __version__
from multiscale.scene import STAGE_NAMES, Scene, hash_json
from multiscale.versions import versions

__all__ = ["PipelineError", "StageNotAvailable", "StageFailed", "Stage", "StageContext", "STAGES",
           "run", "read_manifest", "plan", "collective", "write_json_atomic", "write_text_atomic", "replace_stage"]

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"


class PipelineError(ValueError):
    """A run that cannot start as asked (a user error: wrong directory, unknown stage)."""


class StageNotAvailable(RuntimeError):
    """A stage that is not implemented yet; nothing is written for it."""


class StageFailed(RuntimeError):
    """A stage raised while running; its partial output was discarded."""


@dataclass(frozen=True)
class StageContext:
    """What a stage function receives.

    Attributes
    ----------
    scene : Scene
    work_dir : Path
        Empty folder to write this stage's output into (renamed into place on success).
    inputs : Mapping[str, Path]
        Output folders of the stages it requires.
    comm : mpi4py.MPI.Comm
    """

    scene: Scene
    work_dir: Path
    inputs: Mapping[str, Path]
    comm: Any


def _always(scene: Scene) -> bool:
    return True


@dataclass(frozen=True)
class Stage:
    """One pipeline stage.

    Attributes
    ----------
    name : str
    requires : tuple of str
        Stages whose output it reads (those that apply to the scene).
    settings : callable
        ``Scene -> dict``: the part of the scene its output depends on.
    function : callable or None
        ``StageContext -> dict`` (a JSON-able summary); ``None`` while not built.
    pending : str
        What is missing, said when ``function`` is ``None``.
    applies : callable
        ``Scene -> bool``: whether the scene needs this stage at all (an image needs no DEM).
    optional : tuple of str
        Stages it also reads when they run with it or finished earlier and are still valid (the
        report reads what ran).
    version : str
        Version of the stage's output format and method, part of its input hash: bump it when the
        same inputs would give different output (default: the package version).
    """

    name: str
    requires: tuple[str, ...]
    settings: Callable[[Scene], dict]
    function: Callable[[StageContext], dict] | None = None
    pending: str = ""
    applies: Callable[[Scene], bool] = _always
    optional: tuple[str, ...] = ()
    version: str = __version__


def _section(*names: str, keys: Mapping[str, Sequence[str]] | None = None) -> Callable[[Scene], dict]:
    """Settings function taking whole sections and, from others, chosen keys (``source`` with
    the stamps of the files it reads)."""

    def settings(scene: Scene) -> dict:
        content = scene.content()
        out = {n: content[n] for n in names}
        if "source" in names:
            out["source_files"] = scene.source_stamps()
        for section, wanted in (keys or {}).items():
            out[section] = {k: content[section][k] for k in wanted}
        return out

    return settings


def _dem(ctx: StageContext) -> dict:
    from multiscale.dem.stage import import_dumps, run_dem

    if ctx.scene.source.kind == "dump":
        summary = collective(ctx.comm, lambda: import_dumps(ctx.scene, ctx.work_dir))
        return {k: summary[k] for k in ("source", "d50", "grains")}
    # LIGGGHTS runs as its own MPI job with run.dem_ranks ranks, started from rank 0
    summary = collective(ctx.comm, lambda: run_dem(ctx.scene, ctx.work_dir))
    return {k: summary[k] for k in ("packing_porosity", "consolidated_porosity", "start_stress_ratio_xx_zz",
                                    "start_stress_ratio_yy_zz", "peak_stress_ratio", "residual_stress_ratio",
                                    "rotation_band_over_host", "love_weber_vs_platen_max_rel_err")}


def _cells(ctx: StageContext) -> dict:
    from multiscale.voxel.stage import cells_stage

    return collective(ctx.comm, lambda: cells_stage(ctx.scene, ctx.work_dir, ctx.inputs.get("dem")))


def _topology(ctx: StageContext) -> dict:
    from multiscale.topology.stage import topology_stage

    return collective(ctx.comm, lambda: topology_stage(ctx.scene, ctx.work_dir, ctx.inputs["cells"],
                                                        ctx.inputs.get("dem")))


def _lbm(ctx: StageContext) -> dict:
    from multiscale.lbm.stage import lbm_stage

    return lbm_stage(ctx.scene, ctx.work_dir, ctx.inputs["cells"], ctx.comm)


def _upscale(ctx: StageContext) -> dict:
    from multiscale.upscale.stage import upscale_stage

    return upscale_stage(ctx.scene, ctx.work_dir, ctx.inputs["cells"], ctx.inputs["lbm"], ctx.comm)


def _report(ctx: StageContext) -> dict:
    from multiscale.report import report_stage

    manifest = read_manifest(ctx.work_dir.parent)
    return collective(ctx.comm, lambda: report_stage(ctx.scene, ctx.work_dir, dict(ctx.inputs), manifest))


def _grains(scene: Scene) -> bool:
    return scene.source.kind != "image"


_ANALYSIS_CELLS = ["cell_size_d50", "cells_in_band", "cells_in_host", "voxels_per_d50", "min_band_contrast",
                   "host_gap", "platen_margin_d50"]

STAGES: tuple[Stage, ...] = (
    Stage("dem", (), _section("specimen", "material", "loading", "source", keys={"run": ["dem_ranks"]}), _dem,
          applies=_grains, version="dem-3"),
    Stage("cells", ("dem",), _section("source", keys={"analysis": _ANALYSIS_CELLS}), _cells),
    Stage("topology", ("dem", "cells"), _section(keys={"analysis": ["platen_margin_d50", "cheeger_samples"]}),
          _topology),
    Stage("lbm", ("cells",), _section(keys={"analysis": ["lbm_tol", "lbm_precision", "lbm_walls"]}), _lbm),
    Stage("upscale", ("cells", "lbm"), _section(keys={"analysis": ["fem_refine", "fem_bc"]}), _upscale),
    Stage("report", ("cells",), _section(), _report, optional=("dem", "topology", "lbm", "upscale")),
)
assert tuple(s.name for s in STAGES) == STAGE_NAMES


# --------------------------------------------------------------------------- helpers


def _world() -> Any:
    from mpi4py import MPI

    return MPI.COMM_WORLD


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename (never half-written)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json_atomic(path: Path, data: Any) -> None:
    """Write JSON to ``path`` atomically (see :func:`write_text_atomic`)."""
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def read_manifest(out_dir: str | Path) -> dict | None:
    """The manifest of a run directory, or ``None`` when there is none."""
    path = Path(out_dir) / MANIFEST
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise PipelineError(f"{path} is unreadable ({exc}). Hint: remove it or use another --out") from None


def _closure(wanted: Sequence[str], registry: Sequence[Stage], scene: Scene) -> list[Stage]:
    """The wanted stages and everything they require, in pipeline order (stages the scene does
    not need, like the DEM of an image, are left out)."""
    by_name = {s.name: s for s in registry}
    for name in wanted:
        if name not in by_name:
            raise PipelineError(f"--stages: unknown stage '{name}'; allowed: {', '.join(by_name)}")
    needed: set[str] = set()
    todo = [n for n in wanted if by_name[n].applies(scene)]
    while todo:
        name = todo.pop()
        if name not in needed:
            needed.add(name)
            todo.extend(r for r in by_name[name].requires if by_name[r].applies(scene))
    return [s for s in registry if s.name in needed]


def _differences(old: Mapping, new: Mapping, prefix: str = "") -> list[str]:
    out = []
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out.extend(_differences(a, b, f"{prefix}{key}."))
        elif a != b:
            out.append(f"{prefix}{key} {a!r} -> {b!r}")
    return out


@dataclass(frozen=True)
class PlannedStage:
    name: str
    input_hash: str
    action: str  # "run" or "skip"
    inputs: tuple[str, ...] = ()  # the stages it reads


def plan(scene: Scene, out_dir: str | Path, stages: Sequence[str] | None = None, force: bool = False,
         registry: Sequence[Stage] = STAGES) -> list[PlannedStage]:
    """Decide which stages run and which are reused (no side effects).

    Raises
    ------
    PipelineError
        ``out_dir`` was made by another scene (without ``force``), or an unknown stage.
    """
    out = Path(out_dir)
    manifest = read_manifest(out)
    if manifest is None and out.exists() and any(out.iterdir()):
        if not force:
            raise PipelineError(f"--out {out}: the folder is not empty and has no {MANIFEST}, so it is not a "
                                "multiscale run. Hint: choose an empty or new folder, or pass --force")
    if manifest is not None and manifest.get("scene", {}).get("hash") != scene.content_hash() and not force:
        diff = _differences(manifest.get("scene_content", {}), scene.content())
        shown = "; ".join(diff[:4]) + (f"; ... {len(diff) - 4} more" if len(diff) > 4 else "")
        raise PipelineError(
            f"--out {out} was made by scene '{manifest.get('scene', {}).get('name')}' and this scene "
            f"'{scene.name}' differs ({shown or 'content'}). Hint: use another --out, or --force to rerun")
    done = (manifest or {}).get("stages", {})
    wanted = list(stages) if stages is not None else list(scene.run.stages)
    hashes: dict[str, str] = {}
    planned = []
    closure = _closure(wanted, registry, scene)
    if not closure:
        raise PipelineError(f"--stages {','.join(wanted)}: nothing to run for a source.kind = "
                            f"'{scene.source.kind}' scene. Hint: ask for cells, lbm, upscale or report")
    names = {s.name for s in closure}

    def finished(name: str, h: str) -> bool:
        return done.get(name, {}).get("input_hash") == h and (out / name).is_dir()

    # every stage the scene needs is hashed (registry order is topological), so that an optional input
    # outside this plan is read when it is finished and still valid: `--stages report` after a full run
    available: set[str] = set()
    for stage in registry:
        if not stage.applies(scene):
            continue
        inputs = tuple(r for r in stage.requires if r in hashes) + \
            tuple(r for r in stage.optional if r in available | names)
        h = hash_json({"stage": stage.name, "version": stage.version, "settings": stage.settings(scene),
                       "upstream": {r: hashes[r] for r in inputs}})
        hashes[stage.name] = h
        if stage.name in names or finished(stage.name, h):
            available.add(stage.name)
        if stage.name in names:
            forced = force and stage.name in wanted
            action = "skip" if finished(stage.name, h) and not forced else "run"
            planned.append(PlannedStage(stage.name, h, action, inputs))
    return planned


def _new_manifest(scene: Scene, previous: dict | None) -> dict:
    """The manifest for this run: the previous one's stage records (still valid where their
    input hashes match, see :func:`plan`) under this scene's identity."""
    now = datetime.now(timezone.utc).isoformat(timespec="seconds")
    manifest = {"created": now, "stages": {}, **(previous or {})}
    manifest.update({
        "multiscale_version": __version__,
        "scene": {"name": scene.name, "path": scene.path, "hash": scene.content_hash()},
        "scene_content": scene.content(),
        "seed": scene.seed,
        "versions": versions(),
        "updated": now,
    })
    return manifest


def collective(comm: Any, fn: Callable[[], Any]) -> Any:
    """Run ``fn`` on rank 0 and broadcast its result, re-raising its error on every rank."""
    result, error = None, None
    if comm.rank == 0:
        try:
            result = fn()
        except Exception as exc:  # noqa: BLE001 - re-raised on all ranks below
            error = exc
    result, error = comm.bcast((result, error), root=0)
    if error is not None:
        raise error
    return result


def run(scene: Scene, out_dir: str | Path, *, stages: Sequence[str] | None = None, force: bool = False,
        comm: Any = None, registry: Sequence[Stage] = STAGES) -> dict[str, dict]:
    """Run a scene's stages into ``out_dir``, reusing finished ones.

    Parameters
    ----------
    scene : Scene
    out_dir : str or Path
        Run directory (created if missing).
    stages : sequence of str, optional
        Stages wanted (default: ``scene.run.stages``); the stages they require are added.
    force : bool
        Rerun the wanted stages even when finished, and accept a directory made by another scene.
    comm : mpi4py communicator, optional
        Defaults to ``MPI.COMM_WORLD``; every rank must call.
    registry : sequence of Stage
        The stage table (the default is the pipeline's own).

    Returns
    -------
    dict
        Stage name -> ``{"action": "run"|"skip", "seconds": float}``.

    Raises
    ------
    PipelineError, StageNotAvailable, StageFailed
    """
    comm = comm if comm is not None else _world()
    out = Path(out_dir)
    by_name = {s.name: s for s in registry}
    steps = collective(comm, lambda: plan(scene, out, stages, force, registry))

    def prepare() -> dict:
        missing = [s.name for s in steps if s.action == "run" and by_name[s.name].function is None]
        if missing:
            stage = by_name[missing[0]]
            raise StageNotAvailable(f"stage '{stage.name}' is not available yet: {stage.pending}. "
                                    "Nothing was run.")
        out.mkdir(parents=True, exist_ok=True)
        for leftover in out.glob(".tmp-*"):  # from a killed run
            shutil.rmtree(leftover, ignore_errors=True)
        manifest = _new_manifest(scene, read_manifest(out))
        write_json_atomic(out / MANIFEST, manifest)
        return manifest

    manifest = collective(comm, prepare)
    report: dict[str, dict] = {}
    for step in steps:
        stage = by_name[step.name]
        if step.action == "skip":
            log.info("stage %s: unchanged, reusing %s", stage.name, out / stage.name)
            report[stage.name] = {"action": "skip", "seconds": 0.0}
            continue
        log.info("stage %s: running", stage.name)
        work = Path(collective(comm, lambda: tempfile.mkdtemp(prefix=f".tmp-{stage.name}-", dir=out)))
        inputs = {r: out / r for r in step.inputs}
        ctx = StageContext(scene=scene, work_dir=work, inputs=inputs, comm=comm)
        start = time.perf_counter()
        error = None
        try:
            summary = stage.function(ctx) or {}
        except Exception as exc:  # noqa: BLE001 - made collective below
            error, summary = exc, {}
        errors = comm.allgather(None if error is None else f"{type(error).__name__}: {error}")
        seconds = comm.allreduce(time.perf_counter() - start, op=_max_op())
        if any(errors):
            if comm.rank == 0:
                shutil.rmtree(work, ignore_errors=True)
            comm.barrier()
            first = next(e for e in errors if e)
            if error is not None and isinstance(error, (PipelineError, StageNotAvailable)):
                raise error
            raise StageFailed(f"stage '{stage.name}' failed: {first}") from error

        def commit() -> None:
            final = out / stage.name
            if final.exists():  # forced rerun: move the old result aside, then drop it
                trash = out / f".tmp-old-{stage.name}-{uuid.uuid4().hex[:8]}"
                final.rename(trash)
                work.rename(final)
                shutil.rmtree(trash, ignore_errors=True)
            else:
                work.rename(final)
            manifest["stages"][stage.name] = {
                "input_hash": step.input_hash,
                "seconds": round(seconds, 3),
                "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                "summary": summary,
            }
            write_json_atomic(out / MANIFEST, manifest)

        collective(comm, commit)
        log.info("stage %s: done in %.1f s", stage.name, seconds)
        report[stage.name] = {"action": "run", "seconds": seconds}
    return report


def _max_op() -> Any:
    from mpi4py import MPI

    return MPI.MAX


def replace_stage(registry: Sequence[Stage], name: str, **changes: Any) -> tuple[Stage, ...]:
    """A copy of ``registry`` with stage ``name`` changed (used by tests and entry points)."""
    return tuple(dataclasses.replace(s, **changes) if s.name == name else s for s in registry)
