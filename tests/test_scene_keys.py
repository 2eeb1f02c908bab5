"""Stage declarations against the scene schema: a changed key reruns exactly the stages that
declare it and those downstream of them, and a stage cannot read a key it does not declare."""

import ast
import copy
import inspect
import json
import sys
import textwrap
from pathlib import Path

import pytest

from multiscale import pipeline, scene
from multiscale.errors import DeclarationError, StageFailed, UndeclaredSceneKey
from multiscale.registry import STAGES
from multiscale.scene import SCHEMA, STAGE_NAMES
from multiscale.stagedef import DeclaredScene, Stage, key_covers

from conftest import ROOT

SCENES = ("tiny", "from_dump", "rock_image")
#: Keys that cannot change alone: another source kind needs other keys, and changes which stages
#: apply (tests/test_pipeline.py::test_stages_a_scene_does_not_need_are_left_out).
NOT_ALONE = {"source.kind"}
STRINGS = {"analysis.lbm_precision": ("float32", "float64"), "analysis.lbm_walls": scene.LBM_WALLS,
           "analysis.fem_bc": scene.FEM_BOUNDARY_CONDITIONS, "source.dtype": scene.RAW_DTYPES,
           "source.byte_order": ("little", "big"),
           "source.solid": ("above", "below"), "run.fidelity": tuple(scene.FIDELITY)}
#: Setting one of these unsets the other (the schema wants exactly one).
EXCLUSIVE = {"loading.strain_rate": "inertial_number", "loading.inertial_number": "strain_rate"}


def _numbers(value, integer):
    if value is None:
        return [1, 2, 3, 8, 16] if integer else [0.05, 0.5, 1e-3, 2e-3, 1.5]
    if integer:
        return [value + 1, value - 1, value * 2, value + 10]
    return [value * 1.05, value * 0.95, value * 1.5, value * 0.5, value + 0.01]


