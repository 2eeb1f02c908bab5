"""Speed against accuracy: sweep each costly knob alone and measure what its time buys.

``python3 -m multiscale tradeoff SCENE --out DIR [--knobs a,b]`` first runs the scene's own
pipeline into ``DIR/base`` (reused when finished), then, for each knob, changes that knob alone
from the scene's setting, times the work it affects and measures the change of the quantities it
affects against the most accurate setting of the sweep (or an exact reference where one exists:
Zick & Homsy for the relaxation time). Writes ``DIR/tradeoff.json`` (rows of knob, value, seconds,
quantity, measured, error), ``DIR/tradeoff.md`` and ``DIR/figures/pareto_<knob>.png``.

LBM knobs are measured on probe cells (up to two band and two host cells of the last snapshot,
re-voxelised from the grains where the knob needs it); FEM knobs on the specimen's cell field;
DEM knobs rerun the pipeline through the upscaling for each value.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from multiscale.atomic import write_json_atomic, write_text_atomic
from multiscale.mpi import collective, world
from multiscale.errors import PipelineError
from multiscale.rundir import (REGIONS, cell_regions, load_cells, load_cells_meta, load_dem_summary, load_lbm,
                               load_levels, load_snapshot, load_upscale, read_manifest, region_indices, stage_dir)
from multiscale.scene import Scene

__all__ = ["KNOBS", "DEFAULT_KNOBS", "tradeoff"]

log = logging.getLogger(__name__)

#: Each knob: the values swept and the most accurate of them (the reference), or "exact".
KNOBS: dict[str, dict[str, Any]] = {
    "voxels_per_d50": {"values": (4, 6, 8, 12, 16, 24), "reference": 24},
    "lbm_tol": {"values": (1e-3, 1e-4, 1e-5, 1e-6, 1e-7), "reference": 1e-7},
    "lbm_precision": {"values": ("float32", "float64"), "reference": "float64"},
    "lbm_walls": {"values": ("halfway", "interpolated"), "reference": "interpolated"},
    "lbm_tau": {"values": (0.6, 0.8, 1.0, 2.0, 5.0), "reference": "exact"},
    "cell_size_d50": {"values": (2, 3, 4, 5, 6), "reference": 6},
    "fem_refine": {"values": (1, 2, 3, 4), "reference": 4},
    "fem_solver": {"values": ("direct", "iterative"), "reference": "direct"},
    # periodic: exact for a periodic medium, and linear bounds it from above (multiscale.upscale docs)
    "fem_bc": {"values": ("no-flow", "linear", "periodic"), "reference": "periodic"},
    "dem_timestep_fraction": {"values": (0.05, 0.1, 0.2, 0.3, 0.4), "reference": 0.05},
    "dem_inertial_number": {"values": (1e-4, 1e-3, 1e-2), "reference": 1e-4},
    "dem_stiffness": {"values": (0.25, 1.0, 4.0, 16.0), "reference": 16.0},
    "dem_grains": {"values": (1.0, 2.0, 4.0, 8.0), "reference": 8.0},
}
#: Swept when ``--knobs`` is not given (dem_grains costs the DEM of an 8x larger specimen: opt in).
DEFAULT_KNOBS = tuple(k for k in KNOBS if k != "dem_grains")
IMAGE_KNOBS = ("lbm_tol", "lbm_precision", "lbm_walls", "lbm_tau", "fem_refine", "fem_solver", "fem_bc")
#: Knobs whose values run other compiled code (numba kernels, FEM forms and solvers): each value is run
#: once untimed before its timed run, so that no row's seconds hold a first compile (the others warm up
#: on their first value)
CODE_KNOBS = ("lbm_precision", "lbm_walls", "fem_bc", "fem_solver")
#: What each knob's seconds time, for tradeoff.md
TIMED = {"fem": "the FEM solve of the specimen's cell field (the solver the stage chooses for the size: MUMPS LU, "
                "or GMRES with AMG above its limit of cells x refine^3)",
         "lbm_tau": "the LBM of a simple-cubic sphere array (c = 0.343) against Zick & Homsy",
         "lbm": "the LBM of the probe cells (up to two band and two host cells of the last snapshot; voxels_per_d50 "
                "and cell_size_d50 re-voxelise them first, untimed)",
         "dem": "every stage of the pipeline, DEM through upscaling"}


def _timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def _k_mean(results) -> float:
    """Mean over cells of trace(k)/3 [m^2]."""
    return float(np.mean([np.trace(r.k_sym) / 3 for r in results]))


# --------------------------------------------------------------------------- probe cells


@dataclasses.dataclass(frozen=True)
class _Probe:
    """What the LBM and FEM knobs work on."""

    images: list            # solid masks of the probe cells at the scene's voxel size
    levels: list            # their wall level sets (cells stage)
    voxel_size: float
    particles: Any          # last snapshot's grains (None for an image)
    cells_meta: dict
    boxes: list             # (lo, hi) of the probe cells
    lbm: dict               # lbm.json of the base run


def _probe(base: Path) -> _Probe:
    meta, images = load_cells(stage_dir(base, "cells"))
    levels = load_levels(stage_dir(base, "cells"))
    last = meta["snapshots"][-1]
    chosen = []
    for region in REGIONS:
        chosen += region_indices(last["cells"], region)[:2]
    particles = None
    if meta["source"] != "image":
        particles, _ = load_snapshot(stage_dir(base, "dem"), last["strain"])
    lbm = load_lbm(stage_dir(base, "lbm"))
    return _Probe(images=[images[last["label"]][i] for i in chosen],
                  levels=[levels[last["label"]][i] for i in chosen], voxel_size=meta["voxel_size"],
                  particles=particles, cells_meta=meta,
                  boxes=[(last["cells"][i]["lo"], last["cells"][i]["hi"]) for i in chosen], lbm=lbm)


def _lbm_knob(scene: Scene, probe: _Probe, knob: str, value) -> list[tuple[str, float, float]]:
    """(quantity, measured, seconds) rows of one LBM or cell-size setting."""
    from multiscale.lbm import permeability
    from multiscale.lbm.stage import solver_options
    from multiscale.voxel import grid_shape, voxelize, wall_distance

    a = scene.analysis
    kwargs = solver_options(scene)  # the scene's solve, as its lbm stage makes it
    walls = value if knob == "lbm_walls" else a.lbm_walls
    images, levels, voxel = probe.images, probe.levels, probe.voxel_size
    d50 = probe.cells_meta["d50"]
    boxes = None
    if knob == "voxels_per_d50":
        voxel = grid_shape(*probe.boxes[0], d50 / value)[1][0]
        boxes = probe.boxes
    elif knob == "cell_size_d50":
        from multiscale import band as bandmod

        band = probe.cells_meta["band"]
        b = bandmod.Band(center=band["center"], thickness=band["thickness"], normal=tuple(band["normal"]),
                         contrast=band["contrast"])
        cells = bandmod.place_cells(b, probe.particles, value * d50, 2, 2, d50=d50,
                                    platen_margin_d50=a.platen_margin_d50, host_gap=a.host_gap)
        voxel = grid_shape(cells[0].lo, cells[0].hi, d50 / a.voxels_per_d50)[1][0]
        boxes = [(c.lo, c.hi) for c in cells]
    elif knob == "lbm_tol":
        kwargs["tol"] = value
    elif knob == "lbm_precision":
        kwargs["precision"] = value
    if boxes is not None:
        images = [voxelize(probe.particles, lo, hi, voxel) for lo, hi in boxes]
        levels = [wall_distance(probe.particles, lo, hi, voxel, img) for (lo, hi), img in zip(boxes, images)]
    if walls == "halfway":
        levels = [None] * len(images)
    results, seconds = _timed(lambda: [permeability(img, voxel, wall_level=lev, **kwargs)
                                       for img, lev in zip(images, levels)])
    rows = [("k_mean_m2", _k_mean(results), seconds)]
    if knob == "voxels_per_d50" and probe.particles is not None:
        # the paper's voxel chi against the exact chi of the same cells (from the spheres, no voxels)
        from multiscale.topology import euler_characteristic, euler_exact_cell

        chi = float(np.mean([euler_characteristic(~img) for img in images]))
        exact = float(np.mean([euler_exact_cell(probe.particles, lo, hi) for lo, hi in boxes]))
        rows.append(("euler_mean", chi, seconds, exact))
    if knob == "cell_size_d50":
        k = np.array([np.trace(r.k_sym) / 3 for r in results])
        rows.append(("k_cell_spread", float(k.std() / k.mean()), seconds))
    return rows


def _tau_knob(scene: Scene, value) -> list[tuple[str, float, float, float]]:
    """A simple-cubic sphere array (c = 0.343, diameter max(16, voxels_per_d50)) against Zick & Homsy."""
    from multiscale.lbm import permeability
    from multiscale.validation import sphere_array, sphere_array_level, zick_homsy_permeability

    diameter = max(16, scene.analysis.voxels_per_d50)
    solid, radius = sphere_array(diameter, 0.343)
    level = sphere_array_level(diameter, 0.343) if scene.analysis.lbm_walls == "interpolated" else None
    result, seconds = _timed(lambda: permeability(solid, 1.0, directions=(0,), tau=value,
                                                  tol=scene.analysis.lbm_tol, wall_level=level))
    return [("k_sphere_array", float(result.k[0, 0]), seconds, zick_homsy_permeability(radius, 0.343))]


def _fem_knob(scene: Scene, probe: _Probe, knob: str, value, comm) -> list[tuple[str, float, float]]:
    from multiscale.upscale import check_tensors, effective_permeability
    from multiscale.upscale.stage import FLOOR, choose_solver, snapshot_field

    meta = probe.cells_meta
    k_sym = [np.asarray(c["k_sym"]) for c in probe.lbm["snapshots"][-1]["cells"]]
    specimen = snapshot_field(meta, k_sym, cell_regions(meta["snapshots"][-1]["cells"]), scene.seed)
    if specimen is not None:
        field, size, _ = specimen
    else:  # an image: its own grid of cells
        field, size = np.asarray(k_sym).reshape(tuple(meta["grid"]) + (3, 3)), meta["cell_size"]
    refine = value if knob == "fem_refine" else scene.analysis.fem_refine
    solver = value if knob == "fem_solver" else choose_solver(field[..., 0, 0].size, refine)
    bc = value if knob == "fem_bc" else scene.analysis.fem_bc
    result, seconds = _timed(lambda: effective_permeability(check_tensors(field, FLOOR), size, refine=refine,
                                                            solver=solver, bc=bc, comm=comm))
    return [("k_eff_normal_m2", float(result.k_eff[2, 2]), seconds),
            ("k_eff_parallel_m2", float(result.k_eff[0, 0]), seconds)]


def _dem_variant(scene: Scene, knob: str, value) -> Scene:
    spec, mat, load = scene.specimen, scene.material, scene.loading
    if knob == "dem_timestep_fraction":
        # the step of both decks, as before in.pack had a key of its own; values above the scene
        # schema's 0.2 and 0.3 are measured on purpose: replace() skips validation
        return dataclasses.replace(scene, loading=dataclasses.replace(load, timestep_fraction=value,
                                                                      packing_timestep_fraction=value))
    if knob == "dem_inertial_number":
        return dataclasses.replace(scene, loading=dataclasses.replace(load, inertial_number=value, strain_rate=None))
    if knob == "dem_stiffness":
        return dataclasses.replace(scene, material=dataclasses.replace(mat, youngs_modulus=mat.youngs_modulus * value))
    return dataclasses.replace(scene, specimen=dataclasses.replace(spec, grains=int(round(spec.grains * value))))


def _dem_knob(scene: Scene, out: Path, knob: str, value, comm, force: bool) -> list[tuple[str, float, float]]:
    from multiscale import pipeline

    variant = _dem_variant(scene, knob, value)
    folder = out / "runs" / f"{knob}_{value:g}"
    pipeline.run(variant, folder, stages=["upscale"], force=force, comm=comm)
    # the seconds each stage took when it ran: a resumed sweep reuses the finished runs
    seconds = sum(s["seconds"] for s in read_manifest(folder)["stages"].values())
    dem = load_dem_summary(stage_dir(folder, "dem"))
    cells = load_cells_meta(stage_dir(folder, "cells"))
    up = load_upscale(stage_dir(folder, "upscale"))["snapshots"][-1]["regions"]
    ratio = up["band"]["fem"]["k_eff"][2][2] / up["host"]["fem"]["k_eff"][2][2]
    return [("peak_stress_ratio", dem["peak_stress_ratio"], seconds),
            ("final_volumetric_strain", dem["final_volumetric_strain"], seconds),
            ("mean_overlap_d50", dem["mean_overlap_d50"], seconds),
            ("band_thickness_m", cells["band"]["thickness"], seconds),
            ("k_band_over_host", ratio, seconds)]


# --------------------------------------------------------------------------- driver


def _measure(scene: Scene, out: Path, probe: _Probe, knob: str, value, comm, force: bool) -> list[tuple]:
    if knob.startswith("dem_"):
        return _dem_knob(scene, out, knob, value, comm, force)
    if knob.startswith("fem_"):
        return _fem_knob(scene, probe, knob, value, comm)
    if knob == "lbm_tau":
        return _tau_knob(scene, value)
    return _lbm_knob(scene, probe, knob, value)


#: What the base run (``out/base``) is asked for: the stages up to the FEM (and those they need)
BASE_STAGES = ("upscale",)
#: What a trade-off folder holds: tradeoff writes nothing else into its ``out``
CONTENTS = ("base", "runs", "figures", "tradeoff.json", "tradeoff.md")


def _check_out(out: Path, force: bool) -> None:
    """A PipelineError for an ``out`` that holds anything but a trade-off's files (even with ``force``:
    they are not ours to overwrite), or a finished trade-off (``tradeoff.json``) without ``force``."""
    leftovers = tuple(f".{name}." for name in CONTENTS)  # an atomic write's .NAME.*.tmp, left by a kill
    try:
        other = sorted(p.name for p in out.iterdir() if p.name not in CONTENTS and not p.name.startswith(leftovers)
                       ) if out.is_dir() else []
    except OSError as exc:
        raise PipelineError(f"--out {out}: cannot be listed ({exc.strerror or exc}). Hint: choose a folder this "
                            "user may read and write") from None
    if out.exists() and not out.is_dir():
        raise PipelineError(f"--out {out}: is a file, not a folder. Hint: choose a new or empty folder for the "
                            "trade-off")
    if other:
        shown = ", ".join(other[:3]) + (f" and {len(other) - 3} more" if len(other) > 3 else "")
        raise PipelineError(f"--out {out}: holds {shown}, so it is not a trade-off folder (only {', '.join(CONTENTS)}; "
                            "--force never writes into other folders). Hint: choose an empty or new folder")
    if (out / "tradeoff.json").exists() and not force:
        raise PipelineError(f"--out {out}: holds a finished trade-off (tradeoff.json). Hint: choose another --out, "
                            "or pass --force to sweep again")


def _check_knobs(scene: Scene, knobs: Sequence[str] | None) -> list[str]:
    """The knobs to sweep: ``knobs``, or the default of the scene's source when ``None``; an empty
    list, an unknown knob or one the scene's source cannot vary is a ValueError."""
    if knobs is not None and not list(knobs):
        raise ValueError(f"--knobs: names no knob; allowed: {', '.join(KNOBS)}. Hint: leave --knobs out to sweep "
                         "the default knobs")
    knobs = list(knobs) if knobs is not None else list(DEFAULT_KNOBS if scene.source.kind != "image" else IMAGE_KNOBS)
    for knob in knobs:
        if knob not in KNOBS:
            import difflib

            near = difflib.get_close_matches(str(knob).lower(), KNOBS, n=1)
            hint = f"did you mean '{near[0]}'?" if near else "leave --knobs out to sweep the default knobs"
            raise ValueError(f"--knobs: unknown knob '{knob}'; allowed: {', '.join(KNOBS)}. Hint: {hint}")
        if knobs.count(knob) > 1:
            raise ValueError(f"--knobs: '{knob}' is named {knobs.count(knob)} times; each knob is swept once. "
                             "Hint: name it once")
        if scene.source.kind != "dem" and knob.startswith("dem_"):
            raise ValueError(f"--knobs: '{knob}' needs a DEM scene (source.kind = 'dem'), this one is "
                             f"'{scene.source.kind}'. Hint: the knobs of this scene: "
                             f"{', '.join(k for k in KNOBS if not k.startswith('dem_'))}")
        if scene.source.kind == "image" and knob not in IMAGE_KNOBS:
            raise ValueError(f"--knobs: '{knob}' re-voxelises grains, which an image has not; allowed for an image "
                             f"scene: {', '.join(IMAGE_KNOBS)}. Hint: pick from those")
    return knobs


