"""Finite-element upscaling: exact answers for homogeneous and layered fields, bounds, MPI, extremes."""

import re

import numpy as np
import pytest
from mpi4py import MPI

from multiscale import upscale
from multiscale.validation._upscale_cases import laminate_tensor, rotated_tensor as rotated

from conftest import ROOT, assert_collective


def field(shape, tensor):
    return np.broadcast_to(np.asarray(tensor, float), tuple(shape) + (3, 3)).copy()


@pytest.mark.parametrize("tensor", [np.eye(3) * 2e-10, rotated([1e-10, 3e-10, 7e-10])],
                         ids=["isotropic", "rotated-anisotropic"])
@pytest.mark.parametrize("refine", [1, 2])
def test_linear_bc_reproduces_homogeneous_tensor(tensor, refine):
    result = upscale.effective_permeability(field((3, 2, 2), tensor), [0.01, 0.02, 0.015], bc="linear",
                                            refine=refine, comm=MPI.COMM_SELF)
    assert np.allclose(result.k_eff, tensor, rtol=0, atol=1e-10 * np.abs(tensor).max())


def test_no_flow_gives_the_diagonal_of_a_diagonal_tensor():
    tensor = np.diag([1e-10, 4e-10, 9e-10])
    result = upscale.effective_permeability(field((2, 3, 2), tensor), 0.01, bc="no-flow", comm=MPI.COMM_SELF)
    assert np.allclose(result.k_eff, tensor, rtol=1e-10, atol=0)
    assert np.allclose(result.pressure_drops, 1.0)


def layered(contrast=1e4, layers=4):
    k = np.zeros((3, 3, layers, 3, 3))
    values = np.logspace(0, np.log10(contrast), layers)[[0, 3, 1, 2][:layers] if layers == 4 else slice(None)]
    for i, value in enumerate(values):
        k[:, :, i] = np.eye(3) * value * 1e-12
    return k


def test_layers_give_arithmetic_along_and_harmonic_across():
    k = layered()
    result = upscale.effective_permeability(k, 0.01, bc="no-flow", comm=MPI.COMM_SELF)
    arithmetic = upscale.arithmetic_mean(k)
    harmonic = upscale.harmonic_mean(k)
    assert result.k_eff[0, 0] == pytest.approx(arithmetic[0, 0], rel=1e-10)
    assert result.k_eff[1, 1] == pytest.approx(arithmetic[1, 1], rel=1e-10)
    assert result.k_eff[2, 2] == pytest.approx(harmonic[2, 2], rel=1e-10)
    # linear pressure on the side faces short-circuits the layers: only the flow along them is exact
    linear = upscale.effective_permeability(k, 0.01, bc="linear", comm=MPI.COMM_SELF)
    assert linear.k_eff[0, 0] == pytest.approx(arithmetic[0, 0], rel=1e-10)
    assert linear.k_eff[2, 2] > harmonic[2, 2]


def lognormal(shape, sigma, seed):
    rng = np.random.default_rng(seed)
    return np.exp(rng.normal(0, sigma, shape))[..., None, None] * np.eye(3) * 1e-12


def test_random_field_lies_within_wiener_bounds_and_converges():
    k = lognormal((4, 4, 4), 1.5, seed=3)
    lo, hi = np.diag(upscale.harmonic_mean(k)), np.diag(upscale.arithmetic_mean(k))
    results = [upscale.effective_permeability(k, 0.01, refine=r, comm=MPI.COMM_SELF) for r in (1, 2, 3)]
    for result in results:
        diag = np.diag(result.k_eff)
        assert np.all(lo <= diag) and np.all(diag <= hi)
    changes = [np.abs(np.diag(b.k_eff - a.k_eff)).max() for a, b in zip(results, results[1:])]
    assert changes[1] < changes[0]  # refinement converges
    geometric = np.diag(upscale.geometric_mean(k))
    assert np.all(lo <= geometric) and np.all(geometric <= hi)


def test_iterative_matches_direct():
    k = lognormal((4, 3, 3), 2.0, seed=5)
    direct = upscale.effective_permeability(k, 0.01, solver="direct", comm=MPI.COMM_SELF)
    iterative = upscale.effective_permeability(k, 0.01, solver="iterative", comm=MPI.COMM_SELF)
    assert np.allclose(iterative.k_eff, direct.k_eff, rtol=1e-6, atol=0)
    assert all(load["iterations"] > 0 for load in iterative.solver_info["loads"])


