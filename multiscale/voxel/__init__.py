"""Voxelisation of sphere packings (pore space for topology and lattice Boltzmann)."""

from __future__ import annotations

import logging

import numpy as np

from multiscale._checks import brief, check_record, is_binary, ndarray, real_array
from multiscale.dem.data import Particles
from multiscale.voxel import _kernels

__all__ = ["voxelize", "wall_distance", "grid_shape", "porosity", "wrapped_positions", "check_shift_count", "check_box"]

log = logging.getLogger(__name__)

#: Largest image voxelize makes (about 8 GB as bool); larger is almost surely a units mistake.
MAX_VOXELS = 2048**3

#: Most periodic images of the specimen a box may reach (a box 20 periods long on each axis); more is
#: almost surely a units mistake, and each image is one more pass over the grains.
MAX_SHIFTS = 21**3


def _corners(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Box corners as float64 (3,) arrays: real, finite, ``hi > lo`` (one-line ValueError otherwise)."""
    out = []
    for name, value in (("lo", lo), ("hi", hi)):
        try:
            arr = np.asarray(value)
        except (ValueError, TypeError):
            arr = np.asarray(None)
        if arr.dtype.kind not in "iuf" or arr.shape != (3,):
            raise ValueError(f"{name} = {brief(value)}: need 3 real coordinates [m], got shape {arr.shape} of "
                             f"{arr.dtype}. Hint: pass [x, y, z]")
        out.append(arr.astype(np.float64))
    lo, hi = out
    check_box(lo, hi)
    return lo, hi


def check_box(lo, hi, unit: str = " [m]") -> None:
    """Refuse box corners that are not 3 real numbers each, not finite or not ``hi > lo`` in every axis.

    Parameters
    ----------
    lo, hi : array_like (3,)
        The box corners (arrays, lists or tuples of real numbers).
    unit : str
        The coordinates' unit as the message writes it (``""`` for any unit).

    Raises
    ------
    ValueError
        One line naming the corner of the wrong shape or type, or both corners.

    Examples
    --------
    >>> check_box([0, 0, 0], [1, 1, 2])
    """
    # lists compare as sequences (and have no .tolist): compare elementwise as float arrays
    lo, hi = (real_array(name, value, f"3 real coordinates{unit}", "pass [x, y, z]")
              for name, value in (("lo", lo), ("hi", hi)))
    for name, arr in (("lo", lo), ("hi", hi)):
        if arr.shape != (3,):
            raise ValueError(f"{name} = {arr.tolist()}: need 3 real coordinates{unit}, got shape {arr.shape}. "
                             "Hint: pass [x, y, z]")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError(f"box lo = {lo.tolist()}, hi = {hi.tolist()}: hold NaN or infinite values; allowed: "
                         f"finite coordinates{unit}. Hint: check the cell corners")
    if np.any(hi <= lo):
        raise ValueError(f"box lo = {lo.tolist()}, hi = {hi.tolist()}: every hi must exceed lo")


def wrapped_positions(particles: Particles) -> np.ndarray:
    """Grain centres [m] with those outside the specimen box along a periodic axis wrapped into it.

    A periodic axis repeats with the period ``box_hi - box_lo``, so a centre any number of periods
    away is the same grain; centres already in ``[box_lo, box_hi]`` are returned bit for bit.

    Parameters
    ----------
    particles : Particles

    Returns
    -------
    ndarray (N, 3)
        Centres [m].

    Raises
    ------
    ValueError
        ``particles`` that is not a :class:`~multiscale.dem.Particles`.

    Examples
    --------
    >>> grains = Particles.from_spheres([[2.25, 0.5, 3.0]], [0.1], [0, 0, 0], [1, 1, 1], (True, True, False))
    >>> wrapped_positions(grains).tolist()
    [[0.25, 0.5, 3.0]]
    """
    _check_particles(particles)
    x, lo, hi, period = particles.x, particles.box_lo, particles.box_hi, particles.period
    outside = particles.periodic & ((x < lo) | (x > hi))
    if not outside.any():
        return x
    return np.where(outside, lo + np.mod(x - lo, period), x)


def _check_particles(particles) -> None:
    """Refuse ``particles`` that is not a :class:`Particles` record (before its fields are read)."""
    check_record("particles", particles, Particles, "read them with multiscale.dem.read_particles(path), or "
                 "build them with Particles.from_spheres(centres, radii, box_lo, box_hi)")


def check_shift_count(ranges, lo, hi, particles: Particles) -> None:
    """Refuse a box that reaches more than :data:`MAX_SHIFTS` periodic images of the specimen.

    Parameters
    ----------
    ranges : sequence of 3 ranges
        The image offsets (in periods) tried along each axis.
    lo, hi : (3,) ndarray
        The box [m] (for the message).
    particles : Particles
        The specimen (for the message).

    Raises
    ------
    ValueError
        More than :data:`MAX_SHIFTS` images.
    """
    count = int(np.prod([len(r) for r in ranges]))
    if count > MAX_SHIFTS:
        raise ValueError(f"box lo = {lo.tolist()}, hi = {hi.tolist()}: reaches {count} periodic images of the "
                         f"specimen (period {particles.period.tolist()} m, largest grain radius "
                         f"{float(particles.radius.max())!r} m); allowed: at most {MAX_SHIFTS}. Hint: the box "
                         "and the grains must be in the same unit (metres)")


def _shifts(particles: Particles, x: np.ndarray, lo: np.ndarray, hi: np.ndarray, reach: float) -> np.ndarray:
    """Periodic image offsets (S, 3) [m] whose shifted bounding box of the centres ``x`` (grown by
    ``reach``) meets ``[lo, hi]``: as many periods as the box needs, in the order of the axes."""
    ranges = []
    for d in range(3):
        if not particles.periodic[d]:
            ranges.append(range(0, 1))
            continue
        p = particles.period[d]
        first = int(np.ceil((lo[d] - reach - x[:, d].max()) / p)) - 1
        last = int(np.floor((hi[d] + reach - x[:, d].min()) / p)) + 1
        ranges.append(range(first, last + 1))
    check_shift_count(ranges, lo, hi, particles)
    grid = np.stack(np.meshgrid(*[np.arange(r.start, r.stop) for r in ranges], indexing="ij"), -1).reshape(-1, 3)
    off = grid * particles.period
    near = np.all((x.min(axis=0) + off - reach <= hi) & (x.max(axis=0) + off + reach >= lo), axis=1)
    return np.ascontiguousarray(off[near])


def _binary(image, name: str) -> np.ndarray:
    """``image`` as a bool array: bool, or numbers that are all 0 or 1 (one-line ValueError otherwise)."""
    arr = ndarray(name, image, "a binary image (bool, or 0/1 numbers; True = solid)", "pass a numpy bool array")
    if arr.dtype == np.bool_:
        return arr
    if not is_binary(arr):
        shown = (f"values in [{arr.min()!r}, {arr.max()!r}]" if arr.dtype.kind in "iuf" and arr.size
                 and not np.isnan(arr).any() else f"elements of {arr.dtype}")
        raise ValueError(f"{name}: must be binary (bool, or 0/1 numbers; True = solid), got {shown}"
                         f"{' with NaN' if arr.dtype.kind == 'f' and np.isnan(arr).any() else ''}. "
                         "Hint: threshold a grey image first, e.g. multiscale.voxel.image.segment")
    return arr.astype(np.bool_)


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
        Corners not of 3 finite real coordinates, a ``voxel_size`` that is not one finite number
        > 0 or is above twice the box's shortest edge, an empty box (some ``hi <= lo``), or an
        image above :data:`MAX_VOXELS`.

    Examples
    --------
    A 1 x 1 x 2 mm box at 0.3 mm voxels:

    >>> shape, h = grid_shape([0, 0, 0], [1e-3, 1e-3, 2e-3], 3e-4)
    >>> shape, (h * 1e6).round(2)
    ((3, 3, 7), array([333.33, 333.33, 285.71]))
    """
    lo, hi = _corners(lo, hi)
    if isinstance(voxel_size, (bool, np.bool_)) or not isinstance(voxel_size, (int, float, np.integer, np.floating)) \
            or not (np.isfinite(voxel_size) and voxel_size > 0):
        raise ValueError(f"voxel_size = {brief(voxel_size)}: must be a finite length > 0 [m] (one number). "
                         "Hint: pass a float such as d50 / 12")
    length = hi - lo
    with np.errstate(over="ignore"):  # as floats first: a count past int64 would wrap to a negative one
        counts = np.rint(length / voxel_size)
        total = np.prod(counts)
    if (counts < 1).any():  # it once became one voxel of the box's edge, unsaid
        raise ValueError(f"voxel_size = {voxel_size!r}: above twice the box's shortest edge {length.min():.3g} m, so "
                         "the grid would hold no voxel along it. Hint: voxel_size is in metres, like the box "
                         "(e.g. d50 / 12)")
    if total > MAX_VOXELS:
        shown = counts.astype(np.int64).tolist() if total < 2.0**62 else [float(f"{c:.3g}") for c in counts]
        raise ValueError(f"voxel_size = {voxel_size!r}: gives {shown} voxels, above the "
                         f"{MAX_VOXELS:.3g} limit. Hint: voxel_size is in metres, like the box")
    counts = counts.astype(np.int64)
    return tuple(int(c) for c in counts), length / counts


def voxelize(particles: Particles, lo, hi, voxel_size: float) -> np.ndarray:
    """Binary image of the grains in the box ``[lo, hi]``.

    A voxel is solid when its centre lies in (or on) a grain.  Grains near a
    periodic face of the specimen also paint their periodic images, so a grain
    cut by the face appears whole and a box reaching past the face sees the
    grains on the other side (as many periods away as the box needs).  A grain
    given outside the specimen box along a periodic axis is first wrapped into it
    (:func:`wrapped_positions`), as :func:`multiscale.topology.euler_exact_cell` does.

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

    Raises
    ------
    ValueError
        ``particles`` that is not a :class:`~multiscale.dem.Particles`; the errors of
        :func:`grid_shape` and :func:`check_shift_count`.
    """
    _check_particles(particles)
    shape, h = grid_shape(lo, hi, voxel_size)
    lo, hi = _corners(lo, hi)
    out = np.zeros(shape, dtype=np.bool_)
    if particles.n == 0:
        return out
    x = np.ascontiguousarray(wrapped_positions(particles))
    shifts = _shifts(particles, x, lo, hi, float(particles.radius.max()))
    _kernels.paint_spheres(x, particles.radius, shifts, lo, h, out)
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
        ``particles`` that is not a :class:`~multiscale.dem.Particles`; ``solid`` not binary, not
        of the grid's shape, or solid / pore where the grains are not (beyond round-off at their
        surfaces); the errors of :func:`grid_shape`.
    """
    _check_particles(particles)
    shape, h = grid_shape(lo, hi, voxel_size)
    lo, hi = _corners(lo, hi)
    reach = 2.0 * float(h.max())
    out = np.full(shape, reach)
    if solid is None:
        solid = voxelize(particles, lo, hi, voxel_size)
    else:
        solid = _binary(solid, "solid")
        if solid.shape != shape:
            raise ValueError(f"solid: shape {solid.shape} differs from the grid {shape} of the box")
    if particles.n:
        x = np.ascontiguousarray(wrapped_positions(particles))
        shifts = _shifts(particles, x, lo, hi, float(particles.radius.max()) + reach)
        _kernels.signed_distance(x, particles.radius, shifts, lo, h, reach, out)
    # voxelize decides from the squared distance, so the signs may differ by round-off at surface
    # voxels only: agree with solid there to the last bit; anywhere else solid is another image
    slack = 1e-9 * (float(np.abs(np.concatenate([lo, hi])).max()) + float(h.max()))
    wrong = np.count_nonzero(np.where(solid, out > slack, out < -slack))
    if wrong:
        raise ValueError(f"solid: {wrong} of {solid.size} voxels disagree with the grains (solid where no grain is, "
                         "or pore inside one), so it is not voxelize(particles, lo, hi, voxel_size) of this box. "
                         "Hint: leave solid out, or pass the image voxelize made of these grains")
    return np.where(solid, np.minimum(out, 0.0), np.maximum(out, 0.0))


def porosity(solid: np.ndarray) -> float:
    """Pore fraction of a binary image (``True`` = solid).

    Parameters
    ----------
    solid : array_like of bool
        The image, ``True`` = solid (any shape); integers or floats only as the values 0 and 1.

    Returns
    -------
    float
        Pore voxels over all voxels [-].

    Raises
    ------
    ValueError
        An empty image, or one that is not binary (grey values, NaN, text).

    Examples
    --------
    >>> porosity(np.array([[[True, False], [False, False]]]))
    0.75
    """
    solid = _binary(solid, "solid")
    if solid.size == 0:
        raise ValueError("porosity: the image is empty")
    return 1.0 - float(np.count_nonzero(solid)) / solid.size
