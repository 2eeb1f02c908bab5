"""Exact (resolution-free) Euler characteristic of a box minus balls: shapes of known chi, the
common-point test against a generic optimiser, and convergence of the voxel chi to it."""

import numpy as np
import pytest
from scipy.optimize import minimize

from multiscale.dem.data import Particles
from multiscale.topology import euler_characteristic, euler_exact, euler_exact_cell
from multiscale.topology import _nerve_kernels
from multiscale.topology.exact import _euler_terms, nerve_stable, stable_subset
from multiscale.voxel import voxelize

LO, HI = [0.0, 0.0, 0.0], [10.0, 10.0, 10.0]


def chain(a, b, n):
    return np.linspace(a, b, n)


def ring(center, radius, n, axes=(0, 1)):
    t = 2 * np.pi * np.arange(n) / n
    pts = np.tile(np.asarray(center, float), (n, 1))
    pts[:, axes[0]] += radius * np.cos(t)
    pts[:, axes[1]] += radius * np.sin(t)
    return pts


# chi(pore) = 1 + chi(S) - chi(S ∩ ∂B) for the solid S, each shape derived by hand:
SHAPES = {
    # S a ball, no boundary: 1 + 1 - 0; the pore has one cavity
    "one ball inside": ([[5, 5, 5]], [2], 2),
    # two balls: 1 + 2 - 0
    "two disjoint balls": ([[3, 3, 3], [7, 7, 7]], [2, 2], 3),
    # a cap cut out of the box: 1 + 1 - 1 (one disc on the face)
    "ball through one face": ([[5, 5, 0.5]], [2], 1),
    # one spherical triangle on the three faces: 1 + 1 - 1
    "ball covering a corner": ([[0.5, 0.5, 0.5]], [2], 1),
    "ball covering an edge": ([[0.5, 0.5, 5]], [2], 1),
    # S = B: the pore is empty, 1 + 1 - chi(sphere) = 0
    "ball containing the box": ([[5, 5, 5]], [20], 0),
    # six discs on the faces, 1 + 1 - 6; the pore is the 8 corners joined along the 12 edges: 8 - 12
    "ball through all six faces": ([[5, 5, 5]], [5.5], -4),
    # a rod through the box from z = 0 to z = 10: a tunnel, 1 + 1 - 2
    "rod face to face": (chain([5, 5, 0], [5, 5, 10], 11), [0.7] * 11, 0),
    # the same rod stopping inside: a dent, 1 + 1 - 1
    "rod from one face": (chain([5, 5, 0], [5, 5, 5], 6), [0.7] * 6, 1),
    # from the face x = 0 to the face y = 0 (an L): a tunnel again, 1 + 1 - 2
    "bent rod, adjacent faces": (np.concatenate([chain([0, 5, 5], [5, 5, 5], 6), chain([5, 4, 5], [5, 0, 5], 5)]),
                                 [0.7] * 11, 0),
    # a solid torus inside: chi(S) = 0 (a circle), 1 + 0 - 0; the pore has one tunnel and one cavity
    "ring inside": (ring([5, 5, 5], 3, 12), [0.9] * 12, 1),
    # a ring cut by the face z = 0: S is an arc (chi 1) meeting the face in two discs, 1 + 1 - 2
    "ring cut by a face": (ring([5, 5, 1], 3, 12, axes=(0, 2)), [0.9] * 12, 0),
    # DEM-like contacts (overlap 0.2 % of d50), no common point of three (circumradius 1.15 r > r):
    # a triangle is a solid loop, 1 + (3 - 3) - 0; a tetrahedron's six edges, 1 + (4 - 6) - 0
    "triangle of DEM contacts": (5 + 1.996 * np.array([[0, 0, 0], [1, 0, 0], [0.5, 0.75**0.5, 0]]), [1] * 3, 1),
    "tetrahedron of DEM contacts": (5 + 1.996 * np.array([[0, 0, 0], [1, 0, 0], [0.5, 0.75**0.5, 0],
                                                          [0.5, 0.75**0.5 / 3, (2 / 3) ** 0.5]]), [1] * 4, -1),
    # exactly tangent balls do not join (the closed box minus the open balls): as two disjoint
    "two tangent balls": ([[3, 5, 5], [7, 5, 5]], [2, 2], 3),
    # a ball tangent to a face does not reach it: as one ball inside
    "ball tangent to a face": ([[5, 5, 2]], [2], 2),
}


