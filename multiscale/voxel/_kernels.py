"""Numba kernels of :mod:`multiscale.voxel` (arrays and scalars only)."""

import math

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _span(centre, reach, lo, h, n):  # pragma: no cover - compiled
    """First and last voxel index (clipped to 0 .. n-1) whose centre lo + (i + 0.5) h is within reach."""
    return (max(0, int(math.ceil((centre - reach - lo) / h - 0.5))),
            min(n - 1, int(math.floor((centre + reach - lo) / h - 0.5))))


@nb.njit(cache=True)
def _image_box(centers, shifts, p, s, reach, lo, h, shape):  # pragma: no cover - compiled
    """Centre of the periodic image ``s`` of sphere ``p`` and the voxel index ranges within ``reach`` of it."""
    cx = centers[p, 0] + shifts[s, 0]
    cy = centers[p, 1] + shifts[s, 1]
    cz = centers[p, 2] + shifts[s, 2]
    i0, i1 = _span(cx, reach, lo[0], h[0], shape[0])
    j0, j1 = _span(cy, reach, lo[1], h[1], shape[1])
    k0, k1 = _span(cz, reach, lo[2], h[2], shape[2])
    return cx, cy, cz, i0, i1, j0, j1, k0, k1


@nb.njit(parallel=True, cache=True)
def paint_spheres(centers, radii, shifts, lo, h, out):  # pragma: no cover - compiled
    """Set ``out[i,j,k] = True`` where voxel centre ``lo + (idx + 0.5) h`` lies in a sphere.

    ``shifts`` (S, 3) are the periodic image offsets tried for every sphere.
    Different threads may write True to the same voxel; that race is benign.
    """
    for p in nb.prange(centers.shape[0]):
        r = radii[p]
        r2 = r * r
        for s in range(shifts.shape[0]):
            cx, cy, cz, i0, i1, j0, j1, k0, k1 = _image_box(centers, shifts, p, s, r, lo, h, out.shape)
            for i in range(i0, i1 + 1):
                dx = lo[0] + (i + 0.5) * h[0] - cx
                for j in range(j0, j1 + 1):
                    dy = lo[1] + (j + 0.5) * h[1] - cy
                    rest = r2 - dx * dx - dy * dy
                    if rest < 0.0:
                        continue
                    for k in range(k0, k1 + 1):
                        dz = lo[2] + (k + 0.5) * h[2] - cz
                        if dz * dz <= rest:
                            out[i, j, k] = True


@nb.njit(cache=True)
def signed_distance(centers, radii, shifts, lo, h, reach, out):  # pragma: no cover - compiled
    """``out = min(out, |x - c| - r)`` over the spheres (and their periodic ``shifts``), at the voxel
    centres ``x = lo + (idx + 0.5) h`` within ``reach`` of a sphere's surface.

    Serial: spheres overlap, and a minimum written by several threads would race.
    """
    for p in range(centers.shape[0]):
        r = radii[p]
        for s in range(shifts.shape[0]):
            cx, cy, cz, i0, i1, j0, j1, k0, k1 = _image_box(centers, shifts, p, s, r + reach, lo, h, out.shape)
            for i in range(i0, i1 + 1):
                dx = lo[0] + (i + 0.5) * h[0] - cx
                for j in range(j0, j1 + 1):
                    dy = lo[1] + (j + 0.5) * h[1] - cy
                    for k in range(k0, k1 + 1):
                        dz = lo[2] + (k + 0.5) * h[2] - cz
                        d = math.sqrt(dx * dx + dy * dy + dz * dz) - r
                        if d < out[i, j, k]:
                            out[i, j, k] = d
