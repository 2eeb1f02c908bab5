"""The mixed RT1/DG0 Darcy solve behind :func:`effective_permeability` (see the package docstring).

Steps of one upscaling: :func:`_darcy_problem` (spaces, K^-1 field, bilinear form and, for
periodic conditions, the multi-point constraint), then per load case :func:`_load_case` (its
boundary conditions and right-hand side), :func:`_assemble_matrix` / :func:`_assemble_rhs`,
:func:`_solve_load` and :func:`_mean_flux`. The PETSc objects (KSP, matrix, vectors, options
prefix) are released in ``finally`` blocks, also when a solve fails.
"""

from __future__ import annotations

import logging
import time
import uuid
from dataclasses import dataclass
from typing import Any

import numpy as np

from multiscale import DARCY
from multiscale._checks import brief, output_file, point3
from multiscale.upscale._io import XdmfLoads, check_h5
from multiscale.upscale._mesh import FACE_TAGS, box_mesh
from multiscale.upscale._tensors import check_tensors

__all__ = ["UpscaleResult", "effective_permeability", "BOUNDARY_CONDITIONS", "SOLVERS", "ITERATIVE_RTOL",
           "MIN_EIGENVALUE_RATIO", "MIN_PERMEABILITY", "MAX_PERMEABILITY", "MAX_ELEMENTS", "CELL_SIZE_RANGE",
           "CELL_ASPECT_LIMIT", "RESIDUAL_LIMIT"]

log = logging.getLogger(__name__)

BOUNDARY_CONDITIONS = ("no-flow", "linear", "periodic")
SOLVERS = ("direct", "iterative")
#: Relative tolerance of the iterative solver (true residual: right preconditioning); checked against LU to 1e-6.
ITERATIVE_RTOL = 1e-10
#: Smallest eigenvalue of any cell over the largest of the field that the solve resolves. The mixed
#: mass matrix holds K^-1: where a cell's eigenvalues differ by a ratio r its entries of the stiff
#: direction are 1/r times the others, whose information round-off then loses, so k_eff errs by
#: about 1e-15 / r of the largest eigenvalue (measured, both solvers and all bc: 6e-7 at r = 1e-9,
#: 1.5e-6 at 1e-10, 2e-4 at 1e-12, negative k at 1e-16); between isotropic cells the error is
#: about 1e-16 of the largest, i.e. 1e-16 / r relative to a harmonic mean of order r (1.3e-8 at
#: 1e-8, 7e-7 at 1e-10, 2e-5 at 1e-12). 1e-9 keeps both below 1e-6, a decade inside the ratio
#: where 1e-6 is reached, and admits the stage's floor (:data:`multiscale.upscale.stage.FLOOR`).
MIN_EIGENVALUE_RATIO = 1e-9
#: Smallest accepted largest eigenvalue of a field [m^2]: no pore space is this tight (shales and
#: salt reach about 1e-24 m^2), and below it the ratio limit leads towards subnormal numbers.
MIN_PERMEABILITY = 1e-30
#: Largest cell permeability [m^2] taken: a gravel's is about 1e-7 m^2 (1e5 darcy), so a larger value
#: is in another unit (darcy, or a dimensionless k / d^2)
MAX_PERMEABILITY = 1.0
#: Most tetrahedra of a solve (6 per mesh cube, refine^3 cubes per cell): the paper scene's field at
#: refine 2 has 219,200 dofs; far above this gmsh aborts (std::bad_alloc) or the factorisation runs
#: out of memory
MAX_ELEMENTS = 10_000_000
#: What a lower refine costs in accuracy (reproductions/tradeoff_tiny: 1 / 2 / 3 within 0.67 / 0.20 / 0.06 % of 4)
REFINE_HINT = "refine 2 is within 0.2 % of refine 4 on tiny's field"
#: Accepted unit-cell edge lengths [m]. gmsh meshes a box of shortest edge about 1, scaled to metres
#: after (its OpenCASCADE kernel failed on cells of 1e-7 m and below), and k_eff does not depend on
#: the scale: measured on a homogeneous rotated tensor (periodic) and on four layers (no-flow), the
#: direct solver's k_eff is exact to 2e-14 from 1e-30 to 1e7 m (1e9 fails), the iterative one's to
#: 4e-10 from 1e-30 to 1e7 m (1e8 fails). From 1e-12 m (below any voxel the LBM takes, 1e-10 m) to
#: 1e6 m, a decade inside the first failure.
CELL_SIZE_RANGE = (1e-12, 1e6)
#: Largest ratio of a unit cell's edges: the error of a homogeneous rotated tensor grows from
#: 2e-11 at 1e3 to 2e-9 at 1e4; at 1e9 the solve and the periodic matching fail.
CELL_ASPECT_LIMIT = 1e3
#: A load whose true relative residual ||A x - b|| / ||b|| exceeds this is an error, not a result.
RESIDUAL_LIMIT = 1e-6


