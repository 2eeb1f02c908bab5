"""Voxelisation of sphere packings (pore space for topology and lattice Boltzmann)."""

from __future__ import annotations

import logging

import numpy as np

from multiscale.dem.data import Particles
from multiscale.voxel import _kernels

__all__ = ["voxelize", "wall_distance", "grid_shape", "porosity"]

log = logging.getLogger(__name__)

#: Largest image voxelize makes (about 8 GB as bool); larger is almost surely a units mistake.
MAX_VOXELS = 2048**3


def grid_shape(lo, hi, voxel_size: float) -> tuple[tuple[int, int, int], np.ndarray]:
    """Voxel counts and the exact per-axis voxel sizes of the box ``[lo, hi]``.

    The count per axis is ``round((hi - lo) / voxel_size)``; the voxel edge is
    then adjusted to ``(hi - lo) / count`` so that the grid covers the box exactly.

    Parameters
    ----------
    lo, hi : array_like (3,)
        Box corners [m].
    voxel_size : float
        Target voxel edge [m].

    Returns
    -------
    shape : tuple of 3 int
        Voxels (nx, ny, nz), at least 1 per axis.
    h : (3,) ndarray
        Voxel edge per axis [m], ``(hi - lo) / shape``.

    Raises
    ------
    ValueError
        Corners not of 3 coordinates, a non-positive or non-finite ``voxel_size``, an empty box,
        or an image above :data:`MAX_VOXELS`.

    Examples
    --------
    A 1 x 1 x 2 mm box at 0.3 mm voxels:

    >>> shape, h = grid_shape([0, 0, 0], [1e-3, 1e-3, 2e-3], 3e-4)
    >>> shape, (h * 1e6).round(2)
    ((3, 3, 7), array([333.33, 333.33, 285.71]))
    """
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    if lo.shape != (3,) or hi.shape != (3,):
        raise ValueError(f"lo, hi: need 3 coordinates each, got shapes {lo.shape} and {hi.shape}")
    if not (np.isfinite(voxel_size) and voxel_size > 0):
        raise ValueError(f"voxel_size = {voxel_size!r}: must be a finite length > 0 [m]")
    length = hi - lo
    if np.any(length <= 0):
        raise ValueError(f"box lo = {lo.tolist()}, hi = {hi.tolist()}: every hi must exceed lo")
    counts = np.maximum(1, np.rint(length / voxel_size)).astype(np.int64)
    if np.prod(counts.astype(float)) > MAX_VOXELS:
        raise ValueError(f"voxel_size = {voxel_size!r}: gives {counts.tolist()} voxels, above the "
                         f"{MAX_VOXELS:.3g} limit. Hint: voxel_size is in metres, like the box")
    return tuple(int(c) for c in counts), length / counts


def voxelize(particles: Particles, lo, hi, voxel_size: float) -> np.ndarray:
    """Binary image of the grains in the box ``[lo, hi]``.

    A voxel is solid when its centre lies in (or on) a grain.  Grains near a
    periodic face of the specimen also paint their periodic images, so a grain
    cut by the face appears whole and a box reaching past the face sees the
    grains on the other side.

    Parameters
    ----------
    particles : Particles
    lo, hi : array_like (3,)
        Box corners [m].
    voxel_size : float
        Target voxel edge [m] (see :func:`grid_shape`).

    Returns
    -------
    ndarray of bool, shape (nx, ny, nz)
        ``True`` = solid, indexed ``[x, y, z]``.
    """
    shape, h = grid_shape(lo, hi, voxel_size)
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    out = np.zeros(shape, dtype=np.bool_)
    if particles.n == 0:
        return out
    shifts = _kernels.cell_shifts(particles.periodic, particles.period, lo, hi, particles.x.min(axis=0),
                                  particles.x.max(axis=0), float(particles.radius.max()))
    _kernels.paint_spheres(particles.x, particles.radius, shifts, lo, h, out)
    log.debug("voxelised %d grains into %s voxels (h = %s m)", particles.n, shape, h)
    return out


def wall_distance(particles: Particles, lo, hi, voxel_size: float, solid: np.ndarray | None = None) -> np.ndarray:
    """Signed distance [m] from each voxel centre to the grain surfaces: > 0 in the pore, <= 0 in a grain.

    The level set for sub-voxel walls in :func:`multiscale.lbm.permeability` (``wall_level``):
    the wall of a solid link sits where the distance, interpolated along the link, is zero.
    It is ``min_i (|x - c_i| - r_i)`` over the grains and their periodic images (exact in the
    pore, as in :func:`voxelize`), computed within two voxel edges of a grain; pore voxels
    farther away hold that reach (only links next to a wall use the values).

    Parameters
    ----------
    particles, lo, hi, voxel_size :
        As for :func:`voxelize`.
    solid : ndarray of bool, optional
        ``voxelize(particles, lo, hi, voxel_size)`` if already made: its sign is kept exactly
        (a voxel centre on a grain surface is solid, distance 0).

    Returns
    -------
    ndarray of float64, shape (nx, ny, nz)
        Signed distance [m]: > 0 in the pore (at most two voxel edges), <= 0 in a grain.

    Raises
    ------
    ValueError
        ``solid`` not of the grid's shape; the errors of :func:`grid_shape`.
    """
    shape, h = grid_shape(lo, hi, voxel_size)
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    reach = 2.0 * float(h.max())
    out = np.full(shape, reach)
    if solid is None:
        solid = voxelize(particles, lo, hi, voxel_size)
    elif solid.shape != shape:
        raise ValueError(f"solid: shape {solid.shape} differs from the grid {shape} of the box")
    if particles.n:
        shifts = _kernels.cell_shifts(particles.periodic, particles.period, lo, hi, particles.x.min(axis=0),
                                      particles.x.max(axis=0), float(particles.radius.max()) + reach)
        _kernels.signed_distance(particles.x, particles.radius, shifts, lo, h, reach, out)
    # voxelize decides from the squared distance: agree with it to the last bit at surface voxels
    return np.where(solid, np.minimum(out, 0.0), np.maximum(out, 0.0))


def porosity(solid: np.ndarray) -> float:
    """Pore fraction of a binary image (``True`` = solid).

    Parameters
    ----------
    solid : array_like of bool
        The image, ``True`` = solid (any shape).

    Returns
    -------
    float
        Pore voxels over all voxels [-].

    Raises
    ------
    ValueError
        An empty image.

    Examples
    --------
    >>> porosity(np.array([[[True, False], [False, False]]]))
    0.75
    """
    solid = np.asarray(solid, dtype=bool)
    if solid.size == 0:
        raise ValueError("porosity: the image is empty")
    return 1.0 - float(np.count_nonzero(solid)) / solid.size
