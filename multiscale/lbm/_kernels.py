"""Numba kernels of :mod:`multiscale.lbm`: D3Q19 lattice, fluid-node streaming tables, TRT step.

Populations are stored as deviations ``h_q = f_q - w_q rho_0`` (rho_0 = 1) in an
array of structures ``h[node, q]`` over fluid nodes only, so float32 keeps its digits
and memory follows the pore volume. Node-major storage of the populations and of the
streaming table keeps the number of memory streams of a step small (19 gathers, one
write, one index row) where a q-major layout needs 56, which the prefetchers cannot follow.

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

    Every wall link is in the table, so the kernel has one branch per population, as with
    halfway walls only (a three-way fluid / halfway / interpolated choice ran at 0.78x the halfway
    kernel's speed, this at 0.82-0.87x on the same machine).

    Returns ``code`` (src with wall link l as ``-(l + 1)``), ``kappa[l]`` and ``far[l]``.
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
    far = np.empty(count, dtype=np.int32)
    count = 0
    for n in range(n_nodes):
        i, j, k = coords[n, 0], coords[n, 1], coords[n, 2]
        here = level[i, j, k]
        for q in range(1, e.shape[0]):
            if src[n, q] >= 0:
                continue
            code[n, q] = -(count + 1)
            far[count] = n  # kappa = 0: halfway
            behind = src[n, opposite[q]]
            there = level[(i - e[q, 0]) % nx, (j - e[q, 1]) % ny, (k - e[q, 2]) % nz]
            if behind >= 0 and np.isfinite(here) and np.isfinite(there) and here - there > 0.0:
                delta = here / (here - there)
                kappa[count] = (1.0 - 2.0 * delta) / (1.0 + 2.0 * delta)
                far[count] = behind
            count += 1
    return code, kappa[:count], far[:count]


def _pulled(q: int, interpolated: bool) -> str:
    """Expression of the population arriving at node n along q (pull streaming, bounce-back at walls)."""
    r = OPPOSITE[q]
    if not interpolated:
        return f"h_in[s, {q}] if s >= 0 else h_in[n, {r}]"
    return (f"h_in[s, {q}] if s >= 0 else h_in[n, {r}] + "
            f"kappa[-s - 1] * (h_in[far[-s - 1], {r}] - h_in[n, {q}])")


# Prefetch distance in nodes: 16 to 256 all gave 1.4-1.5x on the 128^3 packing in float64
PREFETCH_AHEAD = 64


def _trt_source(interpolated: bool, prefetch: bool = True) -> str:
    """Source of the TRT kernel with the D3Q19 loops written out (constants folded, no
    per-node arrays), which lets LLVM keep the 19 populations in registers.

    With ``prefetch`` each node first asks for the populations of the node at x + (1, 1, 0),
    ``PREFETCH_AHEAD`` nodes ahead (float64 only, see :mod:`multiscale.lbm._intrinsics`): in C
    order that node's populations are first read through link 8, e = (-1, -1, 0), so one
    request per node covers the leading edge of the stencil, whose misses the hardware
    prefetchers presumably leave exposed (1.29-2.16x, ``benchmarks/bench_lbm_prefetch.py``)."""
    name = "trt_step_interpolated" if interpolated else "trt_step"
    extra = ", kappa, far" if interpolated else ""
    lines = [
        f"def {name}(h_in, h_out, src{extra}, omega_plus, omega_minus, force):",
        "    n_nodes = h_in.shape[0]",
        "    dt = h_in.dtype.type",
        "    op = dt(omega_plus)",
        "    om = dt(omega_minus)",
        "    fx = dt(force[0])",
        "    fy = dt(force[1])",
        "    fz = dt(force[2])",
        "    fcoef = dt(3.0) * (dt(1.0) - om * dt(0.5))",
        "    for n in nb.prange(n_nodes):",
    ]
    if prefetch:
        lines += [f"        ahead = src[min(n + {PREFETCH_AHEAD}, n_nodes - 1), 8]",
                  "        if ahead >= 0:",
                  "            prefetch_row(h_in, ahead)"]
    lines.append("        h0 = h_in[n, 0]")
    for q in range(1, 19):
        lines.append(f"        s = src[n, {q}]")
        lines.append(f"        h{q} = {_pulled(q, interpolated)}")
    lines.append("        rho = " + " + ".join(f"h{q}" for q in range(19)))
    for d, axis in enumerate("xyz"):
        terms = [("+" if E[q, d] > 0 else "-") + f" h{q}" for q in range(1, 19) if E[q, d] != 0]
        lines.append(f"        j{axis} = dt(0.5) * f{axis} " + " ".join(terms))
    lines.append(f"        h_out[n, 0] = h0 - op * (h0 - dt({W[0]!r}) * rho)")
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
            f"        h_out[n, {q}] = h{q} - op * plus - om * minus + fm",
            f"        h_out[n, {r}] = h{r} - op * plus + om * minus - fm",
        ]
    return "\n".join(lines) + "\n"


def _moments_source() -> str:
    """Source of the convergence check: per chunk of nodes, the sum and the largest square of the
    velocity averaged over two time levels, with no velocity field stored (a check then costs
    1.8 time steps on a DEM cell, against 3.3 with the field and numpy's sums). The two levels
    share one written-out pull, which halves the compile time."""
    lines = [
        "def velocity_moments(h_a, h_b, src, kappa, far, force, partial):",
        "    n_nodes = h_a.shape[0]",
        "    chunk = (n_nodes + partial.shape[0] - 1) // partial.shape[0]",
        "    for c in nb.prange(partial.shape[0]):",
        "        sx, sy, sz, top = 0.0, 0.0, 0.0, 0.0",
        "        for n in range(c * chunk, min(n_nodes, (c + 1) * chunk)):",
        "            ux, uy, uz = force[0], force[1], force[2]",
        "            for level in range(2):",
        "                h_in = h_a if level == 0 else h_b",
    ]
    for q in range(1, 19):
        lines.append(f"                s = src[n, {q}]")
        lines.append(f"                h{q} = " + _pulled(q, True))
    for d, axis in enumerate("xyz"):
        terms = [("+" if E[q, d] > 0 else "-") + f" h{q}" for q in range(1, 19) if E[q, d] != 0]
        lines.append(f"                u{axis} += float(" + " ".join(terms).removeprefix("+ ") + ")")
    lines += [
        "            ux *= 0.5",
        "            uy *= 0.5",
        "            uz *= 0.5",
        "            sx += ux",
        "            sy += uy",
        "            sz += uz",
        "            top = max(top, ux * ux + uy * uy + uz * uz)",
        "        partial[c, 0] = sx",
        "        partial[c, 1] = sy",
        "        partial[c, 2] = sz",
        "        partial[c, 3] = top",
    ]
    return "\n".join(lines) + "\n"


def _module_source() -> str:
    """Text of the generated module: the two TRT steps and the check."""
    head = ('"""TRT kernels generated by multiscale.lbm._kernels, loaded as the module '
            'multiscale.lbm._generated_lbm_trt (do not edit: rewritten when the generator changes)."""\n\n'
            'import numba as nb\n\nfrom multiscale.lbm._intrinsics import prefetch_row\n\n')
    # numba's cache does not see a change of the intrinsics' code generation: their hash in the
    # text names a new file, hence a new cache entry
    digest = hashlib.sha256(Path(_intrinsics.__file__).read_bytes()).hexdigest()[:16]
    head += f"# multiscale.lbm._intrinsics {digest}\n\n\n"
    return head + "\n\n".join((_trt_source(False), _trt_source(True), _moments_source()))


