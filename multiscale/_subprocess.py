"""Running MPI programs (LIGGGHTS) from a Python process that may itself run under mpirun."""

from __future__ import annotations

import os

# Variables through which mpirun hands a process its place in a job; a child that inherits
# them tries to join the parent's job and hangs or aborts in MPI_Init.
_MPI_PREFIXES = ("OMPI_", "PMIX_", "PMI_", "ORTE_", "OPAL_", "HYDRA_", "MPI_LOCALRANKID", "MPI_LOCALNRANKS")
# kept: they are user settings, not job wiring
_KEEP = ("OMPI_ALLOW_RUN_AS_ROOT", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "OMPI_MCA_btl_base_warn_component_unused")


def mpi_free_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """This process's environment without the MPI job wiring, so a child starts its own MPI job."""
    env = {k: v for k, v in os.environ.items() if k in _KEEP or not k.startswith(_MPI_PREFIXES)}
    env.update(extra or {})
    return env