@pytest.mark.parametrize("contrast", [1e-8, 1e8])
def test_extreme_contrast_is_finite_and_bounded(contrast):
    k = np.zeros((2, 2, 2, 3, 3))
    k[...] = np.eye(3) * 1e-12
    k[0, 0, 0] = np.eye(3) * 1e-12 * contrast
    result = upscale.effective_permeability(k, 0.01, comm=MPI.COMM_SELF)
    lo, hi = np.diag(upscale.harmonic_mean(k)), np.diag(upscale.arithmetic_mean(k))
    diag = np.diag(result.k_eff)
    assert np.isfinite(diag).all()
    assert np.all(diag >= lo * (1 - 1e-8)) and np.all(diag <= hi * (1 + 1e-8))


def test_single_cell():
    result = upscale.effective_permeability(field((1, 1, 1), np.eye(3) * 5e-11), 0.004, comm=MPI.COMM_SELF)
    assert np.allclose(np.diag(result.k_eff), 5e-11, rtol=1e-10)


def test_zero_permeability_cells_refused_or_floored():
    k = field((2, 2, 2), np.eye(3) * 1e-12)
    k[1, 0, 1] = 0.0
    with pytest.raises(ValueError, match=r"cell \(1, 0, 1\) is not positive definite.*floor"):
        upscale.effective_permeability(k, 0.01, comm=MPI.COMM_SELF)
    result = upscale.effective_permeability(k, 0.01, floor=1e-9, comm=MPI.COMM_SELF)
    assert np.isfinite(result.k_eff).all() and 0 < result.k_eff[0, 0] < 1e-12
    # a floor below the resolvable eigenvalue ratio is refused, naming it (1e-12 gave 1e-5 errors)
    with pytest.raises(ValueError, match=r"cell \(1, 0, 1\) has eigenvalue 1e-24 m\^2, 1e-12 .*floor >= 1e-09"):
        upscale.effective_permeability(k, 0.01, floor=1e-12, comm=MPI.COMM_SELF)


@pytest.mark.parametrize("bad,fragment", [
    (lambda k: k.__setitem__((0, 1, 0, 0, 1), 5e-12), r"cell \(0, 1, 0\) is not symmetric"),
    (lambda k: k.__setitem__((1, 1, 1), -np.eye(3) * 1e-12), r"cell \(1, 1, 1\) is not positive definite"),
    (lambda k: k.__setitem__((0, 0, 1, 2, 2), np.nan), r"cell \(0, 0, 1\) holds NaN"),
])
def test_bad_tensors_name_the_cell(bad, fragment):
    k = field((2, 2, 2), np.eye(3) * 1e-12)
    bad(k)
    with pytest.raises(ValueError, match=fragment):
        upscale.effective_permeability(k, 0.01, comm=MPI.COMM_SELF)


@pytest.mark.parametrize("kwargs,fragment", [
    ({"bc": "dirichlet"}, "bc = 'dirichlet'"), ({"solver": "cg"}, "solver = 'cg'"),
    ({"refine": 0}, "refine = 0"), ({"cell_size": -1.0}, r"cell_size = \[-1.0, -1.0, -1.0\]: must be one length or 3 lengths"),
])
def test_bad_arguments(kwargs, fragment):
    args = {"cell_size": 0.01, **kwargs}
    with pytest.raises(ValueError, match=fragment):
        upscale.effective_permeability(field((1, 1, 1), np.eye(3)), comm=MPI.COMM_SELF, **args)


def test_means_and_kozeny_carman():
    k = np.stack([np.eye(3) * 1.0, np.eye(3) * 4.0]).reshape(2, 1, 1, 3, 3)
    assert np.allclose(upscale.arithmetic_mean(k), np.eye(3) * 2.5)
    assert np.allclose(upscale.harmonic_mean(k), np.eye(3) * 1.6)
    assert np.allclose(upscale.geometric_mean(k), np.eye(3) * 2.0)
    # Kozeny-Carman at n = 0.4, d = 1 mm: 1e-6 * 0.064 / (180 * 0.36)
    assert upscale.kozeny_carman(0.4, 1e-3) == pytest.approx(1e-6 * 0.064 / 64.8)
    with pytest.raises(ValueError, match=r"porosity = 1.2: must lie in \(0, 1\)"):
        upscale.kozeny_carman(1.2, 1e-3)
    table = upscale.averages_table(k, porosity=0.35, d50=0.01, k_eff=np.eye(3) * 2.0)
    assert [r["method"] for r in table] == ["fem", "arithmetic", "harmonic", "geometric", "kozeny-carman"]


def _one_line(excinfo, *fragments):
    message = str(excinfo.value)
    assert "\n" not in message and all(f in message for f in fragments), message


