"""The ``dem`` pipeline stage: packing, simple shear, snapshots, curves, summary and figures."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from multiscale.dem import liggghts
from multiscale.dem.data import Contacts, Particles
from multiscale.dem.io import read_dump, read_contacts, read_particles
from multiscale.dem.vtk import write_series, write_snapshot_vtk, write_vtk_particles  # noqa: F401 - re-exported
from multiscale.rundir import load_snapshot, save_snapshot, snapshot_dir, snapshot_label  # noqa: F401 - re-exported
from multiscale.scene import InputDataError, Scene, check_dump_band
from multiscale.stagedef import Stage, StageContext

__all__ = ["run_dem", "import_dumps", "snapshot_dir", "snapshot_label", "load_snapshot", "write_vtk_particles"]

log = logging.getLogger(__name__)

#: Largest difference between the consolidated porosity and ``loading.target_porosity`` that the
#: summary calls a match (a check, not a target: the isotropic compaction decides the porosity).
POROSITY_TOLERANCE = 0.02
#: Fraction of the shear curve (by strain, at its end) averaged into the residual stress ratio.
RESIDUAL_FRACTION = 0.25

#: Largest relative deviation of the platen normal stress from the target while shearing
#: (tiny and demo scenes: 3-4 %).
STRESS_TOLERANCE = 0.25


def _rotations(path: Path, dt: float, n: int, steps) -> dict:
    """Accumulated rotation vectors (n, 3) at each of ``steps``: the sum over the averaging segments
    that end by that step of the segment-mean angular velocity times the segment time.

    The dump (``fix ave/atom`` every segment, sorted by id) is read once.
    """
    wanted = sorted(int(s) for s in steps)
    out, rotation, previous = {}, np.zeros((n, 3)), None
    for block in path.read_text().split("ITEM: TIMESTEP")[1:]:
        lines = block.strip().splitlines()
        step = int(lines[0])
        while wanted and wanted[0] < step:
            out[wanted.pop(0)] = rotation.copy()
        if previous is not None:
            rows = np.loadtxt(lines[8:], ndmin=2)
            rotation += rows[np.argsort(rows[:, 0]), 1:4] * (step - previous) * dt
        previous = step
    for step in wanted:
        out[step] = rotation.copy()
    return out


def _markers(logfile: Path) -> dict:
    """Steps the decks print as ``MULTISCALE <what> at step N ...`` (compacted, relaxed,
    consolidated, snapshot <label>), and for in.pack whether each servo phase settled and the
    pressure [Pa] it settled at (``<phase>_settled``, ``<phase>_pressure``)."""
    out = {}
    for line in logfile.read_text(errors="replace").splitlines():
        words = line.split()
        if len(words) > 4 and words[0] == "MULTISCALE" and "at" in words and "step" in words:
            k = words.index("step")
            name = "_".join(words[1:k - 1])
            out[name] = int(words[k + 1])
            if "settled" in words:
                out[name + "_settled"] = words[words.index("settled") + 1] == "1"
            if "pressure" in words:
                out[name + "_pressure"] = float(words[words.index("pressure") + 1])
    return out


def _pack_phase_steps(plan, marks: dict) -> dict:
    """Steps of each phase of in.pack (fast compaction, servo without and with friction) from the
    plan and the markers of its log (:func:`_markers`)."""
    return {"pack_fast": plan.pack.fast_steps, "pack_frictionless": marks["compacted"] - plan.pack.fast_steps,
            "pack_friction": marks["relaxed"] - marks["compacted"]}


def _curves(path: Path) -> dict:
    data = np.loadtxt(path, ndmin=2)
    cols = ["step", "time", "gamma", "sigma_zz", "tau", "z_bottom", "z_top", "height", "shear_rate", "coordination"]
    return {name: data[:, i] for i, name in enumerate(cols)}


def _platen_ids(packed_dump: Path, d50: float) -> np.ndarray:
    """Ids of the grains glued to the platens (the deck's rule, applied to the same packed file)."""
    _, rows, columns = read_dump(packed_dump)
    z = rows[:, columns.index("z")]
    ids = rows[:, columns.index("id")].astype(np.int64)
    return ids[(z < z.min() + d50) | (z > z.max() - d50)]


def _mean_overlap(particles: Particles, contacts: Contacts) -> float:
    gap = np.linalg.norm(contacts.branch, axis=1) - particles.radius[contacts.i] - particles.radius[contacts.j]
    overlap = -gap[gap < 0]
    return float(overlap.mean()) if overlap.size else 0.0


def _figures(out: Path, curves: dict, snapshots: dict, band) -> list[str]:
    """The stress-dilatancy curve and the rotation maps at about 6 % and the last snapshot, into
    ``out/figures``; their file names."""
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    strains = sorted(snapshots)
    _stress_figure(curves, strains, figures / "stress_dilatancy.png")
    made = ["stress_dilatancy.png"]
    # one colour scale for every map, the last snapshot's 99th percentile (a few loose rattlers spin far
    # more than the rest; the bar's arrow says they are clipped), so that the maps compare
    top = max(float(np.percentile(np.linalg.norm(snapshots[strains[-1]].rotation, axis=1), 99)), 1e-12)
    for strain in sorted({min(strains, key=lambda s: abs(s - 0.06)), strains[-1]}):
        name = f"rotation_{100 * strain:g}.png"
        _rotation_figure(snapshots[strain], strain, band, strains[-1], top, figures / name)
        made.append(name)
    return made


def _stress_figure(curves: dict, strains: list, path: Path) -> None:
    """Stress ratio and volumetric strain against shear strain, the snapshots' strains marked."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4), dpi=130)
    ax = fig.subplots()
    ax.plot(100 * curves["shear_strain"], curves["stress_ratio"], color="tab:blue")
    ax.set_xlabel("shear strain [%]")
    ax.set_ylabel("stress ratio τ/σn at the platens", color="tab:blue")
    for k, strain in enumerate(strains):
        ax.axvline(100 * strain, color="0.6", lw=0.6, ls=":", label=None if k else "snapshots")
    twin = ax.twinx()
    twin.plot(100 * curves["shear_strain"], 100 * curves["volumetric_strain"], color="tab:red")
    twin.set_ylabel("volumetric strain [%] (dilation > 0)", color="tab:red")
    ax.set_title("Simple shear: stress ratio and dilatancy")
    if strains:
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)


def _rotation_figure(particles: Particles, strain: float, band, band_strain: float, top: float, path: Path) -> None:
    """The grains cut by the mid-plane normal to x, drawn as their sections (to scale), coloured by
    the magnitude of their rotation since the shear began."""
    from matplotlib.collections import EllipseCollection
    from matplotlib.figure import Figure

    x, lo, hi = particles.x, particles.box_lo, particles.box_hi
    mid = 0.5 * (lo[0] + hi[0])
    cut = np.abs(x[:, 0] - mid) < particles.radius
    section = 2 * np.sqrt(particles.radius[cut] ** 2 - (x[cut, 0] - mid) ** 2)  # the section's diameter
    fig = Figure(figsize=(5, 6), dpi=130)
    ax = fig.subplots()
    art = EllipseCollection(section, section, np.zeros(len(section)), units="xy", offsets=x[cut][:, 1:],
                            offset_transform=ax.transData, cmap="viridis", edgecolors="none")
    art.set_array(np.linalg.norm(particles.rotation[cut], axis=1))
    art.set_clim(0, top)
    ax.add_collection(art)
    ax.set_xlim(lo[1], hi[1])
    ax.set_ylim(x[cut, 2].min() - particles.radius.max(), x[cut, 2].max() + particles.radius.max())
    if band is not None:
        for z in (band.center - band.thickness / 2, band.center + band.thickness / 2):
            # red over viridis's dark grains, named in the title: black lines and a legend box on the map were lost
            ax.axhline(z, color="tab:red", lw=1.2, ls="--")
    ax.set_aspect("equal")
    ax.set_xlabel("y [m]")
    ax.set_ylabel("z [m] (shear-gradient axis)")
    ax.set_title(f"grain rotation at {100 * strain:g} % shear strain\n(sections of the grains cut by the "
                 f"mid-plane x = {mid:.3g} m, to scale)"
                 + ("" if band is None else f"\ndashed red: the band at {100 * band_strain:g} %"), fontsize=9)
    fig.colorbar(art, ax=ax, extend="max", label="rotation since the shear began |∫ω dt| [rad]")
    fig.tight_layout()
    fig.savefig(path)


def run_dem(scene: Scene, out: Path, ranks: int | None = None, comm=None) -> dict:
    """Pack, shear and post-process one scene into ``out`` (the files: README, "Run directories").

    Collective: every rank of ``comm`` (default ``MPI.COMM_WORLD``) calls it; LIGGGHTS runs on the
    first ``ranks`` of them (default ``run.dem_ranks``; in this process above ``comm.size`` refused),
    rank 0 alone post-processes the files while the others sleep.

    Parameters
    ----------
    scene : Scene
        A DEM scene (``specimen``, ``material``, ``loading``, ``run``).
    out : Path
        The stage's folder: ``pack/``, ``shear/``, snapshot folders, curves, summary, figures.
    ranks : int, optional
        LIGGGHTS ranks (default ``run.dem_ranks``).
    comm : mpi4py.MPI.Comm, optional
        Default ``MPI.COMM_WORLD``.

    Returns
    -------
    dict
        The summary (also written to ``out/summary.json``) on every rank. Among its keys:
        ``packing_porosity``, ``consolidated_porosity``, ``start_stress_ratio_xx_zz`` and ``_yy_zz``
        (K at the start of shear), ``peak_stress_ratio``, ``residual_stress_ratio`` (the mean over
        the last quarter of the shear), ``final_volumetric_strain``, ``normal_stress_max_rel_dev``,
        ``snapshots`` (per snapshot: ``strain``, the measured ``gamma``, the Love-Weber ``stress``
        [Pa] and the platens' ``platen_sigma_zz`` and ``platen_tau`` [Pa]), ``band`` (centre,
        thickness [m], normal), ``rotation_band_over_host``, ``steps`` per phase, ``timestep``,
        ``critical_timestep`` [s], ``shear_rate`` [1/s], ``inertial_number``, ``liggghts_seconds``
        and ``particle_steps_per_s_per_core``.
    """
    comm = comm if comm is not None else liggghts.world()
    out = Path(out).resolve()  # LIGGGHTS runs in its own folder: every path it is given must be absolute
    ranks = liggghts.dem_ranks(comm, ranks or scene.run.dem_ranks)
    plan = liggghts.plan(scene)
    if comm.rank == 0:
        log.info("DEM: dt = %.3g s packing, %.3g s shear (%.2f and %.2f of the Rayleigh step %.3g s), shear rate "
                 "%.3g 1/s, I = %.2g", plan.pack_timestep, plan.timestep, scene.loading.packing_timestep_fraction,
                 scene.loading.timestep_fraction, plan.critical_timestep, plan.shear_rate, plan.inertial_number)
        empty = scene.specimen.radius_classes - len(plan.radii)
        if empty:
            log.warning("DEM: %d of the %d radius classes round to no grain at %d grains (diameters %.3g to %.3g "
                        "m are inserted): the specimen misses the grading's tail. Hint: more grains or fewer "
                        "specimen.radius_classes", empty, scene.specimen.radius_classes, scene.specimen.grains,
                        2 * min(plan.radii), 2 * max(plan.radii))
    pack_dir, shear_dir = out / "pack", out / "shear"
    pack_seconds = liggghts.run_deck("in.pack", plan.pack_vars(scene, pack_dir), pack_dir, ranks,
                                     "MULTISCALE pack done", comm=comm)
    liggghts.on_root(comm, lambda: _check_pack(scene, plan, pack_dir))
    shear_seconds = liggghts.run_deck("in.shear", plan.shear_vars(scene, pack_dir / "packed.data", shear_dir),
                                      shear_dir, ranks, "MULTISCALE shear done", comm=comm)
    return liggghts.on_root(comm, lambda: _shear_summary(scene, out, plan, ranks, pack_seconds, shear_seconds))


def _check_pack(scene: Scene, plan, pack_dir: Path) -> None:
    """Raise DemError unless in.pack settled and inserted every grain (rank 0)."""
    pack_steps = _markers(pack_dir / "in.pack.log")
    for phase in ("compacted", "relaxed"):
        if not pack_steps.get(f"{phase}_settled", False):
            raise liggghts.DemError(
                f"loading.normal_stress = {scene.loading.normal_stress:g}: in.pack's isotropic servo did not settle "
                f"at it ({'frictionless' if phase == 'compacted' else 'with friction'}, {plan.pack.max_chunks} chunks "
                f"of {plan.pack.chunk} steps; allowed: within {plan.pack.p_tol:g} of it; log "
                f"{pack_dir / 'in.pack.log'}). Hint: at a stress this low against youngs_modulus = "
                f"{scene.material.youngs_modulus:g} the grains barely touch; raise normal_stress or soften the grains")
    packed = read_particles(pack_dir / "packed.dump")
    if packed.n != scene.specimen.grains:
        raise liggghts.DemError(f"in.pack inserted {packed.n} of {scene.specimen.grains} grains. Hint: the "
                                "sparse insertion box is too small for this grading")


def _shear_curves(scene: Scene, plan, raw: dict, packed: Particles) -> tuple[dict, float, bool]:
    """The shear curves from the consolidated state on, its porosity, and the porosity check."""
    shearing = raw["shear_rate"] > 0
    start = int(np.argmax(shearing)) if shearing.any() else len(raw["step"]) - 1
    first = max(start - 1, 0)  # the last sample before shear: the consolidated state
    h0 = raw["height"][first]
    volume0 = float(np.prod(packed.period)) * raw["height"] / raw["height"][0]
    porosity = 1.0 - packed.solid_volume() / volume0
    consolidated = float(porosity[first])
    porosity_ok = abs(consolidated - scene.loading.target_porosity) <= POROSITY_TOLERANCE
    if not porosity_ok:
        log.warning("DEM: the isotropic compaction gave porosity %.4f, loading.target_porosity is %.4f (tolerance "
                    "%.2f); the run goes on with the packing's own porosity", consolidated,
                    scene.loading.target_porosity, POROSITY_TOLERANCE)
    sel = slice(first, None)
    sigma = raw["sigma_zz"][sel]
    curves = {
        "shear_strain": raw["gamma"][sel].tolist(),
        "stress_ratio": (raw["tau"][sel] / sigma).tolist(),
        "normal_stress": sigma.tolist(),
        "volumetric_strain": ((raw["height"][sel] - h0) / h0).tolist(),
        "porosity": porosity[sel].tolist(),
        "coordination": raw["coordination"][sel].tolist(),
        "inertial_number": (plan.shear_rate * scene.specimen.d50 * np.sqrt(scene.material.density
                                                                           / np.abs(sigma))).tolist(),
    }
    return curves, consolidated, porosity_ok


def _snapshots(scene: Scene, out: Path, plan, raw: dict, mobile: np.ndarray, step_of: list) -> dict:
    """Read, save and homogenise every snapshot: particles by strain, Love-Weber stresses against the
    platens', their asymmetry, and the first snapshot's mean overlap and coordination."""
    from multiscale.homogenize import specimen_stress

    shear_dir = out / "shear"
    rotations = _rotations(shear_dir / "omega_avg.dump", plan.timestep, scene.specimen.grains, step_of)
    got = {"particles": {}, "stresses": [], "errors": [], "asymmetry": [], "overlap": None, "coordination": None}
    for strain, label, step in zip(scene.loading.snapshot_strains, plan.snapshot_labels, step_of):
        particles = read_particles(shear_dir / f"snap_{label}_particles.dump", rotation=rotations[int(step)])
        contacts = read_contacts(shear_dir / f"snap_{label}_contacts.dump", particles)
        folder = snapshot_dir(out, strain)
        save_snapshot(folder, particles, contacts)
        write_snapshot_vtk(folder, particles, contacts)
        got["particles"][strain] = particles
        # whole specimen: contacts touching a mobile grain, volume between the platens the deck logged
        row = int(np.argmin(np.abs(raw["step"] - step)))
        stress = specimen_stress(particles, contacts, platens=~mobile, height=float(raw["height"][row]))
        platen_zz, platen_xz = raw["sigma_zz"][row], raw["tau"][row]
        got["errors"].append(max(abs(-stress[2, 2] - platen_zz) / platen_zz,
                                 abs(stress[0, 2] - platen_xz) / platen_zz))
        # gamma: the strain the deck measured (platen displacement / current height), off the nominal
        # strain that set the steps as the height changes (tiny: 0.0601 at 0.06, 0.1189 at 0.12)
        got["stresses"].append({"strain": strain, "gamma": float(raw["gamma"][row]), "stress": stress.tolist(),
                                "platen_sigma_zz": float(platen_zz), "platen_tau": float(platen_xz)})
        got["asymmetry"].append(float(np.linalg.norm(stress - stress.T) / np.linalg.norm(stress)))
        if got["overlap"] is None:
            got["overlap"] = _mean_overlap(particles, contacts) / scene.specimen.d50
            loaded = contacts.normal_force() > 0
            touching = mobile[contacts.i] | mobile[contacts.j]  # the contacts specimen_stress counts
            got["coordination"] = 2.0 * int(loaded[touching].sum()) / max(1, int(mobile.sum()))
    write_series(out, [(strain, snapshot_dir(out, strain)) for strain in sorted(got["particles"])])
    return got


def _band_summary(last: Particles, mobile: np.ndarray):
    """The band of the last snapshot (its rotation peak, whatever its contrast: the cells stage applies
    the scene's) and the rotation of band grains over host grains; ``None``s without a band, and the
    ratio ``None`` (never NaN) where the band or the host holds no rotating mobile grain."""
    from multiscale import band as bandmod

    try:
        band = bandmod.detect(last, min_contrast=1.0)
    except ValueError as exc:
        log.warning("DEM: %s", exc)
        return None, None, None
    log.info("DEM: band at %.4g m, thickness %.4g m, rotation contrast %.3g", band.center, band.thickness,
             band.contrast)
    in_band = band.contains(last.x[:, 2])
    magnitude, _ = bandmod.scaled_magnitudes(last.rotation)  # the unit cancels in the ratio
    inside, outside = magnitude[in_band & mobile], magnitude[~in_band & mobile]
    ratio = None
    if len(inside) and len(outside) and outside.mean() > 0:
        ratio = float(inside.mean() / outside.mean())
    else:
        log.warning("DEM: no rotation contrast: the band (centre %.4g m, thickness %.4g m) leaves %d mobile "
                    "grains inside and %d outside", band.center, band.thickness, len(inside), len(outside))
    return band, ratio, {"center": band.center, "thickness": band.thickness, "normal": list(band.normal)}


def _check_shear(scene: Scene, summary: dict, curves: dict) -> None:
    if not math.isfinite(summary["love_weber_vs_platen_max_rel_err"]):
        raise liggghts.DemError("Love-Weber stress is not finite: no load-bearing contacts")
    deviation = summary["normal_stress_max_rel_dev"]
    if deviation > STRESS_TOLERANCE:
        sigma = np.asarray(curves["normal_stress"])
        raise liggghts.DemError(
            f"loading.normal_stress = {scene.loading.normal_stress:g}: the servo did not hold it while shearing "
            f"(the platens read {sigma.min():.3g} .. {sigma.max():.3g} Pa, {deviation:.3g} times off; allowed "
            f"{STRESS_TOLERANCE}). Hint: at a stress this low against youngs_modulus = "
            f"{scene.material.youngs_modulus:g} the grains barely touch and the packing keeps the stress of its "
            "compaction; raise normal_stress, soften the grains, or lower inertial_number")


def _shear_summary(scene: Scene, out: Path, plan, ranks: int, pack_seconds: float, shear_seconds: float) -> dict:
    """Post-process the files of in.pack and in.shear into the stage's output (rank 0)."""
    from multiscale.atomic import write_json_atomic

    d50 = scene.specimen.d50
    pack_dir, shear_dir = out / "pack", out / "shear"
    pack_steps, shear_marks = _markers(pack_dir / "in.pack.log"), _markers(shear_dir / "in.shear.log")
    packed = read_particles(pack_dir / "packed.dump")
    raw = _curves(shear_dir / "curves.txt")
    curves, consolidated, porosity_ok = _shear_curves(scene, plan, raw, packed)
    write_json_atomic(out / "curves.json", curves)
    step_of = [shear_marks[f"snapshot_{label}"] for label in plan.snapshot_labels]
    # grains not glued to a platen; every dump is read sorted by id, so one mask serves all snapshots
    mobile = ~np.isin(packed.ids, _platen_ids(pack_dir / "packed.dump", d50))
    snaps = _snapshots(scene, out, plan, raw, mobile, step_of)
    band, ratio, band_json = _band_summary(snaps["particles"][max(snaps["particles"])], mobile)
    figures = _figures(out, {k: np.asarray(v) for k, v in curves.items()}, snaps["particles"], band)
    steps = {**_pack_phase_steps(plan, pack_steps),
             "consolidation": shear_marks["consolidated"], "shear": step_of[-1] - shear_marks["consolidated"]}
    ratio_curve, gamma = np.asarray(curves["stress_ratio"]), np.asarray(curves["shear_strain"])
    residual = gamma >= gamma[0] + (1 - RESIDUAL_FRACTION) * (gamma[-1] - gamma[0])
    start_stress = np.asarray(snaps["stresses"][0]["stress"])
    rate = scene.specimen.grains * sum(steps.values()) / (pack_seconds + shear_seconds)
    summary = {
        "packing_porosity": 1.0 - packed.solid_volume() / float(np.prod(packed.period)),
        "consolidated_porosity": consolidated, "target_porosity": scene.loading.target_porosity,
        "porosity_tolerance": POROSITY_TOLERANCE, "porosity_matches_target": bool(porosity_ok),
        "packing_pressure": pack_steps["relaxed_pressure"],
        "start_stress_ratio_xx_zz": float(start_stress[0, 0] / start_stress[2, 2]),
        "start_stress_ratio_yy_zz": float(start_stress[1, 1] / start_stress[2, 2]),
        "packing_coordination": snaps["coordination"], "mean_overlap_d50": snaps["overlap"],
        "love_weber_vs_platen_max_rel_err": float(max(snaps["errors"])),
        "love_weber_max_asymmetry": float(max(snaps["asymmetry"])),
        "band": band_json, "rotation_band_over_host": ratio, "steps": steps,
        "particle_steps_per_s": rate, "particle_steps_per_s_per_core": rate / ranks,
        "peak_stress_ratio": float(np.max(ratio_curve)), "residual_stress_ratio": float(ratio_curve[residual].mean()),
        "final_volumetric_strain": curves["volumetric_strain"][-1],
        "normal_stress_max_rel_dev": float(np.max(np.abs(np.asarray(curves["normal_stress"][1:])
                                                         / scene.loading.normal_stress - 1))),
        "timestep": plan.timestep, "packing_timestep": plan.pack_timestep, "critical_timestep": plan.critical_timestep,
        "shear_rate": plan.shear_rate, "inertial_number": plan.inertial_number,
        "liggghts_seconds": {"pack": pack_seconds, "shear": shear_seconds}, "ranks": ranks,
        "figures": figures, "snapshots": snaps["stresses"],
    }
    _check_shear(scene, summary, curves)
    write_json_atomic(out / "summary.json", summary)
    return summary


def mass_median_diameter(particles: Particles) -> float:
    """d50 by mass [m]: the diameter below which half the grain volume lies.

    Parameters
    ----------
    particles : Particles
        The grains (radii [m]).

    Returns
    -------
    float
        The smallest grain diameter [m] at which the volume of the grains up to that size reaches
        half the total.

    Examples
    --------
    Two 2 mm grains and one 4 mm grain: the large one holds 8/10 of the volume.

    >>> p = Particles.from_spheres(np.zeros((3, 3)), [1e-3, 1e-3, 2e-3], [0, 0, 0], [1, 1, 1])
    >>> mass_median_diameter(p)
    0.004
    """
    d = 2.0 * np.sort(particles.radius)
    cumulative = np.cumsum(d**3)
    return float(d[np.searchsorted(cumulative, 0.5 * cumulative[-1])])


def _read_source(key: str, name: str, reader, scene: Scene):
    """``reader(path)`` of a file the scene names; its ValueError becomes an InputDataError naming the key."""
    try:
        return reader(scene.resolve(name))
    except (OSError, ValueError) as exc:
        hint = "" if "Hint: " in str(exc) else (". Hint: particles from dump custom with id x y z radius, contacts "
                                                "from dump local of compute pair/gran/local (pos id force, or its "
                                                "default without keywords; plain text or gzip)")
        raise InputDataError(f"{key} = {name!r}: {exc}{hint}") from None


#: How far a dump scene's ``source.d50`` may lie from its grains' mass median, as a factor either way
D50_FACTOR = 5.0


def _dump_d50(given: float | None, particles: Particles, name: str) -> float:
    """The scene's ``source.d50``, or the grains' mass median; a given one more than :data:`D50_FACTOR`
    from that median is refused (1e-7 m on tiny's 10-mm grains cut 1e11 cells, 1 m a platen layer wider
    than the specimen: both stopped a later stage naming its own arguments)."""
    measured = mass_median_diameter(particles)
    if given is not None and not measured / D50_FACTOR <= given <= measured * D50_FACTOR:
        raise InputDataError(f"source.d50 = {given:g}: the grains of '{name}' have a mass-median diameter of "
                             f"{measured:.4g} m; allowed: within a factor {D50_FACTOR:g} of it. Hint: d50 in metres and by mass "
                             "(by volume), not the number median; or leave source.d50 out to take the grains' own")
    return measured if given is None else given


def _check_compressive(stress: np.ndarray, key: str, name: str) -> None:
    """Refuse contacts whose Love-Weber stress is tensile on the mean (tension positive) by more than a
    quarter of its largest principal value: cohesionless grains under confinement carry compression, so
    the force columns are of the other sign (a sheared packing's mean is 0.6-0.8 of its largest principal
    stress; a nearly unloaded one's small mean of either sign passes)."""
    mean = float(np.trace(stress)) / 3.0
    if mean > 0.25 * float(np.abs(np.linalg.eigvalsh((stress + stress.T) / 2)).max()):
        raise InputDataError(f"{key} = {name!r}: its contacts give a tensile mean stress (+{mean:.4g} Pa, Love-Weber, "
                             "tension positive); allowed: compression, as in a confined packing. Hint: the force "
                             "columns of the other sign (compute pair/gran/local writes the force on the first grain "
                             "of the pair from the second): negate them")


def import_dumps(scene: Scene, out: Path) -> dict:
    """The ``dem`` stage of a ``source.kind = "dump"`` scene: read the user's LIGGGHTS dumps.

    Writes the same snapshot folders as :func:`run_dem` (``snap_<strain %>/particles.npz``,
    ``contacts.npz`` when contact dumps are given, ``particles.vtp``, ``contacts.vtp``, ``*.pvd``) and ``summary.json``
    with the d50 measured from the grains and, with contacts, the Love-Weber stress of the
    specimen between its platens (grains within one d50 of the extremes) at each snapshot.
    No DEM runs.

    Parameters
    ----------
    scene : Scene
        A scene with ``source.kind = "dump"`` (its particle and contact files, strains, d50 and band).
    out : Path
        The stage's folder.

    Returns
    -------
    dict
        The summary also written to ``out/summary.json``: ``source``, ``files``, ``d50`` [m],
        ``grains``, ``snapshots`` (strain and stress [Pa], with contacts) and ``band`` [m].

    Raises
    ------
    InputDataError
        (from the readers) A dump that cannot be read, named by its scene key; a ``source.d50`` more
        than :data:`D50_FACTOR` from the grains' mass median; contacts whose stress is tensile on the
        mean (forces of the other sign).
    """
    from multiscale.homogenize import specimen_stress
    from multiscale.atomic import write_json_atomic

    out = Path(out)
    src = scene.source
    stresses, d50s = [], []
    for k, (strain, name) in enumerate(zip(src.strains, src.particles)):
        step = src.timesteps[k] if src.timesteps else None
        particles = _read_source(f"source.particles[{k}]", name, lambda p: read_particles(p, timestep=step), scene)
        contacts = None if not src.contacts else _read_source(f"source.contacts[{k}]", src.contacts[k],
                                                               lambda p: read_contacts(p, particles, step), scene)
        check_dump_band(scene, float(particles.x[:, 2].min()), float(particles.x[:, 2].max()), name)
        d50 = _dump_d50(src.d50, particles, name)
        d50s.append(d50)
        folder = snapshot_dir(out, strain)
        save_snapshot(folder, particles, contacts)
        write_snapshot_vtk(folder, particles, contacts)
        if contacts is not None:
            stress = specimen_stress(particles, contacts, d50)
            _check_compressive(stress, f"source.contacts[{k}]", src.contacts[k])
            stresses.append({"strain": strain, "stress": stress.tolist()})
    write_series(out, [(strain, snapshot_dir(out, strain)) for strain in src.strains])
    summary = {"source": "dump", "files": [str(scene.resolve(n)) for n in src.particles + src.contacts],
               "d50": d50s[-1], "grains": int(particles.n), "snapshots": stresses,
               "band": {"center": src.band_center, "thickness": src.band_thickness, "normal": [0.0, 0.0, 1.0]}}
    log.info("dump: %d snapshots of %d grains read (d50 %.4g m)%s", len(src.particles), particles.n, d50s[-1],
             "" if src.contacts else "; no contacts: no stress or Cheeger constant")
    write_json_atomic(out / "summary.json", summary)
    return summary


# --------------------------------------------------------------------------- the stage declaration

#: Summary keys the manifest keeps of each entry point's summary.
_MANIFEST_KEYS = {"dump": ("source", "d50", "grains"),
                  "dem": ("packing_porosity", "consolidated_porosity", "start_stress_ratio_xx_zz",
                          "start_stress_ratio_yy_zz", "peak_stress_ratio", "residual_stress_ratio",
                          "rotation_band_over_host", "love_weber_vs_platen_max_rel_err")}


def run(ctx: StageContext) -> dict:
    """The ``dem`` stage (every rank calls it): LIGGGHTS in this process on the first ``run.dem_ranks``
    ranks of the job, or the user's dumps read on rank 0.

    Parameters
    ----------
    ctx : StageContext
        The scene, the stage's work folder and the job's communicator.

    Returns
    -------
    dict
        The summary keys the manifest keeps (:data:`_MANIFEST_KEYS` of the source kind).
    """
    kind = ctx.scene.source.kind
    summary = liggghts.on_root(ctx.comm, lambda: import_dumps(ctx.scene, ctx.work_dir)) if kind == "dump" \
        else run_dem(ctx.scene, ctx.work_dir, comm=ctx.comm)
    return {k: summary[k] for k in _MANIFEST_KEYS[kind]}


def _has_grains(scene: Scene) -> bool:
    return scene.source.kind != "image"


#: The input hash of this declaration (version "dem-6" and these keys, in this layout) is what a
#: finished paper-scene DEM result is found by: change it only with the method (tests/test_scene_keys.py).
#: dem-6: the shear starts from simple shear's velocity profile (in.shear's affine_start), not at rest.
STAGE = Stage(name="dem", requires=(), keys=("specimen", "material", "loading", "source", "run.dem_ranks"),
              function=run, collective=True, version="dem-6", applies=_has_grains)
