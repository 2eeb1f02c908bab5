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
    "Source",
    "Scene",
    "load",
    "from_dict",
    "STAGE_NAMES",
]

#: Pipeline stages in execution order (names are used by ``--stages`` and ``run.stages``).
STAGE_NAMES = ("dem", "cells", "topology", "lbm", "upscale", "report")

FEM_BOUNDARY_CONDITIONS = ("no-flow", "linear")

#: Entry points: a DEM run, a LIGGGHTS dump the user made, or a 3-D image of a rock.
SOURCE_KINDS = ("dem", "dump", "image")

#: Fidelity presets (``run.fidelity``): values of the costly knobs, chosen from the measurements of
#: ``python3 -m multiscale tradeoff`` (README, "Fidelity presets"). A key the scene sets itself wins.
FIDELITY: dict[str, dict[str, dict[str, Any]]] = {
    "fast": {"analysis": {"voxels_per_d50": 8, "lbm_tol": 1e-4, "lbm_precision": "float32", "fem_refine": 1},
             "loading": {"timestep_fraction": 0.2}},
    "balanced": {"analysis": {"voxels_per_d50": 12, "lbm_tol": 1e-5, "lbm_precision": "float64", "fem_refine": 1},
                 "loading": {"timestep_fraction": 0.2}},
    "accurate": {"analysis": {"voxels_per_d50": 16, "lbm_tol": 1e-6, "lbm_precision": "float64", "fem_refine": 2},
                 "loading": {"timestep_fraction": 0.1}},
}

#: Image files the ``image`` entry point reads.
IMAGE_SUFFIXES = (".npy", ".raw", ".tif", ".tiff")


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
    lbm_precision: str = "float64"
    fem_refine: int = 1
    fem_bc: str = "no-flow"
    min_band_contrast: float = 1.5
    host_gap: float = 1.0
    platen_margin_d50: float = 3.0
    cheeger_samples: int = 200


@dataclass(frozen=True)
class Source:
    """Where the grains (or the pore image) come from.

    ``kind = "dem"`` runs LIGGGHTS from ``[specimen]``, ``[material]`` and ``[loading]``.
    ``kind = "dump"`` reads LIGGGHTS dumps the user made: ``particles`` (one dump per
    snapshot, with columns id, x, y, z, radius), optional ``contacts`` (``compute
    pair/gran/local`` dumps, needed for stress and the Cheeger constant), their shear
    ``strains``, and the band (``band_center``, ``band_thickness`` [m] along z).
    ``kind = "image"`` reads a 3-D image (``path``: .npy, .raw with ``shape`` and
    ``dtype``, or a TIFF stack), calls voxels with value above ``threshold`` solid
    (``solid = "above"``, or ``"below"``), and tiles it into cubic cells of
    ``cell_voxels`` voxels of ``voxel_size`` [m]. Relative paths are relative to the
    scene file.
    """

    kind: str = "dem"
    particles: tuple[str, ...] = ()
    contacts: tuple[str, ...] = ()
    strains: tuple[float, ...] = ()
    band_center: float | None = None
    band_thickness: float | None = None
    d50: float | None = None
    path: str | None = None
    shape: tuple[int, ...] = ()
    dtype: str = "uint8"
    threshold: float = 0.5
    solid: str = "above"
    voxel_size: float | None = None
    cell_voxels: int = 32
    max_cells: int | None = None
    grain_size: float | None = None


@dataclass(frozen=True)
class RunSettings:
    """What to run: the stages and LIGGGHTS's MPI rank count."""

    stages: tuple[str, ...] = STAGE_NAMES
    dem_ranks: int = 1
    fidelity: str | None = None


