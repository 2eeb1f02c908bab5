"""Resolution-free Euler characteristic of the pore space of a sphere packing in a box.

For the closed box ``B`` and the solid ``S = (union of the balls) ∩ B`` the pore space is
``B \\ S``.  Additivity of the Euler characteristic (with compact supports) over
``B = (B \\ S) ∪ S`` and over the open 3-manifold ``B° \\ S`` and the open surface
``∂B \\ S`` gives

    chi(pore) = 1 + chi(S) - chi(S ∩ ∂B),

and inclusion-exclusion over the closed faces, edges and corners of the box (two faces meet
only along an edge, three only at a corner) gives
``chi(S ∩ ∂B) = sum_faces chi(S ∩ F) - sum_edges chi(S ∩ E) + sum_corners chi(S ∩ C)``.
Each of these sets is a finite union of closed convex sets (a ball cut by the box, a face, an
edge or a corner), so by the nerve theorem its chi is that of its nerve,
``sum over the subsets sigma of balls with a common point of (-1)^(|sigma| + 1)``.  Together:

    chi(pore) = 1 + sum_sigma (-1)^(|sigma|+1) [1 - #faces + #edges - #corners met by all of sigma],

the sum running over the cliques of balls with a common point in ``B``, of every size.

The voxel value of the paper (:func:`multiscale.topology.euler_characteristic` of ``~solid``)
converges to it on packings whose contacts, gaps and junctions are a few voxels deep (see
:func:`stable_subset`), but not on DEM packings with contact overlaps far below a voxel: the
thin pore wedge around each small contact neck digitises into spurious 26-connected loops whose
number grows with the resolution (two balls overlapping by 0.4 % of d50 along an oblique axis:
exact 2, voxel 0, -1, -3, -13 at 12, 24, 48, 96 voxels per d50).
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial import cKDTree

from multiscale._checks import brief
from multiscale.dem.data import Particles
from multiscale.topology import _nerve_kernels as _k
from multiscale.voxel import check_box, check_shift_count, wrapped_positions

__all__ = ["euler_exact", "euler_exact_cell", "nerve_stable", "periodic_images", "stable_subset"]

log = logging.getLogger(__name__)


def _boundary_cells() -> tuple[np.ndarray, np.ndarray]:
    """Codes (a base-3 digit per axis: 0 free, 1 at ``lo``, 2 at ``hi``) and dimensions of the
    box's 6 faces (face ``f`` fixes axis ``f // 2`` at side ``f % 2``), 12 edges and 8 corners."""
    faces = [(f % 2 + 1) * 3 ** (f // 2) for f in range(6)]
    edges = [s1 * 3**d1 + s2 * 3**d2 for d1 in range(3) for d2 in range(d1 + 1, 3) for s1 in (1, 2) for s2 in (1, 2)]
    corners = [a + 3 * b + 9 * c for a in (1, 2) for b in (1, 2) for c in (1, 2)]
    return (np.array(faces + edges + corners, dtype=np.int64),
            np.array([2] * 6 + [1] * 12 + [0] * 8, dtype=np.int64))


_CODES, _DIMS = _boundary_cells()


#: Most cliques (sets of balls with a common point in the box, of every size) :func:`euler_exact`
#: enumerates by default: ~0.7 us and at most ~100 bytes each, so about 3 s and a few hundred MB.  A
#: DEM unit cell of 10^5 grains has about 5 cliques per grain (grains, contacts, a few triples); only
#: balls overlapping far more than grains do (k of them sharing a point give 2^k - 1 cliques) go past it.
MAX_CLIQUES = 4_000_000

#: Rows of cliques :func:`_k.extend` may allocate at once (its output is bounded by the parents' degrees).
_CHUNK_ROWS = 1 << 20


def _real_array(name: str, value) -> np.ndarray:
    """``value`` as a float64 array; refuse text, complex, objects or ragged nesting (one line, named)."""
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{name}: not a numeric array ({str(exc).splitlines()[0]}); allowed: real numbers. "
                         "Hint: pass a float array of regular shape") from None
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name}: elements of type {arr.dtype}; allowed: real numbers (int or float). "
                         f"Hint: pass a float array{', e.g. its .real part' if arr.dtype.kind == 'c' else ''}")
    return arr.astype(np.float64)


