"""Love-Weber stress: exact tensors of synthetic contact networks."""

import numpy as np
import pytest

from multiscale.dem.data import Contacts
from multiscale.dem.data import Particles
from multiscale import homogenize
from multiscale.homogenize import love_weber, mean_pressure, slab_stress, specimen_stress


def lattice_contacts(k, a, normal_force, shear_force=0.0):
    """Periodic simple-cubic lattice (k^3 grains, spacing a): every contact compressed by
    ``normal_force``; x-contacts also carry ``shear_force`` along z, z-contacts along x
    (a balanced, symmetric shear)."""
    n = k**3
    i, j, force, branch = [], [], [], []
    idx = np.arange(n).reshape(k, k, k)
    for axis in range(3):
        nb = np.roll(idx, -1, axis=axis)
        l = np.zeros(3)
        l[axis] = a
        f = -normal_force * l / a
        if axis == 0:
            f = f + np.array([0, 0, shear_force])
        if axis == 2:
            f = f + np.array([shear_force, 0, 0])
        i += idx.ravel().tolist()
        j += nb.ravel().tolist()
        force += [f] * n
        branch += [l] * n
    m = len(i)
    return Contacts(i=i, j=j, force=np.array(force), branch=np.array(branch), periodic=np.zeros(m, bool))


def test_compressed_lattice_gives_exact_isotropic_stress():
    k, a, f = 5, 0.01, 20.0
    stress = love_weber(lattice_contacts(k, a, f), (k * a) ** 3)
    assert np.allclose(stress, -f / a**2 * np.eye(3), rtol=1e-12)
    assert mean_pressure(stress) == pytest.approx(f / a**2)


def test_shear_forces_give_the_shear_stress():
    k, a, f, t = 4, 0.01, 20.0, 3.0
    stress = love_weber(lattice_contacts(k, a, f, t), (k * a) ** 3)
    expected = -f / a**2 * np.eye(3)
    expected[0, 2] = expected[2, 0] = t / a**2
    assert np.allclose(stress, expected, rtol=1e-12)
    assert np.linalg.norm(stress - stress.T) <= 1e-12 * np.linalg.norm(stress)


def test_the_force_takes_the_first_index_and_the_branch_the_second():
    # sigma_ij = (1/V) sum f_i l_j, f the force on grain i and l the branch from i to j (love_weber's
    # docstring; the DEM stage compares sigma[0, 2] = sum f_x l_z / V with the platens' shear stress).
    # Every contact set above is symmetric, so they cannot tell f_i l_j from l_i f_j: one contact along
    # x pushed along z does. Binary fractions, so the tensor is exact
    a, t, volume = 0.5, 3.0, 4.0
    contacts = Contacts(i=[0], j=[1], force=[[0.0, 0.0, t]], branch=[[a, 0.0, 0.0]], periodic=[False])
    stress = love_weber(contacts, volume)
    expected = np.zeros((3, 3))
    expected[2, 0] = t * a / volume  # tension positive: +z force times +x branch, 0.375
    assert np.array_equal(stress, expected) and stress[2, 0] == 0.375 and stress[0, 2] == 0


def test_mask_selects_contacts_and_volume_is_checked():
    k, a = 3, 1.0
    contacts = lattice_contacts(k, a, 1.0)
    mask = np.zeros(contacts.m, bool)
    mask[: k**3] = True  # the x-contacts only
    stress = love_weber(contacts, 27.0, mask=mask)
    assert stress[0, 0] == pytest.approx(-1.0) and stress[1, 1] == 0 and stress[2, 2] == 0
    with pytest.raises(ValueError, match=r"volume = 0.0: allowed: a finite volume in \[1e-30, 1e\+30\] m\^3"):
        love_weber(contacts, 0.0)
    with pytest.raises(ValueError, match="one flag per contact"):
        love_weber(contacts, 1.0, mask=[True])


def lattice_particles(k, a):
    x = (np.indices((k, k, k)).reshape(3, -1).T + 0.5) * a
    return Particles.from_spheres(x, np.full(k**3, a / 2), [0, 0, 0], [k * a] * 3, (True, True, False))


def test_slabs_partition_the_stress_sum():
    """sigma_slab V_slab summed over slabs that tile the specimen is sum f l: every contact counted once."""
    k, a = 4, 0.01
    contacts = lattice_contacts(k, a, 20.0, shear_force=3.0)
    particles = lattice_particles(k, a)
    total = love_weber(contacts, 1.0)
    area = (k * a) ** 2
    edges = [-a, 0.013, 0.021, 0.03, k * a + a]  # the last slab also takes contacts past the top face
    parts = sum(slab_stress(particles, contacts, lo, hi) * area * (hi - lo) for lo, hi in zip(edges, edges[1:]))
    np.testing.assert_allclose(parts, total, rtol=1e-12, atol=1e-12 * np.abs(total).max())


