"""Topology of the pore space (Euler-Poincare characteristic) and of the contact network (Cheeger)."""

from __future__ import annotations

import numpy as np

from multiscale.topology.cheeger import (CheegerBounds, CheegerExact, CheegerSamples, SweepCut, cheeger_bounds,
                                         cheeger_exact, cheeger_sampling, contact_graph, plot_cheeger)
from multiscale.topology.euler import euler_characteristic
from multiscale.topology.exact import euler_exact, euler_exact_cell
from multiscale.validation import CaseResult

__all__ = ["euler_characteristic", "euler_exact", "euler_exact_cell", "region_euler", "contact_graph",
           "cheeger_sampling", "cheeger_bounds", "cheeger_exact", "plot_cheeger", "CheegerSamples", "CheegerBounds",
           "CheegerExact", "SweepCut",
           "validation_cases"]


def region_euler(pore_images, in_band, connectivity: int = 26) -> dict:
    """Euler characteristic of each unit cell's pore space, and its mean in the band and the host.

    Parameters
    ----------
    pore_images : sequence of 3-D bool arrays
        Pore masks (``~solid``) of the unit cells.
    in_band : sequence of bool
        Whether each cell lies in the band.

    Returns
    -------
    dict
        ``{"band": {"euler_cells": [...], "euler_mean": float | None}, "host": {...}}``
        (``None`` where a region has no cell).
    """
    in_band = [bool(b) for b in in_band]
    if len(in_band) != len(pore_images):
        raise ValueError(f"in_band: {len(in_band)} flags for {len(pore_images)} images")
    chis = [euler_characteristic(img, connectivity) for img in pore_images]
    out = {}
    for region, flag in (("band", True), ("host", False)):
        values = [c for c, b in zip(chis, in_band) if b == flag]
        out[region] = {"euler_cells": values, "euler_mean": float(np.mean(values)) if values else None}
    return out


def _ball(n: int, radius: float, center=None) -> np.ndarray:
    c = np.full(3, (n - 1) / 2) if center is None else np.asarray(center, float)
    g = np.indices((n, n, n)).astype(float)
    return ((g - c[:, None, None, None]) ** 2).sum(axis=0) <= radius**2


def _torus(n: int, major: float, minor: float) -> np.ndarray:
    x, y, z = np.indices((n, n, n)).astype(float) - (n - 1) / 2
    return (np.hypot(x, y) - major) ** 2 + z**2 <= minor**2


def validation_cases() -> dict:
    """Cases for ``python3 -m multiscale validate``: shapes of known Euler characteristic, known graphs."""
    import networkx as nx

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

    return {"euler_torus": torus, "euler_hollow_cube": hollow_cube, "cheeger_two_cliques": two_cliques,
            "cheeger_cycle_sweep": cycle_sweep}
