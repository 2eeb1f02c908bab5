"""The bad-input sweep as a table: every case ends in one line naming the file or key, with exit 2.

Each row builds its files in a temporary folder and runs the command line in this process
(``multiscale.cli.main``); the row gives the exit code and the words the one error line must
hold. No row may run the DEM: the checks that concern a DEM scene fire when the scene is
loaded, and a fixture makes the DEM fail loudly should one slip through. Dump rows use dumps of
a dozen grains (the ``dem`` stage of a dump scene only reads them); image rows 16^3 images.
"""

from __future__ import annotations

import gzip
import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
import tifffile

from conftest import ROOT
from multiscale import cli, pipeline, scene

TINY = (ROOT / "scenes" / "tiny.toml").read_text()


@pytest.fixture(autouse=True)
def _no_dem_and_own_logging(monkeypatch, tmp_path):
    """No row may start LIGGGHTS; the CLI's logging set-up is undone after each row; digests are cached
    in the row's own folder."""
    import multiscale.dem.stage as dem_stage

    def refuse(*args, **kwargs):
        raise AssertionError("the DEM ran: this check should have fired before it")

    monkeypatch.setattr(dem_stage, "run_dem", refuse)
    monkeypatch.setenv("MULTISCALE_CACHE_DIR", str(tmp_path / "cache"))
    logger = logging.getLogger("multiscale")
    saved = (logger.handlers[:], logger.level, logger.propagate)
    yield
    logger.handlers[:], logger.level, logger.propagate = saved[0], saved[1], saved[2]


def run_cli(argv: list[str], capsys) -> tuple[int, str]:
    """Exit code and the error line of ``python3 -m multiscale ARGV`` run in this process."""
    code = cli.main([str(a) for a in argv])
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert "Traceback" not in err, err
    assert len(errors) == 1, f"expected one error line, got:\n{err}"
    return code, errors[0]


# --------------------------------------------------------------------------- builders


def tiny(tmp: Path, *edits: tuple[str, str], prefix: str = "") -> list:
    """``run`` of tiny.toml with text replacements (each must apply)."""
    text = TINY
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new)
    (tmp / "s.toml").write_text(prefix + text)
    return ["run", tmp / "s.toml", "--out", tmp / "run"]


def dump_text(rows, *, box: bool = True, count: int | None = None, columns: str = "id type x y z radius") -> str:
    text = f"ITEM: TIMESTEP\n100\nITEM: NUMBER OF ATOMS\n{len(rows) if count is None else count}\n"
    if box:
        text += "ITEM: BOX BOUNDS pp pp ff\n0 1\n0 1\n0 2\n"
    return text + f"ITEM: ATOMS {columns}\n" + "".join(" ".join(str(v) for v in r) + "\n" for r in rows)


#: Twelve grains in a 1 x 1 x 2 box, centres from z = 0.2 to 1.3.
GRAINS = [(i + 1, 1, 0.08 * i, 0.5, 0.2 + 0.1 * i, 0.05) for i in range(12)]


def contact_text(rows, columns: int = 12) -> str:
    head = ("ITEM: TIMESTEP\n100\nITEM: NUMBER OF ENTRIES\n%d\nITEM: BOX BOUNDS pp pp ff\n0 1\n0 1\n0 2\n"
            "ITEM: ENTRIES " % len(rows))
    return head + " ".join(f"c_pairs[{k + 1}]" for k in range(columns)) + "\n" + \
        "".join(" ".join(str(v) for v in r[:columns]) + "\n" for r in rows)


def contact_row(a: int, b: int) -> tuple:
    ga, gb = GRAINS[a - 1], GRAINS[b - 1]
    return (*ga[2:5], *gb[2:5], a, b, 0, 0.0, 0.0, -1.0)


def dump_scene(tmp: Path, particles: str | bytes | None = None, *, name: str = "p.dump", contacts: str | None = None,
               source: str = "", keys: dict | None = None, cells: tuple = (1, 1)) -> list:
    """``run`` of a dump scene reading ``name`` (written from ``particles`` unless None)."""
    if particles is not None:
        path = tmp / name
        path.write_bytes(particles if isinstance(particles, bytes) else particles.encode())
    lines = {"kind": '"dump"', "particles": f'["{name}"]', "strains": "[0.12]", "band_center": "0.7",
             "band_thickness": "0.3", **(keys or {})}
    if contacts is not None:
        (tmp / "c.dump").write_text(contacts)
        lines["contacts"] = '["c.dump"]'
    text = "[source]\n" + "".join(f"{k} = {v}\n" for k, v in lines.items()) + source
    (tmp / "s.toml").write_text(text + f"[analysis]\ncells_in_band = {cells[0]}\ncells_in_host = {cells[1]}\n")
    return ["run", tmp / "s.toml", "--out", tmp / "run"]


def appended(argv: list, text: str) -> list:
    """``argv`` of a dump or image scene with ``text`` added to its scene file's last section, [analysis]."""
    with open(argv[1], "a") as f:
        f.write(text)
    return argv


GREY = np.where(np.random.default_rng(5).random((16, 16, 16)) < 0.3, 50, 200).astype(np.uint8)


