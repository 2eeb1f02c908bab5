"""Bad input to the Python API gets one named ValueError, not a traceback from numpy, Pillow or networkx,
a negative permeability or a silent acceptance (review_badinput.md, sections 5, 7, 8 and 9)."""

import os
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from multiscale import upscale
from multiscale.dem import read_contacts, read_particles
from multiscale.dem.data import Contacts
from multiscale.errors import InputDataError, SceneError
from multiscale.topology import contact_graph
from multiscale.topology.cheeger import MAX_GRAINS
from multiscale.voxel import MAX_VOXELS
from multiscale.voxel.image import read_image, synthetic_rock, write_tiff_stack


def one_line(excinfo, *fragments):
    """The message is one line holding every fragment (and a hint)."""
    message = str(excinfo.value)
    assert "\n" not in message, message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


def cells(*tensors):
    return np.stack([np.asarray(t, float) for t in tensors]).reshape(len(tensors), 1, 1, 3, 3)


# --------------------------------------------------------------------------- 1. negative permeabilities


@pytest.mark.parametrize("k, fragment", [
    (cells(-np.eye(3)), "negative eigenvalue -1 m^2 (no cell has a positive one)"),  # old: returned -I
    (cells(np.diag([1.0, -1.0, 1.0])), "negative eigenvalue -1 m^2 (-1 of the field's largest 1 m^2)"),  # indefinite
    (cells(np.eye(3) * 1e-12, np.diag([1e-12, -1e-13, 1e-12])), "cell (1, 0, 0) has a negative eigenvalue -1e-13"),
])
@pytest.mark.parametrize("function", [upscale.arithmetic_mean, upscale.averages_table])
def test_arithmetic_mean_refuses_negative_and_indefinite_tensors(function, k, fragment):
    with pytest.raises(ValueError) as excinfo:
        function(k)
    one_line(excinfo, "k_cells: ", fragment, "a permeability is never negative", "Hint: ")


@pytest.mark.parametrize("k", [cells(np.eye(3) * 1e-12, np.zeros((3, 3))), cells(np.zeros((3, 3))),
                               cells(np.eye(3) * 1e-12, np.diag([1e-12, -1e-26, 1e-12]))],  # round-off of a zero
                         ids=["a-zero-cell", "no-cell-percolates", "round-off"])
def test_arithmetic_mean_keeps_zero_tensors_and_its_values(k):
    assert np.allclose(upscale.arithmetic_mean(k), k.reshape(-1, 3, 3).mean(axis=0), rtol=0, atol=1e-30)
    assert float(upscale.arithmetic_mean(cells(np.eye(3), 4 * np.eye(3)))[0, 0]) == 2.5


@pytest.mark.parametrize("function", [upscale.harmonic_mean, upscale.geometric_mean])
def test_the_other_means_still_refuse_what_they_refused(function):
    with pytest.raises(ValueError, match=r"k_cells: cell \(0, 0, 0\) is not positive definite"):
        function(cells(np.diag([1.0, -1.0, 1.0])))


@pytest.mark.parametrize("k_eff, fragment", [
    (-np.eye(3) * 1e-12, "eigenvalues [-1e-12, -1e-12, -1e-12] m^2"),  # old: a row of -1.013 darcy
    (np.diag([1e-12, -1e-12, 1e-12]), "the smallest negative"),
])
def test_averages_table_refuses_a_negative_k_eff(k_eff, fragment):
    with pytest.raises(ValueError) as excinfo:
        upscale.averages_table(cells(np.eye(3) * 1e-12), k_eff=k_eff)
    one_line(excinfo, "k_eff = ", fragment, "allowed: a finite (3, 3) tensor [m^2] that is positive semi-definite",
             "Hint: pass UpscaleResult.k_eff")


def test_averages_table_keeps_a_zero_and_a_positive_k_eff():
    for k_eff in (np.zeros((3, 3)), np.eye(3) * 2e-12):
        row = upscale.averages_table(cells(np.eye(3) * 1e-12), k_eff=k_eff)[0]
        assert row["method"] == "fem" and row["k_m2"] == np.diag(k_eff).tolist()


