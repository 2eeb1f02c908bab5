"""The image entry point's reader: .npy, .raw and TIFF stacks indexed [x, y, z], thresholds, tiling."""

import numpy as np
import pytest
import tifffile

from multiscale.voxel.image import file_voxel_size, grey_level, read_image, segment, synthetic_rock, tile_cells, write_tiff_stack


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
    # grains (radii 0.8-1.2 x grain_radius) are added until the porosity reaches the target: it undershoots
    # by at most the largest grain's volume, 463 voxels (0.014)
    assert 0.3 - 4 / 3 * np.pi * (1.2 * 4) ** 3 / 32**3 < pores <= 0.3 and set(np.unique(rock)) == {50, 200}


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
    # a threshold outside the grey range: segment refused it, grey_level gave all-pore levels
    for call in (segment, grey_level):
        with pytest.raises(ValueError, match=r"source.threshold = 300(\.0)?: makes every voxel pore \(grey values span "
                                             r"0.0 .. 26.0\)"):
            call(grey, 300)


def _zyx(image):
    """The [x, y, z] image as the pages of a TIFF stack: [z, row = y, column = x]."""
    return np.ascontiguousarray(image.transpose(2, 1, 0))


_LAYOUTS = {"plain": {}, "bigtiff": {"bigtiff": True}, "imagej": {"imagej": True, "metadata": {"axes": "ZYX"}},
            "deflate": {"compression": "zlib"}, "tiled": {"tile": (16, 16)}, "ome-axes": {"metadata": {"axes": "ZYX"}}}


@pytest.mark.parametrize("layout, dtype", [(layout, dtype) for layout in _LAYOUTS
                                           for dtype in ("uint8", "uint16", "float32", "float64")
                                           if not (layout == "imagej" and dtype == "float64")])  # ImageJ: 32 bits
def test_tiff_stacks_as_fiji_and_tifffile_write_them_read_the_same_image(grey, tmp_path, layout, dtype):
    options = _LAYOUTS[layout]
    image = (grey % 256).astype(dtype) if dtype == "uint8" else grey.astype(dtype)
    tifffile.imwrite(tmp_path / "a.tif", _zyx(image), **options)
    read = read_image(tmp_path / "a.tif")
    assert read.dtype == image.dtype and read.flags.c_contiguous and np.array_equal(read, image)


def test_an_imagej_stack_with_one_page_header_reads_every_slice(grey, tmp_path):
    # Fiji writes stacks over 4 GB with a single page header, "images=N" in its description and all
    # slices' data one after the other: a reader of page headers saw one slice (a 2-D image)
    pages = _zyx(grey)
    description = f"ImageJ=1.54f\nimages={len(pages)}\nslices={len(pages)}\nloop=false\n"
    tifffile.imwrite(tmp_path / "big.tif", pages[0], description=description, metadata=None)
    with open(tmp_path / "big.tif", "ab") as f:
        f.write(pages[1:].tobytes())
    assert np.array_equal(read_image(tmp_path / "big.tif"), grey)


def test_a_folder_of_slices_is_stacked_in_the_natural_order_of_their_names(grey, tmp_path):
    folder = tmp_path / "slices"
    folder.mkdir()
    for k in reversed(range(grey.shape[2])):  # unpadded numbers: s10 after s9, not after s1
        tifffile.imwrite(folder / f"s{k + 5}.tif", grey[:, :, k].T)
    (folder / "notes.txt").write_text("not a slice")
    (folder / "._s5.tif").write_bytes(b"macOS resource fork")
    assert np.array_equal(read_image(folder), grey)
    tifffile.imwrite(folder / "s99.tif", grey[:, :4, 0].T)
    with pytest.raises(ValueError, match=r"s99.tif: a slice of \[4, 5\] uint16, but s5.tif is of \[6, 5\] uint16"):
        read_image(folder)
    tifffile.imwrite(folder / "s99.tif", _zyx(grey))
    with pytest.raises(ValueError, match="s99.tif: 7 pages; a folder of slices needs one 2-D page per file"):
        read_image(folder)
    empty = tmp_path / "empty.tif"
    empty.mkdir()
    with pytest.raises(ValueError, match="is a directory with no .tif or .tiff slices in it"):
        read_image(empty)