def test_specimen_stress_between_platens_of_a_uniform_lattice():
    """Interior grains of a uniform lattice: the stress is the lattice's, -f/a^2 on the diagonal,
    times the ratio of the layers counted to the volume between the extreme centres."""
    k, a, f = 6, 0.01, 20.0
    contacts = lattice_contacts(k, a, f)
    particles = lattice_particles(k, a)
    sigma = specimen_stress(particles, contacts, platen_layer=0.6 * a)
    # x and y contacts: the 4 interior layers; z contacts touching an interior grain: 5 (of the 6,
    # the periodic wrap-around one joins the two platen layers); volume k a x k a x (k - 1) a
    np.testing.assert_allclose(np.diag(sigma), -f / a**2 * np.array([4, 4, 5]) / (k - 1), rtol=1e-12)
    # the DEM's way (the glued grains and the logged platen distance) is the same rule
    z = particles.x[:, 2]
    glued = (z < z.min() + 0.6 * a) | (z > z.max() - 0.6 * a)
    np.testing.assert_array_equal(specimen_stress(particles, contacts, platens=glued, height=(k - 1) * a), sigma)
    # platens twice as far apart: the same contacts over twice the volume
    np.testing.assert_allclose(specimen_stress(particles, contacts, platens=glued, height=2 * (k - 1) * a),
                               sigma / 2, rtol=1e-14)
    with pytest.raises(ValueError, match="platen_layer"):
        specimen_stress(particles, contacts)
    with pytest.raises(ValueError, match="one flag per grain"):
        specimen_stress(particles, contacts, platens=glued[:-1])
    with pytest.raises(ValueError, match="hi must exceed lo"):
        slab_stress(particles, contacts, 0.02, 0.01)


# --------------------------------------------------------------------------- bad input: one line, never NaN/inf


def _one_line(excinfo, *words):
    msg = str(excinfo.value)
    assert "\n" not in msg, msg
    for w in words:
        assert w in msg, (w, msg)


def test_mask_must_be_boolean_never_an_index_array():
    contacts = lattice_contacts(3, 1.0, 1.0)
    for mask in (np.arange(contacts.m), np.full(contacts.m, 0.5), np.full(contacts.m, np.nan)):
        with pytest.raises(ValueError) as e:
            love_weber(contacts, 27.0, mask=mask)
        _one_line(e, "mask", "expected bool", "np.isin")
    assert np.array_equal(love_weber(contacts, 27.0, mask=np.ones(contacts.m, bool)), love_weber(contacts, 27.0))


@pytest.mark.parametrize("volume", [1e-320, "1", np.nan, np.inf, -1.0, True, 1e31])
def test_volume_must_be_a_sane_finite_number(volume):
    with pytest.raises(ValueError) as e:
        love_weber(lattice_contacts(2, 1.0, 1.0), volume)
    _one_line(e, "volume = ", "allowed", "Hint")


def test_overflowing_stress_is_refused_not_inf():
    c = Contacts(i=[0], j=[1], force=[[0, 0, -1e300]], branch=[[0, 0, 1e10]], periodic=[False])
    with pytest.raises(ValueError) as e:
        love_weber(c, 1e-3)
    _one_line(e, "overflows")


@pytest.mark.parametrize("stress", [np.eye(2), np.full((3, 3), np.nan), [[1, 2, 3]] * 2, np.full((3, 3), "a")])
def test_mean_pressure_needs_a_finite_3x3(stress):
    with pytest.raises(ValueError) as e:
        mean_pressure(stress)
    _one_line(e, "stress", "allowed")


@pytest.mark.parametrize("axis", [-1, 3, 1.0, True])
def test_slab_axis_must_be_0_1_or_2(axis):
    particles, contacts = lattice_particles(4, 0.01), lattice_contacts(4, 0.01, 20.0)
    with pytest.raises(ValueError) as e:
        slab_stress(particles, contacts, 0.01, 0.03, axis=axis)
    _one_line(e, "axis = ", "0, 1 or 2")
    with pytest.raises(ValueError) as e:
        specimen_stress(particles, contacts, 0.006, axis=axis)
    _one_line(e, "axis = ")


@pytest.mark.parametrize("lo,hi", [(np.nan, 0.02), (0.0, np.inf), ("0", 0.02)])
def test_slab_bounds_must_be_finite(lo, hi):
    with pytest.raises(ValueError) as e:
        slab_stress(lattice_particles(4, 0.01), lattice_contacts(4, 0.01, 20.0), lo, hi)
    _one_line(e, "allowed: a finite position")


