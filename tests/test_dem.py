"""DEM stage: deck parameters, dump readers, rotation accumulation, LIGGGHTS runs and their physics."""

import json
import math

import numpy as np
import pytest

from multiscale import scene
from multiscale.dem import liggghts
from multiscale.dem.io import read_contacts, read_particles
from multiscale.dem.stage import _rotations, load_snapshot, run_dem
from multiscale.scene import SceneError

from conftest import ROOT


def test_rayleigh_timestep_formula():
    # quartz-like grain, r = 5 mm: pi r sqrt(rho/G) / (0.1631 nu + 0.8766)
    g = 7e10 / 2.5
    expected = math.pi * 0.005 * math.sqrt(2650 / g) / (0.1631 * 0.25 + 0.8766)
    assert liggghts.rayleigh_timestep(0.005, 2650, 7e10, 0.25) == pytest.approx(expected, rel=1e-12)


def test_plan_follows_the_scene():
    s = scene.load(ROOT / "scenes" / "tiny.toml")
    p = liggghts.plan(s)
    assert p.timestep == pytest.approx(s.loading.timestep_fraction * p.critical_timestep)
    assert p.timestep <= 0.2 * p.critical_timestep
    assert p.inertial_number == pytest.approx(s.loading.inertial_number) and p.inertial_number <= 1e-3
    assert sum(p.counts) == s.specimen.grains and len(p.radii) >= 5
    assert all(n % liggghts.SEGMENT_STEPS == 0 for n in p.shear_steps)
    strains = np.cumsum(p.shear_steps) * p.timestep * p.shear_rate
    assert np.allclose(strains, s.loading.snapshot_strains, atol=liggghts.SEGMENT_STEPS * p.timestep * p.shear_rate)
    assert all(n > 10000 and all(n % d for d in range(2, 100)) for n in p.seeds)  # primes above 10,000


def test_rotation_of_a_spinning_grain_is_omega_t(tmp_path):
    omega, dt, seg = np.array([3.0, -1.0, 0.5]), 1e-5, 500
    blocks = []
    for k in range(0, 9):
        blocks.append(f"ITEM: TIMESTEP\n{k * seg}\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp pp ff\n"
                      f"0 1\n0 1\n0 1\nITEM: ATOMS id f_avw[1] f_avw[2] f_avw[3]\n1 {omega[0]} {omega[1]} "
                      f"{omega[2]}\n")
    (tmp_path / "w.dump").write_text("".join(blocks))
    rotation = _rotations(tmp_path / "w.dump", dt, 1, steps=[0, 3 * seg, 8 * seg])
    assert np.all(rotation[0] == 0)
    assert np.allclose(rotation[3 * seg][0], omega * 3 * seg * dt, rtol=1e-6, atol=0)
    assert np.allclose(rotation[8 * seg][0], omega * 8 * seg * dt, rtol=1e-6, atol=0)


def test_readers_give_minimum_image_branches(tmp_path):
    (tmp_path / "p.dump").write_text(
        "ITEM: TIMESTEP\n10\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp ff\n0 1\n0 1\n0 2\n"
        "ITEM: ATOMS id type x y z radius vx vy vz omegax omegay omegaz\n"
        "2 1 0.95 0.5 1.0 0.05 0 0 0 0 0 0\n1 1 0.04 0.5 1.0 0.05 0 0 0 1 2 3\n")
    particles = read_particles(tmp_path / "p.dump")
    assert particles.ids.tolist() == [1, 2] and particles.periodic.tolist() == [True, True, False]
    assert particles.omega[0].tolist() == [1, 2, 3]
    (tmp_path / "c.dump").write_text(
        "ITEM: TIMESTEP\n10\nITEM: NUMBER OF ENTRIES\n1\nITEM: BOX BOUNDS pp pp ff\n0 1\n0 1\n0 2\n"
        "ITEM: ENTRIES c_pairs[1] c_pairs[2] c_pairs[3] c_pairs[4] c_pairs[5] c_pairs[6] c_pairs[7] "
        "c_pairs[8] c_pairs[9] c_pairs[10] c_pairs[11] c_pairs[12]\n"
        "0.04 0.5 1.0 0.95 0.5 1.0 1 2 1 5.0 0 0\n")
    contacts = read_contacts(tmp_path / "c.dump", particles)
    assert contacts.i.tolist() == [0] and contacts.j.tolist() == [1]
    assert np.allclose(contacts.branch[0], [-0.09, 0, 0]) and contacts.periodic[0]
    assert contacts.normal_force()[0] == pytest.approx(5.0)  # pushes grain 1 away from grain 2


def test_missing_liggghts_binary(tmp_path):
    with pytest.raises(liggghts.DemError, match="not on PATH"):
        liggghts.run_deck("in.pack", {}, tmp_path, executable="liggghts-not-installed")


