"""The multiscale method measured against a direct solve: a block of unit cells, upscaled and whole.

The paper's LBM-FEM scheme (White et al. 2006) computes one permeability tensor per unit cell by
the lattice Boltzmann method and upscales the field of tensors by mixed FEM; it never compares the
result with a lattice-Boltzmann solve of the whole specimen. :func:`compare_block` does, for a block
of ``nx x ny x 1`` cells: it voxelises the block once (so the cells are exactly the block's voxels,
as the cells stage would cut them), runs the LBM on every cell (periodic, the pipeline's set-up)
and on the whole block at the same resolution and tolerance, upscales the cell tensors, and gives
the relative error of the upscaled tensor per direction.

Pairings of the block solve and the FEM boundary condition (the same problem at the two scales):

* ``"periodic"``: the block LBM with ``setup="periodic"`` -- the block repeated in space, a body
  force as the mean pressure gradient, the full tensor from the mean velocity -- against FEM
  ``bc="periodic"``: periodic flux and pressure fluctuation under an imposed mean gradient, the
  exact effective tensor of the same periodic array of blocks, each cell carrying its tensor.
* ``"sealed"``: the block LBM with ``setup="sealed"`` -- per axis j the block mirrored along j and
  closed by solid walls on the four other faces -- against FEM ``bc="no-flow"`` (a pressure drop
  along j, u.n = 0 on the other faces). Mirroring makes the flux u_j even and the pressure
  fluctuation p' odd about the block's j faces, and p' is periodic, so p' = 0 on both faces: they
  are isobars, and the mirrored solve is a permeameter with a uniform pressure drop g L_j, the
  Dirichlet condition of the FEM. The side walls are no-slip in the LBM and only impermeable
  (u.n = 0) in Darcy's law: the boundary layer they add, about a pore wide, is part of the error
  measured, as in a real permeameter.

The cells' tensors are the pipeline's: periodic LBM of each cell, symmetrised, for both pairings.
On a block of copies of one periodic cell the periodic pairing is exact, which is the validate case
(:func:`validation_cases`); on real cells the error is what the scheme itself makes (cells that are
not periodic, too small to be representative), measured by ``benchmarks/bench_multiscale_blocks.py``.

References
----------
White, J. A., Borja, R. I. and Fredrich, J. T. (2006), Calculating the effective permeability of
sandstone with multiscale lattice Boltzmann/finite element simulations, Acta Geotechnica 1, 195-209.
Durlofsky, L. J. (1991), Numerical calculation of equivalent grid block permeability tensors for
heterogeneous porous media, Water Resources Research 27, 699-708.
"""

from __future__ import annotations

import functools
import logging
import time
from dataclasses import dataclass, field

import numpy as np

from multiscale.dem.data import Particles

__all__ = ["PAIRINGS", "FEM_BC", "DIRECTIONS", "PairingResult", "BlockComparison", "compare_block",
           "boolean_packing", "validation_cases"]

log = logging.getLogger(__name__)

#: Block LBM set-up -> the FEM boundary condition that solves the same problem on the cell field.
FEM_BC = {"periodic": "periodic", "sealed": "no-flow"}
PAIRINGS = tuple(FEM_BC)
#: Names of the diagonal entries the errors are given for.
DIRECTIONS = ("xx", "yy", "zz")
WALL_RULES = ("interpolated", "halfway")


@dataclass(frozen=True)
class PairingResult:
    """One pairing of a block solve with an upscaling.

    Attributes
    ----------
    pairing : str
        ``"periodic"`` or ``"sealed"`` (the block LBM set-up).
    fem_bc : str
        The FEM boundary condition paired with it (:data:`FEM_BC`).
    k_block : (3, 3) ndarray
        Lattice-Boltzmann tensor of the whole block [m^2] (diagonal only when sealed).
    k_upscaled : (3, 3) ndarray
        FEM-upscaled tensor of the cells' LBM tensors [m^2] (diagonal only for no-flow).
    errors : dict
        ``"xx"``, ``"yy"``, ``"zz"`` -> (k_upscaled - k_block) / k_block on the diagonal.
    converged : bool
        Whether every block load case met the tolerance.
    lbm_seconds, fem_seconds : float
        Wall time of the block LBM solve and of the upscaling.
    """

    pairing: str
    fem_bc: str
    k_block: np.ndarray
    k_upscaled: np.ndarray
    errors: dict
    converged: bool
    lbm_seconds: float
    fem_seconds: float

    @property
    def max_error(self) -> float:
        """Largest |relative error| over the three directions."""
        return max(abs(e) for e in self.errors.values())