def image_scene(tmp: Path, image=None, *, name: str = "rock.npy", keys: dict | None = None,
                analysis: str = "", extra: list | None = None) -> list:
    """``run`` of an image scene; ``image`` is saved as .npy, written raw (.raw) or as bytes."""
    path = tmp / name
    if isinstance(image, bytes):
        path.write_bytes(image)
    elif image is not None and name.endswith(".raw"):
        image.tofile(path)
    elif image is not None:
        np.save(path, image, allow_pickle=image.dtype == object)
    lines = {"kind": '"image"', "path": f'"{name}"', "threshold": "125", "voxel_size": "1e-5",
             "cell_voxels": "8", "max_cells": "1", **(keys or {})}
    (tmp / "s.toml").write_text("[source]\n" + "".join(f"{k} = {v}\n" for k, v in lines.items()) +
                                "[analysis]\nlbm_tol = 1e-3\n" + analysis)
    return ["run", tmp / "s.toml", "--out", tmp / "run", *(extra or [])]


def slice_folder(tmp: Path, pages: list) -> list:
    """``run`` of an image scene reading the folder ``ct`` of one TIFF slice per page."""
    (tmp / "ct").mkdir()
    for k, page in enumerate(pages):
        tifffile.imwrite(tmp / "ct" / f"z{k}.tif", page)
    return image_scene(tmp, name="ct")


def with_nan(count_block: int = 4, value=np.nan):
    image = GREY.astype(np.float32)
    image[:count_block, :count_block, :count_block] = value
    return image


def truncated_gz(tmp: Path) -> bytes:
    return gzip.compress(dump_text(GRAINS).encode())[:-30]


def corrupt_gz() -> bytes:
    """A gzip file whose CRC no longer matches its data (the last byte of the data's CRC flipped)."""
    data = bytearray(gzip.compress(dump_text(GRAINS).encode()))
    data[-5] ^= 0xFF
    return bytes(data)


# --------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class Case:
    id: str
    build: Callable[[Path], list]
    words: tuple[str, ...]
    code: int = 2


