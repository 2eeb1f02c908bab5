"""Finite-element upscaling of unit-cell permeability tensors (paper eq. 10, White et al. 2006).

The specimen is a box made of ``nx x ny x nz`` unit cells, each with a uniform
permeability tensor K.  A mixed Darcy problem -- flux u in Raviart-Thomas RT1,
pressure p in DG0, mu = 1 --

    (K^-1 u, v) - (p, div v) = -<p_D, v.n>_Gamma_D ,     (div u, q) = 0,

is solved on a gmsh tetrahedral mesh aligned with the cells (``refine`` elements
per cell edge), and the effective tensor follows from the volume-averaged flux:

* ``bc="no-flow"``: a pressure drop along axis j, u.n = 0 on the four other faces
  (essential on the RT space): the diagonal k_jj = <u_j> L_j / dp (the paper's
  normal/parallel values);
* ``bc="linear"``: p = -G.x on the whole boundary for G = e_1, e_2, e_3: the full
  tensor from k_eff G = <u>.

Only this package touches dolfinx.

References
----------
White, J. A., Borja, R. I. and Fredrich, J. T. (2006), Calculating the effective
permeability of sandstone with multiscale lattice Boltzmann/finite element simulations,
Acta Geotechnica 1, 195-209.
Boffi, D., Brezzi, F. and Fortin, M. (2013), Mixed Finite Element Methods and
Applications, Springer, ch. 7 (RT-DG0 for Darcy).
"""

from __future__ import annotations

import logging
import time
import uuid
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from multiscale import DARCY

__all__ = ["UpscaleResult", "effective_permeability", "arithmetic_mean", "harmonic_mean", "geometric_mean",
           "kozeny_carman", "check_tensors", "averages_table"]

log = logging.getLogger(__name__)

FACE_TAGS = {(0, 0): 1, (0, 1): 2, (1, 0): 3, (1, 1): 4, (2, 0): 5, (2, 1): 6}  # (axis, high side) -> tag
BOUNDARY_CONDITIONS = ("no-flow", "linear")
SOLVERS = ("direct", "iterative")
#: Relative tolerance of the iterative solver (preconditioned residual); checked against LU to 1e-6.
ITERATIVE_RTOL = 1e-10


