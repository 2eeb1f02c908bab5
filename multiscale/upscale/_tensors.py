"""Permeability tensor fields: input checks, the classical averages and Kozeny-Carman.

Pure numpy; nothing here touches dolfinx. The averages bracket the FEM result of
:func:`multiscale.upscale.effective_permeability`: for any field the harmonic mean is a lower and
the arithmetic mean an upper bound of the effective tensor (Wiener 1912; Renard & de Marsily 1997),
and for layers they are its exact values across and along the layers.

References
----------
Wiener, O. (1912), Die Theorie des Mischkoerpers fuer das Feld der stationaeren Stroemung,
Abh. Math.-Phys. Kl. Saechs. Ges. Wiss. 32, 509-604.
Renard, P. and de Marsily, G. (1997), Calculating equivalent permeability: a review, Advances in
Water Resources 20, 253-278.
"""

from __future__ import annotations

import numpy as np

from multiscale import DARCY

__all__ = ["check_tensors", "arithmetic_mean", "harmonic_mean", "geometric_mean", "kozeny_carman",
           "averages_table"]


def check_tensors(k_cells, floor: float | None = None, positive: bool = True) -> np.ndarray:
    """Validate a field of permeability tensors and return a float64 copy.

    Parameters
    ----------
    k_cells : array_like, shape (nx, ny, nz, 3, 3)
        Cell permeability tensors [m^2]. They must be finite and symmetric (to 1e-8 of their
        norm) and, with ``positive``, positive definite.
    floor : float, optional
        A fraction in (0, 1), e.g. 1e-12: eigenvalues below ``floor`` times the largest eigenvalue
        of the field are raised to it, so zero-permeability cells (no percolating pore) become
        nearly impermeable instead of singular. Without it such cells are refused.
    positive : bool
        Check (and floor) the eigenvalues; ``False`` checks only shape, finiteness and symmetry.

    Returns
    -------
    ndarray, shape (nx, ny, nz, 3, 3)
        The tensors [m^2] (floored where asked).

    Raises
    ------
    ValueError
        Naming the first offending cell index and what is wrong with it, or a bad ``floor``.

    Examples
    --------
    >>> import numpy as np
    >>> k = np.broadcast_to(np.eye(3) * 1e-12, (1, 1, 2, 3, 3)).copy()
    >>> k[0, 0, 1] = 0.0
    >>> f"{check_tensors(k, floor=1e-6)[0, 0, 1, 0, 0]:.3g}"
    '1e-18'
    """
    k = np.array(k_cells, dtype=np.float64)
    if k.ndim != 5 or k.shape[3:] != (3, 3) or min(k.shape[:3]) < 1:
        raise ValueError(f"k_cells: shape {k.shape}, expected (nx, ny, nz, 3, 3) with nx, ny, nz >= 1")
    flat = k.reshape(-1, 3, 3)
    cells = k.shape[:3]
    bad = ~np.isfinite(flat).all(axis=(1, 2))
    if bad.any():
        raise ValueError(f"k_cells: cell {np.unravel_index(np.flatnonzero(bad)[0], cells)} holds NaN or inf")
    norms = np.linalg.norm(flat, axis=(1, 2))
    asym = np.linalg.norm(flat - flat.transpose(0, 2, 1), axis=(1, 2)) > 1e-8 * np.maximum(norms, 1e-300)
    if asym.any():
        i = np.flatnonzero(asym)[0]
        raise ValueError(f"k_cells: cell {np.unravel_index(i, cells)} is not symmetric ({flat[i].tolist()}). "
                         "Hint: pass the symmetric part, e.g. PermeabilityResult.k_sym")
    if not positive:
        return k
    values, vectors = np.linalg.eigh(flat)
    top = float(values.max())
    if top <= 0:
        raise ValueError("k_cells: no cell has a positive permeability; the specimen is impermeable")
    if floor is not None:
        if not (0 < floor < 1):
            raise ValueError(f"floor = {floor!r}: must be a fraction in (0, 1), e.g. 1e-12")
        values = np.maximum(values, floor * top)
    else:
        low = values.min(axis=1) <= 0
        if low.any():
            i = np.flatnonzero(low)[0]
            raise ValueError(f"k_cells: cell {np.unravel_index(i, cells)} is not positive definite (eigenvalues "
                             f"{values[i].tolist()}). Hint: a cell without a percolating path has k = 0; pass "
                             "floor=1e-12 to treat it as nearly impermeable")
    flat = np.einsum("cij,cj,ckj->cik", vectors, values, vectors)
    return flat.reshape(k.shape)


def arithmetic_mean(k_cells) -> np.ndarray:
    """Mean of the tensors: the upper Wiener bound, exact for flow along layers.

    Parameters
    ----------
    k_cells : array_like, shape (nx, ny, nz, 3, 3)
        Symmetric cell tensors [m^2] (:func:`check_tensors` with ``positive=False``).

    Returns
    -------
    ndarray, shape (3, 3)
        Mean tensor [m^2].

    Raises
    ------
    ValueError
        As :func:`check_tensors`.

    References
    ----------
    Wiener (1912); Renard & de Marsily (1997), module docstring.

    Examples
    --------
    >>> import numpy as np
    >>> k = np.stack([np.eye(3), 4 * np.eye(3)]).reshape(2, 1, 1, 3, 3)
    >>> float(arithmetic_mean(k)[0, 0])
    2.5
    """
    return check_tensors(k_cells, positive=False).reshape(-1, 3, 3).mean(axis=0)


