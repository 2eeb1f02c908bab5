"""Shear-band detection from rotation profiles, and unit-cell placement."""

import numpy as np
import pytest

from multiscale import band as bandmod
from multiscale.dem.data import Particles
from multiscale.errors import TooFewSlabs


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


# --------------------------------------------------------------------------- bad input: one line, never NaN/inf

BOX = ([0, 0, 0], [0.4, 0.4, 1.0])


def _one_line(excinfo, *words):
    msg = str(excinfo.value)
    assert "\n" not in msg, msg
    for w in words:
        assert w in msg, (w, msg)


def test_resting_host_is_refused_not_an_infinite_contrast():
    with pytest.raises(ValueError) as e:
        bandmod.detect(sheared(host_rotation=0.0), min_contrast=1.0)
    _one_line(e, "host level", "unbounded", "Hint")


@pytest.mark.parametrize("min_contrast", [1.0, 1.5])
def test_no_rotation_at_all_is_no_band(min_contrast):
    with pytest.raises(ValueError) as e:
        bandmod.detect(sheared(host_rotation=0.0, band_rotation=0.0), min_contrast=min_contrast)
    _one_line(e, "no shear band", "no grain rotates")


@pytest.mark.parametrize("value", [0, 0.5, np.nan, np.inf, "2"])
def test_min_contrast_must_be_finite_and_at_least_1(value):
    with pytest.raises(ValueError) as e:
        bandmod.detect(sheared(), min_contrast=value)
    _one_line(e, "min_contrast = ", ">= 1")


@pytest.mark.parametrize("layers", [-3, 1.5, np.nan, True])
def test_platen_layers_must_be_a_non_negative_integer(layers):
    with pytest.raises(ValueError) as e:
        bandmod.detect(sheared(), platen_layers=layers)
    _one_line(e, "platen_layers = ", "integer >= 0")


def test_exactly_flat_profile_accepted_at_contrast_1_gives_a_finite_band():
    """Every grain rotated alike (0.5 rad: the smoothed profile is exact where no slab is empty): the
    old code divided by zero weights; the band is the half-height run, its slabs weighed alike."""
    grains = sheared(n=200)
    flat = bandmod.Particles(ids=grains.ids, x=grains.x, radius=grains.radius, v=grains.v, omega=grains.omega,
                             rotation=np.tile([0.0, 0.0, 0.5], (grains.n, 1)), box_lo=grains.box_lo,
                             box_hi=grains.box_hi, periodic=grains.periodic)
    found = bandmod.detect(flat, min_contrast=1.0)
    assert found.contrast == 1.0 and 0 < found.center < 1 and 0 < found.thickness <= 1


def test_too_many_slabs_are_refused_before_allocating():
    with pytest.raises(ValueError) as e:
        bandmod.rotation_profile(sheared(n=100), bin_width=1e-12)
    _one_line(e, "bin_width = 1e-12", "at most 1000000", "Hint")
    with pytest.raises(ValueError) as e:
        bandmod.rotation_profile(sheared(n=100), bin_width="0.01")
    _one_line(e, "bin_width = ")


@pytest.mark.parametrize("kwargs,words", [
    ({"center": np.nan}, "Band.center = nan"),
    ({"thickness": -1.0}, "Band.thickness = -1.0"),
    ({"thickness": np.inf}, "Band.thickness = inf"),
    ({"contrast": np.inf}, "Band.contrast = inf"),
    ({"contrast": 0.5}, "Band.contrast = 0.5"),
    ({"axis": 5}, "Band.axis = 5"),
    ({"axis": 0}, "Band.normal = (0, 0, 1)"),
    ({"normal": (0, 1)}, "Band.normal = (0, 1)"),
])
def test_band_fields_are_checked(kwargs, words):
    fields = {"center": 0.5, "thickness": 0.1, "normal": (0, 0, 1), "contrast": 5.0, **kwargs}
    with pytest.raises(ValueError) as e:
        bandmod.Band(**fields)
    _one_line(e, words, "allowed")


