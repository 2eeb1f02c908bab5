"""Numba kernels of :mod:`multiscale.lbm`: D3Q19 lattice, fluid-node streaming tables, TRT step.

Populations are stored as deviations ``h_q = f_q - w_q rho_0`` (rho_0 = 1) over fluid nodes only,
so float32 keeps its digits and memory follows the pore volume, in blocks of ``LANES`` nodes:
``h[b, q * LANES + l]`` is population q of node b * LANES + l (the nodes in C order of their
voxels). The steps rewrite the array in place (the AA pattern, see :func:`_inplace_source`): the
even step collides a block's nodes as vectors, the odd step gathers each node's populations through
the slot table (:func:`slot_table`). Against the node-major layout ``h[node, q]`` of commit 578df04
this ran the pair of steps 1.25-1.48x as fast on the 128^3 packing (float64 and float32, halfway and
sub-voxel walls, one and two threads; README, "LBM kernel speed"), and the two-pass collision of
:func:`_relax` 1.06-1.42x as fast again.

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


#: Nodes per block of the population array: ``h[b, q * LANES + l]`` holds population q of node
#: b * LANES + l, so the even step's loads and stores of a block's LANES nodes are vectors.
LANES = 4
_SHIFT = LANES.bit_length() - 1
assert 1 << _SHIFT == LANES  # the flat index uses a shift and a mask
#: Values of one block (a row of the population array).
ROW = 19 * LANES
#: Links whose source x_n - e_q lies in the next x plane, where the odd step's reads first land.
LEADING = [int(q) for q in range(1, 19) if E[q, 0] < 0]
#: The other links, whose lines the odd step asks for in float64 only (see _intrinsics).
TRAILING = [q for q in range(1, 19) if q not in LEADING]
# Prefetch distance in nodes (the odd step's; the two-array reference's, as it was)
PREFETCH_AHEAD = 64


def _flat(node: str, q: str) -> str:
    """Expression of the flat index (into ``h.reshape(-1)``) of population ``q`` of ``node``."""
    return f"(({node}) >> {_SHIFT}) * {ROW} + ({q}) * {LANES} + (({node}) & {LANES - 1})"


#: Words of a node's row of the slot table (:func:`slot_table`): word k holds the slots of the pair
#: q = 2k + 1 (low 32 bits) and its opposite 2k + 2 (high 32 bits), word 9 the slot of q = 0.
SLOT_WORDS = 10
assert all(OPPOSITE[2 * k + 1] == 2 * k + 2 for k in range(9))  # E lists each pair side by side
#: A word's low half, and the shift to its high half (uint64 constants: numba would turn a mix of
#: uint64 and an int64 literal into float64)
M32, S32 = np.uint64(0xFFFFFFFF), np.uint64(32)
#: The uint64 constants of the generated steps, whose block and node indices are unsigned so that numba
#: emits no negative-index wraparound for them: defined in the generated module and in the namespace of
#: :func:`compile_source`. ``U1`` and ``ULANES`` are 1 and ``LANES``, ``UAHEAD`` ``PREFETCH_AHEAD``,
#: ``U40`` the shift of the even step's ``again``.
UNSIGNED = {"M32": M32, "S32": S32, "U1": np.uint64(1), "ULANES": np.uint64(LANES),
            "UAHEAD": np.uint64(PREFETCH_AHEAD), "U40": np.uint64(40)}
#: The word of q's slot in a row of the slot table, and the shift of its half (0 low, 32 high)
SLOT_WORD = np.array([9] + [(q - 1) // 2 for q in range(1, 19)], dtype=np.int64)
SLOT_SHIFT = np.array([0] + [0 if q % 2 else 32 for q in range(1, 19)], dtype=np.uint64)


def _slot(node: str, q: int) -> str:
    """Expression of the slot (a flat index) that ``node`` reads and rewrites along ``q`` in an odd
    step: a half of its word in the slot table (the generated module defines :data:`M32` and
    :data:`S32`)."""
    return f"(slot[{node}, {SLOT_WORD[q]}] {'>> S32' if SLOT_SHIFT[q] else '& M32'})"


def _constants(array: str) -> list:
    """Lines of a step's head that set the relaxation constants of :func:`_relax` once per call."""
    lines = [f"    dt = {array}.dtype.type", "    op = dt(omega_plus)", "    om = dt(omega_minus)",
             "    hop = dt(0.5) * op", "    hom = dt(0.5) * om", f"    opw0 = op * dt({W[0]!r})"]
    for name, w in (("1", W[1]), ("2", W[7])):  # the faces' and the edges' weights
        lines += [f"    opw{name} = op * dt({w!r})", f"    om3w{name} = om * dt(3.0) * dt({w!r})"]
    # Guo's force term of a pair's antisymmetric part, (1 - om/2) 3 w e.F, is om 3 w e.(1/om - 1/2) F:
    # folded into the momentum j = sum m + F/2 of its equilibrium, it makes j' = sum m + F/om
    lines += [f"    jf{axis} = dt(force[{d}]) / om" for d, axis in enumerate("xyz")]
    return lines


