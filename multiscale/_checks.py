"""Input checks shared by the stage subpackages, in one leaf module that imports nothing of the package.

Each raises one ``ValueError`` whose message is one line naming the argument, what was given, what
is allowed and a hint: the checks numpy and matplotlib would otherwise make with their own words
(a ragged list, a figure format) or not at all (a complex or text array taken as real numbers).
"""

from __future__ import annotations

import math
import numbers
import os
from pathlib import Path

import numpy as np

__all__ = ["brief", "real_number", "whole_number", "ndarray", "real_array", "finite_array", "is_binary", "point3", "check_record", "check_sequence",
           "file_name", "figure_path", "output_file"]


def brief(value, width: int = 80) -> str:
    """A one-line, short description of ``value`` for an error message: an array of more than ten elements
    by its shape and type (a shorter one by its values), a numpy scalar as the number it holds.

    Parameters
    ----------
    value : object
        What the caller passed.
    width : int
        Most characters kept (a longer text ends in "...").

    Returns
    -------
    str

    Examples
    --------
    >>> brief(np.zeros((4, 3))), brief(np.array([0, 0])), brief("x" * 100, 10), brief(np.float32(0.5))
    ('<array of shape (4, 3), float64>', 'array([0, 0])', "'xxxxxx...", '0.5')
    """
    if isinstance(value, np.ndarray) and value.size > 10:
        return f"<array of shape {value.shape}, {value.dtype}>"
    if isinstance(value, (np.generic, np.ndarray)) and np.ndim(value) == 0:
        value = value.item()
    text = " ".join(repr(value).split())
    return text if len(text) <= width else text[:width - 3] + "..."


def real_number(name: str, value, allowed: str, hint: str, ok=None) -> float:
    """``value`` as a float, checked: a real number (not a bool or a string), finite, and ``ok(value)``.

    Parameters
    ----------
    name : str
        The argument's name, for the message.
    value : object
        The value given.
    allowed : str
        What is allowed, for the message (e.g. ``"a finite number > 0 [m]"``).
    hint : str
        What to do instead, for the message.
    ok : callable, optional
        A further condition on the float.

    Returns
    -------
    float
        The value.

    Raises
    ------
    ValueError
        One line naming ``name``, the value, what is allowed and the hint.

    Examples
    --------
    >>> real_number("volume", 2, "a number > 0 [m^3]", "give m^3", lambda v: v > 0)
    2.0
    """
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    good = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
    if good:
        v = float(value)
        if math.isfinite(v) and (ok is None or ok(v)):
            return v
    raise ValueError(f"{name} = {value!r}: allowed: {allowed}. Hint: {hint}")


def whole_number(name: str, value, allowed: str, hint: str, ok=None) -> int:
    """``value`` as an int, checked: an integer (not a bool, a float or a string) with ``ok(value)``.

    Parameters
    ----------
    name, value, allowed, hint, ok
        As for :func:`real_number`.

    Returns
    -------
    int
        The value.

    Raises
    ------
    ValueError
        One line naming ``name``, the value, what is allowed and the hint.

    Examples
    --------
    >>> whole_number("n_in", 3, "an integer >= 0", "give a count", lambda v: v >= 0)
    3
    """
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)):
        if ok is None or ok(int(value)):
            return int(value)
    raise ValueError(f"{name} = {value!r}: allowed: {allowed}. Hint: {hint}")


def ndarray(name: str, value, allowed: str, hint: str) -> np.ndarray:
    """``value`` as a numpy array (``np.asarray``: no copy, no cast), refusing a ragged nested list.

    Parameters
    ----------
    name : str
        The argument's name, for the message.
    value : object
        The value given.
    allowed, hint : str
        What is allowed and what to do instead, for the message.

    Returns
    -------
    ndarray

    Raises
    ------
    ValueError
        A nested list whose rows differ in length (numpy's own message names no argument).

    Examples
    --------
    >>> ndarray("solid", [[0, 1], [1, 0]], "a binary image", "pass an array").shape
    (2, 2)
    """
    try:
        return np.asarray(value)
    except (TypeError, ValueError):  # numpy >= 1.24 refuses ragged nested lists
        raise ValueError(f"{name} = {brief(value)}: a ragged nested list (rows of different lengths); allowed: "
                         f"{allowed}. Hint: {hint}") from None


