"""Versions of multiscale and of the stack it runs on (for ``info`` and run manifests).

Both functions are cached for the life of the process: the stack does not change under a running
program, and asking LIGGGHTS costs a process start.
"""

from __future__ import annotations

import functools
import importlib.metadata
import importlib.util
import platform
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import multiscale
from multiscale._subprocess import mpi_free_env

# distribution names of the Debian packages' Python modules
_DISTRIBUTIONS = {
    "numpy": "numpy",
    "dolfinx": "fenics-dolfinx",
    "petsc4py": "petsc4py",
    "mpi4py": "mpi4py",
    "numba": "numba",
    "scipy": "scipy",
    "networkx": "networkx",
    "tifffile": "tifffile",  # the image entry point's TIFF reader, and Pillow its decoder of LZW pages
    "pillow": "pillow",
    "matplotlib": "matplotlib",  # every figure of the report
}


@functools.lru_cache(maxsize=None)
def liggghts_version(executable: str = "liggghts") -> str | None:
    """The version LIGGGHTS prints for ``-h``.

    It runs in a temporary folder (LIGGGHTS writes ``log.liggghts`` where it starts), without the
    MPI job wiring of this process.

    Parameters
    ----------
    executable : str
        Name or path of the LIGGGHTS binary.

    Returns
    -------
    str or None
        E.g. ``"3.8.0"``; ``None`` when the binary is not on ``PATH``, fails or prints no version.
    """
    path = shutil.which(executable)
    if path is None:
        return None
    try:
        with tempfile.TemporaryDirectory(prefix="multiscale-liggghts-") as folder:
            out = subprocess.run([path, "-h"], capture_output=True, text=True, timeout=30, cwd=folder,
                                 stdin=subprocess.DEVNULL, env=mpi_free_env()).stdout
    except (OSError, subprocess.TimeoutExpired):
        return None
    for line in out.splitlines():
        if "Version" in line:
            return line[line.index("Version") + len("Version"):].strip(" ,)").split(",")[0].strip()
    return None


def versions(liggghts: bool = True) -> dict[str, str | None]:
    """Versions of multiscale, Python and the stack, read without importing the heavy modules.

    Parameters
    ----------
    liggghts : bool
        Also ask the LIGGGHTS binary (:func:`liggghts_version`).

    Returns
    -------
    dict
        Package name -> version string, ``None`` for what is not installed (a new dict each call).
    """
    return dict(_versions(liggghts))


@functools.lru_cache(maxsize=None)
def _versions(liggghts: bool) -> dict[str, str | None]:
    out: dict[str, str | None] = {"multiscale": multiscale.__version__, "python": platform.python_version()}
    for name, dist in _DISTRIBUTIONS.items():
        try:
            out[name] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    out["gmsh"] = _gmsh_version()
    if liggghts:
        out["liggghts"] = liggghts_version()
    return out


def _gmsh_version() -> str | None:
    """gmsh's version (the FEM's mesher): its package metadata (PyPI's wheel), else the API version in its
    module's text (Debian's python3-gmsh has no metadata, and importing it loads the whole library);
    ``"unknown"`` for a module found without either, ``None`` where there is none."""
    try:
        return importlib.metadata.version("gmsh")
    except importlib.metadata.PackageNotFoundError:
        pass
    spec = importlib.util.find_spec("gmsh")
    if spec is None or not spec.origin:
        return None
    try:
        found = re.search(r'^GMSH_API_VERSION\s*=\s*"([^"]+)"', Path(spec.origin).read_text(errors="replace"),
                          re.MULTILINE)
    except OSError:
        found = None
    return found.group(1) if found else "unknown"
