"""Contact graph and its Cheeger constant: sampled quotients, spectral bounds, exact oracle.

Two isoperimetric numbers of a graph G = (V, E) appear here, always labelled:

* **edge expansion** (the paper's eq. 13): h_E = min |dA| / |A| over 0 < |A| <= |V|/2;
* **conductance**: phi = min |dS| / min(vol S, vol V\\S), vol = sum of degrees.

The Cheeger inequality bounds the conductance by the second-smallest eigenvalue
lambda_2 of the normalised Laplacian: lambda_2 / 2 <= phi <= sqrt(2 lambda_2)
(Chung 1997, Spectral Graph Theory, ch. 2).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Iterator, Sequence

import networkx as nx
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from multiscale._checks import check_record, figure_path, real_array, real_number
from multiscale.dem.data import Contacts, Particles
from multiscale.topology import _kernels

__all__ = ["contact_graph", "CheegerSamples", "cheeger_sampling", "SweepCut", "CheegerBounds", "cheeger_bounds",
           "CheegerExact", "cheeger_exact", "plot_cheeger"]

log = logging.getLogger(__name__)

#: Largest graph :func:`cheeger_exact` enumerates (2^n subsets).
EXACT_MAX_NODES = 20
#: Most grains :func:`contact_graph` makes nodes of: about 800 times the paper's specimen (129,000
#: grains). networkx takes about 1 s and 230 MB per million nodes, so this bound is some 100 s and
#: 23 GB; a larger count is almost surely a mistake (an id or a byte count, not a number of grains).
MAX_GRAINS = 10**8


def _count(name: str, value, least: int) -> int:
    """``value`` as an int >= ``least`` (an integer type: 2.0 is refused, not truncated), or a one-line ValueError."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < least:
        shown = repr(value) if len(repr(value)) <= 60 else f"<{type(value).__name__}>"
        raise ValueError(f"{name} = {shown}: must be an int >= {least}. Hint: pass a whole number as an int "
                         "(a float is not truncated)")
    return int(value)


def _undirected(graph, what: str) -> None:
    """Refuse a graph that is not a simple undirected :class:`networkx.Graph` (``what`` names the caller)."""
    if not isinstance(graph, nx.Graph):
        raise ValueError(f"graph: a {type(graph).__name__}, not a networkx graph; allowed: an undirected "
                         f"networkx.Graph. Hint: build it with contact_graph")
    if graph.is_directed():
        raise ValueError(f"graph: a directed {type(graph).__name__}; {what} is defined on undirected graphs only "
                         "(a contact is symmetric). Hint: pass graph.to_undirected()")
    if graph.is_multigraph():
        raise ValueError(f"graph: a {type(graph).__name__} (parallel edges); {what} counts each contacting pair "
                         "once. Hint: pass networkx.Graph(graph), or build it with contact_graph")