@pytest.mark.parametrize("name", list(SHAPES))
def test_shapes_of_known_chi(name):
    centers, radii, chi = SHAPES[name]
    assert euler_exact(centers, radii, LO, HI) == chi


def test_rod_nerve_is_a_path():
    # 11 balls, 10 overlapping consecutive pairs, no triple: the nerve counts of the rod
    terms = _euler_terms(*SHAPES["rod face to face"][:2], LO, HI)
    assert terms["simplices"] == [[11, 2, 0, 0], [10, 0, 0, 0]]


def test_large_cliques_are_not_truncated():
    # six balls around one point: the nerve is the full 5-simplex (chi 1), cliques of every size
    rng = np.random.default_rng(0)
    centers = 5.0 + rng.normal(0.0, 0.1, (6, 3))
    terms = _euler_terms(centers, [1.0] * 6, LO, HI)
    assert [row[0] for row in terms["simplices"]] == [6, 15, 20, 15, 6, 1]
    assert terms["chi"] == 2


def test_any_units_and_order():
    centers, radii, chi = SHAPES["ring cut by a face"]
    perm = np.random.default_rng(1).permutation(len(radii))
    scale, shift = 1e-3, np.array([0.3, -2.0, 7.0])
    moved = np.asarray(centers)[perm] * scale + shift
    assert euler_exact(moved, np.asarray(radii)[perm] * scale, np.asarray(LO) * scale + shift,
                       np.asarray(HI) * scale + shift) == chi


def test_balls_outside_the_box_are_ignored_and_no_ball_is_the_box():
    assert euler_exact(np.zeros((0, 3)), np.zeros(0), LO, HI) == 1
    assert euler_exact([[5, 5, 15], [-4, 5, 5]], [3, 3], LO, HI) == 1


@pytest.mark.parametrize("bad, match", [
    (dict(centers=[[1, 2]]), "centers"), (dict(radii=[-1.0]), "radii"),
    (dict(hi=[10, 0, 10]), "every hi must exceed lo"), (dict(tol=0.1), "tol"),
])
def test_bad_input_is_refused(bad, match):
    args = dict(centers=[[5, 5, 5]], radii=[1.0], lo=LO, hi=HI, tol=1e-9) | bad
    with pytest.raises(ValueError, match=match):
        euler_exact(args["centers"], args["radii"], args["lo"], args["hi"], tol=args["tol"])


def _min_max_power(c, rho2, lo, hi, rng):
    """min over the box of max_i |x - c_i|^2 - rho_i^2 by SLSQP (a generic optimiser), best of 3 starts."""
    cons = [{"type": "ineq", "fun": lambda z, i=i: z[3] - np.sum((z[:3] - c[i]) ** 2) + rho2[i]} for i in range(len(c))]
    best = np.inf
    for start in range(3):
        x0 = rng.uniform(lo, hi) if start else np.clip(c.mean(axis=0), lo, hi)
        res = minimize(lambda z: z[3], np.r_[x0, np.max(np.sum((x0 - c) ** 2, axis=1) - rho2)], method="SLSQP",
                       constraints=cons, bounds=[(a, b) for a, b in zip(lo, hi)] + [(None, None)],
                       options={"ftol": 1e-12, "maxiter": 300})
        x = np.clip(res.x[:3], lo, hi)
        best = min(best, float(np.max(np.sum((x - c) ** 2, axis=1) - rho2)))
    return best


