"""The analysis stages wired into the pipeline: entry points (b) dump and (c) image end to end,
the report's contract, and the pieces the stages are made of."""

import json

import numpy as np
import pytest

from multiscale import DARCY, pipeline, scene
from multiscale.upscale.stage import layer_shape, specimen_field
from multiscale.voxel.image import synthetic_rock

from conftest import ROOT

REGION_KEYS = {"porosity", "euler_mean", "euler_cells", "cheeger_mean", "k_cells", "k_normal_darcy",
               "k_parallel_darcy", "k_arithmetic_darcy", "k_harmonic_darcy", "k_geometric_darcy",
               "k_kozeny_carman_darcy"}


def check_contract(results, regions=("band", "host")):
    """The keys of issue 6's results.json, with finite numbers where they must be."""
    assert {"scene", "snapshots", "band", "timings", "versions", "stage_versions"} <= set(results)
    from multiscale.registry import by_name

    # every stage of the run by the version that made it, the report's own included
    assert results["stage_versions"] == {n: by_name(n).version for n in results["stage_versions"]}
    assert set(results["timings"]) | {"report"} == set(results["stage_versions"])
    for snap in results["snapshots"]:
        assert {"strain", "stress", "stress_ratio", "band", "host", "specimen"} <= set(snap)
        assert set(snap["specimen"]) == {"k_eff_darcy", "floor_limited", "fabric"}
        assert snap["specimen"]["floor_limited"] == [False] * 3
        fabric = snap["specimen"]["fabric"]
        if fabric is not None:  # the band's and the host's slabs tile the specimen's: every contact in one
            parts = [snap[r]["fabric"] for r in ("band", "host")]
            assert sum(f["contacts"] for f in parts) == fabric["contacts"]
            for f in [fabric] + parts:
                assert np.trace(f["tensor"]) == pytest.approx(1.0, abs=1e-12) and 0 <= f["deviator"] <= 1
        for region in regions:
            assert REGION_KEYS <= set(snap[region]), set(snap[region]) ^ REGION_KEYS
            r = snap[region]
            assert 0 < r["porosity"] < 1 and r["k_normal_darcy"] > 0 and r["k_parallel_darcy"] > 0
            assert np.isfinite(np.asarray(r["k_cells"])).all() and np.shape(r["k_cells"])[1:] == (3, 3)
            assert np.shape(r["k_arithmetic_darcy"]) == (3, 3) and len(r["euler_cells"]) == len(r["k_cells"])
            boxes = np.asarray(r["cell_boxes"])  # where each cell lies, in the order of its k
            assert boxes.shape == (r["cells"], 2, 3) and np.allclose(boxes[:, 1] - boxes[:, 0], results["cell_size"])
        k = np.asarray(snap["specimen"]["k_eff_darcy"])
        assert k.shape == (3, 3) and (np.diag(k) > 0).all()


def test_layer_shape_is_near_square():
    assert [layer_shape(n) for n in (1, 2, 4, 6, 9, 7)] == [(1, 1, 1), (2, 1, 1), (2, 2, 1), (3, 2, 1), (3, 3, 1),
                                                             (7, 1, 1)]


def test_specimen_field_puts_band_tensors_in_the_band_layers():
    band_k, host_k = [np.eye(3) * 5.0], [np.eye(3) * 1.0, np.eye(3) * 2.0]
    field, size, inside = specimen_field([0, 0, 0], [0.1, 0.1, 0.2], 0.02, {"center": 0.1, "thickness": 0.05},
                                         band_k, host_k, seed=1)
    assert field.shape == (5, 5, 10, 3, 3) and np.allclose(size, 0.02)
    assert inside.tolist() == [False] * 4 + [True] * 2 + [False] * 4  # centres 0.09, 0.11 within 0.025
    assert np.all(field[:, :, inside, 0, 0] == 5.0) and set(np.unique(field[:, :, ~inside, 0, 0])) == {1.0, 2.0}


@pytest.fixture(scope="module")
def dump_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("dump") / "run"
    sc = scene.load(ROOT / "scenes" / "from_dump.toml")
    return sc, out, pipeline.run(sc, out)