@pytest.mark.parametrize("positive", ["no", 0, None, 1.0])
def test_check_tensors_takes_only_a_bool_for_positive(positive):
    with pytest.raises(ValueError) as excinfo:
        upscale.check_tensors(cells(np.eye(3)), positive=positive)
    one_line(excinfo, f"positive = {positive!r}: a {type(positive).__name__}; allowed: True or False", "Hint: ")


# --------------------------------------------------------------------------- 2. write_tiff_stack


IMAGE = np.arange(64, dtype=np.uint8).reshape(4, 4, 4)


@pytest.mark.parametrize("name, image, fragments", [
    ("a.tif", IMAGE[0], ["image = ", "shape (4, 4); allowed: a 3-D [x, y, z] array"]),  # old: IndexError
    ("a.tif", IMAGE[None], ["shape (1, 4, 4, 4)"]),
    ("a.tif", np.zeros((4, 4, 0), np.uint8), ["shape (4, 4, 0)", "at least one voxel per axis"]),  # old: IndexError
    ("a.tif", np.zeros((4, 4, 4), complex), ["complex values (complex128)"]),  # old: Pillow's TypeError
    ("a.tif", np.zeros((4, 4, 4), object), ["elements of type object"]),
    ("a.tif", np.full((4, 4, 4), "a"), ["elements of type <U1"]),
    ("a.tif", np.full((4, 4, 4), np.nan), ["64 of 64 voxels are NaN or infinite"]),  # old: an all-NaN TIFF
    ("a.tif", np.where(IMAGE > 3, 1.0, np.inf), ["4 of 64 voxels are NaN or infinite"]),
    ("a.tif", IMAGE.astype(np.int64), ["elements of int64; allowed: bool, uint8"]),  # old: Pillow's TypeError
    ("a.tif", IMAGE.astype(np.float16), ["elements of float16"]),
    ("missing/a.tif", IMAGE, ["path = ", "missing' does not exist"]),  # old: Pillow's FileNotFoundError
    ("a.png", IMAGE, ["path = 'a.png': allowed: a file name ending in .tif or .tiff"]),  # old: wrote a PNG
    ("", IMAGE, ["path = '': an empty file name"]),
])
def test_write_tiff_stack_refuses_before_pillow(tmp_path, monkeypatch, name, image, fragments):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ValueError) as excinfo:
        write_tiff_stack(name, image)
    one_line(excinfo, *fragments, "Hint: ")
    assert not any(tmp_path.iterdir())  # nothing written


def test_write_tiff_stack_refuses_a_folder_and_still_writes_what_it_wrote(tmp_path):
    (tmp_path / "d.tif").mkdir()
    with pytest.raises(ValueError, match=r"path = '.*d.tif': a folder"):
        write_tiff_stack(tmp_path / "d.tif", IMAGE)
    for dtype in (np.uint8, np.uint16, np.float32, bool):
        write_tiff_stack(tmp_path / "a.TIFF", (IMAGE % 2).astype(dtype), voxel_size=2e-6)
        assert np.array_equal(read_image(tmp_path / "a.TIFF"), (IMAGE % 2).astype(dtype))


# --------------------------------------------------------------------------- 3. read_image .raw shape


@pytest.mark.parametrize("shape", [(-32, -32, 32), (32.0, 32, 32), (True, 32, 32), (0, 32, 32), (32, 32),
                                   (32, 32, 32, 1), 32, "32x32x32"])
def test_read_image_refuses_a_raw_shape_of_no_positive_ints(tmp_path, shape):
    np.zeros(32**3, np.uint8).tofile(tmp_path / "rock.raw")  # the byte count "fits" (-32)(-32)(32)
    with pytest.raises(ValueError) as excinfo:
        read_image(tmp_path / "rock.raw", shape=shape)
    one_line(excinfo, f"shape = {shape!r}: allowed: 3 ints >= 1", "rock.raw", "Hint: ")
    assert read_image(tmp_path / "rock.raw", shape=(32, 32, np.int64(32))).shape == (32, 32, 32)


# --------------------------------------------------------------------------- 4. synthetic_rock size


@pytest.mark.parametrize("shape", [(10**6,) * 3, (2049, 2048, 2048), (2**40, 2**40, 2**40)])
def test_synthetic_rock_refuses_more_voxels_than_voxelize_makes(shape):
    assert int(np.prod(shape, dtype=object)) > MAX_VOXELS
    with pytest.raises(ValueError) as excinfo:  # old: numpy's MemoryError (888 PiB)
        synthetic_rock(shape)
    one_line(excinfo, f"shape = {shape!r}: ", f"allowed: at most {MAX_VOXELS:.3g}", "MAX_VOXELS", "Hint: ")


