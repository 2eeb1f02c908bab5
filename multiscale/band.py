"""Shear-band detection from grain rotations, and unit cells inside and outside the band.

Grain rotation concentrates in the dilatant shear band (the paper's Fig. 2), so the
band is located from the profile of the accumulated rotation magnitude along the
shear-gradient axis (normal to the platens): its peak above the host level gives the
centre, its full width at half height above the host level the thickness.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from multiscale.dem.data import Particles

__all__ = ["Band", "UnitCell", "rotation_profile", "detect", "place_cells"]

log = logging.getLogger(__name__)

#: Smallest peak / host ratio of the rotation profile accepted as a band.
MIN_CONTRAST = 1.5


@dataclass(frozen=True)
class Band:
    """A planar shear band.

    Attributes
    ----------
    center : float
        Position of the band's mid-plane along ``axis`` [m].
    thickness : float
        Full width at half height of the rotation profile above the host level [m].
    normal : tuple of float
        Unit normal (the shear-gradient axis).
    contrast : float
        Peak / host (median) of the profile.
    axis : int
        Index of the normal axis.
    """

    center: float
    thickness: float
    normal: tuple
    contrast: float
    axis: int = 2

    def contains(self, z) -> np.ndarray:
        """Whether positions along the axis lie within the band.

        Parameters
        ----------
        z : float or array_like
            Positions along :attr:`axis` [m].

        Returns
        -------
        bool ndarray, shaped like ``z``
            True where ``|z - center| <= thickness / 2`` (the edges count as inside).

        Examples
        --------
        >>> band = Band(center=0.01, thickness=0.004, normal=(0.0, 0.0, 1.0), contrast=3.0)
        >>> band.contains([0.007, 0.009, 0.012, 0.013])
        array([False,  True,  True, False])
        """
        return np.abs(np.asarray(z) - self.center) <= self.thickness / 2


@dataclass(frozen=True)
class UnitCell:
    """An axis-aligned cubic unit cell [m]."""

    lo: tuple
    hi: tuple
    in_band: bool

    @property
    def center(self) -> np.ndarray:
        return (np.asarray(self.lo) + np.asarray(self.hi)) / 2


def rotation_profile(particles: Particles, axis: int = 2, bin_width: float | None = None):
    """Mean accumulated rotation magnitude [rad] of the grains in slabs along ``axis``.

    The slabs start at the lowest grain centre and are ``bin_width`` wide; a grain belongs
    to the slab holding its centre. Empty slabs hold 0 with count 0.

    Parameters
    ----------
    particles : Particles
        A snapshot with accumulated rotations ``rotation`` [rad].
    axis : int
        Axis of the profile (0, 1 or 2).
    bin_width : float, optional
        Slab width [m] (default: one mean grain diameter).

    Returns
    -------
    centres : (B,) ndarray
        Slab centres along ``axis`` [m].
    values : (B,) ndarray
        Mean rotation magnitude ``|rotation|`` of the slab's grains [rad].
    counts : (B,) int ndarray
        Grains in each slab.

    Raises
    ------
    ValueError
        When ``axis`` is not 0, 1 or 2, there are no grains, or ``bin_width`` is not positive.

    Examples
    --------
    >>> p = Particles.from_spheres([[0, 0, 0.5e-3], [0, 0, 2.5e-3]], [5e-4, 5e-4], [0, 0, 0], [3e-3] * 3)
    >>> centres, values, counts = rotation_profile(p, bin_width=1e-3)
    >>> np.allclose(centres, [0.001, 0.002]), counts.tolist()
    (True, [1, 1])
    """
    if axis not in (0, 1, 2):
        raise ValueError(f"axis = {axis!r}: must be 0, 1 or 2")
    if particles.n == 0:
        raise ValueError("particles: no grains to build a rotation profile from")
    width = bin_width if bin_width is not None else 2.0 * float(particles.radius.mean())
    if not (np.isfinite(width) and width > 0):
        raise ValueError(f"bin_width = {bin_width!r}: must be > 0 [m]")
    z = particles.x[:, axis]
    lo, hi = float(z.min()), float(z.max())
    n_bins = max(1, int(np.ceil((hi - lo) / width)))
    edges = lo + width * np.arange(n_bins + 1)
    which = np.clip(((z - lo) / width).astype(int), 0, n_bins - 1)
    magnitude = np.linalg.norm(particles.rotation, axis=1)
    counts = np.bincount(which, minlength=n_bins)
    sums = np.bincount(which, weights=magnitude, minlength=n_bins)
    values = np.divide(sums, counts, out=np.zeros(n_bins), where=counts > 0)
    return 0.5 * (edges[1:] + edges[:-1]), values, counts


def detect(particles: Particles, axis: int = 2, bin_width: float | None = None,
           platen_layers: int = 1, min_contrast: float = MIN_CONTRAST) -> Band:
    """Locate the shear band from the rotation profile along ``axis``.

    Parameters
    ----------
    particles : Particles
        A sheared snapshot with accumulated rotations.
    axis : int
        Shear-gradient axis (normal to the platens).
    bin_width : float, optional
        Slab width [m] (default: one mean grain diameter).
    platen_layers : int
        Slabs next to each platen left out (grains glued to the platens do not rotate).
    min_contrast : float
        Smallest peak / host ratio accepted (default :data:`MIN_CONTRAST`; 1 accepts the peak
        of any profile, for specimens too small to localise clearly -- check ``Band.contrast``).

    Returns
    -------
    Band
        Mid-plane, thickness (full width at half height above the host median of the
        3-slab smoothed profile), normal and contrast of the band.

    Raises
    ------
    ValueError
        When the profile has no peak of at least ``min_contrast`` times the host level.
    """
    centres, values, counts = rotation_profile(particles, axis, bin_width)
    keep = slice(platen_layers, len(values) - platen_layers) if len(values) > 2 * platen_layers + 2 else slice(None)
    centres, values, counts = centres[keep], values[keep], counts[keep]
    width = centres[1] - centres[0] if len(centres) > 1 else 2.0 * float(particles.radius.mean())
    smooth = np.convolve(np.pad(values, 1, mode="edge"), np.ones(3) / 3, mode="valid")
    host = float(np.median(smooth))
    peak_at = int(np.argmax(smooth))
    peak = float(smooth[peak_at])
    contrast = peak / host if host > 0 else (np.inf if peak > 0 else 0.0)
    if not contrast >= min_contrast:
        raise ValueError(f"no shear band: the rotation profile peaks at {peak:.3g} rad against a host level of "
                         f"{host:.3g} rad (ratio {contrast:.3g} < {min_contrast}). Hint: detect the band on the "
                         "last, most sheared snapshot, shear further, or lower analysis.min_band_contrast")
    half = host + 0.5 * (peak - host)
    a = peak_at
    while a > 0 and smooth[a - 1] >= half:
        a -= 1
    b = peak_at
    while b < len(smooth) - 1 and smooth[b + 1] >= half:
        b += 1
    weights = np.clip(smooth[a:b + 1] - host, 0, None)
    center = float(np.average(centres[a:b + 1], weights=weights))
    normal = tuple(float(i == axis) for i in range(3))
    band = Band(center=center, thickness=float((b - a + 1) * width), normal=normal, contrast=float(contrast),
                axis=axis)
    # debug: a library call says nothing; the dem stage and the cells summary line report the band
    log.debug("band: centre %.4g m, thickness %.4g m, rotation contrast %.3g", band.center, band.thickness,
              band.contrast)
    return band


def _slots(lo: np.ndarray, hi: np.ndarray, cell: float, axes: tuple) -> list:
    """Centres of non-overlapping cells tiling the box's tangential plane (one row per axis)."""
    grids = []
    for d in axes:
        n = int(np.floor((hi[d] - lo[d]) / cell + 1e-9))
        start = lo[d] + 0.5 * ((hi[d] - lo[d]) - n * cell)  # centre the tiling
        grids.append(start + cell * (np.arange(n) + 0.5))
    return [(a, b) for a in grids[0] for b in grids[1]]