@dataclass(frozen=True)
class Scene:
    """A whole scene; ``name`` is the file's stem, ``path`` where it was read."""

    specimen: Specimen | None
    material: Material | None
    loading: Loading | None
    analysis: Analysis = field(default_factory=Analysis)
    run: RunSettings = field(default_factory=RunSettings)
    source: Source = field(default_factory=Source)
    name: str = "scene"
    path: str | None = None

    def content(self) -> dict[str, dict[str, Any] | None]:
        """The physical content of the scene as plain JSON-able dicts (no name or path);
        :func:`from_dict` reads it back. ``[source]`` lists only the keys that differ from
        their defaults."""
        out = {}
        for s in SECTIONS:
            value = getattr(self, s)
            out[s] = None if value is None else _jsonable(dataclasses.asdict(value))
        default = _jsonable(dataclasses.asdict(Source()))
        out["source"] = {k: v for k, v in out["source"].items() if k == "kind" or v != default[k]}
        return out

    def source_stamps(self) -> list[dict]:
        """Path, size and modification time of each file ``[source]`` reads: part of
        :meth:`content_hash` and of the stages' inputs, so an edited dump or image reruns them."""
        return [_file_stamp(f) for f in self.source_files()]

    def source_files(self) -> list[Path]:
        """The files ``[source]`` reads (absolute paths)."""
        src = self.source
        names = list(src.particles) + list(src.contacts) + ([src.path] if src.path else [])
        return [self.resolve(n) for n in names]

    def resolve(self, name: str) -> Path:
        """A path from the scene, relative to the scene file's folder."""
        p = Path(name)
        return p if p.is_absolute() or self.path is None else Path(self.path).parent / p

    @property
    def d50(self) -> float | None:
        """Median grain diameter [m] where the scene knows it (dem; dump with source.d50; image grain_size)."""
        if self.specimen is not None:
            return self.specimen.d50
        return self.source.d50 if self.source.kind == "dump" else self.source.grain_size

    def content_hash(self) -> str:
        """SHA-256 of :meth:`content` and :meth:`source_stamps`: equal for scenes that describe the same run."""
        return hash_json({**self.content(), "source_files": self.source_stamps()})

    def specimen_size(self) -> tuple[float, float, float]:
        """Box lengths [m] of the specimen at the target porosity."""
        volume = self.specimen.solid_volume() / (1.0 - self.loading.target_porosity)
        ax, ay, az = self.specimen.aspect
        scale = (volume / (ax * ay * az)) ** (1.0 / 3.0)
        return (ax * scale, ay * scale, az * scale)

    def cell_size(self, d50: float | None = None) -> float:
        """Edge length of a unit cell [m] (``d50`` where the scene does not know it, e.g. a dump)."""
        d50 = d50 if d50 is not None else self.d50
        if d50 is None:
            raise ValueError("cell_size: this scene does not give d50; pass the one measured from the grains")
        return self.analysis.cell_size_d50 * d50


