"""DEM stage: deck parameters, dump readers, rotation accumulation, LIGGGHTS runs and their physics."""

import dataclasses
import json
import logging
import math
import time

import numpy as np
import pytest

from multiscale import scene
from multiscale.errors import InputDataError
from multiscale.dem import liggghts
from multiscale.dem.io import read_contacts, read_particles
from multiscale.dem.stage import _rotations, load_snapshot, run_dem
from multiscale.scene import SceneError

from conftest import ROOT


@pytest.mark.parametrize("nu", [0.0, 0.25, 0.45])
def test_rayleigh_timestep_against_the_rayleigh_wave(nu):
    # the time a Rayleigh wave takes to cross a grain, pi r / c_R (Li et al. 2005), with c_R = xi c_s the
    # root of Rayleigh's equation (2 - xi^2)^4 = 16 (1 - xi^2)(1 - kappa xi^2), kappa = (1 - 2 nu) / (2 (1 - nu)),
    # and c_s = sqrt(G / rho), G = E / (2 (1 + nu)): the code's linear fit 0.1631 nu + 0.8766 of xi is within
    # 0.3 % of the root over 0 <= nu <= 0.45 (xi = 0.8740, 0.9194, 0.9490; the fit +0.29, -0.22, +0.11 %)
    from scipy.optimize import brentq

    kappa = (1 - 2 * nu) / (2 * (1 - nu))
    xi = brentq(lambda x: (2 - x * x) ** 4 - 16 * (1 - x * x) * (1 - kappa * x * x), 0.5, 0.999)
    radius, density, youngs = 0.005, 2650.0, 7e10
    exact = math.pi * radius / (xi * math.sqrt(youngs / (2 * (1 + nu)) / density))
    assert liggghts.rayleigh_timestep(radius, density, youngs, nu) == pytest.approx(exact, rel=4e-3)


def test_plan_follows_the_scene():
    s = scene.load(ROOT / "scenes" / "tiny.toml")
    p = liggghts.plan(s)
    assert p.timestep == pytest.approx(s.loading.timestep_fraction * p.critical_timestep)
    assert p.timestep <= 0.2 * p.critical_timestep
    assert p.pack_timestep == pytest.approx(s.loading.packing_timestep_fraction * p.critical_timestep)
    # in.pack takes its own step; its drag has a time of its own (physics), whatever the steps
    pack = p.pack_vars(s, ROOT)
    assert pack["dt"] == p.pack_timestep and pack["dt"] > p.timestep
    finer = dataclasses.replace(s, loading=dataclasses.replace(s.loading, timestep_fraction=0.05,
                                                               packing_timestep_fraction=0.1))
    assert liggghts.plan(finer).pack_vars(finer, ROOT)["damp"] == pack["damp"]
    mass = s.material.density * math.pi / 6 * s.specimen.d50**3
    assert pack["damp"] == pytest.approx(mass / (60 * p.critical_timestep), rel=1e-12)
    assert p.inertial_number == pytest.approx(s.loading.inertial_number) and p.inertial_number <= 1e-3
    assert sum(p.counts) == s.specimen.grains and len(p.radii) >= 5
    assert all(n % liggghts.SEGMENT_STEPS == 0 for n in p.shear_steps)
    strains = np.cumsum(p.shear_steps) * p.timestep * p.shear_rate
    assert np.allclose(strains, s.loading.snapshot_strains, atol=liggghts.SEGMENT_STEPS * p.timestep * p.shear_rate)
    assert all(n > 10000 and all(n % d for d in range(2, 100)) for n in p.seeds)  # primes above 10,000


def test_a_rate_too_fast_for_one_segment_between_snapshots_is_refused_not_run():
    """At I = 0.5 tiny's 6 % between snapshots would take 21 time steps, which round to no segment of
    500: the snapshot would repeat the one before (no shear) and read as a result. The scene's load
    refuses it (tests/test_bad_input.py), and so does the plan of a scene built in Python, naming the
    key and the fastest value that gives every snapshot one segment or more."""
    s = scene.load(ROOT / "scenes" / "tiny.toml")
    fast = dataclasses.replace(s, loading=dataclasses.replace(s.loading, inertial_number=0.5))
    with pytest.raises(scene.SceneError, match=r"loading.inertial_number = 0.5: the shear from strain 0 to the "
                       r"snapshot at 0.06 would take 21 time steps, .* Allowed: at most 0.0207 "):
        liggghts.plan(fast)
    by_rate = dataclasses.replace(s, loading=dataclasses.replace(s.loading, inertial_number=None, strain_rate=300.0))
    with pytest.raises(scene.SceneError, match=r"loading.strain_rate = 300: .* Allowed: at most 12.7 "):
        liggghts.plan(by_rate)
    # the fastest value allowed plans one segment for each 6 %
    edge = dataclasses.replace(s, loading=dataclasses.replace(s.loading, inertial_number=0.0207))
    assert liggghts.plan(edge).shear_steps == (0, 500, 500)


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


