"""Scene files: presets load; every kind of bad scene gives a one-line SceneError naming the key."""

import dataclasses
import tomllib

import numpy as np
import pytest

from multiscale import scene
from multiscale.scene import SceneError

TINY = """
[specimen]
grains = 1500
d50 = 0.01
cu = 1.4
seed = 1

[material]
youngs_modulus = 5e8
poisson = 0.25
friction = 0.5
restitution = 0.5
density = 2650.0

[loading]
normal_stress = 1e5
target_porosity = 0.35
shear_strain = 0.12
inertial_number = 1e-3
snapshot_strains = [0.0, 0.06, 0.12]

[analysis]
cell_size_d50 = 2.0
voxels_per_d50 = 8
"""


def write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def edited(section, key, value):
    """TINY with ``section.key`` set to ``value`` (a TOML literal), added if absent."""
    data = tomllib.loads(TINY)
    data.setdefault(section, {})[key] = tomllib.loads(f"v = {value}")["v"]
    return data


@pytest.mark.parametrize("name", ["tiny", "demo", "paper"])
def test_presets_load(root, name):
    s = scene.load(root / "scenes" / f"{name}.toml")
    assert s.name == name
    assert s.loading.snapshot_strains[-1] <= s.loading.shear_strain
    assert s.cell_size() < min(s.specimen_size())


def test_paper_preset_matches_the_paper(root):
    s = scene.load(root / "scenes" / "paper.toml")
    assert (s.specimen.grains, s.specimen.cu, s.specimen.d50) == (129000, 1.4, 0.01)
    assert (s.loading.target_porosity, s.loading.shear_strain) == (0.337, 0.12)
    assert (s.analysis.cells_in_band, s.analysis.cells_in_host) == (9, 9)


def test_scene_is_frozen_and_hash_ignores_comments(tmp_path):
    a = scene.load(write(tmp_path, TINY, "a.toml"))
    b = scene.load(write(tmp_path, "# a comment\n" + TINY, "b.toml"))
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.material.friction = 0.1
    assert a.content_hash() == b.content_hash()
    assert a.content_hash() != scene.from_dict(edited("material", "friction", "0.4")).content_hash()


def test_defaults_fill_snapshots_and_rate(tmp_path):
    data = tomllib.loads(TINY)
    del data["loading"]["snapshot_strains"], data["loading"]["inertial_number"]
    s = scene.from_dict(data)
    assert s.loading.snapshot_strains == (0.0, 0.02, 0.04, 0.06, 0.08, 0.1, 0.12)
    assert s.loading.inertial_number == 1e-3 and s.loading.strain_rate is None


def test_grading_matches_cu():
    spec = scene.Specimen(grains=100, d50=0.01, cu=1.4, radius_classes=9)
    radii, fractions = spec.grading()
    assert len(radii) == 9 and abs(sum(fractions) - 1) < 1e-12
    assert radii == tuple(sorted(radii))
    assert abs(radii[4] * 2 - 0.01) < 1e-12  # the middle class holds d50
    # equal mass per class
    masses = [f * r**3 for r, f in zip(radii, fractions)]
    assert max(masses) / min(masses) == pytest.approx(1.0)
    # d60 / d10 read off the classes' mass curve: each class at its mass-median passing fraction, the curve
    # interpolated in (normal quantile, log d), where a log-normal grading is a straight line
    from statistics import NormalDist

    passing = np.cumsum(masses) / np.sum(masses) - 0.5 * np.asarray(masses) / np.sum(masses)
    z = [NormalDist().inv_cdf(p) for p in passing]
    d = lambda p: np.exp(np.interp(NormalDist().inv_cdf(p), z, np.log(2 * np.asarray(radii))))  # noqa: E731
    assert d(0.6) / d(0.1) == pytest.approx(1.4, rel=1e-12) and d(0.5) == pytest.approx(0.01, rel=1e-12)


def assert_scene_error(data_or_path, *fragments):
    with pytest.raises(SceneError) as info:
        if isinstance(data_or_path, dict):
            scene.from_dict(data_or_path)
        else:
            scene.load(data_or_path)
    message = str(info.value)
    assert "\n" not in message
    assert "Hint" in message or "did you mean" in message or "allowed" in message, message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


