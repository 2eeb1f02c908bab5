"""Contact graph and Cheeger constant: closed forms, the exact oracle, sweep and bounds, sampling."""

import math

import networkx as nx
import numpy as np
import pytest

from multiscale.dem.data import Contacts, Particles
from multiscale.topology import cheeger_bounds, cheeger_exact, cheeger_sampling, contact_graph, plot_cheeger


def two_cliques(m):
    g = nx.disjoint_union(nx.complete_graph(m), nx.complete_graph(m))
    g.add_edge(0, m)
    return g


CLOSED_FORMS = [
    ("cycle 12", nx.cycle_graph(12), 2 / 6),
    ("cycle 9", nx.cycle_graph(9), 2 / 4),
    ("path 10", nx.path_graph(10), 1 / 5),
    ("path 7", nx.path_graph(7), 1 / 3),
    ("complete 8", nx.complete_graph(8), 4),
    ("complete 7", nx.complete_graph(7), 4),
    ("two K5 + edge", two_cliques(5), 1 / 5),
    ("star 9", nx.star_graph(8), 1.0),
    # the edge expansion (the paper's eq. 13, what cheeger_exact's edge_expansion is): Petersen's is 1
    # (Mohar 1989, J. Combin. Theory B 47, 274), Q_n's is 1, a half-cube cut (Harper 1964's
    # edge-isoperimetric theorem); an enumeration by set size finds both only at |A| = n/2
    ("Petersen", nx.petersen_graph(), 1.0),
    ("hypercube Q4", nx.hypercube_graph(4), 1.0),
]


@pytest.mark.parametrize("name,graph,h", CLOSED_FORMS, ids=[c[0] for c in CLOSED_FORMS])
def test_exact_matches_closed_form(name, graph, h):
    assert cheeger_exact(graph).edge_expansion == pytest.approx(h, abs=1e-12)


def test_exact_conductance_of_cycle():
    # cycle C_n: cutting it into two arcs of n/2 nodes: 2 / (2 * n/2)
    assert cheeger_exact(nx.cycle_graph(12)).conductance == pytest.approx(1 / 6)


@pytest.mark.parametrize("graph,degree", [(nx.petersen_graph(), 3), (nx.hypercube_graph(4), 4)],
                         ids=["Petersen", "hypercube Q4"])
def test_exact_conductance_of_regular_graphs_is_the_expansion_over_the_degree(graph, degree):
    # on a d-regular graph vol S = d |S|, so phi = h_E / d: 1/3 for Petersen, 1/4 for Q4
    exact = cheeger_exact(graph)
    assert exact.conductance == pytest.approx(1 / degree, abs=1e-12)
    assert len(exact.expansion_set) == graph.number_of_nodes() // 2  # both attain h = 1 only at half the nodes


GRAPHS = [g for _, g, _ in CLOSED_FORMS] + [nx.grid_2d_graph(3, 5),
                                            nx.random_regular_graph(3, 16, seed=2),
                                            nx.connected_watts_strogatz_graph(18, 4, 0.3, seed=5)]


@pytest.mark.parametrize("graph", GRAPHS)
def test_sweep_never_below_exact_and_bounds_bracket(graph):
    exact = cheeger_exact(graph)
    lambda2, lower, upper, sweep = cheeger_bounds(graph)
    assert sweep.edge_expansion >= exact.edge_expansion - 1e-12
    assert sweep.conductance >= exact.conductance - 1e-12
    assert lower <= exact.conductance + 1e-12 <= upper + 2e-12
    assert lower == pytest.approx(lambda2 / 2) and upper == pytest.approx(math.sqrt(2 * lambda2))
    side = set(sweep.nodes)
    assert 0 < len(side) <= graph.number_of_nodes() / 2
    assert nx.cut_size(graph, side) == sweep.n_cut
    assert sweep.n_cut / len(side) == pytest.approx(sweep.edge_expansion)


def test_sweep_finds_the_bottleneck_of_two_cliques():
    bounds = cheeger_bounds(two_cliques(8))
    assert bounds.sweep.edge_expansion == pytest.approx(1 / 8)
    assert bounds.n_components == 1 and bounds.n_isolated == 0