def tradeoff(scene: Scene, out, knobs: Sequence[str] | None = None, comm=None, force: bool = False) -> list[dict]:
    """Sweep ``knobs`` (default :data:`DEFAULT_KNOBS`) and write the tables and figures.

    Collective under MPI (rank 0 writes). A setting that fails is logged and kept as a row with
    ``failed`` set, not raised.

    Parameters
    ----------
    scene : Scene
        The scene whose own settings the sweep starts from.
    out : str or Path
        Output folder: ``base/`` (the scene's pipeline), ``tradeoff.json``, ``tradeoff.md``,
        ``figures/pareto_<knob>.png``.
    knobs : sequence of str, optional
        Keys of :data:`KNOBS`; default :data:`DEFAULT_KNOBS` (``IMAGE_KNOBS`` for an image scene).
    comm : mpi4py communicator, optional
        Default :func:`multiscale.mpi.world`.
    force : bool
        As ``multiscale run --force`` for ``out/base``: rerun its finished stages, and accept a
        ``base/`` made by another scene (never a folder that is not a run).

    Returns
    -------
    list of dict
        The rows written to ``tradeoff.json``: ``knob``, ``value``, ``seconds`` [s], ``quantity``,
        ``measured`` (in the quantity's unit, e.g. m^2 for a permeability), ``error`` (relative to
        ``reference``), ``reference``, and ``failed`` for a setting that raised.

    Raises
    ------
    ValueError
        ``knobs`` is empty, a knob is not in :data:`KNOBS`, is a ``dem_`` knob of a dump or image
        scene, or re-voxelises grains in an image scene.
    PipelineError
        ``out`` holds files of its own (not those of :data:`CONTENTS`), or a finished trade-off
        without ``force``.
    Exception
        Whatever the base pipeline run raised (:class:`~multiscale.errors.StageFailed`, ...).

    References
    ----------
    .. [1] Zick, A. A. and Homsy, G. M. (1982). Stokes flow through periodic arrays of spheres.
       J. Fluid Mech. 115, 13-26 (the exact reference of the ``lbm_tau`` knob).
    """
    from multiscale import pipeline

    comm = comm if comm is not None else world()
    knobs = _check_knobs(scene, knobs)
    out = Path(out)
    collective(comm, lambda: _check_out(out, force))
    pipeline.run(scene, out / "base", stages=list(BASE_STAGES), force=force, comm=comm)
    probe = _probe(out / "base")
    rows = []
    for knob in knobs:
        spec = KNOBS[knob]
        measured: dict = {}
        if not knob.startswith("dem_") and knob not in CODE_KNOBS:  # compile the kernels and forms before timing
            _measure(scene, out, probe, knob, spec["values"][0], comm, force)
        for value in spec["values"]:
            log.info("tradeoff: %s = %s", knob, value)
            try:
                if knob in CODE_KNOBS:  # this value's own kernels or forms, compiled untimed
                    _measure(scene, out, probe, knob, value, comm, force)
                measured[value] = _measure(scene, out, probe, knob, value, comm, force)
            except Exception as exc:  # noqa: BLE001 - a setting that fails is a result of the sweep
                log.warning("tradeoff: %s = %s failed: %s", knob, value, exc)
                measured[value] = exc
        rows += _rows(knob, spec, measured)

    def write() -> list[dict]:
        write_json_atomic(out / "tradeoff.json", {"scene": scene.name, "knobs": knobs, "rows": rows})
        write_text_atomic(out / "tradeoff.md", _markdown(scene, rows))
        (out / "figures").mkdir(exist_ok=True)
        for knob in knobs:
            _pareto(rows, knob, out / "figures" / f"pareto_{knob}.png")
        return rows

    return collective(comm, write)