def test_missing_file(tmp_path):
    assert_scene_error(tmp_path / "missing.toml", "missing.toml", "not found", "named without a folder", "tiny")
    # a shipped scene's checkout path given where there is no scenes/ folder: its name is the way
    message = assert_scene_error(tmp_path / "scenes" / "tiny.toml", "not found", "the shipped scene 'tiny'")
    from multiscale._shipped import SCENES

    assert str(SCENES / "tiny.toml") in message


def test_invalid_toml_gives_line_number(tmp_path):
    assert_scene_error(write(tmp_path, TINY.replace("friction = 0.5", "friction = = 0.5")),
                       "not valid TOML", "line 11")


def test_unknown_section_suggests_closest(tmp_path):
    assert_scene_error(write(tmp_path, TINY + "\n[materail]\nx = 1\n"), "[materail]", "did you mean 'material'")


def test_unknown_key_suggests_closest():
    assert_scene_error(edited("material", "frction", "0.3"), "material.frction", "did you mean 'friction'")


def test_missing_required_key():
    data = tomllib.loads(TINY)
    del data["material"]["density"]
    assert_scene_error(data, "material.density", "missing")


@pytest.mark.parametrize("section,key,value,fragment", [
    ("specimen", "grains", '"many"', "expected an integer"),
    ("specimen", "grains", "1500.0", "expected an integer"),
    ("material", "friction", "true", "expected a number"),
    ("loading", "snapshot_strains", "0.1", "expected a list"),
    ("analysis", "fem_bc", "1", "expected a string"),
])
def test_wrong_type(section, key, value, fragment):
    assert_scene_error(edited(section, key, value), f"{section}.{key}", fragment)


@pytest.mark.parametrize("section,key,value,allowed", [
    ("specimen", "d50", "0.0", ">= 1e-07 and <= 10"),
    ("specimen", "d50", "-0.01", ">= 1e-07"),
    ("specimen", "d50", "20.0", "<= 10"),
    ("material", "youngs_modulus", "0", ">= 1000 and <= 1e+13"),
    ("material", "density", "-2650", ">= 1 and <= 100000"),
    ("loading", "normal_stress", "0", "> 0"),
    ("material", "poisson", "0.5", "(-1.0, 0.5)"),
    ("material", "poisson", "-1.0", "(-1.0, 0.5)"),
    ("material", "friction", "-1", ">= 0"),
    ("material", "restitution", "0.0", "(0, 1]"),
    ("material", "restitution", "1.5", "(0, 1]"),
    ("loading", "target_porosity", "0.25", "(0.25, 0.5)"),
    ("loading", "target_porosity", "0.6", "(0.25, 0.5)"),
    ("analysis", "voxels_per_d50", "3", ">= 4"),
    ("specimen", "grains", "1", ">= 2"),
    ("analysis", "fem_bc", '"dirichlet"', "'no-flow'"),
    ("analysis", "lbm_walls", '"bouzidi"', "'interpolated'"),
    ("analysis", "lbm_tau", "0.5", ">= 0.51 and <= 5"),  # tau = 1/2: zero viscosity
    ("analysis", "lbm_tau", "0.505", ">= 0.51 and <= 5"),  # under what lbm.permeability takes
    ("analysis", "lbm_tau", "6.0", ">= 0.51 and <= 5"),
    ("run", "stages", '["dem", "lmb"]', "unknown: lmb"),
    ("loading", "timestep_fraction", "0.5", "(0, 0.2]"),
    ("loading", "packing_timestep_fraction", "0.4", ">= 0.001 and <= 0.3"),
    ("specimen", "cu", "21.0", ">= 1 and <= 20"),
    ("specimen", "radius_classes", "101", ">= 1 and <= 100"),
    ("specimen", "grains", "2147483648", "<= 2147483647"),
    ("specimen", "aspect", "[1.0, 1.0, 1001.0]", "from 0.001 to 1000"),
    ("specimen", "aspect", "[0.02, 1.0, 40.0]", "the largest at most 1000 times the smallest"),
    ("material", "friction", "10.5", ">= 0 and <= 10"),
    ("analysis", "lbm_tol", "1e-13", ">= 1e-12 and < 1"),
    ("analysis", "lbm_tol", "1.0", ">= 1e-12 and < 1"),
    ("analysis", "fem_refine", "17", "<= 16"),
    ("analysis", "cheeger_samples", "10001", "<= 10000"),
    ("analysis", "cell_size_d50", "0.4", ">= 0.5"),
])
def test_value_out_of_range(section, key, value, allowed):
    message = assert_scene_error(edited(section, key, value), f"{section}.{key}", allowed)
    assert value.strip('"[]').split(",")[0].strip('"') in message


