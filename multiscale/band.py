"""Shear-band detection from grain rotations, and unit cells inside and outside the band.

Grain rotation concentrates in the dilatant shear band (the paper's Fig. 2), so the
band is located from the profile of the accumulated rotation magnitude along the
shear-gradient axis (normal to the platens): its peak above the host level gives the
centre, its full width at half height above the host level the thickness. The same rule finds
the band of any other profile (:func:`profile_band`, e.g. the grains' local shear strain), and
:func:`displacements` and :func:`follow_box` follow grains and boxes of grains between snapshots.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from multiscale._checks import brief, check_record, finite_array, real_number, whole_number
from multiscale.dem.data import Particles
from multiscale.errors import TooFewSlabs

__all__ = ["Band", "UnitCell", "rotation_profile", "scaled_magnitudes", "detect", "profile_band", "place_cells",
           "displacements", "follow_box", "Localisation", "localisation"]

log = logging.getLogger(__name__)

#: Smallest peak / host ratio of the rotation profile accepted as a band.
MIN_CONTRAST = 1.5

#: Most slabs of a rotation profile (a bin width a million times under the specimen is a units slip).
MAX_BINS = 1_000_000


def _axis_of(axis, name: str = "axis") -> int:
    return whole_number(name, axis, "0, 1 or 2 (x, y or z)", "the shear-gradient axis is 2 (z)",
                        lambda a: a in (0, 1, 2))


@dataclass(frozen=True)
class Band:
    """A planar shear band.

    Attributes
    ----------
    center : float
        Position of the band's mid-plane along ``axis`` [m].
    thickness : float
        Full width at half height of the profile (the rotations', or another's, see
        :func:`profile_band`) above the host level [m].
    normal : tuple of float
        Unit normal (the shear-gradient axis).
    contrast : float or None
        Peak / host (median) of the profile, finite and >= 1; ``None`` for a band given rather
        than detected, or for a profile without a host level > 0 or without a finite ratio
        (:func:`profile_band`).
    axis : int
        Index of the normal axis (0, 1 or 2).

    Raises
    ------
    ValueError
        (on construction) A centre that is not finite, a thickness that is not finite and > 0, a
        normal that is not the unit vector of ``axis``, a contrast not ``None`` nor finite >= 1,
        or an axis not 0, 1 or 2. Whether the centre lies in the specimen is checked by
        :func:`place_cells`, which knows the specimen.
    """

    center: float
    thickness: float
    normal: tuple
    contrast: float | None
    axis: int = 2

    def __post_init__(self) -> None:
        axis = _axis_of(self.axis, "Band.axis")
        real_number("Band.center", self.center, "a finite position [m]", "give the band's mid-plane in m")
        real_number("Band.thickness", self.thickness, "a finite thickness > 0 [m]", "give the band's width in m",
                    lambda t: t > 0)
        if self.contrast is not None:
            real_number("Band.contrast", self.contrast, "None (a given band) or a finite ratio >= 1",
                        "the peak / host rotation ratio, or None", lambda c: c >= 1)
        unit = tuple(float(d == axis) for d in range(3))
        try:
            normal = np.asarray(self.normal, dtype=float)
        except (TypeError, ValueError):
            normal = np.full(1, np.nan)
        if normal.shape != (3,) or not np.allclose(normal, unit, rtol=0, atol=1e-9):
            raise ValueError(f"Band.normal = {self.normal!r}: allowed: the unit vector of axis {axis}, {unit}. Hint: "
                             "the band is normal to its axis; give both consistently")
        object.__setattr__(self, "normal", unit)
        object.__setattr__(self, "axis", axis)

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

    def covers(self, other: "Band") -> float:
        """The share [-] of ``other``'s thickness that this band overlaps, in [0, 1].

        Parameters
        ----------
        other : Band
            The band to cover (along the same axis).

        Returns
        -------
        float
            The overlap of the two bands over ``other.thickness``, clipped to [0, 1].

        Examples
        --------
        >>> Band(center=0.01, thickness=0.004, normal=(0.0, 0.0, 1.0), contrast=None).covers(
        ...     Band(center=0.012, thickness=0.004, normal=(0.0, 0.0, 1.0), contrast=None))
        0.5
        """
        top = min(self.center + self.thickness / 2, other.center + other.thickness / 2)
        overlap = top - max(self.center - self.thickness / 2, other.center - other.thickness / 2)
        return min(1.0, max(0.0, overlap / other.thickness))  # rounding can put a band that holds other at 1 + 1 ulp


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
        When ``particles`` is not a :class:`Particles`, ``axis`` is not 0, 1 or 2, there are no grains,
        ``bin_width`` is not a finite number > 0, or it would cut the spread of the grain centres into
        more than :data:`MAX_BINS` slabs.

    Examples
    --------
    >>> p = Particles.from_spheres([[0, 0, 0.5e-3], [0, 0, 2.5e-3]], [5e-4, 5e-4], [0, 0, 0], [3e-3] * 3)
    >>> centres, values, counts = rotation_profile(p, bin_width=1e-3)
    >>> np.allclose(centres, [0.001, 0.002]), counts.tolist()
    (True, [1, 1])
    """
    check_record("particles", particles, Particles, "read them with multiscale.dem.read_particles(path, "
                 "rotation=...)")
    centres, which = _slabs(particles, _axis_of(axis), bin_width)
    magnitude, scale = scaled_magnitudes(particles.rotation)  # the slab sums in that unit too
    counts = np.bincount(which, minlength=len(centres))
    sums = np.bincount(which, weights=magnitude, minlength=len(centres))
    values = np.divide(sums, counts, out=np.zeros(len(centres)), where=counts > 0) * scale
    return centres, values, counts