def test_given_band_without_contrast_is_accepted():
    assert bandmod.Band(center=0.5, thickness=0.1, normal=(0, 0, 1), contrast=None).normal == (0.0, 0.0, 1.0)


@pytest.mark.parametrize("center", [3.0, -0.1])
def test_band_outside_the_specimen_is_refused(center):
    found = bandmod.Band(center=center, thickness=0.1, normal=(0, 0, 1), contrast=5.0)
    with pytest.raises(ValueError) as e:
        bandmod.place_cells(found, BOX, 0.08, 1, 1, d50=0.01)
    _one_line(e, f"band.center = {center}", "outside the specimen")
    with pytest.raises(ValueError) as e:
        bandmod.place_cells(found, sheared(n=500), 0.08, 1, 1)
    _one_line(e, "outside the specimen")


def test_band_cells_reaching_past_the_specimen_are_refused():
    found = bandmod.Band(center=0.02, thickness=0.01, normal=(0, 0, 1), contrast=5.0)
    with pytest.raises(ValueError) as e:
        bandmod.place_cells(found, BOX, 0.08, 1, 0, d50=0.01)
    _one_line(e, "cells_in_band = 1", "reach past the specimen")


@pytest.mark.parametrize("kwargs,words", [
    ({"platen_margin_d50": -10}, "platen_margin_d50 = -10"),
    ({"platen_margin_d50": np.nan}, "platen_margin_d50 = nan"),
    ({"n_in": np.nan}, "n_in = nan"),
    ({"n_in": 2.0}, "n_in = 2.0"),
    ({"n_out": -1}, "n_out = -1"),
    ({"cell_size": np.inf}, "cell_size = inf"),
    ({"d50": np.nan}, "d50 = nan"),
    ({"host_gap": np.nan}, "host_gap = nan"),
    ({"box": ([0, 0], [0.4, 0.4])}, "3 finite coordinates"),
    ({"box": ([0, 0, np.nan], [0.4, 0.4, 1.0])}, "3 finite coordinates"),
    ({"box": ([0, 0, 1.0], [0.4, 0.4, 0.0])}, "hi > lo"),
    ({"box": 5}, "box = 5"),
])
def test_place_cells_arguments_are_checked(kwargs, words):
    found = bandmod.Band(center=0.5, thickness=0.1, normal=(0, 0, 1), contrast=5.0)
    args = {"box": BOX, "cell_size": 0.08, "n_in": 2, "n_out": 4, "d50": 0.01, **kwargs}
    with pytest.raises(ValueError) as e:
        bandmod.place_cells(found, args.pop("box"), args.pop("cell_size"), args.pop("n_in"), args.pop("n_out"),
                            **args)
    _one_line(e, words)


def test_platen_layers_that_leave_too_few_slabs_are_refused_not_ignored():
    """50 slabs: 10 at each platen leave 30, 24 would leave 2 (the old code then kept all 50)."""
    assert bandmod.detect(sheared(), platen_layers=10).center == pytest.approx(0.5, abs=0.03)
    with pytest.raises(TooFewSlabs) as e:  # a ValueError the cells stage names as the scene's specimen
        bandmod.detect(sheared(), platen_layers=24)
    _one_line(e, "platen_layers = 24", "leaves 2 of the 50 slabs", "at most 23", "Hint")


def test_a_profile_of_fewer_than_three_slabs_is_refused():
    with pytest.raises(TooFewSlabs) as e:
        bandmod.detect(sheared(), bin_width=0.6, platen_layers=0)
    _one_line(e, "bin_width = 0.6", "2 slab(s)", "at least 3", "Hint")
    one = bandmod.Particles.from_spheres([[0, 0, 0.5e-3]], [5e-4], [0, 0, 0], [3e-3] * 3)
    one = bandmod.Particles(ids=one.ids, x=one.x, radius=one.radius, v=one.v, omega=one.omega,
                            rotation=[[0.0, 0.0, 0.1]], box_lo=one.box_lo, box_hi=one.box_hi, periodic=one.periodic)
    with pytest.raises(ValueError) as e:
        bandmod.detect(one)
    _one_line(e, "particles: all 1 grain centres lie at 0.0005 m along axis 2", "Hint")


