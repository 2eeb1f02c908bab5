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
from multiscale._checks import brief, real_array

__all__ = ["check_tensors", "arithmetic_mean", "harmonic_mean", "geometric_mean", "kozeny_carman",
           "averages_table", "NEGATIVE_TOLERANCE"]

#: A negative eigenvalue down to this fraction of the field's largest is round-off of a zero tensor
#: (eigh is accurate to about 1e-15 of a tensor's norm, which is at most the field's largest
#: eigenvalue); ``floor`` raises it. Below, the tensor is refused even with ``floor``.
NEGATIVE_TOLERANCE = 1e-12


def check_tensors(k_cells, floor: float | None = None, positive: bool = True, lift: float | None = None) -> np.ndarray:
    """Validate a field of permeability tensors and return a float64 copy.

    Parameters
    ----------
    k_cells : array_like, shape (nx, ny, nz, 3, 3)
        Cell permeability tensors [m^2]. They must be finite and symmetric (to 1e-8 of their
        norm) and, with ``positive``, positive definite.
    floor : float, optional
        A fraction in (0, 1), e.g. 1e-9: eigenvalues below ``floor`` times the largest eigenvalue
        of the field are raised to it, so zero-permeability cells (no percolating pore) become
        nearly impermeable instead of singular. Without it such cells are refused. It is meant
        for zero eigenvalues: a negative one below -:data:`NEGATIVE_TOLERANCE` times the largest
        (more than round-off) is refused also with ``floor``.
    positive : bool
        Check (and floor) the eigenvalues; ``False`` checks only shape, finiteness and symmetry.
    lift : float, optional
        With ``floor``: the fraction in [``floor``, 1) of the largest eigenvalue given to those below ``floor``
        times it (default ``floor``; higher shows what the floored cells set, ``upscale.stage.floor_limited``).

    Returns
    -------
    ndarray, shape (nx, ny, nz, 3, 3)
        The tensors [m^2] (floored where asked).

    Raises
    ------
    ValueError
        Naming the first offending cell index and what is wrong with it (also a negative eigenvalue with
        ``floor``), tensors not of real numbers, a bad ``floor``, a ``lift`` outside [floor, 1) or without it,
        or a ``positive`` that is not a bool.

    Examples
    --------
    >>> import numpy as np
    >>> k = np.broadcast_to(np.eye(3) * 1e-12, (1, 1, 2, 3, 3)).copy()
    >>> k[0, 0, 1] = 0.0
    >>> f"{check_tensors(k, floor=1e-6)[0, 0, 1, 0, 0]:.3g}"
    '1e-18'
    """
    if not isinstance(positive, (bool, np.bool_)):  # "no" or 0 were taken as truthy or falsy without a word
        raise ValueError(f"positive = {brief(positive)}: a {type(positive).__name__}; allowed: True or False. Hint: "
                         "positive=False checks only shape, finiteness and symmetry")
    k = real_array("k_cells", k_cells, "permeability tensors [m^2]", "pass a float array of shape (nx, ny, nz, 3, 3)")
    if k.ndim != 5 or k.shape[3:] != (3, 3) or min(k.shape[:3]) < 1:
        raise ValueError(f"k_cells: shape {k.shape}, expected (nx, ny, nz, 3, 3) with nx, ny, nz >= 1")
    flat = k.reshape(-1, 3, 3)
    cells = k.shape[:3]
    bad = ~np.isfinite(flat).all(axis=(1, 2))
    if bad.any():
        raise ValueError(f"k_cells: cell {np.unravel_index(np.flatnonzero(bad)[0], cells)} holds NaN or inf")
    _check_symmetric(flat, cells)
    if not positive:
        return k
    values, vectors = np.linalg.eigh(flat)
    top = float(values.max())
    if top <= 0:
        raise ValueError("k_cells: no cell has a positive permeability; the specimen is impermeable")
    _check_floor(floor, lift)
    if floor is not None:
        _refuse_negative(values, cells, "floor raises only zero eigenvalues")
        values = np.where(values < floor * top, (floor if lift is None else lift) * top, values)
    else:
        low = values.min(axis=1) <= 0
        if low.any():
            i = np.flatnonzero(low)[0]
            raise ValueError(f"k_cells: cell {np.unravel_index(i, cells)} is not positive definite (eigenvalues "
                             f"{values[i].tolist()}). Hint: a cell without a percolating path has k = 0; to treat it as "
                             "nearly impermeable, floor it first: check_tensors(k, floor=1e-9) (effective_permeability "
                             "takes floor= itself)")
    flat = np.einsum("cij,cj,ckj->cik", vectors, values, vectors)
    return flat.reshape(k.shape)


