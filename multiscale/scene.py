"""Scene files: a complete, validated description of one run.

A scene is a TOML file with the sections ``[specimen]``, ``[material]``,
``[loading]``, ``[analysis]`` and ``[run]``.  :func:`load` parses it into
frozen dataclasses in SI units and raises :class:`SceneError` -- a
``ValueError`` whose one-line message names the key, the value, what is
allowed and a hint -- for anything it cannot run.

Example
-------
>>> from multiscale import scene
>>> s = scene.load("scenes/tiny.toml")          # doctest: +SKIP
>>> s.material.friction                         # doctest: +SKIP
0.5
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

__all__ = [
    "SceneError",
    "Specimen",
    "Material",
    "Loading",
    "Analysis",
    "RunSettings",
    "Scene",
    "load",
    "from_dict",
    "STAGE_NAMES",
]

#: Pipeline stages in execution order (names are used by ``--stages`` and ``run.stages``).
STAGE_NAMES = ("dem", "cells", "topology", "lbm", "upscale", "report")

FEM_BOUNDARY_CONDITIONS = ("no-flow", "linear")


class SceneError(ValueError):
    """A scene that cannot be run; the message is one line meant for the user."""


# --------------------------------------------------------------------------- dataclasses


@dataclass(frozen=True)
class Specimen:
    """Grains of the specimen.

    Attributes
    ----------
    grains : int
        Number of grains.
    d50 : float
        Median grain diameter by mass [m].
    cu : float
        Coefficient of uniformity d60/d10 [-] (1 = monodisperse).
    seed : int
        Seed of every random choice of the run (insertion, cell sampling).
    aspect : tuple of float
        Relative box lengths (x = shear direction, y, z = shear-gradient axis).
    radius_classes : int
        Number of discrete radius classes the grading is split into.
    """

    grains: int
    d50: float
    cu: float = 1.4
    seed: int = 12345
    aspect: tuple[float, float, float] = (1.0, 1.0, 1.0)
    radius_classes: int = 5

    def grading(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Discrete radius classes approximating the grading curve.

        The grading by mass is log-normal with median ``d50`` and a log standard
        deviation chosen so that d60/d10 equals ``cu``.  It is split into
        ``radius_classes`` classes of equal mass; each class is represented by
        the diameter at its mass-median.

        Returns
        -------
        radii : tuple of float
            Class radii [m], increasing.
        number_fractions : tuple of float
            Fraction of the grain *count* in each class (sums to 1).
        """
        from statistics import NormalDist

        unit = NormalDist()
        n = self.radius_classes
        sigma = math.log(self.cu) / (unit.inv_cdf(0.6) - unit.inv_cdf(0.1))
        diameters = [self.d50 * math.exp(sigma * unit.inv_cdf((i + 0.5) / n)) for i in range(n)]
        # equal mass per class -> number proportional to 1/d^3
        weights = [1.0 / d**3 for d in diameters]
        total = sum(weights)
        return tuple(d / 2 for d in diameters), tuple(w / total for w in weights)

    def solid_volume(self) -> float:
        """Total grain volume [m^3] of the discretised grading."""
        radii, fractions = self.grading()
        mean_volume = sum(f * 4.0 / 3.0 * math.pi * r**3 for r, f in zip(radii, fractions))
        return self.grains * mean_volume


@dataclass(frozen=True)
class Material:
    """Grain material (Hertz-Mindlin contacts with Coulomb friction)."""

    youngs_modulus: float
    poisson: float
    friction: float
    restitution: float
    density: float


@dataclass(frozen=True)
class Loading:
    """Packing and simple-shear loading.

    Exactly one of ``strain_rate`` [1/s] and ``inertial_number`` [-] is set
    (the other is ``None``); ``timestep_fraction`` is the DEM step as a
    fraction of the Rayleigh critical step.
    """

    normal_stress: float
    target_porosity: float
    shear_strain: float
    snapshot_strains: tuple[float, ...]
    strain_rate: float | None = None
    inertial_number: float | None = None
    timestep_fraction: float = 0.1


@dataclass(frozen=True)
class Analysis:
    """Unit cells, voxels and solver settings of the analysis stages."""

    cell_size_d50: float = 2.0
    cells_in_band: int = 9
    cells_in_host: int = 9
    voxels_per_d50: int = 12
    lbm_tol: float = 1e-6
    fem_refine: int = 1
    fem_bc: str = "no-flow"


