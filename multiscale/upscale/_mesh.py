"""The gmsh box mesh of the upscaling: tetrahedra aligned with the unit cells, tagged faces."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["FACE_TAGS", "box_mesh"]

#: Facet tag of each box face: (axis, high side) -> tag.
FACE_TAGS = {(0, 0): 1, (0, 1): 2, (1, 0): 3, (1, 1): 4, (2, 0): 5, (2, 1): 6}


def _face_key(com: np.ndarray, lengths: np.ndarray) -> tuple[int, int]:
    """(axis, high side) of the box face whose centre of mass is ``com``."""
    rel = com / lengths
    axis = int(np.argmin(np.minimum(np.abs(rel), np.abs(rel - 1))))
    high = int(abs(rel[axis] - 1) < 1e-6)
    return axis, high


def _set_periodic(surfaces: dict, lengths: np.ndarray) -> None:
    """Make gmsh mesh each high face as the translate of its low face (matching periodic facets)."""
    import gmsh

    for axis in range(3):
        shift = np.eye(4)
        shift[axis, 3] = lengths[axis]
        gmsh.model.mesh.setPeriodic(2, [surfaces[(axis, 1)]], [surfaces[(axis, 0)]], shift.ravel().tolist())


def box_mesh(cells: tuple, cell_size: np.ndarray, refine: int, comm: Any, periodic: bool = False):
    """Structured tetrahedral mesh of the box of ``cells`` unit cells, distributed over ``comm``.

    Parameters
    ----------
    cells : (3,) tuple of int
        Unit cells per axis.
    cell_size : ndarray (3,)
        Unit-cell edge lengths [m].
    refine : int
        Mesh edges per unit-cell edge (every small cube is split into 6 tetrahedra by gmsh's
        transfinite meshing, so every unit cell is a union of whole elements).
    comm : mpi4py communicator
        Rank 0 meshes; the mesh is distributed over all ranks. Collective.
    periodic : bool
        Mesh each high face as the translate of the opposite low face (gmsh ``setPeriodic``), so
        that periodic constraints can pair the facets one to one.

    Returns
    -------
    mesh : dolfinx.mesh.Mesh
    facet_tags : dolfinx.mesh.MeshTags
        The six faces, tagged by :data:`FACE_TAGS`.
    lengths : ndarray (3,)
        Box edge lengths [m].
    """
    import gmsh
    from dolfinx.io import gmshio

    lengths = np.asarray(cells) * cell_size
    # gmsh's OpenCASCADE kernel works to an absolute tolerance (1e-7 m; it failed on cells of 1e-7 m):
    # mesh a box whose shortest edge is within a factor 1.5 of 1, then scale the coordinates back by
    # that power of two (exact in binary floating point)
    scale = 2.0 ** np.round(np.log2(lengths.min()))
    unit = lengths / scale
    if comm.rank == 0:
        gmsh.initialize(readConfigFiles=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("specimen")
        box = gmsh.model.occ.addBox(0, 0, 0, *unit)
        gmsh.model.occ.synchronize()
        for dim, tag in gmsh.model.getEntities(1):
            lo = np.array(gmsh.model.getBoundingBox(dim, tag)[:3])
            hi = np.array(gmsh.model.getBoundingBox(dim, tag)[3:])
            axis = int(np.argmax(hi - lo))
            gmsh.model.mesh.setTransfiniteCurve(tag, cells[axis] * refine + 1)
        for dim, tag in gmsh.model.getEntities(2):
            gmsh.model.mesh.setTransfiniteSurface(tag)
        gmsh.model.mesh.setTransfiniteVolume(box)
        gmsh.model.addPhysicalGroup(3, [box], 1)
        surfaces = {}
        for dim, tag in gmsh.model.getEntities(2):
            key = _face_key(np.array(gmsh.model.occ.getCenterOfMass(dim, tag)), unit)
            gmsh.model.addPhysicalGroup(2, [tag], FACE_TAGS[key])
            surfaces[key] = tag
        if periodic:
            _set_periodic(surfaces, unit)
        gmsh.model.mesh.generate(3)
    try:
        mesh, _, facet_tags = gmshio.model_to_mesh(gmsh.model, comm, 0, gdim=3)
    finally:
        if comm.rank == 0:
            gmsh.finalize()
    mesh.geometry.x[:] *= scale
    return mesh, facet_tags, lengths