def _slabs(particles: Particles, axis: int, bin_width: float | None) -> tuple[np.ndarray, np.ndarray]:
    """The slabs of :func:`rotation_profile`: their centres [m] and each grain's slab (refusing, as it does,
    no grains, or a ``bin_width`` not finite > 0 or cutting the grains into more than :data:`MAX_BINS`)."""
    if particles.n == 0:
        raise ValueError("particles: no grains to build a rotation profile from")
    width = bin_width if bin_width is not None else 2.0 * float(particles.radius.mean())
    width = real_number("bin_width", width, "a finite slab width > 0 [m]", "about one grain diameter (the default)",
                        lambda w: w > 0)
    z = particles.x[:, axis]
    lo, hi = float(z.min()), float(z.max())
    if (hi - lo) / width > MAX_BINS:
        raise ValueError(f"bin_width = {bin_width!r}: cuts the {hi - lo:.4g} m spread of grain centres into "
                         f"{(hi - lo) / width:.3g} slabs; allowed: at most {MAX_BINS} (bin_width >= "
                         f"{(hi - lo) / MAX_BINS:.3g} m). Hint: about one grain diameter (the default)")
    n_bins = max(1, int(np.ceil((hi - lo) / width)))
    edges = lo + width * np.arange(n_bins + 1)
    which = np.clip(((z - lo) / width).astype(int), 0, n_bins - 1)
    return 0.5 * (edges[1:] + edges[:-1]), which