def test_colour_single_page_hyperstack_and_broken_tiffs_are_refused_in_one_line(grey, tmp_path):
    tifffile.imwrite(tmp_path / "rgb.tif", np.zeros((3, 4, 5, 3), np.uint8), photometric="rgb")
    tifffile.imwrite(tmp_path / "one.tif", grey[:, :, 0].T)
    tifffile.imwrite(tmp_path / "tz.tif", np.zeros((2, 3, 4, 5), np.uint8), imagej=True, metadata={"axes": "TZYX"})
    for axes in ("CYX", "TYX"):  # three channels or time points of one slice are no stack of slices
        tifffile.imwrite(tmp_path / f"{axes}.tif", np.zeros((3, 4, 5), np.uint8), imagej=True, metadata={"axes": axes})
    (tmp_path / "junk.tif").write_bytes(b"II*\x00" + b"\xff" * 40)
    expected = {"rgb": r"colour pages \(3 samples per voxel",
                "one": r"one page \(a 2-D image of 6 rows and 5 columns\)",
                "tz": r"a 4-D image \(axes TZYX, shape \[2, 3, 4, 5\]\)", "junk": "not a readable TIFF image",
                "CYX": r"a 3-D image \(axes CYX", "TYX": r"a 3-D image \(axes TYX"}
    for name, fragment in expected.items():
        with pytest.raises(ValueError, match=fragment) as info:
            read_image(tmp_path / f"{name}.tif")
        assert "\n" not in str(info.value) and "Hint: " in str(info.value)


def test_a_big_endian_raw_file_reads_with_byte_order_big(grey, tmp_path):
    grey.astype(">u2").tofile(tmp_path / "be.raw")
    image = read_image(tmp_path / "be.raw", shape=(5, 6, 7), dtype="uint16", byte_order="big")
    assert np.array_equal(image, grey) and image.dtype == np.dtype("uint16")  # native order again
    assert not np.array_equal(read_image(tmp_path / "be.raw", shape=(5, 6, 7), dtype="uint16"), grey)
    with pytest.raises(ValueError, match="byte_order = 'motorola': must be 'little' or 'big'"):
        read_image(tmp_path / "be.raw", shape=(5, 6, 7), dtype="uint16", byte_order="motorola")


def test_a_tiff_cut_short_and_a_dangling_slice_are_refused_not_read_with_a_plane_less(grey, tmp_path):
    tifffile.imwrite(tmp_path / "a.tif", _zyx(grey))
    with tifffile.TiffFile(tmp_path / "a.tif") as tif:
        last = tif.pages[-1].offset  # the last page's header: a copy that stopped there holds 6 of 7 pages
    (tmp_path / "cut.tif").write_bytes((tmp_path / "a.tif").read_bytes()[:last])
    with pytest.raises(ValueError, match=r"cut.tif: not a readable TIFF image \(.*invalid page offset"):
        read_image(tmp_path / "cut.tif")
    folder = tmp_path / "slices"
    folder.mkdir()
    for k in range(grey.shape[2]):
        tifffile.imwrite(folder / f"z{k}.tif", grey[:, :, k].T)
    (folder / "z3.tif").unlink()
    (folder / "z3.tif").symlink_to(tmp_path / "gone.tif")
    with pytest.raises(ValueError, match=r"z3.tif: not a readable TIFF image"):
        read_image(folder)
    tifffile.imwrite(folder / "z3.tif", np.full(grey[:, :, 3].T.shape, np.nan, np.float32))
    with pytest.raises(ValueError, match=r"z3.tif: 30 of 30 voxels are NaN"):  # the slice, not only the folder
        read_image(folder)


@pytest.mark.parametrize("unit, scale", [("um", 1e-6), ("\\u00B5m", 1e-6), ("micron", 1e-6), ("mm", 1e-3), ("nm", 1e-9)])
def test_the_voxel_size_an_imagej_stack_states_is_read_in_metres(grey, tmp_path, unit, scale):
    # Fiji stores pixels per unit in the resolution tags, the slice spacing and the unit in its
    # description, and escapes the micro sign as \u00B5
    tifffile.imwrite(tmp_path / "a.tif", _zyx(grey), imagej=True, resolution=(1 / 4.2, 1 / 3.5),
                     metadata={"axes": "ZYX", "spacing": 5.0, "unit": unit})
    assert file_voxel_size(tmp_path / "a.tif") == pytest.approx((4.2 * scale, 3.5 * scale, 5.0 * scale), rel=1e-6)
    assert np.array_equal(read_image(tmp_path / "a.tif"), grey)  # calibration does not change the read


