"""The band the grains' rotations give against the bands of their shear and dilation, in a finished run.

The pipeline (and the paper) find the shear band from the profile of the grains' accumulated rotation
at the last snapshot (:func:`multiscale.band.detect`). The band is also where the specimen shears and
dilates. From the grains' displacements between the first and the last snapshot (by id, minimum image
across the periodic faces), in the slabs of the rotation profile (one mean grain diameter, by the grains'
centres at the last snapshot, the platens' slabs left out), this takes

- the local shear strain du_x/dz and the local dilation du_z/dz (central differences of the slabs'
  mean displacements), each profile's band by the rotations' rule (:func:`multiscale.band.profile_band`:
  full width at half height above the median slab of the 3-slab smoothed profile);
- the share of the specimen's shear displacement, and of its rise, taken up across the rotation band
  (the slabs' mean u_x and u_z interpolated at its faces, against those of the lowest and highest slab);

and reports each band's centre and thickness in d50, its offset from the rotation band, and how much
of the rotation band it covers. The rotation band is computed again from the last snapshot and checked
against the run's ``cells.json``.

Run: ``python3 benchmarks/bench_band_kinematics.py --run DIR`` (a DEM run with its ``cells`` stage);
writes ``benchmarks/results/bench_band_kinematics_<run name>.json``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from multiscale.band import detect, profile_band, rotation_profile
from multiscale.rundir import load_cells, load_snapshot, stage_dir

from _common import write_result


def _displacements(first, last) -> tuple[np.ndarray, np.ndarray]:
    """The grains of ``last`` found in ``first`` (by id) and their displacements [m] (minimum image)."""
    order = np.argsort(first.ids)
    at = np.minimum(np.searchsorted(first.ids[order], last.ids), first.n - 1)
    found = first.ids[order[at]] == last.ids
    u = last.x[found] - first.x[order[at[found]]]
    period = np.where(last.periodic, last.period, 1.0)
    u = np.where(last.periodic, u - period * np.round(u / period), u)
    return found, u


def _slab_means(z: np.ndarray, values: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Mean of ``values`` over the grains in each slab of ``centres`` (by the grains' ``z``)."""
    width = centres[1] - centres[0]
    lo = centres[0] - width / 2
    which = np.clip(((z - lo) / width).astype(int), 0, len(centres) - 1)
    counts = np.bincount(which, minlength=len(centres))
    return np.bincount(which, weights=values, minlength=len(centres)) / np.maximum(counts, 1)


def _band_row(band, rotation, d50: float) -> dict:
    """A band's centre and thickness [d50], its offset from the rotation band and its cover of it."""
    lo, hi = band.center - band.thickness / 2, band.center + band.thickness / 2
    r_lo, r_hi = rotation.center - rotation.thickness / 2, rotation.center + rotation.thickness / 2
    return {"center_d50": band.center / d50, "thickness_d50": band.thickness / d50, "contrast": band.contrast,
            "offset_from_rotation_band_d50": (band.center - rotation.center) / d50,
            "covers_of_rotation_band": max(0.0, min(hi, r_hi) - max(lo, r_lo)) / rotation.thickness}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=Path("runs/demo"), help="a finished DEM run directory")
    args = parser.parse_args()
    meta, _ = load_cells(stage_dir(args.run, "cells"))
    if meta["band"] is None or meta["band"].get("given"):
        raise SystemExit(f"{args.run}: its band was not detected from rotations; allowed: a DEM run")
    d50, dem_dir = meta["d50"], stage_dir(args.run, "dem")
    first, _ = load_snapshot(dem_dir, meta["snapshots"][0]["strain"])
    last, _ = load_snapshot(dem_dir, meta["snapshots"][-1]["strain"])
    rotation = detect(last, min_contrast=1.0)  # the stage's call (its defaults); the run already passed its contrast
    centres, _, _ = rotation_profile(last)
    centres = centres[1:-1]  # detect's platen_layers = 1
    found, u = _displacements(first, last)
    z = last.x[found, 2]
    ux, uz = _slab_means(z, u[:, 0], centres), _slab_means(z, u[:, 2], centres)
    width = centres[1] - centres[0]
    sign = 1.0 if ux[-1] >= ux[0] else -1.0  # the shear's sense: the profile peaks where it localises
    bands = {"rotation": rotation, "shear_strain": profile_band(centres, sign * np.gradient(ux, width)),
             "dilation": profile_band(centres, np.gradient(uz, width))}
    faces = (rotation.center - rotation.thickness / 2, rotation.center + rotation.thickness / 2)
    share = {name: float(np.diff(np.interp(faces, centres, profile))[0] / (profile[-1] - profile[0]))
             for name, profile in (("shear_displacement", ux), ("rise", uz))}
    stated = meta["band"]
    strains = [meta["snapshots"][0]["strain"], meta["snapshots"][-1]["strain"]]
    result = {"run": str(args.run), "d50": d50, "strains": strains,
              "grains_matched": int(found.sum()), "grains": int(last.n), "slab_width_d50": width / d50,
              "rotation_band_as_run": {"center_difference": abs(rotation.center - stated["center"]),
                                       "thickness_difference": abs(rotation.thickness - stated["thickness"])},
              "bands": {name: _band_row(band, rotation, d50) for name, band in bands.items()},
              "share_across_rotation_band": share,
              "rotation_band_share_of_specimen": rotation.thickness / (centres[-1] - centres[0] + width),
              "profiles": {"centres_d50": (centres / d50).tolist(), "ux_d50": (ux / d50).tolist(),
                           "uz_d50": (uz / d50).tolist()}}
    for name, row in result["bands"].items():
        print(f"{name}: centre {row['center_d50']:.2f} d50, thickness {row['thickness_d50']:.2f} d50, offset "
              f"{row['offset_from_rotation_band_d50']:+.2f} d50, covers {row['covers_of_rotation_band']:.0%} of the "
              "rotation band", flush=True)
    write_result(f"bench_band_kinematics_{args.run.absolute().name}", result)


if __name__ == "__main__":
    main()