#: Each bounded key at its ends (allowed) and just past them (refused): the ends are part of the range.
RANGE_ENDS = [("specimen", "d50", 1e-7, 10.0), ("specimen", "cu", 1.0, 20.0), ("specimen", "radius_classes", 1, 100),
              ("specimen", "grains", 2, 2**31 - 1), ("material", "youngs_modulus", 1e3, 1e13),
              ("material", "density", 1.0, 1e5), ("material", "friction", 0.0, 10.0),
              ("loading", "packing_timestep_fraction", 1e-3, 0.3), ("analysis", "fem_refine", 1, 16),
              ("analysis", "cheeger_samples", 1, 10_000)]


@pytest.mark.parametrize("section,key,lo,hi", RANGE_ENDS)
def test_range_ends_are_allowed_and_beyond_them_refused(section, key, lo, hi):
    check = scene.SCHEMA[section][key].check
    assert check(lo) is None and check(hi) is None
    below, above = (lo - 1, hi + 1) if isinstance(lo, int) else (lo * (1 - 1e-9) - 1e-300, hi * (1 + 1e-9))
    assert check(below) is not None and check(above) is not None


def test_lbm_tol_and_aspect_ends():
    lbm_tol = scene.SCHEMA["analysis"]["lbm_tol"].check
    assert lbm_tol(1e-12) is None and lbm_tol(0.999) is None and lbm_tol(1.0) is not None
    aspect = scene.SCHEMA["specimen"]["aspect"].check
    assert aspect((1.0, 1.0, 1000.0)) is None and aspect((0.001, 0.001, 1.0)) is None
    assert aspect((0.001, 1.0, 1.001)) is not None and aspect((1.0, 1.0, 1000.5)) is not None


def test_the_shipped_decks_values_lie_inside_the_ranges(root):
    """What the shipped scenes, the fidelity presets and the trade-off sweep set, the schema allows."""
    from multiscale.tradeoff import KNOBS

    for name in ("tiny", "demo", "paper"):
        s = scene.load(root / "scenes" / f"{name}.toml")
        edge = s.analysis.cell_size_d50 * s.analysis.voxels_per_d50
        assert scene.CELL_VOXELS[0] <= edge <= scene.CELL_VOXELS[1]
    for preset in scene.FIDELITY.values():
        for key, value in preset["analysis"].items():
            check = scene.SCHEMA["analysis"][key].check
            assert check is None or check(value) is None, (key, value)
    for knob in ("voxels_per_d50", "lbm_tol", "cell_size_d50", "fem_refine"):
        assert all(scene.SCHEMA["analysis"][knob].check(v) is None for v in KNOBS[knob]["values"]), knob


def test_a_byte_order_mark_is_dropped(tmp_path):
    """Windows editors may start a UTF-8 file with U+FEFF, which tomllib refuses: the loader drops it."""
    plain = scene.load(write(tmp_path, TINY, "a.toml"))
    (tmp_path / "b.toml").write_bytes(b"\xef\xbb\xbf" + TINY.encode())
    assert scene.load(tmp_path / "b.toml").content_hash() == plain.content_hash()


def test_a_shear_too_long_for_any_machine_is_refused_with_its_cost():
    message = assert_scene_error(edited("loading", "timestep_fraction", "1e-300"),
                                 "loading.inertial_number = 0.001, loading.timestep_fraction = 1e-300",
                                 "would take 4.2e+303 time steps of 1500 grains", "core-days",
                                 "Allowed: at most 1e+09 steps")
    assert "inf" not in message and "nan" not in message
    # about the cap: 4.2e4 steps at I = 1e-3 (timestep_fraction 0.1); 1e-8 makes 4.2e9 (refused), 1e-7 4.2e8
    assert_scene_error(edited("loading", "inertial_number", "1e-8"), "would take 4.2e+09 time steps")
    assert scene.from_dict(edited("loading", "inertial_number", "1e-7")).loading.inertial_number == 1e-7


def test_friction_minus_one_names_the_key():
    assert_scene_error(edited("material", "friction", "-1"), "material.friction = -1", ">= 0")


@pytest.mark.parametrize("key,value", [("min_band_contrast", "1e300"), ("host_gap", "1e300")])
def test_band_keys_no_specimen_meets_are_refused_before_the_dem(key, value):
    # after the DEM they stopped the cells stage (no band of that contrast, no room for host cells)
    assert_scene_error(edited("analysis", key, value), f"analysis.{key} = 1e+300", "<=")


