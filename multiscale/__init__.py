"""multiscale: from grain-scale shear-band mechanics to the permeability of the band.

Pipeline stages (one module or subpackage each): :mod:`~multiscale.scene`,
``dem``, ``band``, :mod:`~multiscale.voxel`, :mod:`~multiscale.topology`,
``lbm``, ``upscale``, ``report``, :mod:`~multiscale.pipeline`,
:mod:`~multiscale.cli`.  Everything is in SI units; Darcy appears only in reports.
"""

__version__ = "0.3.0"

#: One darcy in m^2.
DARCY = 9.869233e-13

#: Largest relative difference between an image scene's ``source.voxel_size`` and the edges its TIFF's
#: calibration states that passes without a warning: k scales with the edge squared, so 1 % is 2 % in k,
#: about the sub-voxel walls' own error at 16 voxels per grain (README, "Validation and benchmarks").
VOXEL_SIZE_MISMATCH = 0.01