def contact_graph(contacts: Contacts, n_particles: int) -> nx.Graph:
    """Undirected contact graph: grains are nodes ``0..n_particles-1``, load-bearing contacts edges.

    A contact is an edge when its compressive normal force (:meth:`Contacts.normal_force`)
    is > 0; grains without such a contact stay in the graph as isolated nodes (rattlers).

    ``n_particles`` may exceed the largest grain index the contacts name plus one (grains of higher
    index that touch nothing are rattlers too, and a snapshot may have no contact at all), so it is
    bounded by :data:`MAX_GRAINS`, not by the contacts.

    Parameters
    ----------
    contacts : Contacts
        The contacts of one snapshot; ``i`` and ``j`` index the grains.
    n_particles : int
        Number of grains N (nodes ``0..N-1``): an int (not a bool or a float) from 1 to
        :data:`MAX_GRAINS`, above every index the contacts name.

    Returns
    -------
    networkx.Graph
        N nodes, one edge per grain pair with a compressive contact (self-loops dropped).

    Raises
    ------
    ValueError
        ``contacts`` that is not a :class:`Contacts`, an ``n_particles`` that is not an int >= 1
        (2.0 and True included) or is above :data:`MAX_GRAINS`, or a contact index outside
        ``[0, n_particles)``.

    Examples
    --------
    Three grains in a row: 0-1 pressed together (the force on 0 points away from 1), 1-2 pulled:

    >>> from multiscale.dem.data import Contacts
    >>> contacts = Contacts(i=np.array([0, 1]), j=np.array([1, 2]),
    ...                     force=np.array([[-1.0, 0, 0], [1.0, 0, 0]]),
    ...                     branch=np.array([[1.0, 0, 0], [1.0, 0, 0]]), periodic=np.zeros(2, bool))
    >>> graph = contact_graph(contacts, 3)
    >>> graph.number_of_nodes(), list(graph.edges)
    (3, [(0, 1)])
    """
    check_record("contacts", contacts, Contacts, "read them with multiscale.dem.read_contacts(path, particles)")
    n_particles = _count("n_particles", n_particles, 1)
    if n_particles > MAX_GRAINS:  # 10**12 ran on, building nodes, without a word
        raise ValueError(f"n_particles = {n_particles}: allowed: an int from 1 to {MAX_GRAINS:.0e} "
                         "(topology.cheeger.MAX_GRAINS; networkx needs some 230 MB per million nodes). Hint: pass "
                         "the number of grains, particles.n")
    if contacts.m and (contacts.i.min() < 0 or contacts.j.min() < 0
                       or max(contacts.i.max(), contacts.j.max()) >= n_particles):
        raise ValueError(f"contacts: indices must lie in [0, {n_particles}); got "
                         f"[{min(contacts.i.min(), contacts.j.min())}, {max(contacts.i.max(), contacts.j.max())}]")
    graph = nx.Graph()
    graph.add_nodes_from(range(n_particles))
    loaded = contacts.normal_force() > 0
    graph.add_edges_from(zip(contacts.i[loaded].tolist(), contacts.j[loaded].tolist()))
    graph.remove_edges_from(list(nx.selfloop_edges(graph)))
    return graph


def _csr(graph: nx.Graph) -> tuple[sp.csr_matrix, list]:
    """The adjacency (CSR, without the self-loops: a grain does not touch itself) and its node order."""
    loops = list(nx.selfloop_edges(graph))
    if loops:  # copied only then: a graph without self-loops keeps its matrix bit for bit
        graph = nx.Graph(graph)
        graph.remove_edges_from(loops)
    nodes = list(graph.nodes)
    adjacency = nx.to_scipy_sparse_array(graph, nodelist=nodes, weight=None, format="csr", dtype=np.float64)
    return sp.csr_matrix(adjacency), nodes


# --------------------------------------------------------------------------- sampling