def _suffix(lane) -> str:
    """Suffix of the generated names of ``lane`` (an int, or None for a node on its own)."""
    return "" if lane is None else f"_{lane}"


def _relax(load, store, lanes=(None,), indent: str = "        ") -> list:
    """Lines of the TRT collision (Stokes equilibrium, Guo force) of the populations that
    ``load(q, lane, again)`` reads (``lane`` one of ``lanes``: a block's lane numbers, or None for
    a node on its own); ``store(q, lane, value)`` gives the statement that keeps the new h~_q. No
    per-node array: LLVM keeps the values in registers, or in vectors across a block's lanes.

    Two passes. The first sums rho and j' (the momentum with the force term folded in, see
    :func:`_constants`) from each pair's (q, qbar) sum p and difference m (9 and 12 additions where
    the 19 populations take 18 and 30). The second reads each pair again
    (``again``), relaxes it (each equilibrium part one multiply-add) and stores it at once. Where
    ``load`` reads memory, a lane holds about ten values instead of the 19 populations with their
    sums, differences and new values, which did not fit the 16 vector registers of x86-64: in
    their machine code here (AVX2) the odd steps stored 55-63 spilled values per node and the even
    steps 46-50 spilled vectors per block, now 1-9 (halfway and sub-voxel walls, float64 and
    float32; the speed gained is in the README, "LBM kernel speed").
    """
    lines, named = [], [(lane, _suffix(lane)) for lane in lanes]
    for lane, x in named:
        lines.append(f"h0{x} = {load(0, lane, False)}")
        for q in PAIRS:
            a, b = load(q, lane, False), load(OPPOSITE[q], lane, False)
            lines += [f"p{q}{x} = {a} + {b}", f"m{q}{x} = {a} - {b}"]
        lines.append(f"rho{x} = h0{x} + " + " + ".join(f"p{q}{x}" for q in PAIRS))
        for d, axis in enumerate("xyz"):
            terms = " ".join(("+" if E[q, d] > 0 else "-") + f" m{q}{x}" for q in PAIRS if E[q, d] != 0)
            lines.append(f"j{axis}{x} = jf{axis} {terms}")
    for lane, x in named:  # after every lane's first reads, which a store before them would keep apart
        lines += [store(0, lane, f"h0{x} - op * h0{x} + opw0 * rho{x}"),
                  f"a1{x} = opw1 * rho{x}", f"a2{x} = opw2 * rho{x}"]
    for q in PAIRS:
        r = OPPOSITE[q]
        weight = "1" if W[q] == W[1] else "2"
        for lane, x in named:
            # no integer literal in the sums: numba would promote float32 terms to float64 with it
            ej = " ".join(("+" if E[q, d] > 0 else "-") + f" j{'xyz'[d]}{x}" for d in range(3) if E[q, d] != 0)
            # new_q = h_q - op (p/2 - w rho) - om (m/2 - 3 w e.j'), new_qbar with the antisymmetric part reversed
            lines += [f"g{x} = {load(q, lane, True)}", f"gbar{x} = {load(r, lane, True)}",
                      f"base{x} = a{weight}{x} - hop * (g{x} + gbar{x})",
                      f"odd{x} = hom * (g{x} - gbar{x}) - om3w{weight} * ({ej.removeprefix('+ ')})"]
        for lane, x in named:
            lines += [store(q, lane, f"g{x} + base{x} - odd{x}"), store(r, lane, f"gbar{x} + base{x} + odd{x}")]
    return [indent + line for line in lines]