def _local_dump(path, rows, names):
    head = f"ITEM: TIMESTEP\n13500\nITEM: NUMBER OF ENTRIES\n{len(rows)}\nITEM: BOX BOUNDS pp pp ff\n0 1\n0 1\n0 2\n"
    body = "".join(" ".join(f"{v:.9g}" for v in row) + "\n" for row in rows)
    path.write_text(head + "ITEM: ENTRIES " + " ".join(names) + "\n" + body)


def test_contact_dumps_of_any_keyword_set_and_column_order_read_the_same_contacts(tmp_path):
    from multiscale.dem.io import read_dump

    data = ROOT / "scenes" / "data"
    particles = read_particles(data / "sheared_12_particles.dump.gz")
    reference = read_contacts(data / "sheared_12_contacts.dump.gz", particles)  # pos id force, as in.shear dumps
    _, pif, _ = read_dump(data / "sheared_12_contacts.dump.gz")
    rng = np.random.default_rng(1)
    m = len(pif)
    # the compute without keywords: pos vel id force torque history (3) contactArea, 25 values
    full = np.hstack([pif[:, :6], rng.normal(size=(m, 6)), pif[:, 6:12], rng.normal(size=(m, 7))])
    variants = {"default": (full, [f"c_cpgl[{k}]" for k in range(1, 26)]),
                "unnamed": (full, [f"v{k}" for k in range(25)]),  # no c_ names: the values in order
                "ids-and-force-reordered": (pif[:, [9, 10, 11, 6, 7, 8]], [f"c_c[{k}]" for k in (10, 11, 12, 7, 8, 9)]),
                "index-first": (np.hstack([np.arange(m)[:, None], pif]),
                                ["index"] + [f"c_p[{k}]" for k in range(1, 13)])}
    for name, (rows, names) in variants.items():
        _local_dump(tmp_path / f"{name}.dump", rows, names)
        got = read_contacts(tmp_path / f"{name}.dump", particles)
        for key in ("i", "j", "force", "branch", "periodic"):
            assert np.allclose(getattr(got, key), getattr(reference, key), rtol=1e-8, atol=0), (name, key)
    # positions of another step (the packing before shear) with the same grains' ids: refused, not averaged
    before = read_particles(data / "sheared_0_particles.dump.gz")
    with pytest.raises(ValueError, match=r"grain positions of \d+ of 3369 contacts \(columns 1-6, read as 'pos id "
                                         r"force'\) differ from the particle dump's .* other time steps or runs"):
        read_contacts(data / "sheared_12_contacts.dump.gz", before)
    # 'vel id force' has the ids and forces where 'pos id force' has them: told apart by the grains' velocities
    velocities = np.hstack([particles.v[reference.i], particles.v[reference.j], pif[:, 6:12]])
    _local_dump(tmp_path / "vif.dump", velocities, [f"c_v[{k}]" for k in range(1, 13)])
    got = read_contacts(tmp_path / "vif.dump", particles)
    assert np.array_equal(got.j, reference.j) and np.array_equal(got.force, reference.force)
    # velocities where the ids of 'pos id force' would be, 18 columns: read as 'pos vel id force'
    _local_dump(tmp_path / "pvif.dump", full[:, :18], [f"c_x[{k}]" for k in range(1, 19)])
    assert np.array_equal(read_contacts(tmp_path / "pvif.dump", particles).j, reference.j)
    _local_dump(tmp_path / "bad.dump", full[:, :12], [f"c_x[{k}]" for k in range(1, 13)])  # pos vel, no ids
    with pytest.raises(ValueError, match=r"no grain ids of the particle dump where compute pair/gran/local writes "
                                         r"them: contact grain ids \(columns 7 and 8, read as 'pos id force'\) must "
                                         r"be whole numbers.*read as 'id force'"):
        read_contacts(tmp_path / "bad.dump", particles)


