"""Frozen data types of a DEM snapshot: :class:`Particles` and :class:`Contacts` (SI units)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = ["Particles", "Contacts"]


def _array(name: str, value, shape: tuple, dtype) -> np.ndarray:
    arr = np.ascontiguousarray(value, dtype=dtype)
    if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape)):
        raise ValueError(f"{name}: shape {arr.shape}, expected {tuple('N' if s is None else s for s in shape)}")
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: holds NaN or infinite values")
    arr.setflags(write=False)
    return arr


class _Arrays:
    """Base of the frozen array records: ``__post_init__`` converts and checks every field listed in the
    class's ``_spec`` (name, shape, dtype); N in a shape is the row count of the field named by ``_rows``
    (name, number of dimensions)."""

    _rows: ClassVar[tuple]
    _spec: ClassVar[tuple]

    def __post_init__(self) -> None:
        first = np.asarray(getattr(self, self._rows[0]))
        n = first.shape[0] if first.ndim == self._rows[1] else -1
        for name, shape, dtype in self._spec:
            shape = tuple(n if d == "N" else d for d in shape)
            object.__setattr__(self, name, _array(f"{type(self).__name__}.{name}", getattr(self, name), shape, dtype))
        self._check()

    def _check(self) -> None:
        """Checks beyond shapes and finiteness (none by default)."""


@dataclass(frozen=True)
class Particles(_Arrays):
    """Spherical grains of one snapshot.

    Attributes
    ----------
    ids : (N,) int64
        LIGGGHTS atom ids.
    x : (N, 3) float64
        Centres [m].
    radius : (N,) float64
        Radii [m].
    v, omega : (N, 3) float64
        Velocity [m/s] and angular velocity [rad/s].
    rotation : (N, 3) float64
        Accumulated rotation vector [rad].
    box_lo, box_hi : (3,) float64
        Specimen box [m]; a periodic axis repeats with period ``box_hi - box_lo``.
    periodic : (3,) bool
    """

    ids: np.ndarray
    x: np.ndarray
    radius: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    rotation: np.ndarray
    box_lo: np.ndarray
    box_hi: np.ndarray
    periodic: np.ndarray

    @classmethod
    def from_spheres(cls, x, radius, box_lo, box_hi, periodic=(True, True, False)) -> "Particles":
        """Grains at rest from centres and radii alone (ids 1..N).

        Parameters
        ----------
        x : array_like (N, 3)
            Centres [m].
        radius : array_like (N,)
            Radii [m], > 0.
        box_lo, box_hi : array_like (3,)
            Corners of the specimen box [m].
        periodic : (3,) bool
            Periodic axes (default: x and y, the platens normal to z).

        Returns
        -------
        Particles
            Zero velocity, angular velocity and rotation.

        Raises
        ------
        ValueError
            (from the checks of the record) Arrays of the wrong shape, NaN, radii <= 0 or an empty box.

        Examples
        --------
        Two touching grains of radius 1 mm in a 4 mm box:

        >>> p = Particles.from_spheres([[1e-3, 2e-3, 1e-3], [3e-3, 2e-3, 1e-3]], [1e-3, 1e-3],
        ...                            box_lo=[0, 0, 0], box_hi=[4e-3, 4e-3, 2e-3])
        >>> p.n, p.ids.tolist(), p.period.tolist()
        (2, [1, 2], [0.004, 0.004, 0.002])
        >>> f"{p.solid_volume():.4e}"
        '8.3776e-09'
        """
        x = np.asarray(x, dtype=np.float64)
        zeros = np.zeros_like(x)
        return cls(ids=np.arange(1, len(x) + 1), x=x, radius=radius, v=zeros, omega=zeros, rotation=zeros,
                   box_lo=box_lo, box_hi=box_hi, periodic=periodic)

    @property
    def n(self) -> int:
        """Number of grains."""
        return len(self.ids)

    @property
    def period(self) -> np.ndarray:
        """Box lengths (3,) [m]."""
        return self.box_hi - self.box_lo

    def solid_volume(self) -> float:
        """Sum of grain volumes [m^3] (overlaps not removed).

        Returns
        -------
        float
            sum of 4/3 pi r^3 [m^3].
        """
        return float(np.sum(4.0 / 3.0 * np.pi * self.radius**3))

    def _check(self) -> None:
        if np.any(self.radius <= 0):
            raise ValueError(f"Particles.radius: {int(np.sum(self.radius <= 0))} radii are <= 0")
        if np.any(self.box_hi <= self.box_lo):
            raise ValueError(f"Particles.box: box_hi {self.box_hi} must exceed box_lo {self.box_lo}")

    _rows = ("x", 2)
    _spec = (("ids", ("N",), np.int64), ("x", ("N", 3), np.float64), ("radius", ("N",), np.float64),
             ("v", ("N", 3), np.float64), ("omega", ("N", 3), np.float64), ("rotation", ("N", 3), np.float64),
             ("box_lo", (3,), np.float64), ("box_hi", (3,), np.float64), ("periodic", (3,), np.bool_))


@dataclass(frozen=True)
class Contacts(_Arrays):
    """Grain contacts of one snapshot.

    Attributes
    ----------
    i, j : (M,) int64
        Indices into :class:`Particles` arrays (not atom ids).
    force : (M, 3) float64
        Contact force acting on grain ``i`` [N] (compression pushes ``i`` away from ``j``).
    branch : (M, 3) float64
        Branch vector from ``i`` to ``j`` [m], minimum image across periodic faces.
    periodic : (M,) bool
        The contact crosses a periodic face.
    """

    i: np.ndarray
    j: np.ndarray
    force: np.ndarray
    branch: np.ndarray
    periodic: np.ndarray

    @property
    def m(self) -> int:
        """Number of contacts."""
        return len(self.i)

    def normal_force(self) -> np.ndarray:
        """Compressive normal force (M,) [N]: ``-force . branch/|branch|`` (> 0 in compression).

        Returns
        -------
        (M,) ndarray
            Normal force [N] of each contact, > 0 in compression; 0 for a zero branch vector.

        Examples
        --------
        >>> c = Contacts(i=[0], j=[1], force=[[0.0, 0.5, -3.0]], branch=[[0.0, 0.0, 2e-3]],
        ...              periodic=[False])
        >>> c.m, c.normal_force().tolist()
        (1, [3.0])
        """
        length = np.linalg.norm(self.branch, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            fn = -np.einsum("ij,ij->i", self.force, self.branch) / length
        return np.where(length > 0, fn, 0.0)

    _rows = ("i", 1)
    _spec = (("i", ("N",), np.int64), ("j", ("N",), np.int64), ("force", ("N", 3), np.float64),
             ("branch", ("N", 3), np.float64), ("periodic", ("N",), np.bool_))