@dataclass(frozen=True)
class UpscaleResult:
    """Effective permeability of a field of unit cells.

    Attributes
    ----------
    k_eff : (3, 3) ndarray
        Effective permeability [m^2] (diagonal only for ``no-flow``).
    fluxes : (3, 3) ndarray
        Column j: volume-averaged flux <u> [m/s] of load case j (mu = 1 Pa s).
    pressure_drops : (3,) ndarray
        Pressure difference [Pa] across the specimen along j in load case j.
    dofs : int
        Global degrees of freedom (RT1 + DG0).
    solve_seconds : float
        Wall time of assembly and solves (all load cases).
    mesh_seconds : float
        Wall time of meshing and distribution.
    solver_info : dict
        Solver, preconditioner, iterations and residual norms per load case.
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
    extra: dict = field(default_factory=dict, repr=False)

    @property
    def k_eff_darcy(self) -> np.ndarray:
        return self.k_eff / DARCY


# --------------------------------------------------------------------------- input checks and averages


def check_tensors(k_cells, floor: float | None = None, positive: bool = True) -> np.ndarray:
    """Validate a (nx, ny, nz, 3, 3) field of permeability tensors [m^2]; return a float64 copy.

    Tensors must be finite and symmetric (to 1e-8 of their norm) and positive definite.
    With ``floor`` (a fraction, e.g. 1e-12) eigenvalues below ``floor x`` the largest
    eigenvalue of the field are raised to it, so zero-permeability cells (no percolating
    pore) become nearly impermeable instead of singular; without it they are refused.

    Raises
    ------
    ValueError
        Naming the first offending cell index and what is wrong with it.
    """
    k = np.array(k_cells, dtype=np.float64)
    if k.ndim != 5 or k.shape[3:] != (3, 3) or min(k.shape[:3]) < 1:
        raise ValueError(f"k_cells: shape {k.shape}, expected (nx, ny, nz, 3, 3) with nx, ny, nz >= 1")
    flat = k.reshape(-1, 3, 3)
    cells = k.shape[:3]
    bad = ~np.isfinite(flat).all(axis=(1, 2))
    if bad.any():
        raise ValueError(f"k_cells: cell {np.unravel_index(np.flatnonzero(bad)[0], cells)} holds NaN or inf")
    norms = np.linalg.norm(flat, axis=(1, 2))
    asym = np.linalg.norm(flat - flat.transpose(0, 2, 1), axis=(1, 2)) > 1e-8 * np.maximum(norms, 1e-300)
    if asym.any():
        i = np.flatnonzero(asym)[0]
        raise ValueError(f"k_cells: cell {np.unravel_index(i, cells)} is not symmetric ({flat[i].tolist()}). "
                         "Hint: pass the symmetric part, e.g. PermeabilityResult.k_sym")
    if not positive:
        return k
    values, vectors = np.linalg.eigh(flat)
    top = float(values.max())
    if top <= 0:
        raise ValueError("k_cells: no cell has a positive permeability; the specimen is impermeable")
    if floor is not None:
        if not (0 < floor < 1):
            raise ValueError(f"floor = {floor!r}: must be a fraction in (0, 1), e.g. 1e-12")
        values = np.maximum(values, floor * top)
    else:
        low = values.min(axis=1) <= 0
        if low.any():
            i = np.flatnonzero(low)[0]
            raise ValueError(f"k_cells: cell {np.unravel_index(i, cells)} is not positive definite (eigenvalues "
                             f"{values[i].tolist()}). Hint: a cell without a percolating path has k = 0; pass "
                             "floor=1e-12 to treat it as nearly impermeable")
    flat = np.einsum("cij,cj,ckj->cik", vectors, values, vectors)
    return flat.reshape(k.shape)


def arithmetic_mean(k_cells) -> np.ndarray:
    """Mean of the tensors (the upper Wiener bound for flow along layers)."""
    return check_tensors(k_cells, positive=False).reshape(-1, 3, 3).mean(axis=0)


def harmonic_mean(k_cells) -> np.ndarray:
    """Inverse of the mean inverse tensor (the lower Wiener bound, flow across layers)."""
    k = check_tensors(k_cells).reshape(-1, 3, 3)
    return np.linalg.inv(np.linalg.inv(k).mean(axis=0))


def geometric_mean(k_cells) -> np.ndarray:
    """Log-Euclidean mean expm(mean logm K) of SPD tensors; the geometric mean for scalars.

    Reference: Arsigny, V. et al. (2007), Geometric means in a novel vector space structure on
    symmetric positive-definite matrices, SIAM J. Matrix Anal. Appl. 29, 328-347.
    """
    k = check_tensors(k_cells).reshape(-1, 3, 3)
    values, vectors = np.linalg.eigh(k)
    logs = np.einsum("cij,cj,ckj->cik", vectors, np.log(values), vectors).mean(axis=0)
    lv, lvec = np.linalg.eigh(logs)
    return (lvec * np.exp(lv)) @ lvec.T


def kozeny_carman(porosity, d, constant: float = 180.0):
    """Kozeny-Carman permeability k = d^2 n^3 / (C (1 - n)^2) [m^2].

    Parameters
    ----------
    porosity : float or array
        n in (0, 1).
    d : float
        Grain diameter [m] (for a graded sand, d50 or the Sauter mean).
    constant : float
        C = 180 for packed spheres (Carman 1937: 5 x 36 with the Kozeny constant 5).

    Reference: Carman, P. C. (1937), Fluid flow through granular beds, Trans. Inst. Chem. Eng. 15, 150-166.
    """
    n = np.asarray(porosity, dtype=np.float64)
    if np.any((n <= 0) | (n >= 1)):
        raise ValueError(f"porosity = {porosity!r}: must lie in (0, 1)")
    if not d > 0:
        raise ValueError(f"d = {d!r}: grain diameter must be > 0 [m]")
    return d**2 * n**3 / (constant * (1 - n) ** 2)


# --------------------------------------------------------------------------- mesh


def _box_mesh(cells: tuple, cell_size: np.ndarray, refine: int, comm: Any):
    """Tetrahedral gmsh mesh of the box, aligned with the unit cells; facet tags for the 6 faces."""
    import gmsh
    from dolfinx.io import gmshio

    lengths = np.asarray(cells) * cell_size
    if comm.rank == 0:
        gmsh.initialize(readConfigFiles=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("specimen")
        box = gmsh.model.occ.addBox(0, 0, 0, *lengths)
        gmsh.model.occ.synchronize()
        for dim, tag in gmsh.model.getEntities(1):
            lo = np.array(gmsh.model.getBoundingBox(dim, tag)[:3])
            hi = np.array(gmsh.model.getBoundingBox(dim, tag)[3:])
            axis = int(np.argmax(hi - lo))
            gmsh.model.mesh.setTransfiniteCurve(tag, cells[axis] * refine + 1)
        for dim, tag in gmsh.model.getEntities(2):
            gmsh.model.mesh.setTransfiniteSurface(tag)
        gmsh.model.mesh.setTransfiniteVolume(box)
        gmsh.model.addPhysicalGroup(3, [box], 1)
        for dim, tag in gmsh.model.getEntities(2):
            com = np.array(gmsh.model.occ.getCenterOfMass(dim, tag))
            rel = com / lengths
            axis = int(np.argmin(np.minimum(np.abs(rel), np.abs(rel - 1))))
            high = int(abs(rel[axis] - 1) < 1e-6)
            gmsh.model.addPhysicalGroup(2, [tag], FACE_TAGS[(axis, high)])
        gmsh.model.mesh.generate(3)
    mesh, cell_tags, facet_tags = gmshio.model_to_mesh(gmsh.model, comm, 0, gdim=3)
    if comm.rank == 0:
        gmsh.finalize()
    return mesh, facet_tags, lengths


# --------------------------------------------------------------------------- solve


def effective_permeability(k_cells, cell_size, *, bc: str = "no-flow", refine: int = 1, solver: str = "direct",
                           comm: Any = None, floor: float | None = None, xdmf: str | None = None) -> UpscaleResult:
    """Effective permeability of a box of unit cells with uniform tensors, by mixed FEM.

    Parameters
    ----------
    k_cells : array_like (nx, ny, nz, 3, 3)
        Cell permeability tensors [m^2], symmetric positive definite (see :func:`check_tensors`).
    cell_size : float or (3,)
        Unit-cell edge lengths [m].
    bc : {"no-flow", "linear"}
        Boundary conditions (module docstring).
    refine : int
        Elements per unit cell per direction (each cube split into 6 tetrahedra).
    solver : {"direct", "iterative"}
        MUMPS LU, or GMRES with a Schur-complement fieldsplit preconditioner (Jacobi on the
        flux block, BoomerAMG on the "selfp" Schur approximation B diag(A)^-1 B^T),
        relative tolerance :data:`ITERATIVE_RTOL`.
    comm : mpi4py communicator
        Defaults to ``MPI.COMM_WORLD``; the mesh is distributed over its ranks. Collective.
    floor : float, optional
        Relative eigenvalue floor for zero-permeability cells (:func:`check_tensors`).
    xdmf : str, optional
        Write pressure, flux and K of the first load case to this XDMF file (ParaView).

    Returns
    -------
    UpscaleResult
    """
    from mpi4py import MPI

    comm = comm if comm is not None else MPI.COMM_WORLD
    if bc not in BOUNDARY_CONDITIONS:
        raise ValueError(f"bc = {bc!r}: must be one of {', '.join(map(repr, BOUNDARY_CONDITIONS))}. Hint: "
                         "'no-flow' gives the diagonal (paper), 'linear' the full tensor")
    if solver not in SOLVERS:
        raise ValueError(f"solver = {solver!r}: must be 'direct' (MUMPS LU) or 'iterative' (GMRES + AMG)")
    if not (isinstance(refine, (int, np.integer)) and refine >= 1):
        raise ValueError(f"refine = {refine!r}: must be an integer >= 1 (elements per cell edge)")
    size = np.broadcast_to(np.asarray(cell_size, dtype=np.float64), (3,)).copy()
    if not (np.isfinite(size).all() and (size > 0).all()):
        raise ValueError(f"cell_size = {cell_size!r}: must be positive lengths [m]")
    k = check_tensors(k_cells, floor)
    cells = k.shape[:3]
    # solve for K / k_ref (the problem is linear in K): keeps the matrix entries of order one
    k_ref = float(np.linalg.eigvalsh(k.reshape(-1, 3, 3)).max())
    kinv = np.linalg.inv(k.reshape(-1, 3, 3) / k_ref).reshape(cells + (9,))

    start = time.perf_counter()
    mesh, facet_tags, lengths = _box_mesh(cells, size, int(refine), comm)
    mesh_seconds = time.perf_counter() - start
    start = time.perf_counter()
    fluxes, drops, info, dofs = _solve_loads(mesh, facet_tags, lengths, size, kinv, cells, bc, solver, comm, xdmf,
                                             k_ref)
    solve_seconds = time.perf_counter() - start
    fluxes = fluxes * k_ref
    if bc == "no-flow":
        k_eff = np.diag([fluxes[j, j] * lengths[j] / drops[j] for j in range(3)])
    else:
        k_eff = fluxes.copy()  # G = e_j, mu = 1: column j is <u>
    return UpscaleResult(k_eff=k_eff, fluxes=fluxes, pressure_drops=drops, dofs=dofs, solve_seconds=solve_seconds,
                         mesh_seconds=mesh_seconds, solver_info=info, bc=bc, refine=int(refine), cells=cells)


def _solve_loads(mesh, facet_tags, lengths, size, kinv, cells, bc, solver, comm, xdmf, k_ref):
    import ufl
    from dolfinx import fem
    from mpi4py import MPI
    from petsc4py import PETSc

    tet = mesh.ufl_cell()
    element = ufl.MixedElement([ufl.FiniteElement("RT", tet, 1), ufl.FiniteElement("DG", tet, 0)])
    space = fem.FunctionSpace(mesh, element)
    tensor_space = fem.FunctionSpace(mesh, ufl.TensorElement("DG", tet, 0))
    kinv_fn = fem.Function(tensor_space)
    n_cells = np.asarray(cells)

    def cell_values(x: np.ndarray) -> np.ndarray:
        idx = np.clip(np.floor(x.T / size).astype(np.int64), 0, n_cells - 1)
        return kinv[idx[:, 0], idx[:, 1], idx[:, 2]].T

    kinv_fn.interpolate(cell_values)  # DG0: evaluated at cell midpoints, which lie inside one unit cell
    u, p = ufl.TrialFunctions(space)
    v, q = ufl.TestFunctions(space)
    ds = ufl.Measure("ds", domain=mesh, subdomain_data=facet_tags)
    normal = ufl.FacetNormal(mesh)
    x = ufl.SpatialCoordinate(mesh)
    # the zero pressure-pressure term allocates that block's diagonal, which PETSc's "selfp"
    # Schur approximation A11 - A10 diag(A00)^-1 A01 reads (without it the iterative solver crashes)
    zero = fem.Constant(mesh, PETSc.ScalarType(0.0))
    a = fem.form(ufl.inner(kinv_fn * u, v) * ufl.dx - p * ufl.div(v) * ufl.dx - q * ufl.div(u) * ufl.dx
                 + zero * p * q * ufl.dx)
    flux_space, _ = space.sub(0).collapse()
    zero_flux = fem.Function(flux_space)
    fdim = mesh.topology.dim - 1
    volume = float(np.prod(lengths))
    dofs = space.dofmap.index_map.size_global * space.dofmap.index_map_bs

    def no_flow_bcs(axis):
        out = []
        for other in range(3):
            if other == axis:
                continue
            for high in (0, 1):
                facets = facet_tags.find(FACE_TAGS[(other, high)])
                dofs_ = fem.locate_dofs_topological((space.sub(0), flux_space), fdim, facets)
                out.append(fem.dirichletbc(zero_flux, dofs_, space.sub(0)))
        return out

    ksp = PETSc.KSP().create(comm)
    opts = PETSc.Options()
    prefix = f"upscale_{uuid.uuid4().hex[:12]}_"  # private options: nothing leaks between solves
    ksp.setOptionsPrefix(prefix)
    if solver == "direct":
        opts[prefix + "ksp_type"] = "preonly"
        opts[prefix + "pc_type"] = "lu"
        opts[prefix + "pc_factor_mat_solver_type"] = "mumps"
    else:
        opts[prefix + "ksp_type"] = "gmres"
        opts[prefix + "ksp_gmres_restart"] = 200
        opts[prefix + "ksp_rtol"] = ITERATIVE_RTOL
        opts[prefix + "ksp_atol"] = 0.0
        opts[prefix + "ksp_max_it"] = 5000
        opts[prefix + "pc_type"] = "fieldsplit"
        # the pressure rows are those with a zero diagonal (the allocated, zero p-p block)
        opts[prefix + "pc_fieldsplit_detect_saddle_point"] = None
        opts[prefix + "pc_fieldsplit_type"] = "schur"
        opts[prefix + "pc_fieldsplit_schur_fact_type"] = "full"
        opts[prefix + "pc_fieldsplit_schur_precondition"] = "selfp"
        opts[prefix + "fieldsplit_0_ksp_type"] = "preonly"
        opts[prefix + "fieldsplit_0_pc_type"] = "jacobi"
        opts[prefix + "fieldsplit_1_ksp_type"] = "preonly"
        opts[prefix + "fieldsplit_1_pc_type"] = "hypre"
        opts[prefix + "fieldsplit_1_pc_hypre_type"] = "boomeramg"

    fluxes = np.zeros((3, 3))
    drops = np.zeros(3)
    info: dict = {"solver": solver, "loads": []}
    matrix_bcs_key = None
    A = None
    solution = fem.Function(space)
    for axis in range(3):
        if bc == "no-flow":
            bcs = no_flow_bcs(axis)
            # p = 1 Pa on the low face, 0 on the high face (the high-face term vanishes)
            L = fem.form(-1.0 * ufl.inner(v, normal) * ds(FACE_TAGS[(axis, 0)]))
            drops[axis] = 1.0
            key = axis
        else:
            bcs = []
            gradient = np.zeros(3)
            gradient[axis] = 1.0  # G = e_axis [Pa/m]: p = -G.x on the boundary
            p_d = -ufl.dot(ufl.as_vector(gradient.tolist()), x)
            L = fem.form(-p_d * ufl.inner(v, normal) * ds)
            drops[axis] = lengths[axis]
            key = "all"
        load_start = time.perf_counter()
        if key != matrix_bcs_key:  # linear: one matrix and factorisation for the three loads
            if A is not None:
                A.destroy()
            A = fem.petsc.assemble_matrix(a, bcs=bcs)
            A.assemble()
            ksp.setOperators(A)
            ksp.setFromOptions()
            matrix_bcs_key = key
        b = fem.petsc.assemble_vector(L)
        fem.petsc.apply_lifting(b, [a], bcs=[bcs])
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        fem.petsc.set_bc(b, bcs)
        assembled = time.perf_counter()
        ksp.solve(b, solution.vector)
        solution.x.scatter_forward()
        reason = ksp.getConvergedReason()
        if reason < 0:
            if solver == "direct":
                infog = ksp.getPC().getFactorMatrix().getMumpsInfog(1)
                cause = {-9: "out of memory", -13: "out of memory", -10: "singular matrix"}.get(
                    infog, f"MUMPS INFOG(1) = {infog}")
                raise RuntimeError(f"upscale: the LU factorisation failed on load {axis} ({cause}; "
                                   f"{dofs} dofs). Hint: use solver='iterative' for large fields")
            raise RuntimeError(f"upscale: the iterative solver failed on load {axis} (PETSc reason {reason}). "
                               "Hint: try solver='direct', or check the permeability contrast")
        u_h = solution.sub(0)
        for i in range(3):
            local = fem.assemble_scalar(fem.form(u_h[i] * ufl.dx))
            fluxes[i, axis] = comm.allreduce(local, op=MPI.SUM) / volume
        r = b.copy()
        A.mult(solution.vector, r)
        r.axpy(-1.0, b)
        info["loads"].append({"axis": axis, "iterations": ksp.getIterationNumber(),
                              "assemble_seconds": assembled - load_start,
                              "solve_seconds": time.perf_counter() - assembled,
                              "residual_norm": r.norm(), "rhs_norm": b.norm()})
        if xdmf and axis == 0:
            _write_xdmf(xdmf, mesh, solution, kinv_fn, k_ref, comm)
        b.destroy()
        r.destroy()
    info["ksp"] = ksp.getType()
    info["pc"] = ksp.getPC().getType()
    for name in list(opts.getAll()):
        if name.startswith(prefix):
            opts.delValue(name)
    ksp.destroy()
    if A is not None:
        A.destroy()
    return fluxes, drops, info, dofs


def _write_xdmf(path, mesh, solution, kinv_fn, k_ref, comm):
    import ufl
    from dolfinx import fem
    from dolfinx.io import XDMFFile

    tet = mesh.ufl_cell()
    flux = fem.Function(fem.FunctionSpace(mesh, ufl.VectorElement("DG", tet, 0)), name="flux")
    flux.interpolate(fem.Expression(solution.sub(0) * k_ref,
                                    flux.function_space.element.interpolation_points()))
    pressure = solution.sub(1).collapse()
    pressure.name = "pressure"
    perm = fem.Function(kinv_fn.function_space, name="permeability")
    values = kinv_fn.x.array.reshape(-1, 3, 3)
    perm.x.array[:] = (np.linalg.inv(values) * k_ref).reshape(-1)
    with XDMFFile(comm, str(path), "w") as f:
        f.write_mesh(mesh)
        f.write_function(pressure)
        f.write_function(flux)
        f.write_function(perm)


def validation_cases() -> dict:
    """Cases for ``python3 -m multiscale validate`` (serial meshes, exact references)."""
    from mpi4py import MPI

    from multiscale.validation import CaseResult

    def rotated_homogeneous() -> CaseResult:
        q = np.linalg.qr(np.random.default_rng(0).standard_normal((3, 3)))[0]
        tensor = q @ np.diag([1e-10, 3e-10, 7e-10]) @ q.T
        k = np.broadcast_to(tensor, (3, 2, 2, 3, 3))
        result = effective_permeability(k, 0.01, bc="linear", comm=MPI.COMM_SELF)
        return CaseResult(float(np.abs(result.k_eff - tensor).max() / np.abs(tensor).max()), 0.0, 1e-10,
                          relative=False, source="homogeneous rotated K, linear BC: k_eff = K exactly")

    def layers_harmonic() -> CaseResult:
        k = np.zeros((3, 3, 4, 3, 3))
        for i, value in enumerate([1.0, 1e4, 10.0, 100.0]):
            k[:, :, i] = np.eye(3) * value * 1e-12
        result = effective_permeability(k, 0.01, bc="no-flow", comm=MPI.COMM_SELF)
        return CaseResult(result.k_eff[2, 2], harmonic_mean(k)[2, 2], 1e-10,
                          source="layers normal to z, contrast 1e4, no-flow BC: k_zz = harmonic mean")

    return {"fem_homogeneous_rotated": rotated_homogeneous, "fem_layers_harmonic": layers_harmonic}


def averages_table(k_cells, porosity: float | None = None, d50: float | None = None,
                   k_eff: np.ndarray | None = None) -> list[dict]:
    """k_eff beside the arithmetic, harmonic and geometric means and Kozeny-Carman (m^2 and darcy)."""
    rows = []
    entries = [("fem", k_eff)] if k_eff is not None else []
    entries += [("arithmetic", arithmetic_mean(k_cells)), ("harmonic", harmonic_mean(k_cells)),
                ("geometric", geometric_mean(k_cells))]
    for name, tensor in entries:
        diag = np.diag(tensor)
        rows.append({"method": name, "k_m2": diag.tolist(), "k_darcy": (diag / DARCY).tolist()})
    if porosity is not None and d50 is not None:
        kc = float(kozeny_carman(porosity, d50))
        rows.append({"method": "kozeny-carman", "k_m2": [kc] * 3, "k_darcy": [kc / DARCY] * 3})
    return rows
