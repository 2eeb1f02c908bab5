"""Frozen data types of a DEM snapshot: :class:`Particles` and :class:`Contacts` (SI units)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = ["Particles", "Contacts"]


def _convert(name: str, raw: np.ndarray, dtype) -> np.ndarray:
    """``raw`` as ``dtype``, refusing what a cast would silently change: fractional or non-finite
    indices, booleans as indices, flags other than 0 and 1, text."""
    kind = raw.dtype.kind
    if dtype is np.int64 and raw.size and kind not in "iu":
        if kind != "f":
            raise ValueError(f"{name}: dtype {raw.dtype}, expected integers. Hint: pass whole-number indices or ids")
        bad = ~np.isfinite(raw) | (raw != np.round(raw))
        if bad.any():
            raise ValueError(f"{name}: {raw[bad].ravel()[0]!r} is not a whole number; allowed: integers (a cast "
                             "would truncate it). Hint: pass integer indices or ids")
    if dtype is np.bool_ and raw.size and kind != "b":
        bad = ~((raw == 0) | (raw == 1)) if kind in "iuf" else np.ones(raw.shape, bool)
        if bad.any():
            raise ValueError(f"{name}: holds {raw[bad].ravel()[0]!r}; allowed: flags (bool, or 0 and 1). Hint: "
                             "pass a boolean array")
    if dtype is np.float64 and kind not in "iufb":
        raise ValueError(f"{name}: dtype {raw.dtype}, expected numbers. Hint: pass a numeric array")
    return np.ascontiguousarray(raw, dtype=dtype)


def _array(name: str, value, shape: tuple, dtype) -> np.ndarray:
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nested lists
        raise ValueError(f"{name}: not an array ({str(exc).splitlines()[0]}). Hint: pass a rectangular array") from None
    arr = _convert(name, raw, dtype)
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

    Notes
    -----
    Centres are kept as given, also outside the box: a periodic grain that crossed a face is the
    same grain any number of periods away, and its consumers wrap or take minimum images (the
    voxeliser via :func:`multiscale.voxel.wrapped_positions`, the contact reader's branch vectors);
    along a non-periodic axis the specimen is bounded by the grain centres, not by the box.
    Wrapping here would change the positions of valid snapshots that LIGGGHTS dumps slightly
    outside their box, and refusing would reject valid periodic data. Integer fields refuse
    fractional values, and flag fields values other than 0 and 1, rather than casting them.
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
            (from the checks of the record) Arrays of the wrong shape or not of numbers (None, text,
            ragged lists), NaN, radii <= 0 or an empty box.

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
        x = _array("Particles.x", x, (None, 3), np.float64)  # refuses None, text and ragged lists in one line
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

    def minimum_image(self, d) -> np.ndarray:
        """Differences of positions [m] taken to their nearest image across the box's periodic faces.

        Parameters
        ----------
        d : array_like (M, 3)
            Differences of positions [m] (a copy is returned; ``d`` is not changed).

        Returns
        -------
        ndarray (M, 3)
            Along each periodic axis ``d - round(d / period) period``, within half a period of 0.

        Examples
        --------
        >>> p = Particles.from_spheres([[0.5, 0.5, 0.5]], [0.1], [0, 0, 0], [4, 4, 4])
        >>> p.minimum_image([[3.5, -2.5, 3.5]]).tolist()
        [[-0.5, 1.5, 3.5]]
        """
        d = np.array(d, dtype=float)
        for axis in np.flatnonzero(self.periodic):
            d[:, axis] -= np.rint(d[:, axis] / self.period[axis]) * self.period[axis]
        return d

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
            raise ValueError(f"Particles.radius: {int(np.sum(self.radius <= 0))} radii are <= 0, e.g. "
                             f"{float(self.radius[self.radius <= 0][0])!r}; allowed: > 0 [m]. Hint: drop "
                             "or fix those grains")
        if np.any(self.box_hi <= self.box_lo):
            raise ValueError(f"Particles.box: box_hi {self.box_hi.tolist()} must exceed box_lo "
                             f"{self.box_lo.tolist()} on every axis. Hint: check the box bounds (lo before hi)")

    _rows = ("x", 2)
    _spec = (("ids", ("N",), np.int64), ("x", ("N", 3), np.float64), ("radius", ("N",), np.float64),
             ("v", ("N", 3), np.float64), ("omega", ("N", 3), np.float64), ("rotation", ("N", 3), np.float64),
             ("box_lo", (3,), np.float64), ("box_hi", (3,), np.float64), ("periodic", (3,), np.bool_))


@dataclass(frozen=True)
class Contacts(_Arrays):
    """Grain contacts of one snapshot.

    Indices must be whole numbers >= 0 (a fractional one is refused, not truncated); whether they
    are below the number of grains is checked where both are at hand (:meth:`check_against`).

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

    def _check(self) -> None:
        for name in ("i", "j"):
            index = getattr(self, name)
            if index.size and index.min() < 0:
                raise ValueError(f"Contacts.{name}: index {int(index.min())} is negative; allowed: indices 0..N-1 "
                                 "into the Particles arrays (not atom ids). Hint: map atom ids to indices "
                                 "(multiscale.dem.io.read_contacts does)")

    def check_against(self, particles) -> None:
        """Check that the contacts index the grains of ``particles``.

        Parameters
        ----------
        particles : Particles
            The grains of the same snapshot.

        Raises
        ------
        ValueError
            A contact index ``>= particles.n``: the contacts belong to another snapshot.

        Examples
        --------
        >>> c = Contacts(i=[0], j=[2], force=[[0.0, 0.0, 1.0]], branch=[[0.0, 0.0, 1e-3]], periodic=[False])
        >>> c.check_against(Particles.from_spheres(np.zeros((3, 3)), [1e-3] * 3, [0, 0, 0], [1, 1, 1]))
        """
        top = max(int(self.i.max()), int(self.j.max())) if self.m else -1
        if top >= particles.n:
            raise ValueError(f"contacts: grain index {top} but particles hold {particles.n} grains; allowed: "
                             f"indices 0..{particles.n - 1}. Hint: pass the contacts and particles of the same "
                             "snapshot (read_contacts(path, particles))")

    _rows = ("i", 1)
    _spec = (("i", ("N",), np.int64), ("j", ("N",), np.int64), ("force", ("N", 3), np.float64),
             ("branch", ("N", 3), np.float64), ("periodic", ("N",), np.bool_))
