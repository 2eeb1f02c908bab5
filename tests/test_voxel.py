"""Voxelisation: sphere volume, periodic images, porosity of a packing."""

import re

import numpy as np
import pytest

from multiscale import voxel
from multiscale.dem.data import Particles


def random_packing(n, radius_range, box, seed, periodic=(True, True, True)):
    """Non-overlapping spheres by random sequential addition (minimum image on periodic axes)."""
    rng = np.random.default_rng(seed)
    box = np.asarray(box, float)
    centres, radii = [], []
    while len(centres) < n:
        r = rng.uniform(*radius_range)
        c = rng.uniform(0, box)
        if not all(periodic):
            c = np.where(periodic, c, np.clip(c, r, box - r))
        if centres:
            d = np.asarray(centres) - c
            d -= np.where(periodic, np.rint(d / box) * box, 0.0)
            if np.any(np.linalg.norm(d, axis=1) < np.asarray(radii) + r):
                continue
        centres.append(c)
        radii.append(r)
    return Particles.from_spheres(centres, radii, [0, 0, 0], box, periodic)


def test_sphere_volume_at_radius_20():
    grains = Particles.from_spheres([[31.3, 32.1, 30.7]], [20.0], [0, 0, 0], [64, 64, 64], (False,) * 3)
    image = voxel.voxelize(grains, [0, 0, 0], [64, 64, 64], 1.0)
    assert image.shape == (64, 64, 64) and image.dtype == np.bool_
    # 33,495 voxels, -4.6e-4 (the lattice points in the ball); painting within r + h/4 would be +3.8 %
    assert image.sum() == pytest.approx(4 / 3 * np.pi * 20**3, rel=2e-3)


def test_voxel_is_solid_when_its_centre_is_inside():
    grains = Particles.from_spheres([[2.0, 2.0, 2.0]], [0.5], [0, 0, 0], [4, 4, 4], (False,) * 3)
    image = voxel.voxelize(grains, [0, 0, 0], [4, 4, 4], 1.0)
    # centres at 0.5, 1.5, ...: (1.5,1.5,1.5) is 0.866 away, outside; a 0.9 radius reaches all 8
    assert image.sum() == 0
    grains = Particles.from_spheres([[2.0, 2.0, 2.0]], [0.9], [0, 0, 0], [4, 4, 4], (False,) * 3)
    assert voxel.voxelize(grains, [0, 0, 0], [4, 4, 4], 1.0)[1:3, 1:3, 1:3].all()


def test_sphere_straddling_a_periodic_face_is_whole():
    inside = Particles.from_spheres([[20.0, 20.0, 20.0]], [8.0], [0, 0, 0], [40, 40, 40], (True, True, False))
    across = Particles.from_spheres([[2.0, 39.0, 20.0]], [8.0], [0, 0, 0], [40, 40, 40], (True, True, False))
    whole = voxel.voxelize(inside, [0, 0, 0], [40, 40, 40], 1.0).sum()
    assert voxel.voxelize(across, [0, 0, 0], [40, 40, 40], 1.0).sum() == whole
    # a non-periodic axis does not wrap: the same grain against the z face is cut
    cut = Particles.from_spheres([[20.0, 20.0, 2.0]], [8.0], [0, 0, 0], [40, 40, 40], (True, True, False))
    assert voxel.voxelize(cut, [0, 0, 0], [40, 40, 40], 1.0).sum() < whole


def test_cell_beyond_a_periodic_face_sees_the_images():
    grains = Particles.from_spheres([[1.0, 10.0, 10.0]], [3.0], [0, 0, 0], [20, 20, 20], (True, True, True))
    # a cell [-5, 5) in x straddles the face: it sees the grain and its image in one piece
    image = voxel.voxelize(grains, [-5, 5, 5], [5, 15, 15], 0.5)
    direct = voxel.voxelize(Particles.from_spheres([[1.0, 10.0, 10.0]], [3.0], [-5, 0, 0], [25, 20, 20],
                                                   (False,) * 3), [-5, 5, 5], [5, 15, 15], 0.5)
    assert np.array_equal(image, direct) and image.sum() > 0


def test_wall_distance_is_the_signed_distance_and_agrees_with_the_image():
    # two grains, one across the periodic x face; distances checked against the formula
    centres, radii = np.array([[0.5, 5.0, 5.0], [6.0, 4.0, 6.2]]), np.array([2.2, 1.7])
    grains = Particles.from_spheres(centres, radii, [0, 0, 0], [10, 10, 10], (True, True, True))
    image = voxel.voxelize(grains, [0, 0, 0], [10, 10, 10], 0.25)
    level = voxel.wall_distance(grains, [0, 0, 0], [10, 10, 10], 0.25)
    assert level.shape == image.shape and np.array_equal(level <= 0, image) and not (level[~image] < 0).any()
    x = (np.indices(image.shape).transpose(1, 2, 3, 0) + 0.5) * 0.25
    exact = np.full(image.shape, np.inf)
    for c, r in zip(centres, radii):
        for shift in (-10, 0, 10):
            exact = np.minimum(exact, np.linalg.norm(x - (c + [shift, 0, 0]), axis=-1) - r)
    near = exact < 0.5  # within two voxel edges the exact distance; farther pore voxels hold that reach
    assert np.allclose(level[near], exact[near], atol=1e-12)
    assert np.all(level[~near] == 0.5)
    # the image it is given must be these grains' (one voxel flipped either way is refused)
    assert np.array_equal(voxel.wall_distance(grains, [0, 0, 0], [10, 10, 10], 0.25, image), level)
    for flip in (np.argwhere(image)[0], np.argwhere(~image)[0]):
        other = image.copy()
        other[tuple(flip)] ^= True
        with pytest.raises(ValueError, match=r"solid: 1 of 64000 voxels disagree with the grains"):
            voxel.wall_distance(grains, [0, 0, 0], [10, 10, 10], 0.25, other)