@dataclass(frozen=True)
class UpscaleResult:
    """Effective permeability of a field of unit cells.

    Attributes
    ----------
    k_eff : (3, 3) ndarray
        Effective permeability [m^2] (diagonal only for ``no-flow``; the full tensor for
        ``linear`` and ``periodic``).
    fluxes : (3, 3) ndarray
        Column j: volume-averaged flux <u> [m/s] of load case j (mu = 1 Pa s). The loads differ by
        boundary condition, so compare fluxes of one ``bc`` only: ``no-flow`` drives each case by a
        pressure drop of 1 Pa across the box, ``linear`` and ``periodic`` by a mean gradient of 1 Pa/m.
    pressure_drops : (3,) ndarray
        Mean pressure difference [Pa] across the specimen along j in load case j: 1 for ``no-flow``,
        the box's length L_j [m] times the 1 Pa/m gradient for the others.
    dofs : int
        Global degrees of freedom (RT1 + DG0, before periodic constraints).
    solve_seconds : float
        Wall time of assembly and solves (all load cases).
    mesh_seconds : float
        Wall time of meshing and distribution.
    solver_info : dict
        ``solver`` ("direct" or "iterative"), PETSc's ``ksp`` and ``pc`` types, and ``loads``: one dict
        per load case with ``axis``, ``iterations``, ``assemble_seconds``, ``solve_seconds``,
        ``residual_norm`` and ``rhs_norm`` (the true residual |b - A x| and |b|).
    bc : str
        The boundary condition, one of :data:`BOUNDARY_CONDITIONS`.
    refine : int
        Elements per unit-cell edge.
    cells : tuple
        Unit cells per axis.
    """

    k_eff: np.ndarray
    fluxes: np.ndarray
    pressure_drops: np.ndarray
    dofs: int
    solve_seconds: float
    mesh_seconds: float
    solver_info: dict
    bc: str
    refine: int
    cells: tuple

    @property
    def k_eff_darcy(self) -> np.ndarray:
        """:attr:`k_eff` in darcy."""
        return self.k_eff / DARCY


@dataclass
class _Darcy:
    """The discrete problem shared by the load cases (internal)."""

    mesh: Any
    facet_tags: Any
    lengths: np.ndarray
    space: Any  # the mixed space the forms are built on
    solution_space: Any  # the space solved in (the constraint's for periodic conditions)
    kinv_fn: Any
    a: Any
    v: Any  # flux test function
    mpc: Any  # dolfinx_mpc.MultiPointConstraint, or None
    fixed: list  # Dirichlet conditions of every load (the pressure pin of periodic conditions)
    dofs: int
    comm: Any


def _check_arguments(bc: str, solver: str, refine, cell_size) -> np.ndarray:
    """Validate the options of :func:`effective_permeability`; return the cell size (3,) [m]."""
    if bc not in BOUNDARY_CONDITIONS:
        raise ValueError(f"bc = {bc!r}: must be one of {', '.join(map(repr, BOUNDARY_CONDITIONS))}. Hint: "
                         "'no-flow' gives the diagonal (paper), 'linear' and 'periodic' the full tensor")
    if solver not in SOLVERS:
        raise ValueError(f"solver = {solver!r}: must be 'direct' (MUMPS LU) or 'iterative' (GMRES + AMG)")
    if isinstance(refine, (bool, np.bool_)):  # an int to isinstance: True ran as refine 1
        raise ValueError(f"refine = {refine!r}: a bool; must be an integer >= 1 (elements per cell edge). Hint: "
                         f"e.g. refine=2 ({REFINE_HINT})")
    if not (isinstance(refine, (int, np.integer)) and refine >= 1):
        raise ValueError(f"refine = {refine!r}: must be an integer >= 1 (elements per cell edge)")
    return _check_cell_size(cell_size)