@dataclass(frozen=True)
class CheegerSamples:
    """Cheeger quotients of sampled boxes (one row per non-empty sample).

    Attributes
    ----------
    size : (S,) float
        Box volume [m^3].
    inside : (S,) bool
        Box centred in the band (``True``) or in the host matrix.
    n_particles, n_cut : (S,) int
        |A| (grains with centres in the box) and |dA| (contacts from A to grains outside).
    quotient : (S,) float
        |dA| / |A|.
    n_empty : int
        Samples that held no grain (left out of the rows).
    n_too_large : int
        Samples with |A| > |V|/2, outside the definition of eq. 13 (left out).
    center : (S, 3) float or None
        Each box's centre [m] (the grain centre it was drawn at); ``None`` where not recorded.
    """

    size: np.ndarray
    inside: np.ndarray
    n_particles: np.ndarray
    n_cut: np.ndarray
    quotient: np.ndarray
    n_empty: int
    n_too_large: int
    center: np.ndarray | None = None

    def mean_quotient(self, inside: bool) -> float | None:
        """Mean quotient of the band (``inside=True``) or host samples, ``None`` when there are none.

        Parameters
        ----------
        inside : bool
            ``True`` for the boxes centred in the band, ``False`` for those in the host.

        Returns
        -------
        float or None
            Mean of |dA| / |A| over those boxes (dimensionless), ``None`` without such a box.

        Examples
        --------
        >>> samples = CheegerSamples(size=np.array([1e-9, 1e-9, 1e-9]), inside=np.array([True, True, False]),
        ...                          n_particles=np.array([4, 2, 5]), n_cut=np.array([2, 2, 10]),
        ...                          quotient=np.array([0.5, 1.0, 2.0]), n_empty=0, n_too_large=0)
        >>> samples.mean_quotient(True), samples.mean_quotient(False)
        (0.75, 2.0)
        >>> samples.rows()[0]
        {'size': 1e-09, 'inside': True, 'n_particles': 4, 'n_cut': 2, 'quotient': 0.5}
        """
        sel = self.inside == inside
        return float(self.quotient[sel].mean()) if sel.any() else None

    def rows(self) -> list[dict]:
        """The table as JSON-able dicts.

        Returns
        -------
        list of dict
            One per sample: ``size`` [m^3], ``inside``, ``n_particles``, ``n_cut``, ``quotient`` (see
            :meth:`mean_quotient` for an example) and, where recorded, ``center`` [m].
        """
        rows = [{"size": float(s), "inside": bool(i), "n_particles": int(n), "n_cut": int(c), "quotient": float(q)}
                for s, i, n, c, q in zip(self.size, self.inside, self.n_particles, self.n_cut, self.quotient)]
        if self.center is not None:
            for row, c in zip(rows, self.center.tolist()):
                row["center"] = c
        return rows


def _centres(name: str, centers, particles: Particles) -> np.ndarray:
    """Candidate box centres as a (K, 3) float array: finite, K >= 1, inside the box on non-periodic axes."""
    try:
        c = np.asarray(centers)
    except (ValueError, TypeError):
        c = np.asarray(None)
    if c.dtype.kind not in "iuf" or c.ndim != 2 or c.shape[1] != 3:
        raise ValueError(f"{name}: shape {c.shape} of {c.dtype}; allowed: a (K, 3) array of real coordinates [m]. "
                         "Hint: pass particles.x[mask], one row per centre")
    c = c.astype(np.float64)
    if len(c) == 0:
        raise ValueError(f"{name}: no candidate centres given")
    bad = ~np.all(np.isfinite(c), axis=1)
    if bad.any():
        raise ValueError(f"{name}: {int(bad.sum())} of {len(c)} centres are NaN or infinite (row "
                         f"{int(np.argmax(bad))}); allowed: finite coordinates [m]. Hint: drop those rows")
    out = ~particles.periodic & ((c < particles.box_lo) | (c > particles.box_hi))
    if out.any():
        row, axis = (int(v[0]) for v in np.nonzero(out))
        raise ValueError(f"{name}: {int(out.any(axis=1).sum())} of {len(c)} centres lie outside the specimen box "
                         f"along a non-periodic axis (row {row}: {'xyz'[axis]} = {c[row, axis]!r} m, box "
                         f"{particles.box_lo[axis]!r} .. {particles.box_hi[axis]!r} m); their boxes would hold no "
                         "grain. Hint: centres are in metres, like particles.x")
    return c


