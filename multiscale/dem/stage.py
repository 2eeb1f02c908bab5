"""The ``dem`` pipeline stage: packing, simple shear, snapshots, curves, summary and figures."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from multiscale.dem import liggghts
from multiscale.dem.data import Contacts, Particles
from multiscale.dem.io import read_dump, read_contacts, read_particles
from multiscale.scene import Scene, SceneError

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


def snapshot_label(strain: float | None) -> str:
    """Label of a snapshot: the strain in percent (``"12"``), or ``"image"`` for an image."""
    return "image" if strain is None else f"{100 * strain:g}"


def snapshot_dir(out: Path, strain: float | None) -> Path:
    """``out/snap_<label>`` (e.g. snap_6 for 6 %), in every stage that stores per-snapshot files."""
    return Path(out) / f"snap_{snapshot_label(strain)}"


def load_snapshot(stage_dir, strain: float) -> tuple[Particles, Contacts | None]:
    """Particles and contacts saved by the DEM stage for one snapshot strain (contacts ``None``
    for a dump source without contact dumps)."""
    folder = snapshot_dir(stage_dir, strain)
    with np.load(folder / "particles.npz") as p:
        particles = Particles(**{k: p[k] for k in p.files})
    if not (folder / "contacts.npz").is_file():
        return particles, None
    with np.load(folder / "contacts.npz") as c:
        contacts = Contacts(**{k: c[k] for k in c.files})
    return particles, contacts


def _save_npz(path: Path, obj) -> None:
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, **{k: getattr(obj, k) for k in obj.__dataclass_fields__})
    tmp.replace(path)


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
    consolidated, snapshot <label>), and for in.pack whether each servo phase settled."""
    out = {}
    for line in logfile.read_text(errors="replace").splitlines():
        words = line.split()
        if len(words) > 4 and words[0] == "MULTISCALE" and "at" in words and "step" in words:
            k = words.index("step")
            name = "_".join(words[1:k - 1])
            out[name] = int(words[k + 1])
            if "settled" in words:
                out[name + "_settled"] = words[words.index("settled") + 1] == "1"
    return out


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


def _pack_pressure(logfile: Path) -> float:
    """The pressure [Pa] in.pack reports when its last servo phase settled."""
    lines = [line for line in logfile.read_text(errors="replace").splitlines()
             if line.startswith("MULTISCALE relaxed at step")]
    words = lines[-1].split()
    return float(words[words.index("pressure") + 1])


def _mean_overlap(particles: Particles, contacts: Contacts) -> float:
    gap = np.linalg.norm(contacts.branch, axis=1) - particles.radius[contacts.i] - particles.radius[contacts.j]
    overlap = -gap[gap < 0]
    return float(overlap.mean()) if overlap.size else 0.0


def write_vtk_particles(path: Path, particles: Particles) -> None:
    """Legacy-VTK polydata of the grains (points with radius, velocity, rotation) for ParaView."""
    n = particles.n
    lines = ["# vtk DataFile Version 3.0", "multiscale DEM snapshot", "ASCII", "DATASET POLYDATA",
             f"POINTS {n} double"]
    lines += [" ".join(f"{v:.9g}" for v in row) for row in particles.x]
    lines += [f"VERTICES {n} {2 * n}"] + [f"1 {i}" for i in range(n)]
    lines += [f"POINT_DATA {n}", "SCALARS radius double 1", "LOOKUP_TABLE default"]
    lines += [f"{r:.9g}" for r in particles.radius]
    lines += ["SCALARS rotation_magnitude double 1", "LOOKUP_TABLE default"]
    lines += [f"{r:.9g}" for r in np.linalg.norm(particles.rotation, axis=1)]
    for name, field in (("velocity", particles.v), ("rotation", particles.rotation)):
        lines += [f"VECTORS {name} double"] + [" ".join(f"{v:.9g}" for v in row) for row in field]
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)