_namespace = load_generated("lbm_trt", _module_source())
# one fused pull-stream + TRT collision over all fluid nodes (halfway bounce-back at solid
# links, or CLI interpolated bounce-back at the links of the table): linear (Stokes) equilibrium
# h_eq = w (drho + 3 e.j) with j = sum h e + F/2, and the Guo body force (1 - omega_minus/2) 3 w e.F
# in the antisymmetric part. fastmath and numpy's error model (no zero-division checks) let LLVM
# vectorise the collision (52 -> 57 % of the float64 roofline at 128^3 when introduced,
# benchmarks/bench_lbm.py); divergence is still caught by the driver. The halfway kernel reads no
# table, so cells without sub-voxel walls pay nothing for the interpolated variant. Cached on
# disk (see multiscale.lbm._cache): a process after the first loads the machine code in < 1 s.
_compile = jit(parallel=True, fastmath=True, error_model="numpy", boundscheck=False)
trt_step = _compile(_namespace["trt_step"])
trt_step_interpolated = _compile(_namespace["trt_step_interpolated"])
#: ``partial[c] = (sum u_x, sum u_y, sum u_z, max |u|^2)`` over chunk c of the nodes, u the velocity
#: averaged over the time levels in ``h_a`` and ``h_b`` (float64 sums whatever the precision).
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
        Sub-voxel walls (the interpolated step) or halfway walls (the plain step).

    Returns
    -------
    list of callable
        Each compiles (or loads) one kernel when called; results are discarded.
    """
    dt = np.dtype(precision).type
    h = np.zeros((1, 19), dtype=dt)
    src = np.zeros((1, 19), dtype=np.int32)  # the node streams into itself: every link fluid
    kappa, far = np.zeros(1, dtype=dt), np.zeros(1, dtype=np.int32)
    force, partial = np.zeros(3), np.zeros((64, 4))
    coords, shape = np.zeros((1, 3), dtype=np.int32), np.ones(3, dtype=np.int64)
    if interpolated:
        def step():
            trt_step_interpolated(h, h.copy(), src, kappa, far, 1.0, 1.0, force)
    else:
        def step():
            trt_step(h, h.copy(), src, 1.0, 1.0, force)
    return [step,
            lambda: velocity_moments(h, h, src, kappa, far, force, partial),
            lambda: wrap_labels(src, E, coords, shape),
            lambda: node_index(np.ones((1, 1, 1), dtype=np.bool_)),
            lambda: source_table(np.zeros((1, 1, 1), dtype=np.int32), coords, E),
            lambda: boundary_links(src, coords, np.zeros((1, 1, 1)), shape, E, OPPOSITE)]