def real_array(name: str, value, allowed: str, hint: str) -> np.ndarray:
    """``value`` as a new float64 array of real numbers (ints or floats, also as lists or numpy scalars).

    Text, complex numbers (a cast drops the imaginary part), bools, None and other objects are refused
    rather than converted.

    Parameters
    ----------
    name, value, allowed, hint
        As for :func:`ndarray`.

    Returns
    -------
    ndarray of float64
        A copy (the caller may modify it).

    Raises
    ------
    ValueError
        One line naming ``name``, what its elements are, what is allowed and the hint.

    Examples
    --------
    >>> real_array("sizes", [1, 2.5], "box volumes [m^3]", "pass floats")
    array([1. , 2.5])
    """
    arr = ndarray(name, value, allowed, hint)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} = {brief(value)}: elements of {arr.dtype}; allowed: {allowed} (int or float "
                         f"numbers, not text, complex or bool). Hint: {hint}")
    return arr.astype(np.float64)


def finite_array(name: str, value, allowed: str, hint: str, shape_ok) -> np.ndarray:
    """``value`` as :func:`real_array` gives it, refused unless ``shape_ok(shape)`` and every element is
    finite.

    Parameters
    ----------
    name, value, allowed, hint
        As for :func:`ndarray`.
    shape_ok : callable
        ``shape_ok(shape) -> bool``: whether the array's shape is allowed.

    Returns
    -------
    ndarray of float64

    Raises
    ------
    ValueError
        One line naming ``name``, the value, its shape (and NaN or infinite values), what is allowed
        and the hint.

    Examples
    --------
    >>> finite_array("a", [[1, 2, 3]], "an (N, 3) array", "one row per point", lambda s: s[-1:] == (3,))
    array([[1., 2., 3.]])
    """
    arr = real_array(name, value, allowed, hint)
    finite = bool(np.isfinite(arr).all())
    if not (shape_ok(arr.shape) and finite):
        nan = "" if finite else " with NaN or infinite values"
        raise ValueError(f"{name} = {brief(value)}: shape {arr.shape}{nan}; allowed: {allowed}. Hint: {hint}")
    return arr


def is_binary(arr: np.ndarray) -> bool:
    """Whether ``arr`` is a mask: bool, or real numbers that are all 0 or 1 (complex 0/1, which
    ``np.isin`` passes, and text are not).

    Parameters
    ----------
    arr : ndarray
        The image (any shape).

    Returns
    -------
    bool

    Examples
    --------
    >>> is_binary(np.array([0, 1.0])), is_binary(np.array([0, 2])), is_binary(np.array([1 + 0j]))
    (True, False, False)
    """
    return arr.dtype == np.bool_ or (arr.dtype.kind in "iuf" and bool(np.isin(arr, (0, 1)).all()))


def point3(name: str, value, what: str) -> np.ndarray:
    """``value`` as a point of 3 finite real coordinates (float64), e.g. a corner in metres.

    Parameters
    ----------
    name : str
        The argument's name, for the message.
    value : array_like (3,)
        The value given.
    what : str
        What the point is, for the message (e.g. "the image's lower corner [m]").

    Returns
    -------
    ndarray of float64, shape (3,)

    Raises
    ------
    ValueError
        Not 3 finite real numbers (text, complex and bools included).

    Examples
    --------
    >>> point3("origin", (0, 1, 2), "a corner [m]")
    array([0., 1., 2.])
    """
    allowed = f"3 finite numbers, {what}"
    point = real_array(name, value, allowed, "e.g. (0.0, 0.0, 0.0)")
    if point.shape != (3,) or not np.isfinite(point).all():
        raise ValueError(f"{name} = {brief(value)}: allowed {allowed}. Hint: e.g. (0.0, 0.0, 0.0)")
    return point


