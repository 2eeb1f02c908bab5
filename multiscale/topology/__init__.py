"""Topology of the pore space (Euler-Poincare characteristic) and of the contact network (Cheeger)."""

from __future__ import annotations

import numpy as np

from multiscale._checks import brief, check_sequence
from multiscale.topology.cheeger import (CheegerBounds, CheegerExact, CheegerSamples, SweepCut, cheeger_bounds,
                                         cheeger_exact, cheeger_sampling, contact_graph, plot_cheeger)
from multiscale.topology.euler import euler_characteristic
from multiscale.topology.exact import euler_exact, euler_exact_cell

__all__ = ["euler_characteristic", "euler_exact", "euler_exact_cell", "region_euler", "contact_graph",
           "cheeger_sampling", "cheeger_bounds", "cheeger_exact", "plot_cheeger", "CheegerSamples", "CheegerBounds",
           "CheegerExact", "SweepCut"]


def _flags(in_band) -> list[bool]:
    """``in_band`` as a list of bools: a 1-D sequence of bools or of the integers 0 and 1."""
    try:
        flags = np.asarray(in_band)
    except (ValueError, TypeError):
        flags = np.asarray(None)
    ok = flags.ndim == 1 and (flags.size == 0 or flags.dtype == np.bool_
                              or (flags.dtype.kind in "iu" and np.isin(flags, (0, 1)).all()))
    if not ok:
        raise ValueError(f"in_band = {brief(in_band, 60)}: must be a 1-D sequence of bools (or 0/1), one per image; got "
                         f"shape {flags.shape} of {flags.dtype}. Hint: pass e.g. [True, False, ...]")
    return [bool(b) for b in flags]


def region_euler(pore_images, in_band, connectivity: int = 26) -> dict:
    """Euler characteristic of each unit cell's pore space, and its mean in the band and the host.

    Parameters
    ----------
    pore_images : sequence of 3-D bool arrays
        Pore masks (``~solid``) of the unit cells.
    in_band : sequence of bool
        Whether each cell lies in the band, one flag per image (bool, or the integers 0 and 1).
    connectivity : {6, 26}
        Foreground neighbourhood of the pore space (:func:`euler_characteristic`).

    Returns
    -------
    dict
        ``{"band": {"euler_cells": [...], "euler_mean": float | None}, "host": {...}}``
        (``None`` where a region has no cell).

    Raises
    ------
    ValueError
        When ``pore_images`` is not a sequence of images (None, text, one 3-D array), when
        ``in_band`` is not a 1-D sequence of bools (text, None, numbers other than 0 and 1),
        when it and ``pore_images`` differ in length, or from :func:`euler_characteristic`
        (an image that is not 3-D and binary, a connectivity other than 6 or 26).

    Examples
    --------
    A band cell whose pore is one voxel (chi = 1) and a host cell without pore (chi = 0):

    >>> pore = np.zeros((3, 3, 3), bool)
    >>> pore[1, 1, 1] = True
    >>> out = region_euler([pore, np.zeros((3, 3, 3), bool)], [True, False])
    >>> out["band"], out["host"]
    ({'euler_cells': [1], 'euler_mean': 1.0}, {'euler_cells': [0], 'euler_mean': 0.0})
    """
    in_band = _flags(in_band)
    check_sequence("pore_images", pore_images, "a sequence of 3-D images, one per cell",
                   "pass a list of pore masks (~solid)")
    if isinstance(pore_images, np.ndarray) and pore_images.ndim == 3:
        raise ValueError(f"pore_images: one 3-D array of shape {pore_images.shape}; allowed: a sequence of 3-D "
                         "images, one per cell. Hint: pass [pore] for a single cell")
    if len(in_band) != len(pore_images):
        raise ValueError(f"in_band: {len(in_band)} flags for {len(pore_images)} images")
    chis = [euler_characteristic(img, connectivity) for img in pore_images]
    out = {}
    for region, flag in (("band", True), ("host", False)):
        values = [c for c, b in zip(chis, in_band) if b == flag]
        out[region] = {"euler_cells": values, "euler_mean": float(np.mean(values)) if values else None}
    return out