@pytest.mark.parametrize("scale", [1e200, 1e-200, 1e-310, 1e306, 5e307])
def test_band_does_not_depend_on_the_scale_of_the_rotations(scale):
    """|rotation| and the slab sums in units of a power of two: 1e200 rad had overflowed to an inf / inf
    contrast, 1e-200 underflowed to "no grain rotates"; the profile's shape, and so the band, is
    scale-free up to the largest double (the rotations here are at most 0.36 rad before the scale)."""
    grains = sheared()
    scaled = bandmod.Particles(ids=grains.ids, x=grains.x, radius=grains.radius, v=grains.v, omega=grains.omega,
                               rotation=grains.rotation * scale, box_lo=grains.box_lo, box_hi=grains.box_hi,
                               periodic=grains.periodic)
    plain, found = bandmod.detect(grains), bandmod.detect(scaled)
    assert (found.center, found.thickness) == pytest.approx((plain.center, plain.thickness), rel=1e-12)
    assert found.contrast == pytest.approx(plain.contrast, rel=1e-6 if scale > 1e-300 else 1e-3)


def test_the_cells_stage_names_a_specimen_too_thin_for_a_band_as_the_scenes():
    """4 slabs of one grain diameter: detect refuses its platen layers; the cells stage says what the
    scene can change (its keys, not detect's arguments)."""
    from multiscale.scene import InputDataError
    from multiscale.voxel.stage import _detect_band

    grains = sheared()
    thin = bandmod.Particles(ids=grains.ids, x=grains.x * [1, 1, 0.08], radius=grains.radius, v=grains.v,
                             omega=grains.omega, rotation=grains.rotation, box_lo=grains.box_lo,
                             box_hi=[0.4, 0.4, 0.08], periodic=grains.periodic)
    with pytest.raises(InputDataError) as e:
        _detect_band(thin, 1.5, 0.02)
    _one_line(e, "specimen: ", "span 4 d50", "platen_layers = 1: leaves 2 of the 4 slabs", "specimen.aspect")
    assert _detect_band(grains, 1.5, 0.02).center == pytest.approx(0.5, abs=0.02)


def _packing(seed: int = 3, n: int = 400) -> Particles:
    rng = np.random.default_rng(seed)
    return Particles.from_spheres(rng.uniform([0, 0, 0], [8, 8, 6], (n, 3)), np.full(n, 0.45), [0, 0, 0], [8, 8, 6])


def test_follow_box_moves_a_box_with_a_rigid_translation_across_the_periodic_faces():
    """Every grain moved by t (wrapped into the periodic box): the box moves by t to round-off, and the
    moved box holds the same image (t in whole voxels of a power of two, so voxel centres are exact)."""
    from multiscale.voxel import voxelize

    before = _packing()
    t = np.array([3.5, -3.25, 0.5])  # under half the period along x and y (the minimum image)
    x = before.x + t
    x[:, :2] = np.mod(x[:, :2], 8.0)  # given wrapped, as LIGGGHTS dumps them
    after = Particles.from_spheres(x, before.radius, [0, 0, 0], [8, 8, 6.5])
    lo, hi = np.array([6.0, 1.0, 2.0]), np.array([8.0, 3.0, 4.0])
    moved_lo, moved_hi, grains = bandmod.follow_box(before, after, lo, hi)
    inside = np.all((before.x >= lo) & (before.x <= hi), axis=1).sum()
    assert grains == inside > 0
    np.testing.assert_allclose(moved_lo, lo + t, atol=1e-12)
    np.testing.assert_allclose(moved_hi, hi + t, atol=1e-12)
    h = 0.25
    same = voxelize(after, lo + t, hi + t, h)
    assert np.array_equal(same, voxelize(before, lo, hi, h))


