"""Lattice Boltzmann permeability: exact slit flow, Zick & Homsy spheres, tau independence, extremes."""

import re

import numpy as np
import pytest

from multiscale import DARCY, lbm
from multiscale.lbm import _kernels
from multiscale.dem.data import Particles
from multiscale.validation import (poiseuille_reference, poiseuille_slit, sphere_array, sphere_array_level,
                                   zick_homsy_permeability)
from multiscale.voxel import voxelize, wall_distance

from conftest import assert_collective


def test_poiseuille_slit_exact_at_the_nodes():
    width = 9
    result = lbm.permeability(poiseuille_slit(width), 1.0, directions=(0,), tol=1e-11,
                              keep_velocity=True)
    assert result.converged[0]
    # node-averaged flux with the discrete offset 1/24 of the halfway wall
    assert result.k[0, 0] == pytest.approx(poiseuille_reference(width), rel=1e-8)
    # velocity per unit driving gradient: y (H - y) / 2 at y = 1/2, 3/2, ... from the wall
    y = np.arange(width) + 0.5
    profile = result.velocity[0][1, 2, 1:, 0]
    assert np.allclose(profile, y * (width - y) / 2, rtol=1e-8)
    assert np.allclose(result.velocity[0][..., 1:], 0, atol=1e-12)
    assert result.k_darcy[0, 0] == pytest.approx(result.k[0, 0] / DARCY)
    assert np.array_equal(result.k_sym_darcy, result.k_sym / DARCY)


@pytest.mark.parametrize("magic", [1 / 12, 1 / 6, 3 / 16, 1 / 4])
def test_the_slit_is_exact_for_every_magic_with_its_slip(magic):
    # TRT bounce-back on the slit is exact for any Lambda up to a wall slip (16 Lambda - 3) / 24 of the
    # node velocities (Ginzburg, Verhaeghe & d'Humieres 2008): k = (H^2/12 + (8 Lambda - 1)/12) H/(H + 1),
    # the reference of the test above at 3/16. Measured within 1.4e-12 (H = 5 and 9, these four Lambda)
    width = 5
    result = lbm.permeability(poiseuille_slit(width), 1.0, directions=(0,), tol=1e-11, magic=magic,
                              keep_velocity=True, max_steps=10**6)
    assert result.converged[0]
    assert result.k[0, 0] == pytest.approx((width**2 / 12 + (8 * magic - 1) / 12) * width / (width + 1), rel=1e-9)
    y = np.arange(width) + 0.5
    profile = result.velocity[0][1, 2, 1:, 0]
    assert np.allclose(profile, y * (width - y) / 2 + (16 * magic - 3) / 24, rtol=1e-9, atol=0)
    assert np.allclose(result.velocity[0][..., 1:], 0, atol=1e-12)


def test_a_square_duct_converges_to_its_exact_series_at_second_order():
    # the first cross-section in two dimensions: a square duct of side s has the mean velocity
    # u = (s^2 g / nu) (1 - (192 / pi^5) sum_odd tanh(n pi / 2) / n^5) / 12 = 0.0351443 s^2 g / nu (White 2006,
    # Viscous Fluid Flow, eq. 3-48). Halfway walls are exact on the flat faces (TRT, Lambda = 3/16) and not
    # at the corners: measured +4.85, +1.41, +0.37 % at s = 4, 8, 16 voxels, order 1.78 then 1.93
    n = np.arange(1, 200, 2)
    shape = (1 - 192 / np.pi**5 * np.sum(np.tanh(n * np.pi / 2) / n**5)) / 12
    errors = []
    for side in (8, 16):
        solid = np.ones((2, side + 1, side + 1), bool)  # one wall voxel: the duct's area over the cell's
        solid[:, 1:, 1:] = False
        k = lbm.permeability(solid, 1.0, directions=(0,), tol=1e-10).k[0, 0]
        errors.append(k / (shape * side**2 * side**2 / (side + 1) ** 2) - 1)
    assert 0 < errors[1] < 0.005 and np.log2(errors[0] / errors[1]) > 1.8, errors


def test_slit_permeability_scales_with_voxel_size_squared():
    a = lbm.permeability(poiseuille_slit(6), 1e-5, directions=(0,), tol=1e-9)
    b = lbm.permeability(poiseuille_slit(6), 2e-5, directions=(0,), tol=1e-9)
    assert b.k[0, 0] == pytest.approx(4 * a.k[0, 0], rel=1e-12)


def test_slit_does_not_percolate_across_the_walls():
    result = lbm.permeability(poiseuille_slit(6), 1.0, tol=1e-8)
    assert result.percolating == (True, True, False)
    assert np.all(result.k[:, 2] == 0) and np.all(result.k[2, :] == 0)
    assert result.k[0, 0] == pytest.approx(result.k[1, 1], rel=1e-8)
    assert result.steps[2] == 0 and result.converged[2]


def test_zick_homsy_at_32_voxels_per_diameter():
    c = 0.343
    image, radius = sphere_array(32, c)
    result = lbm.permeability(image, 1.0, directions=(0,), tol=1e-6)
    # the staircase's known error, low: measured -2.47 % (a bias up to +5 % had passed a symmetric 3 %)
    assert -0.03 < result.k[0, 0] / zick_homsy_permeability(radius, c) - 1 < -0.02
    assert result.mach_max <= 0.05 * np.sqrt(3)


@pytest.mark.parametrize("c,d,tolerance", [(0.45, 16, 0.005), (0.343, 32, 0.005), (0.5236, 16, 0.02)])
def test_interpolated_walls_meet_zick_homsy_where_the_staircase_does_not(c, d, tolerance):
    # bench_lbm_validation: at 16 voxels per diameter the staircase is 4-10 % low; the sub-voxel sphere
    # within 0.5 % at the first two here (+0.04 % at c = 0.343 and 16 voxels, test_demos); the touching
    # spheres, whose gaps close to a point, -1.42 % at 16 (the staircase -9.57 %; -0.35 % at 32)
    image, radius = sphere_array(d, c)
    reference = zick_homsy_permeability(radius, c)
    staircase = lbm.permeability(image, 1.0, directions=(0,), tau=2.0, tol=1e-7).k[0, 0]
    sphere = lbm.permeability(image, 1.0, directions=(0,), tau=2.0, tol=1e-7,
                              wall_level=sphere_array_level(d, c)).k[0, 0]
    assert sphere == pytest.approx(reference, rel=tolerance)
    assert abs(sphere / reference - 1) < abs(staircase / reference - 1) / 4


def offset_slit(bottom: float, width: float):
    """Walls at z = bottom and bottom + width (voxel centres at z = k + 1/2), periodic in x, y;
    their signed distance and the exact node-averaged permeability of the slit."""
    nz = int(np.ceil(bottom + width)) + 2
    z = np.arange(nz) + 0.5
    level = np.broadcast_to(np.minimum(z - bottom, bottom + width - z), (3, 3, nz)).copy()
    solid = level <= 0
    pore = z[~solid[0, 0]]
    exact = ((pore - bottom) * (bottom + width - pore) / 2).sum() / nz
    return solid, np.where(solid, np.minimum(level, 0), level), exact


