"""Numba kernels of :mod:`multiscale.lbm`: D3Q19 lattice, fluid-node streaming tables, TRT step.

Populations are stored as deviations ``h_q = f_q - w_q rho_0`` (rho_0 = 1) in one
array of structures ``h[node, q]`` over fluid nodes only, so float32 keeps its digits
and memory follows the pore volume; the steps rewrite it in place (the AA pattern, see
:func:`_inplace_source`). Node-major storage of the populations and of the streaming table
keeps the number of memory streams of a step small (19 gathers, one index row) where a
q-major layout needs 56, which the prefetchers cannot follow.

Examples
--------
The D3Q19 lattice: the weights sum to 1, their second moment is c_s^2 I with c_s^2 = 1/3 (the
isotropy the Stokes limit needs), and ``OPPOSITE`` reverses every velocity:

>>> float(W.sum()), E.shape
(1.0, (19, 3))
>>> np.allclose(np.einsum("q,qa,qb->ab", W, E, E), np.eye(3) / 3)
True
>>> bool((E[OPPOSITE] == -E).all()), len(PAIRS)
(True, 9)
"""

import hashlib
from pathlib import Path

import numba as nb
import numpy as np

from multiscale.lbm import _intrinsics
from multiscale.lbm._cache import jit, load_generated

# D3Q19 velocities: rest, 6 faces, 12 edges; OPPOSITE[q] is the reversed velocity.
E = np.array([[0, 0, 0],
              [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1],
              [1, 1, 0], [-1, -1, 0], [1, -1, 0], [-1, 1, 0],
              [1, 0, 1], [-1, 0, -1], [1, 0, -1], [-1, 0, 1],
              [0, 1, 1], [0, -1, -1], [0, 1, -1], [0, -1, 1]], dtype=np.int64)
W = np.array([1 / 3] + [1 / 18] * 6 + [1 / 36] * 12)
OPPOSITE = np.array([0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15, 18, 17], dtype=np.int64)
# the q of each (q, opposite) pair with q < opposite
PAIRS = np.array([q for q in range(1, 19) if q < OPPOSITE[q]], dtype=np.int64)


@jit()
def node_index(fluid):  # pragma: no cover - compiled
    """Index of every fluid voxel in C order (-1 for solid) and the coordinates of each node."""
    nx, ny, nz = fluid.shape
    index = np.full(fluid.shape, -1, dtype=np.int32)
    count = 0
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if fluid[i, j, k]:
                    index[i, j, k] = count
                    count += 1
    coords = np.empty((count, 3), dtype=np.int32)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                n = index[i, j, k]
                if n >= 0:
                    coords[n, 0] = i
                    coords[n, 1] = j
                    coords[n, 2] = k
    return index, coords


@jit(parallel=True)
def source_table(index, coords, e):  # pragma: no cover - compiled
    """``src[n, q]``: the node at ``x_n - e_q`` (periodic) that streams into n along q, or -1 (solid)."""
    nx, ny, nz = index.shape
    n_nodes = coords.shape[0]
    src = np.empty((n_nodes, e.shape[0]), dtype=np.int32)
    for n in nb.prange(n_nodes):
        for q in range(e.shape[0]):
            i = (coords[n, 0] - e[q, 0]) % nx
            j = (coords[n, 1] - e[q, 1]) % ny
            k = (coords[n, 2] - e[q, 2]) % nz
            src[n, q] = index[i, j, k]
    return src