def test_run_stages_named_twice_are_refused_not_taken_once():
    assert_scene_error(edited("run", "stages", '["dem", "dem"]'), "run.stages", "each stage named once")


def test_unit_cell_larger_than_specimen():
    assert_scene_error(edited("analysis", "cell_size_d50", "20.0"), "analysis.cell_size_d50", "not smaller")


@pytest.mark.parametrize("strains,fragment", [
    ("[0.0, 0.06, 0.06]", "strictly increasing"),
    ("[0.0, 0.08, 0.04]", "strictly increasing"),
    ("[0.0, 0.2]", "beyond loading.shear_strain"),
    ("[-0.01, 0.1]", ">= 0"),
    # both would be snap_10 (100 x strain to 6 digits), the second snapshot's files over the first's
    ("[0.0, 0.1, 0.1000000001]", "0.1 and 0.1000000001 are the same strain to 6 digits (both snapshot folders would be snap_10"),
])
def test_snapshot_strains(strains, fragment):
    assert_scene_error(edited("loading", "snapshot_strains", strains), "loading.snapshot_strains", fragment)


def test_rate_and_inertial_number_exclusive():
    assert_scene_error(edited("loading", "strain_rate", "0.5"), "loading.strain_rate", "only one")


# --------------------------------------------------------------------------- entry points (source)

DUMP = """
[source]
kind = "dump"
particles = ["p0.dump", "p1.dump"]
strains = [0.0, 0.12]
band_center = 0.07
band_thickness = 0.03
"""

IMAGE = """
[source]
kind = "image"
path = "rock.npy"
voxel_size = 1e-5
"""


@pytest.mark.parametrize("name", ["from_dump", "rock_image"])
def test_entry_point_presets_load(root, name):
    s = scene.load(root / "scenes" / f"{name}.toml")
    assert s.specimen is None and s.loading is None and s.source.kind != "dem"
    assert all(f.is_file() for f in s.source_files())


def test_dump_scene_resolves_paths_next_to_the_scene(tmp_path):
    for name in ("p0.dump", "p1.dump"):
        (tmp_path / name).write_text("x")
    s = scene.load(write(tmp_path, DUMP))
    assert s.source_files() == [tmp_path / "p0.dump", tmp_path / "p1.dump"] and s.d50 is None
    assert [f["bytes"] for f in s.source_stamps()] == [1, 1]
    assert scene.from_dict(s.content(), path=s.path).content() == s.content()
    before = s.content_hash()
    (tmp_path / "p1.dump").write_text("edited")  # an edited dump is another run
    assert scene.load(tmp_path / "s.toml").content_hash() != before


@pytest.mark.parametrize("text,message", [
    (DUMP, r"source.particles: file 'p0.dump' not found"),
    (DUMP.replace("band_center = 0.07\n", ""), r"source.band_center is missing: a dump has no accumulated rotations"),
    (DUMP.replace("strains = [0.0, 0.12]", "strains = [0.12]"), r"source.strains = \[0.12\]: needs one shear strain"),
    (DUMP.replace("strains = [0.0, 0.12]", "strains = [0.12, 0.1200001]"), r"source.strains = .*snap_12, one overwriting"),
    (DUMP + "\n[specimen]\ngrains = 3\nd50 = 0.01\n", r"\[specimen\]: not used when source.kind = 'dump'"),
    (IMAGE.replace("rock.npy", "rock.png"), r"source.path = 'rock.png': unknown image type '.png'"),
    (IMAGE.replace("voxel_size = 1e-5", ""), r"source.path: file 'rock.npy' not found"),
    (IMAGE.replace('kind = "image"', 'kind = "ct"'), r"source.kind = 'ct': must be one of 'dem', 'dump', 'image'"),
])
def test_bad_sources_name_the_key(tmp_path, text, message):
    if "not found" not in message:
        for name in ("p0.dump", "p1.dump"):
            (tmp_path / name).write_text("x")
    with pytest.raises(SceneError, match=message):
        scene.load(write(tmp_path, text))