def _check_cell_size(cell_size) -> np.ndarray:
    """The unit-cell edge lengths (3,) [m], or a one-line ValueError naming the value."""
    lo, hi = CELL_SIZE_RANGE
    allowed = f"one length or 3 lengths in [{lo:g}, {hi:g}] m"
    try:
        if isinstance(cell_size, (str, bytes)) or np.asarray(cell_size).dtype.kind not in "iuf":
            raise TypeError  # text, complex, bools and objects are not lengths (numpy would cast some)
        size = np.asarray(cell_size, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"cell_size = {cell_size!r}: must be {allowed}. Hint: numbers, e.g. 1e-3") from None
    if size.shape not in ((), (1,), (3,)):
        raise ValueError(f"cell_size: shape {size.shape}, must be {allowed}. Hint: (dx, dy, dz) of one unit cell")
    size = np.broadcast_to(size.reshape(-1), (3,)).copy()
    if not (np.isfinite(size).all() and (size >= lo).all() and (size <= hi).all()):
        raise ValueError(f"cell_size = {size.tolist()}: must be {allowed} (finite, positive lengths [m]). Hint: "
                         "the size of one unit cell in m, e.g. 1e-3; k_eff does not depend on the scale")
    if size.max() > CELL_ASPECT_LIMIT * size.min():
        raise ValueError(f"cell_size = {size.tolist()}: edge ratio {size.max() / size.min():.3g}, must be <= "
                         f"{CELL_ASPECT_LIMIT:g}. Hint: split a long cell into several cells of the field")
    return size


def _tetrahedra(cells: tuple, refine: int) -> int:
    """The tetrahedra of the mesh of ``cells`` unit cells at ``refine``: 6 per cube, refine^3 cubes a cell."""
    return 6 * int(np.prod(cells)) * int(refine) ** 3


def _check_elements(cells: tuple, refine: int) -> None:
    """Refuse a mesh of more than :data:`MAX_ELEMENTS` tetrahedra (:func:`_tetrahedra`)."""
    elements = _tetrahedra(cells, refine)
    if elements > MAX_ELEMENTS:
        raise ValueError(f"refine = {refine} on {cells} cells: {elements:.3g} tetrahedra, above the {MAX_ELEMENTS:.0e} "
                         "this solve is built for (gmsh then aborts or runs out of memory). Hint: a lower refine "
                         f"({REFINE_HINT}) or fewer cells")


def _check_field(k: np.ndarray, floor, refine: int) -> float:
    """The field's largest eigenvalue [m^2]; refuse a field the solve cannot resolve or mesh (one line)."""
    _check_elements(k.shape[:3], refine)
    flat = k.reshape(-1, 3, 3)
    values = np.linalg.eigvalsh(flat)
    top = float(values.max())
    where = np.unravel_index(int(np.argmax(values.max(axis=1))), k.shape[:3])
    if not MIN_PERMEABILITY <= top <= MAX_PERMEABILITY:
        raise ValueError(f"k_cells: largest eigenvalue {top:.3g} m^2 (cell {where}): must be in "
                         f"[{MIN_PERMEABILITY:g}, {MAX_PERMEABILITY:g}] m^2. Hint: k is in m^2 (1 darcy = "
                         f"{DARCY:.3g} m^2)")
    low = values.min(axis=1)
    i = int(np.argmin(low))
    ratio = float(low[i]) / top
    if ratio < MIN_EIGENVALUE_RATIO * (1 - 1e-4):  # slack: eigh round-off of floored cells
        cell = np.unravel_index(i, k.shape[:3])
        own = float(values[i].max())
        hint = (f"floor = {floor!r} is below it, use floor >= {MIN_EIGENVALUE_RATIO:g}" if floor is not None
                and floor < MIN_EIGENVALUE_RATIO else f"raise the small eigenvalues (floor={MIN_EIGENVALUE_RATIO:g} "
                "for impermeable cells) or upscale the tight region on its own")
        raise ValueError(f"k_cells: cell {cell} has eigenvalue {low[i]:.3g} m^2, {ratio:.3g} of the field's largest "
                         f"{top:.3g} m^2 (cell {where}; within the cell {low[i] / own:.3g}): the mixed FEM resolves "
                         f"ratios >= {MIN_EIGENVALUE_RATIO:g} only (round-off in K^-1). Hint: {hint}")
    return top