def cheeger_sampling(graph: nx.Graph, particles: Particles, centers_in, centers_out, sizes: Sequence[float],
                     samples: int = 200, seed: int = 0) -> CheegerSamples:
    """Sampled Cheeger quotients |dA|/|A| of boxes in and out of the band (the paper's Fig. 3).

    For each box volume in ``sizes`` and each side, ``samples`` cubes are centred
    on points drawn at random from ``centers_in`` (band) or ``centers_out`` (host);
    A is the set of grains whose centres lie in the cube (minimum image across
    periodic faces) and dA the graph edges from A to grains outside A.

    Parameters
    ----------
    graph : networkx.Graph
        Contact graph on nodes ``0..N-1`` (:func:`contact_graph`).
    particles : Particles
        The N grains (positions and periodic box).
    centers_in, centers_out : array_like (K, 3)
        Candidate box centres [m] in the band and in the host (e.g. their grain centres), within
        the specimen box along its non-periodic axes (periodic axes wrap).
    sizes : sequence of float
        Box volumes [m^3].
    samples : int
        Boxes per size and side (the paper: 200), >= 1.
    seed : int
        Seed of the random choice of centres, >= 0.

    Returns
    -------
    CheegerSamples
        One row per box that holds at least one grain and at most half of them.

    Raises
    ------
    ValueError
        ``particles`` not a :class:`Particles`; a directed graph or nodes not ``0..N-1``; ``samples``
        not an int >= 1 or ``seed`` not an int >= 0; box volumes not finite positive real numbers or
        whose edge reaches the specimen's smallest length; candidate centres not an (K, 3) array of
        finite numbers, outside the specimen box along a non-periodic axis (their boxes would hold
        no grain), or none on a side.
    """
    check_record("particles", particles, Particles, "read them with multiscale.dem.read_particles(path)")
    n = particles.n
    _undirected(graph, "the Cheeger quotient")
    if graph.number_of_nodes() != n or (n and set(graph.nodes) != set(range(n))):
        raise ValueError(f"graph: nodes must be 0..{n - 1} (one per grain), got {graph.number_of_nodes()} nodes")
    samples = _count("samples", samples, 1)
    seed = _count("seed", seed, 0)
    sides = {inside: _centres(f"centers_{'in' if inside else 'out'}", centers, particles)
             for inside, centers in ((True, centers_in), (False, centers_out))}
    sizes = real_array("sizes", sizes, "box volumes [m^3]", "pass floats, e.g. [1e-9, 8e-9]").ravel()
    if sizes.size == 0 or np.any(~np.isfinite(sizes)) or np.any(sizes <= 0):
        raise ValueError(f"sizes = {sizes.tolist()}: box volumes must be finite and > 0 [m^3]")
    edges = sizes ** (1.0 / 3.0)
    too_big = edges >= particles.period.min()
    if too_big.any():
        raise ValueError(f"sizes: a box of {sizes[too_big][0]:.3g} m^3 has an edge >= the specimen's smallest "
                         f"length {particles.period.min():.3g} m. Hint: sizes are volumes in m^3")
    adjacency, _ = _csr(graph)
    rng = np.random.default_rng(seed)
    rows: list[tuple] = []
    n_empty = n_large = 0
    member = np.zeros(n, dtype=np.bool_)
    for inside, centers in sides.items():
        for size, edge in zip(sizes, edges):
            for c in centers[rng.integers(0, len(centers), samples)]:
                _kernels.box_members(particles.x, c - edge / 2, edge, particles.period, particles.periodic, member)
                count, cut = _kernels.box_cut(adjacency.indptr, adjacency.indices, member)
                if count == 0:
                    n_empty += 1
                    continue
                if 2 * count > n:
                    n_large += 1
                    continue
                rows.append((size, inside, count, cut, cut / count, c))
    if n_empty:
        log.info("cheeger_sampling: %d of %d boxes held no grain and were left out", n_empty,
                 2 * samples * len(sizes))
    table = np.array(rows, dtype=[("size", float), ("inside", bool), ("n", np.int64), ("cut", np.int64),
                                  ("q", float), ("center", float, 3)])
    return CheegerSamples(size=table["size"], inside=table["inside"], n_particles=table["n"], n_cut=table["cut"],
                          quotient=table["q"], n_empty=n_empty, n_too_large=n_large, center=table["center"])


# --------------------------------------------------------------------------- spectral


