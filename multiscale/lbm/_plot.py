"""Figures of :mod:`multiscale.lbm`: :func:`plot_streamlines` (a :class:`matplotlib.figure.Figure`,
no pyplot state, no backend switch)."""

from __future__ import annotations

import numpy as np

from multiscale._checks import brief, figure_path, real_number
from multiscale.lbm._solver import _check_mask, _check_velocity

__all__ = ["plot_streamlines"]


def _slice(ax, solid: np.ndarray, velocity: np.ndarray, speed: np.ndarray, normal: int, axis: int, vmax: float,
           length: tuple[float, str] | None):
    """One mid-slice normal to ``normal``: speed, solid in grey, in-plane streamlines that end at the
    grains, its axes in voxels or in ``length`` (one voxel's length in a named unit); the image."""
    from matplotlib.ticker import MaxNLocator

    names = "xyz"
    a, b = [d for d in range(3) if d != normal]
    index = [slice(None)] * 3
    index[normal] = solid.shape[normal] // 2
    index = tuple(index)
    step, unit = length if length is not None else (1.0, "voxels")
    # the image's edges, voxel centres at (i + 1/2) voxels: a streamline's arrow may not widen them
    extent = (0.0, solid.shape[a] * step, 0.0, solid.shape[b] * step)
    mag = np.ma.masked_where(solid[index], speed[index])
    image = ax.imshow(mag.T, origin="lower", cmap="viridis", vmin=0, vmax=vmax, extent=extent)
    ax.imshow(np.ma.masked_where(~solid[index], solid[index]).T, origin="lower", cmap="Greys", vmin=0,
              vmax=1.5, alpha=0.9, extent=extent)
    # masked at solid voxels, so that no line is interpolated across a grain
    ua, ub = (np.ma.masked_where(solid[index].T, velocity[index][..., d].T) for d in (a, b))
    if np.ma.hypot(ua, ub).max() > 0:
        ax.streamplot((np.arange(solid.shape[a]) + 0.5) * step, (np.arange(solid.shape[b]) + 0.5) * step, ua, ub,
                      color="white", density=1.0, linewidth=0.6, arrowsize=0.6)
    ax.set_title(f"{names[normal]} = mid-plane" + (" (in-plane components only)" if normal == axis else ""),
                 fontsize=9)
    ax.set_xlabel(f"{names[a]} [{unit}]")
    ax.set_ylabel(f"{names[b]} [{unit}]")
    if length is None:
        for along in (ax.xaxis, ax.yaxis):
            along.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlim(*extent[:2])
    ax.set_ylim(*extent[2:])
    return image


def plot_streamlines(path, solid: np.ndarray, velocity: np.ndarray, axis: int, title: str = "", *,
                     vmax: float | None = None, length: tuple[float, str] | None = None) -> None:
    """Velocity magnitude on three mid-slices with in-plane streamlines (like the paper's Fig. 4).

    Streamlines end at solid voxels. The slice normal to ``axis`` shows the flow across the driving
    direction only (its in-plane components); its colour is the whole speed.

    Parameters
    ----------
    path : str or Path
        Output image (format from the suffix, e.g. ``.png``), in an existing folder.
    solid : ndarray of bool (nx, ny, nz)
        Solid mask (bool, or 0/1 values), drawn in grey.
    velocity : ndarray (nx, ny, nz, 3)
        Velocity per unit driving gradient [m^2] (:attr:`PermeabilityResult.velocity`).
    axis : int
        Direction of the driving force (0, 1, 2), for the default title.
    title : str
        Figure title (empty: "flow driven along" the axis).
    vmax : float, optional
        Top of the colour scale [m^2] (one value for figures to be compared); default the field's
        largest speed. Faster voxels show the top colour, and the colour bar's arrow says so.
    length : (float, str), optional
        The axes' unit: one voxel's edge in it and its name, e.g. ``(1 / 16, "d50")`` for 16 voxels
        per grain diameter or ``(0.01, "mm")`` for 10-um voxels; default voxels.

    Raises
    ------
    ValueError
        ``solid`` is not a 3-D binary mask, ``velocity`` does not have the shape ``solid.shape + (3,)``
        or holds values that are not finite real numbers, ``axis`` is not 0, 1 or 2, ``title``
        is not a string, ``vmax`` is not a finite number > 0, ``length`` is not a finite length > 0
        and a unit's name, or ``path`` is not a file name, names
        no format matplotlib writes or lies in a folder that does not exist.
    """
    from matplotlib.figure import Figure

    solid = _check_mask(solid)
    velocity = _check_velocity(velocity, solid.shape)
    if isinstance(axis, (bool, np.bool_)) or not isinstance(axis, (int, np.integer)) or axis not in (0, 1, 2):
        raise ValueError(f"axis = {brief(axis, 60)}: must be 0, 1 or 2 (an int: the direction of the driving force). "
                         "Hint: the key of PermeabilityResult.velocity the field came from")
    if not isinstance(title, str):
        raise ValueError(f"title = {brief(title, 60)}: must be a string, not {type(title).__name__}. Hint: \"\" for "
                         "the default title")
    if vmax is not None:
        vmax = real_number("vmax", vmax, "a finite speed > 0 [m^2]", "leave it out for the field's largest speed",
                           lambda v: v > 0)

    if length is not None:
        if not (isinstance(length, (tuple, list)) and len(length) == 2 and isinstance(length[1], str)
                and length[1].strip()):
            raise ValueError(f"length = {brief(length, 60)}: must be (one voxel's edge in the unit, the unit's name). "
                             "Hint: e.g. (1 / 16, 'd50'), or leave it out for voxels")
        length = (real_number("length[0]", length[0], "a finite length > 0 (one voxel's edge in the unit)",
                              "e.g. 1 / 16 for 16 voxels per d50", lambda v: v > 0), length[1].strip())
    fig = Figure(figsize=(13, 4.4), dpi=120, layout="constrained")
    figure_path(path, fig)
    speed = np.linalg.norm(velocity, axis=-1)
    top = vmax if vmax is not None else float(speed.max()) or 1.0
    axes = fig.subplots(1, 3)
    images = [_slice(ax, solid, velocity, speed, normal, axis, top, length) for ax, normal in zip(axes, range(3))]
    fig.colorbar(images[-1], ax=axes, shrink=0.85, extend="max" if speed.max() > top else "neither",
                 label="|u| mu / G [m^2] (G: the driving pressure gradient)")
    fig.suptitle(title or f"flow driven along {'xyz'[axis]}")
    fig.savefig(path)