def test_particle_dumps_with_diameters_scaled_or_unwrapped_centres_read_the_same_grains(tmp_path):
    from multiscale.dem.io import read_dump

    path = ROOT / "scenes" / "data" / "sheared_12_particles.dump.gz"
    reference = read_particles(path)
    header, rows, columns = read_dump(path)
    lo, size = header["box_lo"], header["box_hi"] - header["box_lo"]
    x, r = rows[:, [columns.index(c) for c in "xyz"]], rows[:, [columns.index("radius")]]
    shift = np.random.default_rng(3).integers(-2, 3, size=(len(rows), 3)) * size * [1, 1, 0]  # periodic x, y only
    variants = {"id x y z diameter": np.hstack([rows[:, :1], x, 2 * r]),
                "id xs ys zs radius": np.hstack([rows[:, :1], (x - lo) / size, r]),
                "id xu yu zu radius": np.hstack([rows[:, :1], x + shift, r]),
                "id xsu ysu zsu radius": np.hstack([rows[:, :1], (x + shift - lo) / size, r])}
    for names, table in variants.items():
        text = (f"ITEM: TIMESTEP\n1\nITEM: NUMBER OF ATOMS\n{len(table)}\nITEM: BOX BOUNDS pp pp ff\n"
                + "".join(f"{a!r} {b!r}\n" for a, b in zip(header["box_lo"], header["box_hi"]))
                + f"ITEM: ATOMS {names}\n" + "".join(" ".join(repr(v) for v in row) + "\n" for row in table))
        (tmp_path / "p.dump").write_text(text)
        got = read_particles(tmp_path / "p.dump")
        assert np.allclose(got.x, reference.x, rtol=0, atol=1e-12 * size.max()), names
        assert np.allclose(got.radius, reference.radius, rtol=1e-15, atol=0), names
    both = np.hstack([rows[:, :1], x, r, 6 * r])  # a diameter column that is not twice the radius: which one?
    (tmp_path / "both.dump").write_text(text.split("ITEM: ATOMS")[0] + "ITEM: ATOMS id x y z radius diameter\n"
                                        + "".join(" ".join(repr(v) for v in row) + "\n" for row in both))
    with pytest.raises(ValueError, match="its diameter column is not twice its radius column"):
        read_particles(tmp_path / "both.dump")
    clay = both.copy()
    clay[:, 4], clay[:, 5] = 5e-8, 1.08e-7  # clay grains, 8 % apart
    (tmp_path / "clay.dump").write_text(text.split("ITEM: ATOMS")[0] + "ITEM: ATOMS id x y z radius diameter\n"
                                        + "".join(" ".join(repr(v) for v in row) + "\n" for row in clay))
    with pytest.raises(ValueError, match="its diameter column is not twice its radius column"):
        read_particles(tmp_path / "clay.dump")


def test_a_dump_of_many_snapshots_reads_the_last_or_the_named_one_and_a_repeated_step_at_its_last(tmp_path):
    from multiscale.dem.io import read_dump

    def snapshot(step, x):
        return (f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS pp pp ff\n0 1\n0 1\n0 1\n"
                f"ITEM: ATOMS id x y z radius\n1 {x} 0.5 0.5 0.1\n")

    # a run restarted at step 100 appends to the same file: step 100 twice, the later one the restart's
    (tmp_path / "all.dump").write_text(snapshot(0, 0.1) + snapshot(100, 0.2) + snapshot(100, 0.3) + snapshot(200, 0.4))
    x = {step: read_dump(tmp_path / "all.dump", step)[1][0, 1] for step in (0, 100, 200, None)}
    assert x == {0: 0.1, 100: 0.3, 200: 0.4, None: 0.4}
    with pytest.raises(ValueError, match=r"no snapshot at time step 50; the file holds 4 "
                                         r"\(time steps 0, 100, 100, 200\)"):
        read_dump(tmp_path / "all.dump", 50)


def test_missing_liggghts_binary(tmp_path):
    with pytest.raises(liggghts.DemError, match="not on PATH"):
        liggghts.run_deck("in.pack", {}, tmp_path, executable="liggghts-not-installed", engine="subprocess")


def test_liggghts_error_mid_run_shows_its_log(tmp_path):
    s = scene.load(ROOT / "scenes" / "tiny.toml")
    p = liggghts.plan(s)
    (tmp_path / "broken.data").write_text("not a data file\n")
    with pytest.raises(liggghts.DemError, match=r"in.shear exited with status \d+.*Last lines:\n.*ERROR"):
        liggghts.run_deck("in.shear", p.shear_vars(s, tmp_path / "broken.data", tmp_path), tmp_path,
                          done_marker="MULTISCALE shear done", engine="subprocess")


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
cells_in_band = 1
cells_in_host = 1
platen_margin_d50 = 1.0
host_gap = 0.0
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


def test_fine_grains_pack_and_shear(tmp_path):
    """Grains of 0.2 um (the scenes take d50 from 0.1 um): LIGGGHTS's default volume limits, 1e-12 m^3
    per grain template and 1e-10 m^3 per region, stopped in.pack for grains under 0.12 mm and boxes
    under 0.46 mm; the deck now sets its own. The packing and the shear stay in the ranges of 1-cm grains."""
    (tmp_path / "s.toml").write_text(SMALL.format(porosity=0.35).replace("d50 = 0.01", "d50 = 2e-7"))
    summary = run_dem(scene.load(tmp_path / "s.toml"), tmp_path / "out", ranks=1)
    assert 0.3 < summary["consolidated_porosity"] < 0.4 and 0.3 < summary["peak_stress_ratio"] < 1.0
    assert summary["packing_pressure"] == pytest.approx(1e5, rel=0.02)


