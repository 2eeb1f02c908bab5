"""multiscale: from grain-scale shear-band mechanics to the permeability of the band.

Pipeline stages (one module or subpackage each): :mod:`~multiscale.scene`,
``dem``, ``band``, :mod:`~multiscale.voxel`, :mod:`~multiscale.topology`,
``lbm``, ``upscale``, ``report``, :mod:`~multiscale.pipeline`,
:mod:`~multiscale.cli`.  Everything is in SI units; Darcy appears only in reports.
"""

__version__ = "0.3.0"

#: One darcy in m^2.
DARCY = 9.869233e-13
