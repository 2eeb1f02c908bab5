"""The driver of :mod:`multiscale.lbm`: input checks, node sets, the time loop of one load case,
and :func:`permeability` (the tensor of one cell). The numerics are in :mod:`._kernels`."""

from __future__ import annotations

import logging
import math
import numbers
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import cached_property
from typing import Sequence

import numba
import numpy as np

from multiscale import DARCY
from multiscale._checks import brief, is_binary, ndarray
from multiscale.lbm import _kernels as K

__all__ = ["PermeabilityResult", "permeability", "FLOAT32_TOL"]

log = logging.getLogger(__name__)

#: Largest lattice speed allowed; the force is rescaled to stay below it (Mach = u / c_s, c_s = 1/sqrt 3).
U_MAX = 0.05
#: Lattice speed aimed at when choosing the body force.
U_TARGET = 0.01
#: Rescalings of the force (to stay below U_MAX) after which a load case counts as unstable.
MAX_RESCALES = 20
#: Fewest nodes a thread of a time step gets: below it a step runs on fewer threads.
MIN_NODES_PER_THREAD = 4096
#: Most pore voxels of one cell: the slot table's flat indices are 32-bit unsigned.
MAX_NODES = (2**32 - 1) // 19 - 4


@dataclass(frozen=True)
class PermeabilityResult:
    """Permeability of one unit cell.

    Attributes
    ----------
    k : (3, 3) ndarray
        Permeability tensor [m^2] as computed: column j from the load case along axis j.
    k_sym : (3, 3) ndarray
        (k + k^T) / 2 [m^2].
    asymmetry : float
        |k - k^T| / |k| (Frobenius; 0 for a zero tensor).
    porosity : float
        Pore fraction of the image.
    percolating : tuple of bool
        Per axis: a pore cluster connects the cell to its periodic image along it.
    isolated_porosity : float
        Pore fraction in clusters that percolate in no direction (removed before solving).
    steps, converged, residuals : dict
        Per solved direction (keyed by axis): steps taken, whether the estimated
        relative error fell below ``tol``, and the history of that estimate.
    mach_max : float
        Largest max|u| / c_s over the load cases.
    mflups : float
        Million fluid-node updates per second of the time-stepping.
    voxel_size : float
        Voxel edge [m].
    setup : str
        ``"periodic"`` or ``"sealed"`` (see :func:`permeability`).
    velocity : dict or None
        With ``keep_velocity``: axis -> (nx, ny, nz, 3) velocity per unit driving gradient,
        u mu / G [m^2] (multiply by G/mu in 1/(m s) for m/s); zero in the solid. Its
        superficial average is the column ``k[:, axis]``.
    """

    k: np.ndarray
    k_sym: np.ndarray
    asymmetry: float
    porosity: float
    percolating: tuple
    isolated_porosity: float
    steps: dict
    converged: dict
    residuals: dict
    mach_max: float
    mflups: float
    voxel_size: float
    setup: str = "periodic"
    velocity: dict | None = field(default=None, repr=False)

    @property
    def k_darcy(self) -> np.ndarray:
        """k in darcy (1 D = 9.869233e-13 m^2)."""
        return self.k / DARCY

    @property
    def k_sym_darcy(self) -> np.ndarray:
        """k_sym (the symmetric part the pipeline upscales) in darcy."""
        return self.k_sym / DARCY

    @property
    def all_converged(self) -> bool:
        """Whether every solved load case met ``tol``."""
        return all(self.converged.values())


def _check_image(solid) -> np.ndarray:
    solid = ndarray("solid", solid, "a 3-D binary image (True = solid)", "pass a numpy bool array")
    if solid.ndim != 3:
        raise ValueError(f"solid: must be a 3-D image, got shape {solid.shape}")
    if min(solid.shape) < 2:
        raise ValueError(f"solid: shape {solid.shape}: every side needs >= 2 voxels. Hint: a periodic cell repeated "
                         "along an axis is the same medium, e.g. np.repeat(solid, 2, axis=1)")
    if solid.dtype != np.bool_:
        if not is_binary(solid):
            raise ValueError(f"solid: must be binary (True = solid), got dtype {solid.dtype}")
        solid = solid.astype(bool)
    if not solid.any():
        raise ValueError("solid: the cell has no solid voxel, so a periodic cell offers no resistance and "
                         "k is unbounded. Hint: cut the cell where grains are, or check the threshold")
    return solid


#: Voxel edges accepted [m]: 0.1 nm (below any imaging resolution) to 10 m (a DEM scene's boulders, d50 up
#: to 10 m at 4 or more voxels per d50, take voxels up to 2.5 m; 1.0 also gives k in voxel units).
VOXEL_SIZE_RANGE = (1e-10, 10.0)
#: Relaxation times accepted: the range the stability tests cover (tests/test_stability.py: 0.51 and 20
#: give the k of tau = 1); nearer 1/2 the steps to converge grow without bound, far above it the slow modes.
TAU_RANGE = (0.51, 20.0)
#: TRT Lambda accepted: from 1/12 to 1/4, Ginzburg's special values (test_lbm covers both ends); the
#: steady state depends on it (where walls sit), so far outside it k is off and the relaxation stalls.
MAGIC_RANGE = (1 / 12, 1 / 4)


def _real(name: str, value, hint: str) -> float:
    """``value`` (a real number, numpy scalar or 0-d array, not a bool) as a float, else ValueError."""
    if isinstance(value, np.ndarray) and value.ndim:
        raise ValueError(f"{name}: an array of shape {value.shape}, must be one real number. Hint: {hint}")
    if isinstance(value, np.ndarray):
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} = {brief(value, 60)}: must be a real number, not {type(value).__name__}. "
                         f"Hint: {hint}")
    return float(value)