@pytest.mark.parametrize("layer", [np.nan, 1.0, -1e-3, 0.025, "0.006"])
def test_platen_layer_must_leave_mobile_grains(layer):
    with pytest.raises(ValueError) as e:
        specimen_stress(lattice_particles(6, 0.01), lattice_contacts(6, 0.01, 20.0), platen_layer=layer)
    _one_line(e, "platen_layer = ", "allowed", "d50")


def test_platen_flags_are_booleans_with_a_mobile_grain():
    particles, contacts = lattice_particles(4, 0.01), lattice_contacts(4, 0.01, 20.0)
    with pytest.raises(ValueError) as e:
        specimen_stress(particles, contacts, platens=np.arange(particles.n))
    _one_line(e, "platens", "expected bool")
    with pytest.raises(ValueError) as e:
        specimen_stress(particles, contacts, platens=np.ones(particles.n, bool))
    _one_line(e, "platens", "none lies between the platens")
    with pytest.raises(ValueError) as e:
        specimen_stress(particles, contacts, platens=np.zeros(particles.n, bool), height=np.nan)
    _one_line(e, "height = nan")


def test_contacts_must_index_the_particles():
    particles, contacts = lattice_particles(3, 0.01), lattice_contacts(4, 0.01, 20.0)  # 64-grain contacts, 27 grains
    with pytest.raises(ValueError) as e:
        slab_stress(particles, contacts, 0.0, 0.02)
    _one_line(e, "contacts: grain index 63", "27 grains", "same snapshot")
    with pytest.raises(ValueError) as e:
        specimen_stress(particles, contacts, 0.006)
    _one_line(e, "contacts: grain index 63")


def test_no_grains_is_one_line():
    empty = Particles.from_spheres(np.zeros((0, 3)), np.zeros(0), [0, 0, 0], [1, 1, 1])
    none = Contacts(i=[], j=[], force=np.zeros((0, 3)), branch=np.zeros((0, 3)), periodic=[])
    with pytest.raises(ValueError) as e:
        specimen_stress(empty, none, 1e-3)
    _one_line(e, "particles: no grains")


def test_slab_stress_along_a_periodic_axis_counts_the_contacts_across_the_face():
    """A fully periodic simple cubic column of contacts along z: the slab over the whole period has the
    whole box's stress (a third of the contacts cross the periodic face, and their contact points lie
    on it: they were dropped, sigma_zz -2/3 instead of -1 Pa)."""
    g = np.array([[i, j, k] for i in range(3) for j in range(3) for k in range(3)], float) + 0.5
    particles = Particles.from_spheres(g, [0.5] * 27, [0, 0, 0], [3, 3, 3], (True, True, True))
    index = {tuple(x): n for n, x in enumerate(g)}
    above = [index[(x[0], x[1], (x[2] + 1) % 3)] for x in g]
    contacts = Contacts(i=list(range(27)), j=above, force=[[0, 0, -1.0]] * 27, branch=[[0, 0, 1.0]] * 27,
                        periodic=[bool(x[2] > 2) for x in g])
    whole = love_weber(contacts, 27.0)
    assert whole[2, 2] == pytest.approx(-1.0)
    np.testing.assert_allclose(slab_stress(particles, contacts, 0.0, 3.0, axis=2), whole, atol=1e-15)
    thirds = [slab_stress(particles, contacts, z, z + 1.0, axis=2)[2, 2] for z in (0.0, 1.0, 2.0)]
    assert thirds == pytest.approx([-1.0, -1.0, -1.0])


def test_slab_stress_refuses_a_slab_past_a_periodic_box():
    """Along a periodic axis the contact points are folded into the box, so a slab reaching past it
    would count fewer contacts over its whole volume: refused, not a silently low stress."""
    g = np.array([[0.5, 0.5, 0.5], [1.5, 0.5, 0.5]])
    particles = Particles.from_spheres(g, [0.5, 0.5], [0, 0, 0], [2, 1, 1], (True, True, True))
    contacts = Contacts(i=[0], j=[1], force=[[-1.0, 0, 0]], branch=[[1.0, 0, 0]], periodic=[False])
    with pytest.raises(ValueError, match=r"reaches past the periodic box \[0.0, 2.0\] along axis 0"):
        slab_stress(particles, contacts, -0.5, 1.5, axis=0)
    assert slab_stress(particles, contacts, 0.0, 2.0, axis=0)[0, 0] == pytest.approx(-0.5)


def test_a_specimen_without_height_is_named_before_the_platen_layer():
    """Grains all at one height gave "platen_layer = 0.0: allowed: a distance [m] in [0, 0)"."""
    grains = Particles.from_spheres([[0.2, 0.5, 0.5], [0.5, 0.5, 0.5]], [0.15, 0.15], [0, 0, 0], [1, 1, 1])
    touching = Contacts(i=np.array([0]), j=np.array([1]), force=np.array([[-1.0, 0, 0]]),
                        branch=np.array([[0.3, 0, 0]]), periodic=np.array([False]))
    with pytest.raises(ValueError, match=r"height = None: the grain centres all lie at 0.5 m along axis 2"):
        specimen_stress(grains, touching, platen_layer=0.0)


