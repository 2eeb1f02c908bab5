"""Stress of a granular assembly from its contact forces (Love-Weber homogenisation)."""

from __future__ import annotations

import numpy as np

from multiscale._checks import real_number, whole_number
from multiscale.dem.data import Contacts

__all__ = ["love_weber", "mean_pressure", "slab_stress", "specimen_stress"]

#: Volumes [m^3] :func:`love_weber` accepts: far beyond any specimen or sub-volume at either end,
#: but a volume outside it (1e-320, a denormal) is a units slip that would give inf.
VOLUME_RANGE = (1e-30, 1e30)


def _mask(name: str, flags, count: int, what: str) -> np.ndarray:
    """``flags`` checked as a boolean array of ``count`` flags (never an index array reinterpreted)."""
    arr = np.asarray(flags)
    if arr.dtype != np.bool_ and not (arr.size == 0 and arr.ndim == 1):
        raise ValueError(f"{name}: dtype {arr.dtype}, expected bool, one flag per {what}; allowed: a boolean array "
                         f"of length {count}. Hint: for indices idx pass np.isin(np.arange({count}), idx)")
    arr = arr.astype(bool)
    if arr.shape != (count,):
        raise ValueError(f"{name}: shape {arr.shape}, expected ({count},), one flag per {what}")
    return arr


def _axis(axis) -> int:
    return whole_number("axis", axis, "0, 1 or 2 (x, y or z)", "the axis normal to the platens is 2 (z)",
                        lambda a: a in (0, 1, 2))


def _grains(particles, contacts: Contacts) -> None:
    """Refuse an empty specimen and contacts that index grains it does not have."""
    if particles.n == 0:
        raise ValueError("particles: no grains (N = 0); allowed: a snapshot with grains. Hint: read the particle "
                         "dump of a packed specimen")
    contacts.check_against(particles)


def love_weber(contacts: Contacts, volume: float, mask=None) -> np.ndarray:
    """Average Cauchy stress sigma_ij = (1/V) sum_c f_i l_j (tension positive).

    Each contact c contributes the force f on grain i times the branch vector l from i
    to j (minimum image across periodic faces), so a compressed packing has a
    negative trace; the mean pressure is ``-trace / 3``.

    Parameters
    ----------
    contacts : Contacts
        Each contact listed once (the pair i-j, not also j-i).
    volume : float
        Volume [m^3] the contacts belong to (the specimen, or a band or host sub-volume).
    mask : array_like of bool (M,), optional
        Contacts to include (e.g. those with both grains inside a sub-volume). Booleans only: an
        index array or 0/1 numbers are refused, not reinterpreted as flags.

    Returns
    -------
    (3, 3) ndarray
        sigma_ij [Pa], tension positive.

    Raises
    ------
    ValueError
        When ``volume`` is not a real number within :data:`VOLUME_RANGE` [m^3], ``mask`` is not a
        boolean array of one flag per contact, a contact taken carries a force across a zero
        branch vector, or the stress overflows (never returned as inf).

    References
    ----------
    Love, A. E. H. (1927), A Treatise on the Mathematical Theory of Elasticity, 4th ed., Cambridge;
    Weber, J. (1966), Recherches concernant les contraintes intergranulaires dans les milieux
    pulverulents, Bull. Liaison Ponts Chauss. 20, 1-20; Christoffersen, J., Mehrabadi, M. M. and
    Nemat-Nasser, S. (1981), A micromechanical description of granular material behavior,
    J. Appl. Mech. 48, 339-344.

    Examples
    --------
    Two grains of radius 1 mm pressed together along z by 2 N, in a volume of 1 cm^3:

    >>> from multiscale.dem.data import Contacts
    >>> c = Contacts(i=[0], j=[1], force=[[0.0, 0.0, -2.0]], branch=[[0.0, 0.0, 2e-3]],
    ...              periodic=[False])
    >>> sigma = love_weber(c, volume=1e-6)
    >>> round(float(sigma[2, 2]), 6), round(mean_pressure(sigma), 6)
    (-4000.0, 1333.333333)
    """
    lo, hi = VOLUME_RANGE
    volume = real_number("volume", volume, f"a finite volume in [{lo:g}, {hi:g}] m^3",
                         "give the volume in m^3 (1 cm^3 is 1e-6)", lambda v: lo <= v <= hi)
    force, branch = contacts.force, contacts.branch
    if mask is not None:
        mask = _mask("mask", mask, contacts.m, "contact")
        force, branch = force[mask], branch[mask]
    # a force between coincident centres would add nothing, unsaid: two grains cannot share a centre
    lost = np.flatnonzero(~branch.any(axis=1) & force.any(axis=1))
    if lost.size:
        raise ValueError(f"contacts: {lost.size} contact(s) carry a force across a zero branch vector (the first, "
                         f"{lost[0]} of those taken, {force[lost[0]].tolist()} N); allowed: a branch from centre i to "
                         "centre j of nonzero length. Hint: the branch is the vector between the two centres (the "
                         "periodic image's, across a periodic face)")
    with np.errstate(over="ignore", invalid="ignore"):
        sigma = np.einsum("ci,cj->ij", force, branch) / volume
    if not np.all(np.isfinite(sigma)):
        raise ValueError(f"volume = {volume!r}: the stress overflows float64 (forces up to "
                         f"{np.abs(force).max():.3g} N); allowed: a finite stress. Hint: check the units of "
                         "the forces, branch vectors and volume")
    return sigma