def test_image_scene_needs_voxel_size_and_raw_shape(tmp_path):
    (tmp_path / "rock.npy").write_text("x")
    (tmp_path / "rock.raw").write_text("x")
    with pytest.raises(SceneError, match="source.voxel_size is missing"):
        scene.load(write(tmp_path, IMAGE.replace("voxel_size = 1e-5", "")))
    with pytest.raises(SceneError, match=r"source.shape is missing: a .raw file"):
        scene.load(write(tmp_path, IMAGE.replace("rock.npy", "rock.raw")))
    assert scene.load(write(tmp_path, IMAGE)).source.cell_voxels == 32


@pytest.mark.parametrize("key, value", [("dtype", '"uint16"'), ("byte_order", '"big"'), ("shape", "[4, 4, 4]")])
def test_raw_keys_are_refused_for_an_image_file_that_names_its_own_type(tmp_path, key, value):
    (tmp_path / "rock.npy").write_text("x")
    with pytest.raises(SceneError, match=rf"source.{key} = .*: only a .raw image reads it; source.path = 'rock.npy' "
                                         "holds its own shape and element type. Hint: remove the key"):
        scene.load(write(tmp_path, IMAGE + f"{key} = {value}\n"))


def test_image_paths_that_name_nothing_or_a_dangling_slice_and_raw_keys_given_for_a_tiff(tmp_path):
    with pytest.raises(SceneError, match=r"source.path = '': must name an image file or a folder of slices"):
        scene.load(write(tmp_path, IMAGE.replace('"rock.npy"', '""')))
    with pytest.raises(SceneError, match=r"source.path: file 'ct' not found"):  # a missing folder is no file type
        scene.load(write(tmp_path, IMAGE.replace("rock.npy", "ct")))
    (tmp_path / "ct").mkdir()
    for k in range(8):
        (tmp_path / "ct" / f"z{k}.tif").write_bytes(b"x")
    (tmp_path / "ct" / "z8.tif").symlink_to(tmp_path / "gone.tif")
    with pytest.raises(SceneError, match=r"the slice 'z8.tif' in 'ct' is a symlink to '.*gone.tif', which does not "
                                         r"exist. Hint"):
        scene.load(write(tmp_path, IMAGE.replace("rock.npy", "ct") + "cell_voxels = 8\n"))
    (tmp_path / "ct" / "z8.tif").unlink()
    (tmp_path / "ct" / "z01.tif").write_bytes(b"x")  # z1 and z01: two numberings in one folder
    with pytest.raises(SceneError, match=r"the slices 'z01.tif' and 'z1.tif' in 'ct' have one number"):
        scene.load(write(tmp_path, IMAGE.replace("rock.npy", "ct") + "cell_voxels = 8\n"))
    (tmp_path / "rock.tif").write_bytes(b"x")
    with pytest.raises(SceneError, match="source.dtype = 'uint8': only a .raw image reads it"):  # given, if default
        scene.load(write(tmp_path, IMAGE.replace("rock.npy", "rock.tif") + 'dtype = "uint8"\n'))


def test_a_dump_scene_that_reads_one_snapshot_for_two_strains_is_refused(tmp_path):
    for name in ("p0.dump", "p1.dump"):
        (tmp_path / name).write_text("x")
    twice = DUMP.replace('"p1.dump"', '"p0.dump"')
    with pytest.raises(SceneError, match=r"source.particles\[1\] = 'p0.dump': reads the same snapshot \(its last "
                                         r"snapshot\) as source.particles\[0\]"):
        scene.load(write(tmp_path, twice))
    with pytest.raises(SceneError, match=r"reads the same snapshot \(time step 5\)"):
        scene.load(write(tmp_path, twice + "timesteps = [5, 5]\n"))
    assert scene.load(write(tmp_path, twice + "timesteps = [5, 9]\n")).source.timesteps == (5, 9)
    with pytest.raises(SceneError, match=r"source.timesteps = \[\]: needs one time step per particle dump \(2\)"):
        scene.load(write(tmp_path, DUMP + "timesteps = []\n"))