def _real_scalar(name: str, value) -> float:
    """``value`` as a finite float, or a one-line ValueError naming it."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not np.isfinite(value):
        raise ValueError(f"{name} = {brief(value)}: must be a finite real number. Hint: pass a float")
    return float(value)


def _box(lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The box corners as float64 (3,) arrays, finite, ``hi > lo``."""
    lo, hi = _real_array("lo", lo), _real_array("hi", hi)
    if lo.shape != (3,) or hi.shape != (3,):
        raise ValueError(f"lo, hi: need 3 coordinates each, got shapes {lo.shape} and {hi.shape}. "
                         "Hint: pass [x, y, z] corners")
    check_box(lo, hi, unit="")  # any length unit here
    return lo, hi


def _validated(centers, radii, lo, hi, tol) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    c = _real_array("centers", centers)
    r = _real_array("radii", radii)
    if c.ndim != 2 or c.shape[1] != 3:
        raise ValueError(f"centers: shape {c.shape}, expected (N, 3)")
    if r.shape != (c.shape[0],):
        raise ValueError(f"radii: shape {r.shape}, expected ({c.shape[0]},) like centers")
    lo, hi = _box(lo, hi)
    if not (np.all(np.isfinite(c)) and np.all(np.isfinite(r))):
        raise ValueError("centers, radii: hold NaN or infinite values")
    if np.any(r <= 0):
        raise ValueError(f"radii: {int(np.sum(r <= 0))} are <= 0 (smallest {float(r.min())!r}); must be > 0")
    tol = _real_scalar("tol", tol)
    if not 0 <= tol < 1e-3:
        raise ValueError(f"tol = {tol!r}: must lie in [0, 1e-3) (a fraction of the box's longest edge)")
    return c, r, lo, hi


def _max_cliques(value) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"max_cliques = {brief(value)}: must be an int >= 1. Hint: the default is {MAX_CLIQUES}")
    return int(value)