def _check_outputs(comm, xdmf):
    """``comm`` (``MPI.COMM_WORLD`` where None), with ``comm`` and ``xdmf`` checked before any work: every
    rank checks the same arguments and folder, so all of them refuse together and MPI stays collective."""
    from mpi4py import MPI

    if comm is not None and not (hasattr(comm, "Get_size") and hasattr(comm, "Get_rank")):
        raise ValueError(f"comm = {brief(comm)}: a {type(comm).__name__}; allowed: an mpi4py communicator (with "
                         "Get_size and Get_rank) or None (MPI.COMM_WORLD). Hint: leave it out, or pass e.g. "
                         "mpi4py.MPI.COMM_SELF")
    if xdmf is not None:
        output_file(xdmf, "e.g. 'upscale.xdmf' (an .h5 file is written beside it), or None for no file", ".xdmf",
                    "xdmf", "a file name (str or Path), or None")
        check_h5(xdmf)
    return comm if comm is not None else MPI.COMM_WORLD


def effective_permeability(k_cells, cell_size, *, bc: str = "no-flow", refine: int = 1, solver: str = "direct",
                           comm: Any = None, floor: float | None = None, xdmf: str | None = None,
                           origin=(0.0, 0.0, 0.0)) -> UpscaleResult:
    """Effective permeability of a box of unit cells with uniform tensors, by mixed FEM.

    Parameters
    ----------
    k_cells : array_like (nx, ny, nz, 3, 3)
        Cell permeability tensors [m^2], symmetric positive definite (see :func:`check_tensors`).
    cell_size : float or (3,)
        Unit-cell edge lengths [m], each in :data:`CELL_SIZE_RANGE`.
    bc : {"no-flow", "linear", "periodic"}
        Boundary conditions (details and references in the package docstring):
        ``"no-flow"`` -- a unit pressure drop along j, u.n = 0 on the other faces: the diagonal
        k_jj (the paper's normal and parallel values; within the Wiener bounds);
        ``"linear"`` -- p = -G.x on the whole boundary: the full tensor (over-estimates across
        layers); ``"periodic"`` -- periodic flux and pressure fluctuation under a mean gradient G:
        the full tensor, exact for a periodic medium (OPM ``upscale_perm -bc p``).
    refine : int
        Elements per unit cell per direction (each cube split into 6 tetrahedra), an int >= 1.
    solver : {"direct", "iterative"}
        MUMPS LU, or GMRES with a Schur-complement fieldsplit preconditioner (Jacobi on the
        flux block, BoomerAMG on the "selfp" Schur approximation B diag(A)^-1 B^T),
        relative tolerance :data:`ITERATIVE_RTOL`.
    comm : mpi4py communicator
        Defaults to ``MPI.COMM_WORLD``; the mesh is distributed over its ranks. Collective.
    floor : float, optional
        Relative eigenvalue floor for zero-permeability cells (:func:`check_tensors`); at least
        :data:`MIN_EIGENVALUE_RATIO` where it raises any eigenvalue.
    xdmf : str or Path, optional
        Write K [m^2] and, for each of the three load cases (time 0, 1, 2 = mean gradient along x, y,
        z), the pressure [Pa] and flux [m/s] to this ``.xdmf`` file in an existing folder (ParaView;
        :class:`XdmfLoads`), an ``.h5`` file beside it.
    origin : array_like (3,)
        The box's lower corner [m] in the XDMF file (the solve does not depend on it).

    Returns
    -------
    UpscaleResult
        ``k_eff`` [m^2], the mean fluxes [m/s] and the solver record.

    Raises
    ------
    ValueError
        A bad option or tensor field (one line naming it): a ``refine`` not an int >= 1 (a bool included), a
        ``cell_size`` outside :data:`CELL_SIZE_RANGE`, with an edge ratio above :data:`CELL_ASPECT_LIMIT` or of
        another shape, an eigenvalue below :data:`MIN_EIGENVALUE_RATIO` times the field's largest (within a cell
        or between cells), a largest one outside [:data:`MIN_PERMEABILITY`, :data:`MAX_PERMEABILITY`], a mesh
        above :data:`MAX_ELEMENTS` tetrahedra, an ``xdmf`` that is no ``.xdmf`` file name in an existing folder
        that may be written to, a ``comm`` that is no communicator.
    RuntimeError
        A failed factorisation or iterative solve, a true residual above :data:`RESIDUAL_LIMIT`
        (with a hint), a k_eff that is not finite, or a periodic mesh whose faces do not match.
    """
    comm = _check_outputs(comm, xdmf)
    size = _check_arguments(bc, solver, refine, cell_size)
    corner = point3("origin", origin, "the box's lower corner [m] in the XDMF file")
    k = check_tensors(k_cells, floor)
    cells = k.shape[:3]
    k_ref = _check_field(k, floor, refine)  # solved for K / k_ref (linear in K): matrix entries of order one
    kinv = np.linalg.inv(k.reshape(-1, 3, 3) / k_ref).reshape(cells + (9,))

    start = time.perf_counter()
    mesh, facet_tags, lengths = box_mesh(cells, size, int(refine), comm, periodic=bc == "periodic")
    mesh_seconds, start = time.perf_counter() - start, time.perf_counter()
    problem = _darcy_problem(mesh, facet_tags, lengths, size, kinv, bc, comm)
    fluxes, drops, info = _solve_loads(problem, bc, solver, xdmf, k_ref, corner)
    solve_seconds = time.perf_counter() - start
    fluxes = fluxes * k_ref
    if bc == "no-flow":
        k_eff = np.diag([fluxes[j, j] * lengths[j] / drops[j] for j in range(3)])
    else:
        k_eff = fluxes.copy()  # G = e_j, mu = 1: column j is <u>
    if not np.isfinite(k_eff).all():
        raise RuntimeError(f"upscale: k_eff {np.diag(k_eff).tolist()} m^2 is not finite (largest cell eigenvalue "
                           f"{k_ref:.3g} m^2). Hint: check the field's magnitude (k in m^2)")
    log.debug("upscale: %s, %d dofs, k_eff diagonal %s m^2", bc, problem.dofs, np.diag(k_eff))
    return UpscaleResult(k_eff=k_eff, fluxes=fluxes, pressure_drops=drops, dofs=problem.dofs,
                         solve_seconds=solve_seconds, mesh_seconds=mesh_seconds, solver_info=info, bc=bc,
                         refine=int(refine), cells=cells)


