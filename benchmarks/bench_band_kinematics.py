"""The band the grains' rotations give against the bands of their shear and dilation, in a finished run.

The pipeline (and the paper) find the shear band from the profile of the grains' accumulated rotation
at the last snapshot (:func:`multiscale.band.detect`). The band is also where the specimen shears and
dilates. From the grains' displacements between the first and the last snapshot
(:func:`multiscale.band.displacements`: by id, minimum image across the periodic faces), in the slabs
of the rotation profile (one mean grain diameter, the grains by their centres at the last snapshot as
the rotation band takes them, the platens' slabs left out), this takes

- the local shear strain du_x/dz and the local dilation du_z/dz, the differences of neighbouring
  slabs' mean displacements over the slab width (at the faces between the slabs: no smoothing beyond
  the rule's own), and each profile's band by the rotations' rule (:func:`multiscale.band.profile_band`:
  full width at half height above the median slab of the 3-slab smoothed profile);
- the share of the shear displacement, and of the rise, between the lowest and the highest slab that
  is taken up across the rotation band (the slabs' mean u_x and u_z interpolated at its faces);
- the platens' wall layers in the packing before the shear (the first snapshot): how far from the
  outermost grain centres the slabs' porosity (exact sphere volumes) differs from the median slab's by
  more than ``--wall-tol`` (0.01), against where the host cells lie (``analysis.platen_margin_d50``);

and reports each band's centre and thickness in d50, its offset from the rotation band, and how much
of the rotation band it covers. The rotation band is computed again from the last snapshot, and the
run stops unless it is the run's (``cells.json``); so are the slabs' grain counts against
:func:`multiscale.band.rotation_profile`'s.

Run: ``python3 benchmarks/bench_band_kinematics.py --run DIR`` (a DEM run with its ``cells`` stage);
writes ``benchmarks/results/bench_band_kinematics_<run name>.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from multiscale.band import detect, displacements, profile_band, rotation_profile
from multiscale.rundir import load_cells, load_snapshot, stage_dir

from _common import write_result


def _slab_means(last, found: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rotation profile's slab centres [m] and each slab's mean ``u`` (N, 3) over the ``found`` grains,
    the grains in slabs by their centres in ``last`` as :func:`rotation_profile` puts them (checked)."""
    centres, _, counts = rotation_profile(last)
    z = last.x[:, 2]
    width = 2.0 * float(last.radius.mean())  # rotation_profile's slabs: its default width, from the lowest centre
    which = np.clip(((z - float(z.min())) / width).astype(int), 0, len(centres) - 1)
    if not np.array_equal(np.bincount(which, minlength=len(centres)), counts):
        raise SystemExit("the slabs differ from rotation_profile's: this script's copy of its rule is out of date")
    which = which[found]
    n = np.bincount(which, minlength=len(centres))
    if not n[1:-1].all():  # a slab between the platens' without a matched grain has no mean displacement
        raise SystemExit(f"slabs {np.flatnonzero(n[1:-1] == 0) + 1} hold no grain of both snapshots")
    means = np.stack([np.bincount(which, weights=u[found, d], minlength=len(centres)) / np.maximum(n, 1)
                      for d in range(3)], axis=1)
    return centres, means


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
    if not np.isclose(total, float(np.sum(4 / 3 * np.pi * r**3)), rtol=1e-9):  # every grain's slices, whole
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


def _faces(band) -> tuple[float, float]:
    """The band's lower and upper faces [m]."""
    return band.center - band.thickness / 2, band.center + band.thickness / 2


def _band_row(band, rotation, d50: float) -> dict:
    """A band's centre and thickness [d50], its offset from the rotation band and its cover of it."""
    (lo, hi), (r_lo, r_hi) = _faces(band), _faces(rotation)
    return {"center_d50": band.center / d50, "thickness_d50": band.thickness / d50, "contrast": band.contrast,
            "offset_from_rotation_band_d50": (band.center - rotation.center) / d50,
            "covers_of_rotation_band": max(0.0, min(hi, r_hi) - max(lo, r_lo)) / rotation.thickness}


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
    first, _ = load_snapshot(dem_dir, meta["snapshots"][0]["strain"])
    last, _ = load_snapshot(dem_dir, meta["snapshots"][-1]["strain"])
    rotation = detect(last, min_contrast=1.0)  # the stage's call (its defaults); the run already passed its contrast
    stated = meta["band"]
    if (rotation.center, rotation.thickness) != (stated["center"], stated["thickness"]):
        raise SystemExit(f"{args.run}: the band of its last snapshot is not the one in cells.json (another code?)")
    found, u = displacements(last, first)  # x_first - x_last
    centres, means = _slab_means(last, found, -u)
    centres, ux, uz = centres[1:-1], means[1:-1, 0], means[1:-1, 2]  # detect's platen_layers = 1
    width = centres[1] - centres[0]
    faces = centres[:-1] + width / 2
    sign = 1.0 if ux[-1] >= ux[0] else -1.0  # the shear's sense: the profile peaks where it localises
    bands = {"rotation": rotation, "shear_strain": profile_band(faces, sign * np.diff(ux) / width),
             "dilation": profile_band(faces, np.diff(uz) / width)}
    share = {name: float(np.diff(np.interp(_faces(rotation), centres, profile))[0] / (profile[-1] - profile[0]))
             for name, profile in (("shear_displacement", ux), ("rise", uz))}
    strains = [meta["snapshots"][0]["strain"], meta["snapshots"][-1]["strain"]]
    walls = _slab_porosity(first, d50, args.wall_tol)
    host = [c for c in meta["snapshots"][0]["cells"] if c["region"] == "host"]
    walls["host_cells_from_bottom_d50"] = (min(c["lo"][2] for c in host) - float(first.x[:, 2].min())) / d50
    walls["host_cells_from_top_d50"] = (float(first.x[:, 2].max()) - max(c["hi"][2] for c in host)) / d50
    result = {"run": str(args.run), "d50": d50, "strains": strains,
              "grains_matched": int(found.sum()), "grains": int(last.n), "slab_width_d50": width / d50,
              "bands": {name: _band_row(band, rotation, d50) for name, band in bands.items()},
              "share_across_rotation_band": share, "platen_wall_layers_first_snapshot": walls,
              # of the span between the lowest and the highest slab's centres, that of the shares
              "rotation_band_share_of_profile": rotation.thickness / (centres[-1] - centres[0]),
              "profiles": {"centres_d50": (centres / d50).tolist(), "ux_d50": (ux / d50).tolist(),
                           "uz_d50": (uz / d50).tolist()}}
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