def check_record(name: str, value, kind: type, hint: str) -> None:
    """Refuse a ``value`` that is not an instance of ``kind`` (before an attribute of it is read).

    Parameters
    ----------
    name : str
        The argument's name, for the message.
    value : object
        The value given.
    kind : type
        The record type expected.
    hint : str
        Where such a record comes from, for the message.

    Raises
    ------
    ValueError
        One line naming ``name``, the type given and the type expected.

    Examples
    --------
    >>> check_record("path", "a.png", str, "pass the file name")
    """
    if not isinstance(value, kind):
        raise _wrong_type(name, value, f"a {kind.__name__}", hint)


def _wrong_type(name: str, value, allowed: str, hint: str, width: int = 80) -> ValueError:
    """The one-line error of an argument of the wrong type: its value, its type, what is allowed."""
    return ValueError(f"{name} = {brief(value, width)}: a {type(value).__name__}; allowed: {allowed}. Hint: {hint}")


def check_sequence(name: str, value, allowed: str, hint: str, width: int = 80) -> None:
    """Refuse a ``value`` that is not a sized sequence (None, a number, text), e.g. of per-cell images.

    Parameters
    ----------
    name, value, allowed, hint
        As for :func:`check_record` (``allowed`` says what the sequence holds).
    width : int
        Most characters of the value in the message (:func:`brief`).

    Raises
    ------
    ValueError
        One line naming ``name``, the type given and what is allowed.

    Examples
    --------
    >>> check_sequence("images", [np.zeros((2, 2, 2))], "a sequence of 3-D arrays", "pass a list")
    """
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise _wrong_type(name, value, allowed, hint, width)


