"""Command line: ``multiscale {run,scenes,validate,tradeoff,info}`` (also ``python3 -m multiscale``).

Exit status: 0 success, 1 a stage failed while running, 2 bad input (scene,
arguments, run directory, or a dump or image a stage found unusable), 3 a stage or
case that is not available yet.
Under MPI only rank 0 prints.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Sequence

from multiscale._console import quiet_compilers
from multiscale._paths import forbidden_root, lookup_hint, not_regular, path_kind
from multiscale._shipped import find_scene, shipped_scenes

__all__ = ["main"]

log = logging.getLogger("multiscale")

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_NOT_AVAILABLE = 0, 1, 2, 3


class UsageError(ValueError):
    """A bad command-line argument."""


def _rank() -> int:
    from mpi4py import MPI

    return MPI.COMM_WORLD.rank


class _Plain(logging.Formatter):
    """The message alone, a warning's after ``warning: `` (as the one-line errors follow ``error: ``), so
    that it stands out among the progress lines."""

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        return f"warning: {text}" if record.levelno == logging.WARNING else text


def _setup_logging(verbosity: int, rank: int) -> None:
    level = {-1: logging.WARNING, 0: logging.INFO}.get(verbosity, logging.DEBUG)
    if rank != 0:
        level = logging.ERROR  # rank-0 output only; errors still surface
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Plain() if verbosity <= 0 else
                         logging.Formatter("%(asctime)s %(name)s %(levelname)s: %(message)s"))
    root = logging.getLogger("multiscale")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


def _parser() -> argparse.ArgumentParser:
    from multiscale import __version__

    p = argparse.ArgumentParser(prog="multiscale",
                                description="Shear-band micromechanics to permeability: DEM, LBM, FEM.")
    p.add_argument("--version", action="version", version=f"multiscale {__version__}")
    verbosity = p.add_mutually_exclusive_group()
    verbosity.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    verbosity.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run a scene's stages into a run directory")
    r.add_argument("scene", help="scene TOML file, or the name of a shipped scene (multiscale scenes), e.g. tiny")
    r.add_argument("--out", help="run directory (default: runs/<scene name>)")
    r.add_argument("--stages", help="comma-separated stages (default: the scene's run.stages)")
    r.add_argument("--force", action="store_true",
                   help="rerun finished stages; accept a directory made by another scene")
    r.add_argument("--dry-run", action="store_true",
                   help="print the plan (stages to run or reuse, and why) and run nothing")

    sub.add_parser("scenes", help="list the shipped scenes: name, grains, what each is for")

    v = sub.add_parser("validate", help="run the numerical validation cases and print a table")
    v.add_argument("--json", metavar="FILE", help="also write the table as JSON")
    v.add_argument("--cases", help="comma-separated case names (default: all)")

    t = sub.add_parser("tradeoff", help="sweep each costly knob alone: time against error")
    t.add_argument("scene", help="scene TOML file, or the name of a shipped scene, e.g. tiny")
    t.add_argument("--out", required=True, help="folder for tradeoff.json, tradeoff.md, figures/ and the runs")
    t.add_argument("--knobs", help="comma-separated knobs (default: all but dem_grains); see README")
    t.add_argument("--force", action="store_true",
                   help="sweep a finished trade-off again, rerunning its runs (base/, runs/); accept runs made "
                        "by another scene")

    sub.add_parser("info", help="versions of multiscale and its stack, MPI size")
    return p


def _cmd_run(args: argparse.Namespace) -> int:
    from multiscale import pipeline

    sc = _load_scene(args.scene)
    out = _out_path(args.out, f", or leave --out out to use runs/{sc.name}") or Path("runs") / sc.name
    stages = _stage_list(args.stages)
    _check_report_inputs(sc, out, stages, args.force)
    if args.dry_run:
        if _rank() == 0:
            print(_plan_text(sc, out, stages, args.force))
            try:  # a plan to read before starting the job of that size: this process is not that job
                _check_dem_ranks(sc, out, stages, args.force)
            except ValueError as exc:
                print(f"note: the run itself would stop: {exc}")
        # what the run would refuse whatever its job is refused here too (exit 2): a dry run checks a scene
        pipeline.precheck(sc, pipeline.plan(sc, out, stages, args.force))
        return EXIT_OK
    _check_dem_ranks(sc, out, stages, args.force)
    report = pipeline.run(sc, out, stages=stages, force=args.force)
    ran = [n for n, r in report.items() if r["action"] == "run"]
    log.info("run directory: %s (%s)", out.resolve(),
             f"ran {', '.join(ran)}" if ran else "every stage was already finished; nothing to do")
    behind = _stages_behind(sc, out) if stages is not None else []
    if behind:
        log.warning("not finished for these inputs (not in --stages): %s; --stages %s brings them up to date",
                    ", ".join(behind), ",".join(behind))
    report_file = out / "report" / "report.html"
    if report_file.is_file():
        log.info("report: %s%s", report_file.resolve(),
                 " (from before this run: it does not show what this run changed)" if "report" in behind else "")
    return EXIT_OK


def _stages_behind(sc, out: Path) -> list[str]:
    """The scene's stages (``run.stages``) that a plain run would run after this one: not run yet, or
    older than the inputs this run changed."""
    from multiscale import pipeline

    try:
        return [s.name for s in pipeline.plan(sc, out, None, False) if s.action == "run"]
    except pipeline.PipelineError:  # a --force run of another scene: the owner check has its own message
        return []


def _check_dem_ranks(sc, out: Path, stages, force: bool, more: bool = False) -> None:
    """LIGGGHTS that this run would start (a ``dem`` stage to run, or ``more`` DEMs of its own) on
    fewer ranks than ``run.dem_ranks`` is refused before any stage (a dump scene runs no LIGGGHTS)."""
    from multiscale import pipeline
    from multiscale.dem import liggghts
    from multiscale.mpi import world

    if sc.source.kind != "dem" or sc.run.dem_ranks <= world().size:
        return
    if more or any(s.name == "dem" and s.action == "run" for s in pipeline.plan(sc, out, stages, force)):
        liggghts.check_dem_ranks(world().size, sc.run.dem_ranks)


def _load_scene(text: str):
    """The scene ``text`` names (a file, or a preset's name), loaded."""
    from multiscale import scene

    return scene.load(find_scene(text))


def _out_path(text: str | None, default: str = "") -> Path | None:
    """``--out DIR`` as a path (``None`` when not given); an empty or blank name is refused (``default``
    ends the hint: what leaving ``--out`` out does, if anything)."""
    if text is None:
        return None
    if not text.strip():
        raise UsageError(f"--out {text!r}: the folder name is {'empty' if not text else 'only spaces'}. Hint: name "
                         f"a folder, e.g. --out runs/mine{default}")
    return Path(text)


def _name_list(option: str, text: str | None, what: str, allowed: Sequence[str], example: str,
               default: str) -> list[str] | None:
    """``--option a,b`` as a list of names (``None`` when not given); naming nothing, an empty name
    between commas, or a name twice is refused (never read as the default, which ``default`` describes,
    nor quietly taken once)."""
    if text is None:
        return None
    names = [s.strip() for s in text.split(",")]
    if not any(names) or not all(names):
        raise UsageError(f"{option} {text!r}: {f'names no {what}' if not any(names) else 'holds an empty name'}; "
                         f"allowed: comma-separated names from {','.join(allowed)}. Hint: e.g. {option} "
                         f"{example}, or leave {option} out to {default}")
    twice = next((n for n in names if names.count(n) > 1), None)
    if twice is not None:
        raise UsageError(f"{option} {text!r}: {what} {twice!r} is named {names.count(twice)} times; allowed: each "
                         f"once. Hint: e.g. {option} {example}")
    return names


def _stage_list(text: str | None) -> list[str] | None:
    """``--stages a,b`` as a list (``None`` when not given); an empty name is refused."""
    from multiscale.scene import STAGE_NAMES

    return _name_list("--stages", text, "stage", STAGE_NAMES, "dem,cells", "run the scene's run.stages")


def _check_report_inputs(sc, out: Path, stages: list[str] | None, force: bool) -> None:
    """Refuse a selection whose report would miss results: a stage the report reads that is neither
    selected nor finished for this scene in ``out`` (an analysis edit made it stale) would be null."""
    from multiscale import pipeline
    from multiscale.scene import STAGE_NAMES

    def report_inputs(wanted) -> set[str] | None:
        step = next((s for s in pipeline.plan(sc, out, wanted, force) if s.name == "report"), None)
        return None if step is None else set(step.inputs)

    chosen = report_inputs(stages)
    if chosen is None:
        return
    missing = [n for n in STAGE_NAMES if n in report_inputs(list(STAGE_NAMES)) - chosen]
    if missing:
        where, wanted = ("--stages", stages) if stages is not None else ("run.stages", list(sc.run.stages))
        fix = [n for n in STAGE_NAMES if n in set(wanted) | set(missing)]
        raise UsageError(f"{where} {','.join(wanted)}: the report would have no {', '.join(missing)} results "
                         f"(not selected, and not finished with this scene's settings in {out}), so its numbers "
                         f"would be null. Hint: --stages {','.join(fix)}, or leave --stages out")


def _flat(content: dict | None, prefix: str = "") -> dict:
    """``{"analysis": {"lbm_tol": 1e-6}}`` -> ``{"analysis.lbm_tol": 1e-6}`` (lists kept whole)."""
    flat = {}
    for key, value in (content or {}).items():
        if isinstance(value, dict):
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def _changed_keys(sc, manifest: dict, stage_name: str) -> list[str]:
    """The scene keys a stage reads whose value differs from the run recorded in the manifest."""
    from multiscale.registry import by_name
    from multiscale.stagedef import key_covers

    declared = by_name(stage_name).keys
    declared += ("source_files",) if "source" in declared else ()
    old, new = _flat(manifest.get("scene_content")), _flat(sc.content())
    return [f"{k} {old.get(k)!r} -> {new.get(k)!r}" for k in sorted(set(old) | set(new))
            if old.get(k) != new.get(k) and any(key_covers(d, k) or k.startswith(d + ".") for d in declared)]


def _why(step, record: dict | None, forced: bool, folder: Path, changed: list[str], upstream: list[str],
         done: dict | None = None) -> str:
    """Why a planned stage runs, or why it is reused (``done``: the manifest's finished stages, to
    name an input rerun since this stage read it)."""
    if step.action == "skip":
        return f"finished {(record or {}).get('finished', '')}; its scene keys and inputs are unchanged"
    if forced:
        return "--force"
    if record is None:
        return "not run yet"
    if not folder.is_dir():
        return f"its folder {folder} is missing"
    read = record.get("inputs") or {}
    rerun = [r for r, h in read.items() if r not in upstream and (done or {}).get(r, {}).get("input_hash") != h]
    reasons = (["changed " + "; ".join(changed)] if changed else []) + \
        ([f"reads {', '.join(upstream)}, which {'run' if len(upstream) > 1 else 'runs'}"] if upstream else []) + \
        ([f"{', '.join(rerun)} {'were' if len(rerun) > 1 else 'was'} rerun with other inputs since it read "
          f"{'them' if len(rerun) > 1 else 'it'}"] if rerun else [])
    if reasons:
        return "; ".join(reasons)
    return ("its method version changed (the recorded input hash differs)" if "inputs" in record else
            "its method version or an input stage's settings changed (the recorded input hash differs)")


def _plan_text(sc, out: Path, stages: list[str] | None, force: bool) -> str:
    """What ``run --dry-run`` prints: each stage of :func:`multiscale.pipeline.plan`, run or reuse, and why."""
    from multiscale import pipeline
    from multiscale.rundir import stage_dir

    steps = pipeline.plan(sc, out, stages, force)
    manifest = pipeline.read_manifest(out) or {}
    done = manifest.get("stages", {})
    wanted = set(stages if stages is not None else sc.run.stages)
    running = {s.name for s in steps if s.action == "run"}
    width = max(len(s.name) for s in steps)
    lines = [f"plan for scene '{sc.name}' in {out}:"]
    for step in steps:
        why = _why(step, done.get(step.name), force and step.name in wanted, stage_dir(out, step.name),
                   _changed_keys(sc, manifest, step.name), [r for r in step.inputs if r in running], done)
        lines.append(f"  {step.name:<{width}}  {'run' if step.action == 'run' else 'reuse':<5}  {why}")
    lines.append(f"{len(running)} to run, {len(steps) - len(running)} to reuse; nothing was run (--dry-run)")
    return "\n".join(lines)


def _scene_purpose(path: Path) -> str:
    """The first sentence of a scene file's leading comment, without its ``name:`` prefix."""
    words = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        words.append(line.lstrip("#").strip())
    text = " ".join(w for w in words if w)
    text = text.split(": ", 1)[1] if text.split(": ", 1)[0] == path.stem else text
    end = next((i + 1 for i, c in enumerate(text) if c == "." and text[i + 1:i + 2] in ("", " ")), len(text))
    return text[:end]


def _scene_grains(path: Path) -> str:
    """``1,500 grains`` (a DEM scene's specimen, a dump's first snapshot) or ``image``."""
    import gzip

    from multiscale import scene

    sc = scene.load(path)
    if sc.source.kind == "dem":
        return f"{sc.specimen.grains:,} grains"
    if sc.source.kind == "image":
        return "image"
    first = sc.resolve(sc.source.particles[0])
    with (gzip.open if first.suffix == ".gz" else open)(first, "rt") as f:
        lines = [f.readline() for _ in range(4)]
    return f"{int(lines[3]):,} grains" if lines[2].startswith("ITEM: NUMBER OF ATOMS") else "dump"


def _cmd_scenes(_: argparse.Namespace) -> int:
    rows = [(name, _scene_grains(path), _scene_purpose(path)) for name, path in shipped_scenes().items()]
    if _rank() == 0:
        width, grains = max(len(r[0]) for r in rows), max(len(r[1]) for r in rows)
        for name, count, purpose in rows:
            print(f"{name:<{width}}  {count:>{grains}}  {purpose}")
    return EXIT_OK


def _cmd_validate(args: argparse.Namespace) -> int:
    from multiscale import validation
    from multiscale.mpi import collective, world

    names = _name_list("--cases", args.cases, "case", list(validation.cases()), "euler_torus,lbm_poiseuille_slit",
                       "run every case")
    # before any case runs; rank 0 looks (one probe file), every rank gets its verdict
    target = collective(world(), lambda: _json_target(args.json)) if args.json is not None else None
    rows = validation.run_cases(names)
    if _rank() == 0:
        print(validation.format_table(rows))
        if target is not None:
            from multiscale.atomic import write_json_atomic

            try:
                write_json_atomic(target, {"cases": rows})
            except OSError as exc:
                raise UsageError(f"--json {args.json}: could not be written ({exc.strerror or exc}); the table above "
                                 "is all there is. Hint: free disk space or choose another --json") from None
    return EXIT_OK if all(r["pass"] for r in rows) else EXIT_FAILED


def _json_target(text: str) -> Path:
    """``validate --json FILE`` checked before any case runs: a name, not a folder or a device, in an
    existing folder on a disk that this process can write in (a file is made there and removed)."""
    import uuid

    if not text.strip():
        raise UsageError(f"--json {text!r}: the file name is empty. Hint: e.g. --json validation.json")
    path = Path(text)
    try:
        kind, folder, root = path_kind(path), path_kind(path.parent), forbidden_root(path.parent)
    except (OSError, RuntimeError) as exc:  # a name too long; a symlink loop (RuntimeError before Python 3.13)
        raise UsageError(f"--json {text}: cannot be looked up ({getattr(exc, 'strerror', None) or exc}). "
                         f"Hint: {lookup_hint(exc, 'choose another --json, e.g. validation.json')}") from None
    if kind == "directory":
        raise UsageError(f"--json {text}: is a directory, expected a file. Hint: e.g. --json "
                         f"{path / 'validation.json'}")
    if kind not in ("file", "missing"):
        raise UsageError(f"--json {text}: is {not_regular(kind)}. Hint: e.g. --json validation.json")
    if folder != "directory":
        what = "does not exist" if folder == "missing" else f"is {'a file' if folder == 'file' else folder}"
        raise UsageError(f"--json {text}: its folder {path.parent} {what}, so the file cannot be written. Hint: "
                         f"{'make the folder first, or ' if folder == 'missing' else ''}choose another --json")
    if root is not None:
        raise UsageError(f"--json {text}: lies in {root}, a kernel file system, not a folder for results. Hint: "
                         "choose a folder on a disk, e.g. --json validation.json")
    probe = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.probe")
    try:  # os.access says yes to root on a read-only mount
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"--json {text}: cannot write in {path.parent} ({exc.strerror or exc}). Hint: choose a "
                         "writable folder") from None
    return path


