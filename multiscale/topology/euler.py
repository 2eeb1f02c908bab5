"""Euler-Poincare characteristic of binary 3-D images (paper eq. 11)."""

from __future__ import annotations

import numbers

import numpy as np

from multiscale._checks import is_binary, ndarray
from multiscale.topology import _kernels

__all__ = ["euler_characteristic", "euler_lut"]


def _bits(config: int) -> np.ndarray:
    """The 2x2x2 window of ``config`` as a bool array indexed ``[dx, dy, dz]``."""
    return np.array([[[bool(config >> (dx + 2 * dy + 4 * dz) & 1) for dz in (0, 1)] for dy in (0, 1)]
                     for dx in (0, 1)])


def _connectivity(connectivity) -> int:
    """``connectivity`` as the int 6 or 26 (a 0-d array or 26.0 too), or the one-line ValueError."""
    if isinstance(connectivity, np.ndarray) and connectivity.ndim == 0:
        connectivity = connectivity.item()
    # a list or an array would make ``in`` compare elementwise (or fail), not refuse
    if isinstance(connectivity, (bool, np.bool_)) or not isinstance(connectivity, numbers.Real) \
            or connectivity not in (6, 26):
        raise ValueError(f"connectivity = {connectivity!r}: must be 6 or 26 (face or full 3-D neighbourhood)")
    return int(connectivity)


def euler_lut(connectivity: int) -> np.ndarray:
    """Contribution to chi of one 2x2x2 window, for each of its 256 configurations.

    Each window is anchored at one lattice point and owns the cells of the cubical
    complex that start there, so that summing over all windows counts every cell once.

    * 26-connectivity: the foreground is the union of *closed* unit cubes. The window's
      centre point counts when any of its 8 voxels is set; the edge, face and cube that
      leave it towards +x/+y/+z count when any voxel around them is set.
    * 6-connectivity: the complex whose vertices are the foreground voxels, edges are
      face-adjacent pairs, squares are 2x2 blocks and cubes are 2x2x2 blocks, all set.
      The window owns the voxel at its (0,0,0) corner and the cells spanned from it.

    chi = vertices - edges + faces - cubes in both cases.

    Parameters
    ----------
    connectivity : {6, 26}
        Foreground neighbourhood: 6 (faces) or 26 (faces, edges and corners).

    Returns
    -------
    ndarray of int64, shape (256,)
        The contribution of configuration ``c``, whose voxel ``[dx, dy, dz]`` is set when bit
        ``dx + 2 dy + 4 dz`` of ``c`` is.

    Raises
    ------
    ValueError
        A connectivity other than 6 or 26.

    Examples
    --------
    A window with its (0,0,0) voxel alone counts one vertex; a full window owns a vertex, three
    edges, three faces and a cube (1 - 3 + 3 - 1 = 0):

    >>> lut = euler_lut(26)
    >>> lut.shape, int(lut[0]), int(lut[1]), int(lut[255])
    ((256,), 0, 1, 0)
    """
    connectivity = _connectivity(connectivity)
    lut = np.zeros(256, dtype=np.int64)
    for config in range(256):
        w = _bits(config)
        if connectivity == 26:
            lut[config] = (int(w.any())
                           - int(w[1].any()) - int(w[:, 1].any()) - int(w[:, :, 1].any())
                           + int(w[1, 1].any()) + int(w[1, :, 1].any()) + int(w[:, 1, 1].any())
                           - int(w[1, 1, 1]))
        else:
            o = w[0, 0, 0]
            lut[config] = (int(o)
                           - int(o and w[1, 0, 0]) - int(o and w[0, 1, 0]) - int(o and w[0, 0, 1])
                           + int(w[:, :, 0].all()) + int(w[:, 0, :].all()) + int(w[0, :, :].all())
                           - int(w.all()))
    return lut


_LUTS = {c: euler_lut(c) for c in (6, 26)}


def euler_characteristic(image: np.ndarray, connectivity: int = 26) -> int:
    """Euler-Poincare characteristic chi = N - C + H of the foreground of a 3-D image.

    N counts connected components, C tunnels (independent loops) and H cavities
    (background enclosed by foreground), as in the paper's eq. (11).  The image
    is treated as an isolated box: it is padded by one voxel of background, so a
    pore touching the cell face is closed there and background outside the cell
    counts as one connected outside.  The background takes the complementary
    connectivity (26 for a 6-connected foreground, 6 for a 26-connected one).

    Parameters
    ----------
    image : ndarray of bool, 3-D
        Foreground mask; for the pore space pass ``~solid``.
    connectivity : {6, 26}
        Foreground neighbourhood: 6 (faces) or 26 (faces, edges and corners).

    Returns
    -------
    int
        chi of the foreground (dimensionless).

    Raises
    ------
    ValueError
        An image that is not 3-D or not binary, or a connectivity other than 6 or 26.

    References
    ----------
    Ohser, J. and Muecklich, F. (2000), Statistical Analysis of Microstructures in
    Materials Science, Wiley, ch. 4 (counting on the cubic lattice);
    Vogel, H.-J. (2002), Topological characterization of porous media, in Morphology of
    Condensed Matter, Springer, pp. 75-92.

    Examples
    --------
    One voxel is one component (chi = 1); a cube with an enclosed cavity has chi = 1 + 1 = 2; a
    ring of 8 voxels around a hole has one tunnel (chi = 1 - 1 = 0):

    >>> voxel = np.ones((1, 1, 1), bool)
    >>> euler_characteristic(voxel)
    1
    >>> hollow = np.ones((3, 3, 3), bool)
    >>> hollow[1, 1, 1] = False
    >>> euler_characteristic(hollow, 6)
    2
    >>> ring = np.ones((3, 3, 1), bool)
    >>> ring[1, 1, 0] = False
    >>> euler_characteristic(ring, 6), euler_characteristic(ring, 26)
    (0, 0)

    Two voxels that share only a corner are one component with 26-connectivity, two with 6:

    >>> corner = np.zeros((2, 2, 2), bool)
    >>> corner[0, 0, 0] = corner[1, 1, 1] = True
    >>> euler_characteristic(corner, 26), euler_characteristic(corner, 6)
    (1, 2)
    """
    image = ndarray("image", image, "a 3-D binary image", "pass a bool array, e.g. ~solid")
    if image.ndim != 3:
        raise ValueError(f"image: must be 3-D, got {image.ndim}-D with shape {image.shape}")
    if image.dtype != np.bool_:
        if not is_binary(image):
            raise ValueError(f"image: must be binary (bool or 0/1), got values of dtype {image.dtype}")
        image = image.astype(np.bool_)
    return int(_kernels.euler_sum(np.ascontiguousarray(image), _LUTS[_connectivity(connectivity)]))
