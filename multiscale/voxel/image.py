"""3-D images of rocks (the ``image`` entry point): read, threshold, tile into unit cells."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from multiscale._console import progress
from multiscale._paths import image_slices
from multiscale.voxel import MAX_VOXELS
from multiscale._checks import brief, file_name, ndarray, output_file, real_number

__all__ = ["read_image", "file_voxel_size", "check_grey", "segment", "grey_level", "tile_cells", "synthetic_rock",
           "write_tiff_stack"]

log = logging.getLogger(__name__)


def _three_counts(shape) -> tuple | None:
    """``shape`` as 3 ints >= 1 (no bool, no float: numpy would take -1 as "the rest"), or None."""
    try:
        dims = tuple(shape)
    except TypeError:
        return None
    fine = len(dims) == 3 and all(isinstance(n, (int, np.integer)) and not isinstance(n, (bool, np.bool_)) and n >= 1
                                  for n in dims)
    return tuple(int(n) for n in dims) if fine else None


def _raw_shape(path: Path, shape) -> tuple:
    """``shape`` as 3 ints >= 1, or a one-line ValueError naming it."""
    if shape is None:
        raise ValueError(f"{path}: a .raw image needs shape = [nx, ny, nz]. Hint: set source.shape")
    dims = _three_counts(shape) if isinstance(shape, (list, tuple, np.ndarray)) else None
    if dims is None:
        raise ValueError(f"shape = {brief(shape, 60)}: allowed: 3 ints >= 1 (voxels nx, ny, nz of the .raw image "
                         f"{path}). Hint: e.g. shape=(64, 64, 64), whole numbers as ints (a float is not truncated)")
    return dims


def _read_raw(path: Path, shape, dtype: str, byte_order: str) -> np.ndarray:
    shape = _raw_shape(path, shape)
    item = np.dtype(dtype).itemsize
    expected = int(np.prod(shape)) * item
    size = path.stat().st_size
    if size != expected:
        raise ValueError(f"{path}: {size} bytes, but shape {list(shape)} of {dtype} needs {expected} "
                         f"({int(np.prod(shape))} voxels x {item} bytes). Hint: check source.shape and source.dtype")
    if np.dtype(dtype) == np.bool_:  # numpy would take any nonzero byte as True without a word
        raw = np.fromfile(path, dtype=np.uint8)
        if raw.size and raw.max() > 1:
            raise ValueError(f"{path}: dtype = 'bool' needs bytes 0 and 1, the file holds values up to "
                             f"{int(raw.max())}. Hint: dtype = 'uint8' with a threshold between its grey levels")
        return (raw != 0).reshape(tuple(shape))
    stored = np.dtype(dtype).newbyteorder("<" if byte_order == "little" else ">")
    return np.fromfile(path, dtype=stored).astype(np.dtype(dtype), copy=False).reshape(tuple(shape))


def _unreadable(path: Path, exc) -> ValueError:
    return ValueError(f"{path}: not a readable TIFF image ({exc}). Hint: check that the file was written "
                      "completely, or save the image as .npy")


def _pillow_pages(path: Path, shape: tuple, compression: str) -> np.ndarray:
    """The pages of ``path`` decoded by Pillow, for compressions (LZW, JPEG) that tifffile decodes only
    with the imagecodecs package, which Debian does not ship."""
    import warnings

    from PIL import Image, ImageSequence

    try:
        with warnings.catch_warnings(), Image.open(path) as tif:
            warnings.simplefilter("ignore")  # "Corrupt EXIF data" and the like: the decoding says what matters
            pages = [np.asarray(page) for page in ImageSequence.Iterator(tif)]
    except Exception as exc:  # Pillow decoding damaged bytes raises OSError, ValueError, TypeError, SyntaxError...
        raise ValueError(f"{path}: its {compression} pages could not be decoded (tifffile decodes them only with the "
                         f"imagecodecs package, which is not installed; Pillow: {_pillow_reason(exc)}). "
                         "Hint: check that the file was written completely, or save it uncompressed or with "
                         "deflate") from None
    if len({p.shape for p in pages}) > 1:
        raise ValueError(f"{path}: its pages differ in size ({sorted({p.shape for p in pages})[:4]}); a 3-D stack "
                         "needs one size. Hint: crop every slice to the same rows and columns")
    pages = np.stack(pages)
    if pages.size != int(np.prod(shape)):
        raise _unreadable(path, f"Pillow decoded {pages.shape[0]} pages of {list(pages.shape[1:])}, the file "
                                f"describes {list(shape)}")
    return pages.reshape(shape)


def _pillow_reason(exc: Exception) -> str:
    text = str(exc) or type(exc).__name__
    return f"decoder error {text}" if text.lstrip("-").isdigit() else text  # libtiff's codes come bare, e.g. -2


class _Notes(logging.Handler):
    """Keeps what tifffile logs while it parses a file, for the one-line error (or a warning) of ours."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.notes: list[str] = []

    def emit(self, record):
        self.notes.append(record.getMessage())