def test_interpolated_walls_are_second_order_and_exact_halfway():
    errors = []
    for scale in (1, 2, 4):
        solid, level, exact = offset_slit(1.25, 9.0 * scale)  # walls a quarter voxel off the nodes
        k = lbm.permeability(solid, 1.0, directions=(0,), tol=1e-11, wall_level=level, max_steps=10**6).k[0, 0]
        errors.append(k / exact - 1)
    assert abs(errors[0]) < 0.005
    orders = np.log2(np.abs(errors[:-1]) / np.abs(errors[1:]))
    assert np.all(orders > 1.8), orders
    # walls halfway between nodes: the same as the staircase, exact for TRT with Lambda = 3/16
    solid, level, exact = offset_slit(1.0, 9.0)
    k = lbm.permeability(solid, 1.0, directions=(0,), tol=1e-11, wall_level=level).k[0, 0]
    assert k == pytest.approx(exact, rel=1e-8)


def test_node_shut_along_the_flow_gives_no_spurious_flux():
    # a slit whose 3-voxel wall has a 2-deep shaft: the shaft's bottom node has every x link in
    # solid, so its x populations swap each step (a period-2 mode about u = 0). Read at one step
    # it showed u = F/2 there and k grew with nu; averaged over two steps it is 0 and k tau-free.
    solid = np.zeros((4, 4, 12), bool)
    solid[:, :, :3] = True
    solid[1, 1, 1:3] = False
    values = []
    for tau in (1.0, 3.0):
        result = lbm.permeability(solid, 1.0, directions=(0,), tau=tau, tol=1e-10, keep_velocity=True)
        values.append(result.k[0, 0])
        assert abs(result.velocity[0][1, 1, 1, 0]) < 1e-9 * result.velocity[0][..., 0].max()
    assert values[1] == pytest.approx(values[0], rel=1e-8)


@pytest.fixture(scope="module")
def small_array():
    return sphere_array(12, 0.216)[0]


def test_tau_independence(small_array):
    values = [lbm.permeability(small_array, 1.0, directions=(0,), tau=tau, tol=1e-8).k[0, 0]
              for tau in (0.55, 0.8, 1.0, 2.0, 5.0)]
    # TRT with a fixed magic parameter: the steady state does not depend on tau; what is left is the
    # stop at tol 1e-8 (measured 1.2e-8 over these five)
    assert max(values) / min(values) - 1 < 1e-6


def test_interpolated_walls_tau_independent_and_float32():
    image, level = sphere_array(12, 0.216)[0], sphere_array_level(12, 0.216)
    values = [lbm.permeability(image, 1.0, directions=(0,), tau=tau, tol=1e-8, wall_level=level).k[0, 0]
              for tau in (0.55, 0.65, 1.0, 5.0)]
    # CLI keeps the steady state a function of Lambda only, as halfway walls (measured 1.3e-8 at tol 1e-8)
    assert max(values) / min(values) - 1 < 1e-6
    single = lbm.permeability(image, 1.0, directions=(0,), tol=1e-7, precision="float32", wall_level=level)
    assert single.k[0, 0] == pytest.approx(values[1], rel=2e-5)  # float32's rounding: measured 2.9e-6


def test_interpolated_walls_on_a_packing_converge_like_halfway_walls():
    grains = random_grains(290, 6.0, 48, seed=1)
    image = voxelize(grains, [0, 0, 0], [48] * 3, 1.0)
    level = wall_distance(grains, [0, 0, 0], [48] * 3, 1.0, image)
    halfway = lbm.permeability(image, 1.0, directions=(0,), tol=1e-6)
    walls = lbm.permeability(image, 1.0, directions=(0,), tol=1e-6, wall_level=level)
    assert walls.converged[0] and walls.steps[0] <= 2 * halfway.steps[0]
    # the staircase makes the pores rougher, hence less permeable, by a few per cent at 6 voxels
    assert 1.0 < walls.k[0, 0] / halfway.k[0, 0] < 1.15
    sealed = lbm.permeability(image, 1.0, directions=(0,), tol=1e-6, wall_level=level, setup="sealed")
    assert 0 < sealed.k[0, 0] < walls.k[0, 0]


def test_scene_tau_gives_the_tau_one_permeability_on_a_packing():
    """The scenes' tau = 0.65 (chosen for its speed in DEM cells) is stable with sub-voxel walls in a
    packing and gives the k of tau = 1: with Lambda fixed the steady state does not depend on tau, and
    each solve stops within tol = 1e-6 of it, so they agree to a few 1e-6 (1e-5 allowed)."""
    grains = random_grains(290, 6.0, 48, seed=1)
    image = voxelize(grains, [0, 0, 0], [48] * 3, 1.0)
    level = wall_distance(grains, [0, 0, 0], [48] * 3, 1.0, image)
    one, scene_tau = (lbm.permeability(image, 1.0, directions=(0,), tol=1e-6, tau=tau, wall_level=level)
                      for tau in (1.0, 0.65))
    assert one.converged[0] and scene_tau.converged[0]
    assert scene_tau.k[0, 0] == pytest.approx(one.k[0, 0], rel=1e-5)


def test_bad_wall_levels(small_array):
    level = sphere_array_level(12, 0.216)
    with pytest.raises(ValueError, match="wall_level: shape"):
        lbm.permeability(small_array, 1.0, wall_level=level[:-1])
    with pytest.raises(ValueError, match="not finite"):
        lbm.permeability(small_array, 1.0, wall_level=np.where(small_array, np.nan, level))
    with pytest.raises(ValueError, match="sign disagrees with solid at"):
        lbm.permeability(small_array, 1.0, wall_level=-level)
    with pytest.raises(ValueError, match="wall_levels: 1 level sets for 2 images"):
        lbm.permeability_cells([small_array] * 2, 1.0, wall_levels=[level])


@pytest.mark.parametrize("bad,fragment", [
    # a pore voxel at 0 put the wall on the fluid node itself (kappa = 1): k 30 % low, no error
    (lambda image, level: np.where(image, level, 0.0), "sign disagrees with solid at 1424 voxels, 1424 of them "
                                                        "pore voxels at 0"),
    (lambda image, level: np.where(np.arange(image.size).reshape(image.shape) == np.argmax(level), 0.0, level),
     "at 1 voxels, 1 of them pore voxels at 0"),
    # numpy dropped the imaginary part with only a ComplexWarning
    (lambda image, level: level + 1j, "wall_level: dtype complex128, must hold real numbers"),
    (lambda image, level: ~image, "wall_level: dtype bool"),
])
def test_a_wall_level_at_zero_in_the_pore_or_not_real_is_refused(bad, fragment):
    g = np.indices((12,) * 3).transpose(1, 2, 3, 0) + 0.5
    level = np.linalg.norm(g - 6, axis=-1) - 4.2
    image = level < 0
    with pytest.raises(ValueError, match=re.escape(fragment)) as error:
        lbm.permeability(image, 1e-4, tol=1e-4, wall_level=bad(image, level))
    assert "\n" not in str(error.value) and "Hint:" in str(error.value)


def test_float32_matches_float64(small_array):
    a = lbm.permeability(small_array, 1.0, directions=(0,), tol=1e-7, precision="float64")
    b = lbm.permeability(small_array, 1.0, directions=(0,), tol=1e-7, precision="float32")
    assert b.k[0, 0] == pytest.approx(a.k[0, 0], rel=2e-5)  # float32's rounding: measured 2.9e-6


