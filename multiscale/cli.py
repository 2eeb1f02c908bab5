"""Command line: ``python3 -m multiscale {run,validate,tradeoff,info}``.

Exit status: 0 success, 1 a stage failed while running, 2 bad input (scene,
arguments, run directory), 3 a stage or case that is not available yet.
Under MPI only rank 0 prints.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Sequence

__all__ = ["main"]

log = logging.getLogger("multiscale")

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_NOT_AVAILABLE = 0, 1, 2, 3


class UsageError(ValueError):
    """A bad command-line argument."""


def _rank() -> int:
    from mpi4py import MPI

    return MPI.COMM_WORLD.rank


def _setup_logging(verbosity: int, rank: int) -> None:
    level = {-1: logging.WARNING, 0: logging.INFO}.get(verbosity, logging.DEBUG)
    if rank != 0:
        level = logging.ERROR  # rank-0 output only; errors still surface
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s" if verbosity <= 0 else
                                           "%(asctime)s %(name)s %(levelname)s: %(message)s"))
    root = logging.getLogger("multiscale")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python3 -m multiscale",
                                description="Shear-band micromechanics to permeability: DEM, LBM, FEM.")
    verbosity = p.add_mutually_exclusive_group()
    verbosity.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    verbosity.add_argument("-q", "--quiet", action="store_true", help="warnings and errors only")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run a scene's stages into a run directory")
    r.add_argument("scene", help="scene TOML file, e.g. scenes/tiny.toml")
    r.add_argument("--out", help="run directory (default: runs/<scene name>)")
    r.add_argument("--stages", help="comma-separated stages (default: the scene's run.stages)")
    r.add_argument("--force", action="store_true",
                   help="rerun finished stages; accept a directory made by another scene")

    v = sub.add_parser("validate", help="run the numerical validation cases and print a table")
    v.add_argument("--json", metavar="FILE", help="also write the table as JSON")
    v.add_argument("--cases", help="comma-separated case names (default: all)")

    t = sub.add_parser("tradeoff", help="sweep each costly knob alone: time against error")
    t.add_argument("scene", help="scene TOML file, e.g. scenes/tiny.toml")
    t.add_argument("--out", required=True, help="folder for tradeoff.json, tradeoff.md, figures/ and the runs")
    t.add_argument("--knobs", help="comma-separated knobs (default: all but dem_grains); see README")

    sub.add_parser("info", help="versions of multiscale and its stack, MPI size")
    return p


def _cmd_run(args: argparse.Namespace) -> int:
    from multiscale import pipeline, scene

    sc = scene.load(args.scene)
    out = Path(args.out) if args.out else Path("runs") / sc.name
    stages = [s.strip() for s in args.stages.split(",") if s.strip()] if args.stages else None
    report = pipeline.run(sc, out, stages=stages, force=args.force)
    ran = [n for n, r in report.items() if r["action"] == "run"]
    log.info("run directory: %s (%s)", out.resolve(),
             f"ran {', '.join(ran)}" if ran else "every stage was already finished; nothing to do")
    report_file = out / "report" / "report.html"
    if report_file.is_file():
        log.info("report: %s", report_file.resolve())
    return EXIT_OK


def _cmd_validate(args: argparse.Namespace) -> int:
    from multiscale import validation

    names = [s.strip() for s in args.cases.split(",")] if args.cases else None
    rows = validation.run_cases(names)
    if _rank() == 0:
        print(validation.format_table(rows))
        if args.json:
            from multiscale.pipeline import write_json_atomic

            write_json_atomic(Path(args.json), {"cases": rows})
    return EXIT_OK if all(r["pass"] for r in rows) else EXIT_FAILED


def _cmd_tradeoff(args: argparse.Namespace) -> int:
    from multiscale import scene, tradeoff

    sc = scene.load(args.scene)
    knobs = [k.strip() for k in args.knobs.split(",") if k.strip()] if args.knobs else None
    try:
        tradeoff.tradeoff(sc, Path(args.out), knobs)
    except ValueError as exc:
        if str(exc).startswith("--knobs"):
            raise UsageError(str(exc)) from None
        raise
    log.info("trade-off table: %s", (Path(args.out) / "tradeoff.md").resolve())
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


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = _parser().parse_args(argv)
    rank = _rank()
    _setup_logging(1 if args.verbose else -1 if args.quiet else 0, rank)
    from multiscale.pipeline import PipelineError, StageFailed, StageNotAvailable
    from multiscale.scene import SceneError

    commands = {"run": _cmd_run, "validate": _cmd_validate, "info": _cmd_info, "tradeoff": _cmd_tradeoff}
    try:
        return commands[args.command](args)
    except (SceneError, PipelineError, UsageError) as exc:
        code, message = EXIT_USAGE, f"error: {exc}"
    except StageNotAvailable as exc:
        code, message = EXIT_NOT_AVAILABLE, f"error: {exc}"
    except StageFailed as exc:
        code, message = EXIT_FAILED, f"error: {exc}"
    except KeyboardInterrupt:
        code, message = 130, "interrupted; rerun the same command to resume"
    if rank == 0:
        print(" ".join(message.split()), file=sys.stderr)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