def _move(load, store, lanes=(None,), indent: str = "        ") -> list:
    """The lines of :func:`_relax` without the collision: each new h~_q is the h_q read (the
    benchmarks' move ceiling)."""
    lines = [f"h{q}{_suffix(lane)} = {load(q, lane, False)}" for lane in lanes for q in range(19)]
    lines += [store(q, lane, f"h{q}{_suffix(lane)}") for lane in lanes for q in range(19)]
    return [indent + line for line in lines]


def _pulled(q: int, interpolated: bool) -> str:
    """Expression of the population arriving at node n along q in the two-array pull step (the
    benchmarks' reference): bounce-back at walls, CLI at the interpolated ones."""
    r = OPPOSITE[q]
    if not interpolated:
        return f"h_in[s, {q}] if s >= 0 else h_in[n, {r}]"
    return (f"h_in[s, {q}] if s >= 0 else h_in[n, {r}] + "
            f"kappa[-s - 1] * (h_in[far[-s - 1], {r}] - h_in[n, {q}])")


def _pull_source(interpolated: bool) -> str:
    """Source of the two-array pull step (``h_out[node, q]`` from ``h_in``, node-major, over every node
    in a ``prange``) that the in-place steps replaced, with its software prefetch (float64 only, see
    :func:`multiscale.lbm._intrinsics.prefetch_row`); the benchmarks and the tests compile it as
    their reference. ``src`` carries wall link l as ``-(l + 1)`` (:func:`boundary_links`)."""
    name = "trt_interpolated_pull" if interpolated else "trt_pull"
    extra = ", kappa, far" if interpolated else ""
    lines = [f"def {name}(h_in, h_out, src{extra}, omega_plus, omega_minus, force):",
             "    n_nodes = h_in.shape[0]", *_constants("h_in"), "    for n in nb.prange(n_nodes):",
             f"        ahead = src[min(n + {PREFETCH_AHEAD}, n_nodes - 1), 8]",
             "        if ahead >= 0:", "            prefetch_row(h_in, ahead)", "        h0 = h_in[n, 0]"]
    for q in range(1, 19):
        lines += [f"        s = src[n, {q}]", f"        h{q} = {_pulled(q, interpolated)}"]
    # the pulled values are loaded once, into locals: this step keeps the one-pass collision
    lines += _relax(lambda q, lane, again: f"h{q}", lambda q, lane, value: f"h_out[n, {q}] = {value}")
    return "\n".join(lines) + "\n"


def _links(block: str, indent: str = "        ") -> list:
    """The CLI updates done at the end of ``block`` (see :func:`_inplace_source`): for the links
    ``done_first[b] .. done_first[b + 1] - 1``, whose node n and far node x_n + e_q have both collided
    by then, slot ``at[l]`` = (n, q), which holds n's new h~_qbar, += kappa (the slot ``far[l]``, the
    far node's new h~_qbar, less the slot ``own[l]``, n's new h~_q) (:func:`behind_slots`)."""
    return [f"{indent}for l in range(done_first[{block}], done_first[{block} + U1]):", f"{indent}    {_CLI_UPDATE}"]


#: The CLI update of link l (:func:`_links`), in the steps and in ``cli_links``
_CLI_UPDATE = "flat[at[l]] += kappa[l] * (flat[far[l]] - flat[own[l]])"