def test_a_diagonal_staircase_slit_gives_the_exact_off_diagonal_entries():
    # walls along x = -y two voxels thick: no D3Q19 link jumps them, so no flux crosses them and
    # k (1, 1, 0) = 0, i.e. k_xy = -k_xx = -k_yy, while z is decoupled (k_xz = k_yz = 0). Measured
    # k_xx = -k_xy = 0.21875 to 3e-16 and off-z entries below 1e-18 at tol 1e-10; a sign error in
    # k_ij, which the symmetric images above leave at 0, flips k_xy
    i, j, _ = np.indices((12, 12, 2))
    solid = ((i + j) % 6) < 2
    result = lbm.permeability(solid, 1.0, tol=1e-10)
    k = result.k
    assert all(result.converged.values()) and all(result.percolating)
    assert k[0, 1] < 0 and k[1, 0] < 0
    assert k[0, 1] == pytest.approx(-k[0, 0], rel=1e-9) and k[1, 0] == pytest.approx(-k[1, 1], rel=1e-9)
    assert k[1, 1] == pytest.approx(k[0, 0], rel=1e-9)
    assert np.abs(k[[0, 1, 2, 2], [2, 2, 0, 1]]).max() < 1e-12 * k[2, 2]


def test_k_is_equivariant_under_a_periodic_shift_and_an_axis_swap():
    # a periodic shift relabels the nodes only; swapping x and y maps the lattice onto itself, so k is
    # permuted on both indices. An anisotropic image (k_xx 5 % above k_yy, k_xz 7x k_yz) so that a
    # wrap or index bug that keeps the diagonal shows. Measured differences 1.3e-16 of max |k|
    # (up to 5.5e-16 over four images: summation order), both stopped at the same steps
    image = voxelize(random_grains(20, 6.0, 20, seed=3), [0, 0, 0], [20] * 3, 1.0)
    base = lbm.permeability(image, 1.0, tol=1e-10)
    rolled = lbm.permeability(np.roll(image, (3, 5, 7), axis=(0, 1, 2)), 1.0, tol=1e-10)
    swapped = lbm.permeability(image.transpose(1, 0, 2), 1.0, tol=1e-10)
    scale = np.abs(base.k).max()
    swap = [1, 0, 2]
    assert all(base.percolating) and abs(base.k[0, 0] / base.k[1, 1] - 1) > 0.03
    assert np.abs(rolled.k - base.k).max() <= 2e-15 * scale
    assert np.abs(swapped.k - base.k[swap][:, swap]).max() <= 2e-15 * scale


def test_cubic_array_is_isotropic(small_array):
    result = lbm.permeability(small_array, 1.0, tol=1e-7)
    diag = np.diag(result.k)
    assert np.allclose(diag, diag[0], rtol=1e-6)
    assert np.abs(result.k - np.diag(diag)).max() < 1e-8 * diag[0]


def random_grains(n, d, side, seed):
    """Non-overlapping spheres of diameter ``d`` voxels by random sequential addition (periodic)."""
    rng = np.random.default_rng(seed)
    centres = []
    while len(centres) < n:
        c = rng.uniform(0, side, 3)
        if centres:
            delta = np.asarray(centres) - c
            delta -= np.rint(delta / side) * side
            if np.any(np.linalg.norm(delta, axis=1) < d):
                continue
        centres.append(c)
    return Particles.from_spheres(centres, np.full(n, d / 2), [0, 0, 0], [side] * 3, (True, True, True))


def test_random_packing_is_nearly_isotropic_and_symmetric():
    # 290 grains, 8 diameters per side, solid fraction 0.3 (below the RSA jamming limit). The
    # sample itself is anisotropic by a few per cent at this size (seeds 1, 2, 3 give off-diagonal
    # ratios 1.4, 1.7 and 3.1 %); the asymmetry is the solver's alone and is at round-off.
    image = voxelize(random_grains(290, 6.0, 48, seed=1), [0, 0, 0], [48] * 3, 1.0)
    result = lbm.permeability(image, 1.0, tol=1e-6)
    diag = np.diag(result.k)
    off = result.k - np.diag(diag)
    assert np.abs(off).max() / diag.min() <= 0.03
    assert result.asymmetry <= 0.01
    assert all(result.converged.values()) and all(result.percolating)
    assert np.allclose(result.k_sym, result.k_sym.T)


def test_closed_pores_give_zero_not_nan():
    # porosity about 0.05: isolated cavities in solid
    image = np.ones((12, 12, 12), bool)
    image[2:4, 2:4, 2:4] = False
    image[7:9, 6:9, 7:9] = False
    result = lbm.permeability(image, 1e-4)
    assert result.percolating == (False, False, False)
    assert np.all(result.k == 0) and result.asymmetry == 0.0
    assert result.isolated_porosity == pytest.approx(result.porosity)


def test_isolated_cluster_is_removed_but_channel_kept():
    image = np.ones((16, 8, 8), bool)
    image[:, 3:5, 3:5] = False  # a square duct along x
    image[5:7, 0:2, 0:2] = False  # a closed pocket
    result = lbm.permeability(image, 1.0, tol=1e-8)
    assert result.percolating == (True, False, False)
    assert result.isolated_porosity == pytest.approx(8 / image.size)
    assert result.k[0, 0] > 0 and np.all(result.k[1:, :] == 0) and np.all(result.k[:, 1:] == 0)


def test_one_voxel_throat():
    image = np.ones((10, 10, 10), bool)
    image[1:4, 1:9, 1:9] = False
    image[6:9, 1:9, 1:9] = False
    image[4:6, 5, 5] = False  # one-voxel throat between the two chambers
    image[9, 5, 5] = image[0, 5, 5] = False  # and through the periodic face
    result = lbm.permeability(image, 1.0, directions=(0,), tol=1e-7)
    assert result.percolating[0] and 0 < result.k[0, 0] < 0.1 and result.converged[0]