@dataclass(frozen=True)
class SweepCut:
    """A vertex set found by sweeping the Fiedler vector, scored both ways.

    ``nodes`` is the smaller side; ``conductance`` and ``edge_expansion`` are those of the
    sweep prefix that minimises each (so they may come from different prefixes).
    """

    conductance: float
    edge_expansion: float
    n_cut: int
    nodes: tuple


@dataclass(frozen=True)
class CheegerBounds:
    """Spectral bounds of the contact graph's Cheeger constant.

    Iterating yields ``(lambda2, lower, upper, sweep)``, so it unpacks like a tuple.

    Attributes
    ----------
    lambda2 : float
        Second-smallest eigenvalue of the normalised Laplacian of the analysed component.
    lower, upper : float
        Cheeger bounds on the **conductance**: lambda2/2 and sqrt(2 lambda2).
    sweep : SweepCut
        Best Fiedler sweep cut (an upper bound on both conductance and edge expansion).
    n_nodes, n_components, n_isolated : int
        Of the whole graph; isolated grains are rattlers.
    analysed_nodes : int
        Size of the largest connected component, which the numbers describe.
    """

    lambda2: float
    lower: float
    upper: float
    sweep: SweepCut
    n_nodes: int
    n_components: int
    n_isolated: int
    analysed_nodes: int

    def __iter__(self) -> Iterator:
        return iter((self.lambda2, self.lower, self.upper, self.sweep))


def _fiedler(adjacency: sp.csr_matrix) -> tuple[float, np.ndarray]:
    """lambda_2 and eigenvector of the normalised Laplacian of a connected graph (sparse)."""
    n = adjacency.shape[0]
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    inv_sqrt = 1.0 / np.sqrt(degree)
    if n <= 400:
        laplacian = np.identity(n) - (adjacency.toarray() * inv_sqrt[:, None]) * inv_sqrt[None, :]
        values, vectors = np.linalg.eigh(laplacian)
        return float(max(values[1], 0.0)), vectors[:, 1]
    # Lanczos on the normalised adjacency M = I - L, shifted to (M + I)/2 so its spectrum lies in
    # [0, 1] with lambda_2(L) at the top once the known eigenvector sqrt(degree) (eigenvalue 1) is
    # projected out. Matrix-vector products only: no factorisation, whose fill-in on a 3-D contact
    # graph costs minutes at 10^5 grains. eigsh's tolerance is relative to the eigenvalue (~1), so
    # lambda_2 carries an absolute error of about 1e-9.
    normalised = sp.diags(inv_sqrt) @ adjacency @ sp.diags(inv_sqrt)
    top = np.sqrt(degree) / np.linalg.norm(np.sqrt(degree))

    def shifted(x: np.ndarray) -> np.ndarray:
        y = 0.5 * (normalised @ x + x)
        return y - top * (top @ y)

    start = np.random.default_rng(0).standard_normal(n)
    start -= top * (top @ start)
    operator = spla.LinearOperator((n, n), matvec=shifted, dtype=np.float64)
    values, vectors = spla.eigsh(operator, k=1, which="LA", tol=1e-9, v0=start, maxiter=50 * n)
    return float(max(2.0 - 2.0 * values[0], 0.0)), vectors[:, 0]


def _sweep(adjacency: sp.csr_matrix, vector: np.ndarray, degree: np.ndarray) -> tuple[float, int, float, int, int]:
    """Best prefix of the ordering by ``vector``: (conductance, k, expansion, k, cut at best-expansion k)."""
    n = adjacency.shape[0]
    order = np.argsort(vector, kind="stable")
    position = np.empty(n, dtype=np.int64)
    position[order] = np.arange(n)
    coo = sp.triu(adjacency, k=1).tocoo()
    first = np.minimum(position[coo.row], position[coo.col])
    last = np.maximum(position[coo.row], position[coo.col])
    # an edge is cut by prefix {order[:k]} exactly when first < k <= last
    change = np.zeros(n + 1, dtype=np.int64)
    np.add.at(change, first + 1, 1)
    np.add.at(change, last + 1, -1)
    cut = np.cumsum(change)[1:n]  # k = 1..n-1
    k = np.arange(1, n)
    volume = np.cumsum(degree[order])[:-1]
    total = degree.sum()
    conductance = cut / np.minimum(volume, total - volume)
    expansion = cut / np.minimum(k, n - k)
    kc = int(np.argmin(conductance))
    ke = int(np.argmin(expansion))
    return float(conductance[kc]), kc + 1, float(expansion[ke]), ke + 1, int(cut[ke])