def test_common_point_test_agrees_with_an_optimiser():
    """1-6 random balls in a random box, face, edge or corner of the unit cube: the exact support
    enumeration and SLSQP agree wherever the optimum is not within 1e-6 of a touch."""
    rng = np.random.default_rng(7)
    decided, lo, hi = 0, np.zeros(3), np.ones(3)
    region_lo, region_hi = np.empty(3), np.empty(3)
    for _ in range(150):
        k = int(rng.integers(1, 7))
        c, r = rng.uniform(-0.5, 1.5, (k, 3)), rng.uniform(0.3, 1.2, k)
        _nerve_kernels._region(lo, hi, int(rng.integers(0, 27)), region_lo, region_hi)
        value = _min_max_power(c, r**2, region_lo, region_hi, rng)
        if abs(value) > 1e-6:
            decided += 1
            assert _nerve_kernels.meets(c, r**2, np.arange(k), k, region_lo, region_hi) == (value < 0), (c, r)
    assert decided > 120


@pytest.fixture(scope="module")
def lattice_packing():
    """A resolvable packing of d50 ~ 1 around the cell [0, 3]^3: a jittered cubic lattice (spacing 1,
    0.1 inside the low faces) of balls of radius 0.57-0.60 -- axis neighbours overlap by 0.14-0.2,
    diagonal ones are 0.21-0.27 apart -- thinned to the balls that keep the nerve stable within
    1.5 voxels at 32 voxels per d50."""
    rng = np.random.default_rng(11)
    centers = np.indices((5, 5, 5)).reshape(3, -1).T - 0.9 + rng.normal(0.0, 0.02, (125, 3))
    radii = rng.uniform(0.57, 0.60, 125)
    keep = stable_subset(centers, radii, [0] * 3, [3] * 3, 1.5 / 32)
    return centers[keep], radii[keep]


def test_stable_subset_is_stable(lattice_packing):
    centers, radii = lattice_packing
    assert len(radii) >= 110  # of 125: the lattice is mostly kept
    assert nerve_stable(centers, radii, [0] * 3, [3] * 3, 1.5 / 32)


def test_voxel_chi_converges_to_the_exact_one(lattice_packing):
    """On the resolvable packing the 26-connected voxel chi of the pore converges to the exact
    value: within 2 % at 32 voxels per d50 (the acceptance of issue 14)."""
    centers, radii = lattice_packing
    exact = euler_exact(centers, radii, [0] * 3, [3] * 3)
    grains = Particles.from_spheres(centers, radii, [0] * 3, [3] * 3, (False,) * 3)
    voxel = euler_characteristic(~voxelize(grains, [0] * 3, [3] * 3, 1.0 / 32), 26)
    assert exact <= -20  # a pore space with many tunnels
    assert abs(voxel - exact) <= 0.02 * abs(exact)


def test_cell_across_a_periodic_face(lattice_packing):
    """The same packing moved to straddle the periodic x and y faces of the specimen [0, 5]^2 x [0, 4]
    and wrapped into it: the cell sees the grains of the other side (their images one period away
    stay 1 d50 clear of it), so its chi is the unwrapped one, also one period away, and the voxel one."""
    centers, radii = lattice_packing
    lo, hi = np.array([3.5, 4.0, 0.5]), np.array([6.5, 7.0, 3.5])
    moved = centers + lo
    exact = euler_exact(moved, radii, lo, hi)
    wrapped = moved.copy()
    wrapped[:, :2] = np.mod(wrapped[:, :2], 5.0)
    grains = Particles.from_spheres(wrapped, radii, [0, 0, 0], [5, 5, 4], (True, True, False))
    assert euler_exact_cell(grains, lo, hi) == exact == euler_exact(centers, radii, [0] * 3, [3] * 3)
    assert euler_exact_cell(grains, lo - [5, 5, 0], hi - [5, 5, 0]) == exact
    voxel = euler_characteristic(~voxelize(grains, lo, hi, 1.0 / 32), 26)
    assert abs(voxel - exact) <= 0.02 * abs(exact)


