"""The band the grains' rotations give against the bands of their shear and dilation, in a finished run.

The pipeline (and the paper) find the shear band from the profile of the grains' accumulated rotation
at the last snapshot (:func:`multiscale.band.detect`). The band is also where the specimen shears and
dilates: :func:`multiscale.band.localisation` takes the grains' displacements between the first and the
last snapshot in the rotation profile's slabs, the bands of the local shear strain du_x/dz and dilation
du_z/dz by the rotations' rule, and the shares of the shear displacement and of the rise taken up
across the rotation band (the report gives the same). This script adds

- each band's centre and thickness in d50, its offset from the rotation band and how much of the
  rotation band it covers;
- the platens' wall layers in the packing before the shear (the first snapshot): how far from the
  outermost grain centres the slabs' porosity (sphere volumes) differs from the median slab's by
  more than ``--wall-tol`` (0.01), against where the host cells lie (``analysis.platen_margin_d50``).

The rotation band is computed again from the last snapshot, and the run stops unless it is the run's
(``cells.json``).

Run: ``python3 benchmarks/bench_band_kinematics.py --run DIR`` (a DEM run with its ``cells`` stage);
writes ``benchmarks/results/bench_band_kinematics_<run name>.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from multiscale.band import detect, localisation
from multiscale.rundir import load_cells, load_snapshot, stage_dir

from _common import write_result


def _slab_porosity(particles, d50: float, tol: float) -> dict:
    """Porosity of each slab of one mean grain diameter from the lowest grain centre up (the sum of the
    grains' volumes in each slab, spherical caps included, over the periodic cross-section: their overlaps
    of 0.3 % of d50 counted twice), and the platens' wall layers: from each end, the distance [d50] from
    the outermost grain centre to the outer face of the first slab from which on every slab towards the
    middle lies within ``tol`` of the median slab. The end slabs, which hold only the inner parts of the
    outermost grains, are left out, so where no other slab is off the distances are only how far the end
    slabs reach: bounds of the layers, not their measured thickness. ``core_scatter``, the standard
    deviation of the middle half's slabs, says whether ``tol`` tells a layer from the slabs' own noise
    (0.0013 in the paper's run, 0.0039 in a demo run's, 0.0055 in a tiny run's, whose fewer grains a slab
    also put slabs 6.7 d50 below its top more than 0.01 off)."""
    z, r = particles.x[:, 2], particles.radius
    lo, width = float(z.min()), 2.0 * float(r.mean())
    n = max(3, int(np.ceil((float(z.max()) - lo) / width)))
    solid, total = np.zeros(n), 0.0
    cap = lambda t: r**2 * (t - z) - (t - z) ** 3 / 3  # noqa: E731 - the volume integral over pi
    for offset in range(int(np.ceil(2 * r.max() / width)) + 1):  # the slabs a grain reaches, from its lowest
        j = np.floor((z - r - lo) / width).astype(int) + offset
        a, b = np.maximum(lo + j * width, z - r), np.minimum(lo + (j + 1) * width, z + r)
        volume = np.where(b > a, np.pi * (cap(b) - cap(a)), 0.0)
        total += float(volume.sum())
        solid += np.bincount(np.clip(j, 0, n - 1), weights=np.where((j >= 0) & (j < n), volume, 0.0), minlength=n)
    if not np.isclose(total, particles.solid_volume(), rtol=1e-9):  # every grain's slices, whole
        raise SystemExit("the slabs' sphere volumes do not add up to the grains' volume")
    area = float(np.prod(particles.period[:2]))
    porosity = 1.0 - solid / (area * width)
    inner = porosity[1:-1]
    core = float(np.median(inner))
    off = np.abs(inner - core) > tol
    half = len(inner) // 2
    # the first slab within tol from each end, counted from that end (slab k of inner spans lo + (k + 1) w ..
    # lo + (k + 2) w): each layer ends at that slab's outer face
    bottom = int(np.flatnonzero(off[:half])[-1]) + 1 if off[:half].any() else 0
    top = int(np.flatnonzero(off[half:][::-1])[-1]) + 1 if off[half:].any() else 0
    quarter = len(inner) // 4  # the middle half's scatter: a layer is told from noise only where it is below tol
    scatter = float(np.std(inner[quarter:len(inner) - quarter], ddof=1)) if len(inner) - 2 * quarter > 1 else None
    return {"porosity": porosity.tolist(), "core_porosity": core, "core_scatter": scatter, "tolerance": tol,
            "wall_layer_bottom_d50": (bottom + 1) * width / d50,
            "wall_layer_top_d50": (float(z.max()) - (lo + (n - 1 - top) * width)) / d50}


def _band_row(band, rotation, d50: float) -> dict:
    """A band's centre and thickness [d50], its offset from the rotation band and its cover of it."""
    return {"center_d50": band.center / d50, "thickness_d50": band.thickness / d50, "contrast": band.contrast,
            "offset_from_rotation_band_d50": (band.center - rotation.center) / d50,
            "covers_of_rotation_band": band.covers(rotation)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=Path("runs/demo"), help="a finished DEM run directory")
    parser.add_argument("--wall-tol", type=float, default=0.01, help="a wall layer's slabs differ from the core "
                        "porosity by more than this")
    args = parser.parse_args()
    meta, _ = load_cells(stage_dir(args.run, "cells"))
    if meta["band"] is None or meta["band"].get("given"):
        raise SystemExit(f"{args.run}: its band was not detected from rotations; allowed: a DEM run")
    d50, dem_dir = meta["d50"], stage_dir(args.run, "dem")
    first, _ = load_snapshot(dem_dir, meta["snapshots"][0]["strain"], contacts=False)
    last, _ = load_snapshot(dem_dir, meta["snapshots"][-1]["strain"], contacts=False)
    rotation = detect(last, min_contrast=1.0)  # the stage's call (its defaults); the run already passed its contrast
    stated = meta["band"]
    if (rotation.center, rotation.thickness) != (stated["center"], stated["thickness"]):
        raise SystemExit(f"{args.run}: the band of its last snapshot is not the one in cells.json (another code?)")
    found = localisation(first, last, rotation)
    bands = {"rotation": rotation, "shear_strain": found.shear_strain, "dilation": found.dilation}
    share = {"shear_displacement": found.shear_share, "rise": found.rise_share}
    strains = [meta["snapshots"][0]["strain"], meta["snapshots"][-1]["strain"]]
    walls = _slab_porosity(first, d50, args.wall_tol)
    host = [c for c in meta["snapshots"][0]["cells"] if c["region"] == "host"]
    walls["host_cells_from_bottom_d50"] = (min(c["lo"][2] for c in host) - float(first.x[:, 2].min())) / d50
    walls["host_cells_from_top_d50"] = (float(first.x[:, 2].max()) - max(c["hi"][2] for c in host)) / d50
    result = {"run": str(args.run), "d50": d50, "strains": strains,
              "grains_matched": found.grains, "grains": int(last.n), "slab_width_d50": found.slab_width / d50,
              "bands": {name: _band_row(band, rotation, d50) for name, band in bands.items()},
              "share_across_rotation_band": share, "platen_wall_layers_first_snapshot": walls,
              # of the span between the lowest and the highest slab's centres, that of the shares
              "rotation_band_share_of_profile": found.height_share}
    for name, row in result["bands"].items():
        print(f"{name}: centre {row['center_d50']:.2f} d50, thickness {row['thickness_d50']:.2f} d50, offset "
              f"{row['offset_from_rotation_band_d50']:+.2f} d50, covers {row['covers_of_rotation_band']:.0%} of the "
              "rotation band", flush=True)
    print(f"platen wall layers at 0 % (porosity off the core {walls['core_porosity']:.3f}, its slabs' scatter "
          f"{walls['core_scatter']:.3g}, by more than {args.wall_tol}): {walls['wall_layer_bottom_d50']:.2f} / "
          f"{walls['wall_layer_top_d50']:.2f} d50 from the outermost grain centres; host cells from "
          f"{walls['host_cells_from_bottom_d50']:.2f} / {walls['host_cells_from_top_d50']:.2f} d50", flush=True)
    write_result(f"bench_band_kinematics_{args.run.absolute().name}", result)


if __name__ == "__main__":
    main()