CASES = [
    # ---- scene files and the command line
    Case("scene-missing", lambda t: ["run", t / "missing.toml"], ("missing.toml", "not found", "Hint")),
    Case("scene-name-misspelt", lambda t: ["run", "tinyy", "--out", t / "run"],
         ("scene file 'tinyy' not found", "Hint: did you mean 'tiny'? a shipped scene is named without a folder")),
    Case("scene-is-a-directory", lambda t: ["run", t], ("is a directory, not a file", "Hint")),
    Case("scene-invalid-toml", lambda t: tiny(t, ("friction = 0.5", "friction = = 0.5")),
         ("not valid TOML", "line ", "Hint")),
    Case("top-level-key", lambda t: tiny(t, prefix="friction = 0.4\n"),
         ("friction = 0.4", "a key outside any section", "[specimen]", "it belongs under [material]", "Hint")),
    Case("top-level-typo-key", lambda t: tiny(t, prefix="frction = 0.4\n"),
         ("frction = 0.4", "outside any section", "[material] ('friction'?)")),
    Case("unknown-section", lambda t: tiny(t, ("[analysis]", "[analysys]")),
         ("[analysys]", "unknown section", "did you mean 'analysis'")),
    Case("unknown-key", lambda t: tiny(t, ("cells_in_band = 2", "cells_in_bnd = 2")),
         ("analysis.cells_in_bnd", "did you mean 'cells_in_band'")),
    Case("cells-in-band-1000", lambda t: tiny(t, ("cells_in_band = 2", "cells_in_band = 1000")),
         ("analysis.cells_in_band = 1000", "allowed at most 16", "before the DEM runs", "Hint")),
    Case("cells-in-host-1000", lambda t: tiny(t, ("cells_in_host = 2", "cells_in_host = 1000")),
         ("analysis.cells_in_host = 1000", "allowed at most", "platen_margin_d50", "Hint")),
    Case("cells-both-0", lambda t: tiny(t, ("cells_in_band = 2", "cells_in_band = 0"),
                                        ("cells_in_host = 2", "cells_in_host = 0")),
         ("analysis.cells_in_band = 0", "a value >= 1", "Hint")),
    Case("cells-in-band-0", lambda t: tiny(t, ("cells_in_band = 2", "cells_in_band = 0")),
         ("analysis.cells_in_band = 0", ">= 1", "band and host")),
    Case("cells-in-host-0", lambda t: tiny(t, ("cells_in_host = 2", "cells_in_host = 0")),
         ("analysis.cells_in_host = 0", ">= 1", "band and host")),
    Case("cells-negative", lambda t: tiny(t, ("cells_in_host = 2", "cells_in_host = -3")),
         ("analysis.cells_in_host = -3", ">= 1")),
    Case("nan-value", lambda t: tiny(t, ("friction = 0.5", "friction = nan")),
         ("material.friction = nan", "must be finite", "Hint")),
    Case("inf-value", lambda t: tiny(t, ("normal_stress = 1e5", "normal_stress = inf")),
         ("loading.normal_stress = inf", "must be finite")),
    Case("negative-d50", lambda t: tiny(t, ("d50 = 0.01", "d50 = -0.01")), ("specimen.d50 = -0.01", ">= 1e-07", "Hint")),
    Case("wrong-type", lambda t: tiny(t, ("grains = 1500", 'grains = "many"')),
         ("specimen.grains = 'many'", "expected an integer")),
    Case("cell-larger-than-specimen", lambda t: tiny(t, ("cell_size_d50 = 2.0", "cell_size_d50 = 20.0")),
         ("analysis.cell_size_d50 = 20.0", "not smaller than the specimen")),
    Case("rate-and-inertial-number", lambda t: tiny(t, ("inertial_number = 1e-3", "inertial_number = 1e-3\n"
                                                                                   "strain_rate = 0.5")),
         ("loading.strain_rate", "give only one")),
    Case("shear-too-fast-for-a-segment", lambda t: tiny(t, ("inertial_number = 1e-3", "inertial_number = 0.5")),
         ("loading.inertial_number = 0.5", "would take 21 time steps", "Allowed: at most 0.0207", "Hint")),
    Case("dem-ranks-above-the-job", lambda t: tiny(t, ("dem_ranks = 1", "dem_ranks = 2")),
         ("run.dem_ranks = 2: this job has 1 rank(s)", "another packing", "Hint: start the same command as mpirun -n 2")),
    Case("empty-run-stages", lambda t: tiny(t, ("dem_ranks = 1", "dem_ranks = 1\nstages = []")),
         ("run.stages = []", "at least one stage")),
    Case("stages-empty-string", lambda t: tiny(t) + ["--stages", ""],
         ("--stages ''", "names no stage", "allowed: comma-separated names from dem,cells", "Hint")),
    Case("stages-only-commas", lambda t: tiny(t) + ["--stages", " , "], ("names no stage",)),
    Case("stages-empty-name", lambda t: tiny(t) + ["--stages", "dem,,cells"], ("holds an empty name",)),
    Case("stages-unknown", lambda t: tiny(t) + ["--stages", "dem,lmb"], ("unknown stage 'lmb'", "allowed")),
    # ---- LIGGGHTS dumps (source.kind = "dump")
    Case("dump-missing", lambda t: dump_scene(t), ("source.particles: file 'p.dump' not found", "Hint")),
    Case("dump-is-a-directory", lambda t: (t / "p.dump").mkdir() or dump_scene(t),
         ("source.particles: 'p.dump' is a directory", "not a file", "Hint")),
    Case("dump-gz-truncated", lambda t: dump_scene(t, truncated_gz(t), name="p.dump.gz"),
         ("source.particles[0] = 'p.dump.gz'", "p.dump.gz: the gzip file is truncated", "Hint")),
    Case("dump-gz-corrupt", lambda t: dump_scene(t, corrupt_gz(), name="p.dump.gz"),
         ("source.particles[0] = 'p.dump.gz'", "corrupt gzip data", "Hint")),
    Case("dump-gz-not-gzip", lambda t: dump_scene(t, dump_text(GRAINS), name="p.dump.gz"),
         ("source.particles[0] = 'p.dump.gz'", "not a valid gzip file", "Hint")),
    Case("dump-no-box-bounds", lambda t: dump_scene(t, dump_text(GRAINS, box=False)),
         ("source.particles[0] = 'p.dump'", "no 'ITEM: BOX BOUNDS' section", "Hint")),
    Case("dump-zero-atoms", lambda t: dump_scene(t, dump_text([])),
         ("source.particles[0]", "holds no grains", "NUMBER OF ATOMS' is 0")),
    Case("dump-duplicate-ids", lambda t: dump_scene(t, dump_text(GRAINS + [GRAINS[3]])),
         ("source.particles[0] = 'p.dump'", "repeated atom ids", "[4]")),
    Case("dump-duplicate-ids-with-contacts",
         lambda t: dump_scene(t, dump_text(GRAINS + [GRAINS[3]]), contacts=contact_text([contact_row(1, 2)])),
         ("source.particles[0] = 'p.dump'", "repeated atom ids")),
    Case("dump-negative-ids", lambda t: dump_scene(t, dump_text([(-5, *GRAINS[0][1:])] + GRAINS[1:])),
         ("source.particles[0]", "atom ids must be >= 1", "-5")),
    Case("dump-zero-id", lambda t: dump_scene(t, dump_text([(0, *GRAINS[0][1:])] + GRAINS[1:])),
         ("atom ids must be >= 1",)),
    Case("dump-fractional-id", lambda t: dump_scene(t, dump_text([(1.5, *GRAINS[0][1:])] + GRAINS[1:])),
         ("atom ids must be whole numbers", "1.5")),
    Case("dump-nan-coordinate", lambda t: dump_scene(t, dump_text([(1, 1, "nan", 0.5, 0.2, 0.05)] + GRAINS[1:])),
         ("source.particles[0]", "1 of 12 rows hold NaN or infinite values")),
    Case("dump-not-numbers", lambda t: dump_scene(t, dump_text([(1, 1, "abc", 0.5, 0.2, 0.05)] + GRAINS[1:])),
         ("source.particles[0]", "not all numbers", "'abc'")),
    Case("dump-zero-radius", lambda t: dump_scene(t, dump_text([(1, 1, 0.1, 0.5, 0.2, 0.0)] + GRAINS[1:])),
         ("source.particles[0]", "1 radii are <= 0")),
    Case("dump-no-radius-column", lambda t: dump_scene(t, dump_text([g[:5] for g in GRAINS],
                                                                    columns="id type x y z")),
         ("source.particles[0]", "columns ['radius'] missing")),
    Case("dump-fewer-rows", lambda t: dump_scene(t, dump_text(GRAINS, count=20)),
         ("source.particles[0]", "says 20 rows, the file ends after 12")),
    Case("dump-not-a-dump", lambda t: dump_scene(t, "x y z radius\n0 0 0 1\n"),
         ("source.particles[0]", "not a LIGGGHTS dump", "ITEM: TIMESTEP")),
    Case("dump-empty-file", lambda t: dump_scene(t, ""), ("source.particles[0]", "the file is empty")),
    Case("dump-band-center-5", lambda t: dump_scene(t, dump_text(GRAINS), keys={"band_center": "5.0"}),
         ("source.band_center = 5.0", "outside the specimen", "z = 0.2 .. 1.3", "Hint")),
    Case("dump-band-center-negative", lambda t: dump_scene(t, dump_text(GRAINS), keys={"band_center": "-0.5"}),
         ("source.band_center = -0.5", "outside the specimen")),
    Case("dump-band-too-thick", lambda t: dump_scene(t, dump_text(GRAINS), keys={"band_thickness": "4.0"}),
         ("source.band_thickness = 4.0", "not thinner than the specimen", "Hint")),
    Case("dump-cells-in-band-1000", lambda t: dump_scene(t, dump_text(GRAINS), cells=(1000, 1)),
         ("analysis.cells_in_band = 1000", "only 25 cells", "fit side by side in the band", "Hint")),
    Case("dump-band-thickness-0", lambda t: dump_scene(t, dump_text(GRAINS), keys={"band_thickness": "0.0"}),
         ("source.band_thickness = 0.0", "> 0")),
    Case("contacts-absent-grains",
         lambda t: dump_scene(t, dump_text(GRAINS), contacts=contact_text([contact_row(1, 2), (*contact_row(1, 2)[:6],
                                                                                                1, 99, 0, 0, 0, 1)])),
         ("source.contacts[0] = 'c.dump'", "name grains that are not in the particle dump", "id 99")),
    Case("contacts-11-columns", lambda t: dump_scene(t, dump_text(GRAINS), contacts=contact_text([contact_row(1, 2)],
                                                                                                    columns=11)),
         ("source.contacts[0]", "needs 12 columns")),
    Case("contacts-none", lambda t: dump_scene(t, dump_text(GRAINS), contacts=contact_text([])),
         ("source.contacts[0]", "holds no contacts", "leave source.contacts out")),
    # a lost atom's row: the specimen had been 1e30 m tall, its cells beyond any count (exit 1, later)
    Case("dump-grain-far-beyond-the-box", lambda t: dump_scene(t, dump_text(GRAINS[:-1] + [(12, 1, 0.5, 0.5, 1e30, 0.05)])),
         ("source.particles[0] = 'p.dump'", "1 grain(s) lie beyond the box's non-periodic faces", "id 12 at z = 1e+30 m",
          "Hint")),
    Case("dump-d50-far-from-the-grains", lambda t: dump_scene(t, dump_text(GRAINS), keys={"d50": "1e-7"}),
         ("source.d50 = 1e-07", "mass-median diameter of 0.1 m", "within a factor 5", "Hint")),
    # every force of the other sign: the stress came out tensile (+) and ran on
    Case("contacts-forces-of-the-other-sign",
         lambda t: dump_scene(t, dump_text(GRAINS), contacts=contact_text([(*contact_row(1, 2)[:9], 0.0, 0.0, 1.0)])),
         ("source.contacts[0] = 'c.dump'", "tensile mean stress", "negate them")),
    Case("dump-strains-count", lambda t: dump_scene(t, dump_text(GRAINS), keys={"strains": "[0.0, 0.12]"}),
         ("source.strains = [0.0, 0.12]", "one shear strain per particle dump")),
    # ---- 3-D images (source.kind = "image")
    Case("image-complex", lambda t: image_scene(t, GREY.astype(np.complex64)),
         ("source.path = 'rock.npy'", "complex values", "Hint")),
    Case("image-nan-halfway", lambda t: image_scene(t, with_nan(), analysis='lbm_walls = "halfway"\n'),
         ("source.path = 'rock.npy'", "64 of 4096 voxels are NaN or infinite", "count as pore", "Hint")),
    Case("image-inf", lambda t: image_scene(t, with_nan(1, np.inf)), ("1 of 4096 voxels are NaN or infinite",)),
    Case("image-text", lambda t: image_scene(t, np.full((4, 4, 4), "a")), ("elements of type <U1", "allowed")),
    Case("image-pickled", lambda t: image_scene(t, np.empty((4, 4, 4), dtype=object)), ("Python objects",)),
    Case("image-not-npy", lambda t: image_scene(t, b"hello, not numpy"), ("not a .npy file", "Hint")),
    Case("image-2d", lambda t: image_scene(t, GREY[0]), ("a 2-D array of shape [16, 16]", "expected a 3-D image")),
    Case("image-raw-size", lambda t: image_scene(t, GREY, name="rock.raw", keys={"shape": "[16, 16, 16]",
                                                                                   "dtype": '"uint16"'}),
         ("source.path = 'rock.raw'", "has 4096 bytes, expected 8192", "as uint8 or bool the size fits", "Hint")),
    Case("image-raw-bool-of-grey-bytes", lambda t: image_scene(t, GREY, name="rock.raw",
                                                               keys={"shape": "[16, 16, 16]", "dtype": '"bool"'}),
         ("source.path = 'rock.raw'", "dtype = 'bool' needs bytes 0 and 1", "values up to 200")),
    Case("image-raw-wrong-dtype-same-size", lambda t: image_scene(t, GREY, name="rock.raw",
                                                                  keys={"shape": "[16, 16, 8]", "dtype": '"uint16"'}),
         ("source.threshold = 125", "makes every voxel solid", "read as source.dtype = 'uint16'", "byte count")),
    Case("image-raw-no-shape", lambda t: image_scene(t, GREY, name="rock.raw"), ("source.shape is missing",)),
    Case("image-voxel-size-1-m", lambda t: image_scene(t, GREY, keys={"voxel_size": "1.0"}),
         ("source.voxel_size = 1.0", "<= 0.01", "the FEM takes up to 1 m^2")),
    Case("image-cell-without-solid", lambda t: image_scene(t, with_nan(8, 50), keys={"max_cells": "8"}),
         ("cells: the image cell (0, 0, 0) – (8e-05, 8e-05, 8e-05) m holds no solid voxel (porosity 1)",
          "k unbounded", "Hint: cells of more voxels (source.cell_voxels)")),
    Case("dump-host-cell-without-solid", lambda t: appended(dump_scene(t, dump_text(GRAINS)),
                                                            "host_gap = 0.0\nplaten_margin_d50 = 0.0\nlbm_tol = 1e-3\n"),
         ("the host cell", "of snapshot '12' holds no solid voxel", "Hint: keep the cells inside the packing")),
    Case("image-raw-cells-too-big", lambda t: image_scene(t, GREY, name="rock.raw",
                                                          keys={"shape": "[16, 16, 16]", "cell_voxels": "32"}),
         ("source.cell_voxels = 32", "larger than the image", "at most 16")),
    Case("image-npy-cells-too-big", lambda t: image_scene(t, GREY, keys={"cell_voxels": "32"}),
         ("source.path = 'rock.npy'", "source.cell_voxels = 32: larger than the image")),
    Case("image-threshold-outside", lambda t: image_scene(t, GREY, keys={"threshold": "250"}),
         ("source.threshold = 250", "makes every voxel pore", "50.0 .. 200.0")),
    Case("image-is-a-directory", lambda t: (t / "rock.npy").mkdir() or image_scene(t),
         ("source.path: 'rock.npy' is a directory", "Hint")),
    Case("image-bad-tiff", lambda t: image_scene(t, b"not a TIFF at all", name="rock.tif"),
         ("source.path = 'rock.tif'", "not a readable TIFF image", "Hint")),
    Case("image-slices-differ", lambda t: slice_folder(t, [GREY[:, :, k].T for k in range(15)] + [GREY[:8, :, 0].T]),
         ("source.path = 'ct'", "ct/z15.tif: a slice of [16, 8] uint8, but z0.tif is of [16, 16] uint8", "Hint")),
    Case("image-tiff-colour", lambda t: tifffile.imwrite(t / "rock.tif", np.zeros((16, 16, 16, 3), np.uint8),
                                                         photometric="rgb") or image_scene(t, name="rock.tif"),
         ("source.path = 'rock.tif'", "colour pages (3 samples per voxel", "Hint")),
    Case("image-unknown-suffix", lambda t: image_scene(t, b"\x89PNG", name="rock.png"),
         ("source.path = 'rock.png'", "unknown image type '.png'")),
    # ---- a selection whose report would hold nulls
    Case("stages-report-alone", lambda t: image_scene(t, GREY, extra=["--stages", "report"]),
         ("--stages report", "the report would have no topology, lbm, upscale results", "null",
          "Hint: --stages topology,lbm,upscale,report")),
    Case("stages-report-without-lbm", lambda t: image_scene(t, GREY, extra=["--stages", "cells,topology,report"]),
         ("no lbm, upscale results",)),
    Case("run-stages-report-without-lbm",
         lambda t: image_scene(t, GREY, analysis='[run]\nstages = ["cells", "report"]\n'),
         ("run.stages cells,report", "no topology, lbm, upscale results")),
    # ---- finite but extreme values: a physical range per key, or the cost they would make
    Case("d50-1e300", lambda t: tiny(t, ("d50 = 0.01", "d50 = 1e300")),
         ("specimen.d50 = 1e+300", "a value >= 1e-07 and <= 10", "boulders", "Hint")),
    Case("d50-1e-300", lambda t: tiny(t, ("d50 = 0.01", "d50 = 1e-300")), ("specimen.d50 = 1e-300", ">= 1e-07")),
    Case("d50-5e-324", lambda t: tiny(t, ("d50 = 0.01", "d50 = 5e-324")), ("specimen.d50 = 5e-324", ">= 1e-07")),
    Case("cu-1e300", lambda t: tiny(t, ("cu = 1.4", "cu = 1e300")),
         ("specimen.cu = 1e+300", "a value >= 1 and <= 20", "150x in diameter", "Hint")),
    Case("radius-classes-1e8", lambda t: tiny(t, ("cu = 1.4", "cu = 1.4\nradius_classes = 100000000")),
         ("specimen.radius_classes = 100000000", "a value >= 1 and <= 100", "sieve", "Hint")),
    Case("grains-1e23", lambda t: tiny(t, ("grains = 1500", "grains = 99999999999999999999999")),
         ("specimen.grains = 99999999999999999999999", "a value >= 2 and <= 2147483647", "32-bit ids")),
    Case("aspect-5e-324", lambda t: tiny(t, ("aspect = [1.0, 1.0, 1.5]", "aspect = [1, 1, 5e-324]")),
         ("specimen.aspect = [1, 1, 5e-324]", "from 0.001 to 1000", "1000 times the smallest", "Hint")),
    Case("youngs-modulus-5e-324", lambda t: tiny(t, ("youngs_modulus = 5e8", "youngs_modulus = 5e-324")),
         ("material.youngs_modulus = 5e-324", "a value >= 1000 and <= 1e+13", "hydrogel", "Hint")),
    Case("density-5e-324", lambda t: tiny(t, ("density = 2650.0", "density = 5e-324")),
         ("material.density = 5e-324", "a value >= 1 and <= 100000", "osmium", "Hint")),
    Case("friction-1e308", lambda t: tiny(t, ("friction = 0.5", "friction = 1e308")),
         ("material.friction = 1e+308", "a value >= 0 and <= 10", "never slide", "Hint")),
    Case("inertial-number-5e-324", lambda t: tiny(t, ("inertial_number = 1e-3", "inertial_number = 5e-324")),
         ("loading.inertial_number = 5e-324, loading.timestep_fraction = 0.2", "would take 4.2e+324 time steps",
          "core-days", "Allowed: at most 1e+09 steps", "Hint: a faster shear")),
    Case("strain-rate-5e-324", lambda t: tiny(t, ("inertial_number = 1e-3", "strain_rate = 5e-324")),
         ("loading.strain_rate = 5e-324", "time steps of 1500 grains", "Allowed: at most 1e+09 steps",
          "Hint: a faster loading.strain_rate")),
    Case("strain-rate-1e-300", lambda t: tiny(t, ("inertial_number = 1e-3", "strain_rate = 1e-300")),
         ("loading.strain_rate = 1e-300", "would take 1.3e+304 time steps", "1.1e+296 core-days")),
    Case("timestep-fraction-5e-324", lambda t: tiny(t, ("timestep_fraction = 0.2\n", "timestep_fraction = 5e-324\n")),
         ("loading.timestep_fraction = 5e-324", "would take 8.4e+326 time steps", "Allowed")),
    Case("timestep-fraction-1e-300", lambda t: tiny(t, ("timestep_fraction = 0.2\n", "timestep_fraction = 1e-300\n")),
         ("loading.inertial_number = 0.001, loading.timestep_fraction = 1e-300", "4.2e+303 time steps",
          "8.7 core-days, for these grains", "Hint")),
    Case("grain-steps-too-many", lambda t: tiny(t, ("grains = 1500", "grains = 2000000000"),
                                                ("inertial_number = 1e-3", "inertial_number = 1e-5")),
         ("specimen.grains = 2000000000", "would take 2.1e+06 time steps of 2000000000 grains",
          "1e+15 particle-steps (5e+05 steps")),
    Case("packing-timestep-fraction-5e-324",
         lambda t: tiny(t, ("packing_timestep_fraction = 0.3", "packing_timestep_fraction = 5e-324")),
         ("loading.packing_timestep_fraction = 5e-324", "a value >= 0.001 and <= 0.3", "Hint")),
    Case("snapshot-strains-1e-320-apart",
         lambda t: tiny(t, ("snapshot_strains = [0.0, 0.06, 0.12]", "snapshot_strains = [0.0, 1e-320, 0.12]")),
         ("loading.snapshot_strains = [0.0, 1e-320, 0.12]", "are closer than one segment", "at most 1e+09 steps",
          "Hint: space them at least")),
    Case("cell-size-5e-324", lambda t: tiny(t, ("cell_size_d50 = 2.0", "cell_size_d50 = 5e-324")),
         ("analysis.cell_size_d50 = 5e-324", "a value >= 0.5", "Hint")),
    Case("cell-size-1e-300", lambda t: tiny(t, ("cell_size_d50 = 2.0", "cell_size_d50 = 1e-300")),
         ("analysis.cell_size_d50 = 1e-300", ">= 0.5")),
    Case("voxels-per-d50-1e9", lambda t: tiny(t, ("voxels_per_d50 = 8", "voxels_per_d50 = 1000000000")),
         ("analysis.cell_size_d50 = 2.0 x analysis.voxels_per_d50 = 1000000000", "2e+09 voxels along an edge",
          "8e+27 voxels per cell", "Allowed: 8 to 512", "Hint: lower")),
    Case("cell-voxels-too-few", lambda t: tiny(t, ("cell_size_d50 = 2.0", "cell_size_d50 = 1.0"),
                                               ("voxels_per_d50 = 8", "voxels_per_d50 = 4")),
         ("cells of 4 voxels along an edge", "too few to resolve a pore", "Hint: raise")),
    Case("dump-voxels-per-d50-1e9", lambda t: appended(dump_scene(t, dump_text(GRAINS)), "voxels_per_d50 = 1000000000\n"),
         ("analysis.voxels_per_d50 = 1000000000", "Allowed: 8 to 512")),
    Case("fem-refine-1e6", lambda t: tiny(t, ("fem_refine = 1", "fem_refine = 1000000")),
         ("analysis.fem_refine = 1000000", "a value >= 1 and <= 16", "Hint")),
    Case("cheeger-samples-1e9", lambda t: tiny(t, ("platen_margin_d50 = 1.5", "platen_margin_d50 = 1.5\n"
                                                                             "cheeger_samples = 1000000000")),
         ("analysis.cheeger_samples = 1000000000", "a value >= 1 and <= 10000", "standard error")),
    Case("lbm-tol-5e-324", lambda t: tiny(t, ("lbm_tol = 1e-4", "lbm_tol = 5e-324")),
         ("analysis.lbm_tol = 5e-324", "a value >= 1e-12 and < 1", "round-off", "Hint")),
    Case("snapshot-strains-nan", lambda t: tiny(t, ("snapshot_strains = [0.0, 0.06, 0.12]",
                                                    "snapshot_strains = [0.0, nan]")),
         ("loading.snapshot_strains[1] = nan (in loading.snapshot_strains = [0.0, nan])", "must be finite", "Hint")),
    Case("aspect-element-text", lambda t: tiny(t, ("aspect = [1.0, 1.0, 1.5]", 'aspect = [1.0, "1", 1.5]')),
         ("specimen.aspect[1] = '1' (in specimen.aspect = [1.0, '1', 1.5])", "wrong type str, expected a number")),
    # ---- [source] keys the kind does not read
    *(Case(f"dem-source-{key}", lambda t, line=line: tiny(t, ("[run]", f"[source]\n{line}\n\n[run]")),
           (f"source.{key} = ", "not used when source.kind = 'dem'", f"only a source.kind = '{owner}' scene",
            f"Hint: {grain}remove the key, or set source.kind = '{owner}'"))
      for key, line, owner, grain in [
          ("path", 'path = "rock.npy"', "image", ""),
          ("d50", "d50 = 0.01", "dump", "this scene's grain size is specimen.d50; "),
          ("band_center", "band_center = 0.07", "dump", ""),
          ("particles", 'particles = ["p.dump"]', "dump", ""),
          ("threshold", "threshold = 125", "image", "")]),
    Case("image-source-particles", lambda t: image_scene(t, GREY, keys={"particles": '["p.dump"]'}),
         ("source.particles = ['p.dump']", "not used when source.kind = 'image'", "set source.kind = 'dump'")),
    Case("dump-source-path", lambda t: dump_scene(t, dump_text(GRAINS), keys={"path": '"rock.npy"'}),
         ("source.path = 'rock.npy'", "not used when source.kind = 'dump'", "set source.kind = 'image'")),
    Case("dump-source-voxel-size", lambda t: dump_scene(t, dump_text(GRAINS), keys={"voxel_size": "1e-5"}),
         ("source.voxel_size = 1e-05", "not used when source.kind = 'dump'")),
]