# --------------------------------------------------------------------------- the discrete problem


def _kinv_function(mesh, size: np.ndarray, kinv: np.ndarray):
    """The DG0 tensor field K^-1 (scaled) on ``mesh``, from the (nx, ny, nz, 9) cell values."""
    import ufl
    from dolfinx import fem

    kinv_fn = fem.Function(fem.FunctionSpace(mesh, ufl.TensorElement("DG", mesh.ufl_cell(), 0)))
    n_cells = np.asarray(kinv.shape[:3])

    def cell_values(x: np.ndarray) -> np.ndarray:
        idx = np.clip(np.floor(x.T / size).astype(np.int64), 0, n_cells - 1)
        return kinv[idx[:, 0], idx[:, 1], idx[:, 2]].T

    kinv_fn.interpolate(cell_values)  # DG0: evaluated at cell midpoints, which lie inside one unit cell
    return kinv_fn


def _darcy_problem(mesh, facet_tags, lengths, size, kinv, bc: str, comm) -> _Darcy:
    """Mixed space, K^-1 field and bilinear form; the constraint and pressure pin if periodic."""
    import ufl
    from dolfinx import fem
    from petsc4py import PETSc

    tet = mesh.ufl_cell()
    space = fem.FunctionSpace(mesh, ufl.MixedElement([ufl.FiniteElement("RT", tet, 1),
                                                       ufl.FiniteElement("DG", tet, 0)]))
    kinv_fn = _kinv_function(mesh, size, kinv)
    u, p = ufl.TrialFunctions(space)
    v, q = ufl.TestFunctions(space)
    # the zero pressure-pressure term allocates that block's diagonal, which PETSc's "selfp"
    # Schur approximation A11 - A10 diag(A00)^-1 A01 reads (without it the iterative solver crashes)
    zero = fem.Constant(mesh, PETSc.ScalarType(0.0))
    a = fem.form(ufl.inner(kinv_fn * u, v) * ufl.dx - p * ufl.div(v) * ufl.dx - q * ufl.div(u) * ufl.dx
                 + zero * p * q * ufl.dx)
    mpc, fixed, solution_space = None, [], space
    if bc == "periodic":
        from multiscale.upscale._periodic import periodic_constraint, pressure_pin

        mpc = periodic_constraint(space, facet_tags, lengths, comm)
        fixed = [pressure_pin(space, comm)]
        solution_space = mpc.function_space
    dofs = space.dofmap.index_map.size_global * space.dofmap.index_map_bs
    return _Darcy(mesh=mesh, facet_tags=facet_tags, lengths=np.asarray(lengths), space=space,
                  solution_space=solution_space, kinv_fn=kinv_fn, a=a, v=v, mpc=mpc, fixed=fixed, dofs=dofs,
                  comm=comm)