def test_dump_entry_point_end_to_end(dump_run):
    sc, out, steps = dump_run
    assert list(steps) == ["dem", "cells", "topology", "lbm", "upscale", "report"]
    summary = json.loads((out / "dem" / "summary.json").read_text())
    assert summary["source"] == "dump" and summary["d50"] == pytest.approx(0.01, rel=0.05)
    assert not (out / "dem" / "pack").exists()  # no DEM ran
    results = json.loads((out / "report" / "results.json").read_text())
    check_contract(results)
    assert results["band"]["center"] == 0.069 and [s["strain"] for s in results["snapshots"]] == [0.0, 0.12]
    last = results["snapshots"][-1]
    # the sheared packing carries shear: tau / sigma_n of a sand at 12 % strain
    assert 0.3 < last["stress_ratio"] < 0.9 and last["stress"][2][2] < 0
    assert 0.5 < last["band"]["cheeger_mean"] < 10
    # the sheared packing's contact fabric is anisotropic, its major axis near simple shear's compression axis
    fabric = last["band"]["fabric"]
    assert fabric["deviator"] > 2 / np.sqrt(fabric["contacts"]) and 110 < fabric["angle_xz_deg"] < 160, fabric
    # and the strong network (normal force above the mean) carries more of it (Radjai et al. 1998)
    assert fabric["strong"]["deviator"] > 1.5 * fabric["deviator"], fabric
    # the shear stress from normals, normal and tangential forces: each adds to it, and the second-order
    # model, all its products kept, gives the Love-Weber tau/p within 7 % (-1.4 % band, -3.3 % host here;
    # the first-order sum alone +8 to +11 %)
    for region in ("band", "host"):
        sf = last[region]["fabric"]["stress_fabric"]
        parts = [-0.4 * sf["contact"][0][2], -0.4 * sf["normal"][0][2], -0.6 * sf["tangential"][0][2]]
        assert min(parts) > 0 and abs(sf["model"][0][2] / sf["measured"][0][2] - 1) < 0.07, (region, sf)
    # band - host of each tensor, with its paired error over the fabric's tiles
    contrast = last["fabric_band_minus_host"]["stress_fabric"]
    for key in ("measured", "contact", "normal", "tangential", "predicted", "model"):
        np.testing.assert_allclose(contrast["difference"][key], np.subtract(
            last["band"]["fabric"]["stress_fabric"][key], last["host"]["fabric"]["stress_fabric"][key]), atol=1e-12)
        assert np.all(np.asarray(contrast["se"][key]) >= 0) and contrast["se"][key][0][2] > 0, key
    # LBM k against Kozeny-Carman at the same porosity: the same order (factor 3)
    for region in ("band", "host"):
        r = last[region]
        assert 1 / 3 < r["k_normal_darcy"] / r["k_kozeny_carman_darcy"] < 3
        k = np.asarray(r["k_arithmetic_darcy"])
        h = np.asarray(r["k_harmonic_darcy"])
        # Wiener bounds per axis, to 2 %: refine = 1 is coarse (about 1 % low on such fields, see
        # test_upscale's refinement study) and the cells' off-diagonal terms couple the axes
        assert h[2, 2] * 0.98 <= r["k_normal_darcy"] <= k[2, 2] * 1.02
    # the LBM put the walls at the grain surfaces: the cells stage saved their level sets
    from multiscale.voxel.stage import load_cells, load_levels

    assert json.loads((out / "lbm" / "lbm.json").read_text())["walls"] == "interpolated"
    assert results["lbm_walls"] == "interpolated"
    assert "LBM walls at the sub-voxel grain surface" in (out / "report" / "report.md").read_text()
    _, images = load_cells(out / "cells")
    levels = load_levels(out / "cells")
    assert all(np.array_equal(levels[label] <= 0, images[label]) for label in images)
    html = (out / "report" / "report.html").read_text()
    assert "data:image/png;base64," in html and 'src="figures' not in html
    assert "| porosity, first → last snapshot |" in (out / "report" / "report.md").read_text()
    # every figure the report shows has a caption under it
    md = (out / "report" / "report.md").read_text().split("## Figures")[1]
    shown = sorted(p.name for p in (out / "report" / "figures").glob("*.png"))
    assert {"cheeger_12.png", "streamlines_band.png", "evolution.png", "k_vs_porosity.png"} <= set(shown)  # no DEM ran
    assert all(f"![{name}](figures/{name})\n\n`{name}`: " in md for name in shown), md


def test_one_dump_file_of_many_snapshots_reads_the_named_time_steps(dump_run, tmp_path):
    import gzip

    _, out, _ = dump_run
    data = ROOT / "scenes" / "data"
    for kind in ("particles", "contacts"):  # what dump custom and dump local write without * in the name
        with gzip.open(tmp_path / f"all_{kind}.dump.gz", "wt") as f:
            for strain in (0, 12):
                f.write(gzip.open(data / f"sheared_{strain}_{kind}.dump.gz", "rt").read())
    text = (ROOT / "scenes" / "from_dump.toml").read_text()
    for kind in ("particles", "contacts"):
        text = text.replace(f'["data/sheared_0_{kind}.dump.gz", "data/sheared_12_{kind}.dump.gz"]',
                            f'["all_{kind}.dump.gz", "all_{kind}.dump.gz"]')
    (tmp_path / "one_file.toml").write_text(text.replace("strains = [0.0, 0.12]",
                                                         "strains = [0.0, 0.12]\ntimesteps = [13500, 34500]"))
    pipeline.run(scene.load(tmp_path / "one_file.toml"), tmp_path / "run", stages=["dem"])
    for strain in ("0", "12"):
        for name in ("particles.npz", "contacts.npz"):
            a = np.load(out / "dem" / f"snap_{strain}" / name)
            b = np.load(tmp_path / "run" / "dem" / f"snap_{strain}" / name)
            assert set(a) == set(b) and all(np.array_equal(a[k], b[k]) for k in a), (strain, name)
    (tmp_path / "bad.toml").write_text(text.replace("strains = [0.0, 0.12]",
                                                    "strains = [0.0, 0.12]\ntimesteps = [13500, 30000]"))
    with pytest.raises(scene.InputDataError, match=r"no snapshot at time step 30000; the file holds 2 \(time steps "
                                                   r"13500, 34500\)"):
        pipeline.run(scene.load(tmp_path / "bad.toml"), tmp_path / "bad", stages=["dem"])


