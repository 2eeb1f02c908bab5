"""The engine: plan, hash, run and commit the stages of a scene into a run directory.

A run directory (layout: :mod:`multiscale.rundir`) holds ``manifest.json`` and one folder per
finished stage. Each stage is written to a temporary folder and renamed into place only when it
finished, so a killed run leaves no half-written stage; the next run cleans the leftovers and
resumes at the first stage whose recorded input hash is missing or differs. A directory made by a
different scene is refused unless ``force=True``, which also reruns every requested stage. One run
at a time writes a directory (a lock file names its holder); a run with nothing to do writes nothing.

This module names no stage: it runs what a registry declares (:class:`~multiscale.stagedef.Stage`,
by default :data:`multiscale.registry.STAGES`). A stage's input hash covers its name, version, the
scene keys it declares and the hashes of the stages it reads. Under MPI every rank calls
:func:`run`; rank 0 alone touches the file system.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import socket
import time
import uuid
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping, Sequence

from multiscale import __version__
from multiscale._console import summary_line
from multiscale._paths import forbidden_root, lookup_hint, path_kind
from multiscale.atomic import write_json_atomic, write_text_atomic
from multiscale.errors import (DeclarationError, PipelineError, RunDirLocked, SceneError, StageFailed,
                               StageNotAvailable)
from multiscale.mpi import allreduce_max, collective, gather_errors, world
from multiscale.rundir import LOCK, MANIFEST, TMP_PREFIX, read_manifest, stage_dir
from multiscale.scene import SCHEMA, Scene, hash_json
from multiscale.stagedef import DeclaredScene, Stage, StageContext, key_covers, settings
from multiscale.versions import versions

__all__ = ["PipelineError", "StageNotAvailable", "StageFailed", "RunDirLocked", "Stage", "StageContext",
           "PlannedStage", "run", "plan", "stage_hashes", "check_registry", "read_manifest", "replace_stage",
           "collective", "write_json_atomic", "write_text_atomic"]

log = logging.getLogger(__name__)

def _default_registry() -> tuple[Stage, ...]:
    from multiscale.registry import STAGES

    return STAGES


# --------------------------------------------------------------------------- declarations


def _valid_key(key: str) -> bool:
    section, _, name = key.partition(".")
    return section in SCHEMA and (not name or name in SCHEMA[section])


def check_registry(registry: Sequence[Stage]) -> None:
    """Check a stage table: unique names, inputs declared earlier, known scene keys, and every
    ``upstream_keys`` entry declared by a stage it requires (directly or further up).

    Parameters
    ----------
    registry : sequence of Stage
        The stage table, in execution order.

    Raises
    ------
    DeclarationError
        For the first problem, naming the stage and the entry.

    Examples
    --------
    >>> a = Stage("a", (), ("analysis.lbm_tol",), None)
    >>> check_registry([a, Stage("b", ("a",), (), None, upstream_keys=("analysis.lbm_tol",))])
    >>> check_registry([Stage("b", ("a",), (), None), a])
    Traceback (most recent call last):
    ...
    multiscale.errors.DeclarationError: stage 'b' reads 'a', which is not declared before it
    """
    by_name: dict[str, Stage] = {}
    for stage in registry:
        if stage.name in by_name:
            raise DeclarationError(f"stage '{stage.name}' is declared twice")
        for other in stage.requires + stage.optional:
            if other not in by_name:
                raise DeclarationError(f"stage '{stage.name}' reads '{other}', which is not declared before it")
        for key in stage.keys + stage.upstream_keys:
            if not _valid_key(key):
                raise DeclarationError(f"stage '{stage.name}' declares scene key '{key}', which the scene schema "
                                       "does not have")
        above, todo = set(), list(stage.requires)
        while todo:
            name = todo.pop()
            if name not in above:
                above.add(name)
                todo.extend(by_name[name].requires)
        for key in stage.upstream_keys:
            if not any(key_covers(k, key) for name in above for k in by_name[name].keys):
                raise DeclarationError(f"stage '{stage.name}' lists '{key}' in upstream_keys, but no stage it "
                                       f"requires ({', '.join(sorted(above)) or 'none'}) declares it")
        by_name[stage.name] = stage


def _applicable(registry: Sequence[Stage], scene: Scene) -> list[Stage]:
    return [s for s in registry if s.applies(scene)]


def _input_hash(stage: Stage, scene: Scene, upstream: Mapping[str, str]) -> str:
    return hash_json({"stage": stage.name, "version": stage.version, "settings": settings(stage.keys, scene),
                      "upstream": dict(upstream)})


def stage_hashes(scene: Scene, registry: Sequence[Stage] | None = None) -> dict[str, str]:
    """Input hash of every stage the scene needs when all of them run (optional inputs included).

    Parameters
    ----------
    scene : Scene
    registry : sequence of Stage, optional
        Default :data:`multiscale.registry.STAGES`.

    Returns
    -------
    dict
        Stage name -> SHA-256 hex digest, in registry order.
    """
    registry = registry if registry is not None else _default_registry()
    hashes: dict[str, str] = {}
    for stage in _applicable(registry, scene):
        inputs = [r for r in stage.requires + stage.optional if r in hashes]
        hashes[stage.name] = _input_hash(stage, scene, {r: hashes[r] for r in inputs})
    return hashes


# --------------------------------------------------------------------------- plan


@dataclass(frozen=True)
class PlannedStage:
    """One step of a plan: ``action`` is ``"run"`` or ``"skip"``; ``inputs`` the stages it reads."""

    name: str
    input_hash: str
    action: str
    inputs: tuple[str, ...] = ()


def _check_out(out: Path) -> None:
    """A one-line PipelineError for an ``--out`` that cannot be a run directory (also one the file
    system cannot look at: a name too long, a symlink loop)."""
    try:
        kind = path_kind(out)
        looped = kind == "a symlink loop"
        root = None if looped else forbidden_root(out)
        first = None if looped else next((q for q in out.resolve().parents if q.exists()), None)
    except (OSError, RuntimeError) as exc:  # a name too long; a loop further up (RuntimeError before Python 3.13)
        raise PipelineError(f"--out {out}: cannot be looked up ({getattr(exc, 'strerror', None) or exc}). "
                            f"Hint: {lookup_hint(exc, 'choose another --out')}") from None
    if root is not None:
        raise PipelineError(f"--out {out}: lies in {root}, a kernel file system, not a folder for results. "
                            "Hint: choose a folder on a disk, e.g. runs/<scene>")
    if kind == "file":
        raise PipelineError(f"--out {out}: is a file, expected a folder. Hint: choose another --out, or move the "
                            "file away")
    if kind.startswith("a symlink to"):
        raise PipelineError(f"--out {out}: is {kind}. Hint: make that folder, remove the link, or choose another "
                            "--out")
    if kind not in ("missing", "directory"):
        raise PipelineError(f"--out {out}: is {kind}, not a folder. Hint: remove it, or choose another --out")
    if first is not None and not first.is_dir():
        raise PipelineError(f"--out {out}: {first} is a file, so no folder can be made under it. "
                            "Hint: choose another --out")


def _check_folder(out: Path, manifest: dict | None) -> None:
    # a lock alone is what a run killed before its first manifest leaves (or a run starting now)
    # not even with force: it replaces a run's stages and clears its .tmp-* folders, never other files
    if manifest is None and out.is_dir() and any(not p.name.startswith(LOCK) for p in out.iterdir()):
        raise PipelineError(f"--out {out}: the folder is not empty and has no {MANIFEST}, so it is not a "
                            "multiscale run (--force reruns a run's stages; it never writes into other folders). "
                            "Hint: choose an empty or new folder")


def _check_owner(out: Path, manifest: dict | None, scene: Scene, changed: list[str], kept: list[str]) -> None:
    """Refuse a run directory made by another scene (``force`` skips this check). ``changed`` are the
    stages this scene would run (inputs changed, or not finished) and ``kept`` the finished ones it leaves
    as they are: where there are both, the hint names the ``--stages`` that rerun only the changed ones."""
    owner = (manifest or {}).get("scene")
    if manifest is None or (owner or {}).get("hash") == scene.content_hash():
        return
    diff = _differences(manifest.get("scene_content") or {}, scene.content())
    shown = "; ".join(diff[:4]) + (f"; ... {len(diff) - 4} more" if len(diff) > 4 else "")
    hint = "use another --out, or --force to rerun"
    if changed and kept:
        hint += (f" (--force --stages {','.join(changed)} reruns only the stages this change touches and "
                 f"keeps {', '.join(kept)})")
    raise PipelineError(f"--out {out} was made by scene '{(owner or {}).get('name')}' and this scene "
                        f"'{scene.name}' differs ({shown or 'content'}). Hint: {hint}")


def _closure(wanted: Sequence[str], registry: Sequence[Stage], scene: Scene) -> list[Stage]:
    """The wanted stages and everything they require, in registry order (stages the scene does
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


def plan(scene: Scene, out_dir: str | Path, stages: Sequence[str] | None = None, force: bool = False,
         registry: Sequence[Stage] | None = None) -> list[PlannedStage]:
    """Decide which stages run and which are reused (no side effects).

    Parameters
    ----------
    scene : Scene
    out_dir : str or Path
        The run directory (need not exist).
    stages : sequence of str, optional
        Stages wanted (default ``scene.run.stages``); the stages they require are added.
    force : bool
        Rerun the wanted stages, and accept a directory made by another scene.
    registry : sequence of Stage, optional
        Default :data:`multiscale.registry.STAGES`.

    Returns
    -------
    list of PlannedStage
        In registry order.

    Raises
    ------
    PipelineError
        ``out_dir`` cannot be a run directory or was made by another scene (without ``force``),
        an unknown or empty stage list, or a manifest that is not a JSON object.
    """
    registry = registry if registry is not None else _default_registry()
    check_registry(registry)
    out = Path(out_dir)
    _check_out(out)
    manifest = read_manifest(out)
    _check_folder(out, manifest)
    done = (manifest or {}).get("stages", {})
    wanted = list(stages) if stages is not None else list(scene.run.stages)
    if not wanted:
        raise PipelineError(f"--stages is empty. Hint: name one or more of {', '.join(s.name for s in registry)}")
    closure = _closure(wanted, registry, scene)
    if not closure:
        raise PipelineError(f"--stages {','.join(wanted)}: nothing to run for a source.kind = "
                            f"'{scene.source.kind}' scene. Hint: ask for one of "
                            f"{', '.join(s.name for s in registry if s.name != 'dem')}")
    names = {s.name for s in closure}

    def finished(name: str, h: str) -> bool:
        return done.get(name, {}).get("input_hash") == h and stage_dir(out, name).is_dir()

    # every stage the scene needs is hashed (registry order is topological), so that an optional input
    # outside this plan is read when it is finished and still valid: `--stages report` after a full run
    hashes: dict[str, str] = {}
    available: set[str] = set()
    planned = []
    for stage in _applicable(registry, scene):
        inputs = tuple(r for r in stage.requires if r in hashes) + \
            tuple(r for r in stage.optional if r in available | names)
        h = _input_hash(stage, scene, {r: hashes[r] for r in inputs})
        hashes[stage.name] = h
        if stage.name in names or finished(stage.name, h):
            available.add(stage.name)
        if stage.name in names:
            forced = force and stage.name in wanted
            action = "skip" if finished(stage.name, h) and not forced else "run"
            planned.append(PlannedStage(stage.name, h, action, inputs))
    if not force:  # after the plan, so that the refusal can name the stages the change reruns
        rerun = [p.name for p in planned if p.action == "run"] if stages is None else []
        _check_owner(out, manifest, scene, rerun, [p.name for p in planned if p.action == "skip"])
    return planned


# --------------------------------------------------------------------------- lock


def _process_start(pid: int) -> str | None:
    """The kernel's start time of process ``pid`` (clock ticks since boot; Linux), or ``None``."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]


def _alive(holder: Mapping) -> bool:
    """Whether the lock's holder (on this host) still runs: its pid exists with the same start time."""
    pid = holder.get("pid")
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # another user's live process
    started = holder.get("process_start")
    return started is None or _process_start(pid) in (None, started)


def _read_lock(lock: Path) -> tuple[str | None, dict]:
    """The lock's text (``None`` when unreadable) and its holder: ``{}`` when the lock names no
    process (unreadable, not JSON, not a JSON object, or no integer ``pid``), so it counts as stale."""
    try:
        text = lock.read_text()
    except (OSError, UnicodeDecodeError):
        return None, {}
    try:
        holder = json.loads(text)
    except ValueError:
        return text, {}
    if not isinstance(holder, dict) or not isinstance(holder.get("pid"), int) or isinstance(holder["pid"], bool):
        return text, {}
    return text, holder


def _acquire(out: Path) -> Path:
    """Create ``out/.lock`` naming this process, taking over a stale one; returns its path.

    Raises
    ------
    RunDirLocked
        A live process (or one on another host) holds it.
    """
    lock = out / LOCK
    me = {"pid": os.getpid(), "host": socket.gethostname(), "process_start": _process_start(os.getpid()),
          "started": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    tmp = out / f"{LOCK}.{uuid.uuid4().hex[:12]}"
    write_json_atomic(tmp, me)
    try:
        for _ in range(3):
            try:
                os.link(tmp, lock)  # atomic: the lock appears whole, or not at all
                return lock
            except FileExistsError:
                pass
            text, holder = _read_lock(lock)
            if text is None and not os.path.lexists(lock):
                continue  # released in the meantime: try again
            if holder.get("host") not in (None, me["host"]) or (holder.get("host") and _alive(holder)):
                since = f" since {holder['started']}" if holder.get("started") is not None else ""
                raise RunDirLocked(
                    f"--out {out} is in use by pid {holder.get('pid')} on host {holder.get('host')}{since} ({lock}). "
                    "Hint: wait for that run to finish, or use another --out; remove the lock file only if that "
                    "run is dead")
            if holder:
                log.warning("taking over the stale lock of pid %s (not running) in %s", holder["pid"], out)
            else:
                log.warning("taking over the lock %s, which names no process (not a JSON object with a pid)", lock)
            _remove_stale(lock, text)
        raise RunDirLocked(f"--out {out}: could not take the lock {lock}. Hint: another run keeps taking it")
    finally:
        tmp.unlink(missing_ok=True)


def _remove_stale(lock: Path, text: str | None) -> None:
    """Remove the lock that was read as ``text`` (``None``: it could not be read); a fresh lock that
    another run put there since is put back (two runs taking over the same stale lock cannot both win)."""
    aside = lock.with_name(f"{LOCK}.stale.{uuid.uuid4().hex[:12]}")
    try:
        os.rename(lock, aside)
    except FileNotFoundError:
        return
    try:
        fresh = aside.read_text() != text
    except (OSError, UnicodeDecodeError):
        fresh = False
    if fresh:
        try:
            os.link(aside, lock)
        except FileExistsError:
            pass
    aside.unlink(missing_ok=True)


def _release(lock: Path) -> None:
    try:
        holder = json.loads(lock.read_text())
        if isinstance(holder, dict) and holder.get("pid") == os.getpid():
            lock.unlink()
    except (OSError, ValueError):
        pass


# --------------------------------------------------------------------------- run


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


def _write_manifest(out: Path, manifest: dict, doing: str) -> None:
    """Write the manifest atomically; a failure leaves the last good one and says so in one line."""
    try:
        write_json_atomic(out / MANIFEST, manifest)
    except OSError as exc:
        raise PipelineError(f"--out {out}: {MANIFEST} could not be written {doing} ({exc.strerror or exc}); the "
                            "last good manifest is kept. Hint: free disk space or make the folder writable, then "
                            "rerun to resume") from None


def _prepare(scene: Scene, out: Path, steps: Sequence[PlannedStage], by_name: Mapping[str, Stage]) -> tuple:
    """Rank 0, before the first stage: refuse unbuilt stages, make the folder, lock it, clean the
    leftovers of a killed run, write the manifest. Returns ``(manifest, lock)``."""
    missing = [s.name for s in steps if s.action == "run" and by_name[s.name].function is None]
    if missing:
        stage = by_name[missing[0]]
        raise StageNotAvailable(f"stage '{stage.name}' is not available yet: {stage.pending}. Nothing was run.")
    try:
        out.mkdir(parents=True, exist_ok=True)
        lock = _acquire(out)
    except OSError as exc:
        raise PipelineError(f"--out {out}: cannot write there ({exc.strerror or exc}). Hint: choose a writable "
                            "folder") from None
    try:
        for leftover in out.glob(f"{TMP_PREFIX}*"):  # from a killed run: the lock says none is running
            shutil.rmtree(leftover, ignore_errors=True)
        manifest = _new_manifest(scene, read_manifest(out))
        _write_manifest(out, manifest, "before the first stage")
    except BaseException:
        _release(lock)
        raise
    return manifest, lock


def _tidy(out: Path) -> None:
    """Rank 0, when every stage is reused: remove a killed run's leftovers (its ``.tmp-*`` folders and
    stale lock), as the next run that runs a stage would. Nothing is touched where another live run
    holds the folder or it cannot be written."""
    if not any(out.glob(f"{TMP_PREFIX}*")) and not (out / LOCK).exists():
        return
    try:  # a run starting in the same instant finds the lock taken and says so (RunDirLocked)
        lock = _acquire(out)
    except (OSError, PipelineError):  # read-only, or a live run's: its folders are in use
        return
    try:
        leftovers = list(out.glob(f"{TMP_PREFIX}*"))  # listed under the lock
        for leftover in leftovers:
            shutil.rmtree(leftover, ignore_errors=True)
        if leftovers:
            log.info("removed %d folder(s) a killed run left in %s", len(leftovers), out)
    finally:
        _release(lock)


def _call(stage: Stage, ctx: StageContext) -> tuple[dict, BaseException | None]:
    """Run one stage function on the ranks its declaration names; ``(summary, error)``."""
    try:
        if stage.collective:
            summary = stage.function(ctx)
        else:
            summary = collective(ctx.comm, lambda: stage.function(ctx))
        return summary or {}, None
    except Exception as exc:  # noqa: BLE001 - made collective by the caller
        return {}, exc


def _commit(out: Path, work: Path, step: PlannedStage, manifest: dict, summary: dict, seconds: float,
            ranks: int, version: str) -> None:
    """Rank 0: rename the finished stage into place and record it in the manifest."""
    final = stage_dir(out, step.name)
    if final.exists():  # forced rerun: move the old result aside, then drop it
        trash = out / f"{TMP_PREFIX}old-{step.name}-{uuid.uuid4().hex[:8]}"
        final.rename(trash)
        work.rename(final)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        work.rename(final)
    manifest["stages"][step.name] = {
        "input_hash": step.input_hash,
        "version": version,  # the stage's method version (part of its input hash): provenance in plain text
        # the inputs it read, by their input hashes: a later rerun of one of them is then named
        "inputs": {r: manifest["stages"][r]["input_hash"] for r in step.inputs if r in manifest["stages"]},
        "seconds": round(seconds, 3),
        "ranks": ranks,  # the job's MPI ranks: the FEM's last bits and every time depend on them
        "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "summary": summary,
    }
    _write_manifest(out, manifest, f"after stage '{step.name}'")


def _run_step(scene: Scene, out: Path, step: PlannedStage, stage: Stage, manifest: dict, comm: Any) -> float:
    """Run one planned stage into a temporary folder and commit it; returns its seconds."""
    log.info("stage %s: running", stage.name)
    # os.mkdir honours the umask, so a colleague can read the stage (mkdtemp would make it 0700)
    work = out / collective(comm, lambda: f"{TMP_PREFIX}{stage.name}-{uuid.uuid4().hex[:12]}")
    collective(comm, work.mkdir)
    view = DeclaredScene(scene, stage.keys + stage.upstream_keys, stage.name)
    ctx = StageContext(scene=view, work_dir=work, inputs={r: stage_dir(out, r) for r in step.inputs}, comm=comm,
                       manifest=manifest)
    start = time.perf_counter()
    summary, error = _call(stage, ctx)
    errors = gather_errors(comm, error)
    seconds = allreduce_max(comm, time.perf_counter() - start)
    if any(errors):
        bad_input = isinstance(error, (PipelineError, SceneError, StageNotAvailable))
        if comm.rank == 0 and bad_input:
            shutil.rmtree(work, ignore_errors=True)
        comm.barrier()
        if bad_input:
            raise error  # bad input found inside the stage: its own one-line message
        # the failed stage's files stay for the user to read (the error may name its logs); the
        # next run of this folder removes them with the other .tmp-* leftovers
        raise StageFailed(f"stage '{stage.name}' failed: {next(e for e in errors if e)} (its files are kept in "
                          f"{work} until the next run)") from error
    collective(comm, lambda: _commit(out, work, step, manifest, summary, seconds, comm.size, stage.version))
    # the stage's result in one line, where the DEM's own lines and the bare timings had said nothing of it
    log.info("stage %s: done in %.1f s%s", stage.name, seconds, f": {summary_line(summary)}" if summary else "")
    return seconds


def run(scene: Scene, out_dir: str | Path, *, stages: Sequence[str] | None = None, force: bool = False,
        comm: Any = None, registry: Sequence[Stage] | None = None) -> dict[str, dict]:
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
    registry : sequence of Stage, optional
        The stage table (default :data:`multiscale.registry.STAGES`).

    Returns
    -------
    dict
        Stage name -> ``{"action": "run"|"skip", "seconds": float}``.

    Raises
    ------
    PipelineError
        Bad ``--out``, another scene's directory, a directory another run holds
        (:class:`~multiscale.errors.RunDirLocked`), a manifest that cannot be read or written.
    StageNotAvailable, StageFailed
    """
    comm = comm if comm is not None else world()
    registry = registry if registry is not None else _default_registry()
    out = Path(out_dir)
    by_name = {s.name: s for s in registry}
    steps = collective(comm, lambda: plan(scene, out, stages, force, registry))
    report = {s.name: {"action": "skip", "seconds": 0.0} for s in steps}
    if all(s.action == "skip" for s in steps):  # nothing to run: no stage is written (a read-only folder is fine)
        log.info("every stage is finished and unchanged in %s", out)
        if comm.rank == 0:
            _tidy(out)
        return report

    def locked_plan() -> tuple:
        manifest, lock = _prepare(scene, out, steps, by_name)
        try:  # what another run finished before the lock was taken is reused
            return plan(scene, out, stages, force, registry), manifest, lock
        except BaseException:
            _release(lock)
            raise

    collective(comm, lambda: precheck(scene, steps, registry))
    steps, manifest, lock = collective(comm, locked_plan)
    try:
        for step in steps:
            if step.action == "skip":
                log.info("stage %s: unchanged, reusing %s", step.name, stage_dir(out, step.name))
                continue
            seconds = _run_step(scene, out, step, by_name[step.name], manifest, comm)
            report[step.name] = {"action": "run", "seconds": seconds}
    finally:
        if comm.rank == 0:
            _release(lock)
    return report


def precheck(scene: Scene, steps: Sequence[PlannedStage], registry: Sequence[Stage] | None = None) -> None:
    """Run the :attr:`~multiscale.stagedef.Stage.precheck` of every stage that ``steps`` (a :func:`plan`)
    will run, before any of them starts.

    Parameters
    ----------
    scene : Scene
    steps : sequence of PlannedStage
        The run's plan.
    registry : sequence of Stage, optional
        The stage table (default :data:`multiscale.registry.STAGES`).

    Raises
    ------
    SceneError, InputDataError
        A stage that would refuse the scene after the stages before it had run.
    """
    by_name = {s.name: s for s in (registry if registry is not None else _default_registry())}
    for step in steps:
        check = by_name[step.name].precheck
        if step.action == "run" and check is not None:
            check(scene)


def replace_stage(registry: Sequence[Stage], name: str, **changes: Any) -> tuple[Stage, ...]:
    """A copy of ``registry`` with stage ``name`` changed (used by tests and entry points).

    Parameters
    ----------
    registry : sequence of Stage
        The stage table.
    name : str
        The stage to change; a name no stage has changes nothing.
    **changes
        New values of :class:`~multiscale.stagedef.Stage` fields (``function=...``, ``version=...``).

    Returns
    -------
    tuple of Stage
        The table in the same order, ``name``'s entry replaced (``dataclasses.replace``).

    Raises
    ------
    TypeError
        A keyword of ``changes`` is no field of :class:`~multiscale.stagedef.Stage`.

    Examples
    --------
    >>> table = (Stage("a", (), (), None), Stage("b", ("a",), (), None))
    >>> [s.version for s in replace_stage(table, "b", version="2")] == [table[0].version, "2"]
    True
    """
    return tuple(dataclasses.replace(s, **changes) if s.name == name else s for s in registry)
