"""Numba kernels of :mod:`multiscale.topology.exact` (arrays and scalars only).

The central test, :func:`meets`, decides whether closed balls have a common point in an
axis-aligned box, some of whose axes may be degenerate (``lo[d] == hi[d]``: a face, an
edge or a corner of the cell).  It minimises the largest power
``F(x) = max_i |x - c_i|^2 - rho_i^2`` over the box exactly: by the KKT conditions and
Caratheodory's theorem the minimiser is fixed by a *support* of at most four linearly
independent active constraints -- ``na`` balls of equal power and ``4 - na`` or fewer box
planes -- and is then the point of the affine set they define nearest to the first ball's
centre.  Every support is tried; each candidate is clipped into the box, so ``F`` there is
an upper bound attained at a genuine point of the box, and the smallest one is the minimum.
The balls meet in the box when some candidate has ``F <= 0`` (then that point is a witness).
"""

import numba as nb
import numpy as np

#: A pivot below this fraction of the Gram matrix's trace marks a dependent support (skipped).
_PIVOT = 1e-14


@nb.njit(cache=True)
def _power_max(c, rho2, members, m, x):  # pragma: no cover - compiled
    """``max_t |x - c[members[t]]|^2 - rho2[members[t]]`` over ``t < m``."""
    best = -np.inf
    for t in range(m):
        i = members[t]
        d0 = x[0] - c[i, 0]
        d1 = x[1] - c[i, 1]
        d2 = x[2] - c[i, 2]
        p = d0 * d0 + d1 * d1 + d2 * d2 - rho2[i]
        if p > best:
            best = p
    return best


@nb.njit(cache=True)
def _min_norm(rows, rhs, q, u):  # pragma: no cover - compiled
    """``u`` = the least-norm solution of ``rows[:q] @ u = rhs[:q]`` (q <= 3); False if dependent."""
    g = np.empty((3, 4))
    trace = 0.0
    for a in range(q):
        for b in range(q):
            g[a, b] = rows[a, 0] * rows[b, 0] + rows[a, 1] * rows[b, 1] + rows[a, 2] * rows[b, 2]
        g[a, q] = rhs[a]
        trace += g[a, a]
    for col in range(q):  # Gaussian elimination with partial pivoting on [G | rhs]
        piv = col
        for r in range(col + 1, q):
            if abs(g[r, col]) > abs(g[piv, col]):
                piv = r
        if abs(g[piv, col]) <= _PIVOT * trace:
            return False
        if piv != col:
            for k in range(q + 1):
                g[col, k], g[piv, k] = g[piv, k], g[col, k]
        for r in range(col + 1, q):
            f = g[r, col] / g[col, col]
            for k in range(col, q + 1):
                g[r, k] -= f * g[col, k]
    y = np.zeros(3)
    for r in range(q - 1, -1, -1):
        s = g[r, q]
        for k in range(r + 1, q):
            s -= g[r, k] * y[k]
        y[r] = s / g[r, r]
    for d in range(3):
        u[d] = 0.0
        for a in range(q):
            u[d] += rows[a, d] * y[a]
    return True


@nb.njit(cache=True)
def _support_point(c, rho2, members, pick, na, code, lo, hi, x):  # pragma: no cover - compiled
    """Candidate ``x`` of one support: balls ``members[pick[:na]]`` of equal power and the box
    planes of ``code`` (base-3 digit per axis: 0 free, 1 ``lo``, 2 ``hi``), clipped into the box.
    False when the support is dependent or holds more than three equations."""
    rows = np.empty((3, 3))
    rhs = np.empty(3)
    a = members[pick[0]]
    q = np.int64(0)  # not the literal 0: numba would also compile _min_norm for q = Literal[int](0)
    for t in range(1, na):
        i = members[pick[t]]
        if q == 3:
            return False
        e2 = 0.0
        for d in range(3):
            rows[q, d] = c[i, d] - c[a, d]
            e2 += rows[q, d] * rows[q, d]
        rhs[q] = 0.5 * (e2 - rho2[i] + rho2[a])  # |x-c_i|^2 - rho_i^2 = |x-c_a|^2 - rho_a^2, in x - c_a
        q += 1
    digits = code
    for d in range(3):
        state = digits % 3
        digits //= 3
        if state == 0:
            continue
        if state == 2 and hi[d] == lo[d]:
            return False  # the same plane as state 1
        if q == 3:
            return False
        rows[q, 0] = 0.0
        rows[q, 1] = 0.0
        rows[q, 2] = 0.0
        rows[q, d] = 1.0
        rhs[q] = (lo[d] if state == 1 else hi[d]) - c[a, d]
        q += 1
    u = np.zeros(3)
    if q > 0 and not _min_norm(rows, rhs, q, u):
        return False
    for d in range(3):
        x[d] = min(max(c[a, d] + u[d], lo[d]), hi[d])
    return True


@nb.njit(cache=True)
def meets(c, rho2, members, m, lo, hi):  # pragma: no cover - compiled
    """True when the closed balls ``members[:m]`` (centres ``c``, squared radii ``rho2``) have a
    common point in the box ``[lo, hi]`` (``lo[d] == hi[d]`` allowed).  See the module docstring."""
    x = np.empty(3)
    pick = np.zeros(4, dtype=np.int64)
    for na in range(1, min(m, 4) + 1):
        for t in range(na):
            pick[t] = t
        while True:
            for code in range(27):
                if _support_point(c, rho2, members, pick, na, code, lo, hi, x):
                    if _power_max(c, rho2, members, m, x) <= 0.0:
                        return True
            # next combination of na out of m, in lexicographic order
            t = na - 1
            while t >= 0 and pick[t] == m - na + t:
                t -= 1
            if t < 0:
                break
            pick[t] += 1
            for s in range(t + 1, na):
                pick[s] = pick[s - 1] + 1
    return False


