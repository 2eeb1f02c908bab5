"""Stability at the extremes: every case ends in a correct answer or a clear error, never NaN,
a hang or a crash deep in a library. (More extremes live beside their modules: LBM closed pores,
one-voxel throats and near-1 porosity in test_lbm; FEM contrast 1e-8..1e8 and zero cells in
test_upscale; timestep_fraction above 0.2 in test_scene.)"""

import numpy as np
import pytest

from multiscale import lbm, scene
from multiscale.dem.liggghts import DemError
from multiscale.dem.stage import run_dem
from multiscale.scene import SceneError
from multiscale.validation import sphere_array

from test_dem import SMALL


@pytest.fixture(scope="module")
def array():
    return sphere_array(12, 0.216)[0]


def test_tau_at_and_below_one_half_is_refused(array):
    for tau in (0.5, 0.3):
        with pytest.raises(ValueError, match=rf"tau = {tau}: must be > 0.5"):
            lbm.permeability(array, 1.0, tau=tau)


@pytest.mark.parametrize("tau", [0.51, 20.0])
def test_tau_near_one_half_and_large_give_the_same_k(array, tau):
    reference = lbm.permeability(array, 1.0, directions=(0,), tol=1e-8).k[0, 0]
    result = lbm.permeability(array, 1.0, directions=(0,), tau=tau, tol=1e-8, max_steps=400_000)
    # TRT with fixed magic parameter: k does not depend on tau; the stops at tol 1e-8 leave 3e-9 (tau
    # 0.51) and 1.3e-8 (20) measured
    assert result.converged[0] and result.k[0, 0] == pytest.approx(reference, rel=1e-6)


@pytest.mark.parametrize("porosity", [0.02, 0.05, 0.5, 0.95, 0.99])
def test_random_images_from_nearly_solid_to_nearly_empty(porosity):
    rng = np.random.default_rng(4)
    solid = rng.random((16, 16, 16)) >= porosity
    if solid.all() or not solid.any():
        pytest.skip("degenerate draw")
    result = lbm.permeability(solid, 1e-5, tol=1e-4, max_steps=20_000)  # not converged is reported, not hung
    assert np.isfinite(result.k).all() and np.all(np.diag(result.k) >= 0)
    if porosity <= 0.05:  # far below the site-percolation threshold of 3-D lattices (0.31)
        assert not any(result.percolating) and np.all(result.k == 0)
    if porosity >= 0.95:
        assert all(result.percolating) and np.all(np.diag(result.k) > 0) and result.mach_max <= 0.05 / 3**-0.5 + 1e-9


@pytest.mark.parametrize("grains", [0, 1])
def test_zero_or_one_grain_is_refused(tmp_path, grains):
    (tmp_path / "s.toml").write_text(SMALL.format(porosity=0.36).replace("grains = 400", f"grains = {grains}"))
    with pytest.raises(SceneError, match=rf"specimen.grains = {grains}: must be a value >= 2"):
        scene.load(tmp_path / "s.toml")


def test_stress_so_low_that_contacts_vanish_is_refused_before_running(tmp_path):
    (tmp_path / "s.toml").write_text(SMALL.format(porosity=0.36).replace("normal_stress = 1e5", "normal_stress = 1.0"))
    with pytest.raises(SceneError, match=r"loading.normal_stress = 1.0: only 2e-09 of material.youngs_modulus"):
        scene.load(tmp_path / "s.toml")


def test_stress_so_high_that_grains_overlap_far_is_refused_before_running(tmp_path):
    # 5 MPa on grains of 5e8 Pa: tiny packed, then its shear lost grains ("Lost atoms") after the packing
    (tmp_path / "s.toml").write_text(SMALL.format(porosity=0.36).replace("normal_stress = 1e5", "normal_stress = 5e6"))
    with pytest.raises(SceneError, match=r"loading.normal_stress = 5000000.0: 0.01 of material.youngs_modulus = "
                                         r"500000000.0 \(allowed <= 0.003\).*at most 1.5e\+06 Pa here"):
        scene.load(tmp_path / "s.toml")


def test_stress_the_servo_cannot_reach_is_an_error_not_a_result(tmp_path, monkeypatch):
    """100 Pa on grains of 5e8 Pa (overlaps of 1e-5 d50): the isotropic pressure servo of in.pack does
    not settle within its chunk budget, and says so before any shear (150 grains: the fast compaction
    at that stress alone takes some 230,000 steps). The budget is held at 400 chunks here (the plan
    gives this scene 18,239, about 3.6 million steps)."""
    from multiscale.dem import liggghts

    monkeypatch.setattr(liggghts, "PACK_CHUNKS_MARGIN", 0.0)
    text = SMALL.format(porosity=0.36).replace("normal_stress = 1e5", "normal_stress = 100.0")
    (tmp_path / "s.toml").write_text(text.replace("grains = 400", "grains = 150"))
    with pytest.raises(DemError, match=r"loading.normal_stress = 100: in.pack's isotropic servo did not settle at it"):
        run_dem(scene.load(tmp_path / "s.toml"), tmp_path / "out", ranks=1)


@pytest.mark.parametrize("friction", [0.0, 1.0])
def test_friction_zero_and_one(tmp_path, friction):
    (tmp_path / "s.toml").write_text(SMALL.format(porosity=0.36).replace("friction = 0.5", f"friction = {friction}"))
    summary = run_dem(scene.load(tmp_path / "s.toml"), tmp_path / "out", ranks=1)
    ratio = summary["peak_stress_ratio"]
    # frictionless spheres still resist shear through geometry (about 0.1); rough ones more, by 1 % strain
    assert np.isfinite(ratio) and (0.03 < ratio < 0.2 if friction == 0 else 0.12 < ratio < 0.8)
    assert summary["normal_stress_max_rel_dev"] < 0.25
    contrast = summary["rotation_band_over_host"]  # None where a side has no rotating grain, never NaN
    assert contrast is None or np.isfinite(contrast)


def test_the_shear_servo_holds_the_normal_stress_at_ten_times_the_scenes_rate(tmp_path):
    """I = 1e-2 (the scenes shear at 1e-3 or 2e-3) over 6 % shear of 400 grains: the servo's integral
    over 2 platen response times keeps the platen stress within 3 % of sigma_n, no oscillation (0.82 %
    measured; 9.3 % with the integral over 20 response times, the setting before 027b26b)."""
    text = SMALL.format(porosity=0.36).replace("inertial_number = 1e-3", "inertial_number = 1e-2")
    text = text.replace("shear_strain = 0.01", "shear_strain = 0.06").replace("[0.0, 0.01]", "[0.0, 0.06]")
    (tmp_path / "s.toml").write_text(text)
    summary = run_dem(scene.load(tmp_path / "s.toml"), tmp_path / "out", ranks=1)
    assert summary["normal_stress_max_rel_dev"] <= 0.03
    assert 0.3 < summary["peak_stress_ratio"] < 0.9  # sheared, not a repeat of the start