def _figures(out: Path, curves: dict, snapshots: dict, band, d50: float) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 4), dpi=130)
    ax.plot(100 * curves["shear_strain"], curves["stress_ratio"], color="tab:blue")
    ax.set_xlabel("shear strain [%]")
    ax.set_ylabel("stress ratio tau / sigma_n", color="tab:blue")
    twin = ax.twinx()
    twin.plot(100 * curves["shear_strain"], 100 * curves["volumetric_strain"], color="tab:red")
    twin.set_ylabel("volumetric strain [%] (dilation > 0)", color="tab:red")
    ax.set_title("Simple shear: stress ratio and dilatancy")
    fig.tight_layout()
    fig.savefig(figures / "stress_dilatancy.png")
    plt.close(fig)
    made = ["stress_dilatancy.png"]
    strains = sorted(snapshots)
    chosen = {min(strains, key=lambda s: abs(s - 0.06)), strains[-1]}
    for strain in sorted(chosen):
        particles = snapshots[strain]
        x = particles.x
        mid = 0.5 * (particles.box_lo[0] + particles.box_hi[0])
        sel = np.abs(x[:, 0] - mid) < d50
        fig, ax = plt.subplots(figsize=(5, 6), dpi=130)
        magnitude = np.linalg.norm(particles.rotation, axis=1)
        # the 99th percentile tops the colour scale: a few loose rattlers spin far more than the rest
        art = ax.scatter(x[sel, 1], x[sel, 2], s=(particles.radius[sel] / d50 * 14) ** 2, c=magnitude[sel],
                         cmap="jet", vmin=0, vmax=max(float(np.percentile(magnitude, 99)), 1e-12))
        if band is not None:
            for z in (band.center - band.thickness / 2, band.center + band.thickness / 2):
                ax.axhline(z, color="k", lw=0.8, ls="--")
        ax.set_aspect("equal")
        ax.set_xlabel("y [m]")
        ax.set_ylabel("z [m] (shear-gradient axis)")
        ax.set_title(f"rotation magnitude at {100 * strain:g} % shear strain")
        fig.colorbar(art, ax=ax, label="accumulated rotation [rad]")
        fig.tight_layout()
        name = f"rotation_{100 * strain:g}.png"
        fig.savefig(figures / name)
        plt.close(fig)
        made.append(name)
    return made