@pytest.mark.parametrize("tensors,fragments", [
    ([np.diag([1e-12, 1e-12, 1e-28])], ["cell (0, 0, 0) has eigenvalue 1e-28", "within the cell 1e-16", ">= 1e-09"]),
    ([np.diag([1.0, 1.0, 1e-320])], ["cell (0, 0, 0) has eigenvalue 1e-320", ">= 1e-09"]),
    ([np.diag([1e-12, 1e-12, 1e-22])], ["within the cell 1e-10"]),  # k_eff error 1.5e-6 of the largest
    ([np.eye(3) * 1e-12, np.eye(3) * 1e-23], ["cell (0, 0, 1) has eigenvalue 1e-23", "1e-11 of the field's "
                                              "largest 1e-12 m^2 (cell (0, 0, 0); within the cell 1)"]),
], ids=["anisotropic-1e-16", "subnormal", "anisotropic-1e-10", "layers-1e-11"])
def test_unresolvable_eigenvalue_ratios_are_refused(tensors, fragments):
    # within a cell K^-1's stiff entries swamp the others (old: k_yy = -4.2e-12 for the first);
    # between layers the harmonic mean is off by about 1e-16 / ratio (old: 1e-3 at 1e-14)
    k = np.asarray(tensors).reshape(1, 1, len(tensors), 3, 3)
    for solver in upscale.SOLVERS:
        with pytest.raises(ValueError) as excinfo:
            upscale.effective_permeability(k, 1e-3, solver=solver, comm=MPI.COMM_SELF)
        _one_line(excinfo, *fragments)


@pytest.mark.parametrize("bc", upscale.BOUNDARY_CONDITIONS)
def test_at_the_eigenvalue_ratio_limit_k_eff_is_accurate_with_both_solvers(bc):
    # no-flow is exact for a diagonal tensor only; the others for any homogeneous tensor
    tensor = np.diag([1.0, 1.0, 1e-9]) * 1e-12 if bc == "no-flow" else rotated(np.array([1.0, 1e-9, 1e-9]) * 1e-12, seed=2)
    k, exact = field((2, 1, 1), tensor), tensor
    result = upscale.effective_permeability(k, 1e-3, bc=bc, solver="direct", comm=MPI.COMM_SELF)
    assert np.abs(result.k_eff - exact).max() <= 1e-6 * 1e-12, result.k_eff  # measured 3e-7
    # iterative: an accurate k_eff or a one-line failure, never a wrong result (it returned errors
    # of 1 when it stopped on the preconditioned residual); linear's GMRES converges here (error 2.4e-7
    # of k measured), no-flow's and periodic's break down (PETSc reason -5) and say so
    try:
        result = upscale.effective_permeability(k, 1e-3, bc=bc, solver="iterative", comm=MPI.COMM_SELF)
    except RuntimeError as error:
        assert bc != "linear" and "\n" not in str(error) and "Hint" in str(error), error
    else:
        assert np.abs(result.k_eff - exact).max() <= 1e-6 * 1e-12, result.k_eff
    layers = np.stack([np.eye(3) * 1e-12, np.eye(3) * 1e-21]).reshape(1, 1, 2, 3, 3)
    across = upscale.harmonic_mean(layers)[2, 2]
    for solver in upscale.SOLVERS:
        result = upscale.effective_permeability(layers, 1e-3, bc=bc, solver=solver, comm=MPI.COMM_SELF)
        assert result.k_eff[2, 2] == pytest.approx(across, rel=1e-6), solver


def test_tiny_or_huge_permeability_field_is_refused():
    for k, said in ((1e-31, "largest eigenvalue 1e-31 m^2"), (1e10, "largest eigenvalue 1e+10 m^2")):
        with pytest.raises(ValueError) as excinfo:
            upscale.effective_permeability(field((1, 1, 1), np.eye(3) * k), 1e-3, comm=MPI.COMM_SELF)
        _one_line(excinfo, said, "must be in [1e-30, 1] m^2", "Hint: k is in m^2")


def test_a_mesh_too_fine_to_build_is_refused_before_gmsh():
    """refine = 150 on one cell (2e7 tetrahedra) made gmsh raise a bare Exception(''), 100000 abort."""
    with pytest.raises(ValueError) as excinfo:
        upscale.effective_permeability(field((1, 1, 1), np.eye(3) * 1e-12), 1e-3, refine=150, comm=MPI.COMM_SELF)
    _one_line(excinfo, "refine = 150 on (1, 1, 1) cells: 2.02e+07 tetrahedra, above the 1e+07", "Hint: a lower refine")