@dataclass(frozen=True)
class BlockComparison:
    """A block of unit cells: the cells' tensors and each pairing's block and upscaled tensors.

    Attributes
    ----------
    origin : (3,) ndarray
        The block's lower corner [m].
    cells : tuple
        Unit cells per axis, ``(nx, ny, 1)``.
    cell_size : float
        Unit-cell edge [m].
    voxel_size : float
        Voxel edge [m] (the cell edge over a whole number of voxels).
    walls : str
        ``"interpolated"`` (sub-voxel walls from the signed distance) or ``"halfway"``.
    porosity : float
        Pore fraction of the block image.
    k_cells : (nx, ny, 1, 3, 3) ndarray
        Periodic LBM tensor (symmetrised) of every cell [m^2], the FEM input.
    cells_converged : bool
        Whether every cell load case met the tolerance.
    cells_seconds : float
        Wall time of the cells' LBM solves.
    results : dict
        Pairing name -> :class:`PairingResult`.
    """

    origin: np.ndarray
    cells: tuple
    cell_size: float
    voxel_size: float
    walls: str
    porosity: float
    k_cells: np.ndarray
    cells_converged: bool
    cells_seconds: float
    results: dict = field(default_factory=dict)


def _check_block(particles, cells, cell_size, voxels_per_d50, walls, pairings) -> tuple:
    if not isinstance(particles, Particles):
        raise TypeError(f"particles: must be multiscale.dem.data.Particles, got {type(particles).__name__}")
    cells = tuple(int(c) for c in cells)
    if len(cells) != 3 or cells[2] != 1 or min(cells) < 1:
        raise ValueError(f"cells = {cells!r}: must be (nx, ny, 1) with nx, ny >= 1. Hint: (2, 2, 1)")
    if not (np.isfinite(cell_size) and cell_size > 0):
        raise ValueError(f"cell_size = {cell_size!r}: must be a length > 0 [m]")
    if not (np.isfinite(voxels_per_d50) and voxels_per_d50 >= 2):
        raise ValueError(f"voxels_per_d50 = {voxels_per_d50!r}: must be >= 2 (the cells stage uses 12)")
    if walls not in WALL_RULES:
        raise ValueError(f"walls = {walls!r}: must be one of {', '.join(map(repr, WALL_RULES))}")
    unknown = [p for p in pairings if p not in FEM_BC]
    if unknown or not pairings:
        raise ValueError(f"pairings = {tuple(pairings)!r}: must be a non-empty subset of {PAIRINGS}")
    return cells


def _block_images(particles, origin, cells, cell_size, voxel_size, walls) -> tuple:
    """The block's solid image and wall level (None for halfway walls), voxelised once."""
    from multiscale.voxel import voxelize, wall_distance

    hi = origin + np.array(cells, float) * cell_size
    solid = voxelize(particles, origin, hi, voxel_size)
    level = wall_distance(particles, origin, hi, voxel_size, solid) / voxel_size if walls == "interpolated" else None
    return solid, level


def _cell_tensors(solid, level, cells, n, voxel_size, lbm_options) -> tuple:
    """Periodic LBM tensor (symmetrised) of each n^3 cell cut from the block image."""
    from multiscale.lbm import permeability

    k_cells = np.zeros(cells + (3, 3))
    converged = True
    for i, j in np.ndindex(cells[0], cells[1]):
        cut = (slice(i * n, (i + 1) * n), slice(j * n, (j + 1) * n), slice(0, n))
        result = permeability(solid[cut], voxel_size, wall_level=None if level is None else level[cut],
                              **lbm_options)
        k_cells[i, j, 0] = result.k_sym
        converged &= result.all_converged
        log.debug("blocks: cell (%d, %d) porosity %.3f, k diagonal %s m^2", i, j, result.porosity,
                  np.diag(result.k_sym))
    return k_cells, bool(converged)