def test_the_sweep_keeps_at_least_forty_cases():
    assert len(CASES) >= 40 and len({c.id for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_gives_one_line_and_its_exit_code(case, tmp_path, capsys):
    argv = case.build(tmp_path)
    code, line = run_cli(argv, capsys)
    assert code == case.code, line
    for words in case.words:
        assert words in line, f"{words!r} not in {line!r}"


# --------------------------------------------------------------------------- not the CLI's table


def test_report_after_an_analysis_edit_with_force_is_refused_until_its_inputs_run(tmp_path, capsys):
    """``--force --stages report`` after an edit: lbm and upscale are stale, so the report would hold nulls."""
    argv = image_scene(tmp_path, GREY)
    sc = scene.load(tmp_path / "s.toml")
    out = tmp_path / "run"
    out.mkdir()
    steps = pipeline.plan(sc, out)
    for step in steps:  # a finished run of every stage (folders and manifest records)
        (out / step.name).mkdir()
    (out / "manifest.json").write_text(json.dumps({
        "scene": {"name": sc.name, "hash": sc.content_hash()}, "scene_content": sc.content(),
        "stages": {s.name: {"input_hash": s.input_hash} for s in steps}}))
    cli._check_report_inputs(sc, out, ["report"], force=False)  # everything finished: the report may run alone
    (tmp_path / "s.toml").write_text((tmp_path / "s.toml").read_text().replace("lbm_tol = 1e-3", "lbm_tol = 1e-4"))
    code, line = run_cli(argv + ["--force", "--stages", "report"], capsys)
    assert code == 2 and "no lbm, upscale results" in line and "--stages lbm,upscale,report" in line, line


def test_an_unreadable_scene_file_gets_a_permission_hint(tmp_path, capsys, monkeypatch):
    """Root reads any file, so the refusal is mocked: read_text raises what a mode-600 file of another
    user gives (checked by hand with setpriv --reuid 65534)."""
    argv = tiny(tmp_path)
    read_text = Path.read_text

    def denied(self, *args, **kwargs):
        if self.name == "s.toml":
            raise PermissionError(13, "Permission denied", str(self))
        return read_text(self, *args, **kwargs)

    monkeypatch.setattr(Path, "read_text", denied)
    code, line = run_cli(argv, capsys)
    assert code == 2 and "s.toml' cannot be read (Permission denied)" in line, line
    assert "Hint: this user may not read it; check its permissions" in line and "UTF-8" not in line


def write_same_size_same_mtime(path: Path, text: str) -> None:
    """Replace a file's content in place keeping its size and modification time (``cp`` + ``touch -r``)."""
    st = path.stat()
    assert len(text.encode()) == st.st_size
    time.sleep(0.05)  # past the file system's clock tick, so the status-change time moves
    with open(path, "r+b") as f:
        f.write(text.encode())
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert path.stat().st_mtime_ns == st.st_mtime_ns and path.stat().st_size == st.st_size


def test_a_dump_replaced_with_same_size_and_mtime_is_a_changed_input_named_by_file(tmp_path, monkeypatch):
    from multiscale import _filestamp

    monkeypatch.setattr(_filestamp, "RACY_NS", 0)  # the cache may answer: it must not give the old digest
    text = dump_text(GRAINS)
    dump_scene(tmp_path, text)
    before = scene.load(tmp_path / "s.toml")
    old_content, old_hash = before.content(), before.content_hash()  # the stamps are taken when asked
    hashes = {s.name: s.input_hash for s in pipeline.plan(before, tmp_path / "run")}
    write_same_size_same_mtime(tmp_path / "p.dump", text.replace("0.05\n", "0.06\n", 1))
    after = scene.load(tmp_path / "s.toml")
    assert after.content()["source_files"]["p.dump"]["sha256"] != old_content["source_files"]["p.dump"]["sha256"]
    assert after.content_hash() != old_hash
    assert pipeline.plan(after, tmp_path / "run")[0].input_hash != hashes["dem"]
    # a run directory made from the old content names the file that changed
    out = tmp_path / "run"
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps({"scene": {"name": "s", "hash": old_hash},
                                                   "scene_content": old_content, "stages": {}}))
    with pytest.raises(pipeline.PipelineError, match=r"source_files\.p\.dump\.sha256 '[0-9a-f]{64}' -> '[0-9a-f]{64}'"):
        pipeline.plan(after, out)


def test_digests_are_cached_by_size_times_and_inode(tmp_path, monkeypatch):
    from multiscale import _filestamp

    monkeypatch.setattr(_filestamp, "RACY_NS", 0)  # remember the file although it was written just now
    big = tmp_path / "big.dump"
    big.write_bytes(os.urandom(3 << 20))
    import hashlib

    digest = _filestamp.file_sha256(big)
    assert digest == hashlib.sha256(big.read_bytes()).hexdigest()
    assert json.loads(_filestamp.cache_file().read_text())[str(big.resolve())]["sha256"] == digest
    _filestamp._memory.clear()  # a new process: the cache file answers without reading the dump

    def no_read(*args, **kwargs):
        raise AssertionError("the file was read again")

    monkeypatch.setattr(_filestamp, "open", no_read, raising=False)
    assert _filestamp.file_sha256(big) == digest
    monkeypatch.delattr(_filestamp, "open")
    # same size and modification time, other content: the status-change time moved, so it is read again
    data = bytearray(big.read_bytes())
    data[0] ^= 0xFF
    st = big.stat()
    time.sleep(0.05)  # past the file system's clock tick, so the status-change time moves
    with open(big, "r+b") as f:
        f.write(data[:1])
    os.utime(big, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert _filestamp.file_sha256(big) == hashlib.sha256(bytes(data)).hexdigest() != digest


def test_an_unwritable_cache_only_costs_a_read(tmp_path, monkeypatch):
    from multiscale import _filestamp

    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setattr(_filestamp, "RACY_NS", 0)
    monkeypatch.setenv("MULTISCALE_CACHE_DIR", str(blocker / "cache"))  # cannot be made
    (tmp_path / "a").write_text("abc")
    assert _filestamp.file_sha256(tmp_path / "a") == \
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"  # SHA-256("abc"), FIPS 180-2


def test_a_dem_scene_has_no_source_files_so_its_stage_hashes_do_not_move(root):
    paper = scene.load(root / "scenes" / "paper.toml")
    assert paper.source_stamps() == [] and "source_files" not in paper.content()
    assert scene.from_dict(scene.load(root / "scenes" / "from_dump.toml").content(),
                           path=str(root / "scenes" / "from_dump.toml")).source.kind == "dump"
