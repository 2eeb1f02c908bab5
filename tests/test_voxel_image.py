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
    with pytest.raises(ValueError, match="a 2-D array, expected a 3-D image"):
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
    assert np.array_equal(level <= 0, segment(grey, 100, side) | (grey == 100))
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