def _negative(values: np.ndarray) -> np.ndarray:
    """Per row of eigenvalues ``values`` (..., 3): one below -:data:`NEGATIVE_TOLERANCE` times the largest of
    them all (round-off of a zero tensor passes; where none is positive, any negative one counts)."""
    return values.min(axis=-1) < -NEGATIVE_TOLERANCE * max(float(values.max()), 0.0)


def _refuse_negative(values: np.ndarray, cells: tuple, why: str) -> None:
    """Refuse the first cell of eigenvalues ``values`` (C, 3) with one below -:data:`NEGATIVE_TOLERANCE`
    times the field's largest (round-off of a zero tensor passes; where no eigenvalue is positive, any
    negative one is refused). ``why`` says, for the message, what a negative eigenvalue defeats."""
    top = float(values.max())
    negative = _negative(values)
    if negative.any():
        i = np.flatnonzero(negative)[0]
        low = float(values[i].min())
        share = f"{low / top:.3g} of the field's largest {top:.3g} m^2" if top > 0 else "no cell has a positive one"
        raise ValueError(f"k_cells: cell {np.unravel_index(i, cells)} has a negative eigenvalue {low:.3g} m^2 "
                         f"({share}); {why} (down to -{NEGATIVE_TOLERANCE:g} of the largest, round-off). Hint: a "
                         "cell's tensor must be positive semi-definite; check its sign and symmetric part")


def _check_symmetric(flat: np.ndarray, cells: tuple) -> None:
    """Refuse the first tensor of ``flat`` (C, 3, 3) not symmetric to 1e-8 of its norm, taken on the
    tensor scaled by its largest entry (the norm of entries above 1e154 overflowed to inf, which let
    any asymmetry pass)."""
    scaled = flat / np.maximum(np.abs(flat).max(axis=(1, 2)), 1e-300)[:, None, None]
    norms = np.linalg.norm(scaled, axis=(1, 2))
    asym = np.linalg.norm(scaled - scaled.transpose(0, 2, 1), axis=(1, 2)) > 1e-8 * np.maximum(norms, 1e-300)
    if asym.any():
        i = np.flatnonzero(asym)[0]
        raise ValueError(f"k_cells: cell {np.unravel_index(i, cells)} is not symmetric ({flat[i].tolist()}). "
                         "Hint: pass the symmetric part, e.g. PermeabilityResult.k_sym")


def _check_floor(floor, lift) -> None:
    """Refuse a ``floor`` that is not a fraction in (0, 1), and a ``lift`` given without it or outside
    [floor, 1) (NaN or a negative one would return NaN tensors or negative eigenvalues)."""
    if floor is not None and not (isinstance(floor, (int, float, np.floating, np.integer)) and 0 < floor < 1):
        raise ValueError(f"floor = {floor!r}: must be a fraction in (0, 1), e.g. 1e-9")
    if lift is None:
        return
    if floor is None:
        raise ValueError(f"lift = {brief(lift)} without floor: lift is what floor raises the eigenvalues to. "
                         "Hint: pass floor too, or leave lift out")
    real = isinstance(lift, (int, float, np.floating, np.integer)) and not isinstance(lift, (bool, np.bool_))
    if not (real and floor <= lift < 1):  # False for NaN
        raise ValueError(f"lift = {brief(lift)}: must be a fraction in [floor, 1) = [{floor!r}, 1), the share of the "
                         "largest eigenvalue given to the floored ones. Hint: leave it out (it defaults to floor)")