def test_imagej_calibration_is_read_as_imagej_reads_it(grey, tmp_path):
    def edges(name, resolution=(1 / 4.2, 1 / 4.2), **options):
        tifffile.imwrite(tmp_path / name, _zyx(grey), imagej=True, resolution=resolution,
                         **{"metadata": {"axes": "ZYX"} | options.pop("metadata", {})}, **options)
        return file_voxel_size(tmp_path / name)

    # an axis in a unit of its own (yunit, zunit: ImageJ writes them where they differ from unit)
    assert edges("z.tif", metadata={"unit": "um", "zunit": "mm", "spacing": 0.005}) == pytest.approx(
        (4.2e-6, 4.2e-6, 5e-6), rel=1e-6)
    # ImageJ leaves spacing=1 out; a negative spacing is read as positive
    assert edges("one.tif", resolution=(2, 2), metadata={"unit": "um"}) == pytest.approx((5e-7, 5e-7, 1e-6))
    assert edges("neg.tif", metadata={"unit": "um", "spacing": -5.0}) == pytest.approx((4.2e-6, 4.2e-6, 5e-6),
                                                                                        rel=1e-6)
    # ImageJ's one use of the TIFF's resolution unit: pixels per centimetre with unit=um
    assert edges("cm.tif", resolutionunit=3, metadata={"unit": "um", "spacing": 5.0}) == pytest.approx(
        (4.2e-2, 4.2e-2, 5e-6), rel=1e-6)
    # escaped Greek mu and angstrom, any case
    assert edges("mu.tif", metadata={"unit": "\\u03BCm", "spacing": 5.0}) == pytest.approx((4.2e-6, 4.2e-6, 5e-6),
                                                                                          rel=1e-6)
    assert edges("a.tif", metadata={"unit": "\\u00C5", "spacing": 5.0}) == pytest.approx((4.2e-10, 4.2e-10, 5e-10),
                                                                                         rel=1e-6)
    assert edges("px.tif", metadata={"unit": "um", "zunit": "pixel"}) == pytest.approx((4.2e-6, 4.2e-6, None),
                                                                                       rel=1e-6)


def test_ome_sizes_with_their_units_plain_tiffs_and_other_formats(grey, tmp_path):
    tifffile.imwrite(tmp_path / "a.ome.tif", _zyx(grey), metadata={
        "axes": "ZYX", "PhysicalSizeX": 4.2, "PhysicalSizeXUnit": "nm", "PhysicalSizeY": 4.2, "PhysicalSizeZ": 5.0})
    # X in the unit it names; Y and Z in OME's default, micrometres
    assert file_voxel_size(tmp_path / "a.ome.tif") == pytest.approx((4.2e-9, 4.2e-6, 5e-6), rel=1e-9)
    tifffile.imwrite(tmp_path / "plain.tif", _zyx(grey), resolution=(72, 72))  # dots per inch describe print
    tifffile.imwrite(tmp_path / "pixels.tif", _zyx(grey), imagej=True, resolution=(1, 1),
                     metadata={"axes": "ZYX", "unit": "pixel"})  # ImageJ's uncalibrated image
    np.save(tmp_path / "a.npy", grey)
    grey.tofile(tmp_path / "a.raw")
    for name in ("plain.tif", "pixels.tif", "a.npy", "a.raw"):
        assert file_voxel_size(tmp_path / name) is None, name
    (tmp_path / "broken.tif").write_bytes(b"II*\x00 not a tiff")
    assert file_voxel_size(tmp_path / "broken.tif") is None  # read_image names what is wrong with it
    # OME-XML that does not parse: the pixels are read (tifffile falls back to plain pages), no calibration
    data = (tmp_path / "a.ome.tif").read_bytes().replace(b"<Pixels", b"<Pixe&s", 1)
    (tmp_path / "bad.ome.tif").write_bytes(data)
    assert file_voxel_size(tmp_path / "bad.ome.tif") is None
    assert np.array_equal(read_image(tmp_path / "bad.ome.tif"), grey)


def test_a_folder_of_slices_states_its_pixel_size_but_no_depth(grey, tmp_path):
    for k in range(grey.shape[2]):
        tifffile.imwrite(tmp_path / f"s{k}.tif", grey[:, :, k].T, imagej=True, resolution=(0.5, 0.5),
                         metadata={"unit": "um"})
    assert file_voxel_size(tmp_path) == pytest.approx((2e-6, 2e-6, None))
    assert file_voxel_size(tmp_path / "s0.tif") == pytest.approx((2e-6, 2e-6, None))


def test_write_tiff_stack_states_the_voxel_size_it_is_given(grey, tmp_path):
    image = (grey % 256).astype(np.uint8)
    write_tiff_stack(tmp_path / "a.tif", image, voxel_size=2.5e-6)
    assert np.array_equal(read_image(tmp_path / "a.tif"), image)
    assert file_voxel_size(tmp_path / "a.tif") == pytest.approx((2.5e-6,) * 3, rel=1e-7)  # a rational's digits
    write_tiff_stack(tmp_path / "b.tif", image)
    assert file_voxel_size(tmp_path / "b.tif") is None
    with pytest.raises(ValueError, match=r"voxel_size = -1.0: allowed: a finite voxel edge > 0 \[m\]. Hint: e.g. 5e-6"):
        write_tiff_stack(tmp_path / "c.tif", image, voxel_size=-1.0)
    with pytest.raises(ValueError, match="voxel_size = '1e-5': allowed: a finite voxel edge > 0"):  # was a TypeError
        write_tiff_stack(tmp_path / "c.tif", image, voxel_size="1e-5")


def test_the_shipped_rock_image_states_the_voxel_size_of_its_scene():
    from conftest import ROOT
    from multiscale import scene

    sc = scene.load(ROOT / "scenes" / "rock_image.toml")
    assert file_voxel_size(sc.resolve(sc.source.path)) == pytest.approx((sc.source.voxel_size,) * 3, rel=1e-7)