def test_follow_box_takes_the_mean_displacement_of_the_grains_found_by_id():
    """Grains are matched by id, whatever their order; a grain missing from the other snapshot is left out."""
    before = _packing(n=50)
    shift = np.zeros((50, 3))
    shift[:, 2] = np.linspace(0.0, 1.0, 50)  # a non-uniform field: the box moves by its grains' mean
    order = np.random.default_rng(0).permutation(50)[:45]
    after = Particles(ids=before.ids[order], x=(before.x + shift)[order], radius=before.radius[order],
                      v=before.v[order], omega=before.omega[order], rotation=before.rotation[order],
                      box_lo=before.box_lo, box_hi=before.box_hi, periodic=before.periodic)
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([8.0, 8.0, 3.0])
    moved_lo, _, grains = bandmod.follow_box(before, after, lo, hi)
    kept = np.isin(before.ids, after.ids) & (before.x[:, 2] <= 3.0)
    assert grains == kept.sum()
    np.testing.assert_allclose(moved_lo - lo, [0.0, 0.0, shift[kept, 2].mean()], atol=1e-12)


def test_follow_box_finds_the_grains_of_a_box_past_a_periodic_face():
    """A box given one period along x away holds the grains of its periodic image."""
    before = _packing()
    lo, hi = np.array([8.5, 1.0, 1.0]), np.array([9.5, 3.0, 3.0])
    _, _, grains = bandmod.follow_box(before, before, lo, hi)
    assert grains == np.all((before.x >= lo - [8, 0, 0]) & (before.x <= hi - [8, 0, 0]), axis=1).sum() > 0


def _renumbered(particles: Particles, ids) -> Particles:
    return Particles(ids=np.asarray(ids), x=particles.x, radius=particles.radius, v=particles.v, omega=particles.omega,
                     rotation=particles.rotation, box_lo=particles.box_lo, box_hi=particles.box_hi,
                     periodic=particles.periodic)


@pytest.mark.parametrize("other, lo, hi, words", [
    ("empty", [0, 0, 0], [1, 1, 1], "other has none of their ids"),
    ("lower ids", [0, 0, 0], [8, 8, 6], "other has none of their ids"),
    ("repeated ids", [0, 0, 0], [1, 1, 1], "other: lists 1 grain ids more than once"),
    ("same", [0, 0, 7], [1, 1, 8], "holds no grain centre of reference"),
    ("same", [0, 0, 0], [0, 1, 1], "every hi must exceed lo"),
    ("same", [0, 0, np.nan], [1, 1, 1], "lo = "),
    ("same", [0, 0], [1, 1, 1], "lo = "),
    ("none", [0, 0, 0], [1, 1, 1], "other = None"),
])
def test_follow_box_refuses_what_it_cannot_follow(other, lo, hi, words):
    before = _packing()
    ids = np.arange(1, before.n + 1)
    ids[1] = ids[0]
    others = {"same": before, "none": None, "repeated ids": _renumbered(before, ids),
              "lower ids": _renumbered(before, before.ids - before.ids.max() - 1),  # every id below reference's
              "empty": Particles.from_spheres(np.zeros((0, 3)), np.zeros(0), [0, 0, 0], [8, 8, 6])}
    with pytest.raises(ValueError, match=words) as info:
        bandmod.follow_box(before, others[other], lo, hi)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("center, thickness, band", [
    (0.5, 0.2, (0.5003311659574061, 0.20000000000000004, 15.071205783229832)),
    (0.37, 0.12, (0.3704134437734044, 0.10000000000000002, 14.926967962757205)),
])
def test_profile_band_is_the_rule_detect_applies_to_the_rotations(center, thickness, band):
    """detect is profile_band of the rotation profile without the platens' slabs, and both give the bands
    detect gave before it called profile_band's rule (pinned from commit f1dba0c, bit for bit)."""
    grains = sheared(center, thickness)
    centres, values, _ = bandmod.rotation_profile(grains)
    found = bandmod.detect(grains)
    assert (found.center, found.thickness, found.contrast) == band
    assert bandmod.profile_band(centres[1:-1], values[1:-1]) == found