def _rows(knob: str, spec: dict, measured: dict) -> list[dict]:
    rows = []
    reference = spec["reference"]
    if reference != "exact" and isinstance(measured.get(reference), Exception):
        # the most accurate setting failed (e.g. cells too large for the specimen): the next one that ran
        order = list(spec["values"])
        ran = [v for v in order if not isinstance(measured.get(v), Exception)]
        if ran:
            reference = min(ran, key=lambda v: abs(order.index(v) - order.index(reference)))
    for value, got in measured.items():
        if isinstance(got, Exception):
            rows.append({"knob": knob, "value": value, "seconds": None, "quantity": None, "measured": None,
                         "error": None, "reference": None, "failed": f"{type(got).__name__}: {got}"})
            continue
        for item in got:
            quantity, number, seconds = item[:3]
            if len(item) > 3:  # the row carries its own exact reference
                ref = item[3]
                ref_name = "exact (Zick & Homsy 1982)" if reference == "exact" else "exact (euler_exact, the spheres)"
            else:
                ref_rows = measured.get(reference)
                ref = None if isinstance(ref_rows, Exception) else next(r[1] for r in ref_rows if r[0] == quantity)
                ref_name = f"{knob} = {reference}"
            error = None if ref in (None, 0) else abs(number / ref - 1)
            rows.append({"knob": knob, "value": value, "seconds": seconds, "quantity": quantity, "measured": number,
                         "error": error, "reference": ref_name})
    return rows