def test_asymmetry_is_found_at_any_scale():
    """The symmetry test compared norms, which overflowed for entries above 1e154: a 5e199
    off-diagonal term of a 1e200 tensor passed and was dropped."""
    for scale in (1e-12, 1e200):
        k = field((1, 1, 1), np.eye(3) * scale)
        k[0, 0, 0, 0, 1] = 0.5 * scale
        with pytest.raises(ValueError, match=r"k_cells: cell \(0, 0, 0\) is not symmetric"):
            upscale.check_tensors(k)


def test_floor_does_not_clamp_negative_eigenvalues():
    k = field((2, 1, 1), np.eye(3) * 1e-12)
    k[0, 0, 0, 0, 0] = -1e-12  # old: accepted with floor, k_xx = 2e-24
    for call in (lambda: upscale.effective_permeability(k, 1e-3, floor=1e-9, comm=MPI.COMM_SELF),
                 lambda: upscale.check_tensors(k, floor=1e-9)):
        with pytest.raises(ValueError) as excinfo:
            call()
        _one_line(excinfo, "cell (0, 0, 0) has a negative eigenvalue -1e-12", "floor raises only zero", "Hint")
    k[0, 0, 0] = -np.eye(3) * 1e-25  # round-off of a zero tensor (1e-13 of the largest): floored
    assert upscale.check_tensors(k, floor=1e-9)[0, 0, 0, 0, 0] == pytest.approx(1e-21)


@pytest.mark.parametrize("args,fragment", [
    ((np.nan, 1e-3), "porosity = nan"), ((np.array([0.3, np.nan]), 1e-3), "porosity = array([0.3, nan])"),
    ((0.4, 1e-3, 0.0), "constant = 0.0"), ((0.4, 1e-3, -180.0), "constant = -180.0"), ((0.4, np.inf), "d = inf"),
    ((0.4, 1e200), "k = inf"), ((0.4, 1e-200), "k = 0.0"), ((0.4, "1 mm"), "d = '1 mm'"),
])
def test_kozeny_carman_refuses_what_is_not_a_permeability(args, fragment):
    with pytest.raises(ValueError) as excinfo:  # old: nan, inf, a negative k, an OverflowError
        upscale.kozeny_carman(*args)
    _one_line(excinfo, fragment)


@pytest.mark.parametrize("kwargs,fragment", [
    ({"porosity": np.nan, "d50": 1e-3}, "porosity = nan"), ({"porosity": 0.4, "d50": -1.0}, "d = -1.0"),
    ({"k_eff": np.full((3, 3), np.nan)}, "k_eff: shape (3, 3), diagonal [nan, nan, nan]"),
    ({"k_eff": np.eye(2)}, "k_eff: shape (2, 2)"),
    # one without the other: the Kozeny-Carman row was dropped without a word
    ({"porosity": 0.4}, "porosity = 0.4 without d50: the Kozeny-Carman row needs both"),
    ({"d50": 1e-3}, "d50 = 0.001 without porosity"),
])
def test_averages_table_refuses_nan_rows(kwargs, fragment):
    k = field((2, 1, 1), np.eye(3) * 1e-12)
    with pytest.raises(ValueError) as excinfo:
        upscale.averages_table(k, **kwargs)
    _one_line(excinfo, fragment)


@pytest.mark.parametrize("cell_size,fragment", [
    (1e-300, "cell_size = [1e-300, 1e-300, 1e-300]"), (1e300, "in [1e-12, 1e+06] m"),
    (1e-13, "cell_size = [1e-13"), (1e7, "cell_size = [10000000.0"), ([1e-3, 1e-3], "cell_size: shape (2,)"),
    ("1 mm", "cell_size = '1 mm'"), ([1e-6, 1e-6, 1e-2], "edge ratio 1e+04, must be <= 1000"),
])
def test_cell_size_outside_what_the_mesher_handles_is_refused(cell_size, fragment):
    with pytest.raises(ValueError) as excinfo:  # old: gmsh "OpenCASCADE exception", a numpy broadcast error
        upscale.effective_permeability(field((1, 1, 1), np.eye(3) * 1e-12), cell_size, comm=MPI.COMM_SELF)
    _one_line(excinfo, fragment, "Hint" if "shape" not in fragment and "'" not in fragment else "")


# 1e-7 m and below: gmsh's "OpenCASCADE exception" before the box was meshed at a shortest edge near 1
# the iterative solver breaks down (PETSc reason -5, one line) on cells 1000 times longer than wide
@pytest.mark.parametrize("cell_size,solver", [(s, "direct") for s in (1e-12, 1e-8, 1e6, [1e-3, 1e-3, 1.0],
                                                                     [1e-10, 1e-10, 1e-7])]
                         + [(s, "iterative") for s in (1e-12, 1e-8, 1e6, [1e-6, 2e-6, 1e-5])])