def test_the_report_beside_the_paper_marks_a_floor_set_band_value(dump_run):
    from multiscale.report.text import FLOOR_NOTE, markdown_report

    _, out, _ = dump_run
    results = json.loads((out / "report" / "results.json").read_text())
    assert FLOOR_NOTE not in markdown_report(results, [], None)  # the dump's cells all percolate
    last = results["snapshots"][-1]
    last["band"]["k_floor_limited"]["fem"] = [False, False, True]  # as if no band path crossed the band
    lines = markdown_report(results, [], None).splitlines()
    normal = next(line for line in lines if line.startswith("| k normal to the band [D], last |"))
    assert f"| ≈0 (≤ {last['band']['k_normal_darcy']:.4g}) |" in normal
    assert next(line for line in lines if line.startswith("| k normal to the band / d50², last |")).split(" | ")[2] == "≈0"
    parallel = next(line for line in lines if line.startswith("| k parallel (shear direction) [D], last |"))
    assert "≈0" not in parallel
    cheeger = next(k for k, line in enumerate(lines) if line.startswith("| Cheeger quotient"))
    assert lines[cheeger + 1: cheeger + 3] == ["", FLOOR_NOTE]  # after the table, not inside it


def test_the_reports_timings_run_in_stage_order_with_their_total(dump_run):
    from multiscale.report.text import markdown_report

    _, out, _ = dump_run
    results = json.loads((out / "report" / "results.json").read_text())
    results["timings"] = {"lbm": 2.0, "cells": 0.25, "dem": 1.0}
    lines = markdown_report(results, [], None).splitlines()
    top = lines.index("## Timings [s]")
    assert lines[top + 4: top + 8] == ["| dem | 1.0 |", "| cells | 0.2 |", "| lbm | 2.0 |", "| total of these | 3.2 |"]


def test_dump_rerun_reuses_every_stage(dump_run):
    sc, out, _ = dump_run
    again = pipeline.run(sc, out)
    assert {v["action"] for v in again.values()} == {"skip"}


def test_topology_compile_jobs_compile_what_a_snapshot_runs(dump_run):
    # the topology stage lets each rank compile one group of kernels and load the other's from the
    # disk cache: a job that compiled another signature than the stage's snapshots (run by the
    # fixture) call would help no rank
    from numba.core.registry import CPUDispatcher

    from multiscale.topology import _kernels, _nerve_kernels
    from multiscale.topology.stage import compile_jobs

    dispatchers = [f for m in (_kernels, _nerve_kernels) for f in vars(m).values() if isinstance(f, CPUDispatcher)]
    used = [set(d.signatures) for d in dispatchers]
    assert sum(map(len, used)) >= 5  # the fixture's snapshots ran the kernels
    jobs = compile_jobs()
    for job in jobs:
        job()
    assert [set(d.signatures) for d in dispatchers] == used
    assert len(jobs) == 2
    # one version of each kernel, callees included: a literal argument (meets(..., 2, ...)) makes
    # numba compile the callee again for Literal[int](2), 1-2 s more on an empty cache
    assert {d.py_func.__name__: len(d.signatures) for d in dispatchers if len(d.signatures) > 1} == {}


def test_dump_without_contacts_has_no_stress_or_cheeger(tmp_path):
    data = {"source": {"kind": "dump", "particles": [str(ROOT / "scenes/data/sheared_12_particles.dump.gz")],
                       "strains": [0.12], "band_center": 0.069, "band_thickness": 0.027},
            "analysis": {"cells_in_band": 1, "cells_in_host": 1, "voxels_per_d50": 6, "host_gap": 0.0,
                         "platen_margin_d50": 1.5}}
    sc = scene.from_dict(data, name="nocontacts")
    pipeline.run(sc, tmp_path / "run", stages=["topology", "report"])
    results = json.loads((tmp_path / "run" / "report" / "results.json").read_text())
    snap = results["snapshots"][0]
    assert snap["stress"] is None and snap["band"]["cheeger_mean"] is None and snap["band"]["euler_mean"] is not None
    assert snap["band"]["fabric"] is None and snap["specimen"]["fabric"] is None  # no contacts, no fabric
    assert snap["band"]["k_cells"] is None  # lbm was not asked for, and did not run
    assert not (tmp_path / "run" / "lbm").exists()