def test_a_folder_of_slices_stamps_each_slice(tmp_path):
    folder = tmp_path / "ct"
    folder.mkdir()
    for k in (2, 10, 1):
        (folder / f"z{k}.tif").write_bytes(bytes(k))
    (folder / "log.txt").write_text("the scanner's notes are no slice")
    text = IMAGE.replace("rock.npy", "ct/") + "cell_voxels = 8\n"
    with pytest.raises(SceneError, match=r"source.cell_voxels = 8: larger than the image \(3 slices in 'ct/'\)"):
        scene.load(write(tmp_path, text))
    for k in range(3, 8):
        (folder / f"z{k}.tif").write_bytes(bytes(k))
    s = scene.load(write(tmp_path, text))
    assert s.source_names() == [f"ct/z{k}.tif" for k in (1, 2, 3, 4, 5, 6, 7, 10)]
    assert [f["bytes"] for f in s.source_stamps()] == [1, 2, 3, 4, 5, 6, 7, 10]
    before = s.content_hash()
    (folder / "z5.tif").write_bytes(b"other")  # an edited slice, or one more, is another image
    assert scene.load(tmp_path / "s.toml").content_hash() != before
    (folder / "z5.tif").write_bytes(bytes(5))
    assert scene.load(tmp_path / "s.toml").content_hash() == before
    (folder / "z11.tif").write_bytes(bytes(1))
    assert scene.load(tmp_path / "s.toml").content_hash() != before
    (tmp_path / "none").mkdir()
    with pytest.raises(SceneError, match=r"source.path: 'none' is a directory .* with no .tif or .tiff slices"):
        scene.load(write(tmp_path, IMAGE.replace("rock.npy", "none")))


# --------------------------------------------------------------------------- cells checked before the DEM


def _with_cells(band: int, host: int) -> dict:
    data = tomllib.loads(TINY)
    data["analysis"].update(cells_in_band=band, cells_in_host=host)
    return data


def test_cell_counts_refused_before_the_dem_are_those_no_dem_box_can_hold():
    """The check takes the largest box the DEM can end with (porosity 0.5): place_cells on that box
    accepts the most cells the check allows, so it never refuses a count the DEM could fit."""
    import re

    from multiscale.band import Band, place_cells

    s = scene.from_dict(_with_cells(1, 1))
    band_msg = assert_scene_error(_with_cells(10_000, 1), "analysis.cells_in_band = 10000", "before the DEM runs")
    host_msg = assert_scene_error(_with_cells(1, 10_000), "analysis.cells_in_host = 10000", "platen_margin_d50")
    most_band = int(re.search(r"allowed at most (\d+)", band_msg).group(1))
    most_host = int(re.search(r"allowed at most (\d+)", host_msg).group(1))
    assert scene.from_dict(_with_cells(most_band, most_host)).analysis.cells_in_band == most_band
    grow = ((1 - s.loading.target_porosity) / (1 - scene.LOOSEST_POROSITY)) ** (1 / 3)
    box = [grow * n for n in s.specimen_size()]
    band = Band(center=box[2] / 2, thickness=1e-9, normal=(0.0, 0.0, 1.0), contrast=None)
    cells = place_cells(band, ((0.0, 0.0, 0.0), box), s.cell_size(), most_band, 0, d50=s.specimen.d50,
                        platen_margin_d50=s.analysis.platen_margin_d50, host_gap=0.0)
    assert len(cells) == most_band
    with pytest.raises(ValueError, match="cells_in_band"):
        place_cells(band, ((0.0, 0.0, 0.0), box), s.cell_size(), most_band + 1, 0, d50=s.specimen.d50)
    # host cells: the bound is reached by a band of no thickness at the lower platen margin (every
    # host layer above it); a real band, thicker and further in, leaves fewer
    margin = s.analysis.platen_margin_d50 * s.specimen.d50
    low = Band(center=margin, thickness=1e-9, normal=(0.0, 0.0, 1.0), contrast=None)
    host = dict(d50=s.specimen.d50, platen_margin_d50=s.analysis.platen_margin_d50, host_gap=0.0)
    assert len(place_cells(low, ((0.0, 0.0, 0.0), box), s.cell_size(), 1, most_host, **host)) == 1 + most_host
    with pytest.raises(ValueError, match="cells_in_host"):
        place_cells(low, ((0.0, 0.0, 0.0), box), s.cell_size(), 1, most_host + 1, **host)


@pytest.mark.parametrize("band,host,key", [(0, 0, "cells_in_band"), (0, 2, "cells_in_band"), (2, 0, "cells_in_host")])
def test_zero_cells_in_band_or_host_are_refused(band, host, key):
    assert_scene_error(_with_cells(band, host), f"analysis.{key} = 0", ">= 1", "band and host")


def test_a_top_level_key_is_named_as_a_key_outside_any_section():
    data = {**tomllib.loads(TINY), "friction": 0.4}
    message = assert_scene_error(data, "friction = 0.4", "a key outside any section", "[material]")
    assert "unknown section" not in message