def test_cell_sizes_at_the_limits_give_exact_k(cell_size, solver):
    tensor = rotated([1e-12, 2e-12, 5e-12], seed=1)
    result = upscale.effective_permeability(field((2, 1, 1), tensor), cell_size, bc="periodic", solver=solver,
                                            comm=MPI.COMM_SELF)
    assert np.abs(result.k_eff - tensor).max() <= 1e-9 * 5e-12
    layers = np.stack([field((1, 1, 1), np.eye(3) * k)[0] for k in (1e-12, 1e-10)])  # two layers along x
    noflow = np.diag(upscale.effective_permeability(layers, cell_size, solver=solver, comm=MPI.COMM_SELF).k_eff)
    exact = [2 / (1e12 + 1e10), 0.5 * (1e-12 + 1e-10), 0.5 * (1e-12 + 1e-10)]  # harmonic across, arithmetic along
    assert np.allclose(noflow, exact, rtol=1e-8, atol=0)


def test_xdmf_output(tmp_path):
    k = lognormal((2, 2, 2), 1.0, seed=1)
    upscale.effective_permeability(k, 0.01, comm=MPI.COMM_SELF, xdmf=str(tmp_path / "darcy.xdmf"))
    text = (tmp_path / "darcy.xdmf").read_text()
    assert all(name in text for name in ("pressure_Pa", "flux_m_per_s", "permeability_m2"))
    # every load case: the gradient along x, y and z as the time steps 0, 1, 2
    assert all(f'<Time Value="{t}"' in text for t in (0, 1, 2)), text[:2000]
    # placed at a corner in the caller's frame (the specimen's among the grains): the file's mesh is
    # moved, the solves are not (the same bits)
    corner = np.array([0.1234567, 2.5e-3, 7.77])
    placed = upscale.effective_permeability(k, 0.01, comm=MPI.COMM_SELF, xdmf=str(tmp_path / "placed.xdmf"),
                                            origin=corner)
    plain = upscale.effective_permeability(k, 0.01, comm=MPI.COMM_SELF)
    assert np.array_equal(placed.k_eff, plain.k_eff)
    from dolfinx import io

    with io.XDMFFile(MPI.COMM_SELF, str(tmp_path / "placed.xdmf"), "r") as f:
        x = f.read_mesh(name="mesh").geometry.x
    assert np.allclose([x.min(axis=0), x.max(axis=0)], [corner, corner + 0.02], rtol=1e-14, atol=0)
    with pytest.raises(ValueError, match=re.escape("origin = (1, 2): allowed 3 finite numbers")):
        upscale.effective_permeability(k, 0.01, comm=MPI.COMM_SELF, origin=(1, 2))


@pytest.mark.mpi
def test_direct_solver_on_a_tall_field_over_the_ranks():
    # MUMPS stopped with INFOG(1) = -9 (workspace) on the z load of this field on two ranks, at its
    # default workspace margin (a tall specimen's field in the upscale stage)
    k = field((3, 3, 11), np.eye(3) * 1e-7)
    result = upscale.effective_permeability(k, [0.0232, 0.0232, 0.0196], comm=MPI.COMM_WORLD)
    assert np.allclose(np.diag(result.k_eff), 1e-7, rtol=1e-12, atol=0)


@pytest.mark.mpi
def test_same_k_eff_on_one_and_two_ranks():
    k = lognormal((4, 3, 3), 1.0, seed=9)
    distributed = upscale.effective_permeability(k, 0.01, comm=MPI.COMM_WORLD)
    serial = upscale.effective_permeability(k, 0.01, comm=MPI.COMM_SELF)
    assert_collective(np.allclose(distributed.k_eff, serial.k_eff, rtol=1e-8, atol=0),
                      f"{np.diag(distributed.k_eff)} vs {np.diag(serial.k_eff)}")
    flux = MPI.COMM_WORLD.allgather(float(distributed.fluxes[0, 0]))
    assert_collective(len(set(flux)) == 1, f"ranks report different fluxes {flux}")


# --------------------------------------------------------------------------- periodic boundary conditions
# Exactness: a homogeneous K and a laminate (cells aligned with the layers) have piecewise-constant
# exact fluxes with continuous normal components, which lie in RT1; the mixed method then returns
# them exactly, so only round-off (about 1e-13 relative at contrast 1e4) separates k_eff from K.


@pytest.mark.parametrize("tensor", [np.eye(3) * 2e-10, rotated([1e-10, 3e-10, 7e-10]),
                                    rotated([1e-12, 5e-11, 2e-10], seed=4)],
                         ids=["isotropic", "rotated-anisotropic", "rotated-contrast-200"])
