"""The ``report`` pipeline stage: ``results.json`` (a contract), ``report.md``, ``report.html``, figures.

``results.json`` holds, per snapshot, the specimen stress (Love-Weber, Pa, tension positive) and
stress ratio, and for the band and the host: mean cell porosity, Euler characteristics, mean
sampled Cheeger quotient, the cells' symmetric LBM tensors (m^2), the FEM-upscaled permeability
along the band normal (``k_normal_darcy``, z) and along the shear direction (``k_parallel_darcy``,
x), the arithmetic, harmonic and geometric mean tensors (3x3, darcy) and Kozeny-Carman (darcy,
from the mean porosity and d50); the specimen's upscaled tensor; the band; timings and versions.
Values a scene does not produce (stress without contacts, topology not run ...) are ``null``.
"""

from __future__ import annotations

import base64
import logging
import shutil
from pathlib import Path

import numpy as np

from multiscale import DARCY
from multiscale.atomic import write_json_atomic, write_text_atomic
from multiscale.rundir import (REGIONS, load_cells_meta, load_dem_summary, load_lbm, load_snapshot, load_topology,
                               load_upscale, region_indices)
from multiscale.scene import Scene
from multiscale.stagedef import Stage, StageContext

__all__ = ["report_stage", "PAPER", "build_results"]

log = logging.getLogger(__name__)

#: The seed paper's section 3 numbers (first and last snapshot, 0 and 12 % shear strain).
PAPER = {
    "porosity": {"band": (0.33, 0.38), "host": (0.32, 0.33)},
    "euler_mean": {"band": (-491, -360), "host": (-438, -493)},
    "k_normal_darcy": {"band": 900.0, "host": 480.0},
    "k_parallel_darcy": {"band": 823.0, "host": 460.0},
    "cell_size_mm": 4.0,
    "d50_mm": 10.0,
    "cheeger": "below 1 in and out of the band, consistently lower in the band",
}


#: The one reading of the paper's lengths that makes all its numbers consistent (README, report).
UNITS_READING = {
    "paper_mm": "1 d50",
    "unit_cell": "4 mm x 4 mm x 4 mm -> cubes of 4 d50",
    "cheeger_boxes": "1 - 512 mm^3 -> cubes of side 1 - 8 d50",
    "permeability": "darcy values of grains of 1 mm (Kozeny-Carman gives them for d = 1.01 - 1.06 mm) -> compared as "
                    "k / d50^2, the paper's at d50 = 1 mm",
    "euler": "a voxel measure: quoted with its resolution (voxels per d50)",
}

#: Keys of the DEM summary that results.json carries (start of shear, strength, porosity check).
DEM_KEYS = ("consolidated_porosity", "target_porosity", "porosity_tolerance", "porosity_matches_target",
            "packing_pressure", "start_stress_ratio_xx_zz", "start_stress_ratio_yy_zz", "peak_stress_ratio",
            "residual_stress_ratio", "final_volumetric_strain", "steps", "particle_steps_per_s_per_core")


def _cheeger_results(topo: dict | None) -> dict | None:
    """The Cheeger quotients of the last snapshot with contacts, size by size (the paper's Fig. 3)."""
    rows = [s for s in (topo or {}).get("snapshots", []) if s.get("cheeger") and "by_size" in s["cheeger"]]
    if not rows:
        return None
    last = rows[-1]
    c = last["cheeger"]
    return {"strain": last["strain"], "by_size": c["by_size"], "band_below_one": c["band_below_one"],
            "host_below_one": c["host_below_one"], "band_below_host_at_every_size": c["band_below_host_at_every_size"],
            "largest_box_edge_d50": c["largest_box_edge_d50"]}


def _dem_results(summary: dict | None) -> dict | None:
    if not summary or "peak_stress_ratio" not in summary:
        return None
    return {k: summary.get(k) for k in DEM_KEYS}


def _darcy(tensor):
    return None if tensor is None else (np.asarray(tensor) / DARCY).tolist()


def _fem_darcy(tensor, bc: str | None):
    """The FEM's k_eff in darcy; with no-flow walls its off-diagonal entries null: that permeameter gives
    the diagonal alone (its zeros there are not computed values)."""
    k = _darcy(tensor)
    if k is not None and bc == "no-flow":
        k = [[v if i == j else None for j, v in enumerate(row)] for i, row in enumerate(k)]
    return k