def _check_voxel_size(voxel_size) -> float:
    """The voxel edge [m] as a float, within VOXEL_SIZE_RANGE (see :func:`permeability`)."""
    hint = "the voxel edge in metres, e.g. 1e-5 for 10 um (1.0 gives k in voxel units)"
    size = _real("voxel_size", voxel_size, hint)
    lo, hi = VOXEL_SIZE_RANGE
    if not (math.isfinite(size) and size > 0):
        raise ValueError(f"voxel_size = {brief(voxel_size, 60)}: must be a finite length > 0 [m]. Hint: {hint}")
    if not lo <= size <= hi:
        raise ValueError(f"voxel_size = {brief(voxel_size, 60)}: must lie in [{lo:g}, {hi:g}] m (k scales with its "
                         f"square). Hint: {hint}")
    return size


def _check_directions(directions) -> tuple:
    """The load-case axes as a tuple of distinct ints from 0, 1, 2."""
    message = (f"directions = {brief(directions, 60)}: must be a sequence of distinct axes from 0, 1, 2 (ints). "
               "Hint: (0, 1, 2) for the full tensor, (0,) for one column")
    if isinstance(directions, (str, bytes)) or not np.iterable(directions):
        raise ValueError(message)
    axes = tuple(directions)
    if (not axes or len(set(axes)) != len(axes)
            or any(isinstance(d, (bool, np.bool_)) or not isinstance(d, (int, np.integer)) or d not in (0, 1, 2)
                   for d in axes)):
        raise ValueError(message)
    return tuple(int(d) for d in axes)


def _check_steps(name: str, steps, hint: str) -> int:
    """``steps`` as an int >= 2 (an int, or a float holding a whole number such as 2e5): a check spans
    the last three time levels (:data:`LEVEL_WEIGHTS`), so fewer steps would check none."""
    whole = isinstance(steps, (int, np.integer)) or (
        isinstance(steps, (float, np.floating)) and math.isfinite(steps) and float(steps).is_integer())
    if isinstance(steps, (bool, np.bool_)) or not whole or steps < 1:
        raise ValueError(f"{name} = {brief(steps, 60)}: must be a whole number of steps >= 1. Hint: {hint}")
    if steps < len(LEVEL_WEIGHTS) - 1:  # max_steps 1 gave k = 0
        raise ValueError(f"{name} = {int(steps)}: a check averages the last three time levels; allowed: a whole "
                         f"number of steps >= 2. Hint: {hint}")
    return int(steps)


def _check_relaxation(tau, magic) -> tuple[float, float]:
    """tau and the TRT Lambda as floats, within TAU_RANGE and MAGIC_RANGE."""
    tau_hint = "1.0 is a good default, the scenes use 0.65; with Lambda fixed k does not depend on tau"
    value = _real("tau", tau, tau_hint)
    lo, hi = TAU_RANGE
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"tau = {brief(tau, 60)}: must be > 0.5 (viscosity (tau - 1/2)/3 must be positive), within "
                         f"[{lo:g}, {hi:g}], the range the stability tests cover. Hint: {tau_hint}")
    magic_hint = "3/16 puts walls exactly halfway"
    lam = _real("magic", magic, magic_hint)
    lo, hi = MAGIC_RANGE
    if not (math.isfinite(lam) and lo <= lam <= hi):
        raise ValueError(f"magic = {brief(magic, 60)}: must lie in [1/12, 1/4] (the TRT Lambda the tests cover; k "
                         f"depends on it, and far outside the relaxation stalls). Hint: {magic_hint}")
    return value, lam


#: Smallest tol whose stop float32 populations honour (tiny: float32 within 1.1e-7 of float64); a
#: scene refuses a tighter one (multiscale.scene.FLOAT32_TOL)
FLOAT32_TOL = 1e-7


def _check_options(voxel_size, directions, tau, magic, tol, max_steps, precision, setup, window) -> dict:
    """The numeric options as plain Python numbers (same values), or ValueError naming the bad one."""
    checked = {"voxel_size": _check_voxel_size(voxel_size), "directions": _check_directions(directions)}
    checked["tau"], checked["magic"] = _check_relaxation(tau, magic)
    checked["tol"] = _real("tol", tol, "1e-6; 1e-4 for a quick estimate")
    if not (0 < checked["tol"] < 1):
        raise ValueError(f"tol = {brief(tol, 60)}: must lie in (0, 1), e.g. 1e-6")
    checked["max_steps"] = _check_steps("max_steps", max_steps, "the default 200_000 lets a 64^3 cell converge; "
                                        "write 2e5 or 200_000")
    if window is not None:
        checked["window"] = _check_steps("window", window, "or None for the default (the cell's longest side)")
    if precision not in ("float32", "float64"):
        raise ValueError(f"precision = {precision!r}: must be 'float32' or 'float64'")
    if precision == "float32" and checked["tol"] < FLOAT32_TOL:
        warnings.warn(f"tol = {checked['tol']:g} with precision 'float32': float32 rounding moves k by about 1e-7 "
                      "(4e-7 on the demo's cells, 1.5e-5 on a slit at tau = 0.51), so 'converged' may not mean "
                      "within tol. Hint: precision='float64' for a tol below 1e-7", stacklevel=3)
    if setup not in ("periodic", "sealed"):
        raise ValueError(f"setup = {setup!r}: must be 'periodic' (full tensor) or 'sealed' (diagonal, "
                         "mirrored cell with closed sides)")
    return checked