def test_high_porosity_small_cells_scale_as_a_dilute_array():
    k = {}
    for side in (8, 16):
        image = np.zeros((side,) * 3, bool)
        image[side // 2, side // 2, side // 2] = True  # porosity near 1: one solid voxel a period
        result = lbm.permeability(image, 1.0, directions=(0,), tol=1e-6, max_steps=400_000)
        assert np.isfinite(result.k).all() and result.converged[0]
        k[side] = result.k[0, 0]
    # a dilute simple-cubic array (Hasimoto 1959): k = L^3 (1 - 1.7601 c^(1/3)) / (6 pi a), so doubling the
    # period multiplies k by 8 for a point force, up to 9.3 for the voxel's volume radius (0.62); measured
    # 8.67, an effective radius of 0.40 voxels
    assert 8.0 < k[16] / k[8] < 9.3


def test_a_growing_mode_is_an_error_not_hidden_by_rescaling(monkeypatch, small_array):
    # the force is rescaled to keep the Mach number low; a step that amplifies (as an unstable
    # boundary rule would) must not be rescaled forever into k = inf
    def amplifying(h, *tables_parameters_and_range):
        start, stop = tables_parameters_and_range[-2:]
        h[start:stop] *= 1.05  # x 11 per 50-step window: never inf within one
        h[start:stop, _kernels.LANES] += 1e-3  # seed momentum along +x (q = 1, lane 0)

    for odd in (False, True):  # the halfway steps (_Flow's steps)
        monkeypatch.setitem(_kernels.STEPS, (False, odd), amplifying)
    with pytest.raises(FloatingPointError, match="unstable: the velocity kept growing"):
        lbm.permeability(small_array, 1.0, directions=(0,), max_steps=100_000)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_diverged_flow_is_an_error_not_a_result(monkeypatch, small_array, bad):
    # the check sums the velocity without storing it: a NaN anywhere must still stop the solve
    def diverging(h, *tables_parameters_and_range):
        h[7, 3 * _kernels.LANES] = bad  # population q = 3 of node 28

    for odd in (False, True):  # the halfway steps (_Flow's steps)
        monkeypatch.setitem(_kernels.STEPS, (False, odd), diverging)
    with pytest.raises(FloatingPointError, match="diverged after 50 steps"):
        lbm.permeability(small_array, 1.0, directions=(0,), window=50)


def test_not_converged_is_reported(caplog):
    image = sphere_array(12, 0.216)[0]
    with caplog.at_level("WARNING", logger="multiscale.lbm._solver"):
        result = lbm.permeability(image, 1.0, directions=(0,), tol=1e-12, max_steps=100)
        short = lbm.permeability(image, 1.0, directions=(0,), max_steps=20, window=50)  # one check only
    assert result.converged == {0: False} and result.steps[0] == 100 and np.isfinite(result.k).all()
    assert short.converged == {0: False} and short.steps[0] == 20 and np.isfinite(short.k).all()
    first, second = (r.getMessage() for r in caplog.records)
    assert "did not converge in 100 steps (estimated error" in first and "> tol 1e-12" in first
    assert "did not converge in 20 steps (too few steps for an error estimate" in second and "nan" not in second


def test_sealed_setup_gives_the_diagonal_below_the_periodic_value(small_array):
    periodic = lbm.permeability(small_array, 1.0, directions=(1,), tol=1e-7)
    sealed = lbm.permeability(small_array, 1.0, directions=(1,), tol=1e-7, setup="sealed", keep_velocity=True)
    assert 0 < sealed.k[1, 1] < periodic.k[1, 1]
    assert np.count_nonzero(sealed.k) == 1
    assert sealed.velocity[1].shape == small_array.shape + (3,)


def test_window_takes_a_whole_float_like_max_steps(small_array):
    # refused before ("window = 30.0: must be a whole number") while max_steps took 2e5
    whole = lbm.permeability(small_array, 1.0, directions=(0,), max_steps=60, window=30)
    floated = lbm.permeability(small_array, 1.0, directions=(0,), max_steps=60.0, window=30.0)
    assert np.array_equal(whole.k, floated.k) and whole.residuals == floated.residuals


@pytest.mark.parametrize("kwargs,fragment", [
    ({"tau": 0.5}, "tau = 0.5"),
    ({"precision": "float16"}, "precision = 'float16'"),
    ({"directions": (0, 3)}, "directions"),
    ({"tol": 0}, "tol = 0"),
    ({"setup": "open"}, "setup = 'open'"),
    ({"magic": -1}, "magic = -1"),
    ({"window": 0}, "window = 0"),  # stepped 0 steps per check forever before
    ({"window": 2.5}, "window = 2.5"),
    # each of these ran to max_steps and returned a k (converged False), or failed deep inside
    ({"tau": 1e6}, "tau = 1000000.0: must be > 0.5 (viscosity (tau - 1/2)/3 must be positive), within [0.51, 20]"),
    ({"tau": 0.5000001}, "tau = 0.5000001: must be > 0.5"),
    ({"tau": "1"}, "tau = '1': must be a real number, not str"),
    ({"magic": 1e6}, "magic = 1000000.0: must lie in [1/12, 1/4]"),
    ({"magic": 0.01}, "magic = 0.01: must lie in [1/12, 1/4]"),
    ({"max_steps": np.nan}, "max_steps = nan: must be a whole number of steps >= 1"),  # gave k = 0
    ({"max_steps": 2.5}, "max_steps = 2.5: must be a whole number"),
    ({"max_steps": 1}, "max_steps = 1: a check averages the last three time levels"),  # gave k = 0
    ({"window": 1}, "window = 1: a check averages the last three time levels"),
    ({"keep_velocity": "no"}, "keep_velocity = 'no': wrong type str; allowed: True or False"),  # read as True
    ({"max_steps": True}, "max_steps = True: must be a whole number"),
    ({"directions": (0.0,)}, "directions = (0.0,): must be a sequence of distinct axes from 0, 1, 2 (ints)"),
    ({"directions": (True,)}, "directions = (True,): must be a sequence"),  # IndexError before
    ({"directions": 0}, "directions = 0: must be a sequence"),  # TypeError before
    ({"directions": ()}, "directions = (): must be a sequence"),
    ({"tol": "x"}, "tol = 'x': must be a real number, not str"),
    ({"tol": np.array([1e-4, 1e-5])}, "tol: an array of shape (2,), must be one real number"),
])
def test_bad_arguments(kwargs, fragment, small_array):
    with pytest.raises(ValueError, match=re.escape(fragment)) as error:
        lbm.permeability(small_array, 1.0, **kwargs)
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("voxel_size,fragment", [
    (1e-300, "voxel_size = 1e-300: must lie in [1e-10, 10] m"),  # gave k = 0, converged
    (1e300, "voxel_size = 1e+300: must lie in [1e-10, 10] m"),  # OverflowError
    (True, "voxel_size = True: must be a real number, not bool"),  # taken as 1 m
    ("1e-4", "voxel_size = '1e-4': must be a real number, not str"),
    (np.array([1e-4]), "voxel_size: an array of shape (1,), must be one real number"),
    (np.nan, "voxel_size = nan: must be a finite length > 0 [m]"),
])
def test_voxel_size_is_a_physical_length(voxel_size, fragment):
    with pytest.raises(ValueError, match=re.escape(fragment)) as error:
        lbm.permeability(sphere_array(8, 0.216)[0], voxel_size)
    assert "\n" not in str(error.value) and "Hint:" in str(error.value)


def test_numpy_scalars_and_whole_float_step_counts_are_taken():
    # np.float32(1e-4) and np.array(1e-4) were refused as "must be a finite length > 0", max_steps = 10.0
    # raised "'float' object cannot be interpreted as an integer"
    image = sphere_array(8, 0.216)[0]
    options = {"directions": (0,), "tol": 1e-4}
    plain = lbm.permeability(image, 1e-4, **options).k
    assert np.array_equal(lbm.permeability(image, np.array(1e-4), **options).k, plain)
    assert np.array_equal(lbm.permeability(image, np.float64(1e-4), tau=np.float64(1.0), **options).k, plain)
    single = lbm.permeability(image, np.float32(1e-4), **options)
    assert single.voxel_size == float(np.float32(1e-4)) and single.k[0, 0] == pytest.approx(plain[0, 0], rel=1e-6)
    assert np.array_equal(lbm.permeability(image, 1e-4, max_steps=60.0, **options).k,
                          lbm.permeability(image, 1e-4, max_steps=60, **options).k)


@pytest.mark.parametrize("magic", [1 / 12, 1 / 4])
def test_the_ends_of_the_magic_range_converge(small_array, magic):
    reference = lbm.permeability(small_array, 1.0, directions=(0,), tol=1e-6).k[0, 0]
    result = lbm.permeability(small_array, 1.0, directions=(0,), tol=1e-6, magic=magic)
    # Lambda moves the halfway wall by its slip (16 Lambda - 3) / 24 (exact on the slit, above): on this
    # array k is 5.1 % below the Lambda = 3/16 value at 1/12 and 2.4 % above at 1/4 (measured)
    assert result.converged[0] and result.k[0, 0] == pytest.approx(reference, rel=0.1)
    assert (result.k[0, 0] > reference) == (magic > 3 / 16)


def test_bad_images():
    with pytest.raises(ValueError, match="no solid voxel"):
        lbm.permeability(np.zeros((8, 8, 8), bool), 1.0)
    with pytest.raises(ValueError, match="3-D"):
        lbm.permeability(np.zeros((8, 8), bool), 1.0)
    with pytest.raises(ValueError, match=r"voxel_size = -1.0: must be a finite length > 0 \[m\]"):
        lbm.permeability(np.ones((4, 4, 4), bool), -1.0)


def test_a_failing_cell_is_named_in_the_error():
    from mpi4py import MPI

    cells = [sphere_array(8, 0.216)[0], np.zeros((8, 8, 8), bool), sphere_array(8, 0.125)[0]]
    with pytest.raises(ValueError, match="^cell 1: ValueError: solid: the cell has no solid voxel"):
        lbm.permeability_cells(cells, 1e-4, comm=MPI.COMM_SELF, tol=1e-3)


def test_only_the_kept_cells_keep_their_fields():
    # the lbm stage's figures take their fields from the one solve of every cell: the kept cell's
    # result is the plain one plus its field
    from mpi4py import MPI

    cells = [sphere_array(8, 0.216)[0], sphere_array(8, 0.125)[0]]
    plain, kept = lbm.permeability_cells(cells, 1e-4, comm=MPI.COMM_SELF, tol=1e-5, keep=[1])
    assert plain.velocity is None and sorted(kept.velocity) == [0, 1, 2]
    assert np.array_equal(kept.k, lbm.permeability(cells[1], 1e-4, tol=1e-5).k)
    assert kept.velocity[0].reshape(-1, 3).mean(axis=0) == pytest.approx(kept.k[:, 0], rel=1e-12)
    for bad, fragment in (({"keep": [2]}, r"keep = \[2\]: indices must lie in \[0, 2\)"),
                          ({"keep": [0], "keep_velocity": True}, "pass one")):
        with pytest.raises(ValueError, match=fragment):
            lbm.permeability_cells(cells, 1e-4, comm=MPI.COMM_SELF, **bad)


@pytest.mark.parametrize("levels,interpolated", [(None, False), ([None, None], False), ("given", True)])
def test_cells_compile_the_step_their_walls_use(monkeypatch, levels, interpolated):
    # the lbm stage passes one None per cell for halfway walls: compiling the interpolated step
    # for those would leave the plain one they run to be compiled during the solves
    from mpi4py import MPI

    asked = []
    real = _kernels.compile_jobs
    monkeypatch.setattr(_kernels, "compile_jobs", lambda precision, interp: asked.append(interp) or
                        real(precision, interp))
    cells = [sphere_array(8, 0.216)[0]] * 2
    if levels == "given":
        levels = [sphere_array_level(8, 0.216)] * 2
    lbm.permeability_cells(cells, 1e-4, comm=MPI.COMM_SELF, wall_levels=levels, tol=1e-2)
    assert asked == [interpolated]


@pytest.mark.mpi
def test_cells_spread_over_ranks_match_serial():
    from mpi4py import MPI

    cells = [sphere_array(8, c)[0] for c in (0.125, 0.216, 0.343)]
    spread = lbm.permeability_cells(cells, 1e-4, comm=MPI.COMM_WORLD, tol=1e-7)
    serial = lbm.permeability_cells(cells, 1e-4, comm=MPI.COMM_SELF, tol=1e-7)
    same = all(np.allclose(a.k, b.k, rtol=1e-12, atol=0) for a, b in zip(spread, serial))
    assert_collective(same and len(spread) == 3, "spread and serial tensors differ")


@pytest.mark.parametrize("precision", ["float64", "float32"])
def test_kept_field_averages_to_the_column_the_check_summed(precision):
    # k comes from the check's velocity sums, the kept field from the per-node kernel: with
    # sub-voxel walls (both pull through the wall links) they must agree to round-off
    image = sphere_array(16, 0.216)[0]
    result = lbm.permeability(image, 1.0, directions=(1,), tol=1e-6, keep_velocity=True, precision=precision,
                              wall_level=sphere_array_level(16, 0.216))
    rel = 1e-12 if precision == "float64" else 1e-6
    assert result.velocity[1].reshape(-1, 3).mean(axis=0) == pytest.approx(result.k[:, 1], rel=rel, abs=rel * result.k[1, 1])


def test_velocity_field_for_paraview_and_streamline_figure(tmp_path, small_array):
    result = lbm.permeability(small_array, 2e-4, directions=(0,), tol=1e-6, keep_velocity=True)
    velocity = result.velocity[0]
    assert velocity.shape == small_array.shape + (3,) and np.all(velocity[small_array] == 0)
    # the superficial average of the field is the permeability column
    assert velocity[..., 0].mean() == pytest.approx(result.k[0, 0], rel=1e-9)
    lbm.write_vtk(tmp_path / "cell.vtk", small_array, velocity, 2e-4)
    data = (tmp_path / "cell.vtk").read_bytes()
    assert data.startswith(b"# vtk DataFile") and b"VECTORS velocity_per_gradient double" in data
    assert b"\nORIGIN 0.0001 0.0001 0.0001\n" in data  # the voxel centres of an image from 0
    # at a cell's corner in the specimen, its title line saying what it shows
    lbm.write_vtk(tmp_path / "placed.vtk", small_array, velocity, 2e-4, origin=(0.01, 0.02, 0.5), title="band cell 0")
    lines = (tmp_path / "placed.vtk").read_bytes().split(b"\n")
    assert lines[1].endswith(b"[m^2]; band cell 0") and lines[5] == b"ORIGIN 0.0101 0.0201 0.5001"
    assert (tmp_path / "placed.vtk").read_bytes().split(b"POINT_DATA")[1] == data.split(b"POINT_DATA")[1]
    assert len(data) > small_array.size * (1 + 24)
    lbm.plot_streamlines(tmp_path / "streamlines.png", small_array, velocity, axis=0)
    assert (tmp_path / "streamlines.png").stat().st_size > 10_000
    lbm.plot_streamlines(tmp_path / "shared.png", small_array, velocity, axis=0, vmax=1e-3)  # one scale for a pair
    assert (tmp_path / "shared.png").stat().st_size > 10_000


def test_streamline_axes_in_a_length_unit(tmp_path, small_array, monkeypatch):
    from matplotlib.figure import Figure

    velocity = lbm.permeability(small_array, 1.0, directions=(0,), tol=1e-4, keep_velocity=True).velocity[0]
    saved = []
    monkeypatch.setattr(Figure, "savefig", lambda fig, path, **kw: saved.append(fig))
    lbm.plot_streamlines(tmp_path / "cell.png", small_array, velocity, axis=0, length=(1 / 4, "d50"))
    lbm.plot_streamlines(tmp_path / "cell.png", small_array, velocity, axis=0)
    scaled, plain = (fig.axes[0] for fig in saved)  # the slice normal to x: y and z
    n = small_array.shape[1]
    assert scaled.get_xlabel() == "y [d50]" and scaled.get_xlim() == pytest.approx((0, n / 4))
    assert plain.get_xlabel() == "y [voxels]" and plain.get_xlim() == pytest.approx((0, n))


@pytest.mark.parametrize("call,fragment", [
    # write_vtk wrote the bad voxel size and NaN velocities, and a 0.5 solid as 0
    (lambda w, p, s, v: w(s, v, -1.0), "voxel_size = -1.0: must be a finite length > 0 [m]"),
    (lambda w, p, s, v: w(s, v, np.nan), "voxel_size = nan: must be a finite length > 0"),
    (lambda w, p, s, v: w(s, np.where(s[..., None], np.nan, v), 1e-5), "velocity: 48 values are not finite"),
    (lambda w, p, s, v: w(s * 0.5, v, 1e-5), "solid: must be binary (True or 1 = solid"),
    (lambda w, p, s, v: w(s, v, 1e-5, (1.0, 2.0)), "origin = (1.0, 2.0): allowed 3 finite numbers"),
    (lambda w, p, s, v: w(s, v, 1e-5, (0, 0, np.inf)), "origin = (0, 0, inf): allowed 3 finite numbers"),
    (lambda w, p, s, v: w(s, v, 1e-5, (0, 0, 0), "two\nlines"), "title = 'two\\nlines': allowed a string of one line"),
    (lambda w, p, s, v: w(s, v, 1e-5, (0, 0, 0), "x" * 250), "at most 200 bytes in UTF-8"),
    (lambda w, p, s, v: w(s, v, 1e-5, (0, 0, 0), "é" * 150), "at most 200 bytes in UTF-8"),  # 300 bytes
    (lambda w, p, s, v: w(s, v, 1e-5, (0, 0, 0), None), "title = None: allowed a string of one line"),
    # plot_streamlines checked nothing: IndexError, or "string index out of range" for axis 5
    (lambda w, p, s, v: p(s, v[..., :2], 0), "velocity: shape (4, 4, 4, 2), expected (4, 4, 4, 3)"),
    (lambda w, p, s, v: p(s, v[:2], 0), "velocity: shape (2, 4, 4, 3), expected (4, 4, 4, 3)"),
    (lambda w, p, s, v: p(s, v, 5), "axis = 5: must be 0, 1 or 2"),
    (lambda w, p, s, v: p(s, v, 0.0), "axis = 0.0: must be 0, 1 or 2"),
    (lambda w, p, s, v: p(s[0], v[0], 0), "solid: must be a 3-D image, got shape (4, 4)"),
    (lambda w, p, s, v: p(s, v, 0, "", vmax=0.0), "vmax = 0.0: allowed: a finite speed > 0 [m^2]"),
    (lambda w, p, s, v: p(s, v, 0, "", vmax=np.nan), "vmax = nan: allowed: a finite speed > 0 [m^2]"),
    (lambda w, p, s, v: p(s, v, 0, "", length=(0.0, "d50")), "length[0] = 0.0: allowed: a finite length > 0"),
    (lambda w, p, s, v: p(s, v, 0, "", length=1.0), "length = 1.0: must be (one voxel's edge in the unit, the unit"),
    (lambda w, p, s, v: p(s, v, 0, "", length=(0.1, " ")), "length = (0.1, ' '): must be (one voxel's edge"),
])
def test_outputs_refuse_bad_fields(tmp_path, call, fragment):
    solid = np.zeros((4, 4, 4), bool)
    solid[0] = True
    def write(*args):
        return lbm.write_vtk(tmp_path / "cell.vtk", *args)
    def plot(*args, **kwargs):
        return lbm.plot_streamlines(tmp_path / "cell.png", *args, **kwargs)
    with pytest.raises(ValueError, match=re.escape(fragment)) as error:
        call(write, plot, solid, np.ones(solid.shape + (3,)))
    assert "\n" not in str(error.value) and "Hint:" in str(error.value)
    assert not list(tmp_path.iterdir())


def test_reference_geometry_examples():
    import doctest

    from multiscale.validation import _lbm_cases

    assert doctest.testmod(_lbm_cases).failed == 0


CACHE_PROBE = """
import json
from multiscale import lbm
from multiscale.lbm import _kernels
from multiscale.validation import sphere_array, sphere_array_level
image = sphere_array(8, 0.216)[0]
lbm.permeability(image, 1.0, directions=(0,), max_steps=100)
lbm.permeability(image, 1.0, directions=(0,), max_steps=100, precision="float32",
                 wall_level=sphere_array_level(8, 0.216))
stats = {name: [sum(getattr(_kernels, name).stats.cache_hits.values()),
                sum(getattr(_kernels, name).stats.cache_misses.values())]
         for name in ("trt_even", "trt_odd", "trt_even_interpolated", "trt_odd_interpolated", "velocity_moments")}
print(json.dumps({"stats": stats, "file": _kernels.trt_odd.py_func.__code__.co_filename}))
"""


def test_generated_kernels_are_cached_on_disk_for_the_next_process():
    # each process used to compile the exec-generated TRT kernels again (10-30 s); now a process
    # after the first loads every variant (float64 halfway, float32 interpolated) from the disk
    # cache (the user's: the first run here may be the one that fills it)
    import json
    import subprocess
    import sys
    from pathlib import Path

    import multiscale

    runs = [json.loads(subprocess.run([sys.executable, "-c", CACHE_PROBE], capture_output=True, text=True,
                                      check=True).stdout.splitlines()[-1]) for _ in range(2)]
    assert not runs[1]["file"].startswith(str(Path(multiscale.__file__).parent))  # not in the package
    assert all(hits > 0 and misses == 0 for hits, misses in runs[1]["stats"].values()), runs[1]


def test_prefetches_ask_for_lines_and_change_no_value():
    # the odd step asks for the line of each leading link's slot ahead (prefetch_at, every type)
    # and in float64 of every other link's too (prefetch_at_float64);
    # the two-array reference step asked for every line of a 152-byte row in float64 only
    # (prefetch_row: it slowed the demo's float32 cells). A prefetch must change no value
    import numba

    from multiscale.lbm._intrinsics import prefetch_at, prefetch_at_float64, prefetch_row

    @numba.njit
    def ask_row(h, i):
        prefetch_row(h, i)
        return h[i, 0]

    @numba.njit
    def ask_at(a, i):
        prefetch_at(a, i)
        prefetch_at_float64(a, i + 1)
        return a[i]

    for dtype in (np.float64, np.float32):
        assert ask_row(np.arange(38, dtype=dtype).reshape(2, 19), 1) == 19
        assert ask_at(np.arange(38, dtype=dtype), np.uint32(20)) == 20
    calls = {sig[0].dtype.name: ask_row.inspect_llvm(sig).count("call void @llvm.prefetch") for sig in ask_row.signatures}
    assert calls == {"float64": 4, "float32": 0}
    calls = {sig[0].dtype.name: ask_at.inspect_llvm(sig).count("call void @llvm.prefetch") for sig in ask_at.signatures}
    assert calls == {"float64": 2, "float32": 1}
    for interpolated in (False, True):
        odd = _kernels._inplace_source(True, interpolated)
        assert odd.count("prefetch_at(flat, (slot[") == len(_kernels.LEADING) == 5
        assert odd.count("prefetch_at_float64(flat, (slot[") == len(_kernels.TRAILING) == 13
        assert "prefetch_at" not in _kernels._inplace_source(True, interpolated, prefetch=False)
        assert "prefetch_at" not in _kernels._inplace_source(False, interpolated)  # contiguous rows


@pytest.mark.parametrize("precision,walls", [("float64", "interpolated"), ("float32", "halfway")])
def test_compile_jobs_compile_what_a_solve_runs(precision, walls):
    # permeability_cells lets each rank compile some kernels and load the others' from the disk
    # cache: a job that compiled another signature than a solve calls would help no rank
    dispatchers = [getattr(_kernels, name) for name in ("trt_even", "trt_odd", "trt_even_interpolated",
                                                        "trt_odd_interpolated", "velocity_moments", "wrap_labels",
                                                        "node_index", "source_table", "boundary_links",
                                                        "slot_table")]
    image = sphere_array(8, 0.216)[0]
    level = sphere_array_level(8, 0.216) if walls == "interpolated" else None
    lbm.permeability(image, 1.0, directions=(0,), max_steps=10, precision=precision, wall_level=level)
    used = [set(d.signatures) for d in dispatchers]
    jobs = _kernels.compile_jobs(precision, walls == "interpolated")
    for job in jobs:
        job()
    assert [set(d.signatures) for d in dispatchers] == used
    assert len(jobs) == 8


def test_kernel_cache_folder_falls_back_and_refuses_shared_folders(tmp_path, monkeypatch):
    from multiscale.lbm import _cache

    blocker = tmp_path / "a_file"
    blocker.write_text("")
    monkeypatch.setenv("MULTISCALE_CACHE_DIR", str(blocker / "sub"))  # cannot be created
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert _cache.cache_root() == tmp_path / "xdg" / "multiscale" / "kernels"
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)  # anyone could plant code there
    monkeypatch.setenv("MULTISCALE_CACHE_DIR", str(shared))
    assert _cache.cache_root() == tmp_path / "xdg" / "multiscale" / "kernels"
    namespace = _cache.load_generated("probe", "def f():\n    return 42\n")
    assert namespace["f"]() == 42 and namespace["f"].__code__.co_filename.startswith(str(tmp_path / "xdg"))
    stamp = next((tmp_path / "xdg" / "multiscale" / "kernels").glob("probe_*.py")).stat().st_mtime_ns
    _cache.load_generated("probe", "def f():\n    return 42\n")  # unchanged text: not rewritten
    assert next((tmp_path / "xdg" / "multiscale" / "kernels").glob("probe_*.py")).stat().st_mtime_ns == stamp