def harmonic_mean(k_cells) -> np.ndarray:
    """Inverse of the mean inverse tensor: the lower Wiener bound, exact across layers.

    Parameters
    ----------
    k_cells : array_like (nx, ny, nz, 3, 3)
        Cell tensors [m^2]; every one symmetric positive definite.

    Returns
    -------
    ndarray (3, 3)
        (mean K^-1)^-1 [m^2].

    Raises
    ------
    ValueError
        From :func:`check_tensors`, e.g. for a cell that is not positive definite.

    References
    ----------
    Wiener (1912); Renard & de Marsily (1997), module docstring.

    Examples
    --------
    Two equal layers of 1 and 4 across the flow: 2 / (1/1 + 1/4) = 1.6.

    >>> import numpy as np
    >>> layers = np.stack([np.eye(3), 4 * np.eye(3)]).reshape(1, 1, 2, 3, 3)
    >>> print(np.round(np.diag(harmonic_mean(layers)), 12))
    [1.6 1.6 1.6]
    """
    k = check_tensors(k_cells).reshape(-1, 3, 3)
    return np.linalg.inv(np.linalg.inv(k).mean(axis=0))


def geometric_mean(k_cells) -> np.ndarray:
    """Log-Euclidean mean expm(mean logm K) of SPD tensors; the geometric mean for scalars.

    It lies between the harmonic and the arithmetic mean; for a log-normal isotropic field in two
    dimensions it is the effective permeability (Matheron 1967, in Renard & de Marsily 1997).

    Parameters
    ----------
    k_cells : array_like (nx, ny, nz, 3, 3)
        SPD tensors [m^2] of the cells (errors as in :func:`harmonic_mean`).

    Returns
    -------
    ndarray (3, 3)
        expm(mean logm K) [m^2].

    References
    ----------
    Arsigny, V., Fillard, P., Pennec, X. and Ayache, N. (2007), Geometric means in a novel vector
    space structure on symmetric positive-definite matrices, SIAM J. Matrix Anal. Appl. 29, 328-347.

    Examples
    --------
    >>> import numpy as np
    >>> pair = np.stack([np.diag([1.0, 1.0, 9.0]), np.diag([4.0, 1.0, 1.0])]).reshape(2, 1, 1, 3, 3)
    >>> print(np.round(np.diag(geometric_mean(pair)), 12))
    [2. 1. 3.]
    """
    k = check_tensors(k_cells).reshape(-1, 3, 3)
    values, vectors = np.linalg.eigh(k)
    logs = np.einsum("cij,cj,ckj->cik", vectors, np.log(values), vectors).mean(axis=0)
    lv, lvec = np.linalg.eigh(logs)
    return (lvec * np.exp(lv)) @ lvec.T


def kozeny_carman(porosity, d, constant: float = 180.0):
    """Kozeny-Carman permeability k = d^2 n^3 / (C (1 - n)^2).

    Parameters
    ----------
    porosity : float or array_like
        n in (0, 1).
    d : float
        Grain diameter [m] (for a graded sand, d50 or the Sauter mean).
    constant : float
        C = 180 for packed spheres (Carman 1937: 5 x 36 with the Kozeny constant 5).

    Returns
    -------
    float or ndarray
        Permeability [m^2].

    Raises
    ------
    ValueError
        A porosity outside (0, 1) or a diameter that is not positive.

    References
    ----------
    Carman, P. C. (1937), Fluid flow through granular beds, Trans. Inst. Chem. Eng. 15, 150-166.

    Examples
    --------
    >>> f"{kozeny_carman(0.4, 1e-3):.4e}"
    '9.8765e-10'
    """
    n = np.asarray(porosity, dtype=np.float64)
    if np.any((n <= 0) | (n >= 1)):
        raise ValueError(f"porosity = {porosity!r}: must lie in (0, 1)")
    if not d > 0:
        raise ValueError(f"d = {d!r}: grain diameter must be > 0 [m]")
    return d**2 * n**3 / (constant * (1 - n) ** 2)


def averages_table(k_cells, porosity: float | None = None, d50: float | None = None,
                   k_eff: np.ndarray | None = None) -> list[dict]:
    """The FEM tensor beside the arithmetic, harmonic and geometric means and Kozeny-Carman.

    Parameters
    ----------
    k_cells : array_like, shape (nx, ny, nz, 3, 3)
        Cell tensors [m^2].
    porosity, d50 : float, optional
        Mean porosity and grain diameter [m]; both given add a Kozeny-Carman row.
    k_eff : ndarray (3, 3), optional
        An effective tensor [m^2] (e.g. ``UpscaleResult.k_eff``), listed first as ``"fem"``.

    Returns
    -------
    list of dict
        One row per method: ``method``, the diagonal ``k_m2`` [m^2] and ``k_darcy`` [darcy].

    Raises
    ------
    ValueError
        As :func:`check_tensors` and :func:`kozeny_carman`.
    """
    rows = []
    entries = [("fem", k_eff)] if k_eff is not None else []
    entries += [("arithmetic", arithmetic_mean(k_cells)), ("harmonic", harmonic_mean(k_cells)),
                ("geometric", geometric_mean(k_cells))]
    for name, tensor in entries:
        diag = np.diag(tensor)
        rows.append({"method": name, "k_m2": diag.tolist(), "k_darcy": (diag / DARCY).tolist()})
    if porosity is not None and d50 is not None:
        kc = float(kozeny_carman(porosity, d50))
        rows.append({"method": "kozeny-carman", "k_m2": [kc] * 3, "k_darcy": [kc / DARCY] * 3})
    return rows