def _tiff_pages(path: Path) -> np.ndarray:
    """The one image of a TIFF file as ``[page, row, column]`` (``[row, column]`` for one page).

    tifffile reads the file's layout: ImageJ's stacks over 4 GB keep one page header for all their
    slices (a reader of page headers sees one slice), and OME-TIFF and ImageJ hyperstacks name their
    axes, so that colour, channels and time points are refused rather than taken for slices."""
    tifflog, notes = logging.getLogger("tifffile"), _Notes()
    tifflog.addHandler(notes)
    propagate, tifflog.propagate = tifflog.propagate, False
    try:
        pages, shape, compression = _parse_tiff(path, notes.notes)
    finally:
        tifflog.removeHandler(notes)
        tifflog.propagate = propagate
    for note in notes.notes:
        log.warning("%s: tifffile: %s", path, note)
    return pages if pages is not None else _pillow_pages(path, shape, compression)


def _parse_tiff(path: Path, notes: list) -> tuple:
    """``(pages, shape, compression)`` of :func:`_tiff_pages`; pages ``None`` where tifffile lacks the codec.
    A page that tifffile cannot reach (a file cut short) is an error: the series would end without a word."""
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            series = tif.series
            if not series:
                raise _unreadable(path, "; ".join(notes) or "no image in it")
            if len(series) != 1:
                raise ValueError(f"{path}: holds {len(series)} images (pages of different sizes or kinds: "
                                 f"{[list(s.shape) for s in series][:4]}); a 3-D stack needs one size. Hint: crop "
                                 "every slice to the same rows and columns, or save one image per file")
            damage = [note for note in notes if any(w in note for w in ("offset", "truncat", "corrupt"))]
            if damage:
                raise _unreadable(path, "; ".join(damage))
            axes, shape = series[0].axes, series[0].shape
            compression = getattr(tif.pages[0].compression, "name", str(tif.pages[0].compression))
            kept = [(a, n) for a, n in zip(axes, shape) if n > 1 or a in "YX"]
            if "S" in dict(kept):
                raise ValueError(f"{path}: colour pages ({dict(kept)['S']} samples per voxel, axes {axes}); "
                                 "allowed: one grey value per voxel. Hint: convert it to grey, e.g. Fiji's Image > "
                                 "Type > 8-bit")
            if len(kept) > 3 or [a for a, _ in kept[-2:]] != ["Y", "X"] or (len(kept) == 3 and kept[0][0] not in "ZIQ"):
                raise ValueError(f"{path}: a {len(kept)}-D image (axes {axes}, shape {list(shape)}); expected "
                                 "one stack of slices (z, rows, columns). Hint: save each channel or time point "
                                 "as a stack of its own; a z stack that Fiji shows as channels or frames: Image > "
                                 "Properties, or tifffile.imwrite(..., imagej=True, metadata={'axes': 'ZYX'})")
            shape = tuple(n for _, n in kept)
            try:
                pages = series[0].asarray().reshape(shape)
            except ValueError as exc:
                if "imagecodecs" not in str(exc):
                    raise
                pages = None
    except ValueError as exc:
        if str(exc).startswith(f"{path}:"):
            raise
        raise _unreadable(path, exc) from None
    except PermissionError:
        raise
    except MemoryError:
        raise ValueError(f"{path}: does not fit in this machine's memory. Hint: crop the image to the region to "
                         "analyse") from None
    except Exception as exc:  # tifffile parsing foreign bytes: TiffFileError, struct.error, KeyError, EOFError, ...
        raise _unreadable(path, str(exc) or type(exc).__name__) from None
    return pages, shape, compression


def _read_tiff(path: Path) -> np.ndarray:
    pages = _tiff_pages(path)
    if pages.ndim == 2:
        raise ValueError(f"{path}: one page (a 2-D image of {pages.shape[0]} rows and {pages.shape[1]} columns), "
                         "expected a 3-D stack. Hint: save all slices as one multi-page TIFF, or give the folder "
                         "of slices as source.path")
    return np.ascontiguousarray(pages.transpose(2, 1, 0))  # [z, y, x] -> [x, y, z]


def _read_slices(folder: Path) -> np.ndarray:
    files = image_slices(folder)
    if not files:
        raise ValueError(f"{folder}: is a directory with no .tif or .tiff slices in it. Hint: name the image file "
                         "itself, or a folder of 2-D TIFF slices (one per z)")
    stack = None
    for k, name in enumerate(progress(files, "image slices")):  # thousands of slices take minutes
        page = _tiff_pages(name)
        check_grey(page, str(name))  # names the slice that holds a NaN
        if page.ndim != 2:
            raise ValueError(f"{name}: {page.shape[0]} pages; a folder of slices needs one 2-D page per file. "
                             "Hint: give a multi-page TIFF itself as source.path")
        if stack is None:
            stack = np.empty((len(files),) + page.shape, page.dtype)
        elif page.shape != stack.shape[1:] or page.dtype != stack.dtype:
            raise ValueError(f"{name}: a slice of {list(page.shape)} {page.dtype}, but {files[0].name} is of "
                             f"{list(stack.shape[1:])} {stack.dtype}; the slices of a folder must match. Hint: "
                             "keep only one image's slices in the folder")
        stack[k] = page
    log.info("image %s: %d slices (%s .. %s)", folder, len(files), files[0].name, files[-1].name)
    return np.ascontiguousarray(stack.transpose(2, 1, 0))