@pytest.mark.parametrize("refine", [1, 2])
def test_periodic_bc_reproduces_homogeneous_tensor(tensor, refine):
    result = upscale.effective_permeability(field((3, 2, 2), tensor), [0.01, 0.02, 0.015], bc="periodic",
                                            refine=refine, comm=MPI.COMM_SELF)
    assert np.abs(result.k_eff - tensor).max() <= 1e-10 * np.abs(tensor).max()
    assert np.allclose(result.pressure_drops, [0.03, 0.04, 0.03], rtol=1e-12)


def test_periodic_layers_give_harmonic_across_and_arithmetic_along():
    k = layered()
    result = upscale.effective_permeability(k, 0.01, bc="periodic", comm=MPI.COMM_SELF)
    exact = np.diag([upscale.arithmetic_mean(k)[0, 0], upscale.arithmetic_mean(k)[1, 1],
                     upscale.harmonic_mean(k)[2, 2]])
    assert np.abs(result.k_eff - exact).max() <= 1e-10 * np.abs(exact).max()
    # the linear condition's side faces short-circuit the layers; periodic does not
    linear = upscale.effective_permeability(k, 0.01, bc="linear", comm=MPI.COMM_SELF)
    assert linear.k_eff[2, 2] > 1.5 * result.k_eff[2, 2]


@pytest.mark.parametrize("cells_per_layer", [1, 2])
def test_periodic_laminate_of_rotated_anisotropic_layers_is_exact(cells_per_layer):
    layers = [rotated(np.array([1.0, 2.0, 5.0]) * v * 1e-12, seed=i) for i, v in enumerate((1.0, 1e4, 10.0, 100.0))]
    k = np.repeat(np.broadcast_to(np.asarray(layers)[None, None], (2, 3, 4, 3, 3)), cells_per_layer, axis=2)
    result = upscale.effective_permeability(k, [0.01, 0.02, 0.005], bc="periodic", comm=MPI.COMM_SELF)
    exact = laminate_tensor(layers)
    scale = np.sqrt(np.outer(np.diag(exact), np.diag(exact)))  # entry ij against sqrt(k_ii k_jj)
    assert (np.abs(exact) / scale)[np.triu_indices(3, 1)].min() > 1e-3  # a full tensor: every coupling seen
    assert (np.abs(result.k_eff - exact) / scale).max() <= 1e-10  # measured 2e-13


def test_laminate_reference_reduces_to_the_wiener_bounds():
    layers = [np.diag([1.0, 2.0, 3.0]) * v for v in (1.0, 10.0, 100.0)]
    exact = laminate_tensor(layers, thickness=[1.0, 2.0, 1.0])
    h = np.array([1.0, 2.0, 1.0]) / 4
    values = np.array([1.0, 10.0, 100.0])
    assert exact[0, 0] == pytest.approx(np.sum(h * values))
    assert exact[1, 1] == pytest.approx(2 * np.sum(h * values))
    assert exact[2, 2] == pytest.approx(3 / np.sum(h / values))
    assert np.abs(exact - np.diag(np.diag(exact))).max() == 0


def test_periodic_random_field_is_symmetric_bounded_and_below_linear():
    k = lognormal((4, 4, 3), 1.5, seed=7)
    periodic = upscale.effective_permeability(k, 0.01, bc="periodic", comm=MPI.COMM_SELF)
    linear = upscale.effective_permeability(k, 0.01, bc="linear", comm=MPI.COMM_SELF)
    scale = np.abs(periodic.k_eff).max()
    assert np.abs(periodic.k_eff - periodic.k_eff.T).max() <= 1e-10 * scale
    assert np.abs(periodic.k_eff - np.diag(np.diag(periodic.k_eff))).max() > 1e-4 * scale  # really off-diagonal
    lo, hi = np.diag(upscale.harmonic_mean(k)), np.diag(upscale.arithmetic_mean(k))
    assert np.all(lo <= np.diag(periodic.k_eff)) and np.all(np.diag(periodic.k_eff) <= hi)
    # both minimise 1/2 (K^-1 u, u) - G.int(u) over div-free RT fluxes, periodic ones a subset of
    # all: G.K_linear.G >= G.K_periodic.G for every G (Loewner order), also discretely
    assert np.linalg.eigvalsh(linear.k_eff - periodic.k_eff).min() >= -1e-10 * scale


