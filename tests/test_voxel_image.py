"""The image entry point's reader: .npy, .raw and TIFF stacks indexed [x, y, z], thresholds, tiling."""

import numpy as np
import pytest

from multiscale.voxel.image import grey_level, read_image, segment, synthetic_rock, tile_cells, write_tiff_stack


@pytest.fixture
def grey():
    # distinct values per axis so a transposed read cannot pass
    x, y, z = np.indices((5, 6, 7))
    return (x + 7 * y + 50 * z).astype(np.uint16)


def test_npy_raw_and_tiff_read_the_same_image(grey, tmp_path):
    np.save(tmp_path / "a.npy", grey)
    grey.tofile(tmp_path / "a.raw")
    write_tiff_stack(tmp_path / "a.tif", (grey % 256).astype(np.uint8))
    assert np.array_equal(read_image(tmp_path / "a.npy"), grey)
    assert np.array_equal(read_image(tmp_path / "a.raw", shape=(5, 6, 7), dtype="uint16"), grey)
    tif = read_image(tmp_path / "a.tif")
    assert tif.shape == (5, 6, 7) and np.array_equal(tif, (grey % 256).astype(np.uint8))


def test_raw_of_the_wrong_size_and_2d_images_are_refused(grey, tmp_path):
    grey.tofile(tmp_path / "a.raw")
    with pytest.raises(ValueError, match=r"420 bytes, but shape \[5, 6, 8\] of uint16 needs 480"):
        read_image(tmp_path / "a.raw", shape=(5, 6, 8), dtype="uint16")
    np.save(tmp_path / "flat.npy", grey[:, :, 0])
    with pytest.raises(ValueError, match=r"a 2-D array of shape \[5, 6\], expected a 3-D image"):
        read_image(tmp_path / "flat.npy")


def test_threshold_sides_and_a_threshold_outside_the_grey_range():
    image = np.array([10, 200] * 4, dtype=np.uint8).reshape(2, 2, 2)
    assert segment(image, 100).sum() == 4 and np.array_equal(segment(image, 100, "below"), ~segment(image, 100))
    with pytest.raises(ValueError, match=r"threshold = 250: makes every voxel pore .*10\.0 \.\. 200\.0"):
        segment(image, 250)


@pytest.mark.parametrize("side", ["above", "below"])
def test_grey_level_agrees_with_segment_and_crosses_zero_at_the_threshold(side):
    grey = np.random.default_rng(2).integers(0, 256, (6, 6, 6)).astype(np.uint8)
    level = grey_level(grey, 100, side)
    assert np.array_equal(level <= 0, segment(grey, 100, side))  # a voxel at the threshold is pore, level > 0
    assert np.all(level[grey == 100] > 0)
    # along a ramp 40, 80, 120, 160 the threshold 100 is passed halfway between the 2nd and 3rd voxel
    ramp = np.array([40, 80, 120, 160], dtype=np.uint8).reshape(1, 1, 4)
    a, b = grey_level(ramp, 100, "above")[0, 0, 1:3]
    assert a / (a - b) == pytest.approx(0.5)


def test_tiling_is_centred_and_limited():
    solid = np.zeros((40, 33, 20), bool)
    grid, cells = tile_cells(solid, 10)
    assert grid == (4, 3, 2) and len(cells) == 24 and cells[0].shape == (10, 10, 10)
    grid, cells = tile_cells(solid, 10, max_cells=7)
    assert np.prod(grid) <= 7 and len(cells) == np.prod(grid)
    with pytest.raises(ValueError, match="cell_voxels = 30: larger than the image"):
        tile_cells(solid, 30)


def test_synthetic_rock_has_the_asked_porosity():
    rock = synthetic_rock((32, 32, 32), porosity=0.3, grain_radius=4, seed=3)
    pores = float((rock == 50).mean())
    assert 0.27 < pores <= 0.3 and set(np.unique(rock)) == {50, 200}


def test_images_that_are_not_finite_real_numbers_are_refused_with_the_count(grey, tmp_path):
    nan = grey.astype(np.float32)
    nan[:2, :3, :4] = np.nan  # 24 voxels
    nan[4, 5, 6] = -np.inf
    np.save(tmp_path / "nan.npy", nan)
    with pytest.raises(ValueError, match=r"nan.npy: 25 of 210 voxels are NaN or infinite"):
        read_image(tmp_path / "nan.npy")
    with pytest.raises(ValueError, match="25 of 210 voxels are NaN or infinite"):  # a NaN would count as pore
        segment(nan, 100)
    np.save(tmp_path / "c.npy", grey.astype(np.complex64))
    with pytest.raises(ValueError, match=r"c.npy: complex values \(complex64\)"):
        read_image(tmp_path / "c.npy")
    (tmp_path / "text.npy").write_text("not numpy")
    with pytest.raises(ValueError, match="text.npy: not a .npy file"):
        read_image(tmp_path / "text.npy")


def test_a_raw_bool_image_must_hold_only_zeros_and_ones(tmp_path):
    (np.arange(27) % 2).astype(np.uint8).tofile(tmp_path / "ok.raw")
    solid = read_image(tmp_path / "ok.raw", shape=(3, 3, 3), dtype="bool")
    assert solid.dtype == np.bool_ and int(solid.sum()) == 13
    np.full(27, 200, np.uint8).tofile(tmp_path / "grey.raw")
    with pytest.raises(ValueError, match="dtype = 'bool' needs bytes 0 and 1, the file holds values up to 200"):
        read_image(tmp_path / "grey.raw", shape=(3, 3, 3), dtype="bool")


@pytest.mark.parametrize("kwargs, fragment", [
    (dict(grain_radius=0.0), "grain_radius = 0.0: must be a finite radius >= 1 voxel"),
    (dict(grain_radius=float("nan")), "grain_radius = nan"),
    (dict(shape=(8, 8)), r"shape = \(8, 8\): must be 3 ints"),
    (dict(seed=-1), "seed = -1: must be an int >= 0"),
])
def test_synthetic_rock_refuses_arguments_that_would_hang(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        synthetic_rock(**(dict(shape=(8, 8, 8), porosity=0.3, grain_radius=2.0) | kwargs))


def test_tiling_refuses_a_cell_size_of_zero():
    with pytest.raises(ValueError, match="cell_voxels = 0: must be an int >= 1"):
        tile_cells(np.zeros((8, 8, 8), bool), 0)
    with pytest.raises(ValueError, match="max_cells = 0: must be an int >= 1"):
        tile_cells(np.zeros((8, 8, 8), bool), 2, max_cells=0)


def test_grey_level_refuses_nan_and_a_misspelt_side():
    grey = np.arange(27.0).reshape(3, 3, 3)
    nan = grey.copy()
    nan[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="1 of 27 voxels are NaN or infinite"):
        grey_level(nan, 10)
    with pytest.raises(ValueError, match="threshold = nan: must be a finite grey value"):
        grey_level(grey, np.nan)
    with pytest.raises(ValueError, match="threshold = nan"):
        segment(grey, np.nan)
    with pytest.raises(ValueError, match="solid = 'abov': must be 'above' or 'below'"):
        grey_level(grey, 10, "abov")