def _crossing_source() -> str:
    """Source of ``cli_links(h, at, own, far, kappa, first)``: the CLI updates of :func:`_links` for the
    links ``first .. len(at) - 1`` of a step (those whose node and far node lie in two threads' ranges,
    :func:`merged_links`), run after the step."""
    return ("def cli_links(h, at, own, far, kappa, first):\n    flat = h.reshape(-1)\n"
            f"    for l in range(first, at.shape[0]):\n        {_CLI_UPDATE}\n")


def _inplace_source(odd: bool, interpolated: bool, prefetch: bool = True, collide: bool = True) -> str:
    """Source of one step of the in-place (AA) pattern (Bailey et al. 2009): one array of
    populations, rewritten where it is read, in steps that alternate, over the blocks
    ``start .. stop`` of ``LANES`` nodes.

    - even: node n reads its own populations (those streamed to it) and writes each new h~_q into
      its own slot at qbar: no table, no neighbour. The block's lanes collide side by side, written
      out lane by lane so that LLVM's SLP vectoriser turns them into vector loads, arithmetic and
      stores (1.9x as fast in float64 and 2.2x in float32 as a node at a time, one thread, 128^3).
    - odd: node n reads along q the slot (x_n - e_q, qbar) (:func:`slot_table`) and writes h~_qbar
      back into that same slot, which is the slot (x_n + e_qbar, qbar) that h~_qbar streams to; at a
      wall the slot is its own (x_n, q), i.e. bounce-back. The reads are gathers, a node at a time;
      with ``prefetch`` a node first asks for the lines that the node ``PREFETCH_AHEAD`` nodes ahead
      reads: along the ``LEADING`` links, whose reads land first in the next x plane, and in
      float64 along all the others too (the hardware prefetchers do not follow the blocked rows;
      on the 128^3 packing, against no prefetch: 1.5-1.8x in float64 with all 18 links, 1.2-1.5x
      with the 5 leading ones, one and two threads).

    Every slot is read and written by one node of a step, so the nodes run in any order, ranges of
    blocks on separate threads, and the population array is not doubled: 304 or 384 bytes per
    float64 node-step against the two-array pull step's 528 (its write also reads, write-allocate).

    With CLI walls (``interpolated``) the bounce-back slot (x_n, q) of an interpolated link
    l (flat slot ``at[l]``) gets the rule of :func:`boundary_links`, h_q(n) = h~_qbar(n) + kappa
    (h~_qbar(x_n + e_q) - h~_q(n)), from three post-collision values of the step, in one update at
    the end of the block where node n and its far node x_n + e_q have both collided (the links
    ``done_first[b] .. done_first[b + 1] - 1``, :func:`_links`; :func:`merged_links` orders them).
    The three slots belong to n or to its far node alone in a step, so no other node reads or
    writes them in between, and after each step the array holds what the next step collides (the
    CLI values included). A link whose two nodes lie in the ranges of two threads is left to
    :func:`cli_links` after the step. Against the two halves of the links before and after each
    block's collisions (10 loads and 2 stores a link and step, now 7 and 1): the sub-voxel steps
    1.05-1.10x as fast in float64 and 1.10-1.14x in float32 (one thread, the paper's and the demo's
    DEM cells; README, "LBM kernel speed").

    ``collide=False`` leaves the collision out (:func:`_move`): the benchmarks' move ceiling.
    """
    name = ("trt_odd" if odd else "trt_even") + ("_interpolated" if interpolated else "")
    arguments = "h" + (", slot" if odd else "") + (", done_first, at, own, far, kappa" if interpolated else "")
    lines = [f"def {name}({arguments}, omega_plus, omega_minus, force, start, stop):", *_constants("h")]
    if odd or interpolated:
        lines.append("    flat = h.reshape(-1)")
    if odd and prefetch:
        lines.append("    last = np.uint64(h.shape[0] * LANES - 1)")
    # unsigned block and node indices (every constant they meet is one of UNSIGNED): with signed ones
    # numba checks each index into h and slot for a negative value
    lines.append("    for b in range(np.uint64(start), np.uint64(stop)):")
    relax = _relax if collide else _move
    if odd:
        lines.append("        for n in range(b * ULANES, b * ULANES + ULANES):")
        if prefetch:
            ahead = "min(n + UAHEAD, last)"
            lines += [f"            prefetch_at(flat, {_slot(ahead, q)})" for q in LEADING]
            lines += [f"            prefetch_at_float64(flat, {_slot(ahead, q)})" for q in TRAILING]
        # the slot table is read again for every access: between the stores LLVM must load it anew,
        # which costs less than keeping 19 indices in registers (they spilled); a pair's two reads
        # share one load of their word
        lines += relax(lambda q, lane, again: f"flat[{_slot('n', q)}]",
                       lambda q, lane, value: f"flat[{_slot('n', OPPOSITE[q])}] = {value}", indent="            ")
    else:
        # `again` is b (b < 2**30), written so that LLVM cannot prove it: it then reads each pair a
        # second time rather than keep the first pass's values of all four lanes in registers
        lines.append("        again = b + (b >> U40)")
        lines += relax(lambda q, lane, again: f"h[{'again' if again else 'b'}, {q * LANES + lane}]",
                       lambda q, lane, value: f"h[again, {OPPOSITE[q] * LANES + lane}] = {value}",
                       lanes=range(LANES))
    if interpolated:
        lines += _links("b")
    return "\n".join(lines) + "\n"