def test_large_graph_uses_the_sparse_path():
    graph = nx.grid_graph(dim=[16, 10, 6])  # 960 nodes, above the dense-solver limit
    lambda2, lower, upper, sweep = cheeger_bounds(graph)
    # the Fiedler vector varies along the longest side: the sweep finds the straight cut
    # across it, 10 x 6 edges over 480 nodes
    assert sweep.edge_expansion == pytest.approx(60 / 480)
    assert 0 < lambda2 < 0.1 and lower <= sweep.conductance <= upper
    # the Lanczos value against a dense eigendecomposition of the same normalised Laplacian
    a = nx.to_numpy_array(graph)
    d = a.sum(axis=1)
    dense = np.identity(len(d)) - a / np.sqrt(np.outer(d, d))
    assert lambda2 == pytest.approx(np.linalg.eigvalsh(dense)[1], abs=1e-8)


def test_rattlers_and_components_are_reported():
    graph = nx.cycle_graph(10)
    graph.add_nodes_from([10, 11])  # rattlers
    graph.add_edge(12, 13)
    bounds = cheeger_bounds(graph)
    assert (bounds.n_nodes, bounds.n_components, bounds.n_isolated, bounds.analysed_nodes) == (14, 4, 2, 10)
    assert bounds.sweep.edge_expansion == pytest.approx(2 / 5)


def test_graph_without_edges_is_a_clear_error():
    with pytest.raises(ValueError, match="no edge"):
        cheeger_bounds(nx.empty_graph(5))
    with pytest.raises(ValueError, match="at least 2"):
        cheeger_exact(nx.empty_graph(1))
    with pytest.raises(ValueError, match="limited to 20"):
        cheeger_exact(nx.path_graph(21))


def lattice(k, spacing=1.0):
    """Grains on a periodic simple-cubic lattice, touching their 6 neighbours (compressed contacts)."""
    idx = np.array(np.meshgrid(*[np.arange(k)] * 3, indexing="ij")).reshape(3, -1).T
    x = (idx + 0.5) * spacing
    particles = Particles.from_spheres(x, np.full(len(x), 0.5 * spacing), [0, 0, 0], [k * spacing] * 3,
                                       (True, True, True))
    number = {tuple(v): n for n, v in enumerate(idx)}
    i, j, branch = [], [], []
    for n, v in enumerate(idx):
        for axis in range(3):
            w = v.copy()
            w[axis] = (w[axis] + 1) % k
            i.append(n)
            j.append(number[tuple(w)])
            b = np.zeros(3)
            b[axis] = spacing
            branch.append(b)
    branch = np.array(branch)
    force = -branch * 10.0  # pushes i away from j: compressive
    contacts = Contacts(i=i, j=j, force=force, branch=branch, periodic=np.zeros(len(i), bool))
    return particles, contacts


def test_contact_graph_keeps_compressive_contacts_and_rattlers():
    particles, contacts = lattice(4)
    graph = contact_graph(contacts, particles.n)
    assert graph.number_of_nodes() == 64 and graph.number_of_edges() == 192
    assert all(d == 6 for _, d in graph.degree)
    tensile = Contacts(i=contacts.i, j=contacts.j, force=-contacts.force, branch=contacts.branch,
                       periodic=contacts.periodic)
    assert contact_graph(tensile, particles.n).number_of_edges() == 0
    with pytest.raises(ValueError, match="indices must lie"):
        contact_graph(contacts, 10)


