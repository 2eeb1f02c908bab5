"""Bad and unusual input to the Python API, the cases an API sweep found: each bad one ends in one
one-line ValueError (of the module's kind) naming the argument, never an AttributeError, TypeError,
KeyError or ZeroDivisionError from deep inside, a raw numpy or matplotlib message, a NaN result or a
silent conversion; the unusual valid ones give the right value."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest

from multiscale import lbm, upscale, validation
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
    field = (field + field.transpose(0, 1, 2, 4, 3)) / 2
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
