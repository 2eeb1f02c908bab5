"""Particles and Contacts refuse what a cast would silently change (one-line ValueErrors)."""

import numpy as np
import pytest

from multiscale.dem.data import Contacts, Particles


def contact(**kwargs):
    fields = {"i": [0], "j": [1], "force": [[0.0, 0.0, -1.0]], "branch": [[0.0, 0.0, 1e-3]], "periodic": [False]}
    return Contacts(**{**fields, **kwargs})


def _one_line(excinfo, *words):
    msg = str(excinfo.value)
    assert "\n" not in msg, msg
    for w in words:
        assert w in msg, (w, msg)


@pytest.mark.parametrize("field,value,words", [
    ("i", [0.7], ("Contacts.i", "0.7 is not a whole number")),
    ("j", [np.nan], ("Contacts.j", "nan is not a whole number")),
    ("i", [True], ("Contacts.i", "dtype bool")),
    ("i", ["0"], ("Contacts.i", "expected integers")),
    ("i", [-1], ("Contacts.i", "index -1 is negative")),
    ("periodic", [0.5], ("Contacts.periodic", "holds 0.5")),
    ("periodic", [2], ("Contacts.periodic", "holds 2")),
    ("force", [["a", "b", "c"]], ("Contacts.force", "expected numbers")),
    ("branch", [[0.0, 1.0], [1.0]], ("Contacts.branch", "not an array")),
])
def test_contacts_refuse_what_a_cast_would_change(field, value, words):
    with pytest.raises(ValueError) as e:
        contact(**{field: value})
    _one_line(e, *words)


def test_whole_floats_and_flags_as_numbers_are_kept():
    c = contact(i=[1.0], j=[0.0], periodic=[1])
    assert c.i.tolist() == [1] and c.j.tolist() == [0] and c.periodic.tolist() == [True]
    assert contact(i=np.array([0], np.int32)).i.dtype == np.int64


def test_contacts_checked_against_their_particles():
    grains = Particles.from_spheres(np.zeros((2, 3)) + 0.5, [0.1, 0.1], [0, 0, 0], [1, 1, 1])
    contact().check_against(grains)
    with pytest.raises(ValueError) as e:
        contact(j=[2]).check_against(grains)
    _one_line(e, "grain index 2", "2 grains", "same snapshot")


def test_particle_ids_and_flags_are_not_truncated():
    with pytest.raises(ValueError) as e:
        Particles(ids=[1.5], x=[[0.5] * 3], radius=[0.1], v=[[0.0] * 3], omega=[[0.0] * 3], rotation=[[0.0] * 3],
                  box_lo=[0, 0, 0], box_hi=[1, 1, 1], periodic=[True, True, False])
    _one_line(e, "Particles.ids", "1.5")
    with pytest.raises(ValueError) as e:
        Particles.from_spheres([[0.5] * 3], [0.1], [0, 0, 0], [1, 1, 1], periodic=(0.5, 1, 0))
    _one_line(e, "Particles.periodic")


def test_centres_outside_a_periodic_box_are_kept_and_voxelised_as_wrapped():
    """Decision: a centre any number of periods outside a periodic box is the same grain; Particles
    keeps it as given and the voxeliser wraps it (the old voxeliser, one image away only, lost it)."""
    from multiscale import voxel

    far = Particles.from_spheres([[2.25, 0.5, 0.5]], [0.2], [0, 0, 0], [1, 1, 1], (True, True, False))
    near = Particles.from_spheres([[0.25, 0.5, 0.5]], [0.2], [0, 0, 0], [1, 1, 1], (True, True, False))
    assert far.x.tolist() == [[2.25, 0.5, 0.5]]
    image = voxel.voxelize(far, [0, 0, 0], [1, 1, 1], 0.05)
    assert image.any() and np.array_equal(image, voxel.voxelize(near, [0, 0, 0], [1, 1, 1], 0.05))