def _region_results(region: str, cells: list, lbm_cells, topo, up, bc: str | None = None) -> dict | None:
    idx = region_indices(cells, region)
    if not idx:
        return None
    out = {"porosity": float(np.mean([cells[i]["porosity"] for i in idx])), "euler_mean": None, "euler_cells": None,
           "euler_exact_mean": None, "euler_exact_cells": None, "cheeger_mean": None, "k_cells": None,
           "k_normal_darcy": None, "k_parallel_darcy": None,
           "k_arithmetic_darcy": None, "k_harmonic_darcy": None, "k_geometric_darcy": None,
           "k_kozeny_carman_darcy": None, "cells": len(idx),
           "porosity_cells": [cells[i]["porosity"] for i in idx],
           "cell_boxes": [[cells[i]["lo"], cells[i]["hi"]] for i in idx] if all("lo" in cells[i] for i in idx)
           else None}
    if topo is not None:
        euler = [topo["euler_cells"][i] for i in idx]
        out["euler_cells"], out["euler_mean"] = euler, float(np.mean(euler))
        if topo.get("euler_exact_cells") is not None:
            exact = [topo["euler_exact_cells"][i] for i in idx]
            out["euler_exact_cells"], out["euler_exact_mean"] = exact, float(np.mean(exact))
        if topo["cheeger"] is not None and region in ("band", "host"):
            out["cheeger_mean"] = topo["cheeger"][f"{region}_mean"]
            out["cheeger_largest_boxes"] = topo["cheeger"][f"{region}_largest_boxes"]
        # absent from the topology.json of runs made before the fabric was measured: None
        out["fabric"] = (topo.get("fabric") or {}).get(region)
    if lbm_cells is not None:
        out["k_cells"] = [lbm_cells[i]["k_sym"] for i in idx]
        out["lbm_converged"] = all(lbm_cells[i]["converged"] for i in idx)
    if up is not None and region in up["regions"]:
        r = up["regions"][region]
        k_eff = np.asarray(r["fem"]["k_eff"])
        out["k_normal_darcy"], out["k_parallel_darcy"] = k_eff[2, 2] / DARCY, k_eff[0, 0] / DARCY
        out["k_fem_darcy"] = _fem_darcy(k_eff, bc)
        out["k_arithmetic_darcy"] = _darcy(r["arithmetic"])
        out["k_harmonic_darcy"] = _darcy(r["harmonic"])
        out["k_geometric_darcy"] = _darcy(r["geometric"])
        out["k_kozeny_carman_darcy"] = None if r["kozeny_carman"] is None else r["kozeny_carman"] / DARCY
        out["floored_cells"] = r["fem"]["floored_cells"]
        out["k_floor_limited"] = r.get("floor_limited")  # absent in upscale.json before it was measured
    return out


def _host_gap(band: dict, cells: list) -> float | None:
    """Distance [m] along the band's normal (z) from the band's edge to the nearest host cell's box."""
    lo, hi = band["center"] - band["thickness"] / 2, band["center"] + band["thickness"] / 2
    gaps = [max(0.0, c["lo"][2] - hi, lo - c["hi"][2]) for c in cells if c.get("region") == "host" and "lo" in c]
    return min(gaps) if gaps else None


def _localisation(inputs: dict, cells: dict) -> dict | None:
    """Where the grains sheared and dilated from the first snapshot to the last against the detected band
    (:func:`multiscale.band.localisation`), lengths in [m]; None without a detected band, two snapshots
    and the dem stage's grains, or where they cannot be compared (logged)."""
    from multiscale.band import Band, localisation

    band, snaps = cells["band"], cells["snapshots"]
    if band is None or band.get("given") or "dem" not in inputs or len(snaps) < 2:
        return None
    rotation = Band(center=band["center"], thickness=band["thickness"], normal=tuple(band["normal"]),
                    contrast=band["contrast"])
    try:  # a run's snapshot files unreadable, or a slab without grains of both: the report goes on without it
        first, _ = load_snapshot(inputs["dem"], snaps[0]["strain"], contacts=False)
        last, _ = load_snapshot(inputs["dem"], snaps[-1]["strain"], contacts=False)
        found = localisation(first, last, rotation)
    except (OSError, ValueError) as exc:
        log.warning("report: no shear and dilation bands to compare with the rotation band: %s", exc)
        return None
    bands = {name: {"center": b.center, "thickness": b.thickness, "contrast": b.contrast, "covers": b.covers(rotation)}
             for name, b in (("shear_strain_band", found.shear_strain), ("dilation_band", found.dilation))}
    return {**bands, "shear_share": found.shear_share, "rise_share": found.rise_share,
            "height_share": found.height_share, "strains": [snaps[0]["strain"], snaps[-1]["strain"]]}


def _provenance(manifest: dict | None) -> dict:
    """``timings`` [s] and ``stage_versions`` of the stages before this one, as the manifest recorded them
    (a rerun report finds its own previous record there: left out; a version is null where a stage finished
    before the manifest recorded versions), this stage's version, and the packages' ``versions``."""
    from multiscale.versions import versions

    earlier = {name: rec for name, rec in (manifest or {}).get("stages", {}).items() if name != "report"}
    return {"timings": {name: rec.get("seconds") for name, rec in earlier.items()}, "versions": versions(),
            "stage_versions": {**{name: rec.get("version") for name, rec in earlier.items()}, "report": STAGE.version}}