def test_profile_band_finds_a_block_profile_and_gives_no_contrast_without_a_host_level():
    centres = np.arange(20) + 0.5
    values = np.where(np.abs(centres - 12.5) < 3, 5.0, 0.0)  # 5 slabs of 5, the rest 0
    found = bandmod.profile_band(centres, values)
    assert found.center == pytest.approx(12.5) and found.thickness == pytest.approx(5.0)
    assert found.contrast is None  # host level 0: no ratio


@pytest.mark.parametrize("centres, values, words", [
    ([0, 1, 3], [1, 2, 1], "increasing evenly"),
    ([2, 1, 0], [1, 2, 1], "increasing evenly"),
    ([0, 1, 2, 3], [1, 2, 1], "for 3 values"),
    ([0, 1], [1, 2], "at least 3 slabs"),
    ([0, 1, 2], [1, np.nan, 1], "values = "),
    ([[0, 1, 2]], [[1, 2, 1]], "centres = "),
])
def test_profile_band_refuses_what_is_not_a_profile(centres, values, words):
    with pytest.raises(ValueError, match=words) as info:
        bandmod.profile_band(centres, values)
    assert "\n" not in str(info.value)


def test_profile_band_refuses_a_bad_axis_and_gives_no_contrast_for_a_compacting_profile():
    with pytest.raises(ValueError, match="axis"):
        bandmod.profile_band([0, 1, 2], [1, 2, 1], axis=3)
    found = bandmod.profile_band(np.arange(7.0), [-3, -3, -2, -1, -2, -3, -3])  # no slab above 0
    assert found.center == pytest.approx(3.0) and found.contrast is None


def test_displacements_match_by_id_and_flag_the_missing():
    before = _packing(n=20)
    keep = np.arange(20) % 3 != 0
    rows = np.flatnonzero(keep)[::-1]  # other lists its grains in another order
    after = Particles(ids=before.ids[rows], x=before.x[rows] + [0.1, 0.0, -0.2], radius=before.radius[rows],
                      v=before.v[rows], omega=before.omega[rows], rotation=before.rotation[rows],
                      box_lo=before.box_lo, box_hi=before.box_hi, periodic=before.periodic)
    found, u = bandmod.displacements(before, after)
    assert found.tolist() == keep.tolist()
    np.testing.assert_allclose(u[found], np.tile([0.1, 0.0, -0.2], (keep.sum(), 1)), atol=1e-12)
    assert np.isnan(u[~found]).all()


def test_displacements_refuse_a_reference_that_lists_an_id_twice():
    before = _packing(n=20)
    ids = before.ids.copy()
    ids[5] = ids[4]
    with pytest.raises(ValueError, match="reference: lists 1 grain ids more than once"):
        bandmod.displacements(_renumbered(before, ids), before)