def _pull_reference(interpolated: bool):
    """The two-array pull step the in-place steps replaced, from the library's generator."""
    return _kernels.compile_source(_kernels._pull_source(interpolated),
                                   "trt_interpolated_pull" if interpolated else "trt_pull")


@pytest.mark.parametrize("interpolated", [False, True])
def test_inplace_steps_match_the_two_array_pull_step(interpolated):
    # the in-place (AA) steps rewrite one array in a swapped layout every other step, and put the
    # CLI rule into the bounce-back slots; after 2, 3 and 8 steps they must hold what the textbook
    # two-array pull step (collide(stream(h))) computes, to round-off (fastmath orders each kernel's
    # float operations its own way), from the same random populations, in both layouts
    from multiscale.lbm._solver import _Flow, _Lattice

    image, level = sphere_array(12, 0.216)[0], sphere_array_level(12, 0.216)
    lattice = _Lattice.build(~image, level if interpolated else None)
    assert lattice.interpolated == interpolated
    h0 = np.random.default_rng(3).standard_normal((lattice.nodes, 19)) * 1e-3
    src, nodes, q = lattice.src, np.arange(lattice.nodes)[:, None], np.arange(19)[None, :]
    fluid = src >= 0
    cli_nodes, cli_q, opposite = lattice.link_nodes, lattice.link, _kernels.OPPOSITE

    def layout(h, swapped):  # the pull step's post-collision h as the in-place array holds it
        if swapped:
            out = h[:, opposite]
        else:
            out = np.where(fluid, h[np.where(fluid, src, nodes), q], h[nodes, opposite[q]])
        # the CLI rule at the interpolated links' bounce-back slots
        out[cli_nodes, cli_q] += lattice.kappa * (h[lattice.far, opposite[cli_q]] - h[cli_nodes, cli_q])
        return out

    walls = (src, *pull_tables(lattice)) if interpolated else (src,)
    pull = _pull_reference(interpolated)
    flow = _Flow(lattice, 0, 0.8, 3 / 16, np.float64)
    flow.force = np.array([1e-4, -2e-5, 3e-5])
    flow.h[:] = _kernels.to_blocks(layout(h0, False))
    a, b = h0.copy(), np.empty_like(h0)
    done = 0
    for steps in (2, 3, 8):
        flow.advance(steps - done)
        for _ in range(steps - done):
            pull(a, b, *walls, flow.omega_plus, flow.omega_minus, flow.force)
            a, b = b, a
        done = steps
        expected = layout(a, flow.swapped)
        assert flow.swapped == (steps % 2 == 1)
        assert np.abs(flow.populations() - expected).max() <= 1e-13 * np.abs(expected).max()