def build_results(scene: Scene, inputs: dict, manifest: dict | None) -> dict:
    """The ``results.json`` document from the finished stages' folders (``inputs``: name -> folder).

    Parameters
    ----------
    scene : Scene
        The run's scene (name, path, content hash, source kind).
    inputs : dict of str to Path
        Stage name -> finished output folder; ``cells`` is required, ``dem``, ``topology``,
        ``lbm`` and ``upscale`` are used where present.
    manifest : dict or None
        The run's manifest (stage timings); ``None`` gives empty timings.

    Returns
    -------
    dict
        The document (layout in the module docstring and ``results.schema.json``): stresses in
        [Pa], lengths in [m], cell tensors in [m^2], upscaled and mean permeabilities in [darcy];
        ``null`` where a stage did not run.
    """
    get = lambda stage, load: load(inputs[stage]) if stage in inputs else None  # noqa: E731
    cells = get("cells", load_cells_meta)
    topo = get("topology", load_topology)
    lbm = get("lbm", load_lbm)
    up = get("upscale", load_upscale)
    dem = get("dem", load_dem_summary)
    measured = {round(r["strain"], 12): r.get("gamma") for r in (dem or {}).get("snapshots", [])}
    bc = up.get("bc") if up else None
    snapshots = []
    for s, snap in enumerate(cells["snapshots"]):
        stress = snap["stress"]["specimen"] if snap["stress"] else None
        row = {"strain": snap["strain"],
               "measured_strain": None if snap["strain"] is None else measured.get(round(snap["strain"], 12)),
               "stress": stress, "stress_ratio": None if stress is None else float(stress[0][2] / -stress[2][2])}
        topo_s = topo["snapshots"][s] if topo else None
        lbm_s = lbm["snapshots"][s]["cells"] if lbm else None
        up_s = up["snapshots"][s] if up else None
        for region in REGIONS:
            r = _region_results(region, snap["cells"], lbm_s, topo_s, up_s, bc)
            if r is not None and snap["stress"] is not None and snap["stress"].get(region) is not None:
                r["stress"] = snap["stress"][region]
            if r is not None or region != "image":
                row[region] = r
        row["fabric_band_minus_host"] = ((topo_s or {}).get("fabric") or {}).get("band_minus_host")
        spec = up_s["specimen"] if up_s else None
        row["specimen"] = {"k_eff_darcy": _fem_darcy(spec["k_eff"], bc) if spec else None,
                           "floor_limited": spec.get("floor_limited") if spec else None,
                           "fabric": ((topo_s or {}).get("fabric") or {}).get("specimen")}
        snapshots.append(row)
    d50 = cells["d50"]
    band = cells["band"]
    results = {
        "format_version": 2,  # the layout of multiscale/report/results.schema.json; bump when a key changes meaning
        "units_reading": UNITS_READING,
        "scene": {"name": scene.name, "path": scene.path, "hash": scene.content_hash(), "source": scene.source.kind},
        "snapshots": snapshots,
        "band": None if band is None else {**{k: band[k] for k in ("center", "thickness", "normal", "contrast")},
                                           "nearest_host_cell": _host_gap(band, cells["snapshots"][-1]["cells"]),
                                           "localisation": _localisation(inputs, cells)},
        "d50": d50, "cell_size": cells["cell_size"], "voxel_size": cells["voxel_size"],
        "lbm_walls": lbm.get("walls") if lbm else None, "lbm_tau": lbm.get("tau") if lbm else None,
        "lbm_tol": lbm.get("tol") if lbm else None,
        **_provenance(manifest),
    }
    # null for an image without grain_size (no d50), present either way
    results["euler_voxels_per_d50"] = round(d50 / cells["voxel_size"], 6) if d50 else None
    results["cheeger"] = _cheeger_results(topo)
    results["dem"] = _dem_results(dem)
    if cells["source"] == "image":
        results["image"] = {k: cells[k] for k in ("image_shape", "image_porosity", "grid", "voxels_per_cell")}
        # absent from the cells.json of image runs made before the check: None
        results["image"]["file_voxel_size"] = cells.get("file_voxel_size")
    last = snapshots[-1]
    results["k_over_d50_squared"] = {
        region: {"normal": last[region]["k_normal_darcy"] * DARCY / d50**2,
                 "parallel": last[region]["k_parallel_darcy"] * DARCY / d50**2}
        for region in ("band", "host", "image")
        if last.get(region) and last[region].get("k_normal_darcy") is not None} if d50 else None
    return results