def test_well_graded_specimen_inserts_every_grain(tmp_path):
    """cu = 3 (smallest class first: 'in.pack inserted 1477 of 1500 grains' on tiny before): the
    largest class goes first and every grain is placed."""
    text = SMALL.format(porosity=0.35).replace("seed = 7", "seed = 7\ncu = 3.0")
    (tmp_path / "s.toml").write_text(text)
    s = scene.load(tmp_path / "s.toml")
    radii, counts = liggghts.insertion_classes(s.specimen)
    assert radii[0] > radii[-1] and sum(counts) == 400
    summary = run_dem(s, tmp_path / "out", ranks=1)
    assert 0.25 < summary["consolidated_porosity"] < 0.4


def test_insertion_classes_keep_the_recorded_order_and_drop_empty_ones():
    from multiscale.scene import Specimen

    shipped = liggghts.insertion_classes(Specimen(grains=6000, d50=1e-3, cu=1.4))  # the demo's grading
    assert list(shipped[0]) == sorted(shipped[0]) and sum(shipped[1]) == 6000 and min(shipped[1]) > 0
    wide = liggghts.insertion_classes(Specimen(grains=1500, d50=1e-3, cu=20.0, radius_classes=100))
    assert list(wide[0]) == sorted(wide[0], reverse=True) and sum(wide[1]) == 1500 and min(wide[1]) > 0
    assert len(wide[0]) < 100  # the coarse classes round to no grain (LIGGGHTS refuses inserting none)


@pytest.fixture(scope="module")
def tiny_dem(tiny_dem_run):
    out = tiny_dem_run / "dem"
    return scene.load(ROOT / "scenes" / "tiny.toml"), out, json.loads((out / "summary.json").read_text())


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
    assert (out / "snap_12" / "particles.vtp").read_bytes().startswith(b"<?xml") and (out / "particles.pvd").is_file()


def test_tiny_physics(tiny_dem):
    s, out, summary = tiny_dem
    curves = json.loads((out / "curves.json").read_text())
    assert abs(summary["consolidated_porosity"] - s.loading.target_porosity) <= 0.02
    assert curves["volumetric_strain"][-1] > 0  # dilation by the last snapshot
    assert 0.4 <= summary["peak_stress_ratio"] <= 0.9  # friction 0.5
    assert summary["love_weber_vs_platen_max_rel_err"] <= 0.05
    assert summary["love_weber_max_asymmetry"] <= 1e-2  # symmetric in equilibrium
    # the overlap Hertz gives the mean contact force of the packing at the first snapshot: from p = Z phi f
    # / (pi d^2) (Love-Weber) and f = (4/3) E* sqrt(d/4) delta^(3/2), E* = E / (2 (1 - nu^2)) (Johnson 1985),
    # delta / d = (3 pi p / (2 Z phi E*))^(2/3); the mean overlap lies below it, as the mean of f^(2/3) lies
    # below the mean force's (Jensen): measured 0.925 (tiny), 0.901 (demo), 0.884 (the paper scene). An E
    # or an E* off by 2 would read 0.58 or 1.47
    m = s.material
    pressure = -np.trace(summary["snapshots"][0]["stress"]) / 3
    hertz = (3 * np.pi * pressure / (2 * summary["packing_coordination"] * (1 - summary["consolidated_porosity"])
                                     * m.youngs_modulus / (2 * (1 - m.poisson**2)))) ** (2 / 3)
    assert 0.8 <= summary["mean_overlap_d50"] / hertz <= 1.0, (summary["mean_overlap_d50"], hertz)
    # the servo within 1 % of sigma_n once shearing (0.46 % measured; 0.81 % with the integral over 20 response times)
    assert summary["normal_stress_max_rel_dev"] <= 0.01
    assert max(curves["inertial_number"]) <= 1.1e-3
    # isotropic start (the paper's "initial isotropic fabric"): K = sigma_xx / sigma_zz near 1
    assert abs(summary["start_stress_ratio_xx_zz"] - 1) <= 0.05
    assert abs(summary["start_stress_ratio_yy_zz"] - 1) <= 0.05
    assert 0.4 <= summary["residual_stress_ratio"] <= summary["peak_stress_ratio"]
    assert set(summary["steps"]) == {"pack_fast", "pack_frictionless", "pack_friction", "consolidation", "shear"}


def test_two_liggghts_ranks_agree(tiny_dem, tmp_path):
    s, _, one = tiny_dem
    two = run_engine("subprocess", s, tmp_path / "two", 2)  # a serial test: 2 ranks through a nested mpirun
    assert two["consolidated_porosity"] == pytest.approx(one["consolidated_porosity"], rel=0.02)
    assert two["peak_stress_ratio"] == pytest.approx(one["peak_stress_ratio"], rel=0.02)


# --------------------------------------------------------------------------- in-process LIGGGHTS
# LIGGGHTS runs inside the Python process (multiscale.dem._library) unless MULTISCALE_DEM_ENGINE
# says "subprocess"; both run the same decks with the same -var values and the same library code
# (/usr/bin/liggghts links libliggghts.so.3), so at one rank their results agree bit for bit.