def arithmetic_mean(k_cells) -> np.ndarray:
    """Mean of the tensors: the upper Wiener bound, exact for flow along layers.

    Parameters
    ----------
    k_cells : array_like, shape (nx, ny, nz, 3, 3)
        Symmetric, positive semi-definite cell tensors [m^2] (:func:`check_tensors` with
        ``positive=False``, and no eigenvalue below -:data:`NEGATIVE_TOLERANCE` times the field's
        largest): a zero tensor (k = 0, a cell without a percolating path) is allowed, a negative
        or indefinite one is not.

    Returns
    -------
    ndarray, shape (3, 3)
        Mean tensor [m^2].

    Raises
    ------
    ValueError
        As :func:`check_tensors`; a cell with a negative eigenvalue (beyond round-off); a mean
        beyond float64 (entries near its largest value).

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
    k = check_tensors(k_cells, positive=False)
    flat = k.reshape(-1, 3, 3)
    scale = float(np.ldexp(1.0, int(np.frexp(np.abs(flat).max())[1]) - 1))  # a power of two: entries near 1e308
    _refuse_negative(np.linalg.eigvalsh(flat / scale) * scale, k.shape[:3], "a permeability is never negative")
    with np.errstate(over="ignore"):  # caught below
        mean = flat.mean(axis=0)
    if not np.isfinite(mean).all():  # finite cells whose sum overflows: no permeability in m^2 is near 1e308
        raise ValueError(f"k_cells: the mean of tensors up to {np.abs(flat).max():.3g} m^2 overflows float64. "
                         "Hint: k in m^2 (a darcy is 9.87e-13 m^2)")
    return mean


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
        From :func:`check_tensors`, e.g. for a cell that is not positive definite; a mean inverse
        beyond float64 even in units of the field's largest entry.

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
    with np.errstate(over="ignore", invalid="ignore"):  # caught below
        mean = np.linalg.inv(np.linalg.inv(k).mean(axis=0))
        if not np.isfinite(mean).all():  # inverses beyond float64 (tensors near 1e-308): in units of the field
            scale = float(np.ldexp(1.0, int(np.frexp(np.abs(k).max())[1])))  # a power of two: exact
            mean = np.linalg.inv(np.linalg.inv(k / scale).mean(axis=0)) * scale
    if not np.isfinite(mean).all():
        diagonal = np.diagonal(k, axis1=1, axis2=2)
        raise ValueError(f"k_cells: the mean inverse of tensors of diagonals from {diagonal.min():.3g} to "
                         f"{diagonal.max():.3g} m^2 overflows float64. Hint: k in m^2 (a darcy is 9.87e-13 m^2)")
    return mean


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


def _positive_scalar(name: str, value, what: str) -> float:
    """``value`` as a finite float > 0, or a one-line ValueError naming ``name``."""
    try:
        if isinstance(value, (str, bytes)) or np.iscomplexobj(value):  # float() would parse "1e-3"
            raise TypeError
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r}: must be one real number, {what}") from None
    if isinstance(value, (bool, np.bool_)) or not (np.isfinite(number) and number > 0):
        raise ValueError(f"{name} = {value!r}: must be a finite number > 0, {what}")
    return number


def kozeny_carman(porosity, d, constant: float = 180.0):
    """Kozeny-Carman permeability k = d^2 n^3 / (C (1 - n)^2).

    Parameters
    ----------
    porosity : float or array_like
        n in (0, 1).
    d : float
        Grain diameter [m] (for a graded sand, d50 or the Sauter mean), finite and > 0.
    constant : float
        C = 180 for packed spheres (Carman 1937: 5 x 36 with the Kozeny constant 5); finite, > 0.

    Returns
    -------
    float or ndarray
        Permeability [m^2], finite and > 0.

    Raises
    ------
    ValueError
        A porosity outside (0, 1), NaN, empty or not real numbers (text, complex), a diameter or
        constant that is not one finite positive real number, or a permeability that overflows or
        underflows float64.

    References
    ----------
    Carman, P. C. (1937), Fluid flow through granular beds, Trans. Inst. Chem. Eng. 15, 150-166.

    Examples
    --------
    >>> f"{kozeny_carman(0.4, 1e-3):.4e}"
    '9.8765e-10'
    """
    n = real_array("porosity", porosity, "a number or an array of numbers in (0, 1)", "a pore fraction, e.g. 0.4")
    if n.size == 0:
        raise ValueError(f"porosity = {porosity!r}: empty; allowed: a number or a non-empty array of numbers in "
                         "(0, 1). Hint: a pore fraction, e.g. 0.4")
    if not np.all((n > 0) & (n < 1)):
        bad = n.ravel()[np.flatnonzero(~((n > 0) & (n < 1)).ravel())[0]]
        raise ValueError(f"porosity = {brief(porosity)}: must lie in (0, 1), found {float(bad)!r}. Hint: a pore fraction, "
                         "e.g. 0.4 (not percent)")
    d = _positive_scalar("d", d, "the grain diameter [m], e.g. 1e-3")
    constant = _positive_scalar("constant", constant, "the Kozeny-Carman constant, e.g. 180 for spheres")
    with np.errstate(over="ignore", under="ignore"):
        k = np.float64(d) ** 2 * n**3 / (constant * (1 - n) ** 2)
    if not np.all(np.isfinite(k) & (k > 0)):
        bad = k.ravel()[np.flatnonzero(~(np.isfinite(k) & (k > 0)).ravel())[0]]
        raise ValueError(f"kozeny_carman: d = {d!r} m, constant = {constant!r} give k = {float(bad)!r} m^2, "
                         "outside float64 (allowed: finite and > 0). Hint: d in m "
                         "(e.g. 1e-3 for 1 mm sand)")
    return float(k) if k.ndim == 0 else k


def _check_k_eff(k_eff) -> np.ndarray:
    """``k_eff`` as a finite (3, 3) float array, or a one-line ValueError."""
    tensor = real_array("k_eff", k_eff, "a (3, 3) array of numbers [m^2]", "pass UpscaleResult.k_eff")
    if tensor.shape != (3, 3) or not np.isfinite(tensor).all():
        raise ValueError(f"k_eff: shape {tensor.shape}, diagonal {np.diag(tensor).tolist() if tensor.ndim == 2 else '-'}"
                         ": must be a finite (3, 3) tensor [m^2]. Hint: pass UpscaleResult.k_eff of a run that "
                         "finished")
    values = np.linalg.eigvalsh((tensor + tensor.T) / 2)  # linear and periodic k_eff: asymmetric to round-off
    if _negative(values):
        raise ValueError(f"k_eff = {brief(k_eff)}: eigenvalues {values.tolist()} m^2 (of its symmetric part), the "
                         "smallest negative; allowed: a finite (3, 3) tensor [m^2] that is positive semi-definite "
                         f"(down to -{NEGATIVE_TOLERANCE:g} of its largest eigenvalue, round-off). Hint: pass "
                         "UpscaleResult.k_eff of a run that finished; a permeability is never negative")
    return tensor


def averages_table(k_cells, porosity: float | None = None, d50: float | None = None,
                   k_eff: np.ndarray | None = None) -> list[dict]:
    """The FEM tensor beside the arithmetic, harmonic and geometric means and Kozeny-Carman.

    Parameters
    ----------
    k_cells : array_like, shape (nx, ny, nz, 3, 3)
        Cell tensors [m^2].
    porosity, d50 : float, optional
        Mean porosity in (0, 1) and grain diameter [m] > 0; both given add a Kozeny-Carman row
        (one without the other is refused).
    k_eff : ndarray (3, 3), optional
        A finite effective tensor [m^2] (e.g. ``UpscaleResult.k_eff``), listed first as ``"fem"``; its
        symmetric part positive semi-definite (zero, an impermeable specimen's, is allowed).

    Returns
    -------
    list of dict
        One row per method: ``method``, the diagonal ``k_m2`` [m^2] and ``k_darcy`` [darcy].

    Raises
    ------
    ValueError
        As :func:`check_tensors`, :func:`arithmetic_mean` (a cell with a negative eigenvalue) and
        :func:`kozeny_carman`; a ``k_eff`` that is not a finite (3, 3) tensor or has a negative
        eigenvalue; a ``porosity`` that is not one number; ``porosity`` without ``d50`` or ``d50``
        without ``porosity``.
    """
    if (porosity is None) != (d50 is None):
        given, missing = ("porosity", "d50") if d50 is None else ("d50", "porosity")
        raise ValueError(f"{given} = {porosity if d50 is None else d50!r} without {missing}: the Kozeny-Carman row "
                         f"needs both. Hint: pass {missing} too, or neither")
    # kozeny_carman takes arrays of porosities; the table's row is of one, the mean
    if porosity is not None and real_array("porosity", porosity, "one number in (0, 1)", "e.g. 0.4").ndim:
        raise ValueError(f"porosity = {brief(porosity)}: an array; allowed: one number in (0, 1), the mean porosity. "
                         "Hint: pass float(np.mean(porosity))")
    rows = []
    entries = [("fem", _check_k_eff(k_eff))] if k_eff is not None else []
    entries += [("arithmetic", arithmetic_mean(k_cells)), ("harmonic", harmonic_mean(k_cells)),
                ("geometric", geometric_mean(k_cells))]
    kc = float(kozeny_carman(porosity, d50)) if porosity is not None and d50 is not None else None
    for name, tensor in entries:
        diag = np.diag(tensor)
        rows.append({"method": name, "k_m2": diag.tolist(), "k_darcy": (diag / DARCY).tolist()})
    if kc is not None:
        rows.append({"method": "kozeny-carman", "k_m2": [kc] * 3, "k_darcy": [kc / DARCY] * 3})
    return rows