@pytest.fixture(scope="module")
def image_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("image")
    rock = synthetic_rock((32, 32, 32), porosity=0.3, grain_radius=4, seed=2)
    rock.tofile(folder / "rock.raw")
    sc = scene.from_dict({"source": {"kind": "image", "path": str(folder / "rock.raw"), "shape": [32, 32, 32],
                                     "dtype": "uint8", "threshold": 125, "voxel_size": 1e-5, "cell_voxels": 16,
                                     "grain_size": 8e-5},
                          "analysis": {"lbm_tol": 1e-4}}, name="rock")
    return sc, folder / "run", pipeline.run(sc, folder / "run")


def test_a_tiff_calibrated_otherwise_than_the_scene_warns_and_is_recorded(tmp_path, caplog):
    import tifffile

    from multiscale.report.text import _calibration_text

    rock = synthetic_rock((32, 32, 32), porosity=0.3, grain_radius=4, seed=2)
    tifffile.imwrite(tmp_path / "rock.tif", rock.transpose(2, 1, 0), imagej=True, resolution=(1 / 12.0, 1 / 12.0),
                     metadata={"axes": "ZYX", "spacing": 10.0, "unit": "um"})  # 12 x 12 x 10 um
    sc = scene.from_dict({"source": {"kind": "image", "path": str(tmp_path / "rock.tif"), "threshold": 125,
                                     "voxel_size": 1e-5, "cell_voxels": 16, "grain_size": 8e-5}}, name="calibrated")
    with caplog.at_level("WARNING", logger="multiscale"):
        pipeline.run(sc, tmp_path / "run", stages=["cells"])
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    # the geometric mean of the edges, (12 * 12 * 10)^(1/3) um, scales k by its square over (10 um)^2
    assert any("source.voxel_size = 1e-05 m, but rock.tif's own calibration states voxel edges of 1.2e-05 x 1.2e-05 x "
               "1e-05 m" in w and f"k would be {(1.2 * 1.2) ** (2 / 3):.3g} times as large" in w for w in warnings), warnings
    assert any("not cubes" in w for w in warnings), warnings
    cells = json.loads((tmp_path / "run" / "cells" / "cells.json").read_text())
    assert cells["file_voxel_size"] == pytest.approx([1.2e-5, 1.2e-5, 1e-5])
    text = _calibration_text(cells["file_voxel_size"], 1e-5)
    assert "not the scene's voxel_size" in text and "1.28 times as large; its voxels are not cubes" in text
    assert _calibration_text([1e-5, 1.005e-5, None], 1e-5) == (
        " The file's calibration states voxel edges of 1e-05 x 1.005e-05 x (not stated) m (x, y, z), the scene's "
        "voxel_size within 1 %.")
    assert _calibration_text(None, 1e-5) == ""


def test_image_entry_point_runs_no_dem(image_run):
    sc, out, steps = image_run
    assert list(steps) == ["cells", "topology", "lbm", "upscale", "report"]
    results = json.loads((out / "report" / "results.json").read_text())
    snap = results["snapshots"][0]
    assert snap["strain"] is None and snap["band"] is None and snap["host"] is None
    image = snap["image"]
    assert REGION_KEYS <= set(image) and len(image["k_cells"]) == 8
    assert image["porosity"] == pytest.approx(results["image"]["image_porosity"], abs=1e-12)
    assert results["image"]["file_voxel_size"] is None  # a .raw file states no calibration
    k_eff = np.diag(snap["specimen"]["k_eff_darcy"])
    k_cells = np.asarray(image["k_cells"]) / DARCY
    # no-flow upscaling of a 2x2x2 field lies within the cells' extremes, per axis
    for axis in range(3):
        assert k_cells[:, axis, axis].min() <= k_eff[axis] <= k_cells[:, axis, axis].max()
    assert (out / "lbm" / "velocity_cell0.vtk").is_file()
    from dolfinx import io  # the image's FEM field for ParaView, in metres: 2 x 2 x 2 cells of 16 voxels
    from mpi4py import MPI

    with io.XDMFFile(MPI.COMM_SELF, str(out / "upscale" / "specimen.xdmf"), "r") as f:
        corner = f.read_mesh(name="mesh").geometry.x.max(axis=0)
    assert np.allclose(corner, 2 * 16 * 1e-5, rtol=1e-12)
    assert results["k_over_d50_squared"]["image"]["normal"] == pytest.approx(image["k_normal_darcy"] * DARCY / 8e-5**2)


def _image_scene(folder, grey):
    np.save(folder / "rock.npy", grey)
    return scene.from_dict({"source": {"kind": "image", "path": str(folder / "rock.npy"), "threshold": 125,
                                       "voxel_size": 1e-5, "cell_voxels": 16},
                            "analysis": {"lbm_tol": 1e-4, "fem_bc": "no-flow"}}, name="rock")