def _next_level(level, ptr, idx, c, rho2, lo, hi, room: int, max_cliques: int) -> np.ndarray:
    """:func:`_k.extend` of ``level`` in chunks of bounded allocation, refusing more than ``room`` new cliques."""
    step = max(1, _CHUNK_ROWS // max(1, int(np.max(np.diff(ptr)))))
    parts, made = [], 0
    for start in range(0, len(level), step):
        part = _k.extend(np.ascontiguousarray(level[start:start + step]), ptr, idx, c, rho2, lo, hi)
        made += len(part)
        if made > room:
            raise ValueError(f"centers, radii: the nerve has more than max_cliques = {max_cliques} cliques (sets "
                             f"of balls with a common point in the box; already {max_cliques - room + made} up "
                             f"to {level.shape[1] + 1} balls each); allowed: at most max_cliques. Hint: the "
                             "balls overlap far more than grains do (check the radii's unit), or pass a larger "
                             "max_cliques for the time and memory (~1 us, ~100 bytes a clique)")
        parts.append(part)
    return np.concatenate(parts) if parts else np.zeros((0, level.shape[1] + 1), dtype=np.int64)


def _euler_terms(centers, radii, lo, hi, tol: float = 1e-9, max_cliques: int = MAX_CLIQUES) -> dict:
    """:func:`euler_exact` with its parts: ``{"chi", "balls", "simplices"}``, the last one row per
    clique size ``k = 1, 2, ...``: ``[cliques meeting in the box, (clique, face) pairs meeting,
    (clique, edge) pairs, (clique, corner) pairs]``.  Each count only grows with the radii, so
    equal ``simplices`` at radii ``r - delta`` and ``r + delta`` certify that the nerve -- hence
    chi -- is the same for every radius offset in between."""
    c, r, lo, hi = _validated(centers, radii, lo, hi, tol)
    max_cliques = _max_cliques(max_cliques)
    scale = float(np.max(hi - lo))
    c = (c - lo) / scale  # O(1) numbers: the tolerance is relative to the box
    rho = r / scale - tol
    lo, hi = np.zeros(3), (hi - lo) / scale
    keep = (rho > 0) & (np.sum((np.clip(c, lo, hi) - c) ** 2, axis=1) <= rho**2)
    c, rho = np.ascontiguousarray(c[keep]), rho[keep]
    rho2 = rho**2
    n = len(c)
    if n == 0:
        return {"chi": 1, "balls": 0, "simplices": []}
    pairs = cKDTree(c).query_pairs(2.0 * float(rho.max()), output_type="ndarray").astype(np.int64)
    pairs = pairs[np.sum((c[pairs[:, 0]] - c[pairs[:, 1]]) ** 2, axis=1) <= (rho[pairs[:, 0]] + rho[pairs[:, 1]]) ** 2]
    pairs = pairs[_k.pairs_meeting(np.ascontiguousarray(pairs), c, rho2, lo, hi)]
    both = np.concatenate([pairs, pairs[:, ::-1]]) if len(pairs) else np.zeros((0, 2), dtype=np.int64)
    both = both[np.lexsort((both[:, 1], both[:, 0]))]
    ptr = np.searchsorted(both[:, 0], np.arange(n + 1)).astype(np.int64)
    idx = np.ascontiguousarray(both[:, 1])
    masks = _k.ball_masks(c, rho2, lo, hi, _CODES)
    level = np.arange(n, dtype=np.int64)[:, None]
    if n > max_cliques:
        raise ValueError(f"centers: {n} balls meet the box, above max_cliques = {max_cliques}; allowed: at most "
                         "max_cliques cliques in all. Hint: pass a larger max_cliques, or a smaller box")
    total, counts, made = 0, [], n
    while len(level):
        corners, edges, faces = (int(v) for v in _k.boundary_counts(level, masks, c, rho2, lo, hi, _CODES, _DIMS))
        counts.append([len(level), faces, edges, corners])
        total += (-1) ** (level.shape[1] + 1) * (len(level) - faces + edges - corners)
        level = _next_level(level, ptr, idx, c, rho2, lo, hi, max_cliques - made, max_cliques)
        made += len(level)
    log.debug("euler_exact: %d balls meet the box; [cliques, on faces, edges, corners] per size %s", n, counts)
    return {"chi": 1 + total, "balls": n, "simplices": counts}


def euler_exact(centers, radii, lo, hi, *, tol: float = 1e-9, max_cliques: int = MAX_CLIQUES) -> int:
    """Euler characteristic of the closed box ``[lo, hi]`` minus a union of balls, exactly.

    chi = 1 + chi(S) - chi(S ∩ ∂B) for the solid ``S`` (the balls cut by the box ``B``), each
    term the alternating count of the nerve of the convex pieces -- the balls that have a
    common point in the box, on a face, on an edge, at a corner (see the module docstring).
    Cliques of every size are counted (in 3-D more than four balls can share a point).

    Convention: the pore is the *closed* box minus the balls, as the voxel value
    :func:`multiscale.topology.euler_characteristic` sees it (``~solid`` padded by solid, so a
    pore touching the cell face stops there and grains outside the box do not count).  Balls
    that merely touch (one another, or a face) do not join: every test is made on the closed
    balls shrunk by ``tol`` times the box's longest edge, i.e. the open balls up to ``tol``.
    Whether a set of balls meets is decided exactly (a finite enumeration of the supports of
    the minimum of the largest power over the box, see
    :mod:`multiscale.topology._nerve_kernels`), up to rounding (~1e-15 of the box).

    Parameters
    ----------
    centers : (N, 3) array_like
        Ball centres (any length unit, the same as ``radii``, ``lo``, ``hi``).
    radii : (N,) array_like
        Ball radii, > 0.
    lo, hi : (3,) array_like
        Box corners, ``hi > lo``.
    tol : float
        Contact tolerance as a fraction of the box's longest edge, in ``[0, 1e-3)``.
    max_cliques : int
        Most cliques (sets of balls with a common point in the box, of every size, single balls
        included) to enumerate, :data:`MAX_CLIQUES` by default: ``k`` balls sharing a point make
        ``2^k - 1`` of them, so heavily overlapping balls would take exponential time and memory.

    Returns
    -------
    int
        chi = components - tunnels + cavities of the pore space.

    Raises
    ------
    ValueError
        Wrong shapes, elements that are not real numbers (complex, text), non-finite values,
        radii <= 0, an empty box, ``tol`` out of range or not a number, or a nerve of more than
        ``max_cliques`` cliques (counted as they are enumerated, so refused early).

    References
    ----------
    Edelsbrunner, H. and Harer, J. (2010), Computational Topology, AMS, ch. III (nerve theorem)
    and IV (Euler characteristic with compact supports); Borsuk, K. (1948), On the imbedding of
    systems of compacta in simplicial complexes, Fund. Math. 35, 217-234.
    """
    return int(_euler_terms(centers, radii, lo, hi, tol, max_cliques)["chi"])


def nerve_stable(centers, radii, lo, hi, delta: float) -> bool:
    """Whether every radius offset in ``[-delta, delta]`` gives the same nerve, hence the same chi.

    Growing the balls only adds cliques and (clique, face/edge/corner) incidences, so equal counts
    of them at radii ``r - delta`` and ``r + delta`` prove the nerve constant in between.  A packing
    that is stable within two or three voxel edges is one whose voxel chi can converge to the exact
    one (its contacts, gaps and multiple junctions are resolvable).

    Parameters
    ----------
    centers, radii, lo, hi :
        As for :func:`euler_exact`.
    delta : float
        Radius offset, same unit, ``0 <= delta < min(radii)``.

    Returns
    -------
    bool

    Raises
    ------
    ValueError
        ``delta`` out of range, or bad input as for :func:`euler_exact`.
    """
    r = _real_array("radii", radii)
    if not 0 <= _real_scalar("delta", delta) < (r.min() if r.size else np.inf):
        raise ValueError(f"delta = {delta!r}: must lie in [0, smallest radius)")
    low = _euler_terms(centers, r - delta, lo, hi, 0.0)
    high = _euler_terms(centers, r + delta, lo, hi, 0.0)
    return low["balls"] == high["balls"] and low["simplices"] == high["simplices"]


def _counts(terms: dict) -> np.ndarray:
    rows = np.array(terms["simplices"], dtype=np.int64).reshape(-1, 4)
    return np.concatenate([[terms["balls"]], rows.ravel()])


def _with_minus_without(c, r, near, i, lo, hi, offset) -> np.ndarray:
    """Nerve counts of the balls ``near + [i]`` minus those of ``near``: the simplices holding ``i``."""
    with_i = _counts(_euler_terms(c[near + [i]], r[near + [i]] + offset, lo, hi, 0.0))
    without = _counts(_euler_terms(c[near], r[near] + offset, lo, hi, 0.0)) if near else np.zeros(1, np.int64)
    size = max(len(with_i), len(without))
    return np.pad(with_i, (0, size - len(with_i))) - np.pad(without, (0, size - len(without)))


def stable_subset(centers, radii, lo, hi, delta: float) -> np.ndarray:
    """Which balls to keep, in order, so that the kept packing is stable within ``+-delta``.

    Greedy: ball ``i`` is kept when the cliques (and face/edge/corner incidences) that it adds to
    the balls kept before it are the same at radii ``r - delta`` and ``r + delta`` -- only balls
    within reach of it can share a clique, so the test is local.  The kept packing then passes
    :func:`nerve_stable`: its contacts, gaps and junctions are resolvable at a voxel edge of about
    ``delta``, and its voxel chi can converge to :func:`euler_exact`.

    Parameters
    ----------
    centers, radii, lo, hi :
        As for :func:`euler_exact` (candidates in the order of preference).
    delta : float
        Radius offset, same unit, ``0 <= delta < min(radii)``.

    Returns
    -------
    ndarray of bool, shape (N,)

    Raises
    ------
    ValueError
        ``delta`` out of range, or bad input as for :func:`euler_exact`.
    """
    c, r, lo, hi = _validated(centers, radii, lo, hi, 0.0)
    if not 0 <= _real_scalar("delta", delta) < (r.min() if r.size else np.inf):
        raise ValueError(f"delta = {delta!r}: must lie in [0, smallest radius)")
    keep = np.zeros(len(r), dtype=bool)
    if not len(r):
        return keep
    tree = cKDTree(c)
    reach = r + float(r.max()) + 2.0 * delta
    for i in range(len(r)):
        near = [j for j in sorted(tree.query_ball_point(c[i], reach[i])) if keep[j]]
        keep[i] = np.array_equal(_with_minus_without(c, r, near, i, lo, hi, -delta),
                                 _with_minus_without(c, r, near, i, lo, hi, delta))
    return keep


def periodic_images(particles: Particles, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Centres and radii of the grains, and of their images across the periodic faces, that reach
    the box ``[lo, hi]`` (bounding-box test; as many periods away as the box needs).

    Parameters
    ----------
    particles : Particles
        The grains; images are taken along the axes where ``particles.periodic`` is set, with the
        period ``box_hi - box_lo``.
    lo, hi : array_like (3,)
        Corners of the box [m].

    Returns
    -------
    centers : ndarray (M, 3)
        Centres [m] of the grains and images whose bounding cube meets the box; a grain outside the
        specimen box along a periodic axis is first wrapped into it (:func:`multiscale.voxel.wrapped_positions`),
        so it counts once however many periods away it was given.
    radii : ndarray (M,)
        Their radii [m].

    Raises
    ------
    ValueError
        Corners that are not 3 finite coordinates with ``hi > lo``, or a box spanning more than
        :data:`multiscale.voxel.MAX_SHIFTS` periodic images.

    Examples
    --------
    A grain near the x = 0 face of a periodic unit box also reaches the box through its image
    one period along +x:

    >>> grain = Particles.from_spheres([[0.1, 0.5, 0.5]], np.array([0.2]), np.zeros(3), np.ones(3))
    >>> centers, radii = periodic_images(grain, [0, 0, 0], [1, 1, 1])
    >>> np.round(centers[:, 0], 12), radii
    (array([0.1, 1.1]), array([0.2, 0.2]))
    """
    lo, hi = _box(lo, hi)
    x, r, period = wrapped_positions(particles), particles.radius, particles.period
    ranges = []
    for d in range(3):
        if not particles.periodic[d] or particles.n == 0:
            ranges.append(range(0, 1))
            continue
        first = int(np.floor(np.min((lo[d] - r - x[:, d]) / period[d])))
        last = int(np.ceil(np.max((hi[d] + r - x[:, d]) / period[d])))
        ranges.append(range(first, last + 1))
    check_shift_count(ranges, lo, hi, particles)
    centers, radii = [], []
    for a in ranges[0]:
        for b in ranges[1]:
            for cc in ranges[2]:
                shifted = x + np.array([a, b, cc]) * period
                near = np.all((shifted - r[:, None] <= hi) & (shifted + r[:, None] >= lo), axis=1)
                centers.append(shifted[near])
                radii.append(r[near])
    return np.concatenate(centers), np.concatenate(radii)


def euler_exact_cell(particles: Particles, lo, hi, *, tol: float = 1e-9, max_cliques: int = MAX_CLIQUES) -> int:
    """Exact Euler characteristic of the pore space of a unit cell ``[lo, hi]`` [m] of a packing.

    The grains and their periodic images across the specimen's periodic faces (as
    :func:`multiscale.voxel.voxelize` paints them; both wrap a grain given outside the specimen box
    along a periodic axis into it first) are passed to :func:`euler_exact`; the voxel
    counterpart is ``euler_characteristic(~voxelize(particles, lo, hi, h))``.

    Parameters
    ----------
    particles : Particles
    lo, hi : (3,) array_like
        Cell corners [m].
    tol, max_cliques :
        As for :func:`euler_exact`.

    Returns
    -------
    int

    Raises
    ------
    ValueError
        As for :func:`periodic_images` and :func:`euler_exact`.
    """
    centers, radii = periodic_images(particles, lo, hi)
    return euler_exact(centers, radii, lo, hi, tol=tol, max_cliques=max_cliques)