def _small_scene(tmp_path, strain=0.02, grains=400):
    text = SMALL.format(porosity=0.35).replace("shear_strain = 0.01", f"shear_strain = {strain}")
    text = text.replace("grains = 400", f"grains = {grains}").replace("aspect = [1.0, 1.0, 1.0]", "aspect = [1.0, 1.0, 1.5]")
    (tmp_path / "small.toml").write_text(text.replace("snapshot_strains = [0.0, 0.01]",
                                                      f"snapshot_strains = [0.0, {strain}]"))
    return scene.load(tmp_path / "small.toml")


def _dem_files_equal(a, b, s):
    """Curves, snapshots and the packing of two DEM stage folders: equal bit for bit."""
    for name in ("curves.json",):
        assert json.loads((a / name).read_text()) == json.loads((b / name).read_text()), name
    for strain in s.loading.snapshot_strains:
        (pa, ca), (pb, cb) = load_snapshot(a, strain), load_snapshot(b, strain)
        for field in ("ids", "x", "radius", "v", "omega", "rotation"):
            np.testing.assert_array_equal(getattr(pa, field), getattr(pb, field), err_msg=field)
        np.testing.assert_array_equal(ca.force, cb.force)
    assert (a / "pack" / "packed.data").read_text() == (b / "pack" / "packed.data").read_text()


@pytest.fixture(scope="module")
def small_both(tmp_path_factory):
    """A 200-grain scene to 2 % strain, once in this process and once as a subprocess (1 rank)."""
    tmp = tmp_path_factory.mktemp("small")
    s = _small_scene(tmp, grains=200)
    return s, tmp, run_engine("library", s, tmp / "library", 1), run_engine("subprocess", s, tmp / "subprocess", 1)


def run_engine(engine, s, out, ranks, comm=None):
    """``run_dem`` with ``MULTISCALE_DEM_ENGINE = engine`` (shared with tests/test_dem_mpi.py)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(liggghts.ENGINE_VARIABLE, engine)
        return run_dem(s, out, ranks=ranks, comm=comm)


def test_in_process_equals_subprocess_on_one_rank(small_both):
    s, tmp, lib, sub = small_both
    _dem_files_equal(tmp / "library", tmp / "subprocess", s)
    same = ("consolidated_porosity", "peak_stress_ratio", "packing_pressure", "steps", "mean_overlap_d50")
    assert {k: lib[k] for k in same} == {k: sub[k] for k in same}
    for name in ("pack/in.pack.log", "shear/in.shear.log", "shear/curves.txt", "shear/snap_0.02_particles.dump"):
        assert (tmp / "library" / name).is_file(), name
    for name in ("pack/in.pack.sh", "shear/in.shear.sh"):  # the commands to run by hand, the same by both engines
        assert (tmp / "library" / name).read_text() == (tmp / "subprocess" / name).read_text().replace(
            str(tmp / "subprocess"), str(tmp / "library")), name
    markers = [line for line in (tmp / "library" / "shear" / "in.shear.log").read_text().splitlines()
               if line.startswith("MULTISCALE")]
    assert markers == [line for line in (tmp / "subprocess" / "shear" / "in.shear.log").read_text().splitlines()
                       if line.startswith("MULTISCALE")]


_READ_BACK = """atom_style granular
atom_modify map array
newton off
communicate single vel yes
units si
processors * * *
boundary p p p
read_data ${packed}
variable friction_now equal ${mu}
include ${deck_dir}/settings.in
fix integr all nve/sphere
compute pairs all pair/gran/local pos id force
run 1
write_dump all custom ${out}/atoms.dump id x y z radius omegax omegay omegaz fx fy fz modify sort id format &
  "%d""" + " %.17g" * 10 + """"
write_dump all local ${out}/contacts.dump """ + " ".join(f"c_pairs[{k}]" for k in range(1, 13)) + \
    ' modify format "' + " ".join(["%.17g"] * 12) + '"\n'


def read_back(comm, s, packed, out):
    """Open LIGGGHTS on ``comm``, load ``packed``, step once; atoms and contacts from memory and from
    the dumps written at the same step (shared with tests/test_dem_mpi.py)."""
    from multiscale.dem.io import read_dump

    out.mkdir(exist_ok=True)
    deck = out / "in.readback"
    if comm.rank == 0:
        deck.write_text(_READ_BACK)
    comm.barrier()
    p = liggghts.plan(s)
    variables = {k: v for k, v in p.shear_vars(s, packed, out).items()
                 if k in ("deck_dir", "packed", "out", "E", "nu", "e", "mu", "dt", "skin")}
    with liggghts.Liggghts(comm, out / "readback.log", out / "readback.screen",
                           liggghts.deck_args("in.readback", variables)) as lmp:
        lmp.file(deck)
        atoms, contacts, natoms = lmp.atoms(), lmp.contacts("pairs"), lmp.natoms
    if comm.rank != 0:
        return None
    _, rows, columns = read_dump(out / "atoms.dump")
    _, crows, _ = read_dump(out / "contacts.dump")
    return natoms, atoms, contacts, rows, columns, crows