def test_packing_porosity_matches_grain_volume_at_12_voxels_per_d50():
    d50 = 1.0
    grains = random_packing(300, (0.4 * d50, 0.6 * d50), [8.0, 8.0, 8.0], seed=3)
    image = voxel.voxelize(grains, [0, 0, 0], [8, 8, 8], d50 / 12)
    exact = 1 - grains.solid_volume() / 8.0**3
    # measured -1.0e-4 (0.71997 for 0.72004); painting within r + h/4 (6 voxels) would be about -5 %
    assert voxel.porosity(image) == pytest.approx(exact, rel=1e-3)


def test_grid_adjusts_to_cover_the_box():
    shape, h = voxel.grid_shape([0, 0, 0], [1.0, 2.0, 0.96], 0.1)
    assert shape == (10, 20, 10) and np.allclose(h * shape, [1.0, 2.0, 0.96])


@pytest.mark.parametrize("lo,hi,h,fragment", [
    ([0, 0, 0], [1, 1, 1], 0.0, "voxel_size = 0.0"),
    ([0, 0, 0], [1, 1, 1], float("nan"), "voxel_size = nan"),
    ([0, 0, 0], [1, 0, 1], 0.1, "every hi must exceed lo"),
    ([0, 0, 0], [1, 1, 1], 1e-5, "above the"),
    # a voxel far coarser than the box became one voxel of the box's edge, unsaid (1e3 m for 1 mm)
    ([0, 0, 0], [1e-3, 1e-3, 1e-3], 1e3, "voxel_size = 1000.0: above twice the box's shortest edge 0.001 m"),
    ([0, 0, 0], [1.0, 1.0, 0.4], 0.9, "above twice the box's shortest edge 0.4 m"),
])
def test_bad_grids_are_refused(lo, hi, h, fragment):
    with pytest.raises(ValueError, match=fragment.replace("(", r"\(")):
        voxel.grid_shape(lo, hi, h)


def test_no_grains_gives_all_pore_and_porosity_checks():
    empty = Particles.from_spheres(np.zeros((0, 3)), np.zeros(0), [0, 0, 0], [1, 1, 1])
    assert not voxel.voxelize(empty, [0, 0, 0], [1, 1, 1], 0.25).any()
    with pytest.raises(ValueError, match="porosity: the image is empty"):
        voxel.porosity(np.zeros((0, 0, 0), bool))


def test_voxelize_does_not_depend_on_the_thread_count():
    # paint_spheres splits the spheres over threads, which may write True to the same voxel: with
    # overlapping spheres and their periodic images, one thread and two must paint the same voxels
    # (the MPI suite runs one numba thread a rank, so only here do two run)
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs two numba threads")
    rng = np.random.default_rng(4)
    grains = Particles.from_spheres(rng.uniform(0, 4, (200, 3)), rng.uniform(0.3, 0.6, 200), [0, 0, 0], [4.0] * 3,
                                    (True,) * 3)
    images = []
    saved = numba.get_num_threads()  # restored as it was, not raised to the pool's size
    for threads in (1, 2):
        numba.set_num_threads(threads)
        try:
            images.append(voxel.voxelize(grains, [0, 0, 0], [4, 4, 4], 0.05))
        finally:
            numba.set_num_threads(saved)
    assert 0.5 < images[0].mean() < 0.95  # overlapping, far from all solid
    assert np.array_equal(images[0], images[1])


@pytest.mark.parametrize("lo,hi,h,fragment", [
    ([float("nan")] * 3, [1, 1, 1], 0.1, "hold NaN or infinite values"),
    ([0, 0, 0], [1, 1, 1], "a", "voxel_size = 'a': must be a finite length"),
    ([0, 0, 0], [1, 1, 1], None, "voxel_size = None"),
    ([0, 0, 0], [1, 1, 1], np.array([0.1, 0.1, 0.1]), "voxel_size = array([0.1, 0.1, 0.1]): must be a finite length"),
    ([0, 0], [1, 1, 1], 0.1, "lo = [0, 0]: need 3 real coordinates"),
])
def test_bad_grid_arguments_are_one_line_errors(lo, hi, h, fragment):
    with pytest.raises(ValueError, match=re.escape(fragment)) as info:
        voxel.grid_shape(lo, hi, h)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("image, fragment", [
    (np.full((2, 2, 2), 0.3), r"values in \[0.3, 0.3\]"),
    (np.full((2, 2, 2), np.nan), "with NaN"),
    ("abc", "elements of <U3"),
])
def test_porosity_needs_a_binary_image(image, fragment):
    with pytest.raises(ValueError, match="solid: must be binary .*" + fragment):
        voxel.porosity(image)
    assert voxel.porosity(np.array([0.0, 1.0, 1.0, 1.0])) == 0.25


def test_a_box_over_too_many_periods_is_refused():
    grains = Particles.from_spheres([[0.5, 0.5, 0.5]], [0.3], [0] * 3, [1] * 3, (True, True, True))
    with pytest.raises(ValueError, match="periodic images of the specimen .* allowed: at most 9261"):
        voxel.voxelize(grains, [0] * 3, [100] * 3, 1.0)
