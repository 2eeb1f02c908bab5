"""Stress of a granular assembly from its contact forces (Love-Weber homogenisation)."""

from __future__ import annotations

import numpy as np

from multiscale.dem.data import Contacts

__all__ = ["love_weber", "mean_pressure"]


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
