"""Love-Weber stress: exact tensors of synthetic contact networks."""

import numpy as np
import pytest

from multiscale.dem.data import Contacts
from multiscale.homogenize import love_weber, mean_pressure


def lattice_contacts(k, a, normal_force, shear_force=0.0):
    """Periodic simple-cubic lattice (k^3 grains, spacing a): every contact compressed by
    ``normal_force``; x-contacts also carry ``shear_force`` along z, z-contacts along x
    (a balanced, symmetric shear)."""
    n = k**3
    i, j, force, branch = [], [], [], []
    idx = np.arange(n).reshape(k, k, k)
    for axis in range(3):
        nb = np.roll(idx, -1, axis=axis)
        l = np.zeros(3)
        l[axis] = a
        f = -normal_force * l / a
        if axis == 0:
            f = f + np.array([0, 0, shear_force])
        if axis == 2:
            f = f + np.array([shear_force, 0, 0])
        i += idx.ravel().tolist()
        j += nb.ravel().tolist()
        force += [f] * n
        branch += [l] * n
    m = len(i)
    return Contacts(i=i, j=j, force=np.array(force), branch=np.array(branch), periodic=np.zeros(m, bool))


def test_compressed_lattice_gives_exact_isotropic_stress():
    k, a, f = 5, 0.01, 20.0
    stress = love_weber(lattice_contacts(k, a, f), (k * a) ** 3)
    assert np.allclose(stress, -f / a**2 * np.eye(3), rtol=1e-12)
    assert mean_pressure(stress) == pytest.approx(f / a**2)


def test_shear_forces_give_the_shear_stress():
    k, a, f, t = 4, 0.01, 20.0, 3.0
    stress = love_weber(lattice_contacts(k, a, f, t), (k * a) ** 3)
    expected = -f / a**2 * np.eye(3)
    expected[0, 2] = expected[2, 0] = t / a**2
    assert np.allclose(stress, expected, rtol=1e-12)
    assert np.linalg.norm(stress - stress.T) <= 1e-12 * np.linalg.norm(stress)


def test_mask_selects_contacts_and_volume_is_checked():
    k, a = 3, 1.0
    contacts = lattice_contacts(k, a, 1.0)
    mask = np.zeros(contacts.m, bool)
    mask[: k**3] = True  # the x-contacts only
    stress = love_weber(contacts, 27.0, mask=mask)
    assert stress[0, 0] == pytest.approx(-1.0) and stress[1, 1] == 0 and stress[2, 2] == 0
    with pytest.raises(ValueError, match="volume"):
        love_weber(contacts, 0.0)
    with pytest.raises(ValueError, match="one flag per contact"):
        love_weber(contacts, 1.0, mask=[True])