def _check_flag(name: str, value) -> bool:
    """``value`` as a bool, or ValueError naming ``name``: only True or False (numpy's too) are flags."""
    if not isinstance(value, (bool, np.bool_)):  # "no" or 0.0 would read as a choice
        raise ValueError(f"{name} = {brief(value, 60)}: wrong type {type(value).__name__}; allowed: True or False. "
                         f"Hint: {name}=True")
    return bool(value)


def _check_level(wall_level, solid: np.ndarray) -> np.ndarray:
    level = ndarray("wall_level", wall_level, "a float level set of the image's shape", "pass a numpy float array")
    if level.dtype.kind not in "iuf":
        raise ValueError(f"wall_level: dtype {level.dtype}, must hold real numbers (a float level set). Hint: pass "
                         "the signed distance or threshold - grey, not its complex or boolean form")
    level = level.astype(np.float64, copy=False)
    if level.shape != solid.shape:
        raise ValueError(f"wall_level: shape {level.shape} differs from the image's {solid.shape}")
    if not np.isfinite(level).all():
        raise ValueError(f"wall_level: {int((~np.isfinite(level)).sum())} values are not finite")
    # a pore node at level 0 would put the wall on the node itself (delta = 0 in K.boundary_links)
    zero = int(np.count_nonzero(level[~solid] == 0))
    wrong = int(np.count_nonzero(level[solid] > 0) + np.count_nonzero(level[~solid] < 0)) + zero
    if wrong:
        zeros = f", {zero} of them pore voxels at 0" if zero else ""
        raise ValueError(f"wall_level: its sign disagrees with solid at {wrong} voxels{zeros} (it must be > 0 in the "
                         "pore and <= 0 in the solid). Hint: pass the level set the image was segmented from, with "
                         "the voxels at level 0 in the solid")
    # K.boundary_links takes here / (here - there), which overflows for levels near 1e308 (walls put
    # on the fluid nodes): such a level is scaled by a power of two, which leaves every ratio exact
    # unless it also holds values so small that they would leave the normal range
    top = float(np.abs(level).max()) if level.size else 0.0
    if top > 2.0**500:
        level = level * 2.0 ** -math.frexp(top)[1]
        if np.count_nonzero(level[~solid] <= 0):
            raise ValueError(f"wall_level: holds magnitudes up to {top:.3g} beside pore values too small to keep "
                             "their sign at that scale (a range too wide for the wall ratios). Hint: pass the level "
                             "in voxel edges (a signed distance of order 1)")
    return level


def _check_mask(solid) -> np.ndarray:
    """A 3-D binary solid mask (bool or 0/1 values) as bool, for the outputs (:mod:`._io`, :mod:`._plot`)."""
    solid = ndarray("solid", solid, "a 3-D binary mask (True = solid)", "pass the cell's numpy bool array")
    if solid.ndim != 3:
        raise ValueError(f"solid: must be a 3-D image, got shape {solid.shape}. Hint: pass the cell's mask, "
                         "not a slice of it")
    if solid.dtype != np.bool_:
        if not is_binary(solid):
            raise ValueError(f"solid: must be binary (True or 1 = solid, False or 0 = pore), got dtype {solid.dtype} "
                             "with other values. Hint: threshold the image first")
        solid = solid.astype(bool)
    return solid


def _check_velocity(velocity, shape: tuple) -> np.ndarray:
    """A finite real velocity field of shape ``shape + (3,)``, as float64."""
    velocity = ndarray("velocity", velocity, f"a real array of shape {shape + (3,)}",
                       "pass one load case of PermeabilityResult.velocity")
    if velocity.shape != shape + (3,):
        raise ValueError(f"velocity: shape {velocity.shape}, expected {shape + (3,)} (the solid's plus 3). Hint: "
                         "pass one load case of PermeabilityResult.velocity, e.g. result.velocity[0]")
    if velocity.dtype.kind not in "iuf":
        raise ValueError(f"velocity: dtype {velocity.dtype}, must hold real numbers. Hint: pass one load case of "
                         "PermeabilityResult.velocity")
    velocity = velocity.astype(np.float64, copy=False)
    if not np.isfinite(velocity).all():
        raise ValueError(f"velocity: {int((~np.isfinite(velocity)).sum())} values are not finite. Hint: a diverged "
                         "solve has no field to show; pass a converged PermeabilityResult.velocity")
    return velocity


