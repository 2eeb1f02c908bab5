"""Validation cases of the voxeliser and of the topology: shapes of known volume and Euler
characteristic, graphs of known Cheeger constant. This package imports the numerics it checks,
never the reverse; each case imports its numerics when it runs."""

from __future__ import annotations

import numpy as np

__all__ = ["validation_cases"]


def _ball(n: int, radius: float) -> np.ndarray:
    """Voxels of an ``n``^3 grid within ``radius`` of its centre (bool)."""
    g = np.indices((n, n, n)).astype(float) - (n - 1) / 2
    return (g**2).sum(axis=0) <= radius**2


def _torus(n: int, major: float, minor: float) -> np.ndarray:
    """Voxels of an ``n``^3 grid inside a solid torus about the z axis (bool)."""
    x, y, z = np.indices((n, n, n)).astype(float) - (n - 1) / 2
    return (np.hypot(x, y) - major) ** 2 + z**2 <= minor**2


def validation_cases() -> dict:
    """Cases for ``python3 -m multiscale validate``.

    Returns
    -------
    dict
        Case name -> function returning a :class:`multiscale.validation.CaseResult`.
    """
    import networkx as nx

    from multiscale.dem.data import Particles
    from multiscale.topology import cheeger_bounds, cheeger_exact, euler_characteristic
    from multiscale.validation import CaseResult
    from multiscale.voxel import voxelize

    def sphere_volume() -> CaseResult:
        r = 20.0
        grains = Particles.from_spheres([[32.0, 32.0, 32.0]], [r], [0, 0, 0], [64, 64, 64], (False,) * 3)
        image = voxelize(grains, [0, 0, 0], [64, 64, 64], 1.0)
        return CaseResult(float(image.sum()), 4.0 / 3.0 * np.pi * r**3, 0.01,
                          source="sphere of radius 20 voxels vs 4/3 pi r^3")

    def torus() -> CaseResult:
        return CaseResult(euler_characteristic(_torus(40, 12, 5), 26), 0.0, 0.0, relative=False,
                          source="solid torus: chi = 1 - 1 = 0")

    def hollow_cube() -> CaseResult:
        image = np.ones((20, 20, 20), bool)
        image[5:15, 5:15, 5:15] = ~_ball(10, 4.0)
        return CaseResult(euler_characteristic(image, 6), 2.0, 0.0, relative=False,
                          source="cube with one inner cavity: chi = 1 + 1 = 2")

    def two_cliques() -> CaseResult:
        m = 6
        g = nx.disjoint_union(nx.complete_graph(m), nx.complete_graph(m))
        g.add_edge(0, m)
        return CaseResult(cheeger_exact(g).edge_expansion, 1.0 / m, 1e-12,
                          source="two K6 joined by one edge: h = 1/6")

    def cycle_sweep() -> CaseResult:
        bounds = cheeger_bounds(nx.cycle_graph(30))
        return CaseResult(bounds.sweep.edge_expansion, 2.0 / 15, 1e-12, source="cycle C30: h = 2/floor(n/2)")

    return {"voxel_sphere_volume_r20": sphere_volume, "euler_torus": torus, "euler_hollow_cube": hollow_cube,
            "cheeger_two_cliques": two_cliques, "cheeger_cycle_sweep": cycle_sweep}
