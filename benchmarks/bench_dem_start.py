"""How the shear starts: the grains at rest against simple shear's velocity profile (the pipeline's start).

Started with the mobile grains at rest and the top platen at full speed at once (``in.shear -var
affine_start 0``, the pipeline's start until dem-6), a shear wave crosses the specimen and comes back
(2 h / c) while the platen reads the wave's impedance, tau = v sqrt(G rho_b): a plateau of the stress
ratio over the first 0.5-0.8 % of strain. ``affine_start 1`` (the deck's default since) gives the
mobile grains simple shear's velocity profile first. This script reruns a finished run's shear both ways from its own
packing (the run's ``in.shear.sh`` values; curves every 50 steps, snapshots at 0.2-0.8 % for the
velocity profiles) and compares the two: the stress ratio early on, each start's velocity profile
against the affine one, the wave's plateau and length against v sqrt(G rho_b) and 2 h / c (G the
affine start's secant modulus at its first sample), and the peak, residual and dilatancy against
the trade-off table's tolerances (peak 2 %, residual 3 %, dilatancy 7 %).

Run: ``python3 benchmarks/bench_dem_start.py [--run runs/demo]`` (LIGGGHTS on two ranks, about 40 s
for the demo); writes ``benchmarks/results/bench_dem_start_<the run folder's name>.json``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import tempfile
from pathlib import Path

import numpy as np

from multiscale.dem.liggghts import run_deck

from _common import write_result

ROOT = Path(__file__).resolve().parent.parent
SEG = 50  # steps between curve samples
EARLY = (0.002, 0.004, 0.006, 0.008)  # strains of the snapshots for the velocity profiles
TOLERANCE = {"peak": 0.02, "residual": 0.03, "dilatancy": 0.07}


def _variables(script: Path) -> dict:
    """The ``-var`` values of a run's ``in.<deck>.sh`` (lists of words)."""
    words = shlex.split(script.read_text().split("mpirun", 1)[1].replace("\\\n", " "))
    starts = [k for k, w in enumerate(words) if w == "-var"] + [len(words)]
    return {words[a + 1]: words[a + 2:b] for a, b in zip(starts, starts[1:])}


def _plan(run: Path, out: Path, affine: int) -> dict:
    """The run's shear variables with fine curves, the same consolidation and early snapshots."""
    v = {k: w[0] if len(w) == 1 else w for k, w in _variables(run / "dem" / "shear" / "in.shear.sh").items()}
    consolidated = json.loads((run / "dem" / "summary.json").read_text())["steps"]["consolidation"]
    snaps, steps = [float(s) for s in v["snaps"]], [int(s) for s in v["steps"]]
    per_strain = steps[1] / (snaps[1] - snaps[0])  # shear steps per unit strain
    early = [SEG * max(1, round(e * per_strain / SEG)) for e in EARLY]
    gaps = np.diff([0] + early).tolist()
    v.update(packed=str(run / "dem" / "pack" / "packed.data"), out=str(out), deck_dir=str(ROOT / "dem_inputs"),
             seg=SEG, stress_tol=0, consolidate=consolidated // SEG - 1, affine_start=affine,
             snaps=["0"] + [f"{e:g}" for e in EARLY] + [f"{s:g}" for s in snaps[1:]],
             steps=["0"] + [str(g) for g in gaps] + [str(steps[1] - early[-1])] + [str(s) for s in steps[2:]])
    return v


def _profile(dump: Path, d50: float) -> np.ndarray:
    """Mean x velocity of ten z slabs of the grain centres' span, over the top platen's (its grains, the
    upper d50's)."""
    lines = dump.read_text().splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("ITEM: ATOMS"))
    d = dict(zip(lines[i].split()[2:], np.loadtxt(lines[i + 1:]).T))
    z, vx = d["z"], d["vx"]
    slab = np.clip(((z - z.min()) / np.ptp(z) * 10).astype(int), 0, 9)
    top = vx[z > z.max() - d50].mean()
    return np.array([vx[slab == k].mean() for k in range(10)]) / top


