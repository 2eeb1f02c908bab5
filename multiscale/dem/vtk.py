"""ParaView files of the DEM snapshots: binary VTK XML PolyData (``.vtp``) and ``.pvd`` time series.

* ``particles.vtp``: one vertex per grain with point data ``id``, ``radius`` [m], ``velocity``
  [m/s], ``angular_velocity`` [rad/s], ``rotation`` (accumulated rotation vector [rad]),
  ``rotation_magnitude`` [rad] and ``coordination`` (contacts carrying a compressive normal force;
  only when the contacts are known).
* ``contacts.vtp``: one line per contact between the two grain centres (across a periodic face,
  from grain ``i`` to the periodic image of ``j``), with cell data ``normal_force`` [N]
  (compressive > 0), ``normal_force_vector`` [N] (that force along the branch, acting on ``i``),
  ``force`` [N] (the whole contact force on ``i``) and ``id_i``, ``id_j``.
* ``particles.pvd`` / ``contacts.pvd``: the snapshots as one time series, the time being the shear
  strain (ParaView's time slider then reads in strain).

The data are little-endian raw binary in an appended block (VTK's ``header_type="UInt64"``),
read by ``vtkXMLPolyDataReader`` and ParaView with every array shown. Files are written
atomically (:mod:`multiscale.atomic`).

References
----------
VTK file formats, "XML File Formats", https://docs.vtk.org/en/latest/design_documents/VTKFileFormats.html
"""

from __future__ import annotations

import io
import struct
from pathlib import Path
from typing import Sequence

import numpy as np

from multiscale.atomic import write_bytes_atomic, write_text_atomic
from multiscale.dem.data import Contacts, Particles

__all__ = ["write_vtk_particles", "write_vtk_contacts", "write_pvd", "write_snapshot_vtk", "write_series",
           "coordination"]

_TYPES = {np.dtype("float64"): "Float64", np.dtype("int64"): "Int64", np.dtype("uint8"): "UInt8"}


def coordination(particles: Particles, contacts: Contacts) -> np.ndarray:
    """Number of contacts (N,) of each grain that carry a compressive normal force.

    Parameters
    ----------
    particles : Particles
        The grains (only their count is used).
    contacts : Contacts
        Each contact listed once; both its grains count it.

    Returns
    -------
    (N,) int64 ndarray
        Contacts with :meth:`Contacts.normal_force` > 0 [N] per grain.

    Examples
    --------
    Grains 0-1 pressed together, grains 1-2 pulled apart:

    >>> from multiscale.dem.data import Contacts, Particles
    >>> p = Particles.from_spheres(np.zeros((3, 3)), [1e-3] * 3, [0, 0, 0], [1, 1, 1])
    >>> c = Contacts(i=[0, 1], j=[1, 2], force=[[0, 0, -1.0], [0, 0, 1.0]],
    ...              branch=[[0, 0, 2e-3], [0, 0, 2e-3]], periodic=[False, False])
    >>> coordination(p, c)
    array([1, 1, 0])
    """
    loaded = contacts.normal_force() > 0
    return (np.bincount(contacts.i[loaded], minlength=particles.n)
            + np.bincount(contacts.j[loaded], minlength=particles.n)).astype(np.int64)


def _polydata(n_points: int, points: np.ndarray, topology: str, connectivity: np.ndarray, offsets: np.ndarray,
              point_data: dict, cell_data: dict) -> bytes:
    """A ``.vtp`` document with every array in one appended raw block."""
    blocks: list[bytes] = []
    offset = 0

    def array(name: str, values: np.ndarray) -> str:
        nonlocal offset
        values = np.ascontiguousarray(values)
        values = values.astype(values.dtype.newbyteorder("<"), copy=False)
        components = 1 if values.ndim == 1 else values.shape[1]
        data = values.tobytes()
        blocks.append(struct.pack("<Q", len(data)) + data)
        tag = (f'<DataArray type="{_TYPES[values.dtype.newbyteorder("=")]}" Name="{name}" '
               f'NumberOfComponents="{components}" format="appended" offset="{offset}"/>')
        offset += 8 + len(data)
        return tag

    n_cells = len(offsets)
    xml = ['<?xml version="1.0"?>',
           '<VTKFile type="PolyData" version="1.0" byte_order="LittleEndian" header_type="UInt64">',
           "<PolyData>",
           f'<Piece NumberOfPoints="{n_points}" NumberOfVerts="{n_cells if topology == "Verts" else 0}" '
           f'NumberOfLines="{n_cells if topology == "Lines" else 0}" NumberOfStrips="0" NumberOfPolys="0">',
           "<PointData>", *(array(k, v) for k, v in point_data.items()), "</PointData>",
           "<CellData>", *(array(k, v) for k, v in cell_data.items()), "</CellData>",
           "<Points>", array("Points", points), "</Points>",
           f"<{topology}>", array("connectivity", connectivity), array("offsets", offsets), f"</{topology}>",
           "</Piece>", "</PolyData>"]
    out = io.BytesIO()
    out.write(("\n".join(xml) + '\n<AppendedData encoding="raw">\n_').encode())
    for block in blocks:
        out.write(block)
    out.write(b"\n</AppendedData>\n</VTKFile>\n")
    return out.getvalue()