def check_read_back(result, grains):
    """Memory equals the dumps (printed with 17 digits: exactly), contacts as a set of rows."""
    natoms, atoms, contacts, rows, columns, crows = result
    assert natoms == grains and atoms["id"].tolist() == list(range(1, grains + 1))
    get = {c: rows[:, columns.index(c)] for c in columns}
    np.testing.assert_array_equal(atoms["id"], get["id"])
    for key, names in (("x", ("x", "y", "z")), ("omega", ("omegax", "omegay", "omegaz")), ("f", ("fx", "fy", "fz"))):
        np.testing.assert_array_equal(atoms[key], np.column_stack([get[n] for n in names]), err_msg=key)
    np.testing.assert_array_equal(atoms["radius"], get["radius"])
    key = lambda a: a[np.lexsort((a[:, 7], a[:, 6]))]  # noqa: E731 - by (id1, id2)
    assert contacts.shape == crows.shape and contacts.shape[0] > grains
    np.testing.assert_array_equal(key(contacts), key(crows))


def test_atoms_and_contacts_from_memory(small_both, tmp_path):
    from mpi4py import MPI

    s, tmp, _, _ = small_both
    check_read_back(read_back(MPI.COMM_SELF, s, tmp / "library" / "pack" / "packed.data", tmp_path), 200)


def test_undefined_deck_variable_is_named_before_liggghts_starts(tmp_path):
    s = _small_scene(tmp_path)
    variables = liggghts.plan(s).pack_vars(s, tmp_path)
    del variables["dt"]
    with pytest.raises(liggghts.DemError, match=r"settings.in line \d+: variable 'dt' is neither a -var value"):
        liggghts.run_deck("in.pack", variables, tmp_path, engine="library")