@dataclass(frozen=True)
class _Lattice:
    """Fluid nodes of one node set, their streaming tables and their wall links."""

    shape: tuple
    coords: np.ndarray  # (N, 3) int32
    src: np.ndarray  # (N, 19) int32: source node, or < 0 at a wall link
    # (blocks * LANES, 10) uint64: the flat slots a node reads and rewrites in an odd step, a pair a word
    slot: np.ndarray
    # the interpolated (CLI) wall links l, by node then q (see _kernels.boundary_links)
    link_nodes: np.ndarray  # (L,) int64: the link's node n
    at: np.ndarray  # (L,) uint32: the flat slot (n, q) of the link in the blocked population array
    link: np.ndarray  # (L,) int8: the link's q (the wall lies at x_n - e_q)
    kappa: np.ndarray  # (L,) CLI coefficient, not 0
    behind: np.ndarray  # (2, L) uint32: the slots (n, qbar) and (far, q) of the CLI update (K.behind_slots)

    @property
    def interpolated(self) -> bool:
        """Some wall link is not halfway."""
        return len(self.kappa) > 0

    @property
    def far(self) -> np.ndarray:
        """(L,) int32: the fluid node x_n + e_q of each interpolated link, behind n away from the wall
        (the steps read its slot from ``behind``; the references of the tests and benchmarks read this)."""
        return self.src[self.link_nodes, K.OPPOSITE[self.link]]

    @property
    def blocks(self) -> int:
        """Rows of the population array: LANES nodes each, the last padded."""
        return self.slot.shape[0] // K.LANES

    @classmethod
    def build(cls, fluid: np.ndarray, level: np.ndarray | None = None) -> "_Lattice":
        index, coords = K.node_index(np.ascontiguousarray(fluid))
        if len(coords) > MAX_NODES:
            raise ValueError(f"solid: {len(coords)} pore voxels in one cell, more than the {MAX_NODES} the "
                             "32-bit slot table addresses. Hint: cut smaller unit cells")
        src = K.source_table(index, coords, K.E)
        # without a level set every wall link gets kappa = 0 (halfway)
        level = np.full(fluid.shape, np.nan) if level is None else np.ascontiguousarray(level, dtype=np.float64)
        code, kappa = K.boundary_links(src, coords, level, np.array(fluid.shape, dtype=np.int64), K.E, K.OPPOSITE)
        nodes, q = np.nonzero(code < 0)  # every wall link, in the table's numbering
        cli = kappa != 0
        nodes, q = nodes[cli], q[cli]
        slot = K.slot_table(code, K.OPPOSITE)
        far = code[nodes, K.OPPOSITE[q]].astype(np.int32)
        return cls(fluid.shape, coords, code, slot, nodes, K.flat_slots(nodes, q).astype(np.uint32),
                   q.astype(np.int8), kappa[cli], K.behind_slots(nodes, q, far))

    @property
    def nodes(self) -> int:
        return self.coords.shape[0]

    @cached_property
    def widest_pore(self) -> float:
        """Largest distance from a fluid voxel to the solid [voxels], at least 1 (once per lattice:
        the load cases of a cell share it)."""
        from scipy.ndimage import distance_transform_edt

        fluid = np.zeros(self.shape, bool)
        fluid[tuple(self.coords.T)] = True
        return max(1.0, float(distance_transform_edt(fluid).max()))


@dataclass
class _Case:
    """Outcome of one load case: mean velocity per unit force (lattice units), over the cell."""

    mean_u: np.ndarray
    steps: int
    converged: bool
    residuals: list
    u_max: float
    seconds: float
    velocity: np.ndarray | None