def test_sampled_cut_counts_match_networkx():
    particles, contacts = lattice(8)
    graph = contact_graph(contacts, particles.n)
    inside = particles.x[particles.x[:, 2] < 4]
    outside = particles.x[particles.x[:, 2] >= 4]
    table = cheeger_sampling(graph, particles, inside, outside, sizes=[1.0, 8.0, 27.0], samples=20, seed=1)
    assert len(table.quotient) + table.n_empty + table.n_too_large == 2 * 3 * 20
    assert table.n_empty == 0  # every box is centred on a grain
    # boxes centred on a grain with edge 2 (volume 8) hold a 2x2x2 block: 8 grains, 24 cut contacts
    sel = table.size == 8.0
    assert np.all(table.n_particles[sel] == 8) and np.all(table.n_cut[sel] == 24)
    assert np.allclose(table.quotient[sel], 3.0)
    # edge 3 around a grain centre: 3x3x3 block, 6 * 9 cut contacts over 27 grains
    sel = table.size == 27.0
    assert np.all(table.n_cut[sel] == 54) and np.allclose(table.quotient[sel], 2.0)
    assert table.mean_quotient(True) == pytest.approx(table.mean_quotient(False))
    assert len(table.rows()) == len(table.quotient)


def test_sampling_in_random_graph_is_reproducible(tmp_path):
    rng = np.random.default_rng(4)
    n = 300
    x = rng.uniform(0, 10, (n, 3))
    particles = Particles.from_spheres(x, np.full(n, 0.5), [0, 0, 0], [10, 10, 10], (True, True, False))
    graph = nx.gnm_random_graph(n, 900, seed=3)
    table = cheeger_sampling(graph, particles, x[:50], x[50:], sizes=[8.0, 64.0], samples=15, seed=2)
    assert np.all(table.n_particles > 0) and np.all(table.n_cut <= 2 * 900)
    assert np.all(table.quotient[table.size == 64.0].mean() < table.quotient[table.size == 8.0].mean())
    # reproducible with the seed
    again = cheeger_sampling(graph, particles, x[:50], x[50:], sizes=[8.0, 64.0], samples=15, seed=2)
    assert np.array_equal(table.quotient, again.quotient)
    plot_cheeger(table, tmp_path / "cheeger.png")
    assert (tmp_path / "cheeger.png").stat().st_size > 1000
    # boxes wider than a band of 3 (the 64 box's side 4) drawn hollow, sides labelled in d50
    plot_cheeger(table, tmp_path / "marked.png", d50=1.0, band_thickness=3.0)
    assert (tmp_path / "marked.png").stat().st_size > 1000
    for key, value in (("d50", 0.0), ("band_thickness", float("nan")), ("d50", "1")):
        with pytest.raises(ValueError, match=rf"{key} = .*: allowed: a finite length > 0 \[m\], or None"):
            plot_cheeger(table, tmp_path / "bad.png", **{key: value})
    assert not (tmp_path / "bad.png").exists()


def test_sampling_box_across_periodic_face():
    particles, contacts = lattice(6)
    graph = contact_graph(contacts, particles.n)
    corner = np.array([[0.5, 0.5, 0.5]])  # a grain in the corner: a 3^3 box around it wraps
    table = cheeger_sampling(graph, particles, corner, corner, sizes=[27.0], samples=3, seed=0)
    assert np.all(table.n_particles == 27) and np.all(table.n_cut == 54)


def test_sampling_handles_empty_and_bad_input():
    particles, contacts = lattice(4)
    graph = contact_graph(contacts, particles.n)
    far = np.array([[0.0, 0.0, 0.0]])  # between grains: a tiny box holds none
    table = cheeger_sampling(graph, particles, far, far, sizes=[0.01], samples=5, seed=0)
    assert table.n_empty == 10 and len(table.quotient) == 0
    assert table.mean_quotient(True) is None
    with pytest.raises(ValueError, match="box volumes"):
        cheeger_sampling(graph, particles, far, far, sizes=[-1.0])
    with pytest.raises(ValueError, match="edge >= the specimen"):
        cheeger_sampling(graph, particles, far, far, sizes=[100.0])
    with pytest.raises(ValueError, match="no candidate"):
        cheeger_sampling(graph, particles, np.zeros((0, 3)), far, sizes=[1.0])
    with pytest.raises(ValueError, match="nodes must be"):
        cheeger_sampling(nx.path_graph(3), particles, far, far, sizes=[1.0])