def test_a_force_across_a_zero_branch_is_refused():
    """Coincident centres carrying a force added nothing to the stress, silently."""
    zero = Contacts(i=np.array([0, 0]), j=np.array([1, 2]), force=np.array([[0.0, 0, 0], [0, 0, -2.0]]),
                    branch=np.array([[0.3, 0, 0], [0.0, 0, 0]]), periodic=np.array([False, False]))
    with pytest.raises(ValueError, match=r"contacts: 1 contact\(s\) carry a force across a zero branch vector "
                                         r"\(the first, 1 of those taken, \[0.0, 0.0, -2.0\] N\)"):
        love_weber(zero, 1.0)
    assert not love_weber(zero, 1.0, mask=np.array([True, False])).any()  # the zero-force contact is fine


# --------------------------------------------------------------------------- contact fabric


def _normals_contacts(normals, force_sign=-1.0):
    """Contacts between grains 0 and 1 along the unit ``normals`` (M, 3), each compressed by 1 N
    (``force_sign`` +1: pulled)."""
    normals = np.asarray(normals, dtype=float)
    m = len(normals)
    return Contacts(i=np.zeros(m, int), j=np.ones(m, int), force=force_sign * normals, branch=1e-3 * normals,
                    periodic=np.zeros(m, bool))