def _no_flow_bcs(problem: _Darcy, axis: int) -> list:
    """u.n = 0 (essential on RT) on the four faces parallel to ``axis``."""
    from dolfinx import fem

    space = problem.space
    flux_space, _ = space.sub(0).collapse()
    zero_flux = fem.Function(flux_space)
    out = []
    for other in (a for a in range(3) if a != axis):
        for high in (0, 1):
            facets = problem.facet_tags.find(FACE_TAGS[(other, high)])
            dofs = fem.locate_dofs_topological((space.sub(0), flux_space), problem.facet_tags.dim, facets)
            out.append(fem.dirichletbc(zero_flux, dofs, space.sub(0)))
    return out


def _load_case(problem: _Darcy, bc: str, axis: int):
    """Boundary conditions, right-hand side form, pressure drop [Pa] and matrix key of one load.

    Loads with the same key share one matrix (and its factorisation).
    """
    import ufl
    from dolfinx import fem

    v = problem.v
    gradient = ufl.as_vector(np.eye(3)[axis].tolist())  # G = e_axis [Pa/m]
    if bc == "no-flow":
        # p = 1 Pa on the low face, 0 on the high face (the high-face term vanishes)
        ds = ufl.Measure("ds", domain=problem.mesh, subdomain_data=problem.facet_tags)
        L = fem.form(-1.0 * ufl.inner(v, ufl.FacetNormal(problem.mesh)) * ds(FACE_TAGS[(axis, 0)]))
        return _no_flow_bcs(problem, axis), L, 1.0, axis
    if bc == "linear":
        p_d = -ufl.dot(gradient, ufl.SpatialCoordinate(problem.mesh))  # p = -G.x on the boundary
        L = fem.form(-p_d * ufl.inner(v, ufl.FacetNormal(problem.mesh)) * ufl.ds)
        return [], L, float(problem.lengths[axis]), "all"
    # periodic: p = -G.x + p', K^-1 u + grad p' = G; the boundary terms of p' cancel in pairs
    L = fem.form(ufl.inner(gradient, v) * ufl.dx)
    return problem.fixed, L, float(problem.lengths[axis]), "all"


# --------------------------------------------------------------------------- linear algebra