def test_values_the_impermeable_cells_floor_sets_are_flagged_and_an_impermeable_image_gives_zero(tmp_path):
    from multiscale.report.text import FLOOR_NOTE

    duct = np.full((32, 16, 16), 200, np.uint8)  # two cells along x; one duct along x through both
    duct[:, 6:10, 6:10] = 50
    steps = pipeline.run(_image_scene(tmp_path, duct), tmp_path / "duct")
    assert list(steps) == ["cells", "topology", "lbm", "upscale", "report"]
    results = json.loads((tmp_path / "duct" / "report" / "results.json").read_text())
    snap = results["snapshots"][0]
    k = np.diag(snap["specimen"]["k_eff_darcy"])
    # y and z: no path, the floor (1e-9 of k_xx) is all there is; x: the ducts' k, not the floor's
    assert snap["specimen"]["floor_limited"] == [False, True, True] and k[1] < 1e-8 * k[0]
    assert snap["image"]["k_floor_limited"] == {"fem": [False, True, True], "arithmetic": [False, True, True],
                                                "harmonic": [False, True, True], "geometric": [False, True, True]}
    report = (tmp_path / "duct" / "report" / "report.md").read_text()
    assert f"{k[0]:.4g}, ≈0 (≤ {k[1]:.4g}), ≈0 (≤ {k[2]:.4g})" in report and FLOOR_NOTE in report

    pores = np.full((32, 16, 16), 200, np.uint8)
    pores[::4, ::4, ::4] = 50  # isolated pore voxels: no cell percolates
    pipeline.run(_image_scene(tmp_path, pores), tmp_path / "tight")
    snap = json.loads((tmp_path / "tight" / "report" / "results.json").read_text())["snapshots"][0]
    # the no-flow permeameter's diagonal; its off-diagonal entries are not computed: null
    assert snap["specimen"]["k_eff_darcy"] == [[0.0, None, None], [None, 0.0, None], [None, None, 0.0]]
    assert snap["specimen"]["floor_limited"] == [False] * 3 and snap["image"]["k_harmonic_darcy"] == [[0.0] * 3] * 3
    assert FLOOR_NOTE not in (tmp_path / "tight" / "report" / "report.md").read_text()


@pytest.mark.mpi
def test_image_pipeline_on_all_ranks_matches_serial_lbm(shared_tmp):
    """Under mpirun every rank runs the pipeline; LBM cells spread over ranks, FEM distributed."""
    from mpi4py import MPI

    from multiscale import lbm
    from multiscale.voxel.image import tile_cells

    from conftest import assert_collective

    comm = MPI.COMM_WORLD
    rock = synthetic_rock((32, 32, 16), porosity=0.3, grain_radius=4, seed=5)
    if comm.rank == 0:
        np.save(shared_tmp / "rock.npy", rock)
    comm.barrier()
    sc = scene.from_dict({"source": {"kind": "image", "path": str(shared_tmp / "rock.npy"), "threshold": 125,
                                     "voxel_size": 1e-5, "cell_voxels": 16}, "analysis": {"lbm_tol": 1e-4}},
                         name="rock")
    steps = pipeline.run(sc, shared_tmp / "run", comm=comm)
    assert_collective(list(steps) == ["cells", "topology", "lbm", "upscale", "report"], "stages")
    results = json.loads((shared_tmp / "run" / "report" / "results.json").read_text())
    cells = results["snapshots"][0]["image"]["k_cells"]
    _, images = tile_cells(rock > 125, 16)
    serial = lbm.permeability(images[1], 1e-5, tol=1e-4, tau=sc.analysis.lbm_tau)
    assert_collective(np.allclose(cells[1], serial.k_sym, rtol=1e-12, atol=0), "cell 1 (rank 1's) as in serial")


def test_cheeger_sizes_are_resolved_against_the_boxes_standard_errors():
    from multiscale.report.text import _below_host, _resolved_sizes

    row = lambda band, host, se: {"band_mean": band, "host_mean": host, "band_below_host": band < host,  # noqa: E731
                                  "band_se": se, "host_se": se}
    # the difference's 95 % interval: 1.96 sqrt(2) se = 0.277 for se = 0.1
    assert _below_host(row(0.70, 1.00, 0.1)) == "yes, beyond 95 % (resolved)"
    assert _below_host(row(0.80, 1.00, 0.1)) == "yes, within 95 % (not resolved)"
    assert _below_host(row(1.00, 0.80, 0.1)) == "no, within 95 % (not resolved)"
    assert _below_host(row(0.80, 1.00, None)) == "yes"
    # a band above the host beyond the interval is not a size where it lies below
    rows = [row(0.70, 1.00, 0.1), row(0.80, 1.00, 0.1), row(1.30, 1.00, 0.1)]
    assert _resolved_sizes(rows) == ", 1 beyond the sampling's 95 % interval"
    assert _resolved_sizes([row(0.7, 1.0, None)]) == ""