@dataclass(frozen=True)
class RunSettings:
    """What to run: the stages and LIGGGHTS's MPI rank count."""

    stages: tuple[str, ...] = STAGE_NAMES
    dem_ranks: int = 1


@dataclass(frozen=True)
class Scene:
    """A whole scene; ``name`` is the file's stem, ``path`` where it was read."""

    specimen: Specimen
    material: Material
    loading: Loading
    analysis: Analysis = field(default_factory=Analysis)
    run: RunSettings = field(default_factory=RunSettings)
    name: str = "scene"
    path: str | None = None

    def content(self) -> dict[str, dict[str, Any]]:
        """The physical content of the scene as plain JSON-able dicts (no name or path)."""
        return {s: _jsonable(dataclasses.asdict(getattr(self, s))) for s in SECTIONS}

    def content_hash(self) -> str:
        """SHA-256 of :meth:`content`: equal for scenes that describe the same run."""
        return hash_json(self.content())

    def specimen_size(self) -> tuple[float, float, float]:
        """Box lengths [m] of the specimen at the target porosity."""
        volume = self.specimen.solid_volume() / (1.0 - self.loading.target_porosity)
        ax, ay, az = self.specimen.aspect
        scale = (volume / (ax * ay * az)) ** (1.0 / 3.0)
        return (ax * scale, ay * scale, az * scale)

    def cell_size(self) -> float:
        """Edge length of a unit cell [m]."""
        return self.analysis.cell_size_d50 * self.specimen.d50