def _cmd_tradeoff(args: argparse.Namespace) -> int:
    from multiscale import tradeoff

    sc = _load_scene(args.scene)
    out = _out_path(args.out)
    knobs = _name_list("--knobs", args.knobs, "knob", list(tradeoff.KNOBS), "lbm_tol,fem_bc",
                       "sweep the default knobs (all but dem_grains)")
    if out.is_dir() or not out.exists():  # DEMs it would run, refused before any (a file: tradeoff says)
        dem_knobs = knobs is None or any(k.startswith("dem_") for k in knobs)  # the default sweeps them
        _check_dem_ranks(sc, out / "base", list(tradeoff.BASE_STAGES), args.force, more=dem_knobs)
    try:
        tradeoff.tradeoff(sc, out, knobs, force=args.force)
    except ValueError as exc:
        if str(exc).startswith("--knobs"):
            raise UsageError(str(exc)) from None
        raise
    log.info("trade-off table: %s", (out / "tradeoff.md").resolve())
    return EXIT_OK


def _cmd_info(_: argparse.Namespace) -> int:
    from mpi4py import MPI

    from multiscale.versions import versions

    info = versions()
    info["mpi_size"] = MPI.COMM_WORLD.size
    info["mpi_library"] = MPI.Get_library_version().splitlines()[0].strip()
    if MPI.COMM_WORLD.rank == 0:
        width = max(len(k) for k in info)
        for key, value in info.items():
            print(f"{key:<{width}}  {value if value is not None else 'not installed'}")
    return EXIT_OK