def cheeger_bounds(graph: nx.Graph) -> CheegerBounds:
    """Cheeger bounds from the normalised-Laplacian spectrum, and the best Fiedler sweep cut.

    A disconnected graph has Cheeger constant 0 (cut off a component); rattlers
    (isolated grains) would make every contact graph disconnected, so the
    spectrum is taken on the **largest connected component**, and the component
    counts are reported beside it.  Sparse throughout (Lanczos on the deflated normalised adjacency),
    so a 129,000-grain contact graph takes tens of seconds.

    Parameters
    ----------
    graph : networkx.Graph
        Undirected graph, e.g. the contact graph (:func:`contact_graph`); self-loops are ignored,
        as in :func:`cheeger_exact` (they would add to the degrees, never to a cut). Unweighted:
        edge weights are not read (each contact counts once, as in the paper's |dA|).

    Returns
    -------
    CheegerBounds
        Unpacks as ``lambda2, lower, upper, sweep``.

    Raises
    ------
    ValueError
        When the graph is directed (or not a networkx graph) or has no edge (other than self-loops).

    References
    ----------
    Chung, F. R. K. (1997), Spectral Graph Theory, AMS, ch. 2 (Cheeger inequality, sweep).

    Examples
    --------
    The cycle C30: lambda2 = 1 - cos(2 pi / 30), and the best sweep cuts it into two paths of 15
    nodes (h = 2/15, the exact edge expansion):

    >>> bounds = cheeger_bounds(nx.cycle_graph(30))
    >>> round(bounds.lambda2, 6), round(1 - math.cos(2 * math.pi / 30), 6)
    (0.021852, 0.021852)
    >>> round(bounds.sweep.edge_expansion, 6), len(bounds.sweep.nodes)
    (0.133333, 15)
    """
    _undirected(graph, "the Cheeger constant")
    n = graph.number_of_nodes()
    components = sorted(nx.connected_components(graph), key=len, reverse=True) if n else []
    isolated = sum(1 for c in components if len(c) == 1)
    if not components or len(components[0]) < 2:
        raise ValueError(f"graph: has {n} node{'' if n == 1 else 's'} and no edge between them; a Cheeger constant "
                         "needs at least one contact. Hint: was the normal stress high enough to keep contacts?")
    core = graph.subgraph(components[0])
    adjacency, nodes = _csr(core)
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    lambda2, vector = _fiedler(adjacency)
    conductance, kc, expansion, ke, cut = _sweep(adjacency, vector / np.sqrt(degree), degree)
    order = np.argsort(vector / np.sqrt(degree), kind="stable")
    small = order[:ke] if 2 * ke <= len(nodes) else order[ke:]
    sweep = SweepCut(conductance=conductance, edge_expansion=expansion, n_cut=cut,
                     nodes=tuple(nodes[i] for i in small))
    return CheegerBounds(lambda2=lambda2, lower=lambda2 / 2, upper=math.sqrt(2 * lambda2), sweep=sweep,
                         n_nodes=n, n_components=len(components), n_isolated=isolated,
                         analysed_nodes=len(nodes))


# --------------------------------------------------------------------------- exact oracle