def test_periodic_iterative_matches_direct():
    k = lognormal((4, 3, 3), 2.0, seed=5)
    direct = upscale.effective_permeability(k, 0.01, bc="periodic", solver="direct", comm=MPI.COMM_SELF)
    iterative = upscale.effective_permeability(k, 0.01, bc="periodic", solver="iterative", comm=MPI.COMM_SELF)
    assert np.abs(iterative.k_eff - direct.k_eff).max() <= 1e-6 * np.abs(direct.k_eff).max()


def test_periodic_xdmf_writes_the_total_pressure(tmp_path):
    k = field((2, 2, 2), np.eye(3) * 1e-12)
    upscale.effective_permeability(k, 0.01, bc="periodic", comm=MPI.COMM_SELF, xdmf=str(tmp_path / "p.xdmf"))
    text = (tmp_path / "p.xdmf").read_text()
    assert all(name in text for name in ("pressure", "flux", "permeability"))


def test_petsc_objects_are_released_when_a_solve_fails(monkeypatch):
    from petsc4py import PETSc

    from multiscale.upscale import _solver

    destroyed = []

    def record(*objects):
        destroyed.extend(type(o).__name__ for o in objects if o is not None)
        return real(*objects)

    def fail(*args):
        raise RuntimeError("upscale: forced failure")

    real = _solver._destroy
    monkeypatch.setattr(_solver, "_destroy", record)
    monkeypatch.setattr(_solver, "_check_converged", fail)
    with pytest.raises(RuntimeError, match="forced failure"):
        upscale.effective_permeability(field((1, 1, 1), np.eye(3) * 1e-12), 0.01, bc="periodic", comm=MPI.COMM_SELF)
    assert {"KSP", "Mat", "Vec"} <= set(destroyed)
    assert not [name for name in PETSc.Options().getAll() if name.startswith("upscale_")]


@pytest.mark.mpi
def test_periodic_same_tensor_on_one_and_two_ranks():
    k = lognormal((4, 3, 3), 1.0, seed=9)
    distributed = upscale.effective_permeability(k, 0.01, bc="periodic", comm=MPI.COMM_WORLD)
    serial = upscale.effective_permeability(k, 0.01, bc="periodic", comm=MPI.COMM_SELF)
    scale = np.abs(serial.k_eff).max()
    assert_collective(np.abs(distributed.k_eff - serial.k_eff).max() <= 1e-8 * scale,
                      f"{distributed.k_eff} vs {serial.k_eff}")
    tensor = rotated([1e-10, 3e-10, 7e-10])
    homogeneous = upscale.effective_permeability(field((3, 2, 2), tensor), 0.01, bc="periodic", comm=MPI.COMM_WORLD)
    assert_collective(np.abs(homogeneous.k_eff - tensor).max() <= 1e-10 * np.abs(tensor).max(),
                      f"{homogeneous.k_eff} vs {tensor}")


@pytest.mark.parametrize("cell_size", [1e-9, 3e-3, 2e5])
def test_box_mesh_is_in_metres_at_any_scale(cell_size):
    # gmsh meshes a box of shortest edge near 1; the coordinates (and the XDMF's) come back in metres
    from multiscale.upscale._mesh import box_mesh

    size = np.array([1.0, 2.0, 1.5]) * cell_size
    mesh, _, lengths = box_mesh((3, 2, 1), size, 2, MPI.COMM_SELF)
    x = mesh.geometry.x
    assert np.allclose(lengths, [3, 2, 1] * size, rtol=1e-15)
    assert np.allclose(x.min(axis=0), 0.0, atol=1e-15 * cell_size) and np.allclose(x.max(axis=0), lengths, rtol=1e-14)
    assert len(np.unique(np.round(x[:, 0] / size[0] * 2, 9))) == 3 * 2 + 1  # refine 2: 7 planes along x


def test_the_stage_names_fem_refine_for_a_mesh_too_fine():
    from multiscale import scene
    from multiscale.upscale.stage import _upscale

    data = scene.load("tiny").content()
    data["analysis"]["fem_refine"] = 16
    sc = scene.from_dict(data)
    with pytest.raises(scene.InputDataError, match=r"analysis.fem_refine = 16: the field of \(8, 8, 8\) cells would "
                                                   r"mesh into more than 1e\+07 tetrahedra\. Hint: a lower fem_refine"):
        _upscale(field((8, 8, 8), np.eye(3) * 1e-12), 1e-3, sc, MPI.COMM_SELF)