#: Where MPI launchers (OpenMPI, PMIx, MPICH's PMI, Slurm) tell a process its rank, before MPI starts.
RANK_VARIABLES = ("OMPI_COMM_WORLD_RANK", "PMIX_RANK", "PMI_RANK", "SLURM_PROCID")


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    """The parsed arguments; argparse's own output (usage, errors, --help, --version) from the first
    rank alone, so that ``mpirun -n N`` prints it once (every rank still exits with its status)."""
    import contextlib

    rank = next((int(os.environ[v]) for v in RANK_VARIABLES if os.environ.get(v, "").isdigit()), 0)
    if rank == 0:
        return _parser().parse_args(argv)
    with open(os.devnull, "w") as sink, contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        return _parser().parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status.

    The ``multiscale`` logger is set up for the command's duration and restored afterwards, so that
    calling ``main`` from a script or a test leaves the caller's logging as it was.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after the program name (``["run", "tiny", "--out", "runs/tiny"]``);
        ``None`` reads ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit status: 0 success, 1 a stage failed, 2 bad input (scene, arguments, run directory,
        unusable dump or image), 3 a stage or case not available yet, 130 interrupted (Ctrl-C),
        143 terminated (SIGTERM).

    Raises
    ------
    SystemExit
        From :mod:`argparse`: ``--help`` (status 0), or arguments it cannot parse (status 2).
    """
    args = _parse(argv)
    logger = logging.getLogger("multiscale")
    saved = (logger.handlers[:], logger.level, logger.propagate)
    # mpirun passes a Ctrl-C on to the ranks as SIGTERM, as a batch system's cancel does: end as on
    # Ctrl-C (the lock released, one line, a resumable run directory), not silently with exit 1
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminated) if main_thread else None
    try:
        return _main(args)
    finally:
        if main_thread:  # None: a handler set outside Python, which cannot be put back; the default then
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
        logger.handlers[:], logger.propagate = saved[0], saved[2]
        logger.setLevel(saved[1])


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Python runs next (a KeyboardInterrupt, so that every layer treats it as
    Ctrl-C)."""