@dataclass(frozen=True)
class CheegerExact:
    """Exact isoperimetric numbers by enumeration, with a minimising set for each."""

    edge_expansion: float
    expansion_set: frozenset
    conductance: float
    conductance_set: frozenset


def cheeger_exact(graph: nx.Graph) -> CheegerExact:
    """Exact edge expansion and conductance by enumerating all vertex subsets.

    For graphs of at most :data:`EXACT_MAX_NODES` nodes (2^n subsets); the oracle of the tests.

    Parameters
    ----------
    graph : networkx.Graph
        Undirected graph of 2 to :data:`EXACT_MAX_NODES` nodes with at least one edge
        (self-loops are ignored; unweighted: edge weights are not read).

    Returns
    -------
    CheegerExact
        The edge expansion min |dA| / |A| (0 < |A| <= n/2) and the conductance
        min |dS| / min(vol S, vol V\\S) over the sets with vol S > 0 and vol V\\S > 0, each with a
        minimising vertex set.

    Raises
    ------
    ValueError
        A directed graph (or not a networkx graph), one of fewer than 2 or more than
        :data:`EXACT_MAX_NODES` nodes, or one without an edge (other than self-loops): every
        volume is then 0 and the conductance is undefined.

    Examples
    --------
    Two triangles joined by one edge: cutting that edge gives h = 1/3 and phi = 1/7 (each side
    has volume 2 + 2 + 3 = 7):

    >>> graph = nx.disjoint_union(nx.complete_graph(3), nx.complete_graph(3))
    >>> graph.add_edge(0, 3)
    >>> exact = cheeger_exact(graph)
    >>> round(exact.edge_expansion, 12), round(exact.conductance, 12), len(exact.expansion_set)
    (0.333333333333, 0.142857142857, 3)
    """
    _undirected(graph, "the Cheeger constant")
    n = graph.number_of_nodes()
    if n < 2:
        raise ValueError(f"graph: has {n} node(s); the Cheeger constant needs at least 2")
    if n > EXACT_MAX_NODES:
        raise ValueError(f"graph: has {n} nodes; exact enumeration is limited to {EXACT_MAX_NODES} "
                         "(2^n subsets). Hint: use cheeger_bounds for large graphs")
    nodes = list(graph.nodes)
    index = {v: i for i, v in enumerate(nodes)}
    u = np.array([index[a] for a, b in graph.edges if a != b], dtype=np.int64)
    v = np.array([index[b] for a, b in graph.edges if a != b], dtype=np.int64)
    if len(u) == 0:
        raise ValueError(f"graph: has {n} nodes and no edge between them; the conductance min |dS| / min(vol S, "
                         "vol V\\S) needs one (every volume is 0). Hint: was the normal stress high enough to keep "
                         "contacts?")
    degree = np.bincount(np.concatenate([u, v]), minlength=n).astype(np.float64)
    e, me, c, mc = _kernels.exact_cuts(n, u, v, degree)

    def members(mask: int) -> frozenset:
        return frozenset(nodes[i] for i in range(n) if mask >> i & 1)

    return CheegerExact(float(e), members(me), float(c), members(mc))


# --------------------------------------------------------------------------- figure