def _create_ksp(comm, solver: str):
    """A KSP with private options (a unique prefix, so nothing leaks between solves)."""
    from petsc4py import PETSc

    prefix = f"upscale_{uuid.uuid4().hex[:12]}_"
    opts = PETSc.Options()
    if solver == "direct":
        # ICNTL(14): MUMPS's workspace margin over its estimate, 100 % instead of 20 %: the pivots
        # of the saddle-point system outgrew 20 % on two ranks for a uniform 3 x 3 x 11 field
        # (INFOG(1) = -9 on the z load; a tall specimen's field)
        settings = {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps",
                    "mat_mumps_icntl_14": 100}
    else:
        # right preconditioning: the tolerance bounds the true residual (the preconditioned one,
        # PETSc's default, passed with k_eff 1e-2 off for anisotropic or layered fields)
        settings = {"ksp_type": "gmres", "ksp_pc_side": "right", "ksp_norm_type": "unpreconditioned",
                    "ksp_gmres_restart": 200, "ksp_rtol": ITERATIVE_RTOL, "ksp_atol": 0.0,
                    "ksp_max_it": 5000, "pc_type": "fieldsplit",
                    # the pressure rows are those with a zero diagonal (the allocated, zero p-p block)
                    "pc_fieldsplit_detect_saddle_point": None, "pc_fieldsplit_type": "schur",
                    "pc_fieldsplit_schur_fact_type": "full", "pc_fieldsplit_schur_precondition": "selfp",
                    "fieldsplit_0_ksp_type": "preonly", "fieldsplit_0_pc_type": "jacobi",
                    "fieldsplit_1_ksp_type": "preonly", "fieldsplit_1_pc_type": "hypre",
                    "fieldsplit_1_pc_hypre_type": "boomeramg"}
    for name, value in settings.items():
        opts[prefix + name] = value
    ksp = PETSc.KSP().create(comm)
    ksp.setOptionsPrefix(prefix)
    return ksp, prefix


def _destroy(*objects) -> None:
    """Destroy PETSc objects (``None`` skipped)."""
    for obj in objects:
        if obj is not None:
            obj.destroy()


def _release(ksp, prefix: str, *objects) -> None:
    """Delete the options under ``prefix``; destroy the KSP and the other PETSc objects."""
    from petsc4py import PETSc

    opts = PETSc.Options()
    for name in list(opts.getAll()):
        if name.startswith(prefix):
            opts.delValue(name)
    _destroy(ksp, *objects)


def _assemble_matrix(problem: _Darcy, bcs: list):
    """The system matrix (condensed by the multi-point constraint where there is one)."""
    from dolfinx import fem

    if problem.mpc is None:
        A = fem.petsc.assemble_matrix(problem.a, bcs=bcs)
        A.assemble()
        return A
    import dolfinx_mpc

    return dolfinx_mpc.assemble_matrix(problem.a, problem.mpc, bcs=bcs)


def _assemble_rhs(problem: _Darcy, L, bcs: list):
    """The right-hand side with lifting of ``bcs`` (and the constraint where there is one)."""
    from dolfinx import fem
    from petsc4py import PETSc

    if problem.mpc is None:
        b = fem.petsc.assemble_vector(L)
        fem.petsc.apply_lifting(b, [problem.a], bcs=[bcs])
    else:
        import dolfinx_mpc

        b = dolfinx_mpc.assemble_vector(L, problem.mpc)
        dolfinx_mpc.apply_lifting(b, [problem.a], [bcs], problem.mpc)
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    fem.petsc.set_bc(b, bcs)
    return b


def _check_converged(ksp, solver: str, axis: int, dofs: int) -> None:
    """Raise a one-line RuntimeError (with a hint) when the last solve failed."""
    reason = ksp.getConvergedReason()
    if reason >= 0:
        return
    if solver == "direct":
        infog = ksp.getPC().getFactorMatrix().getMumpsInfog(1)
        cause = {-9: "MUMPS's workspace too small, INFOG(1) = -9", -13: "out of memory",
                 -10: "singular matrix"}.get(infog, f"MUMPS INFOG(1) = {infog}")
        raise RuntimeError(f"upscale: the LU factorisation failed on load {axis} ({cause}; "
                           f"{dofs} dofs). Hint: use solver='iterative' for large fields")
    raise RuntimeError(f"upscale: the iterative solver failed on load {axis} (PETSc reason {reason}). "
                       "Hint: try solver='direct', or check the permeability contrast")