@pytest.mark.parametrize("bad, match", [
    (dict(tol="a"), r"tol = 'a': must be a finite real number"),
    (dict(centers=[[5 + 1j, 5, 5]]), r"centers: elements of type complex128; allowed: real numbers"),
    (dict(lo=[0, 0]), r"lo, hi: need 3 coordinates each"),
    (dict(lo=[np.nan] * 3), r"hold NaN or infinite values; allowed: finite coordinates"),
])
def test_bad_types_are_one_line_errors(bad, match):
    args = dict(centers=[[5, 5, 5]], radii=[1.0], lo=LO, hi=HI, tol=1e-9) | bad
    with pytest.raises(ValueError, match=match) as info:
        euler_exact(args["centers"], args["radii"], args["lo"], args["hi"], tol=args["tol"])
    assert "\n" not in str(info.value)


def test_a_nerve_above_max_cliques_is_refused_early():
    # 24 balls around one point: 2^24 - 1 cliques (the old code ran out of memory)
    centers = 0.5 + 1e-3 * np.random.default_rng(0).standard_normal((24, 3))
    with pytest.raises(ValueError, match=r"nerve has more than max_cliques = 4000000 cliques .* Hint"):
        euler_exact(centers, np.full(24, 0.3), [0] * 3, [1] * 3)
    # six balls: 63 cliques, refused below that and counted exactly above
    six = 5.0 + np.random.default_rng(0).normal(0.0, 0.1, (6, 3))
    with pytest.raises(ValueError, match="max_cliques = 62"):
        euler_exact(six, [1.0] * 6, LO, HI, max_cliques=62)
    assert euler_exact(six, [1.0] * 6, LO, HI, max_cliques=63) == 2
    with pytest.raises(ValueError, match="max_cliques = 0: must be an int >= 1"):
        euler_exact(six, [1.0] * 6, LO, HI, max_cliques=0)


def test_cell_corners_are_checked_before_the_images():
    grains = Particles.from_spheres([[0.5, 0.5, 0.5]], [0.3], [0] * 3, [1] * 3, (True, True, True))
    with pytest.raises(ValueError, match=r"box lo = \[nan, nan, nan\].*finite coordinates"):
        euler_exact_cell(grains, [np.nan] * 3, [1] * 3)
    with pytest.raises(ValueError, match=r"lo, hi: need 3 coordinates each, got shapes \(2,\) and \(3,\)"):
        euler_exact_cell(grains, [0, 0], [1] * 3)


def test_voxelize_and_exact_agree_on_a_cell_periods_away():
    """A cell three periods along every periodic axis sees the grain (old voxelize: 0 voxels, chi 2),
    and a grain given periods outside the box is wrapped into it by both."""
    grains = Particles.from_spheres([[0.5, 0.5, 0.5]], [0.3], [0] * 3, [1] * 3, (True, True, True))
    far = np.array([3.0] * 3)
    assert euler_exact_cell(grains, far, far + 1) == 2
    assert voxelize(grains, far, far + 1, 0.1).sum() == voxelize(grains, [0] * 3, [1] * 3, 0.1).sum() > 0
    moved = Particles.from_spheres([[0.5, 0.5, 0.5]], [0.3], [0] * 3, [1] * 3, (True, True, True))
    object.__setattr__(moved, "x", np.array([[3.5, -4.5, 0.5]]))  # as a record read without checks could hold
    assert euler_exact_cell(moved, [0] * 3, [1] * 3) == 2
    assert np.array_equal(voxelize(moved, [0] * 3, [1] * 3, 0.1), voxelize(grains, [0] * 3, [1] * 3, 0.1))