def _read_npy(path: Path) -> np.ndarray:
    with open(path, "rb") as f:
        magic = f.read(6)
    if magic != b"\x93NUMPY":
        raise ValueError(f"{path}: not a .npy file (it does not start with numpy's magic bytes). Hint: write it "
                         "with numpy.save, or name a .raw file with source.shape and source.dtype")
    try:
        return np.load(path, allow_pickle=False)
    except ValueError as exc:
        if "pickle" in str(exc):
            raise ValueError(f"{path}: holds Python objects (a pickled array), not numbers. Hint: save a numeric "
                             "array, e.g. numpy.save(path, image.astype(numpy.uint8))") from None
        raise ValueError(f"{path}: not a readable .npy array ({exc}). Hint: write it again with numpy.save") from None
    except (OSError, EOFError) as exc:
        raise ValueError(f"{path}: not a readable .npy array ({exc or 'the file ends early'}). Hint: write it again "
                         "with numpy.save") from None


def _side(solid) -> str:
    if not (isinstance(solid, str) and solid in ("above", "below")):
        raise ValueError(f"solid = {brief(solid, 60)}: must be 'above' or 'below' (which side of the threshold is "
                         "grain). Hint: 'above' for bright grains, as in most micro-CT images")
    return solid


def _threshold(threshold) -> float:
    if isinstance(threshold, (bool, np.bool_)) or not isinstance(threshold, (int, float, np.integer, np.floating)) \
            or not np.isfinite(threshold):
        raise ValueError(f"threshold = {brief(threshold, 60)}: must be a finite grey value (one real number). Hint: "
                         "pick a value between the pore and grain grey levels")
    return float(threshold)