def _mixture(rng, m, p, axis):
    """M unit normals: a fraction p exactly along ``axis``, the rest isotropic. Its fabric is exactly
    p axis axis^T + (1 - p) I / 3, so phi_1 - phi_3 = p and the major axis is ``axis``."""
    n = rng.normal(size=(m, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    along = rng.random(m) < p
    n[along] = axis * np.where(rng.random(along.sum()) < 0.5, -1.0, 1.0)[:, None]  # either sense: one line
    return n


def test_fabric_of_a_known_mixture_and_its_major_axis():
    from multiscale.homogenize import contact_fabric

    rng = np.random.default_rng(3)
    axis = np.array([-1.0, 0.0, 1.0]) / np.sqrt(2.0)  # 135 degrees from +x towards +z
    f = contact_fabric(_normals_contacts(_mixture(rng, 20000, 0.3, axis)))
    # the fraction along the axis is binomial (sd 0.0032 at M = 20,000) and an isotropic tensor's
    # elements scatter by about 0.002: 0.015 is about 5 sd
    p = 0.3
    np.testing.assert_allclose(f.tensor, p * np.outer(axis, axis) + (1 - p) * np.eye(3) / 3, atol=0.015)
    assert f.deviator == pytest.approx(p, abs=0.015) and np.trace(f.tensor) == pytest.approx(1.0, abs=1e-12)
    assert f.angle_xz == pytest.approx(135.0, abs=2.0) and f.major_axis[2] >= 0
    assert f.contacts == 20000 and f.groups == 20000


def test_the_jackknife_error_is_the_scatter_of_independent_draws():
    from multiscale.homogenize import contact_fabric

    rng = np.random.default_rng(7)
    axis = np.array([0.0, 0.0, 1.0])
    draws = [contact_fabric(_normals_contacts(_mixture(rng, 1000, 0.2, axis))) for _ in range(80)]
    scatter = np.std([f.deviator for f in draws], ddof=1)
    # with 80 draws the sample sd is within about 8 % of the true one (1 sd): 0.75-1.3 is 3 sd
    assert 0.75 < np.mean([f.deviator_se for f in draws]) / scatter < 1.3
    # each normal five times (a group of correlated contacts): resampled one by one the error is sqrt(5)
    # times too small; left out a group at a time it is right again
    normals = np.repeat(_mixture(rng, 2000, 0.2, axis), 5, axis=0)
    single = contact_fabric(_normals_contacts(normals))
    grouped = contact_fabric(_normals_contacts(normals), groups=np.repeat(np.arange(2000), 5))
    assert grouped.deviator == single.deviator and grouped.groups == 2000
    assert grouped.deviator_se / single.deviator_se == pytest.approx(np.sqrt(5), rel=0.05)


def test_the_isotropic_sampling_level():
    rng = np.random.default_rng(11)
    m, draws = 2000, 2000
    deviators = []
    for _ in range(draws):
        n = rng.normal(size=(m, 3))
        n /= np.linalg.norm(n, axis=1)[:, None]
        eig = np.linalg.eigvalsh(n.T @ n / m)
        deviators.append(eig[-1] - eig[0])
    exceed = int(np.sum(np.asarray(deviators) > homogenize.isotropic_level(m)))
    # 0.7 % of draws exceed 2/sqrt(M) (measured with 20,000 draws): 14 expected here, 3 sd of that count is 11
    assert exceed <= 26, exceed
    assert np.mean(deviators) * np.sqrt(m) == pytest.approx(1.07, abs=0.03)  # the mean, 1.07/sqrt(M)


def test_the_paired_jackknife_of_band_minus_host_keeps_their_covariance():
    rng = np.random.default_rng(5)
    axis = np.array([0.0, 0.0, 1.0])
    groups, per = 100, 50
    paired, separate, differences = [], [], []
    for _ in range(40):
        # each group's share of normals along z varies, the same in both sets: their deviators move together
        share = np.clip(0.2 + 0.08 * rng.normal(size=groups), 0.0, 0.9)
        first = np.vstack([_mixture(rng, per, p + 0.05, axis) for p in share])
        second = np.vstack([_mixture(rng, per, p, axis) for p in share])
        contacts = _normals_contacts(np.vstack([first, second]))
        label = np.tile(np.repeat(np.arange(groups), per), 2)
        in_first = np.arange(contacts.m) < len(first)
        difference, se = homogenize.fabric_contrast(contacts, in_first, ~in_first, label)
        a, b = (homogenize.contact_fabric(contacts, mask, label) for mask in (in_first, ~in_first))
        assert difference == pytest.approx(a.deviator - b.deviator, abs=1e-15)
        differences.append(difference)
        paired.append(se)
        separate.append(np.hypot(a.deviator_se, b.deviator_se))
    scatter = np.std(differences, ddof=1)
    # 40 draws give the scatter within about 11 % (1 sd): 0.7-1.4 is about 3 sd
    assert 0.7 < np.mean(paired) / scatter < 1.4
    # the two errors combined as independent are too wide by the groups' shared part (0.73 of them measured)
    assert np.mean(paired) < 0.85 * np.mean(separate)


def test_fabric_counts_load_bearing_contacts_only_and_refuses_bad_input():
    from multiscale.homogenize import contact_fabric

    axes = np.eye(3)
    pressed = _normals_contacts(np.vstack([axes, [[0.0, 0.0, 1.0]]]))
    pulled = _normals_contacts([[1.0, 0.0, 0.0]] * 5, force_sign=1.0)  # tension: not load-bearing
    both = Contacts(i=np.r_[pressed.i, pulled.i], j=np.r_[pressed.j, pulled.j],
                    force=np.vstack([pressed.force, pulled.force]), branch=np.vstack([pressed.branch, pulled.branch]),
                    periodic=np.zeros(9, bool))
    f = contact_fabric(both)
    assert f.contacts == 4 and np.diag(f.tensor).tolist() == [0.25, 0.25, 0.5]
    assert contact_fabric(both, mask=np.arange(9) < 3).deviator == pytest.approx(0.0, abs=1e-15)
    with pytest.raises(ValueError, match=r"contacts: 1 load-bearing contact\(s\) taken; allowed: at least 2"):
        contact_fabric(both, mask=np.arange(9) == 0)
    with pytest.raises(ValueError, match=r"groups: shape \(3,\), dtype int64; allowed: one integer label per "
                                         r"contact, shape \(9,\)"):
        contact_fabric(both, groups=np.arange(3))
    with pytest.raises(ValueError, match=r"groups: shape \(9,\), dtype float64"):
        contact_fabric(both, groups=np.zeros(9))
    with pytest.raises(ValueError, match="mask: dtype int64, expected bool"):
        contact_fabric(both, mask=np.arange(9))
    one = contact_fabric(both, groups=np.zeros(9, int))
    assert one.groups == 1 and np.isnan(one.deviator_se)


def test_region_slabs_tile_the_specimen_and_tiles_split_the_cross_section():
    from multiscale.homogenize import region_slabs, slab_contacts, tile_groups

    k, a = 6, 0.01
    contacts = lattice_contacts(k, a, 1.0)
    particles = Particles.from_spheres(np.stack(np.meshgrid(*[np.arange(k) * a] * 3, indexing="ij"), -1).reshape(-1, 3),
                                       np.full(k**3, a / 2), [0, 0, 0], [k * a] * 3, periodic=(True, True, True))
    slabs = region_slabs(particles, center=0.021, thickness=0.02, layer=0.005)
    for region, expected in (("specimen", [(0.005, 0.045)]), ("band", [(0.011, 0.031)]),
                             ("host", [(0.005, 0.011), (0.031, 0.045)])):
        np.testing.assert_allclose(slabs[region], expected, rtol=0, atol=1e-15)
    counts = {r: sum(slab_contacts(particles, contacts, lo, hi).sum() for lo, hi in s) for r, s in slabs.items()}
    assert counts["band"] + counts["host"] == counts["specimen"] > 0
    # the band reaching into a platen's layer is clipped to the specimen; no host below it
    np.testing.assert_allclose(region_slabs(particles, center=0.0, thickness=0.02, layer=0.005)["host"],
                               [(0.01, 0.045)], rtol=0, atol=1e-15)
    labels = tile_groups(particles, contacts, tile=2 * a)
    assert len(np.unique(labels)) == 9  # 3 x 3 tiles of the 6 x 6 cross-section
    assert np.bincount(labels).tolist() == [contacts.m // 9] * 9  # the lattice fills every tile alike
    with pytest.raises(ValueError, match=r"tile = 0: allowed: a finite length > 6e-06 m \(10,000 tiles of the 0.06 m "):
        tile_groups(particles, contacts, tile=0)
    # a contact point and a point at the same place are in the same tile
    points = particles.x[contacts.i] + 0.5 * contacts.branch
    np.testing.assert_array_equal(homogenize.point_tiles(particles, points, 2 * a), labels)


@pytest.mark.parametrize("call, message", [
    (lambda p, c: homogenize.contact_fabric(None),
     "contacts = None: a NoneType; allowed: a Contacts. Hint: read them with multiscale.dem.read_contacts"),
    (lambda p, c: homogenize.region_slabs(p, float("nan"), 1.0, 0.1),
     r"center = nan: allowed: a finite position along z \[m\]"),
    (lambda p, c: homogenize.region_slabs(p, 1.0, -1.0, 0.1),
     r"thickness = -1.0: allowed: a finite thickness > 0 \[m\]"),
    (lambda p, c: homogenize.region_slabs(p, 1.5, 1.0, 5.0),
     r"layer = 5.0: allowed: a distance \[m\] in \[0, 1\) \(half the 2 m spread of the grain centres\)"),
    (lambda p, c: homogenize.tile_groups(p, c, 1e-12),
     r"tile = 1e-12: allowed: a finite length > 0.0001 m \(10,000 tiles of the 1 m period at most\)"),
    (lambda p, c: homogenize.tile_groups(None, c, 1.0),
     "particles = None: a NoneType; allowed: a Particles"),
    (lambda p, c: homogenize.point_tiles(p, [[0.5, 0.5]], 1.0),
     r"points: shape \(1, 2\); allowed: a \(K, 3\) array of finite coordinates \[m\]"),
    (lambda p, c: homogenize.point_tiles(p, [[0.5, float("nan"), 0.5]], 1.0),
     r"points: shape \(1, 3\) with NaN or infinite values; allowed"),
    (lambda p, c: homogenize.point_tiles(p, [["a", "b", "c"]], 1.0), "points"),
])
def test_fabric_and_slab_helpers_refuse_bad_input_in_one_line(call, message):
    p = Particles.from_spheres([[0.5, 0.5, 0.5], [0.5, 0.5, 1.5], [0.5, 0.5, 2.5]], [0.5] * 3, [0, 0, 0], [1, 1, 3])
    c = Contacts(i=[0, 1], j=[1, 2], force=[[0, 0, -1.0]] * 2, branch=[[0, 0, 1.0]] * 2, periodic=[False, False])
    with pytest.raises(ValueError, match=message) as e:
        call(p, c)
    assert "\n" not in str(e.value)


def _stress_fabric_model(rng, m, a_c, a_n, a_t, f0=2.0, length=1e-3):
    """M contacts drawn from the second-order model exactly: normals of density (1 + a_c:nn) / 4 pi
    (rejection sampling), normal force f0 (1 + a_n:nn) and tangential force f0 (a_t n - (n.a_t n) n)."""
    found, bound = [], 1 + np.abs(np.linalg.eigvalsh(a_c)).max()
    while sum(len(f) for f in found) < m:
        n = rng.normal(size=(4 * m, 3))
        n /= np.linalg.norm(n, axis=1)[:, None]
        found.append(n[rng.random(4 * m) * bound < 1 + np.einsum("ij,ci,cj->c", a_c, n, n)])
    n = np.vstack(found)[:m]
    tilt = n @ a_t
    force = (f0 * (1 + np.einsum("ij,ci,cj->c", a_n, n, n)))[:, None] * n \
        + f0 * (tilt - np.einsum("ci,ci->c", tilt, n)[:, None] * n)
    return Contacts(i=np.zeros(m, int), j=np.ones(m, int), force=-force, branch=length * n, periodic=np.zeros(m, bool))


def test_stress_fabric_recovers_the_anisotropies_it_is_drawn_from():
    rng = np.random.default_rng(2)
    shear = lambda x: np.array([[0, 0, x], [0, 0, 0], [x, 0, 0]])  # noqa: E731
    a_c, a_n, a_t = shear(-0.3) + np.diag([0.05, -0.1, 0.05]), shear(-0.4), shear(-0.2)
    sf = homogenize.stress_fabric(_stress_fabric_model(rng, 200_000, a_c, a_n, a_t))
    # at M = 200,000 a^c's components scatter by 7.5 sqrt(4/45/M) = 0.005 (3 sd: 0.015), a^n's and a^t's by
    # about 0.0005 (measured errors 0.0004 and 0.0006)
    np.testing.assert_allclose(sf.contact, a_c, atol=0.015)
    np.testing.assert_allclose(sf.normal, a_n, atol=0.003)
    np.testing.assert_allclose(sf.tangential, a_t, atol=0.003)
    assert sf.mean_normal_force == pytest.approx(2.0, rel=0.01)
    # the contacts' Love-Weber s'/p is the model's own, all orders (0.002-0.004 over seeds), not the
    # first-order sum (0.023 away here)
    np.testing.assert_allclose(sf.measured, sf.model, atol=0.01)
    assert np.abs(sf.measured - sf.predicted).max() > 0.015


def test_stress_fabric_is_exact_on_the_icosahedron():
    """The 12 vertices of an icosahedron integrate polynomials of degree <= 5 over the sphere exactly (a
    spherical 5-design): with a^c = 0 the estimators and the relation s'/p = (2/5) a^n + (3/5) a^t are exact."""
    g = (1 + 5**0.5) / 2
    vertices = np.array([[0, s1, s2 * g] for s1 in (-1, 1) for s2 in (-1, 1)], dtype=float)
    vertices = np.vstack([np.roll(vertices, k, axis=1) for k in range(3)])
    n = vertices / np.linalg.norm(vertices, axis=1)[:, None]
    rng = np.random.default_rng(4)
    traceless = lambda x: 0.5 * (x + x.T) - np.trace(x) / 3 * np.eye(3)  # noqa: E731
    a_n, a_t = traceless(0.3 * rng.normal(size=(3, 3))), traceless(0.3 * rng.normal(size=(3, 3)))
    tilt = n @ a_t
    force = (1 + np.einsum("ij,ci,cj->c", a_n, n, n))[:, None] * n + tilt - np.einsum("ci,ci->c", tilt, n)[:, None] * n
    sf = homogenize.stress_fabric(Contacts(i=np.zeros(12, int), j=np.ones(12, int), force=-force, branch=2e-3 * n,
                                           periodic=np.zeros(12, bool)))
    np.testing.assert_allclose(sf.contact, 0, atol=1e-14)
    np.testing.assert_allclose([sf.normal, sf.tangential], [a_n, a_t], atol=1e-13)
    np.testing.assert_allclose(sf.measured, 0.4 * a_n + 0.6 * a_t, atol=1e-13)  # (2/5) a^t would be 0.02 off
    np.testing.assert_allclose(sf.model, sf.measured, atol=1e-13)


def _joined(*sets):
    """One Contacts of several, in order."""
    return Contacts(**{k: np.concatenate([getattr(c, k) for c in sets]) for k in ("i", "j", "force", "branch", "periodic")})


def test_stress_fabric_contrast_is_each_sets_decomposition_with_a_group_left_out():
    rng = np.random.default_rng(6)
    shear = lambda x: np.array([[0, 0, x], [0, 0, 0], [x, 0, 0]])  # noqa: E731
    first = _stress_fabric_model(rng, 3000, shear(-0.3), shear(-0.4), shear(-0.2))
    second = _stress_fabric_model(rng, 5000, shear(-0.2), shear(-0.4), shear(0.0))
    contacts = _joined(first, second)
    in_first, label = np.arange(contacts.m) < first.m, rng.integers(0, 12, contacts.m)
    difference, error = homogenize.stress_fabric_contrast(contacts, in_first, ~in_first, label)
    a, b = homogenize.stress_fabric(contacts, in_first), homogenize.stress_fabric(contacts, ~in_first)
    # the same jackknife written out: each set's decomposition again with group k left out of both
    left = np.array([[getattr(homogenize.stress_fabric(contacts, in_first & (label != k)), key)
                      - getattr(homogenize.stress_fabric(contacts, ~in_first & (label != k)), key)
                      for key in homogenize.STRESS_FABRIC_TENSORS] for k in range(12)])
    expected = np.sqrt(11 / 12 * ((left - left.mean(axis=0)) ** 2).sum(axis=0))
    # the same arithmetic on both sides, in another order: round-off alone
    for row, key in enumerate(homogenize.STRESS_FABRIC_TENSORS):
        np.testing.assert_allclose(difference[key], getattr(a, key) - getattr(b, key), rtol=0, atol=1e-14)
        np.testing.assert_allclose(error[key], expected[row], rtol=1e-10, atol=1e-15)
    # drawn from a^t = -0.2 and 0 in x-z: its difference is found within its errors (0.017 here)
    assert abs(difference["tangential"][0][2] + 0.2) < 3 * error["tangential"][0][2]
    # one group: no error (NaN, as fabric_contrast gives), the difference still
    difference, error = homogenize.stress_fabric_contrast(contacts, in_first, ~in_first, np.zeros(contacts.m, int))
    assert np.isnan(error["measured"]).all() and np.isfinite(difference["measured"]).all()
    # each set its own group: leaving one out empties a set, no error either
    error = homogenize.stress_fabric_contrast(contacts, in_first, ~in_first, in_first.astype(int))[1]
    assert all(np.isnan(e).all() for e in error.values())
    # a set whose normals lie along z but for one group's: without that group it is beyond the expansion
    ring = _normals_contacts([[0, 0, 1.0]] * 6 + [[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0]] * 3)
    ring = _joined(ring, first)
    in_ring = np.arange(ring.m) < 18
    groups = np.where(np.arange(ring.m) < 6, 1, 0) + 2 * (~in_ring) * rng.integers(0, 3, ring.m)
    difference, error = homogenize.stress_fabric_contrast(ring, in_ring, ~in_ring, groups)
    assert np.isfinite(difference["normal"]).all() and all(np.isnan(e).all() for e in error.values())


def test_the_paired_stress_fabric_contrast_keeps_their_covariance():
    """Each group's tangential anisotropy varies, the same in both sets (as neighbouring slabs share a
    tile's grains): the paired error follows the scatter of the difference, and is narrower than the two
    sets' errors combined as independent (the same contacts with the groups of the sets kept apart)."""
    rng = np.random.default_rng(1)
    shear = np.array([[0, 0, 1.0], [0, 0, 0], [1.0, 0, 0]])
    groups, per, draws = 30, 60, 100
    label = np.repeat(np.arange(groups), per)
    paired, separate, differences = [], [], []
    for draw in range(draws):
        tilt = -0.2 + 0.15 * rng.normal(size=groups)
        sets = []
        for offset in (0.05, 0.0):
            # the model's tangential force is linear in a^t: f0 x (S n - (n.S n) n) for a^t = x S, per group
            c = _stress_fabric_model(rng, groups * per, -0.2 * shear, -0.3 * shear, np.zeros((3, 3)))
            n = c.branch / np.linalg.norm(c.branch, axis=1)[:, None]
            sn = n @ shear
            extra = (2.0 * (tilt[label] + offset))[:, None] * (sn - np.einsum("ci,ci->c", sn, n)[:, None] * n)
            sets.append(Contacts(i=c.i, j=c.j, force=c.force - extra, branch=c.branch, periodic=c.periodic))
        contacts = _joined(*sets)
        in_first = np.arange(contacts.m) < sets[0].m
        both = np.tile(label, 2)
        difference, error = homogenize.stress_fabric_contrast(contacts, in_first, ~in_first, both)
        differences.append(difference["tangential"][0][2])
        paired.append(error["tangential"][0][2])
        if draw < 10:  # their ratio hardly varies (0.114-0.122 over the seeds)
            apart = homogenize.stress_fabric_contrast(contacts, in_first, ~in_first, both + groups * ~in_first)[1]
            separate.append(apart["tangential"][0][2])
    scatter = np.std(differences, ddof=1)
    # 100 draws give the scatter within about 7 % (1 sd): 0.7-1.3 is about 4 sd either side of 1 (seeds
    # 1-8 measured: 0.77-1.05; 300 draws 1.05)
    assert 0.7 < np.mean(paired) / scatter < 1.3, (np.mean(paired), scatter)
    # the groups' shared tilt, which the pairing cancels, is most of each set's error (0.12 measured)
    assert np.mean(paired[:10]) < 0.5 * np.mean(separate), (np.mean(paired[:10]), np.mean(separate))
    # unbiased within 4 sd of the mean over the draws (the ratio estimator's bias, measured +0.0003 +- 0.0002
    # over 800 draws, is half of one sd)
    assert abs(np.mean(differences) - 0.05) < 4 * scatter / np.sqrt(draws)


@pytest.mark.parametrize("normals", [
    [[0, 0, 1.0]] * 2,  # collinear: the density along x and y is -1.5
    [[np.cos(t), 0, np.sin(t)] for t in np.linspace(0, np.pi, 12, endpoint=False)],  # a ring in the x-z plane
    [[0, 0, 1.0]] * 9 + [[1.0, 0, 0]] * 3 + [[0, 1.0, 0]] * 3,  # density 2e-16 at x and y: weights of 4.5e15
])
def test_stress_fabric_refuses_a_fabric_beyond_its_expansion(normals):
    from multiscale.errors import BeyondExpansion

    with pytest.raises(BeyondExpansion, match=r"contacts: the fabric's second-order density 1 \+ a\^c:nn falls to .* "
                                              r"on the sphere .*allowed: above 0.1"):
        homogenize.stress_fabric(_normals_contacts(normals))
