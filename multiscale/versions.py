"""Versions of multiscale and of the stack it runs on (for ``info`` and run manifests)."""

from __future__ import annotations

import importlib.metadata
import platform
import shutil
import subprocess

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
}


def liggghts_version(executable: str = "liggghts") -> str | None:
    """The version line LIGGGHTS prints (``None`` when the binary is not on PATH)."""
    path = shutil.which(executable)
    if path is None:
        return None
    try:
        out = subprocess.run([path, "-h"], capture_output=True, text=True, timeout=30,
                             stdin=subprocess.DEVNULL, env=mpi_free_env()).stdout
    except (OSError, subprocess.TimeoutExpired):
        return None
    for line in out.splitlines():
        if "Version" in line:
            return line[line.index("Version") + len("Version"):].strip(" ,)").split(",")[0].strip()
    return None


def versions(liggghts: bool = True) -> dict[str, str | None]:
    """Versions of multiscale, Python and the stack, read without importing the heavy modules.

    Returns
    -------
    dict
        Package name -> version string, ``None`` for what is not installed.
    """
    out: dict[str, str | None] = {"multiscale": multiscale.__version__, "python": platform.python_version()}
    for name, dist in _DISTRIBUTIONS.items():
        try:
            out[name] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    if liggghts:
        out["liggghts"] = liggghts_version()
    return out