def _moments_source() -> str:
    """Source of the convergence check: per chunk of nodes, the sum and the largest square of the
    velocity of the populations the next step collides, in either layout, with no velocity field
    stored unless ``field`` has rows (a check, one pass per time level, cost 1.6 node-major time
    steps on the demo's and the paper's DEM cells; not re-measured with the blocked layout)."""
    lines = [
        "def velocity_moments(h, swapped, slot, n_nodes, force, partial, field):",
        "    flat = h.reshape(-1)",
        "    chunk = (n_nodes + partial.shape[0] - 1) // partial.shape[0]",
        "    keep = field.shape[0] > 0",
        "    for c in nb.prange(partial.shape[0]):",
        "        sx, sy, sz, top = 0.0, 0.0, 0.0, 0.0",
        "        for n in range(c * chunk, min(n_nodes, (c + 1) * chunk)):",
        "            if swapped:",
    ]
    lines += [f"                h{q} = flat[{_slot('n', q)}]" for q in range(19)]
    lines += ["            else:", f"                own = {_flat('n', '0')}"]
    lines += [f"                h{q} = flat[own + {q * LANES}]" for q in range(19)]
    for d, axis in enumerate("xyz"):
        terms = [("+" if E[q, d] > 0 else "-") + f" h{q}" for q in range(1, 19) if E[q, d] != 0]
        lines.append(f"            u{axis} = 0.5 * force[{d}] + float(" + " ".join(terms).removeprefix("+ ") + ")")
    lines += [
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
    """Text of the generated module: the four in-place steps, the crossing links' update and the check."""
    head = ('"""TRT kernels generated by multiscale.lbm._kernels, loaded as the module '
            'multiscale.lbm._generated_lbm_trt (do not edit: rewritten when the generator changes)."""\n\n'
            'import numba as nb\nimport numpy as np\n\n'
            'from multiscale.lbm._intrinsics import prefetch_at, prefetch_at_float64\n\n'
            f'LANES = {LANES}\n' + "".join(f"{name} = np.uint64({int(value)})\n" for name, value in UNSIGNED.items()))
    # numba's cache does not see a change of the intrinsics' code generation: their hash in the
    # text names a new file, hence a new cache entry
    digest = hashlib.sha256(Path(_intrinsics.__file__).read_bytes()).hexdigest()[:16]
    head += f"# multiscale.lbm._intrinsics {digest}\n\n\n"
    steps = [_inplace_source(odd, interpolated) for interpolated in (False, True) for odd in (False, True)]
    return head + "\n\n".join(steps + [_crossing_source(), _moments_source()])


@jit()
def slot_table(code, opposite):  # pragma: no cover - compiled
    """The flat index (into the blocked population array, see ``LANES``) of the slot that node n
    reads and rewrites along q in an odd step: (x_n - e_q, qbar) where that node is fluid
    (``code[n, q] >= 0``), else its own (n, q), bounce-back. The rows of the padding nodes that
    fill the last block point at their own slots: those nodes bounce back on every link and no
    fluid node reads them.

    Returns a (blocks * LANES, ``SLOT_WORDS``) uint64 table: word k of row n holds the slot of
    q = 2k + 1 in its low 32 bits and that of its opposite q = 2k + 2 in its high 32 bits, word 9
    the slot of q = 0 (its high half 0), so that one load gives the odd step both indices of a
    pair. Against one uint32 per link (76 bytes per node, 80 now) the odd step's loop issues 109 loads
    per node instead of 135 in float64 (127 in float32) and the pair of steps ran 1.11x as fast with
    halfway walls and 1.08x with sub-voxel walls, 1.06x and 1.03x in float32 (128^3 packing, one
    thread, alternated in one process, the same bits; README, "LBM kernel speed"). Unsigned, so that
    numba emits no negative-index wraparound for the gathers (a flat index stays below 2**32 up to
    226 million nodes).
    """
    n_nodes = code.shape[0]
    padded = (n_nodes + LANES - 1) // LANES * LANES
    slot = np.zeros((padded, SLOT_WORDS), dtype=np.uint64)
    for n in range(padded):
        for q in range(19):
            s = code[n, q] if n < n_nodes and q > 0 else -1
            if s >= 0:
                flat = (s >> _SHIFT) * ROW + opposite[q] * LANES + (s & (LANES - 1))
            else:
                flat = (n >> _SHIFT) * ROW + q * LANES + (n & (LANES - 1))
            slot[n, SLOT_WORD[q]] |= np.uint64(flat) << SLOT_SHIFT[q]
    return slot


def to_blocks(h: np.ndarray) -> np.ndarray:
    """(N, 19) populations, node-major, as the blocked array (ceil(N / LANES), ROW); padding zero."""
    blocks = -(-h.shape[0] // LANES)
    out = np.zeros((blocks * LANES, 19), dtype=h.dtype)
    out[:h.shape[0]] = h
    return np.ascontiguousarray(out.reshape(blocks, LANES, 19).transpose(0, 2, 1)).reshape(blocks, ROW)


def from_blocks(h: np.ndarray, nodes: int) -> np.ndarray:
    """The blocked array ``h`` as (nodes, 19) populations, node-major (a copy)."""
    return h.reshape(-1, 19, LANES).transpose(0, 2, 1).reshape(-1, 19)[:nodes].copy()


def flat_slots(nodes: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Flat indices (int64) of the slots (nodes, q) in the blocked array."""
    nodes, q = np.asarray(nodes, dtype=np.int64), np.asarray(q, dtype=np.int64)
    return (nodes >> _SHIFT) * ROW + q * LANES + (nodes & (LANES - 1))


def behind_slots(nodes: np.ndarray, q: np.ndarray, far: np.ndarray) -> np.ndarray:
    """(2, L) uint32: for the interpolated links (n, q) whose fluid node x_n + e_q is ``far``, the
    flat slots (n, qbar) (row 0) and (far, q) (row 1). An even step puts n's new h~_q in the first and
    the far node's new h~_qbar in the second, an odd step the other way round: the two values of the
    CLI update (:func:`_links`). A table instead of index arithmetic
    in the steps ran the sub-voxel even step 0.86x and the odd 0.79x as long (one thread, float64,
    a cell of the paper's last snapshot; README, "LBM kernel speed").

    Examples
    --------
    Link q = 1 (+x) of node 0, whose fluid node x_0 + e_1 is node 5: the even step reads slot
    (0, 2) = 2 LANES, the odd step slot (5, 1) = ROW + LANES + 1 (node 5 is lane 1 of block 1):

    >>> behind_slots([0], [1], [5]).tolist()
    [[8], [81]]
    """
    q = np.asarray(q, dtype=np.int64)
    return np.stack([flat_slots(nodes, OPPOSITE[q]), flat_slots(far, q)]).astype(np.uint32)


def merged_links(node: np.ndarray, far: np.ndarray, bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The order in which the in-place steps update the CLI links (see :func:`_inplace_source`), for
    the threads' ranges of blocks ``bounds`` (``bounds[i] .. bounds[i + 1] - 1`` on thread i).

    A link is done at the end of the block of its node or of its far node, whichever comes later,
    by the thread of that block; a link whose two blocks lie in two threads' ranges is done after
    the step by :func:`cli_links`.

    Parameters
    ----------
    node, far : ndarray of int
        (L,) each link's node n and far node x_n + e_q.
    bounds : ndarray of int
        (threads + 1,) the ranges' first blocks, then the number of blocks.

    Returns
    -------
    order : ndarray of int64
        (L,) the links in the order of their updates, the ranges' crossing links last.
    done_first : ndarray of uint64
        (blocks + 2,) the links done at the end of block b are ``order[done_first[b] .. done_first[b + 1] - 1]``;
        the crossing links ``done_first[blocks] .. L - 1``.

    Examples
    --------
    Two links, from node 0 to far node 9 (blocks 0 and 2) and from node 5 to 4 (both in block 1), on
    one thread and on two, whose ranges are blocks 0-1 and 2:

    >>> order, first = merged_links(np.array([0, 5]), np.array([9, 4]), np.array([0, 3]))
    >>> order.tolist(), first.tolist()
    ([1, 0], [0, 0, 1, 2, 2])
    >>> order, first = merged_links(np.array([0, 5]), np.array([9, 4]), np.array([0, 2, 3]))
    >>> order.tolist(), first.tolist()
    ([1, 0], [0, 0, 1, 1, 2])
    """
    blocks = int(bounds[-1])
    low = np.minimum(node, far) // LANES
    done = np.maximum(node, far) // LANES
    crossing = np.searchsorted(bounds, low, side="right") != np.searchsorted(bounds, done, side="right")
    key = np.where(crossing, blocks, done)
    order = np.argsort(key, kind="stable")
    return order, np.searchsorted(key[order], np.arange(blocks + 2)).astype(np.uint64)


_namespace = load_generated("lbm_trt", _module_source())
# fused stream + TRT collision over all fluid nodes, in place (see _inplace_source): linear (Stokes)
# equilibrium h_eq = w (drho + 3 e.j) with j = sum h e + F/2, and the Guo body force
# (1 - omega_minus/2) 3 w e.F in the antisymmetric part; halfway bounce-back at solid links, or CLI
# interpolated bounce-back at the links of the wall table. fastmath and numpy's error model (no
# zero-division checks) let LLVM vectorise the even step's lanes; divergence is still caught by the
# driver. The halfway steps read no wall table, so cells without sub-voxel walls pay nothing for the
# interpolated variant. Cached on disk (see multiscale.lbm._cache): a process after the first loads
# the machine code in < 1 s.
# The steps are serial over a range of blocks, without the GIL, and the driver runs the ranges on its
# own threads: numba 0.56 loads a parallel (prange) odd step from its disk cache as slower machine code
# than it compiles (18.9 against 33.5 M/s in float64, 17.5 against 38.9 in float32, one thread, the
# paper's DEM cell, node-major layout), which a serial kernel does not suffer (34.7 against 34.1 M/s).
#: numba options of the generated steps (also the references' that :func:`compile_source` compiles)
STEP_OPTIONS = {"fastmath": True, "error_model": "numpy", "boundscheck": False, "nogil": True}
_compile_step = jit(**STEP_OPTIONS)
_compile = jit(parallel=True, fastmath=True, error_model="numpy", boundscheck=False)
trt_even = _compile_step(_namespace["trt_even"])
trt_odd = _compile_step(_namespace["trt_odd"])
trt_even_interpolated = _compile_step(_namespace["trt_even_interpolated"])
trt_odd_interpolated = _compile_step(_namespace["trt_odd_interpolated"])
#: the step of each (interpolated walls, odd step)
STEPS = {(False, False): trt_even, (False, True): trt_odd,
         (True, False): trt_even_interpolated, (True, True): trt_odd_interpolated}
#: the CLI updates of the links across two threads' ranges, after a step (:func:`_crossing_source`)
cli_links = _compile_step(_namespace["cli_links"])


#: ``partial[c] = (sum u_x, sum u_y, sum u_z, max |u|^2)`` over chunk c of the nodes, u the velocity
#: of the populations in ``h`` that the next step collides (``swapped``: the next step is odd);
#: float64 sums whatever the precision; u itself in ``field[n]`` if ``field`` has rows.
velocity_moments = _compile(_namespace["velocity_moments"])


def compile_source(source: str, name: str, parallel: bool = False):
    """Compile one function of generated text (:func:`_inplace_source`, :func:`_pull_source`) in this
    process with the steps' options, without the disk cache: the references of the tests and the
    benchmarks.

    Parameters
    ----------
    source : str
        Text of the function, which may use ``nb``, ``np``, ``LANES``, the constants of
        :data:`UNSIGNED` and the prefetch intrinsics.
    name : str
        The function's name in ``source``.
    parallel : bool
        Compile with ``parallel=True`` (the pull step's ``prange``); else ``prange`` is ``range``.

    Returns
    -------
    numba dispatcher
    """
    namespace = {"nb": nb, "np": np, "LANES": LANES, **UNSIGNED, "prefetch_row": _intrinsics.prefetch_row,
                 "prefetch_at": _intrinsics.prefetch_at, "prefetch_at_float64": _intrinsics.prefetch_at_float64}
    exec(source, namespace)  # noqa: S102 - this module's generator
    return nb.njit(parallel=parallel, **STEP_OPTIONS)(namespace[name])


def compile_jobs(precision: str, interpolated: bool) -> list:
    """One call per kernel that a cell solve of ``precision`` compiles, on a one-node dummy lattice
    with the argument types the driver passes, in an order that shares their compile time evenly
    when dealt round robin to two ranks: ranks that share a cache can compile some each and load the
    others' from disk (``permeability_cells``) instead of every rank compiling them all on a fresh
    cache.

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
    h = np.zeros((1, ROW), dtype=dt)
    code = np.full((1, 19), -1, dtype=np.int32)  # one node, every link a wall
    slot = np.zeros((LANES, SLOT_WORDS), dtype=np.uint64)
    done_first, at, kappa = np.zeros(2, dtype=np.uint64), np.zeros(0, dtype=np.uint32), np.zeros(0, dtype=dt)
    force, partial, field = np.zeros(3), np.zeros((64, 4)), np.zeros((0, 3))
    coords, shape = np.zeros((1, 3), dtype=np.int32), np.ones(3, dtype=np.int64)
    links = (done_first, at, at, at, kappa) if interpolated else ()
    even = lambda: STEPS[interpolated, False](h, *links, 1.0, 1.0, force, 0, 1)  # noqa: E731
    odd = lambda: STEPS[interpolated, True](h, slot, *links, 1.0, 1.0, force, 0, 1)  # noqa: E731
    # compile seconds on an empty cache (one process, sub-voxel set): even 3.1-3.2, check 1.7,
    # wrap 1.0, source 1.7, node 0.6, odd 1.2, slot 0.2-0.3, links 0.5: in this order two ranks
    # (make demo) compile 4.8-5.1 and 5.0-5.1 s each, round robin (5.7-5.8 and 4.8-5.2 costliest
    # first), three ranks 5.2 s at most
    return [even,
            lambda: velocity_moments(h, True, slot, 1, force, partial, field),
            lambda: wrap_labels(code, E, coords, shape),
            lambda: source_table(np.zeros((1, 1, 1), dtype=np.int32), coords, E),
            lambda: node_index(np.ones((1, 1, 1), dtype=np.bool_)),
            odd,
            lambda: slot_table(code, OPPOSITE),
            lambda: boundary_links(code, coords, np.zeros((1, 1, 1)), shape, E, OPPOSITE)]