def hash_json(obj: Any) -> str:
    """SHA-256 hex digest of the canonical JSON of ``obj``."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


# --------------------------------------------------------------------------- schema

_Check = Callable[[Any], str | None]  # returns None when fine, else "what is allowed"


@dataclass(frozen=True)
class _Key:
    kind: str  # "int", "float", "str", "float_list", "str_list", "float3"
    check: _Check | None = None
    hint: str = ""
    required: bool = False


def _positive(v: float) -> str | None:
    return None if v > 0 else "a value > 0"


def _non_negative(v: float) -> str | None:
    return None if v >= 0 else "a value >= 0"


def _open_interval(lo: float, hi: float) -> _Check:
    return lambda v: None if lo < v < hi else f"a value in the open interval ({lo}, {hi})"


def _at_least(lo: float) -> _Check:
    return lambda v: None if v >= lo else f"a value >= {lo}"


def _one_of(options: tuple[str, ...]) -> _Check:
    return lambda v: None if v in options else "one of " + ", ".join(repr(o) for o in options)


def _all_positive(v: tuple[float, ...]) -> str | None:
    return None if all(x > 0 for x in v) else "three values > 0"


def _stages(v: tuple[str, ...]) -> str | None:
    bad = [s for s in v if s not in STAGE_NAMES]
    if bad:
        return f"stage names from {', '.join(STAGE_NAMES)} (unknown: {', '.join(bad)})"
    if not v:
        return "at least one stage"
    return None


SCHEMA: dict[str, dict[str, _Key]] = {
    "specimen": {
        "grains": _Key("int", _at_least(2), "a specimen needs at least 2 grains; tiny.toml uses 1500",
                       required=True),
        "d50": _Key("float", _positive, "median grain diameter in metres, e.g. 0.01 for 10 mm",
                    required=True),
        "cu": _Key("float", _at_least(1.0), "Cu = d60/d10 >= 1; the paper's sand has 1.4"),
        "seed": _Key("int", _non_negative, "any non-negative integer"),
        "aspect": _Key("float3", _all_positive, "relative box lengths [x, y, z], e.g. [1, 1, 1]"),
        "radius_classes": _Key("int", _at_least(1), "LIGGGHTS needs discrete radii; 5 or more is smooth"),
    },
    "material": {
        "youngs_modulus": _Key("float", _positive, "Young's modulus in Pa, e.g. 7e7 (softened quartz)",
                               required=True),
        "poisson": _Key("float", _open_interval(-1.0, 0.5), "quartz has 0.25", required=True),
        "friction": _Key("float", _non_negative, "Coulomb coefficient; sand is 0.3-0.6", required=True),
        "restitution": _Key("float", lambda v: None if 0 < v <= 1 else "a value in (0, 1]",
                            "coefficient of restitution; 0.5 damps well", required=True),
        "density": _Key("float", _positive, "grain density in kg/m3, quartz 2650", required=True),
    },
    "loading": {
        "normal_stress": _Key("float", _positive, "confining normal stress in Pa, e.g. 1e5",
                              required=True),
        "target_porosity": _Key("float", _open_interval(0.25, 0.5),
                                "random dense packings of spheres lie near 0.34-0.40; the paper has 0.337",
                                required=True),
        "shear_strain": _Key("float", _open_interval(0.0, 1.0), "engineering shear strain, 0.12 = 12 %",
                             required=True),
        "strain_rate": _Key("float", _positive, "shear rate in 1/s; give it or inertial_number"),
        "inertial_number": _Key("float", _open_interval(0.0, 1.0),
                                "I = rate d50 sqrt(rho/sigma_n); <= 1e-3 is quasi-static"),
        "snapshot_strains": _Key("float_list", None, "increasing shear strains, e.g. [0.0, 0.06, 0.12]"),
        "timestep_fraction": _Key("float", lambda v: None if 0 < v <= 0.2 else "a value in (0, 0.2]",
                                  "fraction of the Rayleigh critical step; above 0.2 the explicit "
                                  "Hertz integration is not reliably stable"),
    },
    "analysis": {
        "cell_size_d50": _Key("float", _positive, "unit-cell edge in grain diameters, e.g. 2"),
        "cells_in_band": _Key("int", _non_negative, "the paper uses 9"),
        "cells_in_host": _Key("int", _non_negative, "the paper uses 9"),
        "voxels_per_d50": _Key("int", _at_least(4), "below 4 voxels per diameter throats vanish; 12 is accurate"),
        "lbm_tol": _Key("float", _open_interval(0.0, 1.0), "relative change of mean velocity, e.g. 1e-6"),
        "fem_refine": _Key("int", _at_least(1), "finite elements per unit cell per direction"),
        "fem_bc": _Key("str", _one_of(FEM_BOUNDARY_CONDITIONS), "no-flow gives the diagonal, linear the full tensor"),
    },
    "run": {
        "stages": _Key("str_list", _stages, "e.g. [\"dem\"] or all: " + str(list(STAGE_NAMES))),
        "dem_ranks": _Key("int", _at_least(1), "MPI ranks for LIGGGHTS, e.g. 2"),
    },
}
SECTIONS = tuple(SCHEMA)


def _suggest(name: str, options: list[str]) -> str:
    close = difflib.get_close_matches(name, options, n=1, cutoff=0.5)
    if close:
        return f"did you mean '{close[0]}'?"
    return "allowed: " + ", ".join(options)


def _coerce(where: str, value: Any, key: _Key) -> Any:
    """Check the TOML value's type and convert it (int -> float where a float is wanted)."""

    def wrong(expected: str) -> SceneError:
        return SceneError(f"{where} = {value!r}: wrong type {type(value).__name__}, expected {expected}. "
                          f"Hint: {key.hint}")

    def number(v: Any, integer: bool) -> Any:
        if isinstance(v, bool):
            raise wrong("an integer" if integer else "a number")
        if integer:
            if isinstance(v, int):
                return v
            raise wrong("an integer")
        if isinstance(v, (int, float)):
            if not math.isfinite(v):
                raise SceneError(f"{where} = {v!r}: must be finite. Hint: {key.hint}")
            return float(v)
        raise wrong("a number")

    if key.kind == "int":
        return number(value, True)
    if key.kind == "float":
        return number(value, False)
    if key.kind == "str":
        if not isinstance(value, str):
            raise wrong("a string")
        return value
    if not isinstance(value, list):
        raise wrong("a list")
    if key.kind == "str_list":
        if not all(isinstance(v, str) for v in value):
            raise wrong("a list of strings")
        return tuple(value)
    items = tuple(number(v, False) for v in value)
    if key.kind == "float3" and len(items) != 3:
        raise SceneError(f"{where} = {value!r}: needs exactly 3 numbers. Hint: {key.hint}")
    return items


def _parse_section(section: str, table: Any) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise SceneError(f"[{section}] is a {type(table).__name__}, expected a table. "
                         f"Hint: write it as a '[{section}]' header followed by key = value lines")
    schema = SCHEMA[section]
    values: dict[str, Any] = {}
    for name, raw in table.items():
        where = f"{section}.{name}"
        if raw is None:  # absent (TOML has no null; Scene.content() writes None for unset keys)
            continue
        if name not in schema:
            raise SceneError(f"{where}: unknown key in [{section}]; {_suggest(name, list(schema))}")
        key = schema[name]
        value = _coerce(where, raw, key)
        if key.check is not None:
            problem = key.check(value)
            if problem is not None:
                raise SceneError(f"{where} = {raw!r}: must be {problem}. Hint: {key.hint}")
        values[name] = value
    for name, key in schema.items():
        if key.required and name not in values:
            raise SceneError(f"{section}.{name} is missing: required key. Hint: {key.hint}")
    return values


