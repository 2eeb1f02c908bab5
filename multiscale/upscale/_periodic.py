"""Periodic constraints of the mixed RT1/DG0 space (dolfinx_mpc multi-point constraints).

dolfinx_mpc's ``create_periodic_constraint_*`` locate dofs by their coordinates, which a
Raviart-Thomas space does not have (its dofs are facet flux moments, not point values). The
constraint is therefore built here from the dofs themselves: each lowest-order RT dof belongs to
one facet, and on a facet of the face ``x_j = L_j`` it is tied to the dof of the facet of
``x_j = 0`` that it translates onto, u_s = (d_s / d_m) u_m, where d is the dof's value for the
uniform field e_j. The ratio (+1 or -1 on the periodic mesh) carries the facets' normal
orientations, so the normal flux density in +e_j is the same on both faces. Only flux dofs are
constrained; the pressure fluctuation in DG0 is periodic weakly, because its boundary terms cancel
between the paired faces.

References
----------
Dokken, J. S. et al., dolfinx_mpc: multi-point constraints for FEniCSx (version 0.5),
https://github.com/jorgensd/dolfinx_mpc.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from multiscale.upscale._mesh import FACE_TAGS

__all__ = ["periodic_constraint", "pressure_pin"]


def _axis_moments(flux_space, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """RT interpolants of e_axis and of e_axis x_c: dof values d (n,) and facet centroids (n, 3).

    On a facet normal to ``axis`` the dof of e_axis x_c is d times the facet centroid's x_c (the
    facet moment of a linear function), so the centroids come out without dof coordinates.
    """
    from dolfinx import fem

    g = fem.Function(flux_space)
    values = []
    for comp in (None, 0, 1, 2):
        def field(x: np.ndarray, comp=comp) -> np.ndarray:
            out = np.zeros((3, x.shape[1]))
            out[axis] = 1.0 if comp is None else x[comp]
            return out

        g.interpolate(field)
        values.append(g.x.array.copy())
    d = values[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        centroids = np.stack(values[1:], axis=1) / d[:, None]
    return d, centroids


def _owned_face_dofs(space, flux_space, facet_tags, axis: int, high: int):
    """The owned RT dofs of one face: (dofs in ``space``, dofs in ``flux_space``)."""
    from dolfinx import fem

    facets = facet_tags.find(FACE_TAGS[(axis, high)])
    parent, collapsed = fem.locate_dofs_topological((space.sub(0), flux_space), facet_tags.dim, facets)
    owned = parent < space.dofmap.index_map.size_local
    return parent[owned], collapsed[owned]


def _axis_pairs(space, flux_space, facet_tags, lengths: np.ndarray, axis: int, comm: Any):
    """Slaves (high face, local), masters (low face, global), coefficients and owners of one axis."""
    from scipy.spatial import cKDTree

    d, centroids = _axis_moments(flux_space, axis)
    imap = space.dofmap.index_map
    parent, collapsed = _owned_face_dofs(space, flux_space, facet_tags, axis, 0)
    mine = (centroids[collapsed], imap.local_to_global(parent.astype(np.int32)), d[collapsed])
    gathered = comm.allgather(mine)  # a face's dofs: small beside the volume
    master_x = np.concatenate([g[0] for g in gathered]).reshape(-1, 3)
    master_global = np.concatenate([g[1] for g in gathered]).astype(np.int64)
    master_d = np.concatenate([g[2] for g in gathered])
    master_rank = np.concatenate([np.full(len(g[1]), r, dtype=np.int32) for r, g in enumerate(gathered)])
    slaves, collapsed = _owned_face_dofs(space, flux_space, facet_tags, axis, 1)
    targets = centroids[collapsed].copy()
    targets[:, axis] -= lengths[axis]
    counts = comm.allreduce(np.array([len(slaves), len(parent)]))
    if counts[0] != counts[1]:
        raise RuntimeError(f"upscale: periodic faces normal to axis {axis} hold {counts[0]} and {counts[1]} flux "
                           "dofs; the mesh is not periodic")
    if not len(slaves):
        empty = np.zeros(0)
        return slaves.astype(np.int32), empty.astype(np.int64), empty, empty.astype(np.int32)
    distance, match = cKDTree(master_x).query(targets)
    if distance.max() > 1e-8 * lengths.max():
        raise RuntimeError(f"upscale: a facet of the face x_{axis} = L has no partner on x_{axis} = 0 "
                           f"(off by {distance.max():.3g} m); the mesh is not periodic")
    return slaves.astype(np.int32), master_global[match], d[collapsed] / master_d[match], master_rank[match]


def periodic_constraint(space, facet_tags, lengths: np.ndarray, comm: Any):
    """Multi-point constraint making the RT flux of ``space`` periodic on the box.

    Parameters
    ----------
    space : dolfinx.fem.FunctionSpace
        The mixed RT1 x DG0 space (flux first).
    facet_tags : dolfinx.mesh.MeshTags
        Box faces tagged by :data:`~multiscale.upscale._mesh.FACE_TAGS`, meshed periodically.
    lengths : ndarray (3,)
        Box edge lengths [m].
    comm : mpi4py communicator
        The mesh's communicator. Collective.

    Returns
    -------
    dolfinx_mpc.MultiPointConstraint
        Finalized; solve in its ``function_space`` and back-substitute.

    Raises
    ------
    RuntimeError
        When a high-face facet has no translated partner (a mesh that is not periodic).
    """
    import dolfinx_mpc
    from petsc4py import PETSc

    flux_space, _ = space.sub(0).collapse()
    parts = [_axis_pairs(space, flux_space, facet_tags, lengths, axis, comm) for axis in range(3)]
    slaves, masters, coeffs, owners = (np.concatenate(column) for column in zip(*parts))
    mpc = dolfinx_mpc.MultiPointConstraint(space)
    mpc.add_constraint(space, slaves.astype(np.int32), masters.astype(np.int64), coeffs.astype(PETSc.ScalarType),
                       owners.astype(np.int32), np.arange(len(slaves) + 1, dtype=np.int32))
    mpc.finalize()
    return mpc


def pressure_pin(space, comm: Any):
    """Dirichlet condition p = 0 on one DG0 dof: fixes the constant left free by periodicity.

    Parameters
    ----------
    space : dolfinx.fem.FunctionSpace
        The mixed RT1 x DG0 space (pressure second).
    comm : mpi4py communicator
        Collective: the lowest rank that owns a pressure dof pins its first one.

    Returns
    -------
    dolfinx.fem.DirichletBC
    """
    from dolfinx import fem
    from mpi4py import MPI

    pressure_space, parent = space.sub(1).collapse()
    parent = np.asarray(parent, dtype=np.int32)
    owned = np.flatnonzero(parent < space.dofmap.index_map.size_local).astype(np.int32)
    first = comm.allreduce(comm.rank if len(owned) else comm.size, op=MPI.MIN)
    pick = owned[:1] if comm.rank == first else owned[:0]
    return fem.dirichletbc(fem.Function(pressure_space), [parent[pick], pick], space.sub(1))
