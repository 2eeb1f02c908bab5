"""Stress of a granular assembly from its contact forces (Love-Weber homogenisation)."""

from __future__ import annotations

import numpy as np

from multiscale.dem.data import Contacts

__all__ = ["love_weber", "mean_pressure", "slab_stress", "specimen_stress"]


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
        Contacts to include (e.g. those with both grains inside a sub-volume).

    Returns
    -------
    (3, 3) ndarray
        sigma_ij [Pa], tension positive.

    Raises
    ------
    ValueError
        When ``volume`` is not a finite positive number, or ``mask`` has not one flag per contact.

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
    if not (np.isfinite(volume) and volume > 0):
        raise ValueError(f"volume = {volume!r}: must be a finite volume > 0 [m^3]")
    force, branch = contacts.force, contacts.branch
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (contacts.m,):
            raise ValueError(f"mask: shape {mask.shape}, expected ({contacts.m},), one flag per contact")
        force, branch = force[mask], branch[mask]
    return np.einsum("ci,cj->ij", force, branch) / volume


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

    Examples
    --------
    >>> mean_pressure(np.diag([-1e5, -2e5, -3e5]))
    200000.0
    """
    return -float(np.trace(np.asarray(stress))) / 3.0


def _contact_points(particles, contacts: Contacts) -> np.ndarray:
    """Contact points (M, 3) [m]: on the branch, at r_i / (r_i + r_j) from grain i."""
    ri, rj = particles.radius[contacts.i], particles.radius[contacts.j]
    return particles.x[contacts.i] + contacts.branch * (ri / (ri + rj))[:, None]


def slab_stress(particles, contacts: Contacts, lo: float, hi: float, axis: int = 2) -> np.ndarray:
    """Love-Weber stress [Pa] of the slab ``lo <= x_axis < hi`` spanning the periodic cross-section.

    A contact belongs to the slab when its contact point does (each contact counted in
    exactly one of adjacent slabs); the volume is the slab's, cross-section times ``hi - lo``.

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
        When ``hi <= lo``.

    References
    ----------
    Love (1927), Weber (1966), Christoffersen et al. (1981): see :func:`love_weber`.
    """
    if not hi > lo:
        raise ValueError(f"slab [{lo!r}, {hi!r}]: hi must exceed lo [m]")
    z = _contact_points(particles, contacts)[:, axis]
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
        and the highest grain centre (the rule of ``dem_inputs/in.shear``, one d50).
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
        Neither ``platen_layer`` nor ``platens`` given, ``platens`` of the wrong shape, or a
        volume that is not positive.

    References
    ----------
    Love (1927), Weber (1966), Christoffersen et al. (1981): see :func:`love_weber`.
    """
    z = particles.x[:, axis]
    if platens is None:
        if platen_layer is None:
            raise ValueError("specimen_stress: give platen_layer [m] (grains that near the extremes form the "
                             "platens) or platens (a flag per grain)")
        mobile = (z >= z.min() + platen_layer) & (z <= z.max() - platen_layer)
    else:
        mobile = ~np.asarray(platens, dtype=bool)
        if mobile.shape != (particles.n,):
            raise ValueError(f"platens: shape {mobile.shape}, expected ({particles.n},), one flag per grain")
    if height is None:
        height = float(z.max() - z.min())
    area = float(np.prod([particles.period[d] for d in range(3) if d != axis]))
    return love_weber(contacts, area * height, mask=mobile[contacts.i] | mobile[contacts.j])