def _spread(items: list, n: int) -> list:
    """n items spread evenly over the list."""
    if n == 0:
        return []
    idx = np.round(np.linspace(0, len(items) - 1, n)).astype(int) if n > 1 else [len(items) // 2]
    return [items[i] for i in idx]


def _specimen_box(band: Band, box, d50: float | None) -> tuple[np.ndarray, np.ndarray, float]:
    """Corners [m] of the specimen between the platens and its d50, from grains or from corners."""
    if isinstance(box, Particles):
        lo, hi = box.box_lo.copy(), box.box_hi.copy()
        lo[band.axis], hi[band.axis] = box.x[:, band.axis].min(), box.x[:, band.axis].max()
        d50 = d50 if d50 is not None else 2.0 * float(np.median(box.radius))
    else:
        lo, hi = (np.asarray(corner, float) for corner in box)
    if d50 is None:
        raise ValueError("d50: needed to keep host cells 3 d50 from the platens when box is (lo, hi)")
    return lo, hi, d50


def _host_layers(band: Band, bottom: float, top: float, cell: float, margin: float, gap: float) -> list[float]:
    """Centres along the band normal of the host-cell layers: ``gap`` [m] from the band's edges,
    ``margin`` [m] from the platens at ``bottom`` and ``top``, alternately below and above the
    band, nearest the band first."""
    z_below = band.center - band.thickness / 2 - gap - cell / 2
    z_above = band.center + band.thickness / 2 + gap + cell / 2
    layers = []
    while True:
        added = False
        if z_below - cell / 2 >= bottom + margin - 1e-12:
            layers.append(z_below)
            z_below -= cell
            added = True
        if z_above + cell / 2 <= top - margin + 1e-12:
            layers.append(z_above)
            z_above += cell
            added = True
        if not added:
            return layers


def place_cells(band: Band, box, cell_size: float, n_in: int, n_out: int, *, d50: float | None = None,
                platen_margin_d50: float = 3.0, host_gap: float = 1.0) -> tuple:
    """Non-overlapping cubic unit cells centred in the band and in the host matrix.

    Band cells are centred on the band's mid-plane; host cells keep at least ``host_gap``
    band thicknesses from the band's edges and ``platen_margin_d50`` grain diameters from the
    platens (the box faces along the band normal), above and below the band alternately.

    Parameters
    ----------
    band : Band
    box : Particles or (lo, hi)
        The specimen: its grains (box along the band normal from the grain centres, d50 from
        the median radius), or the corners [m] of the box between the platens.
    cell_size : float
        Cell edge [m].
    n_in, n_out : int
        Cells in the band and in the host matrix.
    d50 : float, optional
        Median grain diameter [m]; required when ``box`` is a pair of corners.

    Returns
    -------
    tuple of UnitCell
        The ``n_in`` band cells, then the ``n_out`` host cells.

    Raises
    ------
    ValueError
        When the requested cells do not fit, saying how many do.
    """
    lo, hi, d50 = _specimen_box(band, box, d50)
    if not (cell_size > 0 and d50 > 0):
        raise ValueError(f"cell_size = {cell_size!r}, d50 = {d50!r}: must be > 0 [m]")
    if n_in < 0 or n_out < 0:
        raise ValueError(f"n_in = {n_in}, n_out = {n_out}: must be >= 0")
    axis = band.axis
    tangential = tuple(d for d in range(3) if d != axis)
    slots = _slots(lo, hi, cell_size, tangential)

    def make(z: float, a: float, b: float, inside: bool) -> UnitCell:
        c = np.empty(3)
        c[axis], c[tangential[0]], c[tangential[1]] = z, a, b
        return UnitCell(lo=tuple(c - cell_size / 2), hi=tuple(c + cell_size / 2), in_band=inside)

    if n_in > len(slots):
        raise ValueError(f"cells_in_band = {n_in}: only {len(slots)} cells of {cell_size:.3g} m fit side by side "
                         "in the band. Hint: use smaller cells or fewer")
    band_cells = [make(band.center, a, b, True) for a, b in _spread(slots, n_in)]

    if not host_gap >= 0:
        raise ValueError(f"host_gap = {host_gap!r}: must be >= 0 (band thicknesses)")
    layers = _host_layers(band, lo[axis], hi[axis], cell_size, platen_margin_d50 * d50, host_gap * band.thickness)
    capacity = len(layers) * len(slots)
    if n_out > capacity:
        raise ValueError(f"cells_in_host = {n_out}: only {capacity} host cells of {cell_size:.3g} m fit {host_gap:g} "
                         f"band thickness ({band.thickness:.3g} m) from the band and {platen_margin_d50:g} d50 from "
                         "the platens. Hint: a taller specimen (specimen.aspect), smaller cells, or a smaller "
                         "analysis.host_gap / platen_margin_d50")
    host_cells = []
    per_layer = [0] * len(layers)
    for i in range(n_out):
        per_layer[i % len(layers)] += 1
    for z, count in zip(layers, per_layer):
        host_cells += [make(z, a, b, False) for a, b in _spread(slots, count)]
    return tuple(band_cells + host_cells)
