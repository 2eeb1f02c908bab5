"""Euler-Poincare characteristic: shapes with known chi, and agreement with scikit-image."""

import numpy as np
import pytest
from skimage.measure import euler_number

from multiscale.topology import euler_characteristic, region_euler
from multiscale.topology.euler import euler_lut


def ball(n, r, centre=None):
    c = np.full(3, (n - 1) / 2) if centre is None else np.asarray(centre, float)
    g = np.indices((n, n, n)).astype(float)
    return ((g - c[:, None, None, None]) ** 2).sum(0) <= r * r


def torus(n, major, minor):
    x, y, z = np.indices((n, n, n)).astype(float) - (n - 1) / 2
    return (np.hypot(x, y) - major) ** 2 + z**2 <= minor**2


def tube_cross(n, radius):
    """Three orthogonal tubes along the axes through the centre of an n^3 box."""
    x, y, z = np.indices((n, n, n)).astype(float) - (n - 1) / 2
    return (np.hypot(y, z) <= radius) | (np.hypot(x, z) <= radius) | (np.hypot(x, y) <= radius)


@pytest.mark.parametrize("connectivity", [6, 26])
def test_solid_cube(connectivity):
    assert euler_characteristic(np.ones((7, 5, 6), bool), connectivity) == 1


@pytest.mark.parametrize("connectivity", [6, 26])
def test_two_separate_balls(connectivity):
    image = ball(30, 6, (8, 8, 8)) | ball(30, 6, (21, 21, 21))
    assert euler_characteristic(image, connectivity) == 2


@pytest.mark.parametrize("connectivity", [6, 26])
def test_torus_has_chi_zero(connectivity):
    assert euler_characteristic(torus(40, 12, 5), connectivity) == 0


@pytest.mark.parametrize("connectivity", [6, 26])
def test_cube_with_inner_cavity(connectivity):
    image = np.ones((20, 20, 20), bool)
    image[5:15, 5:15, 5:15] &= ~ball(10, 4.2)
    assert euler_characteristic(image, connectivity) == 2


@pytest.mark.parametrize("connectivity", [6, 26])
def test_cross_of_tubes_through_a_box(connectivity):
    tubes = tube_cross(31, 4.0)
    # the tubes: one contractible piece
    assert euler_characteristic(tubes, connectivity) == 1
    # the box they are drilled through: a handlebody of genus 6 openings - 1 = 5, chi = 1 - 5
    assert euler_characteristic(~tubes, connectivity) == -4


def test_diagonal_neighbours_depend_on_connectivity():
    image = np.zeros((2, 2, 2), bool)
    image[0, 0, 0] = image[1, 1, 1] = True
    assert euler_characteristic(image, 6) == 2
    assert euler_characteristic(image, 26) == 1


def test_empty_and_integer_images():
    assert euler_characteristic(np.zeros((4, 4, 4), bool)) == 0
    assert euler_characteristic(np.ones((3, 3, 3), np.uint8)) == 1


@pytest.mark.parametrize("seed", range(24))
def test_agrees_with_scikit_image(seed):
    rng = np.random.default_rng(seed)
    shape = tuple(rng.integers(2, 18, 3))
    image = rng.random(shape) < rng.uniform(0.15, 0.85)
    for ours, theirs in ((6, 1), (26, 3)):
        assert euler_characteristic(image, ours) == euler_number(image, connectivity=theirs)


def test_bad_inputs():
    with pytest.raises(ValueError, match="connectivity = 8"):
        euler_characteristic(np.ones((2, 2, 2), bool), 8)
    with pytest.raises(ValueError, match="3-D"):
        euler_characteristic(np.ones((2, 2), bool))
    with pytest.raises(ValueError, match="binary"):
        euler_characteristic(np.full((2, 2, 2), 0.5))
    with pytest.raises(ValueError, match="connectivity"):
        euler_lut(4)


def test_region_means():
    images = [np.ones((3, 3, 3), bool), torus(30, 9, 4), ball(20, 5) | ball(20, 3, (2, 2, 2))]
    out = region_euler(images, [True, True, False])
    assert out["band"] == {"euler_cells": [1, 0], "euler_mean": 0.5}
    assert out["host"]["euler_cells"] == [2]
    assert region_euler(images[:1], [True])["host"] == {"euler_cells": [], "euler_mean": None}


def test_region_flags_must_be_bools():
    pore = np.ones((2, 2, 2), bool)
    with pytest.raises(ValueError, match="in_band = 'ab': must be a 1-D sequence of bools"):
        region_euler([pore, pore], "ab")
    with pytest.raises(ValueError, match=r"in_band = \[1, 2\]"):
        region_euler([pore, pore], [1, 2])
    assert region_euler([pore, pore], [1, 0])["band"]["euler_cells"] == [1]
