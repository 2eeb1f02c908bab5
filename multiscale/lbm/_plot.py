"""Figures of :mod:`multiscale.lbm`: :func:`plot_streamlines` (a :class:`matplotlib.figure.Figure`,
no pyplot state, no backend switch)."""

from __future__ import annotations

import numpy as np

from multiscale._checks import brief, figure_path
from multiscale.lbm._solver import _check_mask, _check_velocity

__all__ = ["plot_streamlines"]


def _slice(ax, solid: np.ndarray, velocity: np.ndarray, speed: np.ndarray, normal: int, vmax: float):
    """One mid-slice normal to ``normal``: speed, solid in grey, in-plane streamlines; the image."""
    names = "xyz"
    a, b = [d for d in range(3) if d != normal]
    index = [slice(None)] * 3
    index[normal] = solid.shape[normal] // 2
    index = tuple(index)
    mag = np.ma.masked_where(solid[index], speed[index])
    image = ax.imshow(mag.T, origin="lower", cmap="viridis", vmin=0, vmax=vmax)
    ax.imshow(np.ma.masked_where(~solid[index], solid[index]).T, origin="lower", cmap="Greys", vmin=0,
              vmax=1.5, alpha=0.9)
    ua, ub = velocity[index][..., a].T, velocity[index][..., b].T
    if np.hypot(ua, ub).max() > 0:
        ax.streamplot(np.arange(solid.shape[a]), np.arange(solid.shape[b]), ua, ub, color="white",
                      density=1.0, linewidth=0.6, arrowsize=0.6)
    ax.set_title(f"{names[normal]} = mid-plane")
    ax.set_xlabel(f"{names[a]} [voxels]")
    ax.set_ylabel(f"{names[b]} [voxels]")
    return image


def plot_streamlines(path, solid: np.ndarray, velocity: np.ndarray, axis: int, title: str = "") -> None:
    """Velocity magnitude on three mid-slices with in-plane streamlines (like the paper's Fig. 4).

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

    Raises
    ------
    ValueError
        ``solid`` is not a 3-D binary mask, ``velocity`` does not have the shape ``solid.shape + (3,)``
        or holds values that are not finite real numbers, ``axis`` is not 0, 1 or 2, ``title``
        is not a string, or ``path`` is not a file name, names no format matplotlib writes or lies
        in a folder that does not exist.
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

    fig = Figure(figsize=(12, 4), dpi=120)
    figure_path(path, fig)
    speed = np.linalg.norm(velocity, axis=-1)
    vmax = float(speed.max()) or 1.0
    axes = fig.subplots(1, 3)
    images = [_slice(ax, solid, velocity, speed, normal, vmax) for ax, normal in zip(axes, range(3))]
    fig.colorbar(images[-1], ax=axes, shrink=0.8, label="|u| mu / G [m^2]")
    fig.suptitle(title or f"flow driven along {'xyz'[axis]}")
    fig.savefig(path)