def _scene_value(scene: Scene, knob: str):
    """The scene's own setting of ``knob`` (the DEM knobs' multipliers are 1 at the scene's)."""
    if knob in ("dem_stiffness", "dem_grains"):
        return 1.0
    if knob == "dem_timestep_fraction":
        return scene.loading.timestep_fraction
    if knob == "dem_inertial_number":
        return scene.loading.inertial_number
    return getattr(scene.analysis, knob, None)


def _timed_what(knob: str) -> str:
    return TIMED["fem" if knob.startswith("fem_") else "dem" if knob.startswith("dem_") else
                 "lbm_tau" if knob == "lbm_tau" else "lbm"]


def _markdown(scene: Scene, rows: list[dict]) -> str:
    knobs = list(dict.fromkeys(r["knob"] for r in rows))
    lines = [f"# Speed-accuracy trade-off: scene `{scene.name}`", "",
             "Error: |measured / reference - 1| against the reference named (the most accurate setting of the "
             "sweep, or an exact value). The scene's own setting is marked *(scene)*. Seconds, per knob:", ""]
    lines += [f"- {knob}: {_timed_what(knob)}" for knob in knobs]
    lines += ["", "| knob | value | seconds | quantity | measured | error | reference |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        value = f"{r['value']}" + (" *(scene)*" if r["value"] == _scene_value(scene, r["knob"]) else "")
        if r.get("failed"):
            lines.append(f"| {r['knob']} | {value} | – | – | failed: {r['failed'][:80]} | – | – |")
            continue
        error = "–" if r["error"] is None else "0" if r["error"] == 0 else f"{100 * r['error']:.2g} %"
        lines.append(f"| {r['knob']} | {value} | {r['seconds']:.2f} | {r['quantity']} | {r['measured']:.4g} | "
                     f"{error} | {r['reference']} |")
    return "\n".join(lines) + "\n"


def _pareto(rows: list[dict], knob: str, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5, 4), dpi=120)
    ax = fig.subplots()
    mine = [r for r in rows if r["knob"] == knob and r.get("error") is not None]
    # the reference itself (error 0) is drawn a decade below the smallest error, with a marker of its own
    nonzero = [r["error"] for r in mine if r["error"] > 0]
    floor = min(nonzero) / 10 if nonzero else 1e-6
    categorical = any(isinstance(r["value"], str) for r in mine)  # no order between the values: no line
    for quantity in sorted({r["quantity"] for r in mine}):
        sel = [r for r in mine if r["quantity"] == quantity]
        errors = [r["error"] if r["error"] > 0 else floor for r in sel]
        line, = ax.plot([r["seconds"] for r in sel], errors, "o" if categorical else "o-", label=quantity)
        exact = [(r["seconds"], e) for r, e in zip(sel, errors) if r["error"] == 0]
        if exact:
            ax.plot(*zip(*exact), "*", ms=11, color=line.get_color(), label=f"{quantity}: the reference (error 0)")
        for r, e in zip(sel, errors):
            ax.annotate(f"{r['value']:g}" if isinstance(r["value"], float) else str(r["value"]), (r["seconds"], e),
                        fontsize=7, textcoords="offset points", xytext=(3, 3))
    seconds = [r["seconds"] for r in mine]
    if seconds and max(seconds) > 10 * min(seconds):  # a log axis over less than a decade crowds its labels
        ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(f"seconds: {_timed_what(knob).split(' (')[0]}", fontsize=8)
    ax.set_ylabel(f"relative error (the reference at {floor:.0e})")
    ax.set_title(f"trade-off: {knob}")
    if mine:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
