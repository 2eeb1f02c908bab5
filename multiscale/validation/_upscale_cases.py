"""Reference fields with exact effective tensors for :mod:`multiscale.upscale`, and its cases.

Homogeneous rotated (full, anisotropic) tensors, which every boundary condition must return
exactly, and laminates of homogeneous layers with their exact effective tensor (harmonic across
and arithmetic along isotropic layers). The reference functions need numpy only;
:func:`validation_cases` imports the solver when called (this package imports the numerics,
never the reverse).
"""

from __future__ import annotations

import numpy as np

__all__ = ["rotated_tensor", "laminate_tensor", "validation_cases"]


def rotated_tensor(eigenvalues, seed: int = 0) -> np.ndarray:
    """Q diag(eigenvalues) Q^T for a random orthogonal Q (seeded): a full SPD tensor [m^2].

    Parameters
    ----------
    eigenvalues : array_like (3,)
        The principal permeabilities [m^2] (> 0 for an SPD tensor).
    seed : int
        Seed of the random rotation.

    Returns
    -------
    ndarray (3, 3)
        The symmetric tensor [m^2] with those eigenvalues.

    Examples
    --------
    >>> k = rotated_tensor([1.0, 3.0, 7.0], seed=1)
    >>> np.allclose(k, k.T), np.allclose(np.linalg.eigvalsh(k), [1.0, 3.0, 7.0])
    (True, True)
    """
    q = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))[0]
    return q @ np.diag(np.asarray(eigenvalues, float)) @ q.T


def laminate_tensor(k_layers, thickness=None) -> np.ndarray:
    """Exact effective tensor of a laminate of homogeneous layers normal to z.

    In layer i the pressure gradient is -G + a_i e_z (its tangential part is continuous), the
    flux u_i = K_i (G - a_i e_z); continuity of u_z across the layers and a zero mean gradient
    fluctuation (sum h_i a_i = 0) fix the a_i. For isotropic layers this is the harmonic mean
    across and the arithmetic mean along the layers.

    Parameters
    ----------
    k_layers : array_like (n, 3, 3)
        Symmetric positive-definite layer tensors [m^2], any full tensors.
    thickness : array_like (n,), optional
        Layer thicknesses (any unit; equal by default).

    Returns
    -------
    ndarray (3, 3)
        The effective tensor [m^2], mapping the mean gradient G to the mean flux <u> (mu = 1).

    Examples
    --------
    Two equal isotropic layers of 1 and 4: harmonic mean 1.6 across (z), arithmetic 2.5 along:

    >>> k = laminate_tensor([np.eye(3), 4 * np.eye(3)])
    >>> print(np.round(np.diag(k), 12))
    [2.5 2.5 1.6]

    References
    ----------
    Milton, G. W. (2002), The Theory of Composites, Cambridge University Press, ch. 9 (laminates).
    """
    k = np.asarray(k_layers, dtype=np.float64)
    h = np.ones(len(k)) if thickness is None else np.asarray(thickness, dtype=np.float64)
    out = np.zeros((3, 3))
    for j in range(3):
        kg = k[:, :, j]  # K_i e_j
        q = np.sum(h * kg[:, 2] / k[:, 2, 2]) / np.sum(h / k[:, 2, 2])  # the common u_z
        a = (kg[:, 2] - q) / k[:, 2, 2]
        fluxes = kg - a[:, None] * k[:, :, 2]
        out[:, j] = (h[:, None] * fluxes).sum(axis=0) / h.sum()
    return out


def _layered_field(k_layers, shape=(3, 3)) -> np.ndarray:
    """(nx, ny, len(k_layers), 3, 3) field: one layer of cells per tensor, stacked along z."""
    k = np.asarray(k_layers, dtype=np.float64)
    return np.broadcast_to(k[None, None], tuple(shape) + k.shape).copy()


def validation_cases() -> dict:
    """Cases for ``python3 -m multiscale validate`` (serial meshes, exact references).

    Returns
    -------
    dict of str to callable
        Case name -> function returning a :class:`multiscale.validation.CaseResult` (each solves
        a small FEM problem on ``MPI.COMM_SELF`` when called).
    """
    from mpi4py import MPI

    from multiscale.upscale import effective_permeability, harmonic_mean
    from multiscale.validation import CaseResult

    def homogeneous(bc: str):
        def case() -> CaseResult:
            tensor = rotated_tensor([1e-10, 3e-10, 7e-10])
            k = np.broadcast_to(tensor, (3, 2, 2, 3, 3))
            result = effective_permeability(k, 0.01, bc=bc, comm=MPI.COMM_SELF)
            return CaseResult(float(np.abs(result.k_eff - tensor).max() / np.abs(tensor).max()), 0.0, 1e-10,
                              relative=False, source=f"homogeneous rotated K, {bc} BC: k_eff = K exactly")
        return case

    def layers_harmonic() -> CaseResult:
        k = _layered_field([np.eye(3) * v * 1e-12 for v in (1.0, 1e4, 10.0, 100.0)])
        result = effective_permeability(k, 0.01, bc="no-flow", comm=MPI.COMM_SELF)
        return CaseResult(result.k_eff[2, 2], harmonic_mean(k)[2, 2], 1e-10,
                          source="layers normal to z, contrast 1e4, no-flow BC: k_zz = harmonic mean")

    def layers_periodic() -> CaseResult:
        layers = [rotated_tensor(np.array([1.0, 2.0, 5.0]) * v * 1e-12, seed=i)
                  for i, v in enumerate((1.0, 1e3, 10.0, 100.0))]
        reference = laminate_tensor(layers)
        result = effective_permeability(_layered_field(layers), 0.01, bc="periodic", comm=MPI.COMM_SELF)
        scale = np.sqrt(np.outer(np.diag(reference), np.diag(reference)))
        return CaseResult(float((np.abs(result.k_eff - reference) / scale).max()), 0.0, 1e-10, relative=False,
                          source="laminate of rotated anisotropic layers, contrast 1e3, periodic BC: the exact "
                                 "laminate tensor (error of k_ij against sqrt(k_ii k_jj))")

    return {"fem_homogeneous_rotated": homogeneous("linear"), "fem_layers_harmonic": layers_harmonic,
            "fem_periodic_homogeneous_rotated": homogeneous("periodic"), "fem_periodic_laminate": layers_periodic}