def report_stage(scene: Scene, out: Path, inputs: dict, manifest: dict | None) -> dict:
    """Write ``results.json``, ``report.md``, ``report.html`` and ``figures/`` into ``out``.

    Parameters
    ----------
    scene : Scene
        The run's scene.
    out : Path
        The report's (temporary) folder; it must exist.
    inputs : dict of str to Path
        Stage name -> finished output folder, as for :func:`build_results`; the figures of
        ``dem``, ``topology`` and ``lbm`` are copied into ``out/figures``.
    manifest : dict or None
        The run's manifest (stage timings).

    Returns
    -------
    dict
        The stage's summary: ``figures`` (number of figures in the report) and ``snapshots``.
    """
    from multiscale.report.figures import evolution_figure, fabric_figure, k_porosity_figure
    from multiscale.report.text import _fabric_snapshots, html_report, markdown_report

    out = Path(out)
    results = build_results(scene, inputs, manifest)
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    made = []
    for stage, folder in (("dem", "figures"), ("topology", "figures"), ("lbm", "figures")):
        if stage in inputs and (inputs[stage] / folder).is_dir():
            for png in sorted((inputs[stage] / folder).glob("*.png")):
                shutil.copy2(png, figures / png.name)
                made.append(png.name)
    if len(results["snapshots"]) > 1 and "band" in results["snapshots"][-1]:
        evolution_figure(results, figures / "evolution.png")
        made.append("evolution.png")
    if len(_fabric_snapshots(results)) > 1:
        fabric_figure(results, figures / "fabric.png")
        made.append("fabric.png")
    if any(results["snapshots"][-1].get(r) and results["snapshots"][-1][r].get("k_cells")
           for r in ("band", "host", "image")):
        k_porosity_figure(results, figures / "k_vs_porosity.png")
        made.append("k_vs_porosity.png")
    dem_curves = load_dem_summary(inputs["dem"]) if "dem" in inputs else None
    write_json_atomic(out / "results.json", results)
    md = markdown_report(results, made, dem_curves)
    write_text_atomic(out / "report.md", md)
    images = {name: base64.b64encode((figures / name).read_bytes()).decode() for name in made}
    write_text_atomic(out / "report.html", html_report(md, images))
    log.debug("report written to %s", out)
    return {"figures": len(made), "snapshots": len(results["snapshots"])}


# --------------------------------------------------------------------------- the stage declaration


def run(ctx: StageContext) -> dict:
    """The ``report`` stage: reads what ran (and what finished earlier and is still valid).

    Parameters
    ----------
    ctx : StageContext
        The engine's context: scene, work folder, input folders, manifest.

    Returns
    -------
    dict
        The summary of :func:`report_stage`.
    """
    return report_stage(ctx.scene, ctx.work_dir, dict(ctx.inputs), ctx.manifest)


STAGE = Stage(name="report", requires=("cells",), keys=(), optional=("dem", "topology", "lbm", "upscale"),
              upstream_keys=("source.kind",), function=run, collective=False,
              # 0.4.0: the LBM's tau and tol in results.json and the header; 0.4.1: the servo's largest
              # stray of the platen stress;
              # 0.4.2: floor_limited values shown as upper bounds of zero; 0.4.3: beside the paper too;
              # 0.4.4: the measured strain of each snapshot, the FEM's whole tensor of each region; 0.4.5: the
              # paper's k at d50 = 1 mm, band-vs-host checks against the cells' scatter, chi checks; 0.4.6:
              # figures: the cells' range as bars, the paper's values, k / d50^2, colour by strain; 0.4.7: the
              # timings in stage order with their total; 0.4.8: an image's file_voxel_size; 0.4.9: chi's
              # claims on the cells' paired change, voxel and exact; k at the paper's porosity; the Cheeger
              # means within the band; the paper's chi in evolution.png; 0.4.10: stage_versions; 0.4.11: the
              # contact fabric (its checks, table and fabric.png); 0.4.12: the cells' boxes, the Cheeger means'
              # 95 % intervals; 0.4.13: the strong network's fabric; 0.4.14: band - host of the fabric paired,
              # judged against the paper's reading; 0.4.15: where the shear stress comes from (stress-force-fabric);
              # 0.4.16: its model at all orders; 0.4.17: the Cheeger means' intervals the tiles' jackknife's, the
              # fabric's t intervals over its tiles; 0.4.18: band - host of the shares of tau/p with their paired
              # intervals, each region's Cheeger interval over its own tiles; 0.4.19: where the grains sheared
              # and dilated against the band (band.localisation); 0.4.20: its covers clipped to 1, no rise share
              # without a rise, its line in d50; 0.4.21: the no-flow FEM's off-diagonal entries null (not
              # computed), the Cheeger check within the band too, an image's d50 keys null without grain_size;
              # 0.4.22: the band's centre and thickness in d50 too; 0.4.23: the paper's chi in evolution.png
              # beside 4-d50 cells only, the Cheeger table's "(resolved)" / "(not resolved)"
              version="0.4.23")