def test_edgeless_and_directed_graphs_are_refused():
    with pytest.raises(ValueError, match="has 3 nodes and no edge between them; the conductance"):
        cheeger_exact(nx.empty_graph(3))  # old: conductance inf with an empty set
    for func in (cheeger_exact, cheeger_bounds):
        with pytest.raises(ValueError, match="graph: a directed DiGraph; .* Hint: pass graph.to_undirected"):
            func(nx.DiGraph([(0, 1), (1, 2), (2, 0)]))
        # old: "too many values to unpack" from cheeger_exact
        with pytest.raises(ValueError, match=r"graph: a MultiGraph \(parallel edges\); .* Hint: pass networkx.Graph"):
            func(nx.MultiGraph([(0, 1), (0, 1), (1, 2)]))
    exact = cheeger_exact(nx.path_graph(2))
    assert np.isfinite(exact.conductance) and exact.conductance == 1.0


def test_contact_graph_needs_an_int_count():
    particles, contacts = lattice(2)
    with pytest.raises(ValueError, match=r"n_particles = 200.0: must be an int >= 1"):
        contact_graph(contacts, 200.0)
    assert contact_graph(contacts, np.int64(8)).number_of_nodes() == 8


@pytest.mark.parametrize("centers, kwargs, fragment", [
    (np.zeros((6, 2)), {}, r"centers_in: shape \(6, 2\)"),  # old: reshaped to (4, 3)
    (np.full((2, 3), np.nan), {}, "2 of 2 centres are NaN or infinite"),  # old: an empty table
    (None, dict(samples=1.5), "samples = 1.5: must be an int >= 1"),
    (None, dict(seed=-1), "seed = -1: must be an int >= 0"),
])
def test_sampling_refuses_bad_centres_and_counts(centers, kwargs, fragment):
    particles, contacts = lattice(4)
    graph = contact_graph(contacts, particles.n)
    centers = particles.x if centers is None else centers
    with pytest.raises(ValueError, match=fragment):
        cheeger_sampling(graph, particles, centers, particles.x, sizes=[1.0], **kwargs)


def test_sampling_refuses_centres_outside_a_non_periodic_axis():
    x = np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5]])
    particles = Particles.from_spheres(x, [0.5, 0.5], [0, 0, 0], [4, 4, 4], (True, True, False))
    graph = nx.Graph([(0, 1)])
    with pytest.raises(ValueError, match=r"outside the specimen box along a non-periodic axis \(row 0: z = 9.0"):
        cheeger_sampling(graph, particles, [[0.5, 0.5, 9.0]], x, sizes=[1.0])
    # a periodic axis wraps: 4 m along x is the same place
    table = cheeger_sampling(graph, particles, x + [4.0, 0, 0], x, sizes=[1.0], samples=2)
    assert len(table.quotient) == 4


def test_cheeger_by_size_gives_each_size_its_mean_and_standard_error():
    from multiscale.topology.cheeger import CheegerSamples
    from multiscale.topology.stage import cheeger_by_size

    d50 = 0.01
    size = np.array([d50**3] * 5 + [(2 * d50) ** 3] * 3)
    inside = np.array([True, True, True, False, False, True, False, False])
    quotient = np.array([1.0, 2.0, 3.0, 4.0, 6.0, 0.5, 0.9, 1.1])
    samples = CheegerSamples(size=size, inside=inside, n_particles=np.arange(8) + 1, n_cut=np.ones(8, int),
                             quotient=quotient, n_empty=0, n_too_large=0)
    small, large = cheeger_by_size(samples, d50)
    assert small["edge_d50"] == 1.0 and large["edge_d50"] == 2.0
    # band 1, 2, 3: mean 2, sd 1, standard error 1/sqrt(3); host 4, 6: mean 5, sd sqrt(2), error 1
    assert small["band_mean"] == 2.0 and small["band_se"] == pytest.approx(1 / np.sqrt(3), rel=1e-12)
    assert small["host_mean"] == 5.0 and small["host_se"] == pytest.approx(1.0, rel=1e-12)
    assert small["band_below_host"] is True
    # one band box at the larger size: its mean, no error
    assert large["band_mean"] == 0.5 and large["band_se"] is None and large["host_samples"] == 2
    assert large["band_below_host"] is True