def _check_residual(residual: float, rhs: float, solver: str, axis: int) -> None:
    """Raise a one-line RuntimeError when the solution's true relative residual is too large."""
    if not (np.isfinite(residual) and residual <= RESIDUAL_LIMIT * max(rhs, 1e-300)):
        raise RuntimeError(f"upscale: load {axis} solved ({solver}) to a relative residual {residual / rhs:.3g} only "
                           f"(allowed <= {RESIDUAL_LIMIT:g}). Hint: try solver='direct', or reduce the permeability "
                           "contrast")


def _solve_load(problem: _Darcy, ksp, A, L, bcs: list, solution, solver: str, axis: int) -> dict:
    """Solve one load into ``solution``; its record (iterations, residual, timings)."""
    start = time.perf_counter()
    b = _assemble_rhs(problem, L, bcs)
    r = None
    try:
        assembled = time.perf_counter()
        ksp.solve(b, solution.vector)
        solution.x.scatter_forward()
        _check_converged(ksp, solver, axis, problem.dofs)
        r = b.copy()
        A.mult(solution.vector, r)  # the residual of the (condensed) system that was solved
        r.axpy(-1.0, b)
        _check_residual(r.norm(), b.norm(), solver, axis)
        if problem.mpc is not None:
            problem.mpc.backsubstitution(solution.vector)  # the slave (high-face) fluxes
        return {"axis": axis, "iterations": ksp.getIterationNumber(), "assemble_seconds": assembled - start,
                "solve_seconds": time.perf_counter() - assembled, "residual_norm": r.norm(), "rhs_norm": b.norm()}
    finally:
        _destroy(b, r)


def _mean_flux(problem: _Darcy, solution) -> np.ndarray:
    """Volume-averaged flux <u> (3,) of a solution (summed over ranks)."""
    import ufl
    from dolfinx import fem
    from mpi4py import MPI

    u_h = solution.sub(0)
    volume = float(np.prod(problem.lengths))
    return np.array([problem.comm.allreduce(fem.assemble_scalar(fem.form(u_h[i] * ufl.dx)), op=MPI.SUM) / volume
                     for i in range(3)])


def _solve_loads(problem: _Darcy, bc: str, solver: str, xdmf, k_ref: float, origin: np.ndarray):
    """The three load cases: mean fluxes (3, 3) (column = load), pressure drops (3,), solver record."""
    from dolfinx import fem

    ksp, prefix = _create_ksp(problem.comm, solver)
    A = None
    out = XdmfLoads(xdmf, problem.mesh, problem.kinv_fn, k_ref, problem.comm, origin=origin) if xdmf else None
    try:
        fluxes, drops = np.zeros((3, 3)), np.zeros(3)
        info: dict = {"solver": solver, "loads": []}
        matrix_key = None
        solution = fem.Function(problem.solution_space)
        for axis in range(3):
            bcs, L, drops[axis], key = _load_case(problem, bc, axis)
            start = time.perf_counter()
            if key != matrix_key:  # linear, periodic: one matrix and factorisation for the three loads
                if A is not None:
                    A.destroy()
                    A = None
                A = _assemble_matrix(problem, bcs)
                ksp.setOperators(A)
                ksp.setFromOptions()
                matrix_key = key
            matrix_seconds = time.perf_counter() - start
            load = _solve_load(problem, ksp, A, L, bcs, solution, solver, axis)
            load["assemble_seconds"] += matrix_seconds
            fluxes[:, axis] = _mean_flux(problem, solution)
            info["loads"].append(load)
            if out is not None:
                out.write(solution, axis, gradient=np.eye(3)[axis] if bc == "periodic" else None)
        info["ksp"] = ksp.getType()
        info["pc"] = ksp.getPC().getType()
        return fluxes, drops, info
    finally:
        if out is not None:
            out.close()
        _release(ksp, prefix, A)