# --------------------------------------------------------------------------- 5. contact_graph n_particles


def three_grains():
    return Contacts(i=np.array([0, 1]), j=np.array([1, 2]), force=np.array([[-1.0, 0, 0], [-1.0, 0, 0]]),
                    branch=np.array([[1.0, 0, 0], [1.0, 0, 0]]), periodic=np.zeros(2, bool))


@pytest.mark.parametrize("n, fragment", [
    (10**12, "n_particles = 1000000000000: allowed: an int from 1 to 1e+08"),  # old: ran on, building nodes
    (MAX_GRAINS + 1, f"n_particles = {MAX_GRAINS + 1}: allowed"),
    (0, "n_particles = 0: must be an int >= 1"),
    (-1, "n_particles = -1: must be an int >= 1"),
    (True, "n_particles = True: must be an int >= 1"),
    (3.0, "n_particles = 3.0: must be an int >= 1"),
    ("3", "n_particles = '3': must be an int >= 1"),
    (2, "contacts: indices must lie in [0, 2)"),
])
def test_contact_graph_bounds_its_node_count(n, fragment):
    with pytest.raises(ValueError) as excinfo:
        contact_graph(three_grains(), n)
    one_line(excinfo, fragment)


def test_contact_graph_keeps_rattlers_beyond_the_largest_id():
    graph = contact_graph(three_grains(), np.int64(10))
    assert graph.number_of_nodes() == 10 and sorted(graph.edges) == [(0, 1), (1, 2)]


# --------------------------------------------------------------------------- 6. contacts listed twice


GRAINS = {1: (0.2, 0.5, 0.5), 2: (0.6, 0.5, 0.5), 3: (0.6, 0.9, 0.5)}


def box(periodic_x):
    return f"ITEM: BOX BOUNDS {'pp' if periodic_x else 'ff'} ff ff\n0 {0.8 if periodic_x else 1}\n0 1\n0 1\n"


def particle_dump(path, periodic_x=False):
    rows = "".join(f"{i} {x} {y} {z} 0.25\n" for i, (x, y, z) in GRAINS.items())
    path.write_text(f"ITEM: TIMESTEP\n700\nITEM: NUMBER OF ATOMS\n3\n{box(periodic_x)}ITEM: ATOMS id x y z radius\n"
                    f"{rows}")
    return path


def contact_dump(path, pairs, periodic_x=False, flags=None):
    """A 'pos id force' dump of the contacts ``pairs`` (id1, id2), the force on 1 pointing away from 2."""
    rows = ""
    for k, (a, b) in enumerate(pairs):
        force = np.subtract(GRAINS[a], GRAINS[b])
        rows += " ".join(map(str, [*GRAINS[a], *GRAINS[b], a, b, flags[k] if flags else 0, *force])) + "\n"
    names = " ".join(f"c_pairs[{k}]" for k in range(1, 13))
    path.write_text(f"ITEM: TIMESTEP\n700\nITEM: NUMBER OF ENTRIES\n{len(pairs)}\n{box(periodic_x)}ITEM: ENTRIES "
                    f"{names}\n{rows}")
    return path


@pytest.mark.parametrize("pairs, fragments", [
    ([(1, 2), (2, 3), (2, 1), (3, 2)], ["2 of 2 grain pairs are listed more than once", "(2 both as i-j and as j-i, 0",
                                        "e.g. ids 1 and 2 in entries 1 and 3"]),  # old: the stress doubled
    ([(1, 2), (2, 3), (2, 3)], ["1 of 2 grain pairs", "(0 both as i-j and as j-i, 1 as the same pair again)",
                                "e.g. ids 2 and 3 in entries 2 and 3"]),
])
def test_read_contacts_refuses_a_pair_listed_twice(tmp_path, pairs, fragments):
    particles = read_particles(particle_dump(tmp_path / "p.dump"))
    path = contact_dump(tmp_path / "c.dump", pairs)
    with pytest.raises(ValueError) as excinfo:
        read_contacts(path, particles)
    one_line(excinfo, str(path), *fragments, "at time step 700", "allowed: each contact once (the pair i-j, not "
             "also j-i)", "Hint: drop the repeated rows")
    # a scene names the dump by its key, as bad input (exit 2)
    from multiscale.dem.stage import _read_source

    scene = SimpleNamespace(resolve=Path)
    with pytest.raises(InputDataError) as excinfo:
        _read_source("source.contacts[0]", str(path), lambda p: read_contacts(p, particles, 700), scene)
    assert isinstance(excinfo.value, SceneError)
    one_line(excinfo, f"source.contacts[0] = {str(path)!r}: ", "listed more than once at time step 700")
    assert read_contacts(contact_dump(tmp_path / "ok.dump", pairs[:2]), particles).m == 2


