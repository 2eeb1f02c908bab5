"""Frozen data types of a DEM snapshot: :class:`Particles` and :class:`Contacts` (SI units)."""

from __future__ import annotations

from dataclasses import dataclass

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


@dataclass(frozen=True)
class Particles:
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

    def __post_init__(self) -> None:
        n = np.asarray(self.x).shape[0] if np.ndim(self.x) == 2 else -1
        for name, shape, dtype in (("ids", (n,), np.int64), ("x", (n, 3), np.float64),
                                   ("radius", (n,), np.float64), ("v", (n, 3), np.float64),
                                   ("omega", (n, 3), np.float64), ("rotation", (n, 3), np.float64),
                                   ("box_lo", (3,), np.float64), ("box_hi", (3,), np.float64),
                                   ("periodic", (3,), np.bool_)):
            object.__setattr__(self, name, _array(f"Particles.{name}", getattr(self, name), shape, dtype))
        if np.any(self.radius <= 0):
            raise ValueError(f"Particles.radius: {int(np.sum(self.radius <= 0))} radii are <= 0")
        if np.any(self.box_hi <= self.box_lo):
            raise ValueError(f"Particles.box: box_hi {self.box_hi} must exceed box_lo {self.box_lo}")

    @classmethod
    def from_spheres(cls, x, radius, box_lo, box_hi, periodic=(True, True, False)) -> "Particles":
        """Grains at rest from centres and radii alone (ids 1..N)."""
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
        """Sum of grain volumes [m^3] (overlaps not removed)."""
        return float(np.sum(4.0 / 3.0 * np.pi * self.radius**3))


@dataclass(frozen=True)
class Contacts:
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

    def __post_init__(self) -> None:
        m = np.asarray(self.i).shape[0] if np.ndim(self.i) == 1 else -1
        for name, shape, dtype in (("i", (m,), np.int64), ("j", (m,), np.int64), ("force", (m, 3), np.float64),
                                   ("branch", (m, 3), np.float64), ("periodic", (m,), np.bool_)):
            object.__setattr__(self, name, _array(f"Contacts.{name}", getattr(self, name), shape, dtype))

    @property
    def m(self) -> int:
        """Number of contacts."""
        return len(self.i)

    def normal_force(self) -> np.ndarray:
        """Compressive normal force (M,) [N]: ``-force . branch/|branch|`` (> 0 in compression)."""
        length = np.linalg.norm(self.branch, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            fn = -np.einsum("ij,ij->i", self.force, self.branch) / length
        return np.where(length > 0, fn, 0.0)