@jit()
def wrap_labels(src, e, coords, shape):  # pragma: no cover - compiled
    """Connected clusters of fluid nodes along D3Q19 links, and the axes each cluster wraps around.

    Breadth-first search carrying each node's periodic image offset; reaching a node
    again with another offset means the cluster connects to its own image, i.e.
    percolates along the axes where the offsets differ.

    Returns ``label[n]`` and ``wraps[label, axis]`` (bool).
    """
    n_nodes = coords.shape[0]
    label = np.full(n_nodes, -1, dtype=np.int64)
    offset = np.zeros((n_nodes, 3), dtype=np.int64)
    wraps = np.zeros((n_nodes, 3), dtype=np.bool_)
    queue = np.empty(n_nodes, dtype=np.int64)
    n_labels = 0
    for seed in range(n_nodes):
        if label[seed] >= 0:
            continue
        label[seed] = n_labels
        head, tail = 0, 1
        queue[0] = seed
        while head < tail:
            n = queue[head]
            head += 1
            for q in range(1, e.shape[0]):
                m = src[n, q]  # neighbour at x_n - e_q
                if m < 0:
                    continue
                # image offset of m seen from n: did x_n - e_q cross a face?
                off = np.empty(3, dtype=np.int64)
                for d in range(3):
                    x = coords[n, d] - e[q, d]
                    off[d] = offset[n, d] + (x // shape[d])
                if label[m] < 0:
                    label[m] = n_labels
                    offset[m] = off
                    queue[tail] = m
                    tail += 1
                else:
                    for d in range(3):
                        if off[d] != offset[m, d]:
                            wraps[n_labels, d] = True
        n_labels += 1
    return label, wraps[:n_labels]


@jit()
def boundary_links(src, coords, level, shape, e, opposite):  # pragma: no cover - compiled
    """The wall links of the streaming table, with interpolated bounce-back from a level set.

    For a solid link of node n (``src[n, q] < 0``: the node x_n - e_q is solid) the wall lies
    where the linear interpolation of ``level`` (> 0 in the fluid, <= 0 in the solid) along the
    link crosses zero, at the fraction ``delta = level(x_n) / (level(x_n) - level(x_n - e_q))``
    of the link from n, in [0, 1].  Ginzburg's central linear interpolation (CLI) then reads
    ``h_q(n) = h~_qbar(n) + kappa (h~_qbar(x_n + e_q) - h~_q(n))``, kappa = (1 - 2 delta)/(1 + 2 delta),
    from post-collision values; it needs the fluid node x_n + e_q (``src[n, qbar]``).  Where
    that node is solid (a gap under two links wide), or a level is not finite (no level set:
    all NaN), the link keeps the halfway rule, kappa = 0.  Bouzidi's one-node rule in such gaps
    made k converge no faster with the voxel size in a DEM cell (23.8 / 9.2 / 3.5 % above the
    24-voxel value at 8 / 12 / 16 voxels per d50, against 18.1 / 7.1 / 2.6 %).

    Returns ``code`` (src with wall link l as ``-(l + 1)``) and ``kappa[l]``; the links are
    numbered node by node, in the order of q. The in-place steps read only the sign of ``code``
    and the interpolated links' own list (``_solver._Lattice``); the two-array reference step
    (``_pull_source``) indexes kappa by the link's number.
    """
    nx, ny, nz = shape[0], shape[1], shape[2]
    n_nodes = coords.shape[0]
    code = src.copy()
    count = 0
    for n in range(n_nodes):
        for q in range(1, e.shape[0]):
            if src[n, q] < 0:
                count += 1
    kappa = np.zeros(count, dtype=np.float64)
    count = 0
    for n in range(n_nodes):
        i, j, k = coords[n, 0], coords[n, 1], coords[n, 2]
        here = level[i, j, k]
        for q in range(1, e.shape[0]):
            if src[n, q] >= 0:
                continue
            code[n, q] = -(count + 1)
            behind = src[n, opposite[q]]
            there = level[(i - e[q, 0]) % nx, (j - e[q, 1]) % ny, (k - e[q, 2]) % nz]
            if behind >= 0 and np.isfinite(here) and np.isfinite(there) and here - there > 0.0:
                delta = here / (here - there)
                kappa[count] = (1.0 - 2.0 * delta) / (1.0 + 2.0 * delta)
            count += 1
    return code, kappa[:count]


def _pulled(q: int, interpolated: bool) -> str:
    """Expression of the population arriving at node n along q in the two-array pull step (the
    benchmarks' reference): bounce-back at walls, CLI at the interpolated ones."""
    r = OPPOSITE[q]
    if not interpolated:
        return f"h_in[s, {q}] if s >= 0 else h_in[n, {r}]"
    return (f"h_in[s, {q}] if s >= 0 else h_in[n, {r}] + "
            f"kappa[-s - 1] * (h_in[far[-s - 1], {r}] - h_in[n, {q}])")


# Prefetch distance in nodes: 16 to 256 all gave 1.4-1.5x on the 128^3 packing in float64
PREFETCH_AHEAD = 64


def _collision() -> list:
    """Lines that relax the populations ``h0 .. h18`` a node collides into ``new0 .. new18`` (TRT,
    Stokes equilibrium, Guo force), with no per-node array, so that LLVM keeps them in registers."""
    lines = ["        rho = " + " + ".join(f"h{q}" for q in range(19))]
    for d, axis in enumerate("xyz"):
        terms = [("+" if E[q, d] > 0 else "-") + f" h{q}" for q in range(1, 19) if E[q, d] != 0]
        lines.append(f"        j{axis} = dt(0.5) * f{axis} " + " ".join(terms))
    lines.append(f"        new0 = h0 - op * (h0 - dt({W[0]!r}) * rho)")
    for q in PAIRS:
        r = OPPOSITE[q]
        # no integer literal in the sums: numba would promote float32 terms to float64 with it
        ej = " ".join(("+" if E[q, d] > 0 else "-") + f" j{'xyz'[d]}" for d in range(3) if E[q, d] != 0)
        ef = " ".join(("+" if E[q, d] > 0 else "-") + f" f{'xyz'[d]}" for d in range(3) if E[q, d] != 0)
        ej, ef = ej.removeprefix("+ "), ef.removeprefix("+ ")
        lines += [
            f"        wq = dt({W[q]!r})",
            f"        plus = dt(0.5) * (h{q} + h{r}) - wq * rho",
            f"        minus = dt(0.5) * (h{q} - h{r}) - dt(3.0) * wq * ({ej})",
            f"        fm = fcoef * wq * ({ef})",
            f"        new{q} = h{q} - op * plus - om * minus + fm",
            f"        new{r} = h{r} - op * plus + om * minus - fm",
        ]
    return lines


def _head(name: str, arguments: str, table: str | None, prefetch: bool, pull: bool = False) -> list:
    """Signature, relaxation constants and node loop of a step (``pull``: the two-array step, over
    every node in a ``prange``; else an in-place step, over ``start .. stop``). With ``prefetch``
    and a ``table``, each node first asks for the populations of the node at x + (1, 1, 0),
    ``PREFETCH_AHEAD`` nodes ahead (float64 only, see :mod:`multiscale.lbm._intrinsics`): in C order that node's
    populations are first read through link 8, e = (-1, -1, 0), so one request per node covers the
    leading edge of the stencil, whose misses the hardware prefetchers presumably leave exposed
    (1.29-2.16x on the two-array step, ``benchmarks/bench_lbm_prefetch.py`` up to d152ded;
    1.16-1.30x on the odd in-place step at 128^3, ``benchmarks/bench_lbm_inplace.py``)."""
    array = "h_in" if pull else "h"
    # the in-place steps run over a range of nodes, one range per thread (see _solver._Flow.advance)
    lines = [f"def {name}({arguments}, omega_plus, omega_minus, force{'' if pull else ', start, stop'}):",
             f"    n_nodes = {array}.shape[0]",
             f"    dt = {array}.dtype.type",
             "    op = dt(omega_plus)",
             "    om = dt(omega_minus)",
             "    fx = dt(force[0])",
             "    fy = dt(force[1])",
             "    fz = dt(force[2])",
             "    fcoef = dt(3.0) * (dt(1.0) - om * dt(0.5))",
             "    for n in nb.prange(n_nodes):" if pull else "    for n in range(start, stop):"]
    if prefetch and table is not None:
        lines += [f"        ahead = {table}[min(n + {PREFETCH_AHEAD}, n_nodes - 1), 8]",
                  "        if ahead >= 0:",
                  f"            prefetch_row({array}, ahead)"]
    return lines


def _pull_source(interpolated: bool, prefetch: bool = True) -> str:
    """Source of the two-array pull step (``h_out`` from ``h_in``) that the in-place steps replaced;
    the benchmarks compile it as their reference (``benchmarks/bench_lbm_inplace.py``)."""
    name = "trt_interpolated_pull" if interpolated else "trt_pull"
    extra = ", kappa, far" if interpolated else ""
    lines = _head(name, f"h_in, h_out, src{extra}", "src", prefetch, pull=True) + ["        h0 = h_in[n, 0]"]
    for q in range(1, 19):
        lines += [f"        s = src[n, {q}]", f"        h{q} = {_pulled(q, interpolated)}"]
    lines += _collision()
    lines += [f"        h_out[n, {q}] = new{q}" for q in range(19)]
    return "\n".join(lines) + "\n"


def _reads(odd: bool, indent: str = "        ") -> list:
    """Lines loading the populations node n collides: in the natural layout (after an odd step) its
    own row; in the swapped layout (after an even step) along q the slot (x_n - e_q, qbar), where
    that node put its post-collision h~_q, or at a wall link its own slot (x_n, q), bounce-back."""
    if not odd:
        return [f"{indent}h{q} = h[n, {q}]" for q in range(19)]
    lines = [f"{indent}h0 = h[n, 0]"]
    for q in range(1, 19):
        lines += [f"{indent}s{q} = src[n, {q}]", f"{indent}h{q} = h[s{q}, {OPPOSITE[q]}] if s{q} >= 0 else h[n, {q}]"]
    return lines


# In the generated text: the opposite of a runtime q (1 <-> 2, 3 <-> 4, ..., 17 <-> 18; see OPPOSITE)
_OPPOSITE_OF = "(((q - 1) ^ 1) + 1)"


def _behind(odd: bool) -> str:
    """For link l of direction q of node n, the slot where a step reads h_qbar (in the even step row
    n at qbar, in the odd one row ``far[l]`` at q) and writes its new h~_q(n): before the collision
    it holds h~_qbar(x_n + e_q), the CLI rule's far value."""
    return "h[far[l], q]" if odd else f"h[n, {_OPPOSITE_OF}]"


def _inplace_source(odd: bool, interpolated: bool, prefetch: bool = True) -> str:
    """Source of one step of the in-place (AA) pattern (Bailey et al. 2009): one array of
    populations, rewritten where it is read, in steps that alternate.

    - even: node n reads its own row (the populations streamed to it) and writes each new h~_q
      into its own row at qbar: no table, no neighbour, contiguous rows.
    - odd: node n reads along q the slot (x_n - e_q, qbar) and writes h~_qbar back into that same
      slot, which is the slot (x_n + e_qbar, qbar) that h~_qbar streams to; at a wall the slot is
      its own (x_n, q), i.e. bounce-back.

    Every slot is read and written by one node of a step, so the nodes run in any order, ranges of
    them on separate threads, and the population array is not doubled. Against the two-array pull
    step this moves 304 or 376 bytes per float64 node-step instead of 528 (the pull step's write to
    a second array also reads it, write-allocate).

    With CLI walls (``interpolated``) the bounce-back slot (x_n, q) of an interpolated link
    l = first[n] .. first[n + 1] - 1 (direction q = ``link[l]``) carries the rule of
    :func:`boundary_links`, h_q(n) = h~_qbar(n) + kappa (h~_qbar(x_n + e_q) - h~_q(n)), in two
    halves: after its collision node n subtracts kappa h~_q(n), its own new value, from the
    h~_qbar(n) it put in that slot, and before the next collision adds kappa h~_qbar(x_n + e_q)
    (:func:`_behind`). Both slots belong to node n alone in a step. Measured on the paper's DEM
    cell (one thread, float64, alternated): this loop over a node's links runs the pair of steps at
    0.61-0.62x the halfway pair; the coefficients of all 18 links read per node (no loop, no test)
    at 0.57-0.58x, a test of each of the 18 links at about 0.47x (README, "LBM kernel speed").
    """
    name = ("trt_odd" if odd else "trt_even") + ("_interpolated" if interpolated else "")
    arguments = "h" + (", src" if odd else "") + (", first, link, kappa, far" if interpolated else "")
    lines = _head(name, arguments, "src" if odd else None, prefetch)
    cli = ["        for l in range(first[n], first[n + 1]):", "            q = link[l]"]
    if interpolated:
        lines += cli + [f"            h[n, q] += kappa[l] * {_behind(odd)}"]
    lines += _reads(odd)
    lines += _collision()
    lines.append("        h[n, 0] = new0")
    for q in range(1, 19):
        r = OPPOSITE[q]
        if not odd:
            lines.append(f"        h[n, {q}] = new{r}")
        else:
            lines += [f"        if s{q} >= 0:", f"            h[s{q}, {r}] = new{r}", "        else:",
                      f"            h[n, {q}] = new{r}"]
    if interpolated:  # the new h~_q(n) went where h_qbar was read, the slot _behind names
        lines += cli + [f"            h[n, q] -= kappa[l] * {_behind(odd)}"]
    return "\n".join(lines) + "\n"


def _moments_source() -> str:
    """Source of the convergence check: per chunk of nodes, the sum and the largest square of the
    velocity of the populations the next step collides, in either layout, with no velocity field
    stored unless ``field`` has rows (a check, one pass per time level, costs 1.6 time steps on the
    demo's and the paper's DEM cells)."""
    lines = [
        "def velocity_moments(h, swapped, src, first, link, kappa, far, e, force, partial, field):",
        "    n_nodes = h.shape[0]",
        "    chunk = (n_nodes + partial.shape[0] - 1) // partial.shape[0]",
        "    keep = field.shape[0] > 0",
        "    for c in nb.prange(partial.shape[0]):",
        "        sx, sy, sz, top = 0.0, 0.0, 0.0, 0.0",
        "        for n in range(c * chunk, min(n_nodes, (c + 1) * chunk)):",
        "            if swapped:",
    ]
    lines += _reads(True, " " * 16) + ["            else:"] + _reads(False, " " * 16)
    for d, axis in enumerate("xyz"):
        terms = [("+" if E[q, d] > 0 else "-") + f" h{q}" for q in range(1, 19) if E[q, d] != 0]
        lines.append(f"            u{axis} = 0.5 * force[{d}] + float(" + " ".join(terms).removeprefix("+ ") + ")")
    lines += [
        "            for l in range(first[n], first[n + 1]):  # the CLI terms the next step adds",
        "                q = link[l]",
        f"                term = float(kappa[l] * ({_behind(True)} if swapped else {_behind(False)}))",
        "                ux += e[q, 0] * term",
        "                uy += e[q, 1] * term",
        "                uz += e[q, 2] * term",
        "            sx += ux",
        "            sy += uy",
        "            sz += uz",
        "            top = max(top, ux * ux + uy * uy + uz * uz)",
        "            if keep:",
        "                field[n, 0] = ux",
        "                field[n, 1] = uy",
        "                field[n, 2] = uz",
        "        partial[c, 0] = sx",
        "        partial[c, 1] = sy",
        "        partial[c, 2] = sz",
        "        partial[c, 3] = top",
    ]
    return "\n".join(lines) + "\n"


def _module_source() -> str:
    """Text of the generated module: the four in-place steps and the check."""
    head = ('"""TRT kernels generated by multiscale.lbm._kernels, loaded as the module '
            'multiscale.lbm._generated_lbm_trt (do not edit: rewritten when the generator changes)."""\n\n'
            'import numba as nb\n\nfrom multiscale.lbm._intrinsics import prefetch_row\n\n')
    # numba's cache does not see a change of the intrinsics' code generation: their hash in the
    # text names a new file, hence a new cache entry
    digest = hashlib.sha256(Path(_intrinsics.__file__).read_bytes()).hexdigest()[:16]
    head += f"# multiscale.lbm._intrinsics {digest}\n\n\n"
    steps = [_inplace_source(odd, interpolated) for interpolated in (False, True) for odd in (False, True)]
    return head + "\n\n".join(steps + [_moments_source()])


_namespace = load_generated("lbm_trt", _module_source())
# fused stream + TRT collision over all fluid nodes, in place (see _inplace_source): linear (Stokes)
# equilibrium h_eq = w (drho + 3 e.j) with j = sum h e + F/2, and the Guo body force
# (1 - omega_minus/2) 3 w e.F in the antisymmetric part; halfway bounce-back at solid links, or CLI
# interpolated bounce-back at the links of the wall table. fastmath and numpy's error model (no
# zero-division checks) let LLVM vectorise the collision (52 -> 57 % of the float64 roofline at 128^3
# when introduced, benchmarks/bench_lbm.py); divergence is still caught by the driver. The halfway
# steps read no wall table, so cells without sub-voxel walls pay nothing for the interpolated
# variant. Cached on disk (see multiscale.lbm._cache): a process after the first loads the machine
# code in < 1 s.
# The steps are serial over a node range, without the GIL, and the driver runs the ranges on its own
# threads: numba 0.56 loads a parallel (prange) odd step from its disk cache as slower machine code
# than it compiles (18.9 against 33.5 M/s in float64, 17.5 against 38.9 in float32, one thread, the
# paper's DEM cell), which a serial kernel does not suffer (34.7 against 34.1 M/s).
_compile_step = jit(fastmath=True, error_model="numpy", boundscheck=False, nogil=True)
_compile = jit(parallel=True, fastmath=True, error_model="numpy", boundscheck=False)
trt_even = _compile_step(_namespace["trt_even"])
trt_odd = _compile_step(_namespace["trt_odd"])
trt_even_interpolated = _compile_step(_namespace["trt_even_interpolated"])
trt_odd_interpolated = _compile_step(_namespace["trt_odd_interpolated"])
#: ``partial[c] = (sum u_x, sum u_y, sum u_z, max |u|^2)`` over chunk c of the nodes, u the velocity
#: of the populations in ``h`` that the next step collides (``swapped``: the next step is odd);
#: float64 sums whatever the precision; u itself in ``field[n]`` if ``field`` has rows.
velocity_moments = _compile(_namespace["velocity_moments"])


def compile_jobs(precision: str, interpolated: bool) -> list:
    """One call per kernel that a cell solve of ``precision`` compiles, on a one-node dummy lattice
    with the argument types the driver passes, costliest first: ranks that share a cache can
    compile one each and load the others' from disk (``permeability_cells``) instead of every rank
    compiling them all on a fresh cache (on 2 ranks here: 4.5-4.9 s split, 8.8-10.0 s each compiling all).

    Parameters
    ----------
    precision : {"float64", "float32"}
        Floating type of the populations.
    interpolated : bool
        Sub-voxel walls (the interpolated steps) or halfway walls (the plain steps).

    Returns
    -------
    list of callable
        Each compiles (or loads) one kernel when called; results are discarded.
    """
    dt = np.dtype(precision).type
    h = np.zeros((1, 19), dtype=dt)
    src = np.zeros((1, 19), dtype=np.int32)  # the node streams into itself: every link fluid
    first, link = np.zeros(2, dtype=np.int32), np.zeros(0, dtype=np.int8)
    kappa, far = np.zeros(0, dtype=dt), np.zeros(0, dtype=np.int32)
    force, partial, field = np.zeros(3), np.zeros((64, 4)), np.zeros((0, 3))
    coords, shape = np.zeros((1, 3), dtype=np.int32), np.ones(3, dtype=np.int64)
    if interpolated:
        steps = [lambda: trt_odd_interpolated(h, src, first, link, kappa, far, 1.0, 1.0, force, 0, 1),
                 lambda: trt_even_interpolated(h, first, link, kappa, far, 1.0, 1.0, force, 0, 1)]
    else:
        steps = [lambda: trt_odd(h, src, 1.0, 1.0, force, 0, 1), lambda: trt_even(h, 1.0, 1.0, force, 0, 1)]
    return [lambda: velocity_moments(h, True, src, first, link, kappa, far, E, force, partial, field),
            *steps,
            lambda: wrap_labels(src, E, coords, shape),
            lambda: node_index(np.ones((1, 1, 1), dtype=np.bool_)),
            lambda: source_table(np.zeros((1, 1, 1), dtype=np.int32), coords, E),
            lambda: boundary_links(src, coords, np.zeros((1, 1, 1)), shape, E, OPPOSITE)]