def test_a_field_the_iterative_solver_fails_on_is_solved_with_lu(monkeypatch, caplog):
    """GMRES + AMG, which the stage picks for large fields, stalled on a tiny scene of 0.5-d50 cells
    whose floored cells (k_yy = 0) left eigenvalue ratios of 1e-9 (PETSc reason -3, exit 1 after the
    LBM); MUMPS solves that field. The stage falls back to LU for that solve and the raised-floor one
    after it, names both solvers where both fail, and refuses LU beyond LU_FALLBACK_LIMIT FEM cells."""
    import logging

    from multiscale import scene, upscale
    from multiscale.upscale import stage

    real = upscale.effective_permeability
    failure = RuntimeError("upscale: the iterative solver failed on load 0 (PETSc reason -3). Hint: try solver='direct'")
    calls = []

    def stalls(*args, solver="direct", **kwargs):  # GMRES fails from the call numbered `fails_from` on
        calls.append(solver)
        if solver == "iterative" and len(calls) > fails_from:
            raise failure
        return real(*args, solver="direct", **kwargs)

    field = np.tile(np.eye(3) * 1e-12, (2, 2, 2, 1, 1))
    field[0, 0, 0] = np.diag([1e-12, 0.0, 1e-12])  # floored: a second solve with the floor raised
    tiny = scene.load(ROOT / "scenes" / "tiny.toml")
    monkeypatch.setattr(stage, "choose_solver", lambda cells, refine: "iterative")
    monkeypatch.setattr(upscale, "effective_permeability", stalls)
    for fails_from, expected in ((0, ["iterative", "direct", "direct"]), (1, ["iterative", "iterative", "direct"])):
        calls.clear()
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="multiscale"):
            record, _, _ = stage._upscale(field, 0.01, tiny, MPI.COMM_WORLD)
        assert calls == expected and record["solver"] == "direct", calls
        assert "solving the 2x2x2 field again with the direct solver" in caplog.text
    assert np.array_equal(record["k_eff"], real(upscale.check_tensors(field, stage.FLOOR), 0.01, solver="direct",
                                                refine=tiny.analysis.fem_refine, bc=tiny.analysis.fem_bc).k_eff)
    monkeypatch.setattr(upscale, "effective_permeability", lambda *a, **k: (_ for _ in ()).throw(failure))
    with pytest.raises(RuntimeError, match=r"^upscale: the iterative solver failed on load 0 \(PETSc reason -3\), "
                                           r"and then the iterative solver failed .* Hint: a lower analysis.fem_refine"):
        stage._upscale(field, 0.01, tiny, MPI.COMM_WORLD)
    monkeypatch.setattr(stage, "LU_FALLBACK_LIMIT", 7)  # the 2x2x2 field's 8 FEM cells beyond it: no LU
    with pytest.raises(RuntimeError, match=r"the field's 8 FEM cells are more than LU solves instead \(7\)\. Hint"):
        stage._upscale(field, 0.01, tiny, MPI.COMM_WORLD)


def test_a_checkerboard_converges_from_below_to_keller_s_exact_value():
    """A checkerboard of k1 and k2 in x-z, uniform along y, periodic: k_xx = k_zz = sqrt(k1 k2) exactly
    (Keller 1964, Dykhne 1970), the first exact reference that is not a laminate. The mixed method's
    flux minimises the complementary energy over a conforming RT space (Brezzi & Fortin 1991), so its
    k_eff is a lower bound that rises as the nested meshes refine; the corners' singularity makes the
    rise slow (measured -38.6, -26.9, -17.0, -10.3 % at refine 1, 2, 4, 8). k_yy is the arithmetic mean
    exactly, and swapping the phases is a shift by one cell: the same k_eff."""
    k1, k2 = 1e-12, 1e-11
    phase = (np.add.outer(np.arange(2), np.arange(2)) % 2).reshape(2, 1, 2)  # (x, y, z) cells
    field = np.where(phase[..., None, None] == 0, k1, k2) * np.eye(3)
    exact = np.sqrt(k1 * k2)
    errors = []
    for refine in (1, 2, 4, 8):
        k = upscale.effective_permeability(field, 0.01, bc="periodic", refine=refine).k_eff
        assert k[0, 0] == pytest.approx(k[2, 2], rel=1e-9) and k[1, 1] == pytest.approx((k1 + k2) / 2, rel=1e-9)
        errors.append(k[0, 0] / exact - 1)
    assert all(e < 0 for e in errors) and all(a < b for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] > -0.11, errors
    swapped = np.where(phase[..., None, None] == 0, k2, k1) * np.eye(3)
    np.testing.assert_allclose(upscale.effective_permeability(swapped, 0.01, bc="periodic", refine=2).k_eff,
                               upscale.effective_permeability(field, 0.01, bc="periodic", refine=2).k_eff,
                               rtol=1e-9, atol=1e-9 * exact)
