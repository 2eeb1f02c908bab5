"""Numba kernels of :mod:`multiscale.lbm`: D3Q19 lattice, fluid-node streaming tables, TRT step.

Populations are stored as deviations ``h_q = f_q - w_q rho_0`` (rho_0 = 1) in an
array of structures ``h[node, q]`` over fluid nodes only, so float32 keeps its digits
and memory follows the pore volume. Node-major storage of the populations and of the
streaming table keeps the number of memory streams of a step small (19 gathers, one
write, one index row) where a q-major layout needs 56, which the prefetchers cannot follow.
"""

import numba as nb
import numpy as np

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


@nb.njit(cache=True)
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


@nb.njit(parallel=True, cache=True)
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


@nb.njit(cache=True)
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


def _trt_source() -> str:
    """Source of the TRT kernel with the D3Q19 loops written out (constants folded, no
    per-node arrays), which lets LLVM keep the 19 populations in registers."""
    lines = [
        "def trt_step(h_in, h_out, src, omega_plus, omega_minus, force):",
        "    n_nodes = h_in.shape[0]",
        "    dt = h_in.dtype.type",
        "    op = dt(omega_plus)",
        "    om = dt(omega_minus)",
        "    fx = dt(force[0])",
        "    fy = dt(force[1])",
        "    fz = dt(force[2])",
        "    fcoef = dt(3.0) * (dt(1.0) - om * dt(0.5))",
        "    for n in nb.prange(n_nodes):",
        "        h0 = h_in[n, 0]",
    ]
    for q in range(1, 19):
        lines.append(f"        s = src[n, {q}]")
        lines.append(f"        h{q} = h_in[s, {q}] if s >= 0 else h_in[n, {OPPOSITE[q]}]")
    lines.append("        rho = " + " + ".join(f"h{q}" for q in range(19)))
    for d, name in enumerate("xyz"):
        terms = [("+" if E[q, d] > 0 else "-") + f" h{q}" for q in range(1, 19) if E[q, d] != 0]
        lines.append(f"        j{name} = dt(0.5) * f{name} " + " ".join(terms))
    lines.append(f"        h_out[n, 0] = h0 - op * (h0 - dt({W[0]!r}) * rho)")
    for q in PAIRS:
        r = OPPOSITE[q]
        ej = " ".join(("+" if E[q, d] > 0 else "-") + f" j{'xyz'[d]}" for d in range(3) if E[q, d] != 0)
        ef = " ".join(("+" if E[q, d] > 0 else "-") + f" f{'xyz'[d]}" for d in range(3) if E[q, d] != 0)
        lines += [
            f"        wq = dt({W[q]!r})",
            f"        plus = dt(0.5) * (h{q} + h{r}) - wq * rho",
            f"        minus = dt(0.5) * (h{q} - h{r}) - dt(3.0) * wq * (0 {ej})",
            f"        fm = fcoef * wq * (0 {ef})",
            f"        h_out[n, {q}] = h{q} - op * plus - om * minus + fm",
            f"        h_out[n, {r}] = h{r} - op * plus + om * minus - fm",
        ]
    return "\n".join(lines) + "\n"


_namespace = {"nb": nb}
exec(compile(_trt_source(), "<multiscale.lbm._kernels.trt_step>", "exec"), _namespace)
# one fused pull-stream + TRT collision over all fluid nodes (halfway bounce-back at solid
# links): linear (Stokes) equilibrium h_eq = w (drho + 3 e.j) with j = sum h e + F/2, and the
# Guo body force (1 - omega_minus/2) 3 w e.F in the antisymmetric part. fastmath and numpy's error
# model (no zero-division checks) let LLVM vectorise the collision: 57 % of the float64 roofline
# instead of 52 % at 128^3 (benchmarks/bench_lbm.py); divergence is still caught by the driver.
trt_step = nb.njit(parallel=True, cache=False, fastmath=True, error_model="numpy", boundscheck=False)(
    _namespace["trt_step"])


@nb.njit(parallel=True, cache=True)
def velocities(h, src, opposite, e, force, out):  # pragma: no cover - compiled
    """Fluid velocity ``u = sum h e + F/2`` at every node (rho_0 = 1), from post-collision ``h``."""
    n_nodes = h.shape[0]
    for n in nb.prange(n_nodes):
        ux = 0.5 * force[0]
        uy = 0.5 * force[1]
        uz = 0.5 * force[2]
        for q in range(1, 19):
            s = src[n, q]
            v = h[s, q] if s >= 0 else h[n, opposite[q]]
            ux += v * e[q, 0]
            uy += v * e[q, 1]
            uz += v * e[q, 2]
        out[n, 0] = ux
        out[n, 1] = uy
        out[n, 2] = uz
