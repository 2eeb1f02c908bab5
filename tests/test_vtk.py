"""ParaView files of the DEM snapshots, read back with VTK's own XML reader (python3-vtk9)."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

from multiscale import scene
from multiscale.dem.data import Contacts, Particles
from multiscale.dem.io import read_contacts, read_particles
from multiscale.dem.stage import import_dumps
from multiscale.dem.vtk import coordination, write_vtk_contacts, write_vtk_particles

from conftest import ROOT

DATA = ROOT / "scenes" / "data"


def read_vtp(path):
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    assert reader.GetErrorCode() == 0, path
    return reader.GetOutput()


def arrays(data):
    return {data.GetArrayName(k): vtk_to_numpy(data.GetArray(k)) for k in range(data.GetNumberOfArrays())}


@pytest.fixture(scope="module")
def sheared():
    particles = read_particles(DATA / "sheared_12_particles.dump.gz")
    return particles, read_contacts(DATA / "sheared_12_contacts.dump.gz", particles)


def test_particles_round_trip_every_array_bit_for_bit(tmp_path, sheared):
    particles, contacts = sheared
    write_vtk_particles(tmp_path / "p.vtp", particles, contacts)
    poly = read_vtp(tmp_path / "p.vtp")
    assert poly.GetNumberOfPoints() == particles.n and poly.GetNumberOfVerts() == particles.n
    np.testing.assert_array_equal(vtk_to_numpy(poly.GetPoints().GetData()), particles.x)
    got = arrays(poly.GetPointData())
    expected = {"id": particles.ids, "radius": particles.radius, "velocity": particles.v,
                "angular_velocity": particles.omega, "rotation": particles.rotation,
                "rotation_magnitude": np.linalg.norm(particles.rotation, axis=1),
                "coordination": coordination(particles, contacts)}
    assert set(got) == set(expected)
    for name, values in expected.items():
        np.testing.assert_array_equal(got[name], values, err_msg=name)
    # every loaded contact counted at both grains: the mean is twice contacts per grain
    loaded = int((contacts.normal_force() > 0).sum())
    assert got["coordination"].sum() == 2 * loaded and 3 < got["coordination"].mean() < 12


def test_contacts_are_lines_between_centres_with_their_forces(tmp_path, sheared):
    particles, contacts = sheared
    write_vtk_contacts(tmp_path / "c.vtp", particles, contacts)
    poly = read_vtp(tmp_path / "c.vtp")
    assert poly.GetNumberOfLines() == contacts.m
    points = vtk_to_numpy(poly.GetPoints().GetData())
    ends = vtk_to_numpy(poly.GetLines().GetConnectivityArray()).reshape(-1, 2)
    # each line runs from grain i along the branch vector (to j, or to j's periodic image)
    np.testing.assert_allclose(points[ends[:, 0]], particles.x[contacts.i], rtol=0, atol=0)
    np.testing.assert_allclose(points[ends[:, 1]] - points[ends[:, 0]], contacts.branch, rtol=0, atol=1e-15)
    cells = arrays(poly.GetCellData())
    np.testing.assert_array_equal(cells["normal_force"], contacts.normal_force())
    np.testing.assert_array_equal(cells["force"], contacts.force)
    np.testing.assert_array_equal(cells["id_i"], particles.ids[contacts.i])
    # the normal vector is the force's projection on the branch: its length is |fn|, the rest tangential
    np.testing.assert_allclose(np.linalg.norm(cells["normal_force_vector"], axis=1), np.abs(contacts.normal_force()),
                               rtol=1e-12)
    tangential = contacts.force - cells["normal_force_vector"]
    np.testing.assert_allclose(np.einsum("ij,ij->i", tangential, contacts.branch), 0,
                               atol=1e-9 * np.abs(contacts.force).max() * np.abs(contacts.branch).max())


def test_a_periodic_contact_ends_at_the_image_not_across_the_box(tmp_path):
    # two grains 0.1 apart through the periodic x face of a box 1 long: the line is 0.1 long
    particles = Particles.from_spheres([[0.05, 0.5, 0.5], [0.95, 0.5, 0.5]], [0.06, 0.06], [0, 0, 0], [1, 1, 1])
    contacts = Contacts(i=[0], j=[1], force=[[1.0, 0.0, 0.0]], branch=[[-0.1, 0.0, 0.0]], periodic=[True])
    write_vtk_contacts(tmp_path / "c.vtp", particles, contacts)
    poly = read_vtp(tmp_path / "c.vtp")
    points = vtk_to_numpy(poly.GetPoints().GetData())
    ends = vtk_to_numpy(poly.GetLines().GetConnectivityArray())
    np.testing.assert_allclose(points[ends], [[0.05, 0.5, 0.5], [-0.05, 0.5, 0.5]], atol=1e-15)
    # force +x on i, branch -x: compression of 1 N, the normal vector is the whole force
    cells = arrays(poly.GetCellData())
    assert cells["normal_force"][0] == 1.0 and cells["periodic"][0] == 1
    np.testing.assert_allclose(cells["normal_force_vector"][0], [1.0, 0.0, 0.0])


def test_dump_stage_writes_the_time_series(tmp_path):
    s = scene.load(ROOT / "scenes" / "from_dump.toml")
    import_dumps(s, tmp_path)
    for name in ("particles", "contacts"):
        root = ET.parse(tmp_path / f"{name}.pvd").getroot()
        sets = root.find("Collection").findall("DataSet")
        assert [float(d.get("timestep")) for d in sets] == list(s.source.strains)  # time = shear strain
        for d in sets:
            assert read_vtp(tmp_path / d.get("file")).GetNumberOfPoints() >= 1500
    assert "coordination" in arrays(read_vtp(tmp_path / "snap_12" / "particles.vtp").GetPointData())