def test_cheeger_sizes_are_resolved_against_the_tiles_t_interval_where_recorded():
    from multiscale.report.text import _below_host, _quotient, _resolved_sizes

    def row(band, host, se, tiles):
        return {"band_mean": band, "host_mean": host, "band_below_host": band < host, "band_se": 0.001,
                "host_se": 0.001, "band_se_tiles": se, "host_se_tiles": se, "band_minus_host_se_tiles": se,
                "tiles": tiles}

    # 0.25 = 2.5 standard errors of 0.1: beyond 1.96, within t(0.975, 3) = 3.18 of four tiles, beyond
    # t(0.975, 99) = 1.98 of a hundred; the sampling's tiny errors are not what is judged on
    assert _below_host(row(0.75, 1.00, 0.1, 4)) == "yes, within 95 % (not resolved)"
    assert _below_host(row(0.75, 1.00, 0.1, 100)) == "yes, beyond 95 % (resolved)"
    assert _quotient(row(0.75, 1.00, 0.1, 4), "band") == "0.75 ± 0.32"
    # a region's own interval over the tiles it has boxes in (topology 0.4.7 on): t(0.975, 2) = 4.30 of 3
    assert _quotient({**row(0.75, 1.00, 0.1, 4), "band_tiles": 3}, "band") == "0.75 ± 0.43"
    assert _resolved_sizes([row(0.75, 1.00, 0.1, 100), row(0.75, 1.00, 0.1, 4)]) == \
        ", 1 beyond the tiles' 95 % interval"


def test_the_cheeger_below_one_claim_is_judged_where_the_band_holds_its_boxes():
    """The host's mean at the largest boxes; the band's there unless those are wider than the band,
    then at the largest side within it, open where neither region is below 1 at that side (a box
    size too small for any network), failed where only the band is not."""
    from multiscale.report.text import claim_verdicts

    def verdict(thickness_d50, rows):
        by_size = [{"edge_d50": e, "band_mean": b, "host_mean": h, "band_below_host": None not in (b, h) and b < h}
                   for e, b, h in rows]
        results = {"snapshots": [{"band": {"porosity": 0.4}, "host": {"porosity": 0.35}}], "d50": 0.01,
                   "band": {"thickness": thickness_d50 * 0.01}, "cheeger": {"by_size": by_size,
                                                                        "band_below_host_at_every_size": True}}
        return claim_verdicts(results)["cheeger_below_1"]

    sizes = [(4, 1.40, 1.45), (7, 0.83, 0.92), (8, 0.74, 0.75)]
    assert verdict(9.0, sizes) == (True, "")  # the largest boxes fit in the band
    ok, text = verdict(7.3, sizes)  # the paper scene's: 7 d50 within its 7.3-d50 band
    assert ok is True and "side 7 d50, the largest within the band's 7.3 d50: band 0.830, host 0.920" in text
    ok, text = verdict(4.6, sizes)  # tiny's and the demo's: 1.4 in band and host alike at 4 d50
    assert ok is None and text.endswith("neither below 1 at that size, open")
    assert verdict(4.6, [(4, 1.40, 0.95), (8, 0.74, 0.75)])[0] is False  # the host below 1 there, the band not
    assert verdict(7.3, [(7, 0.83, 0.92), (8, 0.74, 1.02)])[0] is False  # the host above 1 at its largest
    assert verdict(0.5, sizes) == (None, "; no box side within the band's 0.5 d50: open")
    # a size without samples (its mean None) leaves its part open, it does not raise
    assert verdict(7.3, [(7, None, 0.92), (8, 0.74, 0.75)]) == (None, "; side 7 d50, the largest within the band's "
                                                                "7.3 d50: band –, host 0.920: neither below 1 at "
                                                                "that size, open")
    assert verdict(9.0, [(8, 0.74, None)])[0] is None and verdict(9.0, [(8, 1.2, None)])[0] is False


def test_band_checks_pass_and_fail_on_the_numbers():
    from multiscale.report.text import checks

    def snap(pb, ph, kb, kh):
        region = lambda p, k: {"porosity": p, "k_normal_darcy": k, "k_parallel_darcy": k * 0.9}  # noqa: E731
        return {"band": region(pb, kb), "host": region(ph, kh)}

    good = {"snapshots": [snap(0.33, 0.32, 500, 450), snap(0.38, 0.33, 900, 480)]}
    assert [ok for _, ok, _ in checks(good)] == [True, True, True, True]
    bad = {"snapshots": [snap(0.33, 0.32, 500, 450), snap(0.34, 0.36, 400, 480)]}
    verdicts = checks(bad)
    assert [ok for _, ok, _ in verdicts] == [False, False, True, True]
    assert "porosity change band +0.0100, host +0.0400" in verdicts[0][2]


def test_band_checks_weigh_the_cells_scatter():
    """A band-vs-host difference within the 95 % Welch interval of the cells is not resolved (None,
    "NOT RESOLVED" in the report); the same means from tight cells pass. χ's claims are checked too."""
    from multiscale.report.text import checks

    def region(porosities, k, chi):
        cells = [np.diag([k * f, k, k * f]) * DARCY for f in (1.0, 1.0)]
        return {"porosity": float(np.mean(porosities)), "porosity_cells": porosities, "k_normal_darcy": k * 1.0,
                "k_parallel_darcy": k * 1.0, "k_cells": [c.tolist() for c in cells], "euler_mean": chi}

    def run(spread):
        first = {"band": region([0.33, 0.33], 500, -40), "host": region([0.32, 0.32], 450, -40)}
        last = {"band": region([0.38 - spread, 0.38 + spread], 900, -30),
                "host": region([0.33 + spread, 0.33 - spread], 480, -45)}
        return {what.split(" (")[0]: ok for what, ok, _ in checks({"snapshots": [first, last]})}

    tight, loose = run(0.0), run(0.05)
    assert tight["the band dilates more than the host"] is True
    assert loose["the band dilates more than the host"] is None  # +0.04 against ± 0.14
    assert tight["χ rises with strain in the band"] and tight["χ falls with strain in the host"]


