"""The pipeline's stages, in the order they run: each is declared in its own module.

========  ==============================  ===================================================
stage     module                          reads
========  ==============================  ===================================================
dem       :mod:`multiscale.dem.stage`     the scene (LIGGGHTS, or the user's dumps)
cells     :mod:`multiscale.voxel.stage`   dem (none for an image)
topology  :mod:`multiscale.topology.stage` dem, cells
lbm       :mod:`multiscale.lbm.stage`     cells
upscale   :mod:`multiscale.upscale.stage` cells, lbm
report    :mod:`multiscale.report`        cells, and dem, topology, lbm, upscale where finished
========  ==============================  ===================================================

The engine (:mod:`multiscale.pipeline`) imports none of them; it runs this table.
"""

from __future__ import annotations

from multiscale.dem.stage import STAGE as DEM
from multiscale.lbm.stage import STAGE as LBM
from multiscale.report import STAGE as REPORT
from multiscale.scene import STAGE_NAMES
from multiscale.stagedef import Stage
from multiscale.topology.stage import STAGE as TOPOLOGY
from multiscale.upscale.stage import STAGE as UPSCALE
from multiscale.voxel.stage import STAGE as CELLS

__all__ = ["STAGES", "by_name"]

#: Every stage, in execution order (a topological order of what each reads).
STAGES: tuple[Stage, ...] = (DEM, CELLS, TOPOLOGY, LBM, UPSCALE, REPORT)

if tuple(s.name for s in STAGES) != STAGE_NAMES:  # the scene schema validates run.stages against STAGE_NAMES
    raise ImportError(f"registry {[s.name for s in STAGES]} differs from scene.STAGE_NAMES {list(STAGE_NAMES)}")


def by_name(name: str) -> Stage:
    """The declaration of one stage.

    Parameters
    ----------
    name : str
        A stage name, one of ``scene.STAGE_NAMES``.

    Returns
    -------
    Stage
        Its entry of :data:`STAGES`.

    Raises
    ------
    StopIteration
        ``name`` is no stage (callers pass names the scene schema already checked).

    Examples
    --------
    >>> [s.name for s in STAGES]
    ['dem', 'cells', 'topology', 'lbm', 'upscale', 'report']
    >>> by_name("lbm").requires
    ('cells',)
    """
    return next(s for s in STAGES if s.name == name)