def pull_tables(lattice):
    """kappa and far of every wall link in the streaming table's numbering (0 and the node itself at halfway ones)."""
    nodes, q = np.nonzero(lattice.src < 0)
    cli = np.searchsorted(nodes * 19 + q, lattice.link_nodes * 19 + lattice.link)
    kappa, far = np.zeros(len(nodes)), nodes.astype(np.int32)
    kappa[cli], far[cli] = lattice.kappa, lattice.far
    return kappa, far


def test_results_do_not_depend_on_the_thread_count():
    # the steps split the nodes over threads (each node owns the slots it rewrites) and the check
    # sums fixed chunks: one thread and two must give the same bits
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs two numba threads")
    image, level = sphere_array(24, 0.216)[0], sphere_array_level(24, 0.216)
    results = []
    saved = numba.get_num_threads()  # restored as it was, not raised to the pool's size
    for threads in (1, 2):
        numba.set_num_threads(threads)
        try:
            results.append(lbm.permeability(image, 1.0, directions=(0, 1), tol=1e-4, wall_level=level,
                                            keep_velocity=True))
        finally:
            numba.set_num_threads(saved)
    assert (~image).sum() >= 2 * 4096  # two threads do run
    assert np.array_equal(results[0].k, results[1].k) and results[0].steps == results[1].steps
    assert np.array_equal(results[0].velocity[0], results[1].velocity[0])