def _terminated(signum, frame) -> None:
    raise Terminated()


def _main(args: argparse.Namespace) -> int:
    rank = _rank()
    _setup_logging(1 if args.verbose else -1 if args.quiet else 0, rank)
    from multiscale.pipeline import PipelineError, StageFailed, StageNotAvailable
    from multiscale.scene import SceneError

    quiet_compilers()
    commands = {"run": _cmd_run, "scenes": _cmd_scenes, "validate": _cmd_validate, "info": _cmd_info,
                "tradeoff": _cmd_tradeoff}
    try:
        return commands[args.command](args)
    except (SceneError, PipelineError, UsageError) as exc:
        code, message = EXIT_USAGE, f"error: {exc}"
    except StageNotAvailable as exc:
        code, message = EXIT_NOT_AVAILABLE, f"error: {exc}"
    except StageFailed as exc:  # bad input data another MPI rank found (the engine re-raises its own) exits 2
        bad_data = isinstance(exc.__cause__, SceneError) or ": InputDataError: " in str(exc)
        code, message = EXIT_USAGE if bad_data else EXIT_FAILED, f"error: {exc}"
    except Terminated:
        code, message = 143, "terminated (SIGTERM); rerun the same command to resume"
    except KeyboardInterrupt:
        code, message = 130, "interrupted; rerun the same command to resume"
    if rank == 0:
        print(" ".join(message.split()), file=sys.stderr)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
