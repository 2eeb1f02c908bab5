"""DEM stage: grains and contacts of LIGGGHTS snapshots.

The LIGGGHTS driver (packing and simple-shear decks, dump readers) is not
built yet; this package holds the data types the later stages consume.
"""

from multiscale.dem.data import Contacts, Particles

__all__ = ["Particles", "Contacts"]