def test_chi_claims_are_judged_on_the_cells_paired_change_voxel_and_exact():
    from scipy.stats import t

    from multiscale.report.text import checks

    def region(voxel, exact):
        return {"porosity": 0.35, "k_normal_darcy": None, "euler_mean": float(np.mean(voxel)), "euler_cells": voxel,
                "euler_exact_mean": float(np.mean(exact)), "euler_exact_cells": exact}

    # band: voxel chi +10, +30, +20 (mean +20, half-width t(0.975, 2) 10 / sqrt(3) = 24.8: not resolved);
    # exact +20 +- 0 in every cell; host: voxel -5 each (a resolved fall), exact +10, +12, +14 (a resolved rise)
    first = {"band": region([-100.0, -100.0, -100.0], [-50.0] * 3), "host": region([-100.0] * 3, [-50.0] * 3)}
    last = {"band": region([-90.0, -70.0, -80.0], [-30.0] * 3), "host": region([-105.0] * 3, [-40.0, -38.0, -36.0])}
    rows = {what: (ok, measured) for what, ok, measured in checks({"snapshots": [first, last]})}
    voxel = {w.split(" (")[0]: v for w, v in rows.items() if "voxel χ" in w}
    exact = {w.split(" (")[0]: v for w, v in rows.items() if "exact χ" in w}
    half = t.ppf(0.975, 2) * 10 / np.sqrt(3)
    assert voxel["χ rises with strain in the band"] == (None, f"-100 → -80; cells +20 ± {half:.2g} (95 % t interval "
                                                        "of the paired change, 3 cells), not resolved")
    assert voxel["χ falls with strain in the host"][0] is True
    assert exact["χ rises with strain in the band"][0] is True
    assert exact["χ falls with strain in the host"][0] is False


def test_the_stress_fabric_table_gives_band_minus_host_with_its_paired_interval():
    from multiscale.report.text import _stress_fabric_lines

    def tensor(xz):
        return [[0.0, 0.0, xz], [0.0, 0.0, 0.0], [xz, 0.0, 0.0]]

    def fabric(tangential):
        sf = {"contact": tensor(-0.45), "normal": tensor(-0.5), "tangential": tensor(tangential),
              "measured": tensor(-0.4), "predicted": tensor(-0.38 + 0.6 * tangential), "model": tensor(-0.41)}
        return {"deviator": 0.15, "deviator_se": 0.002, "contacts": 30000, "tiles": 9, "stress_fabric": sf}

    keys = ("measured", "contact", "normal", "tangential", "predicted", "model")  # the table's order
    contrast = {"difference": {k: tensor(-0.01 * (i + 1)) for i, k in enumerate(keys)},
                "se": {k: tensor(0.001 * (i + 1)) for i, k in enumerate(keys)}}
    snaps = [{"strain": 0.12, "band": {"fabric": fabric(-0.2)}, "host": {"fabric": fabric(-0.1)},
              "fabric_band_minus_host": {"difference": 0.0, "se": 0.002, "tiles": 9, "stress_fabric": contrast}}]
    rows = {line.split(" | ")[1]: line.split(" | ")[2:] for line in _stress_fabric_lines(snaps) if line.startswith("| 12 %")}
    assert rows["band"][:4] == ["0.400", "0.180", "0.200", "0.120"]
    # -xz times each share's factor, on its error too; t(0.975, 8) = 2.306 of the 9 tiles
    t = 2.306
    assert rows["band − host"] == [f"+{0.01 * f * (i + 1):.3f} ± {t * 0.001 * f * (i + 1):.3f}"
                                   for i, f in enumerate((1, 0.4, 0.4, 0.6, 1, 1))][:5] + [f"+0.060 ± {t * 0.006:.3f} |"]