def file_name(path, hint: str, name: str = "path", allowed: str = "a file name (str or Path)") -> None:
    """Refuse a ``path`` argument that is not a file name (a str or an ``os.PathLike``): pathlib's own
    TypeError names no argument.

    Parameters
    ----------
    path : object
        The value given.
    hint : str
        An example of a file name, for the message.
    name : str
        The argument's name, for the message.
    allowed : str
        What is allowed, for the message.

    Raises
    ------
    ValueError
        One line naming the type given.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise _wrong_type(name, path, allowed, hint)


def _check_folder(name: str, path, target: Path) -> None:
    """Refuse a file ``target`` whose folder does not exist (a writer would fail, or make it unasked)."""
    if not target.parent.is_dir():
        what = "is a file, not a folder" if target.parent.exists() else "does not exist"
        raise ValueError(f"{name} = {str(path)!r}: the folder '{target.parent}' {what}. Hint: create it first, or "
                         "write into an existing folder")


def output_file(path, hint: str, suffix: str | None = None, name: str = "path",
                allowed: str = "a file name (str or Path)") -> Path:
    """``path`` as a ``Path`` a file can be written to, checked before any work: a file name (str or
    ``os.PathLike``), ending in ``suffix`` where given, not a folder, in a folder that exists and may be
    written to.

    Parameters
    ----------
    path : object
        The value given.
    hint : str
        An example of a file name, for the message (e.g. ``"e.g. 'velocity.vtk'"``).
    suffix : str, optional
        The suffix the file must have (e.g. ``".xdmf"``; any case).
    name : str
        The argument's name, for the message.
    allowed : str
        What is allowed of its type, for the message.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        One line naming ``name``, the path and what is wrong with it.

    Examples
    --------
    >>> output_file("k.xdmf", "e.g. 'k.xdmf'", ".xdmf", "xdmf").name
    'k.xdmf'
    """
    file_name(path, hint, name, allowed)
    if not str(path):  # Path("") is the current folder
        raise ValueError(f"{name} = '': an empty file name; allowed: {allowed}. Hint: {hint}")
    target = Path(path)
    if target.is_dir():
        raise ValueError(f"{name} = {str(path)!r}: a folder; allowed: a file name in an existing folder. Hint: "
                         f"{hint}")
    if suffix is not None and target.suffix.lower() != suffix:
        raise ValueError(f"{name} = {str(path)!r}: allowed: a file name ending in {suffix}. Hint: {hint}")
    _check_folder(name, path, target)
    if not os.access(target.parent, os.W_OK):  # the folder: a writer may replace a read-only file by a rename
        raise ValueError(f"{name} = {str(path)!r}: its folder '{target.parent}' may not be written to "
                         "(permissions). Hint: write into a folder of your own")
    return target


def figure_path(path, figure) -> None:
    """Refuse an image path ``figure.savefig`` cannot write: not a path, a suffix of no format it knows,
    or a folder that does not exist. A file object (with a ``write`` method) passes as it is.

    Parameters
    ----------
    path : object
        The ``path`` argument of the plotting function: a file name or a file object.
    figure : matplotlib.figure.Figure
        The figure to be saved (its canvas lists the formats).

    Raises
    ------
    ValueError
        One line naming the path and the allowed suffixes, or the missing folder.
    """
    if hasattr(path, "write"):  # a file object (io.BytesIO): savefig writes its default format into it
        return
    file_name(path, "e.g. 'figure.png'")
    target = Path(path)
    formats = sorted(figure.canvas.get_supported_filetypes())
    suffix = target.suffix[1:].lower()
    if suffix and suffix not in formats:  # no suffix: matplotlib writes its default format (png)
        raise ValueError(f"path = {str(path)!r}: the suffix '.{suffix}' names no image format; allowed: "
                         f"{', '.join('.' + f for f in formats)}. Hint: e.g. '{target.with_suffix('.png').name}'")
    _check_folder("path", path, target)


#: Largest relative difference between an image scene's ``source.voxel_size`` and the edges its TIFF's
#: calibration states, or between those edges, that passes without a warning: k scales with the edge
#: squared, so 1 % is 2 % in k, about the sub-voxel walls' own error at 16 voxels per grain (README,
#: "Validation and benchmarks").
VOXEL_SIZE_MISMATCH = 0.01


def calibration_mismatch(stated, voxel_size: float) -> tuple[float, bool, bool] | None:
    """How a file's stated voxel edges compare with the voxel edge a run uses.

    Parameters
    ----------
    stated : sequence of 3 (float or None), or None
        The edges (x, y, z) [m] a file states (``None``: not stated).
    voxel_size : float
        The cubic voxel's edge the run uses [m].

    Returns
    -------
    (k_factor, differs, cubic) or None
        ``k_factor``: k with the stated edges over k with ``voxel_size`` (k scales with the edge squared;
        the geometric mean of the stated edges stands for a voxel that is not a cube); ``differs``: some
        stated edge is more than :data:`VOXEL_SIZE_MISMATCH` from ``voxel_size``; ``cubic``: the stated
        edges agree within it. ``None`` where no edge is stated.
    """
    edges = [e for e in stated or () if e is not None]
    if not edges:
        return None
    k_factor = math.prod(edges) ** (2 / len(edges)) / voxel_size**2
    differs = max(abs(e / voxel_size - 1) for e in edges) > VOXEL_SIZE_MISMATCH
    return k_factor, differs, max(edges) <= min(edges) * (1 + VOXEL_SIZE_MISMATCH)


def edges_text(stated) -> str:
    """A file's stated voxel edges (x, y, z) [m] as text, "(not stated)" for an edge it leaves out.

    Examples
    --------
    >>> edges_text([1e-5, 1e-5, None])
    '1e-05 x 1e-05 x (not stated)'
    """
    return " x ".join("(not stated)" if e is None else f"{e:.4g}" for e in stated)