def run_dem(scene: Scene, out: Path, ranks: int | None = None) -> dict:
    """Pack, shear and post-process one scene into ``out`` (see the issue's output list).

    Returns the summary dict (also written to ``out/summary.json``).
    """
    from multiscale import band as bandmod
    from multiscale.homogenize import love_weber
    from multiscale.pipeline import write_json_atomic

    out = Path(out).resolve()  # LIGGGHTS runs in its own folder: every path it is given must be absolute
    ranks = ranks or scene.run.dem_ranks
    plan = liggghts.plan(scene)
    d50 = scene.specimen.d50
    log.info("DEM: dt = %.3g s (%.2f of the Rayleigh step %.3g s), shear rate %.3g 1/s, I = %.2g",
             plan.timestep, scene.loading.timestep_fraction, plan.critical_timestep, plan.shear_rate,
             plan.inertial_number)
    pack_dir, shear_dir = out / "pack", out / "shear"
    pack_seconds = liggghts.run_deck("in.pack", plan.pack_vars(scene, pack_dir), pack_dir, ranks,
                                     "MULTISCALE pack done")
    pack_steps = _markers(pack_dir / "in.pack.log")
    for phase in ("compacted", "relaxed"):
        if not pack_steps.get(f"{phase}_settled", False):
            raise liggghts.DemError(
                f"in.pack: the isotropic servo did not settle ({phase} phase, {plan.pack.max_chunks} chunks of "
                f"{plan.pack.chunk} steps; log {pack_dir / 'in.pack.log'}). Hint: lower loading.timestep_fraction, "
                "or raise normal_stress against youngs_modulus")
    packed = read_particles(pack_dir / "packed.dump")
    if packed.n != scene.specimen.grains:
        raise liggghts.DemError(f"in.pack inserted {packed.n} of {scene.specimen.grains} grains. Hint: the "
                                "sparse insertion box is too small for this grading")
    packing_porosity = 1.0 - packed.solid_volume() / float(np.prod(packed.period))
    shear_seconds = liggghts.run_deck("in.shear", plan.shear_vars(scene, pack_dir / "packed.data", shear_dir),
                                      shear_dir, ranks, "MULTISCALE shear done")
    shear_marks = _markers(shear_dir / "in.shear.log")
    raw = _curves(shear_dir / "curves.txt")
    platens = _platen_ids(pack_dir / "packed.dump", d50)
    area = float(packed.period[0] * packed.period[1])  # the packing's box: the servo chose its size

    shearing = raw["shear_rate"] > 0
    start = int(np.argmax(shearing)) if shearing.any() else len(raw["step"]) - 1
    first = max(start - 1, 0)  # the last sample before shear: the consolidated state
    h0 = raw["height"][first]
    volume0 = float(np.prod(packed.period)) * raw["height"] / raw["height"][0]
    porosity = 1.0 - packed.solid_volume() / volume0
    consolidated_porosity = float(porosity[first])
    porosity_ok = abs(consolidated_porosity - scene.loading.target_porosity) <= POROSITY_TOLERANCE
    if not porosity_ok:
        log.warning("DEM: the isotropic compaction gave porosity %.4f, loading.target_porosity is %.4f (tolerance "
                    "%.2f); the run goes on with the packing's own porosity", consolidated_porosity,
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
        "inertial_number": (plan.shear_rate * d50 * np.sqrt(scene.material.density / np.abs(sigma))).tolist(),
    }
    write_json_atomic(out / "curves.json", curves)

    snapshots, errors, asymmetry, overlap, coordination0, stresses = {}, [], [], None, None, []
    step_of = [shear_marks[f"snapshot_{label}"] for label in plan.snapshot_labels]
    # grains not glued to a platen; every dump is read sorted by id, so one mask serves all snapshots
    mobile = ~np.isin(packed.ids, platens)
    rotations = _rotations(shear_dir / "omega_avg.dump", plan.timestep, scene.specimen.grains, step_of)
    for strain, label, step in zip(scene.loading.snapshot_strains, plan.snapshot_labels, step_of):
        particles = read_particles(shear_dir / f"snap_{label}_particles.dump", rotation=rotations[int(step)])
        contacts = read_contacts(shear_dir / f"snap_{label}_contacts.dump", particles)
        folder = snapshot_dir(out, strain)
        folder.mkdir(exist_ok=True)
        _save_npz(folder / "particles.npz", particles)
        _save_npz(folder / "contacts.npz", contacts)
        write_vtk_particles(folder / "particles.vtk", particles)
        snapshots[strain] = particles
        # whole specimen: contacts touching a mobile grain, volume between the platen layers
        row = int(np.argmin(np.abs(raw["step"] - step)))
        mask = mobile[contacts.i] | mobile[contacts.j]
        stress = love_weber(contacts, area * raw["height"][row], mask=mask)
        platen_zz, platen_xz = raw["sigma_zz"][row], raw["tau"][row]
        errors.append(max(abs(-stress[2, 2] - platen_zz) / platen_zz, abs(stress[0, 2] - platen_xz) / platen_zz))
        stresses.append({"strain": strain, "stress": stress.tolist(), "platen_sigma_zz": float(platen_zz),
                         "platen_tau": float(platen_xz)})
        asymmetry.append(float(np.linalg.norm(stress - stress.T) / np.linalg.norm(stress)))
        if overlap is None:
            overlap = _mean_overlap(particles, contacts) / d50
            loaded = contacts.normal_force() > 0
            coordination0 = 2.0 * int(loaded[mask].sum()) / max(1, int(mobile.sum()))
    last = snapshots[max(snapshots)]
    try:
        # the summary takes the rotation peak whatever its contrast; the cells stage applies the scene's
        band = bandmod.detect(last, min_contrast=1.0)
        in_band = band.contains(last.x[:, 2])
        inside, host = in_band & mobile, ~in_band & mobile
        magnitude = np.linalg.norm(last.rotation, axis=1)
        ratio = float(magnitude[inside].mean() / magnitude[host].mean())
        band_json = {"center": band.center, "thickness": band.thickness, "normal": list(band.normal)}
    except ValueError as exc:
        log.warning("DEM: %s", exc)
        band, ratio, band_json = None, None, None
    figures = _figures(out, {k: np.asarray(v) for k, v in curves.items()}, snapshots, band, d50)
    steps = {"pack_fast": plan.pack.fast_steps, "pack_frictionless": pack_steps["compacted"] - plan.pack.fast_steps,
             "pack_friction": pack_steps["relaxed"] - pack_steps["compacted"],
             "consolidation": shear_marks["consolidated"], "shear": step_of[-1] - shear_marks["consolidated"]}
    ratio_curve = np.asarray(curves["stress_ratio"])
    gamma = np.asarray(curves["shear_strain"])
    residual = gamma >= gamma[0] + (1 - RESIDUAL_FRACTION) * (gamma[-1] - gamma[0])
    start_stress = np.asarray(stresses[0]["stress"])
    summary = {
        "packing_porosity": packing_porosity,
        "consolidated_porosity": consolidated_porosity,
        "target_porosity": scene.loading.target_porosity,
        "porosity_tolerance": POROSITY_TOLERANCE,
        "porosity_matches_target": bool(porosity_ok),
        "packing_pressure": float(_pack_pressure(pack_dir / "in.pack.log")),
        "start_stress_ratio_xx_zz": float(start_stress[0, 0] / start_stress[2, 2]),
        "start_stress_ratio_yy_zz": float(start_stress[1, 1] / start_stress[2, 2]),
        "packing_coordination": coordination0,
        "mean_overlap_d50": overlap,
        "love_weber_vs_platen_max_rel_err": float(max(errors)),
        "love_weber_max_asymmetry": float(max(asymmetry)),
        "band": band_json,
        "rotation_band_over_host": ratio,
        "steps": steps,
        "particle_steps_per_s": scene.specimen.grains * sum(steps.values()) / (pack_seconds + shear_seconds),
        "particle_steps_per_s_per_core": scene.specimen.grains * sum(steps.values())
        / (pack_seconds + shear_seconds) / ranks,
        "peak_stress_ratio": float(np.max(ratio_curve)),
        "residual_stress_ratio": float(ratio_curve[residual].mean()),
        "final_volumetric_strain": curves["volumetric_strain"][-1],
        "normal_stress_max_rel_dev": float(np.max(np.abs(np.asarray(curves["normal_stress"][1:])
                                                         / scene.loading.normal_stress - 1))),
        "timestep": plan.timestep, "critical_timestep": plan.critical_timestep,
        "shear_rate": plan.shear_rate, "inertial_number": plan.inertial_number,
        "liggghts_seconds": {"pack": pack_seconds, "shear": shear_seconds}, "ranks": ranks,
        "figures": figures,
        "snapshots": stresses,
    }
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
    write_json_atomic(out / "summary.json", summary)
    return summary