def _file_stamp(path: Path) -> dict:
    try:
        st = path.stat()
        return {"path": str(path), "bytes": st.st_size, "mtime_ns": st.st_mtime_ns}
    except OSError:
        return {"path": str(path), "bytes": None, "mtime_ns": None}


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
        "lbm_precision": _Key("str", _one_of(("float32", "float64")), "float32 is faster, within 0.5 % of float64"),
        "fem_refine": _Key("int", _at_least(1), "finite elements per unit cell per direction"),
        "fem_bc": _Key("str", _one_of(FEM_BOUNDARY_CONDITIONS), "no-flow gives the diagonal, linear the full tensor"),
        "min_band_contrast": _Key("float", _at_least(1.0),
                                  "rotation peak / host level accepted as a band; 1 takes the peak of any profile"),
        "host_gap": _Key("float", _non_negative,
                         "gap between band edge and host cells, in band thicknesses (paper-like: 1; small "
                         "specimens: 0)"),
        "platen_margin_d50": _Key("float", _non_negative, "distance of host cells from the platens in d50, e.g. 3"),
        "cheeger_samples": _Key("int", _at_least(1), "boxes per size and side; the paper uses 200"),
    },
    "source": {
        "kind": _Key("str", _one_of(SOURCE_KINDS), "dem runs LIGGGHTS; dump reads your LIGGGHTS dumps; image a "
                     "3-D image"),
        "particles": _Key("str_list", None, "one LIGGGHTS particle dump per snapshot (id x y z radius ...)"),
        "contacts": _Key("str_list", None, "one compute pair/gran/local dump per snapshot, or none"),
        "strains": _Key("float_list", None, "the shear strain of each dump, e.g. [0.0, 0.12]"),
        "band_center": _Key("float", None, "z of the band's mid-plane [m]"),
        "band_thickness": _Key("float", _positive, "band thickness [m]"),
        "d50": _Key("float", _positive, "median grain diameter [m]; default: mass median of the dump"),
        "path": _Key("str", None, "image file: .npy, .raw (with shape and dtype) or .tif stack"),
        "shape": _Key("int_list", lambda v: None if len(v) == 3 and all(n > 0 for n in v) else "three counts > 0",
                      "voxels [nx, ny, nz] of a .raw file"),
        "dtype": _Key("str", _one_of(("uint8", "uint16", "int16", "int32", "float32", "float64", "bool")),
                      "element type of a .raw file"),
        "threshold": _Key("float", None, "grey value separating pore and solid"),
        "solid": _Key("str", _one_of(("above", "below")), "which side of the threshold is solid"),
        "voxel_size": _Key("float", _positive, "voxel edge of the image [m], e.g. 5e-6"),
        "cell_voxels": _Key("int", _at_least(8), "unit-cell edge in voxels; 8 or more"),
        "max_cells": _Key("int", _at_least(1), "analyse at most this many cells (spread over the image)"),
        "grain_size": _Key("float", _positive, "a grain diameter of the rock [m], to report k / d^2"),
    },
    "run": {
        "stages": _Key("str_list", _stages, "e.g. [\"dem\"] or all: " + str(list(STAGE_NAMES))),
        "dem_ranks": _Key("int", _at_least(1), "MPI ranks for LIGGGHTS, e.g. 2"),
        "fidelity": _Key("str", _one_of(tuple(FIDELITY)), "a preset of the costly knobs; keys you set win"),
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
    if key.kind == "int_list":
        return tuple(number(v, True) for v in value)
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
    data = {k: v for k, v in data.items() if v is not None}  # Scene.content() writes None for unused sections
    for section in data:
        if section not in SCHEMA:
            raise SceneError(f"[{section}]: unknown section; {_suggest(section, list(SCHEMA))}")
    source = _parse_section("source", data.get("source", {}))
    kind = source.get("kind", "dem")
    dem_sections = ("specimen", "material", "loading")
    for section in dem_sections:
        if kind == "dem" and section not in data:
            raise SceneError(f"[{section}] is missing: required section. "
                             f"Hint: copy it from scenes/tiny.toml")
        if kind != "dem" and section in data:
            raise SceneError(f"[{section}]: not used when source.kind = {kind!r} (no DEM runs). "
                             f"Hint: remove the section, or set source.kind = 'dem'")
    used = ("analysis", "run") + (dem_sections if kind == "dem" else ())
    v = {s: _parse_section(s, data.get(s, {})) for s in used}
    fidelity = v["run"].get("fidelity")
    for section, values in (FIDELITY[fidelity] if fidelity else {}).items():
        if section in v:
            for key, value in values.items():
                v[section].setdefault(key, value)  # keys the scene sets itself win
    scene = Scene(
        specimen=Specimen(**v["specimen"]) if kind == "dem" else None,
        material=Material(**v["material"]) if kind == "dem" else None,
        loading=_loading(v["loading"]) if kind == "dem" else None,
        analysis=Analysis(**v["analysis"]),
        run=RunSettings(**v["run"]),
        source=Source(**source),
        name=name,
        path=path,
    )
    if kind == "dem":
        _check_stiffness(scene)
        _check_cells_fit(scene)
    elif kind == "dump":
        _check_dump_source(scene)
    else:
        _check_image_source(scene)
    return scene


def _loading(loading: dict[str, Any]) -> Loading:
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
    _check_strains("loading.snapshot_strains", snaps)
    if snaps[-1] > gamma + 1e-12:
        raise SceneError(f"loading.snapshot_strains = {list(snaps)!r}: {snaps[-1]!r} is beyond "
                         f"loading.shear_strain = {gamma!r}. Hint: raise shear_strain or drop the snapshot")
    loading["snapshot_strains"] = tuple(snaps)
    return Loading(**loading)


def _check_strains(where: str, snaps: tuple) -> None:
    if not snaps:
        raise SceneError(f"{where} = []: must hold at least one strain. Hint: e.g. [0.0, 0.06, 0.12]")
    for a, b in zip(snaps, snaps[1:]):
        if not b > a:
            raise SceneError(f"{where} = {list(snaps)!r}: must be strictly increasing "
                             f"({b!r} follows {a!r}). Hint: e.g. [0.0, 0.06, 0.12]")
    if snaps[0] < 0:
        raise SceneError(f"{where} = {list(snaps)!r}: must be >= 0. Hint: strain 0 is the packing before shear")


def _check_files(scene: Scene, key: str, names: tuple) -> None:
    for name in names:
        if not scene.resolve(name).is_file():
            raise SceneError(f"source.{key}: file '{name}' not found (looked for {scene.resolve(name)}). "
                             "Hint: relative paths are relative to the scene file")


def _check_dump_source(scene: Scene) -> None:
    src = scene.source
    if not src.particles:
        raise SceneError("source.particles is missing: source.kind = 'dump' needs one particle dump per snapshot. "
                         "Hint: particles = [\"dump.sheared\"]")
    _check_files(scene, "particles", src.particles)
    _check_files(scene, "contacts", src.contacts)
    if src.contacts and len(src.contacts) != len(src.particles):
        raise SceneError(f"source.contacts: {len(src.contacts)} files for {len(src.particles)} particle dumps. "
                         "Hint: one contact dump per particle dump, or none")
    if len(src.strains) != len(src.particles):
        raise SceneError(f"source.strains = {list(src.strains)!r}: needs one shear strain per particle dump "
                         f"({len(src.particles)}). Hint: e.g. strains = [0.12]")
    _check_strains("source.strains", src.strains)
    for key in ("band_center", "band_thickness"):
        if getattr(src, key) is None:
            raise SceneError(f"source.{key} is missing: a dump has no accumulated rotations to find the band "
                             "from. Hint: read it off the rotation or velocity profile, in metres along z")


def _check_image_source(scene: Scene) -> None:
    src = scene.source
    if src.path is None:
        raise SceneError("source.path is missing: source.kind = 'image' needs an image file. "
                         "Hint: path = \"rock.npy\" (.npy, .raw or .tif stack)")
    suffix = Path(src.path).suffix.lower()
    if suffix not in IMAGE_SUFFIXES:
        raise SceneError(f"source.path = {src.path!r}: unknown image type {suffix!r}; allowed: "
                         f"{', '.join(IMAGE_SUFFIXES)}. Hint: convert it to .npy")
    _check_files(scene, "path", (src.path,))
    if suffix == ".raw" and not src.shape:
        raise SceneError(f"source.shape is missing: a .raw file ({src.path}) needs its voxel counts. "
                         "Hint: shape = [nx, ny, nz] and dtype = \"uint8\"")
    if src.voxel_size is None:
        raise SceneError("source.voxel_size is missing: the image's voxel edge in metres. Hint: e.g. 5e-6")


#: Smallest normal_stress / youngs_modulus: below it the Hertzian overlaps are ~1e-5 d50 and the
#: constant-stress servo cannot bring a compacted packing to the stress (tiny: 2e-4; quartz at 100 kPa: 1.4e-6).
MIN_STRESS_OVER_STIFFNESS = 1e-7


def _check_stiffness(scene: Scene) -> None:
    ratio = scene.loading.normal_stress / scene.material.youngs_modulus
    if ratio < MIN_STRESS_OVER_STIFFNESS:
        raise SceneError(f"loading.normal_stress = {scene.loading.normal_stress!r}: only {ratio:.2g} of "
                         f"material.youngs_modulus = {scene.material.youngs_modulus!r} (allowed >= "
                         f"{MIN_STRESS_OVER_STIFFNESS:g}); the grains would barely touch and the contacts vanish. "
                         "Hint: raise normal_stress or soften the grains (softened sand: E = 5e8 at 1e5 Pa)")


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