def test_liggghts_error_mid_run_shows_its_log(tmp_path):
    s = scene.load(ROOT / "scenes" / "tiny.toml")
    p = liggghts.plan(s)
    (tmp_path / "broken.data").write_text("not a data file\n")
    with pytest.raises(liggghts.DemError, match=r"in.shear exited with status \d+.*Last lines:\n.*ERROR"):
        liggghts.run_deck("in.shear", p.shear_vars(s, tmp_path / "broken.data", tmp_path), tmp_path,
                          done_marker="MULTISCALE shear done")


SMALL = """
[specimen]
grains = 400
d50 = 0.01
seed = 7
aspect = [1.0, 1.0, 1.0]
[material]
youngs_modulus = 5e8
poisson = 0.25
friction = 0.5
restitution = 0.5
density = 2650.0
[loading]
normal_stress = 1e5
target_porosity = {porosity}
shear_strain = 0.01
inertial_number = 1e-3
snapshot_strains = [0.0, 0.01]
timestep_fraction = 0.2
[analysis]
cell_size_d50 = 2.0
"""


def test_target_porosity_is_a_check_not_a_target(tmp_path, caplog):
    """The isotropic compaction decides the porosity; a far target is reported, not forced."""
    (tmp_path / "s.toml").write_text(SMALL.format(porosity=0.27))
    summary = run_dem(scene.load(tmp_path / "s.toml"), tmp_path / "out", ranks=1)
    assert not summary["porosity_matches_target"] and summary["target_porosity"] == 0.27
    assert 0.3 < summary["consolidated_porosity"] < 0.4  # random dense packing of spheres
    assert "the isotropic compaction gave porosity" in caplog.text
    # the packing carries the normal stress isotropically before the platens are glued
    assert summary["packing_pressure"] == pytest.approx(1e5, rel=0.02)


@pytest.fixture(scope="module")
def tiny_dem(tmp_path_factory):
    out = tmp_path_factory.mktemp("dem")
    s = scene.load(ROOT / "scenes" / "tiny.toml")
    return s, out, run_dem(s, out, ranks=1)


def test_tiny_outputs(tiny_dem):
    s, out, summary = tiny_dem
    curves = json.loads((out / "curves.json").read_text())
    for key in ("shear_strain", "stress_ratio", "normal_stress", "volumetric_strain", "porosity", "coordination",
                "inertial_number"):
        assert len(curves[key]) == len(curves["shear_strain"]) > 10
    for key in ("packing_porosity", "packing_coordination", "mean_overlap_d50", "love_weber_vs_platen_max_rel_err",
                "band", "rotation_band_over_host", "particle_steps_per_s"):
        assert key in json.loads((out / "summary.json").read_text())
    for strain in s.loading.snapshot_strains:
        particles, contacts = load_snapshot(out, strain)
        assert particles.n == s.specimen.grains and contacts.m > particles.n
    assert (out / "figures" / "stress_dilatancy.png").is_file() and (out / "figures" / "rotation_12.png").is_file()
    assert (out / "snap_12" / "particles.vtk").read_text().startswith("# vtk DataFile")


def test_tiny_physics(tiny_dem):
    s, out, summary = tiny_dem
    curves = json.loads((out / "curves.json").read_text())
    assert abs(summary["consolidated_porosity"] - s.loading.target_porosity) <= 0.02
    assert curves["volumetric_strain"][-1] > 0  # dilation by the last snapshot
    assert 0.4 <= summary["peak_stress_ratio"] <= 0.9  # friction 0.5
    assert summary["love_weber_vs_platen_max_rel_err"] <= 0.05
    assert summary["love_weber_max_asymmetry"] <= 1e-2  # symmetric in equilibrium
    assert summary["mean_overlap_d50"] <= 0.005
    assert summary["normal_stress_max_rel_dev"] <= 0.05  # servo within 5 % once shearing
    assert max(curves["inertial_number"]) <= 1.1e-3
    # isotropic start (the paper's "initial isotropic fabric"): K = sigma_xx / sigma_zz near 1
    assert abs(summary["start_stress_ratio_xx_zz"] - 1) <= 0.05
    assert abs(summary["start_stress_ratio_yy_zz"] - 1) <= 0.05
    assert 0.4 <= summary["residual_stress_ratio"] <= summary["peak_stress_ratio"]
    assert set(summary["steps"]) == {"pack_fast", "pack_frictionless", "pack_friction", "consolidation", "shear"}


def test_two_liggghts_ranks_agree(tiny_dem, tmp_path):
    s, _, one = tiny_dem
    two = run_dem(s, tmp_path / "two", ranks=2)
    assert two["consolidated_porosity"] == pytest.approx(one["consolidated_porosity"], rel=0.02)
    assert two["peak_stress_ratio"] == pytest.approx(one["peak_stress_ratio"], rel=0.02)