def test_read_contacts_keeps_a_pair_that_touches_across_a_periodic_face_too(tmp_path):
    """In a box 0.8 wide (1.6 grain diameters), grains 1 (x = 0.2) and 2 (x = 0.6) touch directly and
    across the periodic face: LIGGGHTS lists both contacts (a cu = 3 specimen of test_dem does)."""
    particles = read_particles(particle_dump(tmp_path / "p.dump", periodic_x=True))
    path = contact_dump(tmp_path / "c.dump", [(1, 2), (2, 3), (2, 1)], periodic_x=True, flags=[0, 0, 1])
    assert read_contacts(path, particles).m == 3
    path = contact_dump(tmp_path / "c.dump", [(1, 2), (2, 3), (2, 1), (1, 2)], periodic_x=True, flags=[0, 0, 1, 0])
    with pytest.raises(ValueError, match=r"1 of 2 grain pairs are listed more than once at time step 700 \(1 both"):
        read_contacts(path, particles)  # three rows: more than the two contacts the pair can have


# --------------------------------------------------------------------------- 7. read_particles path and timestep


def test_read_particles_says_what_a_path_that_is_no_file_is(tmp_path):
    if os.path.exists("/dev/null"):
        with pytest.raises(ValueError) as excinfo:  # old: FileNotFoundError "not found"
            read_particles("/dev/null")
        one_line(excinfo, "/dev/null: exists but is a character device, not a regular file", "Hint: ")
    if hasattr(os, "mkfifo"):
        os.mkfifo(tmp_path / "pipe.dump")
        with pytest.raises(ValueError) as excinfo:  # refused before it is opened (a FIFO blocks its reader)
            read_particles(tmp_path / "pipe.dump")
        one_line(excinfo, "pipe.dump: exists but is a FIFO (named pipe), not a regular file")
    with pytest.raises(FileNotFoundError, match="not found"):
        read_particles(tmp_path / "missing.dump")


@pytest.mark.parametrize("timestep, kind", [("700", "str"), (700.0, "float"), (True, "bool"), (np.True_, "bool_"),
                                            ([700], "list")])
@pytest.mark.parametrize("reader", ["particles", "contacts"])
def test_a_timestep_that_is_no_int_is_named_by_its_type(tmp_path, reader, timestep, kind):
    particles = read_particles(particle_dump(tmp_path / "p.dump"), timestep=np.int64(700))
    path = contact_dump(tmp_path / "c.dump", [(1, 2)])
    with pytest.raises(ValueError) as excinfo:
        if reader == "particles":
            read_particles(tmp_path / "p.dump", timestep=timestep)
        else:
            read_contacts(path, particles, timestep)
    one_line(excinfo, f"timestep = {timestep!r}: a {kind}; allowed: an int", "Hint: ")


# --------------------------------------------------------------------------- 8. bools for ints


@pytest.mark.parametrize("refine", [True, False, np.True_])
def test_effective_permeability_refuses_a_bool_refine(refine):
    from mpi4py import MPI

    k = np.broadcast_to(np.eye(3) * 1e-12, (1, 1, 1, 3, 3)).copy()
    with pytest.raises(ValueError) as excinfo:  # old: True ran as refine 1
        upscale.effective_permeability(k, 0.01, refine=refine, comm=MPI.COMM_SELF)
    message = one_line(excinfo, f"refine = {refine!r}: a bool; must be an integer >= 1", "Hint: ")
    assert re.search(r"refine=2", message)