def write_vtk_particles(path: str | Path, particles: Particles, contacts: Contacts | None = None) -> None:
    """Write the grains of one snapshot as binary VTK XML PolyData (``.vtp``), one vertex each.

    Parameters
    ----------
    path : str or Path
        Destination, conventionally ``snap_<strain %>/particles.vtp``.
    particles : Particles
    contacts : Contacts, optional
        Adds the ``coordination`` array (loaded contacts per grain).
    """
    n = particles.n
    point_data = {"id": particles.ids, "radius": particles.radius, "velocity": particles.v,
                  "angular_velocity": particles.omega, "rotation": particles.rotation,
                  "rotation_magnitude": np.linalg.norm(particles.rotation, axis=1)}
    if contacts is not None:
        point_data["coordination"] = coordination(particles, contacts)
    index = np.arange(n, dtype=np.int64)
    write_bytes_atomic(Path(path), _polydata(n, particles.x, "Verts", index, index + 1, point_data, {}))


def write_vtk_contacts(path: str | Path, particles: Particles, contacts: Contacts) -> None:
    """Write the contacts of one snapshot as binary VTK XML PolyData lines between grain centres.

    Parameters
    ----------
    path : str or Path
        Destination, conventionally ``snap_<strain %>/contacts.vtp``.
    particles, contacts : Particles, Contacts
        Contact ``k`` joins ``particles.x[i]`` and ``particles.x[i] + branch`` (the centre of ``j``,
        or its periodic image when the contact crosses a periodic face: an extra point).
    """
    n, m = particles.n, contacts.m
    crossing = np.flatnonzero(contacts.periodic)
    images = particles.x[contacts.i[crossing]] + contacts.branch[crossing]
    end = contacts.j.copy()
    end[crossing] = n + np.arange(len(crossing))
    connectivity = np.column_stack([contacts.i, end]).ravel().astype(np.int64)
    fn = contacts.normal_force()
    length = np.linalg.norm(contacts.branch, axis=1)
    unit = np.divide(contacts.branch, length[:, None], out=np.zeros_like(contacts.branch), where=length[:, None] > 0)
    cell_data = {"normal_force": fn, "normal_force_vector": -fn[:, None] * unit, "force": contacts.force,
                 "id_i": particles.ids[contacts.i], "id_j": particles.ids[contacts.j],
                 "periodic": contacts.periodic.astype(np.uint8)}
    points = np.concatenate([particles.x, images]) if len(crossing) else particles.x
    offsets = 2 * np.arange(1, m + 1, dtype=np.int64)
    ids = np.concatenate([particles.ids, particles.ids[contacts.j[crossing]]])  # an image point is grain j
    write_bytes_atomic(Path(path), _polydata(len(points), points, "Lines", connectivity, offsets, {"id": ids},
                                             cell_data))


def write_pvd(path: str | Path, files: Sequence[tuple[float, str]]) -> None:
    """Write a ParaView collection (``.pvd``): one dataset per ``(time, file)``, files relative to ``path``.

    Parameters
    ----------
    path : str or Path
        E.g. ``dem/particles.pvd``.
    files : sequence of (float, str)
        Time (the shear strain of the snapshot) and the file's path relative to the ``.pvd``.
    """
    rows = "\n".join(f'    <DataSet timestep="{t!r}" group="" part="0" file="{f}"/>' for t, f in files)
    write_text_atomic(Path(path), '<?xml version="1.0"?>\n<VTKFile type="Collection" version="1.0" '
                                  f'byte_order="LittleEndian">\n  <Collection>\n{rows}\n  </Collection>\n</VTKFile>\n')


def write_snapshot_vtk(folder: str | Path, particles: Particles, contacts: Contacts | None) -> None:
    """``folder/particles.vtp`` and, with contacts, ``folder/contacts.vtp`` of one snapshot.

    Parameters
    ----------
    folder : str or Path
        The snapshot folder (existing), conventionally ``snap_<strain %>``.
    particles : Particles
        The grains.
    contacts : Contacts or None
        The contacts; ``None`` writes the grains alone (without ``coordination``).
    """
    folder = Path(folder)
    write_vtk_particles(folder / "particles.vtp", particles, contacts)
    if contacts is not None:
        write_vtk_contacts(folder / "contacts.vtp", particles, contacts)


def write_series(out: str | Path, snapshots: Sequence[tuple[float, Path]]) -> None:
    """``out/particles.pvd`` (and ``out/contacts.pvd`` when every snapshot has contacts) over the
    snapshot folders ``(shear strain, folder)`` written by :func:`write_snapshot_vtk`.

    Parameters
    ----------
    out : str or Path
        The stage's folder, holding the snapshot folders.
    snapshots : sequence of (float, Path)
        Shear strain [-] (the series' time) and folder of each snapshot, inside ``out``.
    """
    out = Path(out)
    for name in ("particles", "contacts"):
        files = [(strain, Path(folder).relative_to(out) / f"{name}.vtp") for strain, folder in snapshots]
        if files and all((out / f).is_file() for _, f in files):
            write_pvd(out / f"{name}.pvd", [(t, f.as_posix()) for t, f in files])