def _sheared_pair(n=20000, seed=1, center=5.0, thickness=2.0, shear=1.0, rise=0.02):
    """Grains (slabs of 0.2) before and after a shear localised in a band: u_x and u_z grow linearly across
    it, 0 below (the rise small, so that the band lies where it was in the grains' frame after it too)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform([0, 0, 0], [4, 4, 10], (n, 3))
    before = Particles.from_spheres(x, np.full(n, 0.1), [0, 0, 0], [4, 4, 10])
    across = np.clip((x[:, 2] - (center - thickness / 2)) / thickness, 0.0, 1.0)[:, None]
    after = Particles.from_spheres(x + across * [shear, 0.0, rise], before.radius, [0, 0, 0], [4, 4, 10 + rise])
    return before, after


def test_localisation_finds_where_a_shear_was_imposed_and_its_shares():
    """A shear and rise imposed across z = 4 ... 6 of 10: both bands there (to a slab), all of both taken up
    across a band of that place (to the slab means' interpolation at the kinks, w / (2 thickness) = 0.05),
    and a band twice as thick, its faces where nothing moves relative to them, all of it exactly."""
    before, after = _sheared_pair()
    band = bandmod.Band(center=5.0, thickness=2.0, normal=(0.0, 0.0, 1.0), contrast=None)
    found = bandmod.localisation(before, after, band)
    for kind in (found.shear_strain, found.dilation):
        assert abs(kind.center - 5.0) < 0.2 and abs(kind.thickness - 2.0) <= 0.4, kind
    assert found.shear_share == pytest.approx(1.0, abs=0.06) and found.rise_share == pytest.approx(1.0, abs=0.06)
    assert found.height_share == pytest.approx(2.0 / 9.6, rel=0.02)  # the slabs' span: the height less the platens'
    wide = bandmod.localisation(before, after, bandmod.Band(center=5.0, thickness=4.0, normal=(0.0, 0.0, 1.0),
                                                             contrast=None))
    assert wide.shear_share == pytest.approx(1.0, abs=1e-9) and wide.height_share > found.height_share
    # the shear's sense does not matter: the profile is taken along it
    back = after.x.copy()
    back[:, 0] = 2 * before.x[:, 0] - after.x[:, 0]  # the same shear along -x
    reverse = Particles.from_spheres(back, before.radius, after.box_lo, after.box_hi)
    assert bandmod.localisation(before, reverse, band) == found


@pytest.mark.parametrize("change, words", [
    ("band", "band = "),
    ("layers", "platen_layers = 24"),
    ("still", "did not shear"),
])
def test_localisation_refuses_what_it_cannot_compare(change, words):
    before, after = _sheared_pair()
    band = bandmod.Band(center=5.0, thickness=2.0, normal=(0.0, 0.0, 1.0), contrast=None)
    kwargs = {"platen_layers": 24} if change == "layers" else {}  # of 50 slabs
    with pytest.raises(ValueError, match=words) as info:
        bandmod.localisation(before, before if change == "still" else after, None if change == "band" else band,
                             **kwargs)
    assert "\n" not in str(info.value)


def test_localisation_of_a_shear_without_rise_and_of_a_compacting_one():
    """No change of height: no rise share, the shear's band as before; a specimen compacting across the band:
    its dilation band is where it compacts (the profile taken in the sense of the height's change)."""
    band = bandmod.Band(center=5.0, thickness=2.0, normal=(0.0, 0.0, 1.0), contrast=None)
    flat = bandmod.localisation(*_sheared_pair(rise=0.0), band)
    assert flat.rise_share is None and abs(flat.shear_strain.center - 5.0) < 0.2
    squeezed = bandmod.localisation(*_sheared_pair(rise=-0.02), band)
    assert abs(squeezed.dilation.center - 5.0) < 0.2 and squeezed.rise_share == pytest.approx(1.0, abs=0.06)


def test_a_band_that_holds_another_covers_all_of_it_not_more():
    """covers is the overlap over the other's thickness, clipped to [0, 1]: rounding of the faces (this pair
    gives 1 + 1 ulp unclipped) does not put it past 1, and disjoint bands give 0."""
    inner = bandmod.Band(center=0.2206, thickness=0.07324, normal=(0.0, 0.0, 1.0), contrast=None)
    outer = bandmod.Band(center=0.2206, thickness=0.1, normal=(0.0, 0.0, 1.0), contrast=None)
    assert outer.covers(inner) == 1.0 and inner.covers(outer) == pytest.approx(0.7324)
    assert inner.covers(bandmod.Band(center=1.0, thickness=0.1, normal=(0.0, 0.0, 1.0), contrast=None)) == 0.0