def candidates(base: scene.Scene, key: str) -> list:
    """Values to try for ``key`` (the first that validates and changes the scene is used)."""
    section, name = key.split(".")
    kind = SCHEMA[section][name].kind
    value = getattr(getattr(base, section), name)
    if key in STRINGS:
        return [v for v in STRINGS[key] if v != value]
    if kind in ("int", "float"):
        return _numbers(value, kind == "int")
    if kind == "str":  # a file: the same one, named by its absolute path
        return [str(base.resolve(value))] if value else []
    if kind == "float3":
        return [[value[0] * 1.1, value[1], value[2]]]
    if kind == "int_list":
        # source.shape (the same byte count when a .raw file is given); source.timesteps of a two-dump scene
        same_size = [[value[0] * 2, value[1], value[2] // 2]] if len(value) == 3 and value[2] % 2 == 0 else []
        return same_size + [[16, 16, 16], [0, 0]]
    if kind == "float_list":
        return [list(value[:-1]), [v * 0.9 for v in value]] if value else [[0.0, 0.1]]
    return [list(value[:-1]), list(reversed(value)), []] if value else []  # str_list


def _data(sc: scene.Scene) -> dict:
    return {s: copy.deepcopy(v) for s, v in sc.content().items() if s in SCHEMA and v is not None}


def mutate(base: scene.Scene, key: str) -> scene.Scene | None:
    """``base`` with ``key`` changed to the first candidate the schema accepts; None if none is."""
    section, name = key.split(".")
    for value in candidates(base, key):
        data = _data(base)
        data.setdefault(section, {})[name] = value
        if key in EXCLUSIVE:
            data[section][EXCLUSIVE[key]] = None
        try:
            changed = scene.from_dict(data, name=base.name, path=base.path)
        except scene.SceneError:
            continue
        if changed_keys(base, changed):
            return changed
    return None


def _flat(content: dict) -> dict:
    out = {}
    for section, values in content.items():
        if section not in SCHEMA:  # the source files' digests: part of [source]
            out[f"source.{section}"] = json.dumps(values, sort_keys=True)
        elif values is not None:
            out.update({f"{section}.{k}": json.dumps(v) for k, v in values.items()})
    return out


def changed_keys(a: scene.Scene, b: scene.Scene) -> set[str]:
    fa, fb = _flat(a.content()), _flat(b.content())
    return {k for k in set(fa) | set(fb) if fa.get(k) != fb.get(k)}


def expected_reruns(base: scene.Scene, changed: set[str]) -> set[str]:
    """The stages declaring a changed key, and every stage reading one of those (further down)."""
    rerun = set()
    for stage in STAGES:
        if not stage.applies(base):
            continue
        direct = any(key_covers(d, c) or d == c.split(".")[0] for d in stage.keys for c in changed)
        if direct or rerun & set(stage.requires + stage.optional):
            rerun.add(stage.name)
    return rerun


def fake_finished_run(base: scene.Scene, out) -> dict:
    """A run directory in which every stage of ``base`` finished (empty stage folders)."""
    records = {}
    for step in pipeline.plan(base, out, stages=list(STAGE_NAMES)):
        (out / step.name).mkdir(parents=True)
        records[step.name] = {"input_hash": step.input_hash}
    return records


def adopt(out, sc: scene.Scene, records: dict) -> None:
    """Give the finished run directory to ``sc`` (as a forced run would), keeping the stage records."""
    (out / "manifest.json").write_text(json.dumps({
        "scene": {"name": sc.name, "path": sc.path, "hash": sc.content_hash()}, "scene_content": sc.content(),
        "stages": records}))


def raw_image_scene(folder) -> Path:
    """rock_image with its image as a .raw file, the one kind of image that reads shape, dtype and byte_order."""
    from multiscale.voxel.image import read_image

    read_image(ROOT / "scenes" / "data" / "rock.tif").tofile(folder / "rock.raw")
    text = (ROOT / "scenes" / "rock_image.toml").read_text().replace(
        'path = "data/rock.tif"', f'path = "{folder / "rock.raw"}"\nshape = [64, 64, 64]')
    (folder / "rock_raw.toml").write_text(text)
    return folder / "rock_raw.toml"


def test_a_changed_key_reruns_exactly_its_stages_and_their_downstream(tmp_path):
    covered, checked = set(), []
    paths = {name: ROOT / "scenes" / f"{name}.toml" for name in SCENES} | {"rock_raw": raw_image_scene(tmp_path)}
    for name, path in paths.items():
        base = scene.load(path)
        out = tmp_path / name
        records = fake_finished_run(base, out)
        adopt(out, base, records)
        assert all(s.action == "skip" for s in pipeline.plan(base, out, stages=list(STAGE_NAMES)))
        for section, keys in SCHEMA.items():
            if getattr(base, section) is None:  # e.g. no [specimen] for a dump
                continue
            for key in (f"{section}.{k}" for k in keys):
                changed = mutate(base, key)
                if changed is None:
                    continue
                adopt(out, changed, records)
                ran = {s.name for s in pipeline.plan(changed, out, stages=list(STAGE_NAMES)) if s.action == "run"}
                diff = changed_keys(base, changed)
                assert ran == expected_reruns(base, diff), f"{name}: {key} changed {sorted(diff)}"
                covered.add(key)
                checked.append((name, key, tuple(sorted(ran))))
    every = {f"{s}.{k}" for s, keys in SCHEMA.items() for k in keys}
    assert every - NOT_ALONE <= covered, f"keys never changed: {sorted(every - NOT_ALONE - covered)}"
    # the declarations are not empty: the DEM's keys rerun everything, an LBM key only lbm, upscale, report
    assert ("tiny", "material.friction", tuple(sorted(STAGE_NAMES))) in checked
    assert ("tiny", "analysis.lbm_tol", ("lbm", "report", "upscale")) in checked
    assert ("tiny", "run.stages", ()) in checked


def test_every_declaration_names_schema_keys_and_upstream_keys_that_are_declared_above():
    pipeline.check_registry(STAGES)
    bad_key = Stage("x", (), ("analysis.lbm_tolerance",), lambda ctx: {})
    with pytest.raises(DeclarationError, match="'analysis.lbm_tolerance', which the scene schema does not have"):
        pipeline.check_registry(STAGES + (bad_key,))
    uncovered = Stage("x", ("lbm",), (), lambda ctx: {}, upstream_keys=("analysis.fem_bc",))
    with pytest.raises(DeclarationError, match="upstream_keys.*no stage it requires .*declares it"):
        pipeline.check_registry(STAGES + (uncovered,))


def test_the_scene_view_lets_a_stage_read_only_what_it_declares():
    tiny = scene.load(ROOT / "scenes" / "tiny.toml")
    view = DeclaredScene(tiny, ("analysis.lbm_tol", "specimen"), "x")
    assert view.analysis.lbm_tol == tiny.analysis.lbm_tol and view.specimen.grading() == tiny.specimen.grading()
    assert view.seed == tiny.seed and view.content_hash() == tiny.content_hash()  # property; identity
    with pytest.raises(UndeclaredSceneKey, match="stage 'x' read scene key analysis.lbm_walls"):
        view.analysis.lbm_walls
    with pytest.raises(UndeclaredSceneKey, match="read scene key loading.target_porosity"):
        view.specimen_size()  # a method of the scene reads through the view too
    with pytest.raises(UndeclaredSceneKey, match="whole scene"):
        view.content()


def test_a_stage_reading_an_undeclared_key_fails_and_names_it(tmp_path):
    tiny = scene.load(ROOT / "scenes" / "tiny.toml")
    sneaky = (Stage("a", (), ("analysis.lbm_tol",), lambda ctx: {"walls": ctx.scene.analysis.lbm_walls}),)
    with pytest.raises(StageFailed, match="stage 'a' failed: UndeclaredSceneKey: .* analysis.lbm_walls"):
        pipeline.run(tiny, tmp_path / "run", stages=["a"], registry=sneaky)


@pytest.mark.parametrize("name", ["from_dump", "rock_image"])
def test_the_real_stages_read_only_declared_keys(name, tmp_path):
    """The dem (dump import) and cells stages run under the engine's scene view: an undeclared read fails."""
    sc = scene.load(ROOT / "scenes" / f"{name}.toml")
    report = pipeline.run(sc, tmp_path / "run", stages=["cells"])
    assert all(r["action"] == "run" for r in report.values()) and "cells" in report


#: Keys that the scene's own properties and helpers read (``scene.seed`` reads ``specimen.seed`` ...).
HELPERS = {"seed": {"specimen.seed"}, "d50": {"specimen.d50", "source.d50", "source.grain_size", "source.kind"},
           "cell_size": {"analysis.cell_size_d50"}, "specimen_size": {"specimen", "loading.target_porosity"},
           "source_files": {"source.particles", "source.contacts", "source.path"},
           "snapshot_strains": {"loading.snapshot_strains", "source.strains", "source.kind"}}


def scanned_keys(source: str) -> set[str]:
    """Scene keys a module's code reads, found statically: ``<...>.section.key``, ``alias.key`` after
    ``alias = <...>.section`` (tuple assignments too), and the scene helpers of :data:`HELPERS`."""
    tree = ast.parse(source)
    aliases: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign):
            pairs = []
            for target in node.targets:
                if isinstance(target, ast.Tuple) and isinstance(node.value, ast.Tuple):
                    pairs += zip(target.elts, node.value.elts)
                else:
                    pairs.append((target, node.value))
            for target, value in pairs:
                if isinstance(target, ast.Name) and isinstance(value, ast.Attribute) and value.attr in SCHEMA:
                    aliases[target.id] = value.attr
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            value = node.value
            section = value.attr if isinstance(value, ast.Attribute) else aliases.get(getattr(value, "id", None))
            if section in SCHEMA and node.attr in SCHEMA[section]:
                found.add(f"{section}.{node.attr}")
            if node.attr in HELPERS and "scene" in ast.unparse(value):
                found |= HELPERS[node.attr]
        elif isinstance(node, ast.Call) and getattr(node.func, "id", None) in HELPERS:
            found |= HELPERS[node.func.id]
    return found


def test_the_scan_finds_reads_of_every_form():
    code = textwrap.dedent("""
        a = scene.analysis
        spec, src = scene.specimen, scene.source
        x = a.lbm_walls + ctx.scene.loading.shear_strain + spec.cu + src.band_center + scene.seed
        y = snapshot_strains(scene)
    """)
    assert scanned_keys(code) == {"analysis.lbm_walls", "loading.shear_strain", "specimen.cu", "source.band_center",
                                  "specimen.seed", "loading.snapshot_strains", "source.strains", "source.kind"}


@pytest.mark.parametrize("stage", STAGES, ids=[s.name for s in STAGES])
def test_every_key_a_stage_module_reads_is_declared(stage):
    """The static half of the check (the engine's scene view is the dynamic half, in every run)."""
    module = sys.modules[stage.function.__module__]
    source = open(module.__file__).read()
    if stage.precheck is not None:  # it reads the whole scene only to refuse it before the run (Stage.precheck)
        source = source.replace(inspect.getsource(stage.precheck), "")
    read = scanned_keys(source)
    declared = stage.keys + stage.upstream_keys
    undeclared = {k for k in read if not any(key_covers(d, k) or d == k for d in declared)}
    # kind-specific reads of the scene's helpers that this stage's scenes never reach (d50 of a dump
    # or image where the stage declares the DEM's, and vice versa) are allowed when one branch is declared
    for helper in ("d50", "snapshot_strains", "source_files", "seed"):
        keys = HELPERS[helper]
        if keys & read and any(any(key_covers(d, k) or d == k for d in declared) for k in keys):
            undeclared -= keys
    assert not undeclared, f"stage '{stage.name}' reads {sorted(undeclared)} without declaring them"


def test_every_source_key_belongs_to_the_kind_whose_stage_reads_it():
    """scene.SOURCE_KEYS (from_dict refuses a [source] key of another kind) against the static reads of
    the dump import (the dem stage) and of the image's cells (the cells stage): every key has one kind."""
    from multiscale.dem import stage as dem_stage
    from multiscale.voxel import stage as voxel_stage

    def reads(module) -> set[str]:
        return {k.split(".")[1] for k in scanned_keys(open(module.__file__).read()) if k.startswith("source.")}

    kinds = scene.SOURCE_KEYS
    listed = [k for keys in kinds.values() for k in keys]
    assert sorted(listed) == sorted(set(SCHEMA["source"]) - {"kind"}) and len(listed) == len(set(listed))
    assert kinds["dem"] == () and set(kinds["dump"]) <= reads(dem_stage) and set(kinds["image"]) <= reads(voxel_stage)


def test_the_scene_view_pickles_as_a_view():
    import pickle

    tiny = scene.load(ROOT / "scenes" / "tiny.toml")
    view = pickle.loads(pickle.dumps(DeclaredScene(tiny, ("analysis",), "x")))
    assert view.analysis.lbm_walls == tiny.analysis.lbm_walls and pickle.loads(pickle.dumps(view.analysis)).fem_bc
    with pytest.raises(UndeclaredSceneKey):
        view.specimen.grains
    with pytest.raises(UndeclaredSceneKey):  # not an AttributeError: getattr(..., default) cannot hide it
        getattr(view.specimen, "grains", None)