def test_the_fabric_table_shows_a_slab_without_a_fabric_as_a_dash():
    from multiscale.report.text import _fabric_lines

    def fabric(d):
        return {"deviator": d, "deviator_se": 0.002, "contacts": 30000, "tiles": 9, "angle_xz_deg": 140.0,
                "coordination": 4.5, "strong": None}

    snaps = [{"strain": 0.02, "band": {"fabric": fabric(0.13)}, "host": {"fabric": fabric(0.12)},
              "fabric_band_minus_host": {"difference": 0.01, "se": 0.002, "tiles": 9}},
             {"strain": 0.06, "band": {"fabric": None}, "host": {"fabric": fabric(0.15)}},
             {"strain": 0.12, "band": {"fabric": fabric(0.16)}, "host": {"fabric": fabric(0.14)},
              "fabric_band_minus_host": {"difference": 0.02, "se": 0.002, "tiles": 9}}]
    rows = [line for line in _fabric_lines({"snapshots": snaps}) if line.startswith("| ") and "%" in line[:9]]
    assert [r.split(" | ")[0] for r in rows] == ["| 2 %", "| 6 %", "| 12 %"]
    # t(0.975, 8) = 2.306 of 9 tiles: 0.002 -> 0.005
    assert rows[1].split(" | ")[1:5] == ["–", "0.150 ± 0.005", "–", "– / 140"]
    assert rows[2].split(" | ")[3] == "+0.020 ± 0.005"


#: The from_dump scene's numbers (scenes/data, no DEM: deterministic), measured on 2026-12-25 with the code
#: of the commit that added them. Exact ones: voxel counts, chi, the Cheeger sampling (seeded), the contacts' stress and
#: fabric, read from the same dumps by the same code. The LBM's and FEM's k: the LBM stops at lbm_tol =
#: 1e-4 of its own estimate, so another CPU's rounding (fastmath) can move k by about that; a change of
#: method moves it further. Change these only with a method, saying why.
GOLDEN_EXACT = {
    ('0', 'stress_ratio'): -0.013876836530086247,
    ('0', 'band.porosity'): 0.3358154296875,
    ('0', 'band.euler_mean'): -24.0,
    ('0', 'band.euler_exact_mean'): -28.0,
    ('0', 'band.cheeger_mean'): 2.644821903483006,
    ('0', 'band.fabric.deviator'): 0.01726096519860376,
    ('0', 'host.porosity'): 0.3348388671875,
    ('0', 'host.euler_mean'): -26.5,
    ('0', 'host.euler_exact_mean'): -32.5,
    ('0', 'host.cheeger_mean'): 2.417131630878897,
    ('0', 'host.fabric.deviator'): 0.013755421518370614,
    ('12', 'stress_ratio'): 0.5933189074753832,
    ('12', 'band.porosity'): 0.3577880859375,
    ('12', 'band.euler_mean'): -22.0,
    ('12', 'band.euler_exact_mean'): -20.5,
    ('12', 'band.cheeger_mean'): 1.8620391210298144,
    ('12', 'band.fabric.deviator'): 0.14754252357553554,
    ('12', 'host.porosity'): 0.380126953125,
    ('12', 'host.euler_mean'): -21.0,
    ('12', 'host.euler_exact_mean'): -20.0,
    ('12', 'host.cheeger_mean'): 1.7641000675687681,
    ('12', 'host.fabric.deviator'): 0.16422074024607028,
}
GOLDEN_K = {
    ('0', 'band.k_normal_darcy'): 40849.047154786604,
    ('0', 'band.k_parallel_darcy'): 40738.57392812641,
    ('0', 'host.k_normal_darcy'): 48568.39986187453,
    ('0', 'host.k_parallel_darcy'): 31347.96411731927,
    ('0', 'specimen.k_eff_darcy.xx'): 33156.38612897775,
    ('0', 'specimen.k_eff_darcy.yy'): 47094.75010001299,
    ('0', 'specimen.k_eff_darcy.zz'): 47157.21365518448,
    ('12', 'band.k_normal_darcy'): 54206.69975120825,
    ('12', 'band.k_parallel_darcy'): 62377.53924521319,
    ('12', 'host.k_normal_darcy'): 84268.2510103222,
    ('12', 'host.k_parallel_darcy'): 65397.11327596076,
    ('12', 'specimen.k_eff_darcy.xx'): 66254.20925196842,
    ('12', 'specimen.k_eff_darcy.yy'): 73906.22413650337,
    ('12', 'specimen.k_eff_darcy.zz'): 73644.86741344901,
}


def _golden_value(snapshot: dict, path: str):
    """The value at ``path`` (keys joined by dots; ``xx``, ``yy``, ``zz`` a tensor's diagonal entry)."""
    axes, value = {"xx": 0, "yy": 1, "zz": 2}, snapshot
    for part in path.split("."):
        value = value[axes[part]][axes[part]] if part in axes else value[part]
    return value


def test_the_dump_scenes_numbers_are_pinned(dump_run):
    """A regression test of every stage's numbers on the one scene that runs no DEM: a change of a kernel,
    the voxeliser, the topology or the FEM that moves a result fails here, whatever the stage versions say."""
    _, out, _ = dump_run
    snaps = {f"{100 * s['strain']:g}": s for s in json.loads((out / "report" / "results.json").read_text())["snapshots"]}
    for (label, path), value in GOLDEN_EXACT.items():
        assert _golden_value(snaps[label], path) == pytest.approx(value, rel=1e-9, abs=1e-12), (label, path)
    for (label, path), value in GOLDEN_K.items():
        assert _golden_value(snaps[label], path) == pytest.approx(value, rel=2e-4), (label, path)
