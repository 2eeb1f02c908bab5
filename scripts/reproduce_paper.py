#!/usr/bin/env python3
"""Commit the record of a finished paper-scene run: ``reproductions/paper/``.

Usage (after ``mpirun -n 2 python3 -m multiscale run scenes/paper.toml --out runs/paper``)::

    /usr/bin/python3 scripts/reproduce_paper.py runs/paper reproductions/paper

Copies ``results.json``, ``report.md``, the report's figures and the manifest's timings, and writes
``README.md``: the command, the machine, the time of each stage, and the table "paper vs ours at
the paper's scale" with a pass/fail of each claim of the paper's section 3 (numbers from
``multiscale.report.PAPER``; lengths read as 1 mm of the paper = 1 d50).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _machine() -> str:
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
        mem = int(Path("/proc/meminfo").read_text().split()[1]) / 2**20
    except OSError:
        mem = float("nan")
    return f"{os.cpu_count()} cores ({cpu}), {mem:.0f} GiB memory, {platform.system()} {platform.release()}"


def _commit() -> str:
    out = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return out.stdout.strip() or "unknown"


def _claims(results: dict, paper: dict, darcy: float) -> list[tuple[str, str, str, bool | None]]:
    """Rows (quantity, paper, ours, claim holds) for every number of the paper's section 3.

    Band-against-host claims are judged as the report judges them (``multiscale.report.text``): against
    the 95 % Welch interval of the cells, and χ's trends against the 95 % t interval of the cells' paired
    change; ``None`` where the cells' scatter leaves a claim open or a row is information only.
    """
    from multiscale.report.text import ANISOTROPY, PAPER_D50, _kc_shape, claim_verdicts

    first, last = results["snapshots"][0], results["snapshots"][-1]
    b0, b1, h0, h1 = first["band"], last["band"], first["host"], last["host"]
    dem = results.get("dem") or {}
    vox = results.get("euler_voxels_per_d50")
    d50 = results["d50"]
    v = claim_verdicts(results)
    dilates, spread = v.get("band_dilates_more", (False, ""))  # one snapshot: no change to judge
    rows = [("porosity of the compacted assembly", "0.337", f"{dem.get('consolidated_porosity', float('nan')):.3f}",
             abs(dem.get("consolidated_porosity", 1) - 0.337) <= 0.02),
            ("isotropic start, on the stress (K = σxx/σzz, σyy/σzz at the start of shear)", "isotropic",
             f"{dem.get('start_stress_ratio_xx_zz', float('nan')):.3f}, {dem.get('start_stress_ratio_yy_zz', float('nan')):.3f}",
             v["isotropic_start"][0] if "isotropic_start" in v else False),
            ("porosity, band 0 → 12 % (dilates more than the host)", "0.33 → 0.38",
             f"{b0['porosity']:.3f} → {b1['porosity']:.3f}{spread}", dilates),
            ("porosity, host 0 → 12 % (nearly constant)", "0.32 → 0.33", f"{h0['porosity']:.3f} → {h1['porosity']:.3f}",
             abs(h1["porosity"] - h0["porosity"]) < 0.5 * abs(b1["porosity"] - b0["porosity"]))]
    for key, measure, values in (("euler", f"voxel χ, {vox:g} voxels per d50", ("-491 → -360", "-438 → -493")),
                                 ("euler_exact", "exact χ of the box minus the balls, no voxels", ("–", "–"))):
        for (r0, r1), region, word, value in (((b0, b1), "band", "rises: less network-like", values[0]),
                                               ((h0, h1), "host", "falls", values[1])):
            if f"chi_{key}_{region}" in v:
                ok, spread = v[f"chi_{key}_{region}"]
                rows.append((f"χ {region} 0 → 12 % ({word}), {measure}", value,
                             f"{r0[f'{key}_mean']:.0f} → {r1[f'{key}_mean']:.0f}{spread}", ok))
    if "k_normal_band_above_host" in v:
        for key, label in (("k_normal_darcy", "normal"), ("k_parallel_darcy", "parallel")):
            p = paper[key]
            ok, spread = v[f"k_{label}_band_above_host"]
            rows.append((f"k {label} / d50², band / host (12 %; band above host)",
                         f"{p['band'] * darcy / PAPER_D50**2:.3g} / {p['host'] * darcy / PAPER_D50**2:.3g} "
                         f"({p['band']:g} / {p['host']:g} D at d50 = 1 mm)",
                         f"{b1[key] * darcy / d50**2:.3g} / {h1[key] * darcy / d50**2:.3g} "
                         f"({b1[key]:.4g} / {h1[key]:.4g} D at d50 = {d50 * 1e3:g} mm){spread}", ok))
            matched = [r[key] * darcy / d50**2 * _kc_shape(paper_phi) / _kc_shape(r["porosity"])
                       for r, paper_phi in ((b1, paper["porosity"]["band"][1]), (h1, paper["porosity"]["host"][1]))]
            rows.append((f"k {label} / d50², band / host, ours moved to the paper's porosity by Kozeny–Carman "
                         "φ³/(1 − φ)² (information: the porosities differ)",
                         f"{p['band'] * darcy / PAPER_D50**2:.3g} / {p['host'] * darcy / PAPER_D50**2:.3g}",
                         f"{matched[0]:.3g} / {matched[1]:.3g}", None))
        for region, r in (("band", b1), ("host", h1)):
            ratio_p = paper["k_normal_darcy"][region] / paper["k_parallel_darcy"][region]
            fem = r.get("k_fem_darcy")
            axes = (f" (k_xx : k_yy : k_zz = 1 : {fem[1][1] / fem[0][0]:.3f} : {fem[2][2] / fem[0][0]:.3f})"
                    if fem else "")
            rows.append((f"anisotropy k_n / k_p, {region} (at most modest: our bound, k_n / k_p within 1 ± "
                         f"{ANISOTROPY:g})", f"{ratio_p:.3f}", f"{r['k_normal_darcy'] / r['k_parallel_darcy']:.3f}{axes}",
                         v[f"anisotropy_{region}"][0]))
    rows += _fabric_claims(results)
    if "cheeger_below_1" in v:
        big = results["cheeger"]["by_size"][-1]
        rows.append((f"Cheeger quotient < 1, band / host (boxes of {big['edge_d50']:g} d50, 12 %)", "< 1 / < 1",
                     f"{big['band_mean']:.3f} / {big['host_mean']:.3f}{v['cheeger_below_1'][1]}", v["cheeger_below_1"][0]))
        rows.append(("Cheeger quotient lower in the band", "consistently", "at " + v["cheeger_band_lower"][1],
                     v["cheeger_band_lower"][0]))
    return rows


def _fabric_claims(results: dict) -> list[tuple[str, str, str, bool | None]]:
    """Rows of the paper's statements on the contact fabric, judged by the report's ``fabric_checks``."""
    from multiscale.report.text import fabric_checks

    papers = {"start": "isotropic (section 2.1)", "band": "anisotropic",
              "band_vs_host": "\"considerable anisotropy ... within the shear band\" (abstract; no value)"}
    return [(what, papers[key], measured, ok) for key, what, ok, measured in fabric_checks(results)]


def write_record(run: Path, dest: Path, command: str, note: str = "") -> None:
    from multiscale import DARCY
    from multiscale.report import PAPER

    results = json.loads((run / "report" / "results.json").read_text())
    manifest = json.loads((run / "manifest.json").read_text())
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copy2(run / "report" / "results.json", dest / "results.json")
    shutil.copy2(run / "report" / "report.md", dest / "report.md")
    if (dest / "figures").exists():
        shutil.rmtree(dest / "figures")
    shutil.copytree(run / "report" / "figures", dest / "figures")
    order = ("dem", "cells", "topology", "lbm", "upscale", "report")
    timings = {name: {"seconds": manifest["stages"][name]["seconds"], "finished": manifest["stages"][name]["finished"]}
               for name in order if name in manifest["stages"]}
    dem = json.loads((run / "dem" / "summary.json").read_text())
    record = {"stages": timings, "dem_steps": dem["steps"], "dem_liggghts_seconds": dem["liggghts_seconds"],
              "dem_particle_steps_per_s_per_core": dem["particle_steps_per_s_per_core"],
              "versions": manifest.get("versions"), "multiscale_version": manifest.get("multiscale_version")}
    (dest / "timings.json").write_text(json.dumps(record, indent=2) + "\n")
    rows = _claims(results, PAPER, DARCY)
    total = sum(t["seconds"] for t in timings.values())
    lines = ["# The paper scene, run end to end at the paper's scale", "",
             f"129,000 grains (`scenes/paper.toml`), recorded at commit `{_commit()}` (multiscale "
             f"{manifest.get('multiscale_version')}). Lengths: 1 mm of the paper = 1 d50 (unit cells 4 d50, "
             "Cheeger boxes of side 1 – 8 d50, k compared as k / d50², the paper's darcy values at d50 = 1 mm); the "
             "paper's χ is computed on a voxel image and quoted here with its resolution, beside the exact χ of the "
             "grains' pore space.", "",
             "Command:", "", "```", command, "```", ""] + ([note, ""] if note else []) + [
             f"Machine: {_machine()}.", "",
             "| stage | seconds | minutes |", "| --- | --- | --- |"]
    lines += [f"| {name} | {t['seconds']:.0f} | {t['seconds'] / 60:.1f} |" for name, t in timings.items()]
    lines += [f"| **total** | {total:.0f} | {total / 60:.1f} |", "",
              "DEM steps per phase: " + ", ".join(f"{k} {v:,}" for k, v in dem["steps"].items())
              + f"; {dem['particle_steps_per_s_per_core'] / 1e6:.2f} million particle-steps/s per core.", "",
              "## Paper vs ours at the paper's scale (section 3)", "",
              "| quantity (the paper's claim) | paper | ours | claim holds |", "| --- | --- | --- | --- |"]
    lines += [f"| {q} | {p} | {o} | {'–' if ok is None else ('PASS' if ok else 'FAIL')} |" for q, p, o, ok in rows]
    lines += ["", "Files: `results.json` and `report.md` (the run's report), `figures/`, `timings.json` "
              "(the manifest's stage times, DEM steps and versions).", ""]
    (dest / "README.md").write_text("\n".join(lines))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="finished run directory of scenes/paper.toml")
    parser.add_argument("dest", type=Path, help="record folder, e.g. reproductions/paper")
    parser.add_argument("--command", default="mpirun -n 2 python3 -m multiscale run scenes/paper.toml --out runs/paper",
                        help="the command that made the run (written into the README)")
    parser.add_argument("--note", default="", help="a paragraph on how the run was made (written into the README)")
    args = parser.parse_args()
    write_record(args.run, args.dest, args.command, args.note)


if __name__ == "__main__":
    main()