def _pairing(pairing, solid, level, voxel_size, k_cells, cell_size, lbm_options, refine) -> PairingResult:
    from multiscale.lbm import permeability
    from multiscale.upscale import effective_permeability

    start = time.perf_counter()
    block = permeability(solid, voxel_size, wall_level=level, setup=pairing, **lbm_options)
    lbm_seconds = time.perf_counter() - start
    fem = effective_permeability(k_cells, cell_size, bc=FEM_BC[pairing], refine=refine)
    k_block = block.k_sym if pairing == "periodic" else block.k
    errors = {name: float((fem.k_eff[d, d] - k_block[d, d]) / k_block[d, d]) for d, name in enumerate(DIRECTIONS)}
    log.info("blocks: %s pairing, errors %s", pairing, {k: f"{v:+.3%}" for k, v in errors.items()})
    return PairingResult(pairing=pairing, fem_bc=FEM_BC[pairing], k_block=k_block, k_upscaled=fem.k_eff.copy(),
                         errors=errors, converged=block.all_converged, lbm_seconds=lbm_seconds,
                         fem_seconds=fem.mesh_seconds + fem.solve_seconds)


def compare_block(particles: Particles, origin, cells=(2, 2, 1), cell_size: float = 0.04, *,
                  voxels_per_d50: float = 12, d50: float | None = None, walls: str = "interpolated",
                  pairings=PAIRINGS, tol: float = 1e-5, precision: str = "float64", tau: float = 1.0,
                  refine: int = 4) -> BlockComparison:
    """Upscaled cell tensors against one LBM solve of the whole block, per pairing and direction.

    Parameters
    ----------
    particles : Particles
        The grains (periodic images are painted as in :func:`multiscale.voxel.voxelize`).
    origin : array_like (3,)
        Lower corner of the block [m]; the block is ``cells * cell_size`` from it.
    cells : (nx, ny, 1)
        Unit cells per axis.
    cell_size : float
        Unit-cell edge [m].
    voxels_per_d50 : float
        Resolution; the voxel edge is the cell edge over ``round(cell_size / (d50 / voxels_per_d50))``
        voxels, as in the cells stage.
    d50 : float, optional
        Median grain diameter [m]; by default the median of ``2 * particles.radius``.
    walls : {"interpolated", "halfway"}
        Sub-voxel walls from the signed distance to the grains, or halfway bounce-back.
    pairings : sequence of {"periodic", "sealed"}
        Block LBM set-ups to compare (each with its FEM boundary condition, :data:`FEM_BC`).
    tol, precision, tau :
        Lattice-Boltzmann options (:func:`multiscale.lbm.permeability`), the same for cells and block.
    refine : int
        FEM elements per cell edge.

    Returns
    -------
    BlockComparison
        The cells' tensors and, per pairing, both tensors [m^2] and the relative error per direction.

    Raises
    ------
    ValueError
        A bad block, resolution, wall rule or pairing (one line naming it).

    References
    ----------
    White, Borja and Fredrich (2006), Acta Geotechnica 1, 195-209 (the LBM-FEM scheme).
    """
    cells = _check_block(particles, cells, cell_size, voxels_per_d50, walls, tuple(pairings))
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    d50 = float(np.median(2.0 * particles.radius)) if d50 is None else float(d50)
    n = max(2, int(round(cell_size / (d50 / voxels_per_d50))))
    voxel_size = cell_size / n
    solid, level = _block_images(particles, origin, cells, cell_size, voxel_size, walls)
    lbm_options = {"tol": tol, "precision": precision, "tau": tau}
    start = time.perf_counter()
    k_cells, cells_converged = _cell_tensors(solid, level, cells, n, voxel_size, lbm_options)
    cells_seconds = time.perf_counter() - start
    results = {p: _pairing(p, solid, level, voxel_size, k_cells, cell_size, lbm_options, refine) for p in pairings}
    return BlockComparison(origin=origin, cells=cells, cell_size=float(cell_size), voxel_size=voxel_size,
                           walls=walls, porosity=1.0 - float(solid.mean()), k_cells=k_cells,
                           cells_converged=cells_converged, cells_seconds=cells_seconds, results=results)