def test_the_tiles_jackknife_is_the_plain_error_for_one_box_a_tile_and_ignores_copies_of_a_box():
    """The delete-one-group jackknife of a mean with one value per group is exactly s / sqrt(n); boxes
    that repeat a box in its own tile (overlapping boxes, the extreme case) add nothing to it, while
    the sampling's error falls as 1 / sqrt(copies)."""
    from multiscale.topology.cheeger import CheegerSamples
    from multiscale.topology.stage import cheeger_by_size

    d50, rng = 1e-3, np.random.default_rng(3)
    # a 6 x 4 d50 periodic cross-section in tiles of 1 d50: 24 tiles, one band and one host box each
    grains = Particles.from_spheres([[0.0, 0.0, 0.0]], [d50 / 2], [0, 0, 0], [6 * d50, 4 * d50, 10 * d50],
                                    periodic=(True, True, False))
    xy = (np.stack(np.meshgrid(np.arange(6), np.arange(4), indexing="ij"), -1).reshape(-1, 2) + 0.5) * d50
    band, host = rng.normal(1.0, 0.1, 24), rng.normal(1.2, 0.1, 24)

    def rows(copies: int) -> dict:
        center = np.vstack([np.column_stack([xy, np.full(24, z)]) for z in (2 * d50, 7 * d50)])
        q = np.concatenate([band, host])
        inside = np.repeat([True, False], 24)
        center, q, inside = (np.repeat(a, copies, axis=0) for a in (center, q, inside))
        samples = CheegerSamples(size=np.full(len(q), d50**3), inside=inside, n_particles=np.ones(len(q), int),
                                 n_cut=np.ones(len(q), int), quotient=q, n_empty=0, n_too_large=0, center=center)
        return cheeger_by_size(samples, d50, grains, d50)[0]

    one, four = rows(1), rows(4)
    assert one["tiles"] == four["tiles"] == 24 and one["band_tiles"] == one["host_tiles"] == 24
    assert one["band_se_tiles"] == pytest.approx(band.std(ddof=1) / np.sqrt(24), rel=1e-12)
    assert one["band_se_tiles"] == pytest.approx(one["band_se"], rel=1e-12)
    # the same tile left out of both: the error of the tile-by-tile difference's mean
    assert one["band_minus_host_se_tiles"] == pytest.approx((band - host).std(ddof=1) / np.sqrt(24), rel=1e-12)
    for key in ("band_se_tiles", "host_se_tiles", "band_minus_host_se_tiles"):
        assert four[key] == pytest.approx(one[key], rel=1e-12)
    assert four["band_se"] == pytest.approx(one["band_se"] * np.sqrt(23 / 95), rel=1e-12)
    # without centres (a run made before them) or without a tile side, no tiles' errors
    bare = CheegerSamples(size=np.full(2, d50**3), inside=np.array([True, False]), n_particles=np.ones(2, int),
                          n_cut=np.ones(2, int), quotient=np.ones(2), n_empty=0, n_too_large=0)
    assert "tiles" not in cheeger_by_size(bare, d50, grains, d50)[0]


def test_the_sampling_records_each_box_centre_at_a_candidate():
    x = np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5], [2.5, 0.5, 0.5], [3.5, 0.5, 0.5]])
    grains = Particles.from_spheres(x, np.full(4, 0.5), [0, 0, 0], [4, 1, 1], periodic=(True, True, False))
    contacts = Contacts(i=[0, 1, 2], j=[1, 2, 3], force=[[-1.0, 0, 0]] * 3, branch=[[1.0, 0, 0]] * 3,
                        periodic=[False] * 3)
    table = cheeger_sampling(contact_graph(contacts, 4), grains, x[:2], x[2:], [0.9], samples=5)
    assert table.center.shape == (10, 3)
    for c, inside in zip(table.center, table.inside):
        assert any(np.allclose(c, y) for y in (x[:2] if inside else x[2:]))
    assert table.rows()[0]["center"] == table.center[0].tolist()
