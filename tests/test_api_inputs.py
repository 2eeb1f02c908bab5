"""Bad and unusual input to the Python API, the cases an API sweep found: each bad one ends in one
one-line ValueError (of the module's kind) naming the argument, never an AttributeError, TypeError,
KeyError or ZeroDivisionError from deep inside, a raw numpy or matplotlib message, a NaN result or a
silent conversion; the unusual valid ones give the right value."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest

from multiscale import band, homogenize, lbm, upscale, validation
from multiscale.dem import Contacts, Particles, read_contacts, read_particles
from multiscale.topology import (CheegerSamples, cheeger_bounds, cheeger_sampling, contact_graph, euler_characteristic,
                                 euler_exact_cell, plot_cheeger, region_euler)
from multiscale.voxel import check_box, porosity, voxelize, wall_distance, wrapped_positions

GRAINS = Particles.from_spheres([[0.25, 0.25, 0.25], [0.75, 0.25, 0.25], [0.25, 0.75, 0.75], [0.75, 0.75, 0.75]],
                                [0.2] * 4, [0, 0, 0], [1, 1, 1], (True, True, False))
GRAPH = nx.path_graph(4)
CONTACTS = Contacts(i=[0], j=[1], force=[[-1.0, 0, 0]], branch=[[0.5, 0, 0]], periodic=[False])
SLIT = validation.poiseuille_slit(3)  # (4, 4, 4), wall at z = 0
IMAGE = np.zeros((3, 3, 3), bool)
LAYERS = np.stack([np.eye(3), 4 * np.eye(3)]).reshape(1, 1, 2, 3, 3) * 1e-12
ZERO_CELL = np.concatenate([LAYERS[:, :, :1], 0 * LAYERS[:, :, :1]], axis=2)  # one cell of k = 0
ROW = {"case": "slit", "value": 1.001, "reference": 1.0, "error": 1e-3, "tolerance": 0.01, "relative": True,
       "pass": True}
PARTICLE_DUMP = ("ITEM: TIMESTEP\n10\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp ff\n0 1\n0 1\n0 2\n"
                 "ITEM: ATOMS id type x y z radius\n1 1 0.25 0.5 1.0 0.05\n2 1 0.75 0.5 1.0 0.05\n")
CONTACT_DUMP = ("ITEM: TIMESTEP\n10\nITEM: NUMBER OF ENTRIES\n1\nITEM: BOX BOUNDS pp pp ff\n0 1\n0 1\n0 2\n"
                "ITEM: ENTRIES " + " ".join(f"c_pairs[{k}]" for k in range(1, 13)) + "\n"
                "0.25 0.5 1 0.75 0.5 1 1 2 0 5 0 0\n")


def refused(call, *fragments, kind=ValueError) -> str:
    """The message of the error ``call()`` raises: of ``kind``, one line, holding every fragment."""
    with pytest.raises(kind) as info:
        call()
    text = str(info.value)
    assert len(text.strip().splitlines()) == 1, text
    for fragment in fragments:
        assert fragment in text, text
    return text


def samples_of_empty_boxes() -> CheegerSamples:
    """What cheeger_sampling returns when every box is empty: no row."""
    samples = cheeger_sampling(GRAPH, GRAINS, [[0.5, 0.5, 0.5]], [[0.5, 0.5, 0.5]], [1e-9], samples=3)
    assert len(samples.quotient) == 0 and samples.n_empty == 6
    return samples


# --------------------------------------------------------------------------- figures (1)


def test_plot_cheeger_of_no_row_says_so(tmp_path):
    path = tmp_path / "empty.png"
    plot_cheeger(samples_of_empty_boxes(), path)
    assert path.stat().st_size > 1000


@pytest.mark.parametrize("name, fragments", [("x.notaformat", ("x.notaformat", ".png", ".pdf")),
                                             ("nodir/x.png", ("nodir", "does not exist"))])
def test_figure_paths_matplotlib_cannot_write_are_refused(tmp_path, name, fragments):
    samples = samples_of_empty_boxes()
    refused(lambda: plot_cheeger(samples, tmp_path / name), "path", *fragments)
    velocity = np.zeros(SLIT.shape + (3,))
    refused(lambda: lbm.plot_streamlines(tmp_path / name, SLIT, velocity, 0), "path", *fragments)
    assert not list(tmp_path.iterdir())


# --------------------------------------------------------------------------- upscale (2, 5, 6, 9, 10, 11)


@pytest.mark.parametrize("lift", [np.nan, -1.0, "x", 1.5, 1e-12, True], ids=["nan", "negative", "str", "above 1",
                                                                             "below floor", "bool"])
def test_check_tensors_refuses_a_lift_that_is_not_a_fraction_from_floor_to_1(lift):
    refused(lambda: upscale.check_tensors(ZERO_CELL, floor=1e-9, lift=lift), "lift", "[floor, 1)")


def test_check_tensors_lift_needs_floor_and_lifts_as_documented():
    refused(lambda: upscale.check_tensors(ZERO_CELL, lift=1e-3), "lift", "without floor")
    lifted = upscale.check_tensors(ZERO_CELL, floor=1e-9, lift=1e-3)
    assert lifted[0, 0, 1, 0, 0] == pytest.approx(1e-3 * 1e-12, rel=1e-9)
    assert np.array_equal(upscale.check_tensors(ZERO_CELL, floor=1e-9, lift=1e-9),
                          upscale.check_tensors(ZERO_CELL, floor=1e-9))


@pytest.mark.parametrize("mean", [upscale.arithmetic_mean, upscale.harmonic_mean, upscale.geometric_mean,
                                  upscale.check_tensors])
@pytest.mark.parametrize("bad", [LAYERS * (1 + 5j), "abc", [[[np.eye(3)]], [[np.eye(2)]]], LAYERS > 0],
                         ids=["complex", "str", "ragged", "bool"])
def test_tensor_fields_of_no_real_numbers_are_refused(mean, bad):
    refused(lambda: mean(bad), "k_cells")


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # check_tensors' norms of such tensors
def test_arithmetic_mean_of_finite_huge_tensors_is_refused_not_inf():
    huge = np.broadcast_to(1.5e308 * np.eye(3), (2, 1, 1, 3, 3))
    refused(lambda: upscale.arithmetic_mean(huge), "k_cells: the mean of tensors up to 1.5e+308 m^2 overflows")
    field = np.random.default_rng(1).uniform(0.5, 2.0, (3, 2, 2, 3, 3)) * 1e-12
    field = (field + field.transpose(0, 1, 2, 4, 3)) / 2 + 5e-12 * np.eye(3)  # positive definite, as a k is
    assert np.array_equal(upscale.arithmetic_mean(field), field.reshape(-1, 3, 3).mean(axis=0))  # same bits


@pytest.mark.parametrize("args, fragment", [
    (("0.4", 1e-3), "porosity"), ((np.array([0.4 + 0j]), 1e-3), "porosity"), (([], 1e-3), "porosity"),
    (([[0.3], [0.3, 0.4]], 1e-3), "porosity"), ((0.4, "1e-3"), "d = '1e-3'"), ((0.4, 1e-3 + 0j), "d = "),
    ((0.4, 1e-3, "180"), "constant"),
], ids=["porosity str", "porosity complex", "porosity empty", "porosity ragged", "d str", "d complex",
        "constant str"])
def test_kozeny_carman_refuses_text_complex_and_empty(args, fragment):
    refused(lambda: upscale.kozeny_carman(*args), fragment)


def test_kozeny_carman_takes_lists_and_numpy_scalars():
    expected = [1e-6 * n**3 / (180 * (1 - n) ** 2) for n in (0.3, 0.4)]
    assert upscale.kozeny_carman([0.3, 0.4], 1e-3).tolist() == pytest.approx(expected, rel=1e-15)
    assert upscale.kozeny_carman(np.float64(0.4), np.float64(1e-3)) == upscale.kozeny_carman(0.4, 1e-3)


@pytest.mark.parametrize("kwargs, fragment", [({"porosity": [0.3, 0.4], "d50": 1e-3}, "porosity"),
                                              ({"porosity": "0.4", "d50": 1e-3}, "porosity"),
                                              ({"k_eff": np.eye(3) * (1 + 1j)}, "k_eff")])
def test_averages_table_takes_one_real_porosity_and_a_real_k_eff(kwargs, fragment):
    refused(lambda: upscale.averages_table(LAYERS, **kwargs), fragment)


# --------------------------------------------------------------------------- Cheeger (3, 8, 10)


def test_cheeger_bounds_ignores_self_loops_like_cheeger_exact():
    looped = nx.cycle_graph(6)
    looped.add_edge(0, 0)
    bounds, plain = cheeger_bounds(looped), cheeger_bounds(nx.cycle_graph(6))
    # the normalised Laplacian of C6: lambda2 = 1 - cos(2 pi / 6) = 1/2
    assert bounds.lambda2 == pytest.approx(1 - math.cos(2 * math.pi / 6), abs=1e-12)
    assert (bounds.lambda2, bounds.sweep) == (plain.lambda2, plain.sweep)


@pytest.mark.parametrize("call, fragments", [
    (lambda: contact_graph(None, 3), ("contacts", "NoneType", "Contacts")),
    (lambda: cheeger_sampling(GRAPH, None, [[0.5] * 3], [[0.5] * 3], [1e-3]), ("particles", "NoneType", "Particles")),
    (lambda: plot_cheeger(None, "x.png"), ("samples", "NoneType", "CheegerSamples")),
    (lambda: cheeger_sampling(GRAPH, GRAINS, GRAINS.x, GRAINS.x, ["big"]), ("sizes", "'big'")),
    (lambda: cheeger_sampling(GRAPH, GRAINS, GRAINS.x, GRAINS.x, [1e-3 + 0j]), ("sizes", "complex")),
], ids=["contacts None", "particles None", "samples None", "sizes str", "sizes complex"])
def test_cheeger_arguments_of_the_wrong_type_are_refused(call, fragments):
    refused(call, *fragments)


# --------------------------------------------------------------------------- voxel, Euler (4, 5, 8, 9, 10)


@pytest.mark.parametrize("lo, hi, fragments", [
    ([0, 0, 0], [1, 1, -1], ("every hi must exceed lo",)), ([0, float("nan"), 0], [1, 1, 1], ("NaN",)),
    ([0, 0], [1, 1, 1], ("lo", "shape (2,)")), ([0, 0, 0], ["a", "b", "c"], ("hi", "<U1")),
    ([0, 0, 0], [1, 1, 1j], ("hi", "complex")),
], ids=["hi < lo", "NaN", "2 coordinates", "text", "complex"])
def test_check_box_takes_lists_as_coordinates(lo, hi, fragments):
    refused(lambda: check_box(lo, hi), *fragments)


def test_check_box_accepts_lists_and_tuples():
    assert check_box([0, 0, 0], (1, 1, 2)) is None


@pytest.mark.parametrize("call", [
    lambda p: voxelize(p, [0, 0, 0], [1, 1, 1], 0.1), lambda p: wall_distance(p, [0, 0, 0], [1, 1, 1], 0.1),
    lambda p: wrapped_positions(p), lambda p: euler_exact_cell(p, [0, 0, 0], [1, 1, 1]),
], ids=["voxelize", "wall_distance", "wrapped_positions", "euler_exact_cell"])
@pytest.mark.parametrize("particles", [None, np.zeros((3, 3))], ids=["None", "centres"])
def test_particles_that_are_no_record_are_refused(call, particles):
    refused(lambda: call(particles), "particles", type(particles).__name__, "Particles", "read_particles")


@pytest.mark.parametrize("call, fragment", [
    (lambda: porosity([[0, 1], [1]]), "solid"), (lambda: euler_characteristic([[[0, 1]], [[1]]]), "image"),
    (lambda: euler_characteristic(IMAGE * (1 + 0j)), "image"),
    (lambda: euler_characteristic(IMAGE, [26]), "connectivity"),
    (lambda: region_euler(None, []), "pore_images"), (lambda: region_euler("abc", [True] * 3), "pore_images"),
], ids=["porosity ragged", "euler ragged", "euler complex", "connectivity [26]", "pore_images None",
        "pore_images str"])
def test_images_and_options_of_the_wrong_kind_are_refused(call, fragment):
    refused(call, fragment)


# --------------------------------------------------------------------------- lbm (5, 7, 9, 10)


@pytest.mark.parametrize("call, fragment", [
    (lambda: lbm.permeability([[[1, 0]], [[1]]], 1.0), "solid"),
    (lambda: lbm.permeability(SLIT * (1 + 0j), 1.0), "solid"),
    (lambda: lbm.permeability(SLIT, 1.0, wall_level=[[[1.0, 0]], [[1.0]]]), "wall_level"),
    (lambda: lbm.permeability_cells(None, 1.0), "images"),
    (lambda: lbm.permeability_cells([SLIT], 1.0, keep=["a"]), "keep"),
    (lambda: lbm.permeability_cells([SLIT, SLIT], 1.0, keep=[True]), "keep"),  # not image 1
    (lambda: lbm.permeability_cells([SLIT], 1.0, keep=0), "keep"),
    (lambda: lbm.permeability_cells([SLIT], 1.0, wall_levels=5), "wall_levels"),
], ids=["ragged", "complex", "wall_level ragged", "images None", "keep str", "keep bool", "keep int",
        "wall_levels int"])
def test_lbm_inputs_of_the_wrong_kind_are_refused(call, fragment):
    refused(call, fragment)


def test_permeability_documents_its_two_voxels_per_side():
    params = lbm.permeability.__doc__.split("Parameters")[1].split("voxel_size :")[0]
    assert ">= 2 voxels" in params
    refused(lambda: lbm.permeability(np.zeros((4, 1, 6), bool) | (np.arange(6) == 0), 1.0), "solid", "np.repeat")


# --------------------------------------------------------------------------- dem readers and records (8, 9, 10)


def test_dem_readers_refuse_paths_and_records_of_the_wrong_type(tmp_path):
    particles, contacts = tmp_path / "p.dump", tmp_path / "c.dump"
    particles.write_text(PARTICLE_DUMP)
    contacts.write_text(CONTACT_DUMP)
    grains = read_particles(particles, rotation=[[0, 0, 1], [0, 1, 0]])
    assert grains.rotation.tolist() == [[0, 0, 1], [0, 1, 0]]
    assert read_contacts(contacts, grains).m == 1
    refused(lambda: read_particles(None), "path", "NoneType")
    refused(lambda: read_particles(5), "path", "int")
    refused(lambda: read_particles(particles, rotation="abc"), "rotation", "<U3")
    refused(lambda: read_particles(particles, rotation=[[0, 0, 1j], [0, 1, 0]]), "rotation", "complex")
    refused(lambda: read_contacts(contacts, None), "particles", "NoneType", "Particles")
    text = refused(lambda: read_contacts(contacts, str(particles)), "particles", "str", "Particles")
    assert f"read_particles('{particles}')" in text


@pytest.mark.parametrize("x, fragment", [(None, "object"), ("abc", "<U3"), ([[0, 0, 0], [0, 0]], "not an array"),
                                         ([[0, 0, 1j]], "complex")], ids=["None", "str", "ragged", "complex"])
def test_from_spheres_refuses_centres_of_no_numbers(x, fragment):
    refused(lambda: Particles.from_spheres(x, [0.1], [0, 0, 0], [1, 1, 1]), "Particles.x", fragment)


# --------------------------------------------------------------------------- validation helpers (12)


@pytest.mark.parametrize("args, fragment", [
    ((8, 0), "solid_fraction"), ((8, -0.1), "solid_fraction"), ((8, float("nan")), "solid_fraction"),
    ((8, 0.6), "solid_fraction"), ((8, "0.2"), "solid_fraction"), ((8, None), "solid_fraction"),
    ((0, 0.216), "diameter"), ((-8, 0.216), "diameter"), ((float("nan"), 0.216), "diameter"),
    (("8", 0.216), "diameter"), ((0.5, 0.216), "diameter"),
], ids=["c 0", "c negative", "c nan", "c above pi/6", "c str", "c None", "d 0", "d negative", "d nan", "d str",
        "d below a 2-voxel cell"])
def test_sphere_array_refuses_what_is_no_array_of_spheres(args, fragment):
    refused(lambda: validation.sphere_array(*args), fragment)
    refused(lambda: validation.sphere_array_level(*args), fragment)


def test_sphere_arrays_up_to_touching_spheres():
    image, radius = validation.sphere_array(8, 0.216)
    assert image.shape == (11, 11, 11) and round(radius, 3) == 4.094
    image, radius = validation.sphere_array(16, 0.5236)  # the table's touching spheres, 1.2e-6 above pi/6
    assert radius == pytest.approx(image.shape[0] / 2, rel=1e-5)


@pytest.mark.parametrize("args, fragment", [((float("nan"), 0.125), "radius"), ((-1.0, 0.125), "radius"),
                                            ((None, 0.125), "radius"), (("1", 0.125), "radius")])
def test_zick_homsy_refuses_a_radius_that_is_not_positive(args, fragment):
    refused(lambda: validation.zick_homsy_permeability(*args), fragment)


@pytest.mark.parametrize("fraction", [0.3, "0.125", [0.125]])
def test_zick_homsy_untabulated_fraction_is_a_key_and_value_error_listing_the_table(fraction):
    text = refused(lambda: validation.zick_homsy_permeability(1.0, fraction), "solid_fraction", "0.125, 0.216",
                   "0.5236", kind=KeyError)
    assert not text.startswith("'")  # not a KeyError's quoted repr
    with pytest.raises(ValueError):
        validation.zick_homsy_permeability(1.0, fraction)
    assert validation.zick_homsy_permeability(1.0, 0.125) == pytest.approx(2 / (9 * 0.125 * 4.292), rel=1e-15)


@pytest.mark.parametrize("call, fragment", [
    (lambda: validation.poiseuille_slit(-1), "width"), (lambda: validation.poiseuille_slit(2.5), "width"),
    (lambda: validation.poiseuille_slit("3"), "width"), (lambda: validation.poiseuille_slit(3, 0), "length"),
    (lambda: validation.poiseuille_reference(-1), "width"),
    (lambda: validation.poiseuille_reference(float("nan")), "width"),
    (lambda: validation.format_table([{"case": "x"}]), "rows[0]"), (lambda: validation.format_table(None), "rows"),
    (lambda: validation.format_table([ROW, None]), "rows[1]"),
], ids=["slit width -1", "slit width 2.5", "slit width str", "slit length 0", "reference width -1",
        "reference width nan", "row without keys", "rows None", "row None"])
def test_slit_and_table_arguments_are_checked(call, fragment):
    refused(call, fragment)


def test_slit_and_table_valid_edges():
    assert validation.poiseuille_slit(3, 2)[0, 0].tolist() == [True, False, False, False]
    assert validation.poiseuille_slit(np.int64(0)).shape == (4, 4, 1)
    assert validation.poiseuille_reference(1) == 0.0625 and validation.poiseuille_reference(0) == 0.0
    assert validation.format_table([]).splitlines()[-1] == "0 of 0 cases pass"
    assert validation.format_table([ROW]).splitlines()[-1] == "1 of 1 cases pass"


@pytest.mark.parametrize("call, fragments", [
    (lambda: upscale.effective_permeability(LAYERS, "1e-3"), ("cell_size = '1e-3'", "Hint: numbers")),
    (lambda: upscale.effective_permeability(LAYERS, 1e-3 + 0j), ("cell_size = (0.001+0j)",)),
    (lambda: upscale.effective_permeability(LAYERS, 1e-3, origin="abc"), ("origin = 'abc'", "3 finite numbers")),
    (lambda: lbm.write_vtk(None, IMAGE, np.zeros(IMAGE.shape + (3,)), 1e-3), ("path = None", "a file name")),
])
def test_upscale_and_vtk_arguments_of_the_wrong_kind_are_refused(call, fragments):
    # numpy took the text "1e-3" as a length, and write_vtk(None) raised from pathlib
    refused(call, *fragments)


def test_valid_forms_the_checks_keep_taking(tmp_path, monkeypatch):
    """What the checks must not refuse: a 0-d connectivity, a file object for a figure, a shipped scene
    by its name from any folder (as the command line takes it), small arrays shown by their values."""
    import io

    from multiscale import scene
    from multiscale._checks import brief
    from multiscale.topology.euler import euler_lut

    assert np.array_equal(euler_lut(np.array(26)), euler_lut(26))
    # one rule for both: a 0-d connectivity passed euler_lut's check but left euler_characteristic no table
    assert euler_characteristic(IMAGE, np.array(26)) == euler_characteristic(IMAGE, 26)
    samples = CheegerSamples(size=np.zeros(0), inside=np.zeros(0, bool), n_particles=np.zeros(0, int),
                             n_cut=np.zeros(0, int), quotient=np.zeros(0), n_empty=5, n_too_large=0)
    buffer = io.BytesIO()
    plot_cheeger(samples, buffer)
    assert buffer.getvalue().startswith(b"\x89PNG")
    monkeypatch.chdir(tmp_path)
    assert scene.load("tiny").name == scene.load("tiny.toml").name == "tiny"
    assert brief(np.array([0, 0])) == "array([0, 0])"  # a repeated axis stays visible in the message


# --------------------------------------------------------------------------- sweep A: records, counts, paths


def test_a_voxel_count_past_int64_is_refused_naming_voxel_size():
    from multiscale.voxel import grid_shape

    # the count was cast to int64 before the limit: numpy's "negative dimensions are not allowed"
    refused(lambda: voxelize(GRAINS, [0, 0, 0], [1, 1, 1], 1e-300), "voxel_size = 1e-300", "[1e+300, 1e+300, 1e+300]",
            "limit", "Hint")
    refused(lambda: grid_shape([0, 0, 0], [1, 1, 1], 5e-324), "voxel_size = 5e-324", "limit")
    refused(lambda: grid_shape([0, 0, 0], [1, 1, 1], 1e-4), "voxel_size = 0.0001", "[10000, 10000, 10000]")
    shape, h = grid_shape([0, 0, 0], [1e-3, 1e-3, 2e-3], 3e-4)
    assert shape == (3, 3, 7) and h.tolist() == [1e-3 / 3, 1e-3 / 3, 2e-3 / 7]


def test_a_cell_size_that_cuts_the_specimen_into_too_many_cells_is_refused():
    from multiscale.band import MAX_BINS, Band, place_cells

    band = Band(center=2.0, thickness=0.5, normal=(0.0, 0.0, 1.0), contrast=None)
    box = ([0, 0, 0], [1, 1, 4])
    refused(lambda: place_cells(band, box, 1e-300, 1, 1, d50=0.1, platen_margin_d50=0.0), "cell_size = 1e-300",
            f"at most {MAX_BINS}", "cell_size >= 0.001 m", "Hint")
    # a tall box cut into more layers than MAX_BINS (the host layers' loop would not end)
    refused(lambda: place_cells(band, ([0, 0, 0], [1, 1, 1e12]), 1e-2, 0, 1, d50=1e-3), "cell_size = 0.01",
            "layers along axis 2")
    cells = place_cells(band, box, 0.4, 1, 2, d50=0.1, platen_margin_d50=0.0, host_gap=0.0)
    assert [c.in_band for c in cells] == [True, False, False] and cells[0].lo[2] == pytest.approx(1.8)


@pytest.mark.parametrize("call, name, kind", [
    (lambda: homogenize.love_weber(None, 1e-6), "contacts", "Contacts"),
    (lambda: homogenize.slab_stress(None, CONTACTS, 0.0, 0.5), "particles", "Particles"),
    (lambda: homogenize.slab_stress(GRAINS, None, 0.0, 0.5), "contacts", "Contacts"),
    (lambda: homogenize.slab_contacts(GRAINS, None, 0.0, 0.5), "contacts", "Contacts"),
    (lambda: homogenize.specimen_stress(None, CONTACTS, platen_layer=0.0), "particles", "Particles"),
    (lambda: homogenize.specimen_stress(GRAINS, None, platen_layer=0.0), "contacts", "Contacts"),
    (lambda: band.rotation_profile(None), "particles", "Particles"),
    (lambda: band.detect(None), "particles", "Particles"),
], ids=["love_weber", "slab_stress particles", "slab_stress contacts", "slab_contacts", "specimen_stress particles",
        "specimen_stress contacts", "rotation_profile", "detect"])
def test_a_none_for_a_record_is_refused_naming_it(call, name, kind):
    refused(call, f"{name} = None", "NoneType", f"allowed: a {kind}", "Hint: read them with multiscale.dem.read_")


@pytest.mark.parametrize("left, fragment", [
    ([], "shape (0,)"), (None, "elements of object"), (3.0, "shape ()"), ("ab", "<U2"),
    ([1.0, float("nan")], "NaN or infinite"), (np.zeros((0, 3)), "shape (0, 3)"),
], ids=["empty", "None", "scalar", "str", "NaN", "no row"])
def test_a_jackknife_error_takes_a_finite_array_of_rows(left, fragment):
    refused(lambda: homogenize.jackknife_error(left), "left", fragment, "g >= 1", "Hint")


def test_a_jackknife_error_keeps_its_values():
    assert homogenize.jackknife_error([1.0]) == 0.0  # a single group: no scatter
    left = np.random.default_rng(2).normal(size=(7, 2, 3))
    expected = np.sqrt(6 / 7 * np.sum((left - left.mean(axis=0)) ** 2, axis=0))
    assert np.array_equal(homogenize.jackknife_error(left), expected)  # same bits
    assert homogenize.jackknife_error([2.5, 2.0, 1.5]) == float(np.sqrt(2 / 3 * 0.5))


@pytest.mark.parametrize("direction, fragment", [
    ([0, 0, 0], "x = z = 0"), ([0, 1, 0], "x = z = 0"), ([np.nan, 0, 1], "NaN or infinite"), ([1, 0], "shape (2,)"),
    ("abc", "<U3"),
], ids=["zero", "along y", "NaN", "2 components", "str"])
def test_a_inclination_needs_a_finite_direction_with_an_x_z_part(direction, fragment):
    refused(lambda: homogenize.inclination_xz(direction), "direction", fragment, "Hint")


def test_a_inclination_of_valid_directions_and_of_a_fabric_along_y():
    assert homogenize.inclination_xz([-1.0, 0.0, 1.0]) == homogenize.inclination_xz((1, 5, -1)) == 135.0
    # a fabric whose major axis lies along y keeps a number (the pipeline's rows need one), as before
    axes = np.array([[0, 1.0, 0], [0, 1.0, 0], [1.0, 0, 0], [0, 0, 1.0]])
    contacts = Contacts(i=[0] * 4, j=[1] * 4, force=-axes, branch=1e-3 * axes, periodic=[False] * 4)
    fabric = homogenize.contact_fabric(contacts)
    assert abs(fabric.major_axis[1]) == 1.0 and fabric.angle_xz == 0.0


def test_a_mean_pressure_that_overflows_is_refused_not_inf():
    refused(lambda: homogenize.mean_pressure(np.eye(3) * 1.7e308), "stress", "overflows float64", "Hint")
    assert homogenize.mean_pressure(np.diag([-1e5, -2e5, -3e5])) == 200000.0


@pytest.mark.parametrize("args, fragment", [
    ((np.full((3, 3), np.nan), np.zeros((3, 3)), np.zeros((3, 3))), "nan]]): shape (3, 3) with NaN"),
    ((np.zeros((2, 2)), np.zeros((3, 3)), np.zeros((3, 3))), "a_c = array([[0., 0.], [0., 0.]]): shape (2, 2)"),
    (("abc", np.zeros((3, 3)), np.zeros((3, 3))), "a_c = 'abc'"),
    ((np.zeros((3, 3)), np.zeros((3, 3)), None), "a_t = None"),
], ids=["NaN", "(2, 2)", "str", "None"])
def test_a_model_stress_ratio_takes_finite_3x3_tensors(args, fragment):
    refused(lambda: homogenize.model_stress_ratio(*args), fragment, "(3, 3)", "Hint")


def test_a_region_slabs_refuses_a_band_outside_the_specimen():
    refused(lambda: homogenize.region_slabs(GRAINS, 100.0, 0.1, 0.0), "center = 100.0", "outside the specimen",
            "[0.25, 0.75]", "Hint")
    # a band in a platen's layer is still an empty band slab (documented), not an error
    slabs = homogenize.region_slabs(GRAINS, 0.26, 0.01, 0.1)
    assert slabs["band"][0][1] <= slabs["band"][0][0] and slabs["host"] == [(0.35, 0.65)]


@pytest.mark.parametrize("rotation, fragment", [
    (None, "elements of object"), (np.array([1.0, 2.0, 3.0]), "shape (3,)"),
    (np.array([[np.nan, 0.0, 0.0]]), "NaN or infinite"),
], ids=["None", "1-D", "NaN"])
def test_a_scaled_magnitudes_take_finite_n_by_3_rotations(rotation, fragment):
    refused(lambda: band.scaled_magnitudes(rotation), "rotation", fragment, "Hint")
    magnitude, scale = band.scaled_magnitudes(np.array([[3.0, 4.0, 0.0]]))
    assert magnitude.tolist() == [1.25] and scale == 4.0


# --------------------------------------------------------------------------- sweep A: output and input paths


def _no_files_in(folder) -> None:
    assert not [p for p in folder.iterdir()], list(folder.iterdir())


@pytest.mark.parametrize("make, fragments", [
    (lambda d: d, ("a folder",)), (lambda d: 5, ("xdmf = 5", "a int")), (lambda d: "", ("xdmf = ''", "an empty file name")),
    (lambda d: d / "nodir" / "k.xdmf", ("does not exist",)), (lambda d: d / "k.h5", ("ending in .xdmf",)),
], ids=["folder", "int", "empty", "missing folder", "other suffix"])
def test_a_xdmf_paths_are_checked_before_any_work(tmp_path, monkeypatch, make, fragments):
    monkeypatch.chdir(tmp_path)
    refused(lambda: upscale.effective_permeability(LAYERS, 1e-3, xdmf=make(tmp_path)), "xdmf", *fragments, "Hint")
    _no_files_in(tmp_path)  # no stray .h5 beside a folder, no '5' in the working folder, no folder made


def test_a_xdmf_in_a_folder_that_may_not_be_written_and_a_comm_that_is_none(tmp_path, monkeypatch):
    import os

    from multiscale.upscale._io import check_h5

    refused(lambda: upscale.effective_permeability(LAYERS, 1e-3, comm="world"), "comm = 'world'", "a str",
            "mpi4py communicator", "Hint")
    (tmp_path / "file").write_text("")
    # what HDF5 refused with a page of HDF5-DIAG lines (root passes os.access everywhere)
    refused(lambda: check_h5(tmp_path / "file" / "k.xdmf"), "xdmf", "k.h5' cannot be created", "Hint")
    monkeypatch.setattr(os, "access", lambda *args: False)
    refused(lambda: upscale.effective_permeability(LAYERS, 1e-3, xdmf=tmp_path / "k.xdmf"), "xdmf",
            "may not be written to", "Hint")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_a_write_vtk_refuses_a_folder_and_a_missing_folder(tmp_path):
    velocity = np.zeros(IMAGE.shape + (3,))
    refused(lambda: lbm.write_vtk(tmp_path, IMAGE, velocity, 1e-3), "path", "a folder", "Hint")
    refused(lambda: lbm.write_vtk(tmp_path / "nodir" / "v.vtk", IMAGE, velocity, 1e-3), "path", "nodir",
            "does not exist", "Hint")
    _no_files_in(tmp_path)
    lbm.write_vtk(tmp_path / "v.vtk", IMAGE, velocity, 1e-3)
    assert (tmp_path / "v.vtk").read_bytes().startswith(b"# vtk DataFile")


def test_a_read_image_names_a_missing_path_and_refuses_none(tmp_path):
    from multiscale.voxel.image import read_image

    refused(lambda: read_image(tmp_path / "nope.npy"), "nope.npy", "no such file or folder", "Hint")
    refused(lambda: read_image(None), "path = None", "NoneType", "Hint")


# --------------------------------------------------------------------------- sweep A: scenes


@pytest.mark.parametrize("data, fragments", [
    (None, ("data = None", "NoneType", "a dict of sections")), ([1], ("data = [1]", "a list")),
    ({1: {}}, ("section 1", "a int", "section names (strings)")),
    ({"source": {5: "dem"}}, ("[source] key 5", "key names (strings)")),
], ids=["None", "list", "int section", "int key"])
def test_a_from_dict_needs_a_dict_named_by_strings(data, fragments):
    from multiscale import scene
    from multiscale.errors import SceneError

    refused(lambda: scene.from_dict(data), *fragments, "Hint", kind=SceneError)


def test_a_from_dict_takes_numpy_numbers_as_toml_numbers():
    from multiscale import scene

    base = scene.load("tiny")
    data = base.content()
    data["specimen"] = {**data["specimen"], "grains": np.int64(data["specimen"]["grains"]),
                        "d50": np.float32(0.25)}  # a float32 that is exact
    data["material"] = {**data["material"], "friction": np.float64(data["material"]["friction"])}
    made = scene.from_dict(data)
    assert type(made.specimen.grains) is int and made.specimen.d50 == 0.25
    plain = base.content()
    plain["specimen"] = {**plain["specimen"], "d50": 0.25}
    assert made.content_hash() == scene.from_dict(plain).content_hash()
    refused(lambda: scene.from_dict({**data, "specimen": {**data["specimen"], "grains": np.bool_(True)}}),
            "specimen.grains", "expected an integer")


@pytest.mark.parametrize("d50", [0.0, float("nan"), -1.0, True, "1e-3"])
def test_a_cell_size_refuses_a_d50_that_is_no_diameter(d50):
    from multiscale.scene import Scene

    refused(lambda: Scene(None, None, None).cell_size(d50), f"d50 = {d50!r}", "finite grain diameter > 0", "Hint")
    assert Scene(None, None, None).cell_size(1e-3) == 0.002


# --------------------------------------------------------------------------- sweep A: tensors and images


def test_a_harmonic_mean_of_tiny_tensors_is_finite_and_normal_ones_keep_their_bits():
    tiny = upscale.harmonic_mean(np.stack([np.eye(3), 2 * np.eye(3)]).reshape(2, 1, 1, 3, 3) * 1e-310)
    assert np.isfinite(tiny).all() and np.diag(tiny) == pytest.approx([4 / 3 * 1e-310] * 3, rel=1e-6)
    field = np.random.default_rng(3).uniform(0.5, 2.0, (3, 2, 2, 3, 3)) * 1e-12
    field = (field + field.transpose(0, 1, 2, 4, 3)) / 2 + 2e-12 * np.eye(3)
    k = upscale.check_tensors(field).reshape(-1, 3, 3)  # the old formula, of the checked copy
    assert np.array_equal(upscale.harmonic_mean(field), np.linalg.inv(np.linalg.inv(k).mean(axis=0)))


def test_a_grey_level_of_extreme_grey_values_agrees_with_segment():
    from multiscale.voxel.image import grey_level, segment

    grey = np.array([-1.5e308, 1.5e308])[np.random.default_rng(0).integers(0, 2, (4, 4, 4))]
    for solid in ("above", "below"):
        level = grey_level(grey, 0.0, solid)
        assert np.array_equal(level > 0, ~segment(grey, 0.0, solid)) and set(np.abs(level).ravel()) == {0.5}


def test_a_segment_refuses_an_empty_image_as_grey_level_does():
    from multiscale.voxel.image import grey_level, segment

    empty = np.zeros((0, 2, 2))
    assert refused(lambda: segment(empty, 0.5), "image: empty") == refused(lambda: grey_level(empty, 0.5), "Hint")


def test_a_synthetic_rock_refuses_grains_too_large_for_the_porosity_asked():
    from multiscale.voxel.image import synthetic_rock

    refused(lambda: synthetic_rock((8, 8, 8), grain_radius=1e6), "grain_radius = 1000000.0",
            "pore fraction of 0, not the 0.25 asked", "Hint")
    rock = synthetic_rock((16, 16, 16), porosity=0.3, grain_radius=3.0)
    assert 0.25 < (rock == 50).mean() <= 0.3


def test_a_run_cases_refuses_a_repeated_case_and_hints_at_an_unknown_one(monkeypatch):
    from multiscale.errors import PipelineError

    ran = []
    monkeypatch.setattr(validation, "cases", lambda: {"euler_torus": lambda: ran.append(1), "slit": None})
    refused(lambda: validation.run_cases(["euler_torus", "euler_torus"]), "'euler_torus' is named 2 times", "Hint",
            kind=PipelineError)
    refused(lambda: validation.run_cases(["euler_toru"]), "unknown case 'euler_toru'", "did you mean 'euler_torus'",
            kind=PipelineError)
    refused(lambda: validation.run_cases(["nope"]), "unknown case 'nope'", "Hint: leave --cases out",
            kind=PipelineError)
    assert ran == []
