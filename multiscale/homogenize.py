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
    (3, 3) ndarray [Pa]

    References
    ----------
    Love, A. E. H. (1927), A Treatise on the Mathematical Theory of Elasticity, 4th ed., Cambridge;
    Weber, J. (1966), Recherches concernant les contraintes intergranulaires dans les milieux
    pulverulents, Bull. Liaison Ponts Chauss. 20, 1-20; Christoffersen, J., Mehrabadi, M. M. and
    Nemat-Nasser, S. (1981), A micromechanical description of granular material behavior,
    J. Appl. Mech. 48, 339-344.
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
    """p = -trace(sigma) / 3 [Pa] (positive in compression)."""
    return -float(np.trace(np.asarray(stress))) / 3.0


def _contact_points(particles, contacts: Contacts) -> np.ndarray:
    """Contact points (M, 3) [m]: on the branch, at r_i / (r_i + r_j) from grain i."""
    ri, rj = particles.radius[contacts.i], particles.radius[contacts.j]
    return particles.x[contacts.i] + contacts.branch * (ri / (ri + rj))[:, None]


def slab_stress(particles, contacts: Contacts, lo: float, hi: float, axis: int = 2) -> np.ndarray:
    """Love-Weber stress [Pa] of the slab ``lo <= x_axis < hi`` spanning the periodic cross-section.

    A contact belongs to the slab when its contact point does (each contact counted in
    exactly one of adjacent slabs); the volume is the slab's, cross-section times ``hi - lo``.
    """
    if not hi > lo:
        raise ValueError(f"slab [{lo!r}, {hi!r}]: hi must exceed lo [m]")
    z = _contact_points(particles, contacts)[:, axis]
    area = float(np.prod([particles.period[d] for d in range(3) if d != axis]))
    return love_weber(contacts, area * (hi - lo), mask=(z >= lo) & (z < hi))


def specimen_stress(particles, contacts: Contacts, platen_layer: float, axis: int = 2) -> np.ndarray:
    """Love-Weber stress [Pa] of the specimen between its platens.

    The platens are the grains within ``platen_layer`` [m] of the lowest and highest grain
    centres (the rule of ``dem_inputs/in.shear``); the contacts counted are those touching a
    grain that is not part of a platen, and the volume is the cross-section times the
    distance between the extreme grain centres.
    """
    z = particles.x[:, axis]
    mobile = (z >= z.min() + platen_layer) & (z <= z.max() - platen_layer)
    area = float(np.prod([particles.period[d] for d in range(3) if d != axis]))
    return love_weber(contacts, area * float(z.max() - z.min()), mask=mobile[contacts.i] | mobile[contacts.j])
