"""Stress of a granular assembly from its contact forces (Love-Weber homogenisation), and the
fabric of its contact normals (Satake's tensor), over the specimen or slabs of it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multiscale._checks import brief, check_record, finite_array, real_array, real_number, whole_number
from multiscale.dem.data import Contacts, Particles
from multiscale.errors import BeyondExpansion

__all__ = ["love_weber", "mean_pressure", "slab_stress", "slab_contacts", "specimen_stress", "region_slabs",
           "contact_fabric", "fabric_contrast", "inclination_xz", "isotropic_level", "stress_fabric",
           "model_stress_ratio", "stress_fabric_contrast", "tile_groups", "point_tiles", "jackknife_error",
           "Fabric", "StressFabric", "ISOTROPIC_SAMPLING", "DENSITY_FLOOR", "STRESS_FABRIC_TENSORS"]

#: Volumes [m^3] :func:`love_weber` accepts: far beyond any specimen or sub-volume at either end,
#: but a volume outside it (1e-320, a denormal) is a units slip that would give inf.
VOLUME_RANGE = (1e-30, 1e30)


def _mask(name: str, flags, count: int, what: str) -> np.ndarray:
    """``flags`` checked as a boolean array of ``count`` flags (never an index array reinterpreted)."""
    arr = np.asarray(flags)
    if arr.dtype != np.bool_ and not (arr.size == 0 and arr.ndim == 1):
        raise ValueError(f"{name}: dtype {arr.dtype}, expected bool, one flag per {what}; allowed: a boolean array "
                         f"of length {count}. Hint: for indices idx pass np.isin(np.arange({count}), idx)")
    arr = arr.astype(bool)
    if arr.shape != (count,):
        raise ValueError(f"{name}: shape {arr.shape}, expected ({count},), one flag per {what}")
    return arr


def _axis(axis) -> int:
    return whole_number("axis", axis, "0, 1 or 2 (x, y or z)", "the axis normal to the platens is 2 (z)",
                        lambda a: a in (0, 1, 2))


def _has_grains(particles) -> None:
    """Refuse an empty specimen."""
    if particles.n == 0:
        raise ValueError("particles: no grains (N = 0); allowed: a snapshot with grains. Hint: read the particle "
                         "dump of a packed specimen")


_PARTICLES_HINT = "read them with multiscale.dem.read_particles(path)"
_CONTACTS_HINT = "read them with multiscale.dem.read_contacts(path, particles)"


def _grains(particles, contacts: Contacts) -> None:
    """Refuse records of other types, an empty specimen and contacts that index grains it does not have."""
    check_record("particles", particles, Particles, _PARTICLES_HINT)
    check_record("contacts", contacts, Contacts, _CONTACTS_HINT)
    _has_grains(particles)
    contacts.check_against(particles)


def love_weber(contacts: Contacts, volume: float, mask=None) -> np.ndarray:
    """Average Cauchy stress sigma_ij = (1/V) sum_c f_i l_j (tension positive).

    Each contact c contributes the force f on grain i times the branch vector l from i
    to j (minimum image across periodic faces), so a compressed packing has a
    negative trace; the mean pressure is ``-trace / 3``.

    Parameters
    ----------
    contacts : Contacts
        Each contact listed once (the pair i-j, not also j-i).
    volume : float
        Volume [m^3] the contacts belong to (the specimen, or a band or host sub-volume).
    mask : array_like of bool (M,), optional
        Contacts to include (e.g. those with both grains inside a sub-volume). Booleans only: an
        index array or 0/1 numbers are refused, not reinterpreted as flags.

    Returns
    -------
    (3, 3) ndarray
        sigma_ij [Pa], tension positive.

    Raises
    ------
    ValueError
        When ``contacts`` is not a :class:`Contacts`, ``volume`` is not a real number within
        :data:`VOLUME_RANGE` [m^3], ``mask`` is not a boolean array of one flag per contact, a
        contact taken carries a force across a zero branch vector, or the stress overflows (never
        returned as inf).

    References
    ----------
    Love, A. E. H. (1927), A Treatise on the Mathematical Theory of Elasticity, 4th ed., Cambridge;
    Weber, J. (1966), Recherches concernant les contraintes intergranulaires dans les milieux
    pulverulents, Bull. Liaison Ponts Chauss. 20, 1-20; Christoffersen, J., Mehrabadi, M. M. and
    Nemat-Nasser, S. (1981), A micromechanical description of granular material behavior,
    J. Appl. Mech. 48, 339-344.

    Examples
    --------
    Two grains of radius 1 mm pressed together along z by 2 N, in a volume of 1 cm^3:

    >>> from multiscale.dem.data import Contacts
    >>> c = Contacts(i=[0], j=[1], force=[[0.0, 0.0, -2.0]], branch=[[0.0, 0.0, 2e-3]],
    ...              periodic=[False])
    >>> sigma = love_weber(c, volume=1e-6)
    >>> round(float(sigma[2, 2]), 6), round(mean_pressure(sigma), 6)
    (-4000.0, 1333.333333)
    """
    check_record("contacts", contacts, Contacts, _CONTACTS_HINT)
    lo, hi = VOLUME_RANGE
    volume = real_number("volume", volume, f"a finite volume in [{lo:g}, {hi:g}] m^3",
                         "give the volume in m^3 (1 cm^3 is 1e-6)", lambda v: lo <= v <= hi)
    force, branch = contacts.force, contacts.branch
    if mask is not None:
        mask = _mask("mask", mask, contacts.m, "contact")
        force, branch = force[mask], branch[mask]
    # a force between coincident centres would add nothing, unsaid: two grains cannot share a centre
    lost = np.flatnonzero(~branch.any(axis=1) & force.any(axis=1))
    if lost.size:
        raise ValueError(f"contacts: {lost.size} contact(s) carry a force across a zero branch vector (the first, "
                         f"{lost[0]} of those taken, {force[lost[0]].tolist()} N); allowed: a branch from centre i to "
                         "centre j of nonzero length. Hint: the branch is the vector between the two centres (the "
                         "periodic image's, across a periodic face)")
    with np.errstate(over="ignore", invalid="ignore"):
        sigma = np.einsum("ci,cj->ij", force, branch) / volume
    if not np.all(np.isfinite(sigma)):
        raise ValueError(f"volume = {volume!r}: the stress overflows float64 (forces up to "
                         f"{np.abs(force).max():.3g} N); allowed: a finite stress. Hint: check the units of "
                         "the forces, branch vectors and volume")
    return sigma


def mean_pressure(stress: np.ndarray) -> float:
    """p = -trace(sigma) / 3 [Pa] (positive in compression).

    Parameters
    ----------
    stress : array_like (3, 3)
        Cauchy stress sigma_ij [Pa], tension positive.

    Returns
    -------
    float
        Mean pressure p [Pa], positive in compression.

    Raises
    ------
    ValueError
        ``stress`` not a (3, 3) array of finite real numbers, or a trace beyond float64.

    Examples
    --------
    >>> mean_pressure(np.diag([-1e5, -2e5, -3e5]))
    200000.0
    """
    try:
        arr = np.asarray(stress)
    except (TypeError, ValueError):  # ragged nested lists
        arr = np.asarray(None)
    if arr.shape != (3, 3) or arr.dtype.kind not in "iuf":
        raise ValueError(f"stress: shape {arr.shape}, dtype {arr.dtype}; allowed: a (3, 3) array of real numbers "
                         "[Pa]. Hint: pass the tensor love_weber returns")
    if not np.all(np.isfinite(arr)):
        raise ValueError("stress: holds NaN or infinite values; allowed: finite [Pa]. Hint: compute it again "
                         "from finite contact forces (love_weber refuses to return them)")
    with np.errstate(over="ignore"):  # caught below
        pressure = -float(np.trace(arr)) / 3.0
    if not np.isfinite(pressure):
        raise ValueError(f"stress: its trace overflows float64 (diagonal {np.diag(arr).tolist()}); allowed: a "
                         "finite mean pressure [Pa]. Hint: check the units of the forces, branch vectors and "
                         "volume (love_weber refuses such a stress)")
    return pressure


def _contact_points(particles, contacts: Contacts) -> np.ndarray:
    """Contact points (M, 3) [m]: on the branch, at r_i / (r_i + r_j) from grain i."""
    ri, rj = particles.radius[contacts.i], particles.radius[contacts.j]
    return particles.x[contacts.i] + contacts.branch * (ri / (ri + rj))[:, None]


def slab_contacts(particles, contacts: Contacts, lo: float, hi: float, axis: int = 2) -> np.ndarray:
    """The contacts (M,) bool whose contact point lies in the slab ``lo <= x_axis < hi``.

    Along a periodic ``axis`` the contact points are taken back into the box first, so that slabs
    tiling the box hold every contact once (a contact across the periodic face included). The rule of
    :func:`slab_stress`.

    Parameters
    ----------
    particles : Particles
        Centres, radii [m] and the periodic box.
    contacts : Contacts
        The contacts, each once.
    lo, hi : float
        The slab is ``lo <= x_axis < hi`` [m].
    axis : int
        Its normal: 0, 1 or 2 (x, y, z).

    Returns
    -------
    (M,) ndarray of bool

    Raises
    ------
    ValueError
        As :func:`slab_stress` does.
    """
    for name, value in (("lo", lo), ("hi", hi)):
        real_number(name, value, "a finite position [m]", "give the slab bounds along axis in m")
    if not hi > lo:
        raise ValueError(f"slab [{lo!r}, {hi!r}]: hi must exceed lo [m]; allowed: lo < hi. Hint: give the slab's "
                         "lower bound first")
    axis = _axis(axis)
    _grains(particles, contacts)
    z = _contact_points(particles, contacts)[:, axis]
    if particles.periodic[axis]:  # a point past the periodic face is its image in the box
        start, period = particles.box_lo[axis], particles.period[axis]
        if lo < start or hi > start + period:
            raise ValueError(f"slab [{lo!r}, {hi!r}] reaches past the periodic box [{start!r}, {start + period!r}] "
                             f"along axis {axis}. Hint: slabs within the box (its contacts are counted once)")
        z = start + np.mod(z - start, period)
        z[z >= start + period] = start  # np.mod of a tiny negative offset can round up to the period
    return (z >= lo) & (z < hi)


def slab_stress(particles, contacts: Contacts, lo: float, hi: float, axis: int = 2) -> np.ndarray:
    """Love-Weber stress [Pa] of the slab ``lo <= x_axis < hi`` spanning the periodic cross-section.

    A contact belongs to the slab when its contact point does (each contact counted in
    exactly one of adjacent slabs, :func:`slab_contacts`); the volume is the slab's, cross-section
    times ``hi - lo``.

    Parameters
    ----------
    particles : Particles
        The grains (centres and radii [m]), with the box's period [m] across ``axis``.
    contacts : Contacts
        Each contact listed once.
    lo, hi : float
        Bounds of the slab along ``axis`` [m].
    axis : int
        The axis normal to the slab (2: z).

    Returns
    -------
    (3, 3) ndarray
        sigma_ij [Pa] of the slab, tension positive (see :func:`love_weber`).

    Raises
    ------
    ValueError
        When ``particles`` or ``contacts`` is not of its type, ``lo`` or ``hi`` is not a finite number
        or ``hi <= lo``, the slab reaches past the box along a periodic ``axis``, ``axis`` is not 0, 1
        or 2, there are no grains, or a contact indexes a grain ``particles`` does not have.

    References
    ----------
    Love (1927), Weber (1966), Christoffersen et al. (1981): see :func:`love_weber`.
    """
    mask = slab_contacts(particles, contacts, lo, hi, axis)
    area = float(np.prod([particles.period[d] for d in range(3) if d != _axis(axis)]))
    return love_weber(contacts, area * (hi - lo), mask=mask)


def region_slabs(particles, center: float, thickness: float, layer: float) -> dict:
    """The slabs along z [m] of the band and of the host between the platens' layers.

    The platens' layers are the grains within ``layer`` of the lowest and the highest grain centre
    (one d50 in the pipeline: the rule of ``dem_inputs/in.shear``); between them the band is the slab
    ``center -/+ thickness / 2`` and the host the rest, below and above it.

    Parameters
    ----------
    particles : Particles
        The grains (centres [m]).
    center, thickness : float
        The band's centre along z and its thickness [m].
    layer : float
        Thickness [m] of each platen's layer, left out.

    Returns
    -------
    dict
        ``{"specimen": [(lo, hi)], "band": [(lo, hi)], "host": [(lo, hi), ...]}``: the host's slabs
        (none, one or two) and the band's tile the specimen's. The band's slab is clipped to the
        specimen's, and may be empty (``hi <= lo``) where the band lies in a platen's layer.

    Raises
    ------
    ValueError
        ``particles`` not a :class:`Particles` or without grains, ``center`` not a finite number,
        ``thickness`` not a finite number > 0, ``layer`` outside [0, half the spread of the centres),
        or a band that lies wholly outside the spread of the grain centres.

    Examples
    --------
    >>> from multiscale.dem.data import Particles
    >>> grains = Particles.from_spheres([[0.5, 0.5, 0.0], [0.5, 0.5, 10.0]], [0.5, 0.5], [0, 0, 0], [1, 1, 10])
    >>> region_slabs(grains, center=4.0, thickness=2.0, layer=1.0)
    {'specimen': [(1.0, 9.0)], 'band': [(3.0, 5.0)], 'host': [(1.0, 3.0), (5.0, 9.0)]}
    """
    check_record("particles", particles, Particles, _PARTICLES_HINT)
    _has_grains(particles)
    z = particles.x[:, 2]
    span = float(z.max() - z.min())
    center = real_number("center", center, "a finite position along z [m]", "the band's centre, band.detect's")
    thickness = real_number("thickness", thickness, "a finite thickness > 0 [m]", "the band's, band.detect's",
                            lambda t: t > 0)
    layer = real_number("layer", layer, f"a distance [m] in [0, {span / 2:.4g}) (half the {span:.4g} m spread of "
                        "the grain centres)", "the deck's rule is one d50", lambda t: 0 <= t < span / 2)
    bottom, top = float(z.min()) + layer, float(z.max()) - layer
    lo, hi = center - thickness / 2, center + thickness / 2
    if not (lo < float(z.max()) and hi > float(z.min())):
        raise ValueError(f"center = {center!r}: the band [{lo:.6g}, {hi:.6g}] m lies outside the specimen, whose "
                         f"grain centres span [{float(z.min()):.6g}, {float(z.max()):.6g}] m along z; allowed: a band "
                         "that reaches into the specimen. Hint: the band's centre, band.detect's, in the grains' frame")
    host = [(a, b) for a, b in ((bottom, min(lo, top)), (max(hi, bottom), top)) if b > a]
    return {"specimen": [(bottom, top)], "band": [(max(lo, bottom), min(hi, top))], "host": host}


def specimen_stress(particles, contacts: Contacts, platen_layer: float | None = None, axis: int = 2, *,
                    platens=None, height: float | None = None) -> np.ndarray:
    """Love-Weber stress [Pa] of the specimen between its platens: the one rule for every source.

    The contacts counted are those touching a grain that is not part of a platen, and the
    volume is the cross-section of the periodic box times the distance between the platens.
    The DEM stage knows its platens (the grains the deck glued to them, and the platen
    positions it logged); a user's dump is read with the deck's rule instead.

    Parameters
    ----------
    particles : Particles
        The grains, with the box's period [m] across ``axis``.
    contacts : Contacts
        Each contact listed once.
    platen_layer : float, optional
        Without ``platens``: the platens are the grains within this distance [m] of the lowest
        and the highest grain centre (the rule of ``dem_inputs/in.shear``, one d50); at least 0 and
        less than half the spread of the grain centres along ``axis``.
    axis : int
        The axis normal to the platens (2: z).
    platens : array_like of bool (N,), optional
        The grains glued to the platens, by grain (e.g. from the packed file the deck read).
    height : float, optional
        Distance between the platens [m]; default: between the extreme grain centres.

    Returns
    -------
    (3, 3) ndarray
        sigma_ij [Pa], tension positive (see :func:`love_weber`).

    Raises
    ------
    ValueError
        Neither ``platen_layer`` nor ``platens`` given, ``platen_layer`` out of its range,
        ``platens`` not a boolean array of one flag per grain, no mobile grain, a ``height`` that is
        not a finite number > 0, ``axis`` not 0, 1 or 2, ``particles`` or ``contacts`` not of its
        type, no grains, or a contact index ``>= N``.

    References
    ----------
    Love (1927), Weber (1966), Christoffersen et al. (1981): see :func:`love_weber`.
    """
    axis = _axis(axis)
    _grains(particles, contacts)
    z = particles.x[:, axis]
    span = float(z.max() - z.min())
    if height is None and not span > 0:  # before the platen layer, whose range [0, span / 2) is then empty
        raise ValueError(f"height = None: the grain centres all lie at {float(z[0]):.6g} m along axis {axis}, "
                         "so the distance between the platens is 0; allowed: a specimen with height. Hint: "
                         "give height [m]")
    mobile = _mobile(particles, z, span, platen_layer, platens)
    if height is None:
        height = span
    height = real_number("height", height, "a finite distance > 0 [m]", "the distance between the platens in m",
                         lambda h: h > 0)
    area = float(np.prod([particles.period[d] for d in range(3) if d != axis]))
    return love_weber(contacts, area * height, mask=mobile[contacts.i] | mobile[contacts.j])


def _mobile(particles, z: np.ndarray, span: float, platen_layer, platens) -> np.ndarray:
    """The grains (N,) bool not part of a platen: by the flags ``platens``, else by ``platen_layer`` [m]."""
    if platens is None:
        if platen_layer is None:
            raise ValueError("specimen_stress: give platen_layer [m] (grains that near the extremes form the "
                             "platens) or platens (a flag per grain)")
        layer = real_number("platen_layer", platen_layer,
                            f"a distance [m] in [0, {span / 2:.4g}) (half the {span:.4g} m spread of the grain "
                            "centres)", "the deck's rule is one d50", lambda t: 0 <= t < span / 2)
        mobile = (z >= z.min() + layer) & (z <= z.max() - layer)
    else:
        mobile = ~_mask("platens", platens, particles.n, "grain")
    if not mobile.any():
        name = "platens" if platens is not None else f"platen_layer = {platen_layer!r}"
        raise ValueError(f"{name}: all {particles.n} grains are platen grains, none lies between the platens; "
                         "allowed: at least one mobile grain. Hint: flag only the grains glued to the platens")
    return mobile


@dataclass(frozen=True)
class Fabric:
    """Contact-normal fabric of a set of contacts (:func:`contact_fabric`).

    Attributes
    ----------
    tensor : (3, 3) ndarray
        Satake's fabric tensor phi_ij = <n_i n_j> over the contacts' unit normals (trace 1; I/3 when
        the normals are isotropic).
    deviator : float
        phi_1 - phi_3, its largest less its smallest eigenvalue (Thornton 2000's deviator fabric):
        0 for isotropic normals, 1 for normals all along one line.
    deviator_se : float
        Standard error of ``deviator``: the delete-one-group jackknife over the contacts' groups
        (NaN with fewer than two groups).
    major_axis : (3,) ndarray
        Unit eigenvector of phi_1 (the direction most contacts lie along), with ``z >= 0``.
    contacts : int
        Number of contacts the tensor is the mean over.
    groups : int
        Number of groups of the jackknife.
    """

    tensor: np.ndarray
    deviator: float
    deviator_se: float
    major_axis: np.ndarray
    contacts: int
    groups: int

    @property
    def angle_xz(self) -> float:
        """Inclination [degrees, 0 to 180] of the major axis in the x-z plane, from +x towards +z:
        135 is the compression axis of a simple shear whose top moves along +x; 0 for a major axis
        along y (normal to the plane, no inclination), so that a fabric's row always holds a number."""
        return _inclination(self.major_axis)


def inclination_xz(direction) -> float:
    """Inclination [degrees, 0 to 180] of an axis (a direction or its opposite) in the x-z plane, from +x
    towards +z: 135 is the compression axis of a simple shear whose top moves along +x.

    Parameters
    ----------
    direction : array_like (3,)
        The axis's direction (any length, either sense).

    Returns
    -------
    float

    Raises
    ------
    ValueError
        ``direction`` not 3 finite real numbers, or normal to the x-z plane (x = z = 0: no inclination).

    Examples
    --------
    >>> inclination_xz([-1.0, 0.0, 1.0]), inclination_xz([1.0, 0.0, -1.0])
    (135.0, 135.0)
    """
    allowed, hint = "3 finite numbers (x, y, z) with x or z nonzero", "e.g. a fabric's major_axis"
    v = finite_array("direction", direction, allowed, hint, lambda shape: shape == (3,))
    if not (v[0] or v[2]):
        raise ValueError(f"direction = {brief(direction)}: x = z = 0 (nothing in the x-z plane), so no inclination; "
                         f"allowed: {allowed}. Hint: {hint}")
    return _inclination(v)


def _inclination(v: np.ndarray) -> float:
    """:func:`inclination_xz` of a checked direction (3,)."""
    return float(np.degrees(np.arctan2(v[2], v[0])) % 180.0)


#: phi_1 - phi_3 of M independent unit normals drawn isotropically exceeds ISOTROPIC_SAMPLING / sqrt(M)
#: in 0.7 % of draws whatever M (measured: 0.72 % at M = 300 in 20,000 draws, 0.73 % at M = 3,000 in
#: 6,000; about the 99.3rd percentile, 1.95-1.97 / sqrt(M); the mean 1.07 / sqrt(M))
ISOTROPIC_SAMPLING = 2.0


def isotropic_level(contacts: int) -> float:
    """The phi_1 - phi_3 that ``contacts`` independent isotropic normals exceed in 0.7 % of draws,
    :data:`ISOTROPIC_SAMPLING` / sqrt(contacts): below it a fabric is isotropic within its sampling.

    Parameters
    ----------
    contacts : int
        Number of contacts M >= 1.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        ``contacts`` not a whole number >= 1.

    Examples
    --------
    >>> isotropic_level(400)
    0.1
    """
    m = whole_number("contacts", contacts, "a whole number >= 1", "the number of contacts of the fabric",
                     lambda k: k >= 1)
    return ISOTROPIC_SAMPLING / float(np.sqrt(m))


def _deviators(tensors: np.ndarray) -> np.ndarray:
    """phi_1 - phi_3 of each (..., 3, 3) symmetric tensor."""
    eig = np.linalg.eigvalsh(tensors)
    return eig[..., -1] - eig[..., 0]


def contact_fabric(contacts: Contacts, mask=None, groups=None) -> Fabric:
    """Fabric tensor of the load-bearing contacts' normals, phi_ij = (1/M) sum_c n_i n_j, with the
    jackknife standard error of its deviator phi_1 - phi_3.

    A contact counts when its compressive normal force is > 0 (:meth:`Contacts.normal_force`, the
    rule of :func:`multiscale.topology.contact_graph`); its normal is the branch vector's direction.
    The jackknife leaves out one group of contacts at a time: with contacts grouped by tiles of
    the specimen's cross-section it takes the spatial correlation of neighbouring contacts into
    account, which a resampling of single contacts would not.

    Parameters
    ----------
    contacts : Contacts
        Each contact listed once.
    mask : array_like of bool (M,), optional
        Contacts to include (e.g. :func:`slab_contacts`).
    groups : array_like of int (M,), optional
        Group label of each contact for the jackknife (any integers); default: each contact its own.

    Returns
    -------
    Fabric

    Raises
    ------
    ValueError
        ``contacts`` not a :class:`Contacts`, ``mask`` not a boolean array of one flag per contact,
        ``groups`` not one whole number per contact, or fewer than two load-bearing contacts taken.

    References
    ----------
    Satake, M. (1982), Fabric tensor in granular materials, in Deformation and Failure of Granular
    Materials (Vermeer & Luger, eds.), Balkema, 63-68; Thornton, C. (2000), Numerical simulations
    of deviatoric shear deformation of granular media, Geotechnique 50(1), 43-53; Efron, B. and
    Stein, C. (1981), The jackknife estimate of variance, Ann. Stat. 9, 586-596.

    Examples
    --------
    Three contacts along x, y and z (isotropic) and one more along z:

    >>> from multiscale.dem.data import Contacts
    >>> axes = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [0, 0, 1.0]])
    >>> c = Contacts(i=[0, 0, 0, 1], j=[1, 2, 3, 2], force=-axes, branch=1e-3 * axes, periodic=[False] * 4)
    >>> f = contact_fabric(c)
    >>> np.diag(f.tensor).tolist(), f.deviator, f.major_axis.tolist()
    ([0.25, 0.25, 0.5], 0.25, [0.0, 0.0, 1.0])
    """
    take = _bearing(contacts, mask, "mask")
    label = _labels(contacts, groups)
    outer = _normal_outer(contacts, take)
    tensor = outer.sum(axis=0) / len(outer)
    eig, vec = np.linalg.eigh(tensor)
    axis = vec[:, -1] * (1.0 if vec[2, -1] >= 0 else -1.0)
    inverse, g = _group_index(label[take])
    se = float("nan")
    if g > 1:
        sums, count = _group_sums(outer, inverse, g)
        se = _jackknife(_deviators((sums.sum(axis=0) - sums) / (len(outer) - count)[:, None, None]))
    return Fabric(tensor=tensor, deviator=float(eig[-1] - eig[0]), deviator_se=se, major_axis=axis,
                  contacts=len(outer), groups=g)


def fabric_contrast(contacts: Contacts, first, second, groups=None) -> tuple[float, float]:
    """phi_1 - phi_3 of the contacts ``first`` less that of ``second``, with the standard error of that
    difference from a paired jackknife: one group left out of both sets at a time.

    Where both sets share the groups (e.g. the band's and the host's contacts by the same x-y tiles)
    the pairing keeps the covariance of their two deviators, which two separate errors combined as
    independent would leave out.

    Parameters
    ----------
    contacts : Contacts
        Each contact listed once.
    first, second : array_like of bool (M,)
        The two sets of contacts (load-bearing ones counted, as in :func:`contact_fabric`).
    groups : array_like of int (M,), optional
        Group label of each contact; default: each contact its own.

    Returns
    -------
    (difference, error) : tuple of float
        The difference of the deviators and its jackknife standard error (NaN with fewer than two
        groups, or where leaving out a group would take all of one set).

    Raises
    ------
    ValueError
        As :func:`contact_fabric`, for either set.

    References
    ----------
    Efron and Stein (1981): see :func:`contact_fabric`.

    Examples
    --------
    Normals along z in the first set (phi_1 - phi_3 = 1 - 0), along x and y in the second (1/2 - 0):
    the difference is 1/2:

    >>> from multiscale.dem.data import Contacts
    >>> axes = np.array([[0, 0, 1.0], [0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0]])
    >>> c = Contacts(i=[0] * 4, j=[1] * 4, force=-axes, branch=1e-3 * axes, periodic=[False] * 4)
    >>> fabric_contrast(c, np.arange(4) < 2, np.arange(4) >= 2)[0]
    0.5
    """
    label = _labels(contacts, groups)
    sets = [_bearing(contacts, flags, name) for name, flags in (("first", first), ("second", second))]
    outers = [_normal_outer(contacts, take) for take in sets]
    means = [outer.sum(axis=0) / len(outer) for outer in outers]
    difference = float(_deviators(means[0]) - _deviators(means[1]))
    inverse, g = _group_index(label[sets[0] | sets[1]])
    if g < 2:
        return difference, float("nan")
    left = []
    for take, outer in zip(sets, outers):
        # the set's contacts by the shared group index
        sums, count = _group_sums(outer, inverse[take[sets[0] | sets[1]]], g)
        rest = len(outer) - count
        if not (rest > 0).all():
            return difference, float("nan")
        left.append(_deviators((sums.sum(axis=0) - sums) / rest[:, None, None]))
    return difference, _jackknife(left[0] - left[1])


def _bearing(contacts: Contacts, mask, name: str) -> np.ndarray:
    """The load-bearing contacts (M,) bool among ``mask`` (all where None), at least two of them."""
    check_record("contacts", contacts, Contacts, _CONTACTS_HINT)
    take = contacts.normal_force() > 0
    if mask is not None:
        take &= _mask(name, mask, contacts.m, "contact")
    m = int(take.sum())
    if m < 2:
        raise ValueError(f"contacts: {m} load-bearing contact(s) taken; allowed: at least 2 (a fabric is a mean "
                         "over contact normals). Hint: a larger region, or a snapshot under load")
    return take


def _labels(contacts: Contacts, groups) -> np.ndarray:
    """``groups`` checked as one integer label per contact; each contact its own where None."""
    if groups is None:
        return np.arange(contacts.m)
    label = np.asarray(groups)
    if label.shape != (contacts.m,) or (label.size and label.dtype.kind not in "iu"):
        raise ValueError(f"groups: shape {label.shape}, dtype {label.dtype}; allowed: one integer label per "
                         f"contact, shape ({contacts.m},). Hint: e.g. the index of the tile each contact lies in")
    return label


def _normal_outer(contacts: Contacts, take: np.ndarray) -> np.ndarray:
    """n n^T (M', 3, 3) of the unit branch vectors of the contacts ``take``."""
    n = contacts.branch[take]
    n = n / np.linalg.norm(n, axis=1)[:, None]
    return n[:, :, None] * n[:, None, :]


def _group_index(label: np.ndarray) -> tuple[np.ndarray, int]:
    """Each label's index among the distinct labels, and their number."""
    distinct, inverse = np.unique(label, return_inverse=True)
    return inverse, len(distinct)


def _group_sums(outer: np.ndarray, inverse: np.ndarray, g: int) -> tuple[np.ndarray, np.ndarray]:
    """The sum (g, 3, 3) of ``outer`` and the count (g,) of each group (np.bincount: np.add.at was 6x
    as slow at 400,000 contacts)."""
    sums = np.stack([np.bincount(inverse, weights=outer[:, a, b], minlength=g) for a in range(3) for b in range(3)])
    return sums.T.reshape(g, 3, 3), np.bincount(inverse, minlength=g)


def jackknife_error(left) -> float | np.ndarray:
    """The delete-one-group jackknife standard error from the values ``left`` (g,) or (g, ...) computed
    with each group left out in turn: sqrt((g - 1) / g sum (left - mean)^2) (Efron and Stein 1981).

    Parameters
    ----------
    left : array_like (g,) or (g, ...)
        The estimate with each of the g groups left out in turn (along the first axis: an estimate of
        any shape, component by component).

    Returns
    -------
    float or ndarray
        The standard error of the estimate from all groups (0 for a single group): a float for
        ``left`` of shape (g,), else an array of the estimate's shape.

    Raises
    ------
    ValueError
        ``left`` not an array of finite real numbers with at least one row.

    Examples
    --------
    The mean of 1, 2, 3, one value left out at a time (2.5, 2, 1.5): the standard error of the mean,
    s / sqrt(n) = 1 / sqrt(3).

    >>> round(jackknife_error([2.5, 2.0, 1.5]) * 3 ** 0.5, 12)
    1.0
    """
    values = finite_array("left", left, "an array of shape (g,) or (g, ...) of finite numbers, g >= 1",
                          "the estimate with each group left out in turn", lambda shape: len(shape) > 0 and shape[0] > 0)
    return _jackknife(values)


def _jackknife(left: np.ndarray) -> float | np.ndarray:
    """:func:`jackknife_error` of a float array (g, ...), g >= 1, unchecked: NaN where a value is."""
    g = len(left)
    error = np.sqrt((g - 1) / g * np.sum((left - left.mean(axis=0)) ** 2, axis=0))
    return float(error) if left.ndim == 1 else error


@dataclass(frozen=True)
class StressFabric:
    """The stress-force-fabric decomposition of a set of contacts (:func:`stress_fabric`): three
    deviatoric (3, 3) anisotropy tensors, and the stress ratio they give beside the one measured.

    Attributes
    ----------
    contact, normal, tangential : (3, 3) ndarray
        a^c, a^n, a^t: of the contact normals' density, of the mean normal force and of the mean
        tangential force by direction (second-order Fourier coefficients, traceless; 0 when isotropic).
    measured : (3, 3) ndarray
        s'/p of the Love-Weber stress of the same contacts (compression positive, symmetric part).
    predicted : (3, 3) ndarray
        (2/5) (a^c + a^n) + (3/5) a^t, what the three give to first order for a constant branch length.
    model : (3, 3) ndarray
        s'/p of the second-order model itself, every product of the anisotropies kept
        (:func:`model_stress_ratio`): ``measured`` less this is what the model leaves out (the branch
        lengths' spread, higher harmonics).
    mean_normal_force : float
        f0 [N], the mean normal force over all directions.
    """

    contact: np.ndarray
    normal: np.ndarray
    tangential: np.ndarray
    measured: np.ndarray
    predicted: np.ndarray
    model: np.ndarray
    mean_normal_force: float


def stress_fabric(contacts: Contacts, mask=None) -> StressFabric:
    """The anisotropies of the contact normals, normal forces and tangential forces of the load-bearing
    contacts, and the stress ratio s'/p they carry (the stress-force-fabric relation).

    The directional averages are expanded to second order: the density of normals E(n) = (1 + a^c:nn)
    / 4 pi, the mean normal force f0 (1 + a^n:nn) and the mean tangential force f0 (a^t n - (n.a^t n) n)
    (Ouadfel and Rothenburg 2001; Guo and Zhao 2013). a^c = (15/2) phi' from the fabric; each contact's
    force is then weighted by 1 / (1 + a^c:nn), so that a^n = (15/2) H^n' / f0 and a^t = 5 H^t / f0 with
    H^n = <f_n n n / (1 + a^c:nn)>, f0 = tr H^n and H^t the symmetric part of <t n / (1 + a^c:nn)>.
    With a constant branch length the Love-Weber stress is then, to first order in the anisotropies,
    s'/p = (2/5)(a^c + a^n) + (3/5) a^t; ``measured`` gives the exact s'/p of the same contacts, with
    their branch lengths, beside it.

    Parameters
    ----------
    contacts : Contacts
        Each contact listed once; ``force`` the force on grain i [N], ``branch`` from i to j [m].
    mask : array_like of bool (M,), optional
        Contacts to include (load-bearing ones counted).

    Returns
    -------
    StressFabric

    Raises
    ------
    ValueError
        As :func:`contact_fabric`.
    BeyondExpansion
        A ``ValueError`` (:mod:`multiscale.errors`): the fabric is too anisotropic for its second-order
        expansion, 1 + a^c:nn at or below :data:`DENSITY_FLOOR` somewhere on the sphere.

    References
    ----------
    Ouadfel, H. and Rothenburg, L. (2001), Stress-force-fabric relationship for assemblies of
    ellipsoids, Mech. Mater. 33, 201-221; Guo, N. and Zhao, J. (2013), The signature of shear-induced
    anisotropy in granular media, Comput. Geotech. 47, 1-15.

    Examples
    --------
    Six contacts along the axes, the z ones pressed twice as hard: a^c = 0, the normal forces alone
    anisotropic, and s'/p is their (2/5) a^n exactly (no second-order term without a^c):

    >>> from multiscale.dem.data import Contacts
    >>> axes = np.vstack([np.eye(3), -np.eye(3)])
    >>> f = np.array([1.0, 1.0, 2.0, 1.0, 1.0, 2.0])[:, None] * axes
    >>> c = Contacts(i=[0] * 6, j=[1] * 6, force=-f, branch=1e-3 * axes, periodic=[False] * 6)
    >>> sf = stress_fabric(c)
    >>> np.allclose(sf.contact, 0), np.round(np.diag(sf.normal), 4).tolist(), np.allclose(sf.predicted, sf.measured)
    (True, [-0.625, -0.625, 1.25], True)
    """
    take = _bearing(contacts, mask, "mask")
    return _stress_fabric(contacts.branch[take], -contacts.force[take])


def _stress_fabric(branch: np.ndarray, g: np.ndarray) -> StressFabric:
    """:func:`stress_fabric` of contacts given by their branch vectors (M, 3) [m] and the forces on
    their grains j (M, 3) [N] (compression along the branch)."""
    n, length, g, scale = _directions(branch, g)
    f_n = np.einsum("ci,ci->c", g, n)
    t = g - f_n[:, None] * n
    m = len(n)
    a_c = 7.5 * (n.T @ n / m - np.eye(3) / 3)
    lowest = 1.0 + float(np.linalg.eigvalsh(a_c)[0])  # the expanded density's least value on the sphere
    if lowest <= DENSITY_FLOOR:
        raise BeyondExpansion(f"contacts: the fabric's second-order density 1 + a^c:nn falls to {lowest:.3g} on the "
                              f"sphere (its least principal value phi_3 = {(lowest - 1) * 2 / 15 + 1 / 3:.3g}); allowed: "
                              f"above {DENSITY_FLOOR:g} (phi_3 > {(DENSITY_FLOOR - 1) * 2 / 15 + 1 / 3:.3g}, the "
                              f"contacts' weights below {1 / DENSITY_FLOOR:g}). Hint: a region of more contacts where few "
                              "give it, or contact_fabric alone: this fabric lies beyond the second-order expansion")
    w = 1.0 / (1.0 + np.einsum("ci,ci->c", n @ a_c, n))  # matrix products: a 3-operand einsum is 5x slower
    h_n = (n * (w * f_n)[:, None]).T @ n / m
    h_t = (t * w[:, None]).T @ n / m
    tensors, f0 = _decomposition(a_c, h_n, h_t, (g * length[:, None]).T @ n)
    return StressFabric(**dict(zip(STRESS_FABRIC_TENSORS, tensors)), mean_normal_force=f0 * scale)


def _directions(branch: np.ndarray, g: np.ndarray) -> tuple:
    """Unit normals, branch lengths and forces scaled to at most 1 (the ratios are scale-free: sums of
    order-1 values cannot overflow), and the forces' scale [N]."""
    length = np.linalg.norm(branch, axis=1)
    scale = float(np.abs(g).max())
    return branch / length[:, None], length / length.max(), g / scale, scale


def _decomposition(a_c, h_n, h_t, stress) -> tuple[list, float]:
    """The tensors of :data:`STRESS_FABRIC_TENSORS` from a^c, H^n, H^t and the Love-Weber sum
    sum_c l g n^T of :func:`stress_fabric`, and f0 = tr H^n."""
    f0 = float(np.trace(h_n))
    a_n = 7.5 * (h_n - f0 / 3 * np.eye(3)) / f0
    a_t = 2.5 * (h_t + h_t.T) / f0
    return [a_c, a_n, a_t, _deviator_ratio(stress), 0.4 * (a_c + a_n) + 0.6 * a_t,
            _model_stress_ratio(a_c, a_n, a_t)], f0


def _left_out_stress_fabric(branch: np.ndarray, g: np.ndarray, inverse: np.ndarray, groups: int) -> np.ndarray | None:
    """The tensors of :data:`STRESS_FABRIC_TENSORS` (groups, 6, 3, 3) of :func:`_stress_fabric` with each
    group left out in turn (``inverse``: each contact's group index), or None where leaving a group out
    leaves under two contacts or a fabric beyond the expansion.

    Exact, without a pass per group: the sums linear in the contacts are the whole set's less the
    group's; the weights 1 / (1 + a^c:nn), which change with each left-out a^c, are a matrix (M,
    groups) built in chunks, zero on each group's own contacts."""
    n, length, g, _ = _directions(branch, g)
    f_n = np.einsum("ci,ci->c", g, n)
    outer = (n[:, :, None] * n[:, None, :]).reshape(-1, 9)
    m = len(n) - np.bincount(inverse, minlength=groups)
    if (m < 2).any():
        return None

    def left_out(values: np.ndarray) -> np.ndarray:  # (M, 9): the sum over the set less each group's, (groups, 9)
        return values.sum(axis=0) - np.stack([np.bincount(inverse, values[:, i], groups) for i in range(9)], axis=1)

    a_c = 7.5 * (left_out(outer) / m[:, None] - np.eye(3).reshape(9) / 3)
    if (1.0 + np.linalg.eigvalsh(a_c.reshape(-1, 3, 3))[:, 0] <= DENSITY_FLOOR).any():
        return None
    stress = left_out(((g * length[:, None])[:, :, None] * n[:, None, :]).reshape(-1, 9))
    # f_n n n^T and t n^T side by side: one matrix product for both (1.7x faster with the reference BLAS)
    summed = np.hstack([outer * f_n[:, None], ((g - f_n[:, None] * n)[:, :, None] * n[:, None, :]).reshape(-1, 9)])
    h = np.empty((groups, 18))
    step = max(1, 4_000_000 // len(n))  # 32 MB of weights at a time
    for lo in range(0, groups, step):
        w = 1.0 / (1.0 + outer @ a_c[lo:lo + step].T)
        own = np.flatnonzero((inverse >= lo) & (inverse < lo + step))
        w[own, inverse[own] - lo] = 0.0
        h[lo:lo + step] = w.T @ summed
    h /= m[:, None]
    return np.array([_decomposition(*(x.reshape(3, 3) for x in (a_c[k], h[k, :9], h[k, 9:], stress[k])))[0]
                     for k in range(groups)])


#: The (3, 3) fields of a :class:`StressFabric`, in the order :func:`stress_fabric_contrast` gives them
STRESS_FABRIC_TENSORS = ("contact", "normal", "tangential", "measured", "predicted", "model")


def stress_fabric_contrast(contacts: Contacts, first, second, groups=None) -> tuple[dict, dict]:
    """The stress-force-fabric decomposition (:func:`stress_fabric`) of the contacts ``first`` less that
    of ``second``, tensor by tensor, with the standard error of each difference from a paired
    jackknife: one group left out of both sets at a time (as :func:`fabric_contrast` does for the
    fabric's deviator), each set's decomposition computed again without it (exactly, its weights
    included, in one pass over the contacts for all groups).

    Parameters
    ----------
    contacts : Contacts
        Each contact listed once.
    first, second : array_like of bool (M,)
        The two sets of contacts (load-bearing ones counted, as in :func:`stress_fabric`).
    groups : array_like of int (M,), optional
        Group label of each contact; default: each contact its own. The work grows as contacts ×
        groups (1.6 s for 297,000 contacts in 100 groups): give groups for large sets.

    Returns
    -------
    (difference, error) : tuple of dict
        Each maps the names of :data:`STRESS_FABRIC_TENSORS` to a (3, 3) ndarray (dimensionless, as
        the tensors): ``first``'s tensor less ``second``'s, and its jackknife standard error, component
        by component (NaN with fewer than two groups, where leaving out a group leaves a set under two
        contacts, or where a set without one of its groups lies beyond the expansion).

    Raises
    ------
    ValueError
        As :func:`stress_fabric`, for either set (:class:`multiscale.errors.BeyondExpansion` included).

    References
    ----------
    Ouadfel and Rothenburg (2001): see :func:`stress_fabric`; Efron and Stein (1981): see
    :func:`contact_fabric`.

    Examples
    --------
    Two groups of six contacts along the axes, the z ones pressed twice as hard in the first group and
    three times in the second. Against itself every difference and every error is exactly 0 (the
    pairing cancels what the two sets share); the first group against the second, a^n differs:

    >>> from multiscale.dem.data import Contacts
    >>> axes = np.vstack([np.eye(3), -np.eye(3)] * 2)
    >>> f = np.repeat([[1.0, 1.0, 2.0], [1.0, 1.0, 3.0]], 2, axis=0).reshape(-1)[:, None] * axes
    >>> c = Contacts(i=[0] * 12, j=[1] * 12, force=-f, branch=1e-3 * axes, periodic=[False] * 12)
    >>> every, tiles = np.ones(12, dtype=bool), np.repeat([0, 1], 6)
    >>> difference, error = stress_fabric_contrast(c, every, every, groups=tiles)
    >>> float(abs(difference["normal"]).max()), float(abs(error["normal"]).max())
    (0.0, 0.0)
    >>> difference = stress_fabric_contrast(c, tiles == 0, tiles == 1)[0]
    >>> np.round(np.diag(difference["normal"]), 4).tolist()
    [0.375, 0.375, -0.75]
    """
    label = _labels(contacts, groups)
    takes = [_bearing(contacts, flags, name) for name, flags in (("first", first), ("second", second))]
    full = [_stress_fabric(contacts.branch[take], -contacts.force[take]) for take in takes]
    difference = {k: getattr(full[0], k) - getattr(full[1], k) for k in STRESS_FABRIC_TENSORS}
    undefined = {k: np.full((3, 3), np.nan) for k in STRESS_FABRIC_TENSORS}
    inverse, g = _group_index(label[takes[0] | takes[1]])
    if g < 2:
        return difference, undefined
    left = [_left_out_stress_fabric(contacts.branch[take], -contacts.force[take], inverse[take[takes[0] | takes[1]]], g)
            for take in takes]
    if left[0] is None or left[1] is None:
        return difference, undefined
    return difference, dict(zip(STRESS_FABRIC_TENSORS, _jackknife(left[0] - left[1])))


#: :func:`stress_fabric` refuses a fabric whose expanded density 1 + a^c:nn falls to this or below
#: somewhere on the sphere: its contacts' weights would pass 10 (the paper's record: 0.31 at least)
DENSITY_FLOOR = 0.1


def _deviator_ratio(stress: np.ndarray) -> np.ndarray:
    """s'/p of the symmetric part of a compression-positive stress."""
    stress = 0.5 * (stress + stress.T)
    p = float(np.trace(stress)) / 3
    return (stress - p * np.eye(3)) / p


def model_stress_ratio(a_c, a_n, a_t) -> np.ndarray:
    """s'/p of the second-order directional model itself (a constant branch length), every product of the
    anisotropies kept: (1/4 pi) integral of (1 + a^c:nn) (f_n(n) n + t(n)) n^T over the sphere, with
    f_n = 1 + a^n:nn and t = a^t n - (n.a^t n) n (:func:`stress_fabric`).

    The integrand is a polynomial of degree 6 in n: 8 Gauss-Legendre points in cos(theta) and 16 in
    phi integrate it exactly.

    Parameters
    ----------
    a_c, a_n, a_t : array_like (3, 3)
        The anisotropies of the contact normals, the normal and the tangential forces (traceless).

    Returns
    -------
    (3, 3) ndarray
        s'/p, compression positive.

    Raises
    ------
    ValueError
        An anisotropy that is not a (3, 3) array of finite real numbers.

    Examples
    --------
    Without a contact anisotropy the model is its first-order relation exactly, (2/5) a^n + (3/5) a^t:

    >>> a = np.array([[0, 0, 0.3], [0, 0, 0], [0.3, 0, 0]])
    >>> bool(np.allclose(model_stress_ratio(np.zeros((3, 3)), a, a), a))
    True
    """
    return _model_stress_ratio(*(finite_array(name, value, "a (3, 3) array of finite numbers",
                                              "the anisotropies stress_fabric returns", lambda shape: shape == (3, 3))
                                 for name, value in (("a_c", a_c), ("a_n", a_n), ("a_t", a_t))))


def _model_stress_ratio(a_c, a_n, a_t) -> np.ndarray:
    """:func:`model_stress_ratio` of unchecked (3, 3) arrays (NaN where they hold one)."""
    cos, weight = np.polynomial.legendre.leggauss(8)
    phi = np.arange(16) * (2 * np.pi / 16)
    c, f = np.meshgrid(cos, phi, indexing="ij")
    sin = np.sqrt(1 - c**2)
    n = np.stack([sin * np.cos(f), sin * np.sin(f), c], axis=-1).reshape(-1, 3)
    w = np.repeat(weight, 16) / 32  # (2 pi / 16) / (4 pi) of each phi point
    quad = lambda a: np.einsum("ij,qi,qj->q", np.asarray(a, dtype=float), n, n)  # noqa: E731
    tilt = n @ np.asarray(a_t, dtype=float)
    g = (1 + quad(a_n))[:, None] * n + tilt - np.einsum("qi,qi->q", tilt, n)[:, None] * n
    return _deviator_ratio(np.einsum("q,qi,qj->ij", w * (1 + quad(a_c)), g, n))


#: Tiles along each axis of the cross-section at most (:func:`tile_groups`): far more than a jackknife
#: needs, and the labels stay within int64.
MAX_TILES = 10_000


def tile_groups(particles, contacts: Contacts, tile: float) -> np.ndarray:
    """Label (M,) int64 of the tile of the periodic x-y cross-section that each contact point lies in:
    the groups of :func:`contact_fabric`'s jackknife (:func:`point_tiles` of the contact points).

    Parameters
    ----------
    particles : Particles
        The grains (centres, radii [m] and the box).
    contacts : Contacts
        Each contact listed once.
    tile : float
        Tile side [m] (the pipeline: a unit cell's edge, 4 d50).

    Returns
    -------
    (M,) ndarray of int64

    Raises
    ------
    ValueError
        ``particles`` or ``contacts`` not of their types, ``tile`` not a finite length that cuts each
        period into at most :data:`MAX_TILES` tiles, or a contact indexes a grain ``particles`` does not
        have.
    """
    _grains(particles, contacts)
    tile = _tile_side(particles, tile)
    return _tiles(particles, _contact_points(particles, contacts), tile)


def point_tiles(particles, points, tile: float) -> np.ndarray:
    """Label (K,) int64 of the tile of the periodic x-y cross-section that each point lies in.

    Each periodic axis is cut into ``round(period / tile)`` equal tiles (at least one; a non-periodic
    axis is one tile); a point past a periodic face is its image in the box. The labels are
    ``ix * ny + iy``, the same for a point and for a contact point there (:func:`tile_groups`).

    Parameters
    ----------
    particles : Particles
        The grains, for their box (bounds, periods, which axes are periodic).
    points : array_like (K, 3)
        Points [m], e.g. the centres of sampled boxes.
    tile : float
        Tile side [m].

    Returns
    -------
    (K,) ndarray of int64

    Raises
    ------
    ValueError
        ``particles`` not a :class:`Particles`, ``points`` not a (K, 3) array of finite real numbers, or
        ``tile`` not a finite length that cuts each period into at most :data:`MAX_TILES` tiles.

    Examples
    --------
    A periodic 4 x 2 cross-section (z not periodic) in tiles of side 1: x in four, y in two.

    >>> from multiscale.dem.data import Particles
    >>> zero = np.zeros((1, 3))
    >>> box = Particles(ids=np.array([1]), x=zero, radius=np.ones(1), v=zero, omega=zero, rotation=zero,
    ...                 box_lo=np.zeros(3), box_hi=np.array([4.0, 2.0, 9.0]), periodic=np.array([True, True, False]))
    >>> point_tiles(box, [[0.5, 0.5, 3.0], [3.5, 1.5, 0.0], [4.5, -0.5, 1.0]], 1.0).tolist()
    [0, 7, 1]
    """
    check_record("particles", particles, Particles, _PARTICLES_HINT)
    tile = _tile_side(particles, tile)
    p = real_array("points", points, "a (K, 3) array of finite coordinates [m]", "one row per point")
    if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
        raise ValueError(f"points: shape {p.shape}{'' if np.all(np.isfinite(p)) else ' with NaN or infinite values'}; "
                         "allowed: a (K, 3) array of finite coordinates [m]. Hint: one row per point")
    return _tiles(particles, p, tile)


def _tile_side(particles, tile) -> float:
    """``tile`` [m] checked: finite and cutting the widest periodic side into at most MAX_TILES tiles."""
    widest = float(max([particles.period[a] for a in (0, 1) if particles.periodic[a]], default=0.0))
    return real_number("tile", tile, f"a finite length > {widest / MAX_TILES:.3g} m ({MAX_TILES:,} tiles of the "
                       f"{widest:.4g} m period at most)", "e.g. a unit cell's edge",
                       lambda t: t > widest / MAX_TILES)


def _tiles(particles, points: np.ndarray, tile: float) -> np.ndarray:
    """The tile labels of checked ``points`` (see :func:`point_tiles`)."""
    label = np.zeros(len(points), dtype=np.int64)
    for axis in (0, 1):
        period = float(particles.period[axis])
        count = max(1, int(round(period / tile))) if particles.periodic[axis] else 1
        offset = np.mod(points[:, axis] - particles.box_lo[axis], period) if particles.periodic[axis] else 0.0
        index = np.minimum((np.asarray(offset) / period * count).astype(np.int64), count - 1)
        label = label * count + index
    return label