class _Flow:
    """Populations of one load case, in place (see :func:`multiscale.lbm._kernels._inplace_source`),
    and the force driving them (lattice units).

    ``h`` holds one time level, in blocks of ``LANES`` nodes (``h[b, q * LANES + l]``, see
    :mod:`multiscale.lbm._kernels`): after an odd step (or at rest) each node's slots hold the
    populations streamed to it (the natural layout); after an even step they hold the node's
    post-collision populations with q and qbar swapped; the bounce-back slot of an interpolated
    wall link holds its CLI value in both. :meth:`populations` gives the array node-major.
    """

    def __init__(self, lattice: _Lattice, axis: int, tau: float, magic: float, dtype, keep_velocity: bool = False):
        self.lattice, self.dtype, self.tau = lattice, dtype, tau
        nu = (tau - 0.5) / 3.0
        self.omega_plus = 1.0 / tau
        self.omega_minus = 1.0 / (0.5 + magic / (tau - 0.5))
        # body force for a lattice speed near U_TARGET in the widest pore (pipe estimate g r^2 / (4 nu))
        self.g = U_TARGET * 4.0 * nu / lattice.widest_pore ** 2
        self.force = np.zeros(3)
        self.force[axis] = self.g
        self.h = np.zeros((lattice.blocks, K.ROW), dtype=dtype)
        self.kappa = lattice.kappa.astype(dtype)
        self.swapped = False  # True after an even step: the next step is odd
        self.steps = K.STEPS  # the step kernels by (interpolated, odd); benchmarks and tests hand their own
        # per-chunk sums of the convergence check (64 chunks balance two to a few dozen threads)
        self.partial = np.zeros((64, 4))
        # the velocity at the three time levels of the last check (rows only with keep_velocity)
        rows = lattice.nodes if keep_velocity else 0
        self.fields = tuple(np.zeros((rows, 3)) for _ in LEVEL_WEIGHTS)
        self.rescales = 0
        self._links = {}  # the CLI links' tables by thread count (see _link_tables)

    def start(self, h: np.ndarray) -> None:
        """Start from the populations ``h`` (N, 19) that the next step collides, e.g. an equilibrium."""
        self.h[:] = K.to_blocks(np.asarray(h, dtype=self.dtype))
        self.swapped = False

    def populations(self) -> np.ndarray:
        """(N, 19) the population array as the nodes hold it, node-major (a copy): after an even step
        each row is the node's post-collision populations with q and qbar swapped."""
        return K.from_blocks(self.h, self.lattice.nodes)

    def _link_tables(self, bounds: np.ndarray) -> tuple:
        """The CLI links in the order the steps update them on the threads' ranges of blocks ``bounds``
        (:func:`multiscale.lbm._kernels.merged_links`): done_first, at, the two rows of ``behind``, kappa,
        then the first of the links that cross two ranges. A step of parity s finds n's new h~_q at
        row s and the far node's new h~_qbar at row 1 - s."""
        threads = len(bounds) - 1
        if threads not in self._links:
            lattice = self.lattice
            order, done_first = K.merged_links(lattice.link_nodes, lattice.far, bounds)
            behind = np.ascontiguousarray(lattice.behind[:, order])  # rows C-contiguous, as the kernels were compiled
            self._links[threads] = (done_first, lattice.at[order], behind, self.kappa[order], int(done_first[-2]))
        return self._links[threads]

    def _kernel(self, bounds: np.ndarray) -> tuple:
        """The kernel of the next step (from ``steps``) and its arguments before the block range."""
        lattice = self.lattice
        head = (self.h, lattice.slot) if self.swapped else (self.h,)
        links = ()
        if lattice.interpolated:
            done_first, at, behind, kappa, _ = self._link_tables(bounds)
            s = int(self.swapped)
            links = (done_first, at, behind[s], behind[1 - s], kappa)
        return self.steps[lattice.interpolated, self.swapped], (*head, *links, self.omega_plus, self.omega_minus,
                                                                 self.force)

    def _crossing_links(self, bounds: np.ndarray) -> None:
        """The CLI updates of the step just run that its threads left (links across two ranges)."""
        if self.lattice.interpolated:
            _, at, behind, kappa, first = self._link_tables(bounds)
            s = int(self.swapped)
            K.cli_links(self.h, at, behind[s], behind[1 - s], kappa, first)

    def advance(self, steps: int) -> float:
        """``steps`` time steps on numba's thread count (``numba.get_num_threads()``, each thread a
        range of blocks of at least ``MIN_NODES_PER_THREAD`` nodes); the seconds they took."""
        start = time.perf_counter()
        blocks = self.lattice.blocks
        threads = max(1, min(numba.get_num_threads(), self.lattice.nodes // MIN_NODES_PER_THREAD))
        bounds = np.linspace(0, blocks, threads + 1).astype(np.int64)
        if threads == 1:  # no link crosses two ranges
            for _ in range(steps):
                kernel, arguments = self._kernel(bounds)
                kernel(*arguments, 0, blocks)
                self.swapped = not self.swapped
            return time.perf_counter() - start
        with ThreadPoolExecutor(threads) as pool:
            for _ in range(steps):
                kernel, arguments = self._kernel(bounds)
                # a step ends when all its ranges have: the next one reads what they wrote
                list(pool.map(lambda i: kernel(*arguments, bounds[i], bounds[i + 1]), range(threads)))
                self._crossing_links(bounds)
                self.swapped = not self.swapped
        return time.perf_counter() - start

    def _moments(self, field: np.ndarray) -> tuple[np.ndarray, float]:
        lattice = self.lattice
        K.velocity_moments(self.h, self.swapped, lattice.slot, lattice.nodes, self.force, self.partial, field)
        return self.partial[:, :3].sum(axis=0), float(self.partial[:, 3].max())

    def window(self, steps: int) -> tuple[float, np.ndarray, float]:
        """``steps`` (>= 2) time steps, then the check: the seconds the steps took, the sum over the
        nodes of the velocity at the last three time levels weighted 1/4, 1/2, 1/4, and the largest
        speed at any of them (NaN if the flow diverged).

        A fluid node whose links along an axis all end in solid (a slot under a voxel wide) swaps
        those populations every step, a period-2 mode in which its velocity flips between +F/2 and
        -F/2 about the true 0; sampled every ``window`` steps it read F/2 and biased k by nu F/2 per
        such node (2 % between tau = 1 and 3 in a DEM cell at 8 voxels per d50). Two levels averaged
        cancel such a mode of constant amplitude; its amplitude relaxes with the flow, and the
        average of two levels then flips sign from one step to the next (5.7e-6 of k after 200 steps
        and 1.7e-7 after 2,000 on a 16^3 cell of tiny at tau = 0.65): checked every odd number of
        steps the estimate saw it as an oscillation and ran on 100x longer, every even number it
        stopped within 5e-6 of a limit it took 60,000 steps to reach. The weights 1/4, 1/2, 1/4
        cancel a period-2 mode whose amplitude changes linearly as well. A level is measured
        before the step after it, since the step overwrites it.
        """
        seconds = self.advance(steps - len(LEVEL_WEIGHTS) + 1)
        total, top = np.zeros(3), 0.0
        for level, (weight, field) in enumerate(zip(LEVEL_WEIGHTS, self.fields)):
            if level:
                seconds += self.advance(1)
            moment, peak = self._moments(field)
            if not np.isfinite(moment).all():
                return seconds, moment, math.nan
            total, top = total + weight * moment, max(top, peak)
        return seconds, total, math.sqrt(top)

    def velocity_field(self) -> np.ndarray:
        """(N, 3) velocity at every node, the last check's three levels weighted as in :meth:`window`
        (``keep_velocity``)."""
        return sum(weight * field for weight, field in zip(LEVEL_WEIGHTS, self.fields))

    def limit_speed(self, u_max: float, steps: int) -> float:
        """Raise on divergence; rescale the flow if faster than U_MAX. The factor applied (1: none)."""
        name = np.dtype(self.dtype).name
        if not math.isfinite(u_max):
            raise FloatingPointError(f"lattice Boltzmann diverged after {steps} steps (tau = {self.tau}, "
                                     f"precision {name}). Hint: use tau in [0.55, 5]")
        if u_max <= U_MAX:
            return 1.0
        self.rescales += 1
        if self.rescales > MAX_RESCALES:
            # a steady flow needs one or two; a growing mode would be hidden by rescaling
            raise FloatingPointError(f"lattice Boltzmann is unstable: the velocity kept growing past the "
                                     f"Mach limit after {steps} steps (tau = {self.tau}, precision "
                                     f"{name}). Hint: use tau in [0.55, 5], or halfway walls")
        # the scheme is linear in the force: scaling populations and force together is exact
        scale = U_TARGET / u_max
        self.h *= self.dtype(scale)
        for field in self.fields:  # the kept velocity of this check, to go with the new force
            field *= scale
        self.force *= scale
        self.g *= scale
        return scale


#: Weights of the time levels a check averages (:meth:`_Flow.window`): they cancel a period-2 mode
#: whose amplitude is constant or changes linearly
LEVEL_WEIGHTS = (0.25, 0.5, 0.25)


#: Share of the symmetric kinetic modes that may outlive one check window, |1 - 1/tau|^window, for a
#: single estimate below tol to end a case; above it two in a row are needed
KINETIC_SHARE = 0.01


class _Convergence:
    """Relative error of the mean velocity, extrapolated geometrically from two successive changes.

    With ``twice``, two estimates in a row must be below ``tol``: where the symmetric kinetic modes
    outlive a window (tau near 1/2 or far above 1) the change can drop for one window while the
    flow is still far off (Zick & Homsy's array at tau = 20 stopped at 1.6 tol; 0.30 tol twice).
    """

    def __init__(self, tol: float, twice: bool = False):
        self.tol, self.previous, self.last_change, self.residuals = tol, None, None, []
        self.twice = twice

    def update(self, mean_u: np.ndarray) -> bool:
        """Record ``mean_u``; True when the estimated remaining error is below ``tol``."""
        previous, self.previous = self.previous, mean_u
        norm = float(np.linalg.norm(mean_u))
        if previous is None or norm == 0:
            return False
        change = float(np.linalg.norm(mean_u - previous)) / norm
        ratio = change / self.last_change if self.last_change else 1.0
        # the geometric tail r / (1 - r) of the changes; 20 changes where they grow (a transient, or
        # round-off), and at least 20 where they shrink slowly: the tail was capped at 20 there, which
        # near tau = 1/2 (r -> 1 per window) let a case stop at 2.8 tol on the sphere array
        tail = ratio / (1.0 - ratio) if 0.0 < ratio < 1.0 else 20.0
        estimate = change * (tail if ratio < 0.95 else max(tail, 20.0))
        estimate = max(estimate, change)
        self.residuals.append(estimate)
        self.last_change = change
        twice = not self.twice or (len(self.residuals) > 1 and self.residuals[-2] < self.tol)
        return estimate < self.tol and twice


def _solve(lattice: _Lattice, axis: int, cell_voxels: int, tau: float, magic: float, tol: float,
           max_steps: int, dtype, keep_velocity: bool, window: int) -> _Case:
    """Drive the flow along ``axis`` from rest to steady state; mean velocity over ``cell_voxels`` voxels."""
    return _drive(_Flow(lattice, axis, tau, magic, dtype, keep_velocity), cell_voxels, tol, max_steps, window)


def _drive(flow: _Flow, cell_voxels: int, tol: float, max_steps: int, window: int) -> _Case:
    """Advance ``flow`` from its present state until the check meets ``tol`` or ``max_steps`` is reached;
    the velocity field is kept if ``flow`` keeps it."""
    lattice = flow.lattice
    check = _Convergence(tol, twice=abs(1.0 - flow.omega_plus) ** window > KINETIC_SHARE)
    steps, seconds, u_max, converged = 0, 0.0, 0.0, False
    while steps + len(LEVEL_WEIGHTS) - 1 <= max_steps and not converged:
        todo = min(window, max_steps - steps)  # a check spans its last three levels: two steps at least
        took, total, u_max = flow.window(todo)
        seconds += took
        steps += todo
        scale = flow.limit_speed(u_max, steps)
        u_max *= scale
        converged = check.update(total * scale / cell_voxels / flow.g)  # per unit force
    velocity = None
    if len(flow.fields[0]):
        velocity = np.zeros(lattice.shape + (3,))
        velocity[tuple(lattice.coords.T)] = flow.velocity_field() / flow.g
    mean_u = check.previous if check.previous is not None else np.zeros(3)
    return _Case(mean_u=mean_u, steps=steps, converged=converged, residuals=check.residuals, u_max=u_max,
                 seconds=seconds, velocity=velocity)


def _default_window(shape) -> int:
    # the longest side: against twice that, 15-19 % fewer steps (median) on DEM cells with the error
    # still under 0.7 tol (benchmarks/bench_lbm_window.py); a check costs about three steps. Even, so
    # that every check sees the in-place steps at the same parity (at 25 steps Zick & Homsy's array
    # at tau = 20 stopped 1.56 tol off, at 26 0.63 tol)
    side = int(min(250, max(25, max(shape))))
    return side + side % 2


def _sealed_cell(solid: np.ndarray, axis: int, wall=True) -> np.ndarray:
    """The cell mirrored along ``axis`` (so the flow enters and leaves through matching faces),
    with one layer of solid wall (value ``wall``) on the faces normal to the two other axes."""
    mirrored = np.concatenate([solid, np.flip(solid, axis=axis)], axis=axis)
    pad = [(1, 1)] * 3
    pad[axis] = (0, 0)
    return np.pad(mirrored, pad, constant_values=wall)


def _unmirror(field: np.ndarray, shape: tuple, axis: int) -> np.ndarray:
    inner = [slice(1, -1)] * 3
    inner[axis] = slice(0, shape[axis])
    return field[tuple(inner)]


def _node_wraps(lattice: _Lattice, shape: tuple) -> np.ndarray:
    """(nodes, 3): whether each node's pore cluster runs through the periodic box ``shape`` along
    each axis (its percolation, K.wrap_labels)."""
    labels, wraps = K.wrap_labels(lattice.src, K.E, lattice.coords, np.array(shape, dtype=np.int64))
    return wraps[labels] if len(labels) else np.zeros((0, 3), bool)


def _kept(lattice: _Lattice, shape: tuple, level: np.ndarray | None, keep: np.ndarray) -> _Lattice | None:
    """``lattice`` of the box ``shape`` with its nodes ``keep`` alone: None without any (no path:
    k = 0 exactly, no steps), ``lattice`` itself with all."""
    if not keep.any():
        return None
    if keep.all():
        return lattice
    fluid = np.zeros(shape, bool)
    fluid[tuple(lattice.coords[keep].T)] = True
    return _Lattice.build(fluid, level)


class _Cell:
    """One unit cell: its percolating node sets and the lattice of each load case."""

    def __init__(self, solid: np.ndarray, level: np.ndarray | None, setup: str):
        self.solid, self.level, self.setup = solid, level, setup
        self.lattice = _Lattice.build(~solid, level)
        self.node_wraps = _node_wraps(self.lattice, solid.shape)
        self.percolating = tuple(bool(self.node_wraps[:, d].any()) for d in range(3))
        isolated = ~self.node_wraps.any(axis=1)
        self.isolated_porosity = float(isolated.sum()) / solid.size
        if isolated.any():
            # debug: the lbm stage sums them up in one line (isolated_porosity of each result)
            log.debug("lbm: %d pore voxels (porosity %.3g) lie in clusters that percolate in no direction; "
                      "removed", int(isolated.sum()), self.isolated_porosity)
        self._lattices: dict[bytes, _Lattice] = {}

    def load_case(self, axis: int) -> tuple[_Lattice | None, int]:
        """The lattice of the flow along ``axis`` (None: no path) and the voxels it averages over."""
        if self.setup == "sealed":
            cell = _sealed_cell(self.solid, axis)
            # the added side walls have no level: they bounce back halfway
            level = None if self.level is None else _sealed_cell(self.level, axis, np.nan)
            # the clusters running through the mirrored cell along axis (none: k = 0 at once; the flow
            # once ran to max_steps there); superficial average over the mirrored sample, not the walls
            sealed = _Lattice.build(~cell, level)
            return _kept(sealed, cell.shape, level, _node_wraps(sealed, cell.shape)[:, axis]), 2 * self.solid.size
        keep = self.node_wraps[:, axis]
        if not keep.any():
            return None, self.solid.size
        key = np.packbits(keep).tobytes()
        if key not in self._lattices:
            self._lattices[key] = _kept(self.lattice, self.solid.shape, self.level, keep)
        return self._lattices[key], self.solid.size

    def velocity_field(self, case: _Case, axis: int, scale: float) -> np.ndarray:
        """The kept velocity of a load case on the cell's own voxels, times ``scale``."""
        if self.setup == "sealed":
            return _unmirror(case.velocity, self.solid.shape, axis) * scale
        return case.velocity * scale


def permeability(solid, voxel_size: float, *, directions: Sequence[int] = (0, 1, 2), tau: float = 1.0,
                 magic: float = 3 / 16, tol: float = 1e-6, max_steps: int = 200_000,
                 precision: str = "float64", keep_velocity: bool = False, setup: str = "periodic",
                 window: int | None = None, wall_level=None) -> PermeabilityResult:
    """Permeability tensor of a binary unit cell.

    Parameters
    ----------
    solid : ndarray of bool (nx, ny, nz)
        ``True`` = solid voxel; the cell is periodic in every axis and needs >= 2 voxels along each.
    voxel_size : float
        Voxel edge [m], in [1e-10, 10] (a number, numpy scalar or 0-d array); k scales with its square.
    directions : sequence of int
        Load cases (force axes, distinct ints from 0, 1, 2) to run; the other columns of k stay 0.
    tau : float
        Symmetric relaxation time, in [0.51, 20] (the range the stability tests cover); with
        ``magic`` fixed k does not depend on it.
    magic : float
        TRT parameter Lambda, in [1/12, 1/4] (3/16: exact halfway walls for Poiseuille flow).
    tol : float
        Stop when the estimated relative error of <v> (the change over successive windows of steps,
        extrapolated geometrically) is below ``tol``; float32 warns below :data:`FLOAT32_TOL`.
    max_steps : int
        Step limit per load case (>= 1; a float holding a whole number, such as 2e5, is taken); a
        case that reaches it is reported as not converged.
    precision : {"float64", "float32"}
        Floating type of the populations.
    keep_velocity : bool
        Keep the velocity fields (for streamlines and ParaView), per unit driving gradient [m^2].
    setup : {"periodic", "sealed"}
        ``periodic``: the full tensor of the periodic cell.  ``sealed``: the paper-like
        set-up for comparison -- for each axis the cell is mirrored along it and closed by
        solid walls on the four other faces, giving the diagonal only.
    window : int, optional
        Steps between checks, >= 2 (default: the longest side in voxels, in [25, 250], made even); a
        check averages three time levels (1/4, 1/2, 1/4: no period-2 mode reaches it), about 3 steps.
    wall_level : ndarray of float (nx, ny, nz), optional
        A level set of the wall: > 0 in the pore, <= 0 in the solid (any length unit), e.g.
        the signed distance to the grains (:func:`multiscale.voxel.wall_distance`) or
        ``threshold - grey`` of a CT image.  Each solid link then bounces back at the sub-voxel
        wall where the level set, interpolated linearly along the link, crosses zero (Ginzburg's
        central linear interpolation, second order in the voxel size) instead of halfway
        between the voxel centres (first order on curved walls): Zick & Homsy's arrays at 16
        voxels per diameter are within 1.5 % instead of 3-10 %, at 32 within 0.4 % instead of
        1-5 % (benchmarks/bench_lbm_validation.py).
        Its sign must agree with ``solid``: a pore voxel at exactly 0 is refused (the wall would
        sit on the fluid node itself).

    Returns
    -------
    PermeabilityResult
        Column j of ``k`` [m^2] is ``nu <u> dx^2 / g`` of the flow driven along axis j.

    Raises
    ------
    ValueError
        Bad arguments (of the wrong type, shape or range; the message names the argument), a cell
        without solid (unbounded k) or 1 voxel thick (``np.repeat(solid, 2, axis)`` is the same medium).
    FloatingPointError
        The flow diverged or kept growing past the Mach limit.

    References
    ----------
    Ginzburg, Verhaeghe and d'Humieres (2008), Commun. Comput. Phys. 3, 427-478 (TRT, Lambda);
    Guo, Zheng and Shi (2002), Phys. Rev. E 65, 046308 (forcing).
    """
    solid = _check_image(solid)
    o = _check_options(voxel_size, directions, tau, magic, tol, max_steps, precision, setup, window)
    keep_velocity = _check_flag("keep_velocity", keep_velocity)
    dtype = np.float64 if precision == "float64" else np.float32
    cell = _Cell(solid, None if wall_level is None else _check_level(wall_level, solid), setup)
    tensor = _Tensor(cell, o["voxel_size"], o["tau"], keep_velocity)
    for axis in o["directions"]:
        lattice, cell_voxels = cell.load_case(axis)
        case = None
        if lattice is not None and lattice.nodes > 0:
            case = _solve(lattice, axis, cell_voxels, o["tau"], o["magic"], o["tol"], o["max_steps"], dtype,
                          keep_velocity, o.get("window") or _default_window(solid.shape))
        tensor.add(axis, case, 0 if lattice is None else lattice.nodes, o["tol"])
    return tensor.result(porosity=1.0 - float(solid.mean()))


class _Tensor:
    """The columns of k of one cell, gathered load case by load case."""

    def __init__(self, cell: _Cell, voxel_size: float, tau: float, keep_velocity: bool):
        self.cell, self.voxel_size, self.keep_velocity = cell, voxel_size, keep_velocity
        self.nu = (tau - 0.5) / 3.0
        self.k = np.zeros((3, 3))
        self.steps, self.converged, self.residuals, self.velocity = {}, {}, {}, {}
        self.mach, self.seconds, self.updates = 0.0, 0.0, 0

    def add(self, axis: int, case: _Case | None, nodes: int, tol: float) -> None:
        """Column ``axis`` from ``case`` (None: no percolating path, k[:, axis] = 0)."""
        if case is None:
            self.steps[axis], self.converged[axis], self.residuals[axis] = 0, True, []
            if self.keep_velocity:
                self.velocity[axis] = np.zeros(self.cell.solid.shape + (3,))
            return
        column = self.nu * case.mean_u * self.voxel_size**2
        if self.cell.setup == "sealed":
            self.k[axis, axis] = column[axis]
        else:
            self.k[:, axis] = column
        if self.keep_velocity:
            self.velocity[axis] = self.cell.velocity_field(case, axis, self.nu * self.voxel_size**2)
        self.steps[axis], self.converged[axis], self.residuals[axis] = case.steps, case.converged, case.residuals
        self.mach = max(self.mach, case.u_max * math.sqrt(3.0))
        self.seconds += case.seconds
        self.updates += case.steps * nodes
        if not case.converged:
            # an estimate needs two checks, i.e. more than one window of steps
            if not case.residuals:
                detail = "too few steps for an error estimate: max_steps must exceed one check window"
            elif case.residuals[-1] < tol:  # the check's twice rule (tau near 1/2 or far above 1)
                detail = (f"estimated error {case.residuals[-1]:.2g} below tol {tol:.2g} once, where this tau "
                          "needs two checks in a row below it")
            else:
                detail = f"estimated error {case.residuals[-1]:.2g} > tol {tol:.2g}"
            log.warning("lbm: load case %d did not converge in %d steps (%s)", axis, case.steps, detail)

    def result(self, porosity: float) -> PermeabilityResult:
        k, cell = self.k.copy(), self.cell
        if cell.setup == "periodic":
            # no net flux crosses an axis without a percolating path, whatever the force: its row
            # of k is zero exactly (the simulation gives round-off there)
            for axis in range(3):
                if not cell.percolating[axis]:
                    k[axis, :] = 0.0
        norm = float(np.linalg.norm(k))
        asymmetry = float(np.linalg.norm(k - k.T)) / norm if norm > 0 else 0.0
        return PermeabilityResult(
            k=k, k_sym=0.5 * (k + k.T), asymmetry=asymmetry, porosity=porosity, percolating=cell.percolating,
            isolated_porosity=cell.isolated_porosity, steps=self.steps, converged=self.converged,
            residuals=self.residuals, mach_max=self.mach,
            mflups=self.updates / self.seconds / 1e6 if self.seconds > 0 else 0.0, voxel_size=self.voxel_size,
            setup=cell.setup, velocity=self.velocity if self.keep_velocity else None)