def test_liggghts_error_in_process_names_the_deck_line(tmp_path):
    """A LIGGGHTS ERROR ends the process (exit 1, no exception to catch): the last log line says
    which deck line failed and why; nothing is left running."""
    import subprocess
    import sys

    script = tmp_path / "broken.py"
    script.write_text(
        "import logging, sys\nfrom pathlib import Path\nlogging.basicConfig(level=logging.INFO)\n"
        "from multiscale import scene\nfrom multiscale.dem import liggghts\n"
        f"s = scene.load({str(ROOT / 'scenes' / 'tiny.toml')!r})\nout = Path({str(tmp_path)!r})\n"
        "(out / 'broken.data').write_text('not a data file\\n')\n"
        "liggghts.run_deck('in.shear', liggghts.plan(s).shear_vars(s, out / 'broken.data', out), out, 1,\n"
        "                  'MULTISCALE shear done', engine='library')\n")
    result = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, errors="replace",
                            env={**__import__("os").environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert result.returncode == 1, result.stderr
    # the last log record: OpenMPI may print a banner of its own after it (seen once in .ci/run, at 11eb975)
    levels = ("INFO", "WARNING", "CRITICAL")
    records = [line for line in result.stderr.splitlines() if line.split(":", 1)[0] in levels]
    last = records[-1] if records else ""
    assert "DemError: LIGGGHTS stops this process in in.shear: ERROR" in last, result.stderr[-3000:]
    assert "in.shear line 29: read_data" in last or "at in.shear line" in last
    assert "collision detected" not in result.stderr  # the second instance's noise is filtered


def test_liggghts_error_on_part_of_the_job_ends_the_job(tmp_path):
    """LIGGGHTS on rank 0 alone (as the DEM of a small specimen runs) stops at an ERROR while rank 1
    waits: the job ends (it hung before, rank 0 in MPI_Finalize and rank 1 in its barrier)."""
    import shutil
    import subprocess
    import sys

    script = tmp_path / "part.py"
    script.write_text(
        "import logging, sys\nfrom pathlib import Path\nfrom mpi4py import MPI\nlogging.basicConfig(level=logging.INFO)\n"
        "from multiscale.dem._library import Liggghts\n"
        f"out = Path({str(tmp_path)!r})\n"
        "if MPI.COMM_WORLD.rank == 0:\n"
        "    (out / 'in.bad').write_text('units si\\nno_such_command 1\\n')\n"
        "    with Liggghts(MPI.COMM_SELF, out / 'bad.log', out / 'bad.screen') as lmp:\n"
        "        lmp.file(out / 'in.bad')\n"
        "MPI.COMM_WORLD.barrier()\n")
    result = subprocess.run([shutil.which("mpirun"), "-n", "2", sys.executable, str(script)], capture_output=True,
                            text=True, errors="replace", env=_cli_env(), timeout=120)
    assert result.returncode != 0, result.stderr[-3000:]
    assert "DemError: LIGGGHTS stops this process in in.bad: ERROR" in result.stderr, result.stderr[-3000:]
    assert "no_such_command" in result.stderr


def test_progress_lines_from_the_files(tmp_path):
    from multiscale.dem._progress import Progress

    (tmp_path / "in.pack.log").write_text("Step Atoms KinEng rke Volume c_p f_pavg v_calm_now\n"
                                          "  1200 400 1 0 1 5e4 5e4 0.1\n")
    p = Progress("in.pack", tmp_path, {"fast_steps": 1000, "p_target": 1e5, "max_chunks": 10, "chunk": 100})
    p.update()
    assert (p.phase, p.step, p.total, p.bound) == ("packing: servo, frictionless", 1200, None, 3000)
    assert p.detail == "pressure 5e+04 / target 1e+05 Pa"
    (tmp_path / "in.shear.log").write_text("MULTISCALE consolidated at step 1000 stress error 0.01\n"
                                           "MULTISCALE snapshot 0 at step 1000 gamma 0\n")
    (tmp_path / "curves.txt").write_text("# step ...\n1000 0.1 0 1e5 0 0 1 1 0 6\n1500 0.2 0.005 1e5 1 0 1 1 2 6\n")
    q = Progress("in.shear", tmp_path, {"snaps": ["0", "0.01"], "steps": [0, 2000], "sigma": 1e5})
    q.update()
    assert (q.phase, q.step, q.total) == ("shear", 1500, 3000)
    assert q.detail == "strain 0.50 % of 1 %, snapshots 1/2"


def _watched_pack_lines(tmp_path, caplog, monkeypatch, fast_steps, row, before, after):
    """The progress lines (less the ``DEM in.pack: `` prefix and the live-log line) that
    :func:`multiscale.dem._progress.watch` logs, polling every 0.05 s, for an in.pack log that gains
    the thermo ``row`` ``before`` s after the watch starts and is watched ``after`` s more."""
    import logging

    from multiscale.dem import _progress

    log = tmp_path / "in.pack.log"
    log.write_text("Step Atoms KinEng rke Volume c_p f_pavg v_calm_now\n")
    monkeypatch.setenv("MULTISCALE_PROGRESS_SECONDS", "0.05")
    variables = {"fast_steps": fast_steps, "p_target": 1e5, "max_chunks": 10, "chunk": 100}
    with caplog.at_level(logging.INFO, logger="multiscale.dem"):
        with _progress.watch("in.pack", tmp_path, variables):
            time.sleep(before)
            with open(log, "a") as f:
                f.write(row + "\n")
            time.sleep(after)
    return [m.removeprefix("DEM in.pack: ") for m in caplog.messages if not m.startswith("DEM in.pack: live log")]


def test_progress_keeps_the_last_rate_between_two_thermo_lines(tmp_path, caplog, monkeypatch):
    # the paper scene's log grows one thermo line per servo chunk (20 s), less often than a progress
    # line (10 s): a progress line between two must not say 0 steps/s
    lines = _watched_pack_lines(tmp_path, caplog, monkeypatch, 100, "  1200 400 1 0 1 5e4 5e4 0.1", 0.2, 0.6)
    rates = [int(m.split(" steps/s")[0].rsplit(" ", 1)[1]) for m in lines if " steps/s" in m]
    moving = [r for r in rates if r > 0]
    assert len(moving) >= 2 and rates[rates.index(moving[0]):] == moving, rates


def test_progress_lines_name_the_step_once_and_wait_quietly_for_the_first(tmp_path, caplog, monkeypatch):
    # 0.5 s of polls every 0.05 s: several before the first step, even on a loaded machine
    lines = _watched_pack_lines(tmp_path, caplog, monkeypatch, 1000, "  500 400 1 0 1 5e3 5e3 0.1", 0.5, 0.5)
    assert lines[0] == "starting", lines  # no "step 0, 0 steps/s" while LIGGGHTS sets up
    moving = [m for m in lines if m != "starting"]
    assert moving and all(m.startswith("packing: fast compaction: step 500 of 1000, ") for m in moving), moving
    assert all(" left" in m and m.count("step 500") == 1 for m in moving), moving


# --------------------------------------------------------------------------- killing the job

def _descendants(pid: int) -> set[int]:
    """Pids of every process below ``pid`` (from /proc)."""
    import os

    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry))
    out, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.add(child)
            todo.append(child)
    return out


def _alive(pids: set[int]) -> set[int]:
    import os

    alive = set()
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] != "Z":
                    alive.add(pid)
        except OSError:
            pass
    return alive