def scaled_magnitudes(rotation) -> tuple[np.ndarray, float]:
    """|rotation| of each grain in units of a power of two near the largest component, and that unit.

    The magnitudes neither overflow nor underflow for any finite rotation (1e+-200 rad had given the
    band an inf / inf contrast or "no grain rotates"), and their sums and ratios are the same bits as
    those of the plain norm wherever that one is finite and normal (a power of two scales exactly).

    Parameters
    ----------
    rotation : ndarray (N, 3)
        Accumulated rotations [rad], finite.

    Returns
    -------
    magnitude : ndarray (N,)
        ``|rotation| / scale`` [-], below 2 sqrt(3).
    scale : float
        The unit [rad], a power of two (0.5 for all-zero rotations).

    Raises
    ------
    ValueError
        ``rotation`` not an (N, 3) array of finite real numbers.

    Examples
    --------
    >>> magnitude, scale = scaled_magnitudes(np.array([[3.0, 4.0, 0.0]]))
    >>> magnitude.tolist(), scale
    ([1.25], 4.0)
    >>> bool(np.isfinite(scaled_magnitudes(np.array([[1e300, 1e300, 0.0]]))[0]).all())  # its norm overflows
    True
    """
    rotation = finite_array("rotation", rotation, "an (N, 3) array of finite rotations [rad]",
                            "pass Particles.rotation", lambda shape: len(shape) == 2 and shape[1] == 3)
    largest = float(np.abs(rotation).max()) if rotation.size else 0.0
    scale = float(np.ldexp(1.0, int(np.frexp(largest)[1]) - 1))
    return np.linalg.norm(rotation / scale, axis=1), scale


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
        Slabs next to each platen left out (grains glued to the platens do not rotate); an
        integer >= 0 that leaves at least 3 slabs (the smoothing's width).
    min_contrast : float
        Smallest peak / host ratio accepted, finite and >= 1 (default :data:`MIN_CONTRAST`; 1
        accepts the peak of any profile, for specimens too small to localise clearly -- check
        ``Band.contrast``).

    Returns
    -------
    Band
        Mid-plane, thickness (full width at half height above the host median of the
        3-slab smoothed profile), normal and contrast (finite) of the band.

    Raises
    ------
    ValueError
        When the profile has no peak of at least ``min_contrast`` times the host level; when no
        grain rotates at all; when the host level (the median slab) is 0 while the peak is not, so
        the contrast is unbounded (refused rather than reported as inf, which JSON cannot hold
        and no threshold can compare honestly); or for ``platen_layers``, ``min_contrast`` out of range
        (and see :func:`rotation_profile`).
    TooFewSlabs
        A ``ValueError`` (:mod:`multiscale.errors`): when the profile has fewer than 3 slabs, or
        ``platen_layers`` leaves fewer.
    """
    layers = whole_number("platen_layers", platen_layers, "an integer >= 0 (slabs left out at each platen)",
                          "the platens glue one layer of grains: 1", lambda k: k >= 0)
    min_contrast = real_number("min_contrast", min_contrast, "a finite ratio >= 1", "1.5 (the default); 1 "
                               "accepts the peak of any profile", lambda c: c >= 1)
    centres, values, _ = rotation_profile(particles, axis, bin_width)
    if len(values) < 3 and np.ptp(particles.x[:, axis]) == 0:
        raise ValueError(f"particles: all {particles.n} grain centres lie at {particles.x[0, axis]:.6g} m along axis "
                         f"{axis}, so there is no rotation profile across them; allowed: grains spread over at "
                         "least 3 slabs. Hint: pass the specimen's grains, or detect along another axis")
    if len(values) < 3:
        shown = repr(bin_width) if bin_width is not None else f"{2.0 * float(particles.radius.mean()):.4g} (the default)"
        raise TooFewSlabs(f"bin_width = {shown}: cuts the grain centres into {len(values)} slab(s) along axis "
                          f"{axis}; allowed: at least 3 slabs (the smoothing's width). Hint: a narrower bin_width "
                          "(default: one mean grain diameter)")
    if len(values) - 2 * layers < 3:
        raise TooFewSlabs(f"platen_layers = {platen_layers!r}: leaves {max(len(values) - 2 * layers, 0)} of the "
                          f"{len(values)} slabs of the rotation profile; allowed: at most {(len(values) - 3) // 2}"
                          " (3 slabs or more remain). Hint: a narrower bin_width, or platen_layers = 0")
    keep = slice(layers, len(values) - layers)
    center, thickness, peak, host = _peak_band(centres[keep], values[keep])
    contrast = _contrast(peak, host, min_contrast)
    normal = tuple(float(i == axis) for i in range(3))
    band = Band(center=center, thickness=thickness, normal=normal, contrast=contrast, axis=axis)
    # debug: a library call says nothing; the dem stage and the cells summary line report the band
    log.debug("band: centre %.4g m, thickness %.4g m, rotation contrast %.3g", band.center, band.thickness,
              band.contrast)
    return band


def _peak_band(centres: np.ndarray, values: np.ndarray) -> tuple[float, float, float, float]:
    """The rule of :func:`detect` on a profile of evenly spaced slabs: centre [m], thickness [m], peak and
    host level (the median) of its 3-slab smoothing (see :func:`profile_band`)."""
    width = centres[1] - centres[0]
    smooth = np.convolve(np.pad(values, 1, mode="edge"), np.ones(3) / 3, mode="valid")
    host = float(np.median(smooth))
    peak_at = int(np.argmax(smooth))
    peak = float(smooth[peak_at])
    a, b = _half_height(smooth, peak_at, host + 0.5 * (peak - host))
    weights = np.clip(smooth[a:b + 1] - host, 0, None)
    # a flat profile (accepted with min_contrast 1) weighs every slab of the run alike
    center = float(np.average(centres[a:b + 1], weights=weights if weights.sum() > 0 else None))
    return center, float((b - a + 1) * width), peak, host


def profile_band(centres, values, axis: int = 2) -> Band:
    """The band of any profile across the specimen by the rule :func:`detect` applies to the rotations.

    The profile is smoothed over 3 slabs; its host level is the median slab, the band the run of slabs
    around the peak at or above half the height of the peak above the host level (full width at half
    height), its centre their mean position weighted by the height above the host level. Meant for
    other measures of localisation than the rotations (:func:`localisation`: the local shear strain and
    dilation of the grains' displacements), to compare their bands with the rotations' on one rule.

    Parameters
    ----------
    centres : array_like (B,)
        Slab centres along ``axis`` [m], evenly spaced, increasing, B >= 3 (the platens' slabs left
        out by the caller).
    values : array_like (B,)
        The profile (any unit), finite.
    axis : int
        The profile's axis, the band's normal (0, 1 or 2).

    Returns
    -------
    Band
        Its ``contrast`` is peak / host level of the smoothed profile, or None where the host level
        is not > 0 or the ratio not finite (no ratio to give). A profile of no sign change, such as
        the dilation of a specimen that compacts everywhere, still has a highest run of slabs: its
        ``contrast`` None says that it does not stand above a host level > 0. The first of tied
        peaks is taken.

    Raises
    ------
    ValueError
        ``centres`` and ``values`` not finite 1-D arrays of one length >= 3, or ``centres`` not
        increasing evenly (to 1e-9 of the slab width); ``axis`` not 0, 1 or 2.

    Examples
    --------
    >>> band = profile_band([0.5, 1.5, 2.5, 3.5, 4.5, 5.5, 6.5], [1, 1, 1, 4, 1, 1, 1])
    >>> band.center, band.thickness, band.contrast
    (3.5, 3.0, 2.0)
    """
    axis = _axis_of(axis)
    centres, values = (finite_array(name, value, "a finite 1-D profile of at least 3 slabs", hint,
                                    lambda shape: len(shape) == 1 and shape[0] >= 3)
                       for name, value, hint in (("centres", centres, "the slabs' centres [m]"),
                                                 ("values", values, "one value per slab")))
    step = np.diff(centres)
    if len(values) != len(centres) or not (step[0] > 0 and np.allclose(step, step[0], rtol=0, atol=1e-9 * step[0])):
        raise ValueError(f"centres: {len(centres)} slab centres spaced {brief(step.tolist())} for {len(values)} "
                         "values; allowed: one centre per value, increasing evenly. Hint: the centres "
                         "rotation_profile gives")
    center, thickness, peak, host = _peak_band(centres, values)
    ratio = peak / host if host > 0 else math.inf  # floats: a ratio past float64's range is inf, not an error
    return Band(center=center, thickness=thickness, normal=tuple(float(i == axis) for i in range(3)),
                contrast=ratio if math.isfinite(ratio) else None, axis=axis)


def _contrast(peak: float, host: float, min_contrast: float) -> float:
    """Peak / host of the smoothed profile [-], finite, or the one-line refusal."""
    hint = ("Hint: detect the band on the last, most sheared snapshot, shear further, or lower "
            "analysis.min_band_contrast")
    if not peak > 0:
        raise ValueError("no shear band: no grain rotates (the rotation profile is 0 rad everywhere); allowed: "
                         "accumulated rotations that are not all zero. Hint: pass the rotations (read_particles("
                         "..., rotation=...)) of a sheared snapshot")
    if not host > 0:
        raise ValueError(f"no shear band contrast: the rotation profile peaks at {peak:.3g} rad but its host level "
                         "(the median slab) is 0 rad, so the peak / host ratio is unbounded; allowed: a host that "
                         "rotates. Hint: check that every grain carries its accumulated rotation, or widen bin_width "
                         "if most slabs are empty")
    contrast = peak / host
    if not contrast >= min_contrast:
        raise ValueError(f"no shear band: the rotation profile peaks at {peak:.3g} rad against a host level of "
                         f"{host:.3g} rad (ratio {contrast:.3g} < {min_contrast}). {hint}")
    return float(contrast)


def _half_height(smooth: np.ndarray, peak_at: int, half: float) -> tuple[int, int]:
    """First and last slab of the run around ``peak_at`` at or above ``half``."""
    a = peak_at
    while a > 0 and smooth[a - 1] >= half:
        a -= 1
    b = peak_at
    while b < len(smooth) - 1 and smooth[b + 1] >= half:
        b += 1
    return a, b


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
        if box.n == 0:
            raise ValueError("box: a Particles snapshot without grains; allowed: the grains of the specimen. Hint: "
                             "pass a packed snapshot, or the corners (lo, hi) [m] and d50")
        lo, hi = box.box_lo.copy(), box.box_hi.copy()
        lo[band.axis], hi[band.axis] = box.x[:, band.axis].min(), box.x[:, band.axis].max()
        d50 = d50 if d50 is not None else 2.0 * float(np.median(box.radius))
    else:
        lo, hi = _corners(box)
    if d50 is None:
        raise ValueError("d50: needed to keep host cells 3 d50 from the platens when box is (lo, hi)")
    return lo, hi, d50


def _corners(box) -> tuple[np.ndarray, np.ndarray]:
    """The corners ``(lo, hi)`` [m] of a box given as a pair, checked: (3,) each, finite, hi > lo."""
    try:
        lo, hi = (np.asarray(corner, dtype=float) for corner in box)
    except (TypeError, ValueError):
        raise ValueError(f"box = {box!r}: allowed: Particles, or a pair (lo, hi) of 3 coordinates [m] each. Hint: "
                         "box=([0, 0, 0], [lx, ly, lz])") from None
    if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError(f"box = ({lo.tolist()}, {hi.tolist()}): allowed: two corners of 3 finite coordinates [m]. "
                         "Hint: box=([0, 0, 0], [lx, ly, lz])")
    if not np.all(hi > lo):
        raise ValueError(f"box = ({lo.tolist()}, {hi.tolist()}): allowed: hi > lo on every axis. Hint: swap or fix "
                         "the corners")
    return lo, hi


def _check_request(band: Band, lo: np.ndarray, hi: np.ndarray, cell_size, d50, n_in, n_out, margin, host_gap):
    """The arguments of :func:`place_cells` as numbers, checked; the band's centre and cells inside the box."""
    cell_size = real_number("cell_size", cell_size, "a finite edge > 0 [m]", "analysis.cell_size_d50 x d50",
                            lambda c: c > 0)
    d50 = real_number("d50", d50, "a finite diameter > 0 [m]", "the median grain diameter in m", lambda d: d > 0)
    n_in, n_out = (whole_number(name, n, "an integer >= 0", "a number of cells", lambda k: k >= 0)
                   for name, n in (("n_in", n_in), ("n_out", n_out)))
    margin = real_number("platen_margin_d50", margin, "a finite number >= 0 (grain diameters)",
                         "3 keeps host cells 3 d50 from the platens", lambda m: m >= 0)
    host_gap = real_number("host_gap", host_gap, "a finite number >= 0 (band thicknesses)",
                           "1 keeps host cells one band thickness from the band", lambda g: g >= 0)
    axis = band.axis
    _check_tiling(lo, hi, cell_size, axis)
    bottom, top = float(lo[axis]), float(hi[axis])
    if not bottom <= band.center <= top:
        raise ValueError(f"band.center = {band.center!r}: outside the specimen, {bottom:.6g} .. {top:.6g} m along "
                         f"axis {axis}; allowed: a centre between the platens. Hint: detect the band on this "
                         "specimen (band.detect), or give its centre in m")
    if n_in and not (bottom <= band.center - cell_size / 2 and band.center + cell_size / 2 <= top):
        raise ValueError(f"cells_in_band = {n_in}: band cells of {cell_size:.3g} m centred at {band.center:.6g} m "
                         f"reach past the specimen, {bottom:.6g} .. {top:.6g} m along axis {axis}; allowed: cells "
                         "inside the specimen. Hint: use smaller cells (analysis.cell_size_d50)")
    return cell_size, d50, n_in, n_out, margin, host_gap


def _check_tiling(lo: np.ndarray, hi: np.ndarray, cell: float, axis: int) -> None:
    """Refuse a cell edge that cuts the specimen's plane into more than :data:`MAX_BINS` cells side by
    side, or its height into more than :data:`MAX_BINS` layers (a units slip: the slots are listed)."""
    sides = [float(hi[d] - lo[d]) for d in range(3)]
    plane = [sides[d] for d in range(3) if d != axis]
    count = max(plane[0] / cell * (plane[1] / cell), sides[axis] / cell)  # Python floats: inf past float64
    if count > MAX_BINS:
        least = max((plane[0] * plane[1] / MAX_BINS) ** 0.5, sides[axis] / MAX_BINS)
        shown = f"{count:.3g}" if np.isfinite(count) else "over 1e+308"
        raise ValueError(f"cell_size = {cell!r}: cuts the specimen ({' x '.join(f'{x:.4g}' for x in sides)} m) into "
                         f"{shown} cells (side by side in its plane, or layers along axis {axis}); allowed: at most "
                         f"{MAX_BINS} (cell_size >= {least:.3g} m). Hint: analysis.cell_size_d50 x d50, in m like "
                         "the specimen")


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
    platen_margin_d50 : float
        Least distance of host cells from the platens [d50], >= 0.
    host_gap : float
        Least distance of host cells from the band's edges [band thicknesses], >= 0.

    Returns
    -------
    tuple of UnitCell
        The ``n_in`` band cells, then the ``n_out`` host cells.

    Raises
    ------
    ValueError
        When the requested cells do not fit, saying how many do; when the band's centre lies
        outside the specimen along its axis, or the band cells would reach past it; for a box
        that is not Particles with grains or two finite corners (3,) with hi > lo; for
        ``cell_size``, ``d50`` not finite > 0, ``n_in``, ``n_out`` not integers >= 0, or
        ``platen_margin_d50``, ``host_gap`` not finite >= 0; a ``cell_size`` that cuts the specimen's
        plane into more than :data:`MAX_BINS` cells side by side, or its height into more layers.
    """
    if not isinstance(band, Band):
        raise ValueError(f"band = {band!r}: allowed: a Band. Hint: band.detect(particles) or Band(...)")
    lo, hi, d50 = _specimen_box(band, box, d50)
    cell_size, d50, n_in, n_out, platen_margin_d50, host_gap = _check_request(
        band, lo, hi, cell_size, d50, n_in, n_out, platen_margin_d50, host_gap)
    axis = band.axis
    tangential = tuple(d for d in range(3) if d != axis)
    slots = _slots(lo, hi, cell_size, tangential)

    def make(z: float, a: float, b: float, inside: bool) -> UnitCell:
        c = np.empty(3)
        c[axis], c[tangential[0]], c[tangential[1]] = z, a, b
        return UnitCell(lo=tuple(c - cell_size / 2), hi=tuple(c + cell_size / 2), in_band=inside)

    if n_in > len(slots):
        plane = " x ".join(f"{hi[d] - lo[d]:.3g}" for d in tangential)
        raise ValueError(f"cells_in_band = {n_in}: only {len(slots)} cells of {cell_size:.3g} m fit side by side "
                         f"in the band (its plane {plane} m). Hint: fewer cells_in_band, smaller cells "
                         "(analysis.cell_size_d50), or a wider specimen (more grains, or specimen.aspect of a DEM scene)")
    band_cells = [make(band.center, a, b, True) for a, b in _spread(slots, n_in)]

    layers = _host_layers(band, lo[axis], hi[axis], cell_size, platen_margin_d50 * d50, host_gap * band.thickness)
    capacity = len(layers) * len(slots)
    if n_out > capacity:
        raise ValueError(f"cells_in_host = {n_out}: only {capacity} host cells of {cell_size:.3g} m fit "
                         f"{host_gap:g} × the band's thickness ({band.thickness:.3g} m) from the band and "
                         f"{platen_margin_d50:g} d50 from the platens. Hint: a taller specimen (specimen.aspect of a "
                         "DEM scene), smaller cells, or a smaller analysis.host_gap / platen_margin_d50")
    host_cells = []
    per_layer = [0] * len(layers)
    for i in range(n_out):
        per_layer[i % len(layers)] += 1
    for z, count in zip(layers, per_layer):
        host_cells += [make(z, a, b, False) for a, b in _spread(slots, count)]
    return tuple(band_cells + host_cells)


def displacements(reference: Particles, other: Particles) -> tuple[np.ndarray, np.ndarray]:
    """Displacement [m] of each grain of ``reference`` into ``other``, found by its id.

    Parameters
    ----------
    reference, other : Particles
        Two snapshots of one specimen (the same ids; grains missing from ``other`` are flagged).

    Returns
    -------
    found : ndarray of bool (N,)
        Which grains of ``reference`` ``other`` holds.
    u : ndarray (N, 3)
        ``x_other - x_reference`` [m] of the found grains, NaN for the others.

    Raises
    ------
    ValueError
        A snapshot that is not :class:`Particles`, or that lists an id twice.

    Notes
    -----
    Along a periodic axis a grain's displacement is taken as its minimum image (the centres are given
    wrapped or not, see :class:`Particles`), so it must stay under half the period between the two
    snapshots. Between two snapshots of a platen shear a grain moves about as far as the top platen
    at most, the strain times the specimen's height: in the paper record's run 7.1 d50 at most from 0
    to 12 %, against a period of 39 d50.

    Examples
    --------
    A grain that moved by 0.5 along x across the periodic face at x = 4 (given wrapped), and one that
    ``other`` lacks:

    >>> before = Particles.from_spheres([[3.8, 1.0, 1.0], [1.0, 1.0, 1.0]], [0.2, 0.2], [0, 0, 0], [4, 2, 2])
    >>> after = Particles.from_spheres([[0.3, 1.0, 1.0]], [0.2], [0, 0, 0], [4, 2, 2])
    >>> found, u = displacements(before, after)
    >>> found.tolist(), u[0].tolist()
    ([True, False], [0.5, 0.0, 0.0])
    """
    for name, value in (("reference", reference), ("other", other)):
        check_record(name, value, Particles, "two snapshots of one specimen, e.g. from multiscale.dem.read_particles")
        repeated = value.n - np.unique(value.ids).size
        if repeated:
            raise ValueError(f"{name}: lists {repeated} grain ids more than once; allowed: one grain per id. "
                             "Hint: read each snapshot from one dump of one specimen")
    u = np.full((reference.n, 3), np.nan)
    if other.n == 0:
        return np.zeros(reference.n, dtype=bool), u
    order = np.argsort(other.ids, kind="stable")
    at = np.minimum(np.searchsorted(other.ids[order], reference.ids), other.n - 1)
    found = other.ids[order[at]] == reference.ids
    u[found] = reference.minimum_image(other.x[order[at[found]]] - reference.x[found])
    return found, u


def follow_box(reference: Particles, other: Particles, lo, hi) -> tuple[np.ndarray, np.ndarray, int]:
    """The box ``[lo, hi]`` of ``reference`` moved with its grains into ``other``.

    The grains whose centres lie in the box in ``reference`` are found in ``other`` by their ids,
    and the box is translated by their mean displacement from ``reference`` to ``other``: it then
    holds about the same material (a translation only; the box does not shear or dilate with it).
    The pipeline's cells are Eulerian instead (the same boxes in space at every snapshot);
    ``benchmarks/bench_cells_frame.py`` measures what that changes.

    Parameters
    ----------
    reference, other : Particles
        Two snapshots of one specimen (the same ids; grains missing from ``other`` are left out).
    lo, hi : array_like (3,)
        The box's corners in ``reference`` [m].

    Returns
    -------
    lo, hi : ndarray (3,)
        The moved box's corners [m].
    grains : int
        Grains whose mean displacement moved it.

    Raises
    ------
    ValueError
        A snapshot that is not :class:`Particles` or that lists an id twice, corners that are not
        finite (3,) with hi > lo, a box that holds no grain centre of ``reference``, or one whose
        grains ``other`` lacks.

    Notes
    -----
    The displacements are :func:`displacements`' (minimum images along the periodic axes).

    Examples
    --------
    A grain that moved by 0.5 along x, across the periodic face at x = 4 (given wrapped), takes its
    box along:

    >>> before = Particles.from_spheres([[3.8, 1.0, 1.0]], [0.2], [0, 0, 0], [4, 2, 2])
    >>> after = Particles.from_spheres([[0.3, 1.0, 1.0]], [0.2], [0, 0, 0], [4, 2, 2])
    >>> lo, hi, grains = follow_box(before, after, [3.5, 0.5, 0.5], [4.0, 1.5, 1.5])
    >>> lo.tolist(), hi.tolist(), grains
    ([4.0, 0.5, 0.5], [4.5, 1.5, 1.5], 1)
    """
    found, u = displacements(reference, other)  # checks both snapshots
    lo, hi = (finite_array(name, value, "3 finite coordinates [m]", "pass [x, y, z]", lambda s: s == (3,))
              for name, value in (("lo", lo), ("hi", hi)))
    if np.any(hi <= lo):
        raise ValueError(f"box lo = {lo.tolist()}, hi = {hi.tolist()}: every hi must exceed lo")
    inside = np.all(np.abs(reference.minimum_image(reference.x - (lo + hi) / 2)) <= (hi - lo) / 2, axis=1)
    if not inside.any():
        raise ValueError(f"box lo = {lo.tolist()}, hi = {hi.tolist()}: holds no grain centre of reference, so "
                         "nothing to follow; allowed: a box holding grains. Hint: a box inside the specimen "
                         "(its grains' centres span it)")
    found &= inside
    if not found.any():
        raise ValueError(f"box lo = {lo.tolist()}, hi = {hi.tolist()}: {int(inside.sum())} grain centres of reference "
                         "lie in it and other has none of their ids; allowed: a box holding grains of both snapshots. "
                         "Hint: pass two snapshots of one specimen")
    moved = u[found].mean(axis=0)
    return lo + moved, hi + moved, int(found.sum())


@dataclass(frozen=True)
class Localisation:
    """Where a platen shear sheared and dilated the specimen, against its band (:func:`localisation`).

    Attributes
    ----------
    shear_strain, dilation : Band
        The bands of the local shear strain du_x/dz, taken in the shear's sense, and of the local
        dilation du_z/dz, taken in the sense of the specimen's change of height (a compacting specimen's
        band is where it compacts most), by the rule of :func:`profile_band` (their ``contrast`` is the
        profile's peak over its median slab, None where that is not > 0).
    shear_share : float
        Share [-] of the shear displacement (along x) from the lowest slab to the highest that is taken
        up across the band.
    rise_share : float or None
        The same of the rise (along z); None where the height did not change between those slabs.
    height_share : float
        The share [-] of that span of slabs that the band covers: the shares of a uniform shear and dilation.
    grains : int
        Grains of ``last`` found in ``first``.
    slab_width : float
        The slabs' width [m].
    """

    shear_strain: Band
    dilation: Band
    shear_share: float
    rise_share: float | None
    height_share: float
    grains: int
    slab_width: float


def localisation(first: Particles, last: Particles, band: Band, *, platen_layers: int = 1) -> Localisation:
    """Where the grains sheared and dilated between two snapshots of a platen shear, against ``band``.

    The grains' displacements from ``first`` to ``last`` (:func:`displacements`, by id) are averaged in
    the slabs of :func:`rotation_profile` (one mean grain diameter, the grains by their centres in
    ``last``, as :func:`detect` takes them), the platens' slabs left out. The local shear strain du_x/dz
    and dilation du_z/dz are the differences of neighbouring slabs' means over the slab width, at the
    faces between them; their bands come from the rule :func:`detect` applies to the rotations
    (:func:`profile_band`). Meant to check that the rotations' band is where the specimen localises
    (``benchmarks/bench_band_kinematics.py``, and the report).

    Parameters
    ----------
    first, last : Particles
        The snapshots before and after the shear (x the shear direction, z the platens' normal).
    band : Band
        The band to compare with (normal along z), e.g. ``detect(last)``.
    platen_layers : int
        Slabs left out at each platen, as :func:`detect`'s (>= 0, leaving at least 4 slabs).

    Returns
    -------
    Localisation

    Raises
    ------
    ValueError
        Snapshots that are not :class:`Particles` or that list an id twice; a ``band`` that is not a
        :class:`Band` along z; ``platen_layers`` not an integer >= 0 leaving 4 slabs; a slab between the
        platens' without a grain of both snapshots; no shear displacement between the lowest and the
        highest slab (nothing to share); and :func:`rotation_profile`'s refusals of ``last``.

    Examples
    --------
    Grains in 12 layers along z (the platens' layers among them) that shear and rise only between the
    layers at z = 5.5 and 7.5: a band from z = 6 to 8 takes up all of both, in 22 % of the height
    (no contrast: the profiles are 0 outside the band, no host level to stand above):

    >>> z = np.repeat(np.arange(12.0) + 0.5, 4)
    >>> x = np.column_stack([np.tile([0.5, 1.5, 2.5, 3.5], 12), np.full(48, 2.0), z])
    >>> before = Particles.from_spheres(x, np.full(48, 0.5), [0, 0, 0], [4, 4, 12])
    >>> step = np.clip(z - 5.5, 0.0, 2.0)[:, None] * [0.5, 0.0, 0.1]
    >>> after = Particles.from_spheres(x + step, np.full(48, 0.5), [0, 0, 0], [4, 4, 13])
    >>> found = localisation(before, after, Band(center=7.0, thickness=2.0, normal=(0.0, 0.0, 1.0), contrast=None))
    >>> round(found.shear_strain.center, 9), round(found.shear_share, 9), round(found.rise_share, 9)
    (7.0, 1.0, 1.0)
    >>> round(found.height_share, 3), found.shear_strain.contrast
    (0.222, None)
    """
    if not isinstance(band, Band) or band.axis != 2:
        raise ValueError(f"band = {brief(band)}: allowed: a Band normal to z. Hint: band.detect(last)")
    layers = whole_number("platen_layers", platen_layers, "an integer >= 0 (slabs left out at each platen)",
                          "the platens glue one layer of grains: 1", lambda k: k >= 0)
    centres, ux, uz, grains = _slab_displacements(first, last, layers)
    width = centres[1] - centres[0]
    faces = centres[:-1] + width / 2
    shear, rise = ux[-1] - ux[0], uz[-1] - uz[0]
    if shear == 0:
        raise ValueError("first, last: the grains did not shear between the lowest and the highest slab; allowed: "
                         "two snapshots of a shear. Hint: the first and the last snapshot of the run")
    # the band as far as the slabs' span reaches (the shares' interpolation stops at its ends)
    lo, hi = (float(np.clip(band.center + side * band.thickness / 2, centres[0], centres[-1])) for side in (-1, 1))

    def share(profile: np.ndarray, span: float) -> float:
        return float(np.diff(np.interp((lo, hi), centres, profile))[0] / span)

    return Localisation(shear_strain=profile_band(faces, np.sign(shear) * np.diff(ux) / width),
                        dilation=profile_band(faces, (np.sign(rise) or 1.0) * np.diff(uz) / width),
                        shear_share=share(ux, shear), rise_share=share(uz, rise) if rise else None,
                        height_share=(hi - lo) / (centres[-1] - centres[0]), grains=grains,
                        slab_width=float(width))


def _slab_displacements(first: Particles, last: Particles, layers: int) -> tuple:
    """:func:`localisation`'s slabs between the platens' ``layers``: their centres [m], the mean x and z
    displacements [m] from ``first`` to ``last`` of their grains (by their centres in ``last``), and the
    number of grains found in both."""
    found, u = displacements(last, first)  # x_first - x_last, per grain of last
    centres, which = _slabs(last, 2, None)
    if len(centres) - 2 * layers < 4:
        raise ValueError(f"platen_layers = {layers!r}: leaves {max(len(centres) - 2 * layers, 0)} of the "
                         f"{len(centres)} slabs; allowed: at least 4. Hint: a taller specimen, or platen_layers = 0")
    counts = np.bincount(which[found], minlength=len(centres))
    keep = slice(layers, len(centres) - layers)
    if not counts[keep].all():
        raise ValueError(f"last: slabs {(np.flatnonzero(counts[keep] == 0) + layers).tolist()} of its rotation "
                         "profile hold no grain of both snapshots; allowed: grains in every slab. Hint: pass two "
                         "snapshots of one specimen")
    ux, uz = (np.bincount(which[found], weights=-u[found, d], minlength=len(centres))[keep] / counts[keep]
              for d in (0, 2))
    return centres[keep], ux, uz, int(found.sum())