@nb.njit(cache=True)
def _region(lo, hi, fixed_code, out_lo, out_hi):  # pragma: no cover - compiled
    """The face/edge/corner of ``fixed_code`` (base-3 digit per axis: 0 free, 1 at lo, 2 at hi)."""
    digits = fixed_code
    for d in range(3):
        state = digits % 3
        digits //= 3
        out_lo[d] = hi[d] if state == 2 else lo[d]
        out_hi[d] = lo[d] if state == 1 else hi[d]


@nb.njit(cache=True)
def boundary_met(c, rho2, members, m, lo, hi, codes, dims, mask, counts):  # pragma: no cover - compiled
    """Add to ``counts[dim]`` the faces (2), edges (1) and corners (0) of the box where the balls
    ``members[:m]`` have a common point.  ``codes``/``dims`` list the 26 boundary cells (the 6
    faces first, face ``f`` fixing axis ``f // 2`` at side ``f % 2``); only the cells whose bit is
    set in ``mask`` (those every ball reaches) are tested, and an edge or corner only when every
    face through it was met."""
    rlo = np.empty(3)
    rhi = np.empty(3)
    met = np.zeros(codes.shape[0], dtype=np.bool_)
    for k in range(codes.shape[0]):
        if not (mask >> k) & 1:
            continue
        ok = True
        if dims[k] < 2:
            for f in range(6):
                if (codes[k] // 3 ** (f // 2)) % 3 == f % 2 + 1 and not met[f]:
                    ok = False
        if ok:
            _region(lo, hi, codes[k], rlo, rhi)
            if meets(c, rho2, members, m, rlo, rhi):
                met[k] = True
                counts[dims[k]] += 1


@nb.njit(cache=True)
def _adjacent(ptr, idx, u, v):  # pragma: no cover - compiled
    """Whether ``v`` is in the sorted neighbour list of ``u``."""
    lo, hi = ptr[u], ptr[u + 1]
    while lo < hi:
        mid = (lo + hi) // 2
        if idx[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo < ptr[u + 1] and idx[lo] == v


@nb.njit(cache=True)
def extend(parents, ptr, idx, c, rho2, lo, hi):  # pragma: no cover - compiled
    """The (k+1)-cliques ``sigma + [v]`` (``v`` above ``sigma``'s last vertex, adjacent to all of
    it) whose balls meet in the box, for each row ``sigma`` of ``parents`` (P, k), sorted."""
    p_count, k = parents.shape
    cap = 0
    for p in range(p_count):
        cap += ptr[parents[p, 0] + 1] - ptr[parents[p, 0]]
    out = np.empty((cap, k + 1), dtype=np.int64)
    members = np.empty(k + 1, dtype=np.int64)
    n = 0
    for p in range(p_count):
        first, last = parents[p, 0], parents[p, k - 1]
        for s in range(ptr[first], ptr[first + 1]):
            v = idx[s]
            if v <= last:
                continue
            ok = True
            for t in range(1, k):
                if not _adjacent(ptr, idx, parents[p, t], v):
                    ok = False
                    break
            if not ok:
                continue
            for t in range(k):
                members[t] = parents[p, t]
            members[k] = v
            if k == 1 or meets(c, rho2, members, k + 1, lo, hi):  # pairs were tested by the caller
                out[n, :k] = members[:k]
                out[n, k] = v
                n += 1
    return out[:n]


@nb.njit(cache=True)
def boundary_counts(simplices, ball_masks, c, rho2, lo, hi, codes, dims):  # pragma: no cover - compiled
    """Corners, edges and faces (``out[0]``, ``out[1]``, ``out[2]``) of the box met by each row of
    ``simplices`` (S, k), summed over the rows (see :func:`boundary_met`)."""
    s_count, k = simplices.shape
    out = np.zeros(3, dtype=np.int64)
    for s in range(s_count):
        mask = ball_masks[simplices[s, 0]]
        for t in range(1, k):
            mask &= ball_masks[simplices[s, t]]
        boundary_met(c, rho2, simplices[s], k, lo, hi, codes, dims, mask, out)
    return out


@nb.njit(cache=True)
def ball_masks(c, rho2, lo, hi, codes):  # pragma: no cover - compiled
    """Bit ``k`` of ``out[i]``: ball ``i`` meets boundary cell ``codes[k]`` of the box."""
    out = np.zeros(c.shape[0], dtype=np.int64)
    members = np.zeros(1, dtype=np.int64)
    rlo = np.empty(3)
    rhi = np.empty(3)
    for i in range(c.shape[0]):
        members[0] = i
        for k in range(codes.shape[0]):
            _region(lo, hi, codes[k], rlo, rhi)
            if meets(c, rho2, members, members.shape[0], rlo, rhi):
                out[i] |= np.int64(1) << k
    return out


@nb.njit(cache=True)
def pairs_meeting(pairs, c, rho2, lo, hi):  # pragma: no cover - compiled
    """Which rows ``(i, j)`` of ``pairs`` are balls with a common point in the box."""
    out = np.zeros(pairs.shape[0], dtype=np.bool_)
    members = np.empty(2, dtype=np.int64)
    for p in range(pairs.shape[0]):
        members[0] = pairs[p, 0]
        members[1] = pairs[p, 1]
        out[p] = meets(c, rho2, members, members.shape[0], lo, hi)
    return out