def _kill_during_pack(command, tmp_path, target, env):
    """Start ``command``, wait for in.pack's log, SIGTERM the process ``target(child)`` names;
    return the command lines of the processes below the child then, and of those still running 10 s
    later."""
    import os
    import signal
    import subprocess

    child = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 240
        while not list(tmp_path.glob("out/.tmp-dem-*/pack/in.pack.log")) and time.time() < deadline:
            time.sleep(0.5)
        assert list(tmp_path.glob("out/.tmp-dem-*/pack/in.pack.log")), "the DEM did not start"
        time.sleep(0.2)  # the small DEM ends within seconds on a free core: kill it while it packs
        tree = _descendants(child.pid)
        os.kill(target(child, tree), signal.SIGTERM)
        names = {pid: _cmdline(pid) for pid in tree}
        child.wait(timeout=60)
        time.sleep(10)
        return list(names.values()), [names[pid] for pid in _alive(tree)]
    finally:
        if child.poll() is None:
            child.kill()


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _cli_env(**extra):
    from multiscale._subprocess import mpi_free_env

    # without this process's MPI wiring: under pytest-xdist a child mpirun inheriting it never started
    return mpi_free_env({"PYTHONPATH": str(ROOT), "OMPI_ALLOW_RUN_AS_ROOT": "1",
                         "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1", **extra})


def test_sigterm_to_mpirun_during_the_dem_leaves_nothing_running(tmp_path):
    import shutil
    import sys

    from multiscale import pipeline

    s = _small_scene(tmp_path)
    command = [shutil.which("mpirun"), "-n", "2", sys.executable, "-m", "multiscale", "run", str(tmp_path / "small.toml"),
               "--out", str(tmp_path / "out"), "--stages", "dem"]
    tree, left = _kill_during_pack(command, tmp_path, lambda child, tree: child.pid, _cli_env())
    assert sum("multiscale" in c for c in tree) == 2 and not any("liggghts" in c for c in tree)  # in-process
    assert not left, f"still running after SIGTERM to mpirun: {left}"
    # resumable: the next run plans the DEM again (and cleans the killed run's .tmp folder)
    assert [(p.name, p.action) for p in pipeline.plan(s, tmp_path / "out", ["dem"])] == [("dem", "run")]


def test_sigterm_to_the_parent_takes_a_liggghts_subprocess_down(tmp_path):
    """The subprocess engine with a nested ``mpirun -n 2``: killing the Python parent kills mpirun
    (PR_SET_PDEATHSIG) and so both LIGGGHTS ranks."""
    import sys

    _small_scene(tmp_path)
    text = (tmp_path / "small.toml").read_text() + "[run]\ndem_ranks = 2\n"
    (tmp_path / "small.toml").write_text(text)
    command = [sys.executable, "-m", "multiscale", "run", str(tmp_path / "small.toml"), "--out", str(tmp_path / "out"),
               "--stages", "dem"]
    tree, left = _kill_during_pack(command, tmp_path, lambda child, tree: child.pid,
                                   _cli_env(**{liggghts.ENGINE_VARIABLE: "subprocess"}))
    assert sum(c.startswith("/usr/bin/liggghts") for c in tree) == 2, tree
    assert not left, f"still running after SIGTERM to the parent: {left}"


def test_rank_lines_name_run_dem_ranks(caplog):
    """The DEM's rank line names run.dem_ranks whichever way it differs from the job: a serial run's
    hint to use more ranks, and a job of more ranks than the scene gives LIGGGHTS (tiny's 1 under
    mpirun -n 2 said nothing)."""
    from types import SimpleNamespace

    from multiscale.dem import _mpi

    caplog.set_level(logging.INFO, logger="multiscale.dem._mpi")
    assert _mpi.effective_ranks(SimpleNamespace(size=1, rank=0), 1) == 1
    assert "set run.dem_ranks = N in a copy of the scene and start the run as: mpirun -n N" in caplog.text
    caplog.clear()
    assert _mpi.effective_ranks(SimpleNamespace(size=2, rank=0), 1) == 1
    assert "LIGGGHTS runs on 1 of the job's 2 ranks (run.dem_ranks = 1" in caplog.text
    assert "Hint: set run.dem_ranks = 2 in a copy of the scene" in caplog.text
    caplog.clear()
    # fewer ranks than the scene's would be another packing under the same input hash: refused on
    # every rank (a serial run of a dem_ranks = 2 scene once ran LIGGGHTS on 1 rank and filed it as 2)
    for rank in (0, 1):
        with pytest.raises(InputDataError, match=r"run.dem_ranks = 3: this job has 2 rank\(s\).*Hint: start the same "
                                                 r"command as mpirun -n 3 python3 -m multiscale \.\.\., or set "
                                                 r"run.dem_ranks = 2"):
            _mpi.effective_ranks(SimpleNamespace(size=2, rank=rank), 3)
    caplog.clear()
    assert _mpi.effective_ranks(SimpleNamespace(size=2, rank=1), 1) == 1 and not caplog.text  # rank 0 alone