def test_blocked_layout_round_trip_and_slots():
    # population q of node n sits at flat_slots(n, q) of the blocked array; the padding of the last
    # block is zero; a wall link's slot is the node's own, a fluid link's the sender's at qbar
    h = np.random.default_rng(5).standard_normal((10, 19))
    blocks = _kernels.to_blocks(h)
    assert blocks.shape == (3, 19 * _kernels.LANES)
    assert np.array_equal(_kernels.from_blocks(blocks, 10), h)
    nodes, q = np.meshgrid(np.arange(10), np.arange(19), indexing="ij")
    assert np.array_equal(blocks.reshape(-1)[_kernels.flat_slots(nodes, q)], h)
    assert np.count_nonzero(blocks) == h.size  # two padding nodes, all zero
    code = np.full((10, 19), -1, dtype=np.int32)
    code[3, 5] = 7  # node 7 sends along q = 5 to node 3
    words = _kernels.slot_table(code, _kernels.OPPOSITE)
    assert words.shape == (12, 10) and words.dtype == np.uint64
    # word k holds the slots of q = 2k + 1 (low half) and of its opposite 2k + 2 (high), word 9 q = 0's
    low, high = words & np.uint64(0xFFFFFFFF), words >> np.uint64(32)
    slot = np.column_stack([low[:, 9]] + [half[:, k] for k in range(9) for half in (low, high)])
    assert not high[:, 9].any()
    own = _kernels.flat_slots(*np.meshgrid(np.arange(12), np.arange(19), indexing="ij"))
    expected = own.copy()
    expected[3, 5] = _kernels.flat_slots(7, _kernels.OPPOSITE[5])
    assert np.array_equal(slot, expected)


def test_a_cell_beyond_the_slot_table_is_refused(monkeypatch, small_array):
    from multiscale.lbm import _solver

    monkeypatch.setattr(_solver, "MAX_NODES", 10)
    with pytest.raises(ValueError, match="more than the 10 the 32-bit slot table addresses"):
        lbm.permeability(small_array, 1.0, directions=(0,))


def test_boulder_voxels_scale_k():
    # a scene of 10 m boulders at 4 voxels per d50 takes 2.5 m voxels (refused above 1 m before, after the DEM)
    image = sphere_array(8, 0.216)[0]
    unit = lbm.permeability(image, 1.0, directions=(0,), tol=1e-4)
    boulder = lbm.permeability(image, 2.5, directions=(0,), tol=1e-4)
    assert boulder.k[0, 0] == pytest.approx(6.25 * unit.k[0, 0], rel=1e-12)


