"""DEM stage: LIGGGHTS packing and simple shear (``dem_inputs/``), snapshot readers and data types.

* :mod:`multiscale.dem.liggghts` -- deck parameters from a scene, running the decks;
* :mod:`multiscale.dem.io` -- ``read_particles`` and ``read_contacts`` for LIGGGHTS dumps;
* :mod:`multiscale.dem.stage` -- the pipeline stage (snapshots, curves, summary, figures).
"""

from multiscale.dem.data import Contacts, Particles
from multiscale.dem.io import read_contacts, read_particles

__all__ = ["Particles", "Contacts", "read_particles", "read_contacts"]