def from_dict(data: dict[str, Any], name: str = "scene", path: str | None = None) -> Scene:
    """Validate a parsed TOML document and build the :class:`Scene`.

    Raises
    ------
    SceneError
        For the first problem found, with a one-line message.
    """
    for section in data:
        if section not in SCHEMA:
            raise SceneError(f"[{section}]: unknown section; {_suggest(section, list(SCHEMA))}")
    for section in ("specimen", "material", "loading"):
        if section not in data:
            raise SceneError(f"[{section}] is missing: required section. "
                             f"Hint: copy it from scenes/tiny.toml")
    v = {s: _parse_section(s, data.get(s, {})) for s in SCHEMA}

    loading = v["loading"]
    if "strain_rate" in loading and "inertial_number" in loading:
        raise SceneError(f"loading.strain_rate = {loading['strain_rate']!r} and loading.inertial_number = "
                         f"{loading['inertial_number']!r}: give only one. Hint: the inertial number "
                         "I = rate d50 sqrt(rho/sigma_n) fixes the rate")
    if "strain_rate" not in loading and "inertial_number" not in loading:
        loading["inertial_number"] = 1e-3
    gamma = loading["shear_strain"]
    snaps = loading.get("snapshot_strains")
    if snaps is None:
        steps = int(math.floor(gamma / 0.02 + 1e-9))
        snaps = tuple(round(0.02 * i, 10) for i in range(steps + 1))
        if snaps[-1] < gamma:
            snaps = snaps + (gamma,)
    if not snaps:
        raise SceneError("loading.snapshot_strains = []: must hold at least one strain. "
                         "Hint: e.g. [0.0, 0.06, 0.12]")
    for a, b in zip(snaps, snaps[1:]):
        if not b > a:
            raise SceneError(f"loading.snapshot_strains = {list(snaps)!r}: must be strictly increasing "
                             f"({b!r} follows {a!r}). Hint: e.g. [0.0, 0.06, 0.12]")
    if snaps[0] < 0:
        raise SceneError(f"loading.snapshot_strains = {list(snaps)!r}: must be >= 0. "
                         "Hint: strain 0 is the packing before shear")
    if snaps[-1] > gamma + 1e-12:
        raise SceneError(f"loading.snapshot_strains = {list(snaps)!r}: {snaps[-1]!r} is beyond "
                         f"loading.shear_strain = {gamma!r}. Hint: raise shear_strain or drop the snapshot")
    loading["snapshot_strains"] = tuple(snaps)

    scene = Scene(
        specimen=Specimen(**v["specimen"]),
        material=Material(**v["material"]),
        loading=Loading(**loading),
        analysis=Analysis(**v["analysis"]),
        run=RunSettings(**v["run"]),
        name=name,
        path=path,
    )
    _check_cells_fit(scene)
    return scene


def _check_cells_fit(scene: Scene) -> None:
    size = scene.specimen_size()
    cell = scene.cell_size()
    if cell >= min(size):
        raise SceneError(
            f"analysis.cell_size_d50 = {scene.analysis.cell_size_d50!r}: a unit cell of {cell:.4g} m is not "
            f"smaller than the specimen ({size[0]:.4g} x {size[1]:.4g} x {size[2]:.4g} m from "
            f"{scene.specimen.grains} grains at porosity {scene.loading.target_porosity}). "
            "Hint: lower cell_size_d50 or raise specimen.grains")


def load(path: str | Path) -> Scene:
    """Read and validate a scene file.

    Parameters
    ----------
    path : str or Path
        A TOML scene file.

    Returns
    -------
    Scene

    Raises
    ------
    SceneError
        Missing or unreadable file, invalid TOML (with its line number), unknown
        section or key (with the closest name), wrong type or a value out of range.
    """
    p = Path(path)
    if not p.is_file():
        presets = sorted(q.name for q in (Path(__file__).parent.parent / "scenes").glob("*.toml"))
        hint = f"presets in scenes/: {', '.join(presets)}" if presets else "give the path of a .toml file"
        raise SceneError(f"scene file '{path}' not found. Hint: {hint}")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"scene file '{path}' cannot be read: {exc}. Hint: is it a UTF-8 text file?") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"scene file '{path}' is not valid TOML: {exc}. "
                         "Hint: strings need quotes, lists brackets, one key per line") from None
    return from_dict(data, name=p.stem, path=str(p.resolve()))
