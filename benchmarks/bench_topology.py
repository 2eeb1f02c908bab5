"""Benchmark of the topology stage's kernels (issue: pore-space and contact-network topology).

Goals on the 2-core reference machine:
* voxelise a 256^3 image of 10,000 grains in <= 2 s;
* Euler characteristic of that image (both connectivities);
* spectral Cheeger bounds and sweep of a 129,000-grain contact graph in <= 60 s.

Run: ``python3 benchmarks/bench_topology.py [--quick]``; writes ``benchmarks/results/bench_topology.json``.
"""

from __future__ import annotations

import argparse
import time

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

from multiscale import voxel
from multiscale.dem.data import Particles
from multiscale.topology import cheeger_bounds, euler_characteristic

from _common import median_seconds, write_result


def packing(n: int, porosity: float, seed: int) -> Particles:
    """n grains at random in a periodic cube sized for the porosity (overlaps allowed: a timing load)."""
    rng = np.random.default_rng(seed)
    radii = rng.uniform(0.004, 0.006, n)
    box = (np.sum(4 / 3 * np.pi * radii**3) / (1 - porosity)) ** (1 / 3)
    return Particles.from_spheres(rng.uniform(0, box, (n, 3)), radii, [0, 0, 0], [box] * 3, (True, True, False))


def contact_like_graph(n: int, seed: int) -> nx.Graph:
    """A jittered cubic lattice of about n nodes linked within 1.1 spacings: degree about 5-6, 3-D."""
    side = round(n ** (1 / 3))
    rng = np.random.default_rng(seed)
    pts = np.indices((side, side, round(n / side**2))).reshape(3, -1).T + rng.normal(0, 0.12, (1, 3))
    pts = pts + rng.normal(0, 0.12, pts.shape)
    pairs = cKDTree(pts).query_pairs(1.1, output_type="ndarray")
    graph = nx.Graph()
    graph.add_nodes_from(range(len(pts)))
    graph.add_edges_from(pairs.tolist())
    return graph


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller sizes, one repeat (a smoke run)")
    args = parser.parse_args()
    grains, side, nodes, repeats = (2000, 96, 20000, 1) if args.quick else (10000, 256, 129000, 5)

    grains_obj = packing(grains, 0.35, seed=1)
    box = grains_obj.box_hi
    h = float(box[0]) / side
    image = voxel.voxelize(grains_obj, [0, 0, 0], box, h)  # compiles
    vox = median_seconds(lambda: voxel.voxelize(grains_obj, [0, 0, 0], box, h), repeats)
    pore = ~image
    euler = {c: median_seconds(lambda c=c: euler_characteristic(pore, c), repeats) for c in (6, 26)}

    graph = contact_like_graph(nodes, seed=2)
    start = time.perf_counter()
    bounds = cheeger_bounds(graph)
    spectral_s = time.perf_counter() - start

    write_result("bench_topology", {
        "voxelize": {"grains": grains, "shape": list(image.shape), "porosity": voxel.porosity(image), **vox,
                     "goal_s": 2.0, "meets_goal": vox["median_s"] <= 2.0},
        "euler": {f"connectivity_{c}": {**t, "chi": euler_characteristic(pore, c)} for c, t in euler.items()},
        "cheeger_bounds": {"nodes": graph.number_of_nodes(), "edges": graph.number_of_edges(),
                           "seconds": spectral_s, "goal_s": 60.0, "meets_goal": spectral_s <= 60.0,
                           "lambda2": bounds.lambda2, "conductance_lower": bounds.lower,
                           "conductance_upper": bounds.upper, "sweep_conductance": bounds.sweep.conductance,
                           "sweep_edge_expansion": bounds.sweep.edge_expansion},
    })


if __name__ == "__main__":
    main()