def mean_pressure(stress: np.ndarray) -> float:
    """p = -trace(sigma) / 3 [Pa] (positive in compression).

    Parameters
    ----------
    stress : array_like (3, 3)
        Cauchy stress sigma_ij [Pa], tension positive.

    Returns
    -------
    float
        Mean pressure p [Pa], positive in compression.

    Raises
    ------
    ValueError
        ``stress`` not a (3, 3) array of finite real numbers.

    Examples
    --------
    >>> mean_pressure(np.diag([-1e5, -2e5, -3e5]))
    200000.0
    """
    try:
        arr = np.asarray(stress)
    except (TypeError, ValueError):  # ragged nested lists
        arr = np.asarray(None)
    if arr.shape != (3, 3) or arr.dtype.kind not in "iuf":
        raise ValueError(f"stress: shape {arr.shape}, dtype {arr.dtype}; allowed: a (3, 3) array of real numbers "
                         "[Pa]. Hint: pass the tensor love_weber returns")
    if not np.all(np.isfinite(arr)):
        raise ValueError("stress: holds NaN or infinite values; allowed: finite [Pa]. Hint: compute it again "
                         "from finite contact forces (love_weber refuses to return them)")
    return -float(np.trace(arr)) / 3.0


def _contact_points(particles, contacts: Contacts) -> np.ndarray:
    """Contact points (M, 3) [m]: on the branch, at r_i / (r_i + r_j) from grain i."""
    ri, rj = particles.radius[contacts.i], particles.radius[contacts.j]
    return particles.x[contacts.i] + contacts.branch * (ri / (ri + rj))[:, None]


def slab_stress(particles, contacts: Contacts, lo: float, hi: float, axis: int = 2) -> np.ndarray:
    """Love-Weber stress [Pa] of the slab ``lo <= x_axis < hi`` spanning the periodic cross-section.

    A contact belongs to the slab when its contact point does (each contact counted in
    exactly one of adjacent slabs); the volume is the slab's, cross-section times ``hi - lo``.
    Along a periodic ``axis`` the contact points are taken back into the box first, so that slabs
    tiling the box count every contact once (a contact across the periodic face included).

    Parameters
    ----------
    particles : Particles
        The grains (centres and radii [m]), with the box's period [m] across ``axis``.
    contacts : Contacts
        Each contact listed once.
    lo, hi : float
        Bounds of the slab along ``axis`` [m].
    axis : int
        The axis normal to the slab (2: z).

    Returns
    -------
    (3, 3) ndarray
        sigma_ij [Pa] of the slab, tension positive (see :func:`love_weber`).

    Raises
    ------
    ValueError
        When ``lo`` or ``hi`` is not a finite number or ``hi <= lo``, the slab reaches past the box
        along a periodic ``axis``, ``axis`` is not 0, 1 or 2,
        there are no grains, or a contact indexes a grain ``particles`` does not have.

    References
    ----------
    Love (1927), Weber (1966), Christoffersen et al. (1981): see :func:`love_weber`.
    """
    for name, value in (("lo", lo), ("hi", hi)):
        real_number(name, value, "a finite position [m]", "give the slab bounds along axis in m")
    if not hi > lo:
        raise ValueError(f"slab [{lo!r}, {hi!r}]: hi must exceed lo [m]")
    axis = _axis(axis)
    _grains(particles, contacts)
    z = _contact_points(particles, contacts)[:, axis]
    if particles.periodic[axis]:  # a point past the periodic face is its image in the box
        start, period = particles.box_lo[axis], particles.period[axis]
        if lo < start or hi > start + period:
            raise ValueError(f"slab [{lo!r}, {hi!r}] reaches past the periodic box [{start!r}, {start + period!r}] "
                             f"along axis {axis}. Hint: slabs within the box (its contacts are counted once)")
        z = start + np.mod(z - start, period)
        z[z >= start + period] = start  # np.mod of a tiny negative offset can round up to the period
    area = float(np.prod([particles.period[d] for d in range(3) if d != axis]))
    return love_weber(contacts, area * (hi - lo), mask=(z >= lo) & (z < hi))