def test_streamline_figures_show_each_regions_cell_of_median_porosity():
    from multiscale.lbm.stage import _shown_cells

    cells = [{"porosity": p} for p in (0.40, 0.30, 0.35, 0.45, 0.33, 0.50)]
    regions = ["band", "host", "band", "band", "host", "host"]
    # band 0.35 < 0.40 < 0.45: the middle one; host 0.30, 0.33, 0.50: 0.33; of an even count the lower middle
    assert _shown_cells(cells, regions) == [("band", 0), ("host", 4)]
    assert _shown_cells(cells[:2], ["band", "host"]) == [("band", 0), ("host", 1)]
    assert _shown_cells(cells[:4], ["band"] * 4) == [("band", 2)]
    assert _shown_cells(cells[:3], ["image"] * 3) == [("cell0", 0), ("cell1", 1)]


@pytest.mark.parametrize("tau", [0.51, 20.0])
def test_the_stop_meets_tol_at_both_ends_of_tau(tau):
    """Near tau = 1/2 the changes shrink by r -> 1 per window; the geometric tail was capped at 20
    changes, and the sphere array stopped at 2.8 tol. At tau = 20 the change dropped for one window
    while the flow was 1.6 tol off; where the kinetic modes outlive a window two estimates in a row
    must now be below tol (both found by an extreme-parameter sweep)."""
    from multiscale.validation._lbm_cases import sphere_array

    image, _ = sphere_array(8, 0.216)
    exact = lbm.permeability(image, 1.0, directions=(0,), tau=tau, tol=1e-13, max_steps=2_000_000)
    assert exact.converged[0]
    for tol in (1e-4, 1e-6):
        result = lbm.permeability(image, 1.0, directions=(0,), tau=tau, tol=tol)
        assert result.converged[0] and abs(result.k[0, 0] / exact.k[0, 0] - 1) < tol


def test_a_sealed_direction_without_a_path_is_zero_without_steps():
    """A sealed cell ran a direction with no through-path to max_steps (200,000) and warned of too
    few steps; now, as a periodic cell does, k = 0 at once."""
    channel = np.ones((6, 5, 5), bool)
    channel[:, 2, 2] = False  # one duct along x
    sealed = lbm.permeability(channel, 1.0, setup="sealed", keep_velocity=True)
    periodic = lbm.permeability(channel, 1.0)
    assert sealed.steps == {0: 52, 1: 0, 2: 0} == periodic.steps and all(sealed.converged.values())  # two windows of 26
    assert np.allclose(np.diag(sealed.k), np.diag(periodic.k), rtol=1e-12, atol=0) and sealed.k[1, 1] == sealed.k[2, 2] == 0
    assert not sealed.velocity[1].any() and sealed.velocity[1].shape == channel.shape + (3,)


def test_a_wall_level_near_the_float_limit_gives_the_walls_of_a_unit_one():
    """here / (here - there) overflowed for levels of 1e308: the walls sat on the fluid nodes (k 0.219
    for the slit's 0.594); a level is now scaled by a power of two first, every ratio exact."""
    from multiscale.validation._lbm_cases import poiseuille_slit

    slit = poiseuille_slit(3, 2)
    unit = lbm.permeability(slit, 1.0, directions=(0,), wall_level=np.where(slit, -1.0, 1.0))
    huge = lbm.permeability(slit, 1.0, directions=(0,), wall_level=np.where(slit, -1e308, 1e308))
    assert huge.k[0, 0] == unit.k[0, 0]
    mixed = np.where(slit, -1e308, 1e308)
    mixed[0, 0, 1] = 1e-300  # a pore value that the scaling would flush to 0
    with pytest.raises(ValueError, match=r"wall_level: holds magnitudes up to 1e\+308 beside pore values too small"):
        lbm.permeability(slit, 1.0, directions=(0,), wall_level=mixed)


def test_a_float32_tol_below_its_rounding_is_warned_of_and_a_scene_refuses_it():
    from multiscale import scene
    from multiscale.validation._lbm_cases import poiseuille_slit

    assert scene.FLOAT32_TOL == lbm.FLOAT32_TOL
    data = scene.load("tiny").content()
    data["analysis"].update(lbm_precision="float32", lbm_tol=1e-8)
    with pytest.raises(scene.SceneError, match=r"analysis.lbm_tol = 1e-08 with lbm_precision = 'float32'.*"
                                               r"Hint: lbm_precision = \"float64\""):
        scene.from_dict(data)

    with pytest.warns(UserWarning, match=r"tol = 1e-08 with precision 'float32': float32 rounding moves k"):
        lbm.permeability(poiseuille_slit(4), 1.0, directions=(0,), tol=1e-8, precision="float32", max_steps=100)


def _tiny_band_cell():
    """A 2-d50 cell of the shipped sheared packing (tiny's, 12 %) at 8 voxels per d50, its wall level."""
    from pathlib import Path

    from multiscale.dem import read_particles

    grains = read_particles(Path(__file__).resolve().parent.parent / "scenes" / "data" / "sheared_12_particles.dump.gz")
    d50 = 0.01
    lo = np.array([grains.box_lo[0], grains.box_lo[1], 0.069 - d50])
    hi, voxel = lo + 2 * d50, d50 / 8
    image = voxelize(grains, lo, hi, voxel)
    return image, wall_distance(grains, lo, hi, voxel, image), voxel


def test_the_check_does_not_depend_on_the_windows_parity():
    """A DEM cell's period-2 nodes (slots under a voxel wide) relax their swap mode with the flow; the
    velocity averaged over two time levels then flipped sign step by step, so that checked every 25
    steps the estimate saw an oscillation and every 26 steps it stopped early. On this cell at tol
    1e-6 the two-level check took 4,525-32,400 steps a load case at 25 and stopped 4.2e-6 off at 26
    (208-598 steps); its tol-1e-10 solve did not converge in 20,000. The check's three levels (weights
    1/4, 1/2, 1/4) meet tol 1e-6 in 200-208 steps at either parity, within 8e-8 of that solve."""
    image, level, voxel = _tiny_band_cell()
    exact = lbm.permeability(image, voxel, wall_level=level, tau=0.65, tol=1e-10, max_steps=20_000)
    assert exact.all_converged, exact.steps
    for window in (25, 26):
        result = lbm.permeability(image, voxel, wall_level=level, tau=0.65, tol=1e-6, window=window, max_steps=5_000)
        assert result.all_converged and max(result.steps.values()) < 1_000, (window, result.steps)
        assert np.linalg.norm(result.k - exact.k) < 1e-6 * np.linalg.norm(exact.k), window


def test_the_unconverged_warning_says_why_when_the_estimate_met_tol_once(caplog):
    """Where the check asks for two estimates in a row below tol (tau near 1/2), a case stopped by
    max_steps right after the first says so, not "estimated error ... > tol"."""
    from multiscale.lbm._solver import _Tensor, _Case, _Cell

    solid = np.zeros((4, 4, 4), bool)
    solid[0] = True
    tensor = _Tensor(_Cell(solid, None, "periodic"), 1.0, 1.0, False)
    case = _Case(mean_u=np.ones(3), steps=40, converged=False, residuals=[3e-5, 2e-6], u_max=0.01, seconds=0.0,
                 velocity=None)
    with caplog.at_level("WARNING", logger="multiscale.lbm"):
        tensor.add(0, case, 48, 1e-5)
    assert "estimated error 2e-06 below tol 1e-05 once, where this tau needs two checks in a row" in caplog.text