def _shear(run: Path, affine: int, ranks: int, sigma: float) -> dict:
    """The run's shear again from its packing (``affine``: the deck's ``affine_start``), and what it gave."""
    with tempfile.TemporaryDirectory(prefix="bench_dem_start-") as tmp:
        out = Path(tmp)
        plan = _plan(run, out, affine)
        seconds = run_deck("in.shear", plan, out, ranks=ranks, done_marker="MULTISCALE shear done", engine="subprocess")
        _, _, gamma, szz, tau, _, _, h, rate, _ = np.loadtxt(out / "curves.txt").T
        profiles = {e: _profile(out / f"snap_{e:g}_particles.dump", float(plan["d50"])) for e in EARLY}
    shear = rate > 0
    g, ratio = gamma[shear], (tau / szz)[shear]
    affine_profile = (np.arange(10) + 0.5) / 10
    return {"affine_start": affine, "seconds": seconds, "strain": g.tolist(), "stress_ratio": ratio.tolist(),
            "peak": float(ratio.max()), "peak_strain": float(g[ratio.argmax()]),
            "residual": float(ratio[g >= 0.75 * g.max()].mean()),
            "dilatancy": float(h[shear][-1] / h[~shear][-1] - 1),
            "normal_stress_max_rel_dev": float(np.abs(szz[shear] / sigma - 1).max()),
            "height": float(h[~shear][-1]), "rate": float(rate[shear][0]),
            "profile_max_dev_from_affine": {f"{e:g}": float(np.abs(p - affine_profile).max()) for e, p in profiles.items()},
            "profiles": {f"{e:g}": p.tolist() for e, p in profiles.items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=ROOT / "runs" / "demo", help="a finished run of a DEM scene")
    parser.add_argument("--ranks", type=int, default=2)
    args = parser.parse_args()
    run = args.run.resolve()
    sigma = float(_variables(run / "dem" / "shear" / "in.shear.sh")["sigma"][0])
    rest, affine = (_shear(run, a, args.ranks, sigma) for a in (0, 1))
    result = {"run": str(run), "at_rest": rest, "affine": affine, "wave": _wave(run, rest, affine, sigma)}
    ratios = {k: affine[k] / rest[k] for k in TOLERANCE}
    result.update(affine_over_at_rest=ratios, tolerance=TOLERANCE,
                  within_tolerance={k: abs(r - 1) <= TOLERANCE[k] for k, r in ratios.items()})
    for name, r in (("at rest", rest), ("affine", affine)):
        print(f"{name}: peak {r['peak']:.4f} at {100 * r['peak_strain']:.2f} %, residual {r['residual']:.4f}, "
              f"dilatancy {r['dilatancy']:.4f}, profile off affine {r['profile_max_dev_from_affine']}")
    print("wave:", result["wave"], "\naffine / at rest:", ratios)
    write_result(f"bench_dem_start_{run.name}", result)


def _wave(run: Path, rest: dict, affine: dict, sigma: float) -> dict:
    """The start's shear wave: its impedance plateau v sqrt(G rho_b) / sigma and its length in strain,
    rate x 2 h / c (c = sqrt(G / rho_b), G the affine start's secant modulus at its first sample),
    against the plateau measured (the median stress ratio before that length) and where the curve
    first rises 10 % above it."""
    rho = float(_variables(run / "dem" / "pack" / "in.pack.sh")["rho"][0])
    rho_b = rho * (1 - json.loads((run / "dem" / "summary.json").read_text())["consolidated_porosity"])
    modulus = affine["stress_ratio"][0] * sigma / affine["strain"][0]
    speed = float(np.sqrt(modulus / rho_b))
    length = rest["rate"] * 2 * rest["height"] / speed
    strain, ratio = np.array(rest["strain"]), np.array(rest["stress_ratio"])
    plateau = float(np.median(ratio[strain < length]))
    return {"modulus_pa": modulus, "bulk_density": rho_b, "shear_wave_speed": speed,
            "platen_speed": rest["rate"] * rest["height"],
            "predicted_plateau": rest["rate"] * rest["height"] * float(np.sqrt(modulus * rho_b)) / sigma,
            "measured_plateau": plateau, "predicted_length_strain": length,
            "measured_length_strain": float(strain[np.argmax(ratio > 1.1 * plateau)])}


if __name__ == "__main__":
    main()
