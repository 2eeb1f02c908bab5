"""DEM stage cost: wall time and particle-steps per second on 1 and 2 LIGGGHTS ranks.

Goals on the 2-core reference machine: tiny scene DEM stage <= 2 min; demo scene <= 15 min.
Each run is the whole stage (packing, consolidation, shear, post-processing).

Run: ``python3 benchmarks/bench_dem.py [--scenes tiny,demo]``; writes ``benchmarks/results/bench_dem.json``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from multiscale import scene
from multiscale.dem.stage import run_dem

from _common import write_result

ROOT = Path(__file__).resolve().parent.parent
GOALS_S = {"tiny": 120.0, "demo": 900.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default="tiny,demo")
    args = parser.parse_args()
    rows = []
    for name in args.scenes.split(","):
        s = scene.load(ROOT / "scenes" / f"{name}.toml")
        for ranks in (1, 2):
            with tempfile.TemporaryDirectory() as tmp:
                start = time.perf_counter()
                summary = run_dem(s, Path(tmp) / "dem", ranks=ranks)
                seconds = time.perf_counter() - start
            rows.append({"scene": name, "grains": s.specimen.grains, "ranks": ranks, "seconds": seconds,
                         "particle_steps_per_s": summary["particle_steps_per_s"],
                         "liggghts_seconds": summary["liggghts_seconds"],
                         "consolidated_porosity": summary["consolidated_porosity"],
                         "peak_stress_ratio": summary["peak_stress_ratio"],
                         "rotation_band_over_host": summary["rotation_band_over_host"],
                         "goal_s": GOALS_S.get(name), "meets_goal": seconds <= GOALS_S.get(name, float("inf"))})
            print(rows[-1], flush=True)
    write_result("bench_dem", {"runs": rows})


if __name__ == "__main__":
    main()