def specimen_stress(particles, contacts: Contacts, platen_layer: float | None = None, axis: int = 2, *,
                    platens=None, height: float | None = None) -> np.ndarray:
    """Love-Weber stress [Pa] of the specimen between its platens: the one rule for every source.

    The contacts counted are those touching a grain that is not part of a platen, and the
    volume is the cross-section of the periodic box times the distance between the platens.
    The DEM stage knows its platens (the grains the deck glued to them, and the platen
    positions it logged); a user's dump is read with the deck's rule instead.

    Parameters
    ----------
    particles : Particles
        The grains, with the box's period [m] across ``axis``.
    contacts : Contacts
        Each contact listed once.
    platen_layer : float, optional
        Without ``platens``: the platens are the grains within this distance [m] of the lowest
        and the highest grain centre (the rule of ``dem_inputs/in.shear``, one d50); at least 0 and
        less than half the spread of the grain centres along ``axis``.
    axis : int
        The axis normal to the platens (2: z).
    platens : array_like of bool (N,), optional
        The grains glued to the platens, by grain (e.g. from the packed file the deck read).
    height : float, optional
        Distance between the platens [m]; default: between the extreme grain centres.

    Returns
    -------
    (3, 3) ndarray
        sigma_ij [Pa], tension positive (see :func:`love_weber`).

    Raises
    ------
    ValueError
        Neither ``platen_layer`` nor ``platens`` given, ``platen_layer`` out of its range,
        ``platens`` not a boolean array of one flag per grain, no mobile grain, a ``height`` that is
        not a finite number > 0, ``axis`` not 0, 1 or 2, no grains, or a contact index ``>= N``.

    References
    ----------
    Love (1927), Weber (1966), Christoffersen et al. (1981): see :func:`love_weber`.
    """
    axis = _axis(axis)
    _grains(particles, contacts)
    z = particles.x[:, axis]
    span = float(z.max() - z.min())
    if height is None and not span > 0:  # before the platen layer, whose range [0, span / 2) is then empty
        raise ValueError(f"height = None: the grain centres all lie at {float(z[0]):.6g} m along axis {axis}, "
                         "so the distance between the platens is 0; allowed: a specimen with height. Hint: "
                         "give height [m]")
    mobile = _mobile(particles, z, span, platen_layer, platens)
    if height is None:
        height = span
    height = real_number("height", height, "a finite distance > 0 [m]", "the distance between the platens in m",
                         lambda h: h > 0)
    area = float(np.prod([particles.period[d] for d in range(3) if d != axis]))
    return love_weber(contacts, area * height, mask=mobile[contacts.i] | mobile[contacts.j])


def _mobile(particles, z: np.ndarray, span: float, platen_layer, platens) -> np.ndarray:
    """The grains (N,) bool not part of a platen: by the flags ``platens``, else by ``platen_layer`` [m]."""
    if platens is None:
        if platen_layer is None:
            raise ValueError("specimen_stress: give platen_layer [m] (grains that near the extremes form the "
                             "platens) or platens (a flag per grain)")
        layer = real_number("platen_layer", platen_layer,
                            f"a distance [m] in [0, {span / 2:.4g}) (half the {span:.4g} m spread of the grain "
                            "centres)", "the deck's rule is one d50", lambda t: 0 <= t < span / 2)
        mobile = (z >= z.min() + layer) & (z <= z.max() - layer)
    else:
        mobile = ~_mask("platens", platens, particles.n, "grain")
    if not mobile.any():
        name = "platens" if platens is not None else f"platen_layer = {platen_layer!r}"
        raise ValueError(f"{name}: all {particles.n} grains are platen grains, none lies between the platens; "
                         "allowed: at least one mobile grain. Hint: flag only the grains glued to the platens")
    return mobile