def plot_cheeger(samples: CheegerSamples, path, title: str = "", *, d50: float | None = None,
                 band_thickness: float | None = None) -> None:
    """Cheeger quotient vs number of grains, band blue, host red, log x (the paper's Fig. 3).

    Each sampled box is a dot; the mean quotient and mean grain count of each box size are joined
    by a line per region, and the quotient 1 is marked (the paper: below 1 in and out of the band).
    With ``band_thickness``, the band's means of boxes wider than the band are drawn hollow (those
    boxes reach into the host); with ``d50``, each band mean is labelled with its box side in d50.
    Without a row (every box empty or holding more than half the grains) the axes are linear and
    say so. Drawn on a :class:`matplotlib.figure.Figure` (no pyplot state, no backend switch).

    Parameters
    ----------
    samples : CheegerSamples
        The sampled boxes (:func:`cheeger_sampling`).
    path : str or Path
        Image file to write (the format follows its suffix, e.g. ``.png``), in an existing folder.
    title : str
        Figure title; a default title when empty.
    d50 : float, optional
        Median grain diameter [m], to label the box sides.
    band_thickness : float, optional
        The band's thickness [m], to mark the box sizes wider than the band.

    Raises
    ------
    ValueError
        ``samples`` that is not a :class:`CheegerSamples`; ``d50`` or ``band_thickness`` that is not a
        positive finite number; a ``path`` that is not a file name, whose suffix names no format
        matplotlib writes, or whose folder does not exist.
    """
    from matplotlib.figure import Figure

    check_record("samples", samples, CheegerSamples, "pass the result of cheeger_sampling")
    d50, band_thickness = (None if v is None else real_number(k, v, "a finite length > 0 [m], or None",
                                                              "leave it out to draw no such marks", lambda x: x > 0)
                           for k, v in (("d50", d50), ("band_thickness", band_thickness)))
    fig = Figure(figsize=(6.0, 4.3), dpi=150)
    figure_path(path, fig)
    ax = fig.add_subplot()
    regions = ((True, "tab:blue", "band"), (False, "tab:red", "host")) if len(samples.quotient) else ()
    for inside, colour, label in regions:
        _draw_region(ax, samples, inside, colour, label, d50, band_thickness if inside else None)
    ax.axhline(1.0, color="k", lw=0.8, ls=":", label="quotient 1 (the paper's criterion)")
    if regions:
        ax.set_xscale("log")
    else:  # a log axis without a positive value fails in matplotlib: say why the figure is empty
        ax.text(0.5, 0.5, f"no box held a valid sample\n({samples.n_empty} empty, {samples.n_too_large} with more "
                "than half of the grains)", ha="center", va="center", transform=ax.transAxes, fontsize=8)
    ax.set_xlabel("grains in sample |A|")
    ax.set_ylabel("Cheeger quotient |dA| / |A|")
    ax.set_title(title or "Sampled Cheeger quotient (edge expansion)", fontsize=9)
    if regions:
        ax.legend(fontsize=6.5)
    fig.tight_layout()
    fig.savefig(path)


def _draw_region(ax, samples: CheegerSamples, inside: bool, colour: str, label: str, d50, thickness) -> None:
    """One region's boxes (dots) and its means per box size (joined); means of boxes wider than
    ``thickness`` hollow, band means labelled with their side in d50 when ``d50`` is given."""
    sel = samples.inside == inside
    ax.scatter(samples.n_particles[sel], samples.quotient[sel], s=4, c=colour, alpha=0.25, edgecolors="none",
               label=f"{label}: one box each")
    sizes = np.unique(samples.size[sel])
    grains = np.array([samples.n_particles[sel & (samples.size == v)].mean() for v in sizes])
    means = np.array([samples.quotient[sel & (samples.size == v)].mean() for v in sizes])
    ax.plot(grains, means, "-", color=colour, lw=1.2, zorder=3)
    wide = sizes ** (1 / 3) > thickness if thickness is not None else np.zeros(len(sizes), bool)
    ax.plot(grains[~wide], means[~wide], "o", color=colour, ms=4, zorder=3, label=f"{label}: mean per box size")
    if wide.any():
        ax.plot(grains[wide], means[wide], "o", mfc="white", color=colour, ms=4, zorder=3,
                label=f"{label}: boxes wider than the band ({thickness / d50:.3g} d50)" if d50 else
                f"{label}: boxes wider than the band")
    if d50 is not None and inside:
        for n, q, v in zip(grains, means, sizes):
            ax.annotate(f"{v ** (1 / 3) / d50:.3g}", (n, q), textcoords="offset points", xytext=(-2, -10), fontsize=6,
                        color=colour, ha="right", zorder=4)