def boolean_packing(box, d50: float, porosity: float, *, spread: float = 0.2, seed: int = 0,
                    tiles=(1, 1, 1)) -> Particles:
    """Overlapping spheres at uniformly random centres (a Boolean model), periodic in every axis.

    The expected pore fraction of a Boolean model of intensity lambda is exp(-lambda E[V]); the
    number of grains is chosen for ``porosity``. With ``tiles`` the packing of ``box`` is repeated
    that many times per axis, so that the specimen ``[0, tiles * box]`` is a periodic array of one cell.

    Parameters
    ----------
    box : array_like (3,)
        Specimen edges [m]; the box is ``[0, box]``, periodic with that period.
    d50 : float
        Mean diameter [m]; diameters are uniform in ``d50 * (1 +- spread)``.
    porosity : float
        Target expected pore fraction, in (0, 1).
    spread, seed :
        Relative half-width of the diameters; random seed.
    tiles : (3,) int
        Copies of the box per axis.

    Returns
    -------
    Particles
        ``tiles`` copies of the grains, in the periodic box ``[0, tiles * box]``.

    Raises
    ------
    ValueError
        A porosity outside (0, 1).
    """
    box = np.asarray(box, dtype=np.float64).reshape(3)
    if not 0 < porosity < 1:
        raise ValueError(f"porosity = {porosity!r}: must lie in (0, 1)")
    rng = np.random.default_rng(seed)
    mean_volume = np.pi / 6 * d50**3 * (1 + spread**2)  # E[d^3] of d uniform in d50 (1 +- spread)
    count = max(1, int(round(-np.log(porosity) * np.prod(box) / mean_volume)))
    x = rng.uniform(0.0, 1.0, (count, 3)) * box
    radius = 0.5 * d50 * rng.uniform(1 - spread, 1 + spread, count)
    offsets = np.array(list(np.ndindex(*(int(t) for t in tiles))), dtype=np.float64) * box
    x = (x[None, :, :] + offsets[:, None, :]).reshape(-1, 3)
    radius = np.tile(radius, len(offsets))
    zeros = np.zeros((len(x), 3))
    return Particles(ids=np.arange(1, len(x) + 1), x=x, radius=radius, v=zeros, omega=zeros, rotation=zeros,
                     box_lo=np.zeros(3), box_hi=box * np.asarray(tiles, float), periodic=np.ones(3, bool))


#: The validate case: 2 x 2 x 1 copies of one periodic Boolean cell of 2 d50 at 6 voxels per d50.
CASE_D50 = 1e-3
CASE_CELL_D50 = 2.0
CASE_VOXELS_PER_D50 = 6
#: Largest |relative error| per direction accepted. The tiled block is the periodic medium whose
#: period is one cell, so the periodic pairing is exact: the block LBM repeats the cell's arithmetic
#: (the same steps from the same state; measured error 2e-14) and FEM is exact for a uniform field
#: (LU to round-off). A broken pairing misses by far more: FEM no-flow instead of periodic by
#: 0.07-0.12 % (the cell's off-diagonal terms), the sealed block instead of the periodic by
#: 16-45 % (walls cut the paths through the sides; measured on a 2 x 2 x 1 Boolean block of 2-d50 cells
#: at 8 voxels per d50).
CASE_TOLERANCE = 1e-6


@functools.lru_cache(maxsize=1)
def case_block() -> BlockComparison:
    """The small self-contained block of the validate case (cached)."""
    cell = CASE_CELL_D50 * CASE_D50
    packing = boolean_packing((cell, cell, cell), CASE_D50, 0.45, seed=3, tiles=(2, 2, 1))
    return compare_block(packing, (0.0, 0.0, 0.0), (2, 2, 1), cell, voxels_per_d50=CASE_VOXELS_PER_D50,
                         d50=CASE_D50, tol=1e-5, tau=1.5, pairings=("periodic",))


def validation_cases() -> dict:
    """Cases for ``python3 -m multiscale validate``: an upscaled 2 x 2 x 1 block against its LBM solve.

    Value: the periodic-FEM k_jj of the cells' LBM tensors in the worst direction; reference: the
    periodic LBM solve of the whole block, exact for a block of copies of one periodic cell
    (:data:`CASE_TOLERANCE`). The error on real, non-periodic cells is what
    ``benchmarks/bench_multiscale_blocks.py`` measures.

    Returns
    -------
    dict
        ``name -> callable`` returning a :class:`multiscale.validation.CaseResult`.
    """
    from multiscale.validation import CaseResult

    def periodic() -> CaseResult:
        result = case_block().results["periodic"]
        worst = max(range(3), key=lambda d: abs(result.errors[DIRECTIONS[d]]))
        return CaseResult(float(result.k_upscaled[worst, worst]), float(result.k_block[worst, worst]),
                          CASE_TOLERANCE,
                          source=f"2x2x1 copies of a periodic Boolean cell of 2 d50, {CASE_VOXELS_PER_D50} voxels/d50: "
                                 f"periodic FEM of the cells' LBM tensors vs the periodic LBM block, "
                                 f"k_{DIRECTIONS[worst]} (worst direction)")

    return {"blocks_periodic_2x2": periodic}
