"""ParaView output of :mod:`multiscale.lbm`: :func:`write_vtk`."""

from __future__ import annotations

import numpy as np

from multiscale._checks import brief, output_file, point3
from multiscale.atomic import write_atomic
from multiscale.lbm._solver import _check_mask, _check_velocity, _check_voxel_size

__all__ = ["write_vtk"]

#: Name of the vector field in the VTK file: velocity per unit driving gradient, u mu / G [m^2].
FIELD = "velocity_per_gradient"


def write_vtk(path, solid: np.ndarray, velocity: np.ndarray, voxel_size: float, origin=(0.0, 0.0, 0.0),
              title: str = "") -> None:
    """Legacy-VTK image (ParaView) of the solid mask and one load case's velocity field.

    The vector field is ``velocity_per_gradient``: the velocity per unit driving gradient,
    u mu / G [m^2], as in :attr:`PermeabilityResult.velocity` (times G/mu [1/(m s)] it is the
    velocity in m/s for a pressure gradient G [Pa/m] and viscosity mu [Pa s]); its cell average
    is the permeability column. Written to a temporary name and renamed, so a reader never sees
    half a file.

    Parameters
    ----------
    path : str or Path
        Output ``.vtk`` file.
    solid : ndarray of bool (nx, ny, nz)
        Solid mask (bool, or 0/1 values), written as the ``solid`` scalar (0/1).
    velocity : ndarray (nx, ny, nz, 3)
        Velocity per unit gradient [m^2], finite.
    voxel_size : float
        Voxel edge [m]: the point spacing; points sit at the voxel centres.
    origin : array_like (3,)
        Lower corner [m] of the image in the frame it is shown in (the pipeline gives a unit cell's
        corner in the specimen, so that the file lies where the cell was cut from the grains'
        files): point (i, j, k) sits at ``origin + (i + 1/2, j + 1/2, k + 1/2) voxel_size``.
    title : str
        Said on the file's title line after the field's name and units (one line; with the field
        name at most 256 bytes in UTF-8, the legacy format's limit), e.g. the snapshot and load case.

    Raises
    ------
    ValueError
        ``path`` is not a file name in an existing folder one may write to (or is a folder), ``solid``
        is not a 3-D binary mask, ``velocity`` does not have the shape ``solid.shape + (3,)`` or
        holds values that are not finite real numbers, ``voxel_size`` is not a length in
        [1e-10, 10] m (as for :func:`permeability`), ``origin`` is not 3 finite numbers, or ``title``
        is not a string of one line that fits the title line.
    """
    output_file(path, "e.g. 'velocity.vtk'")
    solid = _check_mask(solid)
    velocity = _check_velocity(velocity, solid.shape)
    voxel_size = _check_voxel_size(voxel_size)
    corner = point3("origin", origin, "the image's lower corner [m]")
    head = f"multiscale lbm: {FIELD} = u mu / G [m^2]"
    room = 256 - len(head) - 2  # the legacy format's title line: 256 bytes with the field's name and "; "
    if not isinstance(title, str) or "\n" in title or "\r" in title or len(title.encode()) > room:
        raise ValueError(f"title = {brief(title)}: allowed a string of one line, at most {room} bytes in UTF-8 (the "
                         "VTK title line holds 256 with the field's name). Hint: shorten it")
    line = head + (f"; {title}" if title else "")
    nx, ny, nz = solid.shape
    centre = corner + voxel_size / 2
    header = (f"# vtk DataFile Version 3.0\n{line}\nBINARY\n"
              f"DATASET STRUCTURED_POINTS\nDIMENSIONS {nx} {ny} {nz}\nORIGIN {float(centre[0])!r} "
              f"{float(centre[1])!r} {float(centre[2])!r}\nSPACING {voxel_size} {voxel_size} {voxel_size}\nPOINT_DATA {solid.size}\n")

    def write(f) -> None:
        f.write(header.encode())
        # VTK points run x fastest: transpose the [x, y, z] arrays to z-major order
        f.write(b"SCALARS solid unsigned_char 1\nLOOKUP_TABLE default\n")
        f.write(np.ascontiguousarray(solid.transpose(2, 1, 0)).astype(np.uint8).tobytes())
        f.write(f"\nVECTORS {FIELD} double\n".encode())
        f.write(np.ascontiguousarray(velocity.transpose(2, 1, 0, 3)).astype(">f8").tobytes())
        f.write(b"\n")

    write_atomic(path, write)