def mass_median_diameter(particles: Particles) -> float:
    """d50 by mass [m]: the diameter below which half the grain volume lies."""
    d = 2.0 * np.sort(particles.radius)
    cumulative = np.cumsum(d**3)
    return float(d[np.searchsorted(cumulative, 0.5 * cumulative[-1])])


def import_dumps(scene: Scene, out: Path) -> dict:
    """The ``dem`` stage of a ``source.kind = "dump"`` scene: read the user's LIGGGHTS dumps.

    Writes the same snapshot folders as :func:`run_dem` (``snap_<strain %>/particles.npz``,
    ``contacts.npz`` when contact dumps are given, ``particles.vtk``) and ``summary.json``
    with the d50 measured from the grains and, with contacts, the Love-Weber stress of the
    specimen between its platens (grains within one d50 of the extremes) at each snapshot.
    No DEM runs.
    """
    from multiscale.homogenize import specimen_stress
    from multiscale.pipeline import write_json_atomic

    out = Path(out)
    src = scene.source
    stresses, d50s = [], []
    for k, (strain, name) in enumerate(zip(src.strains, src.particles)):
        try:
            particles = read_particles(scene.resolve(name))
            contacts = read_contacts(scene.resolve(src.contacts[k]), particles) if src.contacts else None
        except ValueError as exc:
            raise SceneError(f"source.particles[{k}] = {name!r}: {exc}. Hint: dump custom with id x y z radius; "
                             "contacts from compute pair/gran/local pos id force") from None
        d50 = src.d50 if src.d50 is not None else mass_median_diameter(particles)
        d50s.append(d50)
        folder = snapshot_dir(out, strain)
        folder.mkdir(exist_ok=True)
        _save_npz(folder / "particles.npz", particles)
        write_vtk_particles(folder / "particles.vtk", particles)
        if contacts is not None:
            _save_npz(folder / "contacts.npz", contacts)
            stresses.append({"strain": strain, "stress": specimen_stress(particles, contacts, d50).tolist()})
    summary = {"source": "dump", "files": [str(scene.resolve(n)) for n in src.particles + src.contacts],
               "d50": d50s[-1], "grains": int(particles.n), "snapshots": stresses,
               "band": {"center": src.band_center, "thickness": src.band_thickness, "normal": [0.0, 0.0, 1.0]}}
    log.info("dump: %d snapshots of %d grains read (d50 %.4g m)%s", len(src.particles), particles.n, d50s[-1],
             "" if src.contacts else "; no contacts: no stress or Cheeger constant")
    write_json_atomic(out / "summary.json", summary)
    return summary
