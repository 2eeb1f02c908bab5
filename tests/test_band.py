"""Shear-band detection from rotation profiles, and unit-cell placement."""

import numpy as np
import pytest

from multiscale import band as bandmod
from multiscale.dem.data import Particles


def sheared(center=0.5, thickness=0.2, n=6000, seed=0, host_rotation=0.02, band_rotation=0.3):
    rng = np.random.default_rng(seed)
    x = rng.uniform([0, 0, 0], [0.4, 0.4, 1.0], (n, 3))
    inside = np.abs(x[:, 2] - center) <= thickness / 2
    magnitude = np.where(inside, band_rotation, host_rotation) * rng.uniform(0.8, 1.2, n)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    zeros = np.zeros((n, 3))
    return Particles(ids=np.arange(1, n + 1), x=x, radius=np.full(n, 0.01), v=zeros, omega=zeros,
                     rotation=direction * magnitude[:, None], box_lo=[0, 0, 0], box_hi=[0.4, 0.4, 1.0],
                     periodic=(True, True, False))


@pytest.mark.parametrize("center,thickness", [(0.5, 0.2), (0.37, 0.12)])
def test_detects_centre_and_thickness(center, thickness):
    found = bandmod.detect(sheared(center, thickness))
    assert found.center == pytest.approx(center, abs=0.02)
    assert found.thickness == pytest.approx(thickness, abs=0.04)  # two slabs of one d50
    assert found.normal == (0.0, 0.0, 1.0) and found.contrast > 5


def test_flat_profile_is_no_band():
    with pytest.raises(ValueError, match="no shear band"):
        bandmod.detect(sheared(band_rotation=0.02))


def test_cells_do_not_overlap_and_keep_their_distances():
    found = bandmod.Band(center=0.5, thickness=0.1, normal=(0, 0, 1), contrast=5.0)
    cells = bandmod.place_cells(found, ([0, 0, 0], [0.4, 0.4, 1.0]), 0.08, 9, 9, d50=0.01)
    assert len(cells) == 18 and sum(c.in_band for c in cells) == 9
    for c in cells:
        lo, hi = np.asarray(c.lo), np.asarray(c.hi)
        assert np.allclose(hi - lo, 0.08) and np.all(lo >= -1e-12) and np.all(hi <= [0.4, 0.4, 1.0 + 1e-12])
        if c.in_band:
            assert c.center[2] == pytest.approx(0.5)
        else:
            gap = min(abs(lo[2] - 0.55), abs(hi[2] - 0.45))
            assert gap >= 0.1 - 1e-12 and lo[2] >= 0.03 - 1e-12 and hi[2] <= 0.97 + 1e-12
    for a in range(18):
        for b in range(a):
            overlap = np.minimum(cells[a].hi, cells[b].hi) - np.maximum(cells[a].lo, cells[b].lo)
            assert np.any(overlap <= 1e-12), (cells[a], cells[b])


def test_too_many_cells_are_refused():
    found = bandmod.Band(center=0.5, thickness=0.1, normal=(0, 0, 1), contrast=5.0)
    with pytest.raises(ValueError, match="cells_in_band = 30: only 25"):
        bandmod.place_cells(found, ([0, 0, 0], [0.4, 0.4, 1.0]), 0.08, 30, 0, d50=0.01)
    with pytest.raises(ValueError, match="cells_in_host = 201: only 200"):
        bandmod.place_cells(found, ([0, 0, 0], [0.4, 0.4, 1.0]), 0.08, 1, 201, d50=0.01)


def test_cells_from_the_grains_of_a_snapshot():
    grains = sheared()
    found = bandmod.detect(grains)
    cells = bandmod.place_cells(found, grains, 0.08, 4, 4)  # d50 from the median radius: 0.02
    assert len(cells) == 8
    assert all(c.lo[2] >= grains.x[:, 2].min() + 0.06 - 1e-12 for c in cells if not c.in_band)
    with pytest.raises(ValueError, match="d50"):
        bandmod.place_cells(found, ([0, 0, 0], [0.4, 0.4, 1.0]), 0.08, 1, 1)


def test_weak_band_accepted_only_below_the_asked_contrast():
    weak = sheared(band_rotation=0.028)  # contrast about 1.4
    with pytest.raises(ValueError, match=r"ratio 1\.\d+ < 1.5.*min_band_contrast"):
        bandmod.detect(weak)
    found = bandmod.detect(weak, min_contrast=1.0)
    assert found.center == pytest.approx(0.5, abs=0.05) and 1.0 <= found.contrast < 1.5


@pytest.mark.parametrize("gap", [0.0, 0.5, 1.0])
def test_host_gap_is_kept(gap):
    found = bandmod.Band(center=0.5, thickness=0.1, normal=(0, 0, 1), contrast=5.0)
    cells = bandmod.place_cells(found, ([0, 0, 0], [0.4, 0.4, 1.0]), 0.08, 2, 8, d50=0.01, host_gap=gap)
    host = [c for c in cells if not c.in_band]
    nearest = min(min(abs(c.lo[2] - 0.55), abs(c.hi[2] - 0.45)) for c in host)
    assert nearest == pytest.approx(gap * 0.1, abs=1e-12)
    with pytest.raises(ValueError, match="host_gap = -1"):
        bandmod.place_cells(found, ([0, 0, 0], [0.4, 0.4, 1.0]), 0.08, 2, 8, d50=0.01, host_gap=-1)
