"""Numba kernels of :mod:`multiscale.topology` (arrays and scalars only)."""

import numba as nb
import numpy as np


@nb.njit(parallel=True, cache=True)
def euler_sum(image, lut):  # pragma: no cover - compiled
    """Sum ``lut[config]`` over every 2x2x2 window of ``image`` padded by one False voxel.

    Window ``(a, b, c)`` covers voxels ``a-1..a``, ``b-1..b``, ``c-1..c`` (out of range = False);
    bit ``dx + 2 dy + 4 dz`` of ``config`` is the voxel at offset ``(dx, dy, dz)``.
    """
    nx, ny, nz = image.shape
    partials = np.zeros(nx + 1, dtype=np.int64)
    for a in nb.prange(nx + 1):
        partial = 0
        for b in range(ny + 1):
            for c in range(nz + 1):
                config = 0
                for dz in range(2):
                    k = c - 1 + dz
                    if k < 0 or k >= nz:
                        continue
                    for dy in range(2):
                        j = b - 1 + dy
                        if j < 0 or j >= ny:
                            continue
                        for dx in range(2):
                            i = a - 1 + dx
                            if 0 <= i < nx and image[i, j, k]:
                                config |= 1 << (dx + 2 * dy + 4 * dz)
                partial += lut[config]
        partials[a] = partial
    return partials.sum()


@nb.njit(cache=True)
def exact_cuts(n, edges_u, edges_v, degree):  # pragma: no cover - compiled
    """Minimum edge expansion and conductance over all vertex subsets (n <= ~22).

    Returns ``(expansion, expansion_mask, conductance, conductance_mask)``: expansion is
    ``min |dA|/|A|`` over ``0 < |A| <= n/2``; conductance ``min |dS| / min(vol S, vol S^c)``
    over proper non-empty ``S`` with positive volume on both sides.
    """
    total_volume = 0.0
    for i in range(n):
        total_volume += degree[i]
    best_e, mask_e = np.inf, 0
    best_c, mask_c = np.inf, 0
    for mask in range(1, (1 << n) - 1):
        size = 0
        vol = 0.0
        for i in range(n):
            if (mask >> i) & 1:
                size += 1
                vol += degree[i]
        cut = 0
        for e in range(edges_u.shape[0]):
            if ((mask >> edges_u[e]) & 1) != ((mask >> edges_v[e]) & 1):
                cut += 1
        if 2 * size <= n:
            q = cut / size
            if q < best_e:
                best_e, mask_e = q, mask
        small = min(vol, total_volume - vol)
        if small > 0:
            q = cut / small
            if q < best_c:
                best_c, mask_c = q, mask
    return best_e, mask_e, best_c, mask_c


@nb.njit(cache=True)
def box_members(x, lo, edge, period, periodic, out):  # pragma: no cover - compiled
    """``out[p] = True`` where centre ``x[p]`` lies in the box ``[lo, lo + edge)`` (minimum image)."""
    for p in range(x.shape[0]):
        inside = True
        for d in range(3):
            t = x[p, d] - lo[d]
            if periodic[d]:
                t = t - np.floor(t / period[d]) * period[d]
            if not (0.0 <= t < edge):
                inside = False
                break
        out[p] = inside


@nb.njit(cache=True)
def box_cut(indptr, indices, member):  # pragma: no cover - compiled
    """Grains with ``member`` set, and the edges from them to grains without (CSR adjacency)."""
    count = 0
    cut = 0
    for i in range(member.shape[0]):
        if member[i]:
            count += 1
            for k in range(indptr[i], indptr[i + 1]):
                if not member[indices[k]]:
                    cut += 1
    return count, cut