def _whole(name: str, value, least: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < least:
        raise ValueError(f"{name} = {brief(value, 60)}: must be an int >= {least}. Hint: pass a whole number")
    return int(value)


def check_grey(image: np.ndarray, where: str) -> None:
    """Refuse an image whose values are not finite real numbers (``where`` names it in the message).

    Parameters
    ----------
    image : ndarray
        The grey (or binary) image.
    where : str
        What the message calls the image (its path, or a scene key).

    Raises
    ------
    ValueError
        Complex, text or object elements, or NaN / infinite voxels (with their count).

    Examples
    --------
    >>> check_grey(np.array([1.0, np.nan]), "rock.npy")
    Traceback (most recent call last):
    ...
    ValueError: rock.npy: 1 of 2 voxels are NaN or infinite; allowed: finite grey values only ...
    """
    kind = image.dtype.kind
    if kind == "c":
        raise ValueError(f"{where}: complex values ({image.dtype}); allowed: bool, integer or real grey values. "
                         "Hint: save np.abs(image) or image.real")
    if kind not in "biuf":
        raise ValueError(f"{where}: elements of type {image.dtype}; allowed: bool, integer or real grey values. "
                         "Hint: save the grey values as numbers")
    if kind == "f":
        bad = int(np.count_nonzero(~np.isfinite(image)))
        if bad:
            raise ValueError(f"{where}: {bad} of {image.size} voxels are NaN or infinite; allowed: finite grey "
                             "values only (a NaN would count as pore). Hint: fill them, e.g. np.nan_to_num, "
                             "or crop them away")


def read_image(path, shape=None, dtype: str = "uint8", byte_order: str = "little") -> np.ndarray:
    """A 3-D grey (or binary) image indexed ``[x, y, z]``.

    Parameters
    ----------
    path : str or Path
        ``.npy`` (array as saved, ``[x, y, z]``); ``.raw`` (no header, C order with ``shape``
        ``[nx, ny, nz]`` and ``dtype``, so x varies slowest); ``.tif``/``.tiff`` stack (one
        page per z slice, rows = y, columns = x; ImageJ and OME-TIFF stacks, BigTIFF); or a folder
        of 2-D TIFF slices, one file per z in the natural order of their names
        (:func:`multiscale._paths.image_slices`).
    shape : sequence of 3 int
        Needed for ``.raw``: voxels ``[nx, ny, nz]``, each an int >= 1 (not a float or a bool).
    dtype : str
        Element type of a ``.raw`` file.
    byte_order : {"little", "big"}
        Byte order of a ``.raw`` file's multi-byte elements: Fiji's "Save As > Raw Data" writes
        big-endian unless its Intel byte order option is set.

    Returns
    -------
    ndarray, shape (nx, ny, nz)
        The image, of the file's element type (bool, integer or real; in the machine's byte order).

    Raises
    ------
    ValueError
        ``path`` not a file name or naming nothing; for ``.raw``, a ``shape`` that is not 3 ints >= 1;
        wrong size, not 3-D (a single page, colour,
        channels or time points), empty, an unreadable file, slices of a folder that differ,
        elements that are not finite real numbers (see :func:`check_grey`), with the reason and the
        path.
    """
    file_name(path, "e.g. 'rock.npy', or a folder of .tif slices")
    path = Path(path)
    suffix = path.suffix.lower()
    if byte_order not in ("little", "big"):
        raise ValueError(f"byte_order = {brief(byte_order, 60)}: must be 'little' or 'big'. Hint: 'big' for "
                         "Fiji's default raw data")
    readers = {".npy": _read_npy, ".raw": lambda p: _read_raw(p, shape, dtype, byte_order), ".tif": _read_tiff,
               ".tiff": _read_tiff}
    if not path.is_dir() and suffix not in readers:
        raise ValueError(f"{path}: unknown image type {suffix!r}; allowed: .npy, .raw, .tif, .tiff or a folder of "
                         ".tif slices. Hint: save it as .npy")
    if not path.exists():
        raise ValueError(f"{path}: no such file or folder; allowed: an existing image file or folder of slices. "
                         "Hint: check the name (a relative path is read from the current folder)")
    image = _read_slices(path) if path.is_dir() else readers[suffix](path)
    if image.ndim != 3:
        raise ValueError(f"{path}: a {image.ndim}-D array of shape {list(image.shape)}, expected a 3-D image. "
                         "Hint: stack the slices into one [x, y, z] array")
    if image.size == 0:
        raise ValueError(f"{path}: an empty image (shape {list(image.shape)}); allowed: at least one voxel per "
                         "axis. Hint: check the file was written completely")
    if not path.is_dir():  # a folder's slices were checked one by one, each named
        check_grey(image, str(path))
    log.info("image %s: %s voxels of %s", path.name, list(image.shape), image.dtype)
    return image


#: Length units as ImageJ (``unit=``, ``yunit=``, ``zunit=``) and OME (``PhysicalSizeXUnit``) write them,
#: lower-cased, in metres. ImageJ's ``pixel``, and the ``inch`` of an uncalibrated image's 72 dots per
#: inch, are not voxel sizes and are not in the table.
LENGTH_UNITS = {"m": 1.0, "meter": 1.0, "metre": 1.0, "cm": 1e-2, "centimeter": 1e-2, "mm": 1e-3, "millimeter": 1e-3,
                "um": 1e-6, "\u00b5m": 1e-6, "\u03bcm": 1e-6, "micron": 1e-6, "microns": 1e-6, "micrometer": 1e-6,
                "micrometre": 1e-6, "nm": 1e-9, "nanometer": 1e-9, "\u00e5": 1e-10, "angstrom": 1e-10, "pm": 1e-12}


def file_voxel_size(path) -> tuple | None:
    """The voxel edges (x, y, z) [m] that a TIFF's own calibration states, or ``None``.

    Read as ImageJ (Fiji) reads its own files -- the pixel width and height from the X and Y
    resolution tags (pixels per unit), the depth from ``spacing`` (1 where a stack leaves it out), in
    ``unit`` or the axis's own ``yunit`` / ``zunit`` -- or from OME-XML's ``PhysicalSizeX``, ``Y`` and
    ``Z`` with their units (micrometres where none is named). A folder of slices is read from its first
    slice; one slice has no depth, so z is ``None`` there, as is any edge stated in a unit that is not a
    length or as a value that is not a positive number.

    Parameters
    ----------
    path : str or Path
        An image as :func:`read_image` takes it.

    Returns
    -------
    tuple of 3 (float or None), or None
        The edges [m]; ``None`` for a ``.npy`` or ``.raw`` file, a TIFF without ImageJ or OME
        calibration or whose metadata cannot be parsed, or one with no edge in a length unit.
        Plain TIFF resolution tags (dots per inch, 72 by default) are not read: they describe print.
    """
    import tifffile

    path = Path(path)
    if path.is_dir():
        slices = image_slices(path)
        if not slices:
            return None
        path = slices[0]
    if path.suffix.lower() not in (".tif", ".tiff"):
        return None
    try:
        with tifffile.TiffFile(path) as tif:
            edges = _ome_edges(tif.ome_metadata) if tif.is_ome else _imagej_edges(tif)
    except Exception as exc:  # noqa: BLE001 -- read_image names what is wrong with the file; this is a check
        log.debug("%s: calibration not read (%s)", path, exc)
        return None
    if edges is None:
        return None
    edges = tuple(e if e is not None and 0 < e < np.inf else None for e in edges)
    return None if all(e is None for e in edges) else edges


def _unit_scale(unit) -> float | None:
    """Metres per ``unit`` as ImageJ or OME writes it (ImageJ escapes non-ASCII as ``\\uXXXX``), or ``None``."""
    import re

    if unit is None:
        return None
    text = re.sub(r"\\u([0-9a-fA-F]{4})", lambda m: chr(int(m.group(1), 16)), str(unit))
    return LENGTH_UNITS.get(text.strip().lower())


def _ome_edges(xml: str) -> tuple | None:
    import xml.etree.ElementTree as ET

    pixels = next((e for e in ET.fromstring(xml).iter() if e.tag.rsplit("}", 1)[-1] == "Pixels"), None)
    if pixels is None:
        return None
    out = []
    for axis in "XYZ":
        value, scale = pixels.get(f"PhysicalSize{axis}"), _unit_scale(pixels.get(f"PhysicalSize{axis}Unit", "um"))
        out.append(float(value) * scale if value is not None and scale else None)
    return tuple(out)


def _imagej_edges(tif) -> tuple | None:
    meta = tif.imagej_metadata
    if not tif.is_imagej or not meta or "unit" not in meta:
        return None
    unit = _unit_scale(meta["unit"])
    tags = tif.pages[0].tags
    scales = [unit, _unit_scale(meta["yunit"]) if "yunit" in meta else unit,
              _unit_scale(meta["zunit"]) if "zunit" in meta else unit]
    # ImageJ's one exception to ignoring the TIFF's resolution unit: pixels per centimetre with unit=um
    per_cm = "ResolutionUnit" in tags and int(tags["ResolutionUnit"].value) == 3 and str(meta["unit"]) == "um"
    out = []
    for name, scale in zip(("XResolution", "YResolution"), scales):
        per_unit = tags[name].value if name in tags else None  # pixels per unit, a rational
        out.append(scale * per_unit[1] / per_unit[0] * (1e4 if per_cm else 1) if scale and per_unit and per_unit[0]
                   else None)
    stack = tif.series[0].ndim >= 3 and int(meta.get("slices", meta.get("images", 1))) > 1
    spacing = abs(float(meta.get("spacing", 1.0)))  # ImageJ leaves out spacing=1 and reads a negative one as positive
    out.append(scales[2] * spacing if stack and scales[2] else None)
    return tuple(out)


def segment(image: np.ndarray, threshold: float, solid: str = "above") -> np.ndarray:
    """Binary solid mask: voxels above (or below) ``threshold`` are solid.

    Parameters
    ----------
    image : ndarray
        Grey image.
    threshold : float
        Grey value between the pore and grain levels (voxels equal to it are pore).
    solid : {"above", "below"}
        Which side of the threshold is solid.

    Returns
    -------
    ndarray of bool, shaped like ``image``
        ``True`` = solid.

    Raises
    ------
    ValueError
        When ``solid`` is neither "above" nor "below", ``threshold`` is not a finite number,
        every voxel lands on one side (the threshold is outside the grey range), or the image is
        empty or not of finite real numbers (:func:`check_grey`).

    Examples
    --------
    >>> segment(np.array([[[10, 200], [50, 220]]]), 100)
    array([[[False,  True],
            [False,  True]]])
    """
    _side(solid)
    _threshold(threshold)
    image = np.asarray(image)
    check_grey(image, "image")
    _check_voxels(image)
    mask = _solid_mask(image, threshold, solid)
    _check_both_sides(mask, image, threshold)
    return mask


def _check_voxels(image: np.ndarray) -> None:
    """Refuse an empty image (its mean would be NaN)."""
    if image.size == 0:
        raise ValueError("image: empty (no voxel); allowed: at least one voxel. Hint: check the crop")


def _solid_mask(image: np.ndarray, threshold, solid: str) -> np.ndarray:
    """Where ``image`` is solid: above ``threshold`` (``solid = "above"``) or below it."""
    return image > threshold if solid == "above" else image < threshold


def _check_both_sides(mask: np.ndarray, image: np.ndarray, threshold) -> None:
    """Refuse a threshold that puts every voxel on one side (outside the image's grey range)."""
    fraction = float(mask.mean())
    if fraction in (0.0, 1.0):
        raise ValueError(f"source.threshold = {threshold!r}: makes every voxel {'solid' if fraction else 'pore'} "
                         f"(grey values span {float(image.min())!r} .. {float(image.max())!r}). Hint: pick a "
                         "threshold between the pore and grain grey levels")


def grey_level(image: np.ndarray, threshold: float, solid: str = "above") -> np.ndarray:
    """Level set of the wall from a grey image: > 0 in the pore, <= 0 in the solid (as :func:`segment`).

    The grey value's distance from ``threshold``, in units of the image's grey step (the spread
    between its 5th and 95th percentiles): along a link, the zero crossing of its linear
    interpolation -- where the lattice Boltzmann solver puts the wall (``wall_level``) -- is where
    the grey value interpolated between the voxel centres passes the threshold, the classic
    sub-voxel surface of a CT image.  A two-level image with its threshold midway gives the
    halfway walls of the voxel staircase.

    Parameters
    ----------
    image : ndarray
        Grey image.
    threshold : float
        Grey value of the wall.
    solid : {"above", "below"}
        Which side of the threshold is solid (as for :func:`segment`).

    Returns
    -------
    ndarray of float64, shaped like ``image``
        Level [grey steps]: > 0 in the pore, <= 0 in the solid; a pore voxel at the threshold gets
        :data:`TIE_LEVEL` (its wall passes through its centre).

    Raises
    ------
    ValueError
        When ``solid`` is neither "above" nor "below", ``threshold`` is not a finite number or
        puts every voxel on one side (as :func:`segment`), or the image is empty or not of
        finite real numbers (:func:`check_grey`).

    Examples
    --------
    A two-level image (0 pore, 100 grain) with its threshold midway: levels +-1/2.

    >>> grey_level(np.array([0, 100] * 5).reshape(2, 5, 1), 50)[0, :2, 0]
    array([ 0.5, -0.5])
    """
    _side(solid)
    threshold = _threshold(threshold)
    image = np.asarray(image)
    check_grey(image, "image")
    _check_voxels(image)
    grey = image.astype(np.float64)
    level = _grey_steps(grey, threshold, solid)
    # as segment (its very mask): all pore or all solid has no wall
    _check_both_sides(_solid_mask(image, threshold, solid), image, threshold)
    # a grey value at the threshold is pore, whose level must be > 0 (lbm.permeability refuses 0 there):
    # the wall passes through that voxel's centre, TIE_LEVEL of a grey step beside it
    level[level == 0] = TIE_LEVEL
    return level


def _grey_steps(grey: np.ndarray, threshold: float, solid: str) -> np.ndarray:
    """The grey values' signed distance from ``threshold`` in grey steps (see :func:`grey_level`); where
    the step or a distance passes float64 (grey values near +-1e308), of the halved values, which are
    exact and give the same ratios."""
    with np.errstate(over="ignore", invalid="ignore"):  # caught below
        step = float(np.percentile(grey, 95) - np.percentile(grey, 5)) or 1.0
        # segment: solid where grey > threshold ("above"), so the pore has threshold - grey >= 0
        level = ((threshold - grey) if solid == "above" else (grey - threshold)) / step
        if np.isfinite(step) and np.isfinite(level).all():
            return level
        half, middle = grey * 0.5, threshold * 0.5
        step = float(np.percentile(half, 95) - np.percentile(half, 5)) or 0.5
        level = ((middle - half) if solid == "above" else (half - middle)) / step
    if not np.isfinite(level).all():
        raise ValueError(f"image: grey values from {float(grey.min())!r} to {float(grey.max())!r} lie beyond "
                         f"float64 in grey steps of {2 * step:.3g} (the spread of the 5th to 95th percentiles); "
                         "allowed: levels within float64. Hint: rescale the grey values, e.g. to 0 .. 255")
    return level


#: Level [grey steps] of a pore voxel whose grey value equals the threshold (see :func:`grey_level`)
TIE_LEVEL = 1e-6


def tile_cells(solid: np.ndarray, cell_voxels: int, max_cells: int | None = None):
    """Cubic cells of ``cell_voxels`` tiling the image (a centred block of them).

    With ``max_cells`` the block shrinks, its longest side first, until it holds at most that
    many cells.

    Parameters
    ----------
    solid : ndarray, shape (nx, ny, nz)
        The image (a mask or a level set).
    cell_voxels : int
        Cell edge [voxels].
    max_cells : int, optional
        Most cells kept.

    Returns
    -------
    grid : tuple of 3 int
        The block's cell counts (nx, ny, nz).
    cells : list of ndarray
        The cell images (``cell_voxels`` cubed, contiguous copies) in C order of their grid index:
        their tensors stacked, ``np.reshape(k, grid + (3, 3))``, are the field
        :func:`multiscale.upscale.effective_permeability` takes (cell (i, j, k) at ``k_cells[i, j, k]``).

    Raises
    ------
    ValueError
        When ``solid`` is not 3-D, ``cell_voxels`` is not an int >= 1, ``max_cells`` is neither
        None nor an int >= 1, or not one cell fits in the image.

    Examples
    --------
    >>> grid, cells = tile_cells(np.zeros((5, 4, 4), dtype=bool), 2)
    >>> grid, len(cells), cells[0].shape
    ((2, 2, 2), 8, (2, 2, 2))
    >>> tile_cells(np.zeros((5, 4, 4), dtype=bool), 2, max_cells=4)[0]
    (1, 2, 2)
    """
    solid = np.asarray(solid)
    if solid.ndim != 3:
        raise ValueError(f"solid: a {solid.ndim}-D array of shape {list(solid.shape)}; allowed: a 3-D image. "
                         "Hint: stack the slices into one [x, y, z] array")
    cell_voxels = _whole("source.cell_voxels", cell_voxels, 1)
    if max_cells is not None:
        max_cells = _whole("source.max_cells", max_cells, 1)
    counts = [n // cell_voxels for n in solid.shape]
    if min(counts) < 1:
        raise ValueError(f"source.cell_voxels = {cell_voxels}: larger than the image {list(solid.shape)}; allowed: "
                         f"at most {min(solid.shape)}. Hint: smaller cells")
    while max_cells is not None and int(np.prod(counts)) > max_cells:
        counts[int(np.argmax(counts))] -= 1
    start = [(n - c * cell_voxels) // 2 for n, c in zip(solid.shape, counts)]
    cells = []
    for i in range(counts[0]):
        for j in range(counts[1]):
            for k in range(counts[2]):
                lo = [s + q * cell_voxels for s, q in zip(start, (i, j, k))]
                cells.append(np.ascontiguousarray(solid[lo[0]:lo[0] + cell_voxels, lo[1]:lo[1] + cell_voxels,
                                                        lo[2]:lo[2] + cell_voxels]))
    return tuple(counts), cells


def _rock_args(shape, porosity, grain_radius, seed) -> tuple:
    """Validated arguments of :func:`synthetic_rock` (one-line ValueError naming the bad one)."""
    dims = _three_counts(shape)
    if dims is None:
        raise ValueError(f"shape = {brief(shape, 60)}: must be 3 ints >= 1 (voxels nx, ny, nz). Hint: e.g. (64, 64, 64)")
    total = int(np.prod(dims, dtype=object))  # Python ints: no int64 wrap
    if total > MAX_VOXELS:
        raise ValueError(f"shape = {brief(shape, 60)}: {total:.3g} voxels; allowed: at most {MAX_VOXELS:.3g} "
                         "(multiscale.voxel.MAX_VOXELS, voxelize's limit: the image and its masks would not fit in "
                         "memory). Hint: a smaller image, e.g. (256, 256, 256)")
    if isinstance(porosity, (bool, np.bool_)) or not isinstance(porosity, (int, float, np.integer, np.floating)) \
            or not 0.05 <= porosity < 1:
        raise ValueError(f"porosity = {brief(porosity, 60)}: must be a pore fraction in [0.05, 1). Hint: e.g. 0.25")
    if isinstance(grain_radius, (bool, np.bool_)) \
            or not isinstance(grain_radius, (int, float, np.integer, np.floating)) \
            or not (np.isfinite(grain_radius) and grain_radius >= 1):
        raise ValueError(f"grain_radius = {brief(grain_radius, 60)}: must be a finite radius >= 1 voxel (a smaller "
                         "grain covers few voxel centres or none, so the pore fraction would fall ever more slowly "
                         "or never). Hint: e.g. min(shape) / 10")
    return tuple(int(n) for n in dims), float(porosity), float(grain_radius), _whole("seed", seed, 0)


def _window(centre: float, r: float, n: int) -> np.ndarray:
    """Voxel indices along one periodic axis of ``n`` voxels within ``r`` of ``centre`` (a superset, no repeats)."""
    first, last = int(np.floor(centre - r)), int(np.ceil(centre + r))
    return np.arange(n) if last - first + 1 >= n else np.arange(first, last + 1) % n


def synthetic_rock(shape=(64, 64, 64), porosity: float = 0.25, grain_radius: float = 6.0, seed: int = 0) -> np.ndarray:
    """A grey image (uint8, grains 200, pores 50) of overlapping spherical grains, periodic.

    Grains are added at random until the pore fraction falls to ``porosity``: a stand-in for
    a micro-CT image of a well-sorted sandstone, for demos and tests.  Each grain paints only the
    voxels near it, so the time grows with the image's voxels, not with their square.

    Parameters
    ----------
    shape : tuple of 3 int
        Voxels (nx, ny, nz), each >= 1, at most :data:`multiscale.voxel.MAX_VOXELS` in all.
    porosity : float
        Pore fraction to reach [-], in [0.05, 1); the image's is at most this.
    grain_radius : float
        Mean grain radius [voxels], finite and >= 1 (each grain drawn within 0.8 to 1.2 times it;
        smaller grains cover few voxel centres or none, and the pore fraction would fall ever
        more slowly, or never at radius 0).
    seed : int
        Seed of the random generator (the image is reproducible), >= 0.

    Returns
    -------
    ndarray of uint8, shape ``shape``
        200 in the grains, 50 in the pores.

    Raises
    ------
    ValueError
        ``shape`` not 3 ints >= 1 or of more voxels than :data:`multiscale.voxel.MAX_VOXELS`,
        ``porosity`` outside [0.05, 1), ``grain_radius`` not finite or below 1 voxel, or ``seed``
        not an int >= 0; grains so large for the image that the pore
        fraction reached is below half the one asked (the target cannot be met).

    Examples
    --------
    >>> rock = synthetic_rock((16, 16, 16), porosity=0.3, grain_radius=3.0)
    >>> rock.dtype, np.unique(rock).tolist(), bool(0.25 < (rock == 50).mean() <= 0.3)
    (dtype('uint8'), [50, 200], True)
    """
    shape, porosity, grain_radius, seed = _rock_args(shape, porosity, grain_radius, seed)
    rng = np.random.default_rng(seed)
    solid = np.zeros(shape, dtype=bool)
    total, count = solid.size, 0
    while 1.0 - count / total > porosity:
        centre = rng.uniform(0, 1, 3) * np.asarray(shape)
        r = grain_radius * rng.uniform(0.8, 1.2)
        window = np.ix_(*(_window(c, r, n) for c, n in zip(centre, shape)))
        # minimum-image distance: the image is periodic like a unit cell
        d2 = sum(((g - c + n / 2) % n - n / 2) ** 2 for g, c, n in zip(window, centre, shape))
        old = solid[window]
        count += int(np.count_nonzero((d2 <= r * r) & ~old))
        solid[window] = old | (d2 <= r * r)
    _check_rock_porosity(1.0 - count / total, porosity, grain_radius, shape)
    return np.where(solid, 200, 50).astype(np.uint8)


def _check_rock_porosity(reached: float, porosity: float, grain_radius: float, shape: tuple) -> None:
    """Refuse a rock whose last grain took the pore fraction far below the one asked: grains too large for
    the image (a grain of radius 1e6 voxels had filled it all, porosity 0, without a word)."""
    if reached < porosity / 2:
        raise ValueError(f"grain_radius = {grain_radius!r}: grains this large in an image of {list(shape)} voxels "
                         f"reach a pore fraction of {reached:.3g}, not the {porosity!r} asked (a grain fills much "
                         "of the image); allowed: grains that leave at least half the pore fraction asked. Hint: a "
                         "smaller grain_radius, e.g. min(shape) / 10, or a larger image")


#: The element types Pillow writes as TIFF pages (``Image.fromarray``): bool, integers of up to 32 bits,
#: float32 and float64 (stored as float32); it refuses int64, uint64 and float16 with its own TypeError.
TIFF_DTYPES = ("bool", "uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64")


def _tiff_target(path, image) -> tuple[Path, np.ndarray]:
    """The destination and image of :func:`write_tiff_stack`, checked before Pillow sees them (one-line
    ValueError naming the argument): a ``.tif`` name in an existing folder, a 3-D array of at least one
    voxel per axis, of an element type a TIFF page holds, with finite values."""
    target = output_file(path, "e.g. 'rock.tif'")
    if target.suffix.lower() not in (".tif", ".tiff"):
        raise ValueError(f"path = {str(path)!r}: allowed: a file name ending in .tif or .tiff (Pillow picks the "
                         "format by the suffix). Hint: e.g. 'rock.tif'")
    image = ndarray("image", image, "a 3-D [x, y, z] array", "pass a numpy array of shape (nx, ny, nz)")
    if image.ndim != 3 or image.size == 0:
        raise ValueError(f"image = {brief(image)}: shape {image.shape}; allowed: a 3-D [x, y, z] array with at least "
                         "one voxel per axis (each z slice becomes a page). Hint: a 2-D slice is image[:, :, None]")
    check_grey(image, f"image = {brief(image)}")  # complex, text, objects, NaN and inf
    if image.dtype.name not in TIFF_DTYPES:
        raise ValueError(f"image = {brief(image)}: elements of {image.dtype}; allowed: {', '.join(TIFF_DTYPES)} "
                         "(what a TIFF page holds). Hint: cast it, e.g. image.astype(np.uint8) for grey levels "
                         "0-255, np.uint16 or np.float32")
    return target, image


def write_tiff_stack(path, image: np.ndarray, voxel_size: float | None = None) -> None:
    """Write a 3-D ``[x, y, z]`` image (uint8 for grey levels) as a multi-page TIFF (one page per z), as
    :func:`read_image` reads it.

    Parameters
    ----------
    path : str or Path
        Destination ``.tif`` or ``.tiff`` (LZW-compressed), in a folder that exists.
    image : array_like, shape (nx, ny, nz)
        The image, of at least one voxel per axis and finite values of one of :data:`TIFF_DTYPES`;
        each z slice is a page of rows y and columns x.
    voxel_size : float, optional
        Voxel edge [m], written as ImageJ's calibration in micrometres (pixel width and height in
        the resolution tags, voxel depth as ``spacing``), so that Fiji shows the scale and
        :func:`file_voxel_size` reads it back (to about 1e-8, the resolution tags' rational).

    Raises
    ------
    ValueError
        One line naming the argument, before anything is written: a ``path`` that is not a ``.tif``
        or ``.tiff`` file name in an existing folder that may be written to; an ``image`` that is not
        3-D, has an empty axis, holds complex, text or object elements, NaN or infinite values, or
        elements of a type not in :data:`TIFF_DTYPES`; a ``voxel_size`` that is not a positive finite
        number.
    """
    from PIL import Image, TiffImagePlugin

    path, image = _tiff_target(path, image)
    options, slices = {}, image.shape[2]
    if voxel_size is not None:  # checked before any page is made
        um = real_number("voxel_size", voxel_size, "a finite voxel edge > 0 [m]", "e.g. 5e-6 for 5-um voxels, or "
                         "leave it out for no calibration", lambda v: v > 0) * 1e6
        info = TiffImagePlugin.ImageFileDirectory_v2()
        info[270] = (f"ImageJ=1.54f\nimages={slices}\nslices={slices}\nunit=micron\nspacing={um!r}\n"
                     "loop=false\n")  # 270: ImageDescription, where ImageJ keeps its calibration
        options = {"tiffinfo": info, "resolution": 1 / um, "resolution_unit": 1}  # pixels per micron, no unit
    pages = [Image.fromarray(np.ascontiguousarray(image[:, :, k].T)) for k in range(slices)]
    pages[0].save(path, save_all=True, append_images=pages[1:], compression="tiff_lzw", **options)
