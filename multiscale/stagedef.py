"""What a stage declares, and the view of the scene it is given.

Each stage module ends with one :class:`Stage` declaration next to the code that reads the scene:
its name, the stages whose output it reads, the scene keys its output depends on, whether all
MPI ranks call it, its version and its function ``run(ctx) -> dict``. The engine
(:mod:`multiscale.pipeline`) hashes the declared keys into the stage's input hash, and hands the
function a :class:`DeclaredScene`: reading a key the declaration does not list raises
:class:`~multiscale.errors.UndeclaredSceneKey` at once, so a key added to the code and forgotten
in the declaration fails every test that runs the stage instead of silently reusing a stale result.

A key is written ``"section.key"`` (``"analysis.lbm_tol"``) or ``"section"`` for a whole section
(``"source"`` also stamps the files it names).
"""

from __future__ import annotations

import inspect
import types
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from multiscale import __version__
from multiscale.errors import UndeclaredSceneKey
from multiscale.scene import SCHEMA, Scene

__all__ = ["Stage", "StageContext", "DeclaredScene", "settings", "key_covers", "IDENTITY"]

#: Scene attributes that name the run rather than describe it: any stage may read them.
IDENTITY = ("name", "path", "content_hash")


def _always(scene: Scene) -> bool:
    """The default :attr:`Stage.applies`: every scene needs the stage.

    Parameters
    ----------
    scene : Scene
        The run's scene (not read).

    Returns
    -------
    bool
        Always ``True``.
    """
    return True


@dataclass(frozen=True)
class StageContext:
    """What a stage function receives.

    Attributes
    ----------
    scene : DeclaredScene
        The scene, readable only through the stage's declared keys.
    work_dir : Path
        Empty folder to write this stage's output into (renamed into place on success).
    inputs : Mapping[str, Path]
        Output folders of the stages it reads (read them with :mod:`multiscale.rundir`).
    comm : mpi4py.MPI.Comm
    manifest : Mapping or None
        The run's manifest as this run wrote it before the stage started (timings of earlier stages).
    """

    scene: Any
    work_dir: Path
    inputs: Mapping[str, Path]
    comm: Any
    manifest: Mapping | None = None


@dataclass(frozen=True)
class Stage:
    """One pipeline stage, as its module declares it.

    Attributes
    ----------
    name : str
    requires : tuple of str
        Stages whose output it reads (those that apply to the scene).
    keys : tuple of str
        Scene keys its output depends on (``"section.key"`` or a whole ``"section"``): hashed into
        its input hash, and readable by its function.
    function : callable or None
        ``StageContext -> dict`` (a JSON-able summary); ``None`` while not built.
    collective : bool
        ``True``: every MPI rank calls ``function`` (it spreads its own work); ``False``: rank 0
        calls it and the engine hands its summary (or its error) to every rank.
    version : str
        Version of the output format and method, part of the input hash: bump it when the same
        inputs would give different output.
    upstream_keys : tuple of str
        Keys it reads that a stage it requires (directly or further up) declares: their change
        reaches it through that stage's hash, so they are not hashed again.
    optional : tuple of str
        Stages it also reads when they run with it or finished earlier and are still valid.
    applies : callable
        ``Scene -> bool``: whether the scene needs this stage at all (an image needs no DEM).
    pending : str
        What is missing, said when ``function`` is ``None``.
    precheck : callable or None
        ``Scene -> None``, run by the engine before the first stage of a run that will run this one:
        raises (one line) for a scene this stage would refuse only after the stages before it had
        run (hours, for the paper scene). It reads the whole scene: it refuses, it computes nothing.
    """

    name: str
    requires: tuple[str, ...]
    keys: tuple[str, ...]
    function: Callable[[StageContext], dict] | None
    collective: bool = False
    version: str = __version__
    upstream_keys: tuple[str, ...] = ()
    optional: tuple[str, ...] = ()
    applies: Callable[[Scene], bool] = field(default=_always)
    pending: str = ""
    precheck: Callable[[Scene], None] | None = None


def settings(keys: tuple[str, ...], scene: Scene) -> dict:
    """The part of ``scene`` that ``keys`` name, in the layout hashed into a stage's input hash.

    A whole section is its :meth:`Scene.content` dict (``"source"`` adds ``"source_files"``, the
    stamps of the files it reads); single keys are grouped under their section.

    Parameters
    ----------
    keys : tuple of str
        A stage's declared keys (``"section"`` or ``"section.key"``).
    scene : Scene
        The run's scene.

    Returns
    -------
    dict
        Section name -> its content dict (whole sections) or the dict of the named keys, plus
        ``"source_files"`` (the :meth:`Scene.source_stamps`) when the whole ``source`` is declared.

    Raises
    ------
    KeyError
        A key names no section or key of :meth:`Scene.content`.

    Examples
    --------
    >>> s = Scene(None, None, None)                  # the defaults: analysis.lbm_tol = 1e-6
    >>> settings(("analysis.lbm_tol", "run.dem_ranks"), s)
    {'analysis': {'lbm_tol': 1e-06}, 'run': {'dem_ranks': 1}}
    """
    content = scene.content()
    out: dict = {}
    for key in keys:
        section, _, name = key.partition(".")
        if not name:
            out[section] = content[section]
            if section == "source":
                out["source_files"] = scene.source_stamps()
    for key in keys:
        section, _, name = key.partition(".")
        if name:
            out.setdefault(section, {})[name] = content[section][name]
    return out


def key_covers(declared: str, key: str) -> bool:
    """Whether the declared entry (a section or ``section.key``) includes ``key`` (``section.key``).

    Parameters
    ----------
    declared : str
        A declared entry: a whole section (``"analysis"``) or one key (``"analysis.lbm_tol"``).
    key : str
        The key read, ``"section.key"``.

    Returns
    -------
    bool
        ``True`` when ``declared`` is ``key`` itself or the section ``key`` lies in.

    Examples
    --------
    >>> key_covers("analysis.lbm_tol", "analysis.lbm_tol"), key_covers("analysis", "analysisx.lbm_tol")
    (True, False)
    >>> key_covers("analysis", "analysis.lbm_tol"), key_covers("analysis.lbm_tol", "analysis.lbm_walls")
    (True, False)
    """
    return declared == key or key.startswith(declared + ".") and "." not in declared


def _check_field(section: str, name: str, allowed: frozenset[str], stage: str) -> None:
    key = f"{section}.{name}"
    if section not in allowed and key not in allowed:
        raise UndeclaredSceneKey(
            f"stage '{stage}' read scene key {key} that its declaration does not list, so a change of it would "
            f"reuse a stale result. Hint: add '{key}' to the stage's keys (or upstream_keys) in its module")


class _SectionView:
    """One section of the scene, readable through the declared keys (methods run on the view)."""

    __slots__ = ("_section", "_value", "_allowed", "_stage")

    def __init__(self, section: str, value: Any, allowed: frozenset[str], stage: str):
        object.__setattr__(self, "_section", section)
        object.__setattr__(self, "_value", value)
        object.__setattr__(self, "_allowed", allowed)
        object.__setattr__(self, "_stage", stage)

    def __getattr__(self, name: str) -> Any:
        section, value = object.__getattribute__(self, "_section"), object.__getattribute__(self, "_value")
        if name in SCHEMA[section] or name in getattr(type(value), "__dataclass_fields__", {}):
            _check_field(section, name, object.__getattribute__(self, "_allowed"),
                         object.__getattribute__(self, "_stage"))
            return getattr(value, name)
        return _bound(type(value), name, self)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"the scene is read-only: cannot set {name}")

    def __reduce__(self):
        return (_SectionView, tuple(object.__getattribute__(self, k) for k in self.__slots__))


def _bound(cls: type, name: str, view: Any) -> Any:
    """A property or method of ``cls`` evaluated on ``view``, so what it reads is checked too."""
    attr = inspect.getattr_static(cls, name, None)
    if isinstance(attr, property):
        return attr.fget(view)
    if isinstance(attr, types.FunctionType):
        return types.MethodType(attr, view)
    raise AttributeError(f"{cls.__name__} has no attribute {name!r}")


class DeclaredScene:
    """A read-only view of a :class:`~multiscale.scene.Scene` for one stage.

    Sections, keys, properties (``seed``, ``d50``) and methods (``resolve``, ``cell_size``,
    ``specimen_size``) read as on the scene; a schema key outside ``allowed`` raises
    :class:`~multiscale.errors.UndeclaredSceneKey`. :data:`IDENTITY` attributes are always readable.

    Parameters
    ----------
    scene : Scene
    allowed : iterable of str
        Declared keys (``"section"`` or ``"section.key"``).
    stage : str
        The stage's name, for the message.
    """

    __slots__ = ("_scene", "_allowed", "_stage")

    def __init__(self, scene: Scene, allowed, stage: str):
        object.__setattr__(self, "_scene", scene)
        object.__setattr__(self, "_allowed", frozenset(allowed))
        object.__setattr__(self, "_stage", stage)

    def __getattr__(self, name: str) -> Any:
        scene = object.__getattribute__(self, "_scene")
        if name in IDENTITY:
            return getattr(scene, name)
        if name in SCHEMA:
            value = getattr(scene, name)
            return None if value is None else _SectionView(name, value, object.__getattribute__(self, "_allowed"),
                                                            object.__getattribute__(self, "_stage"))
        if name == "content":
            raise UndeclaredSceneKey(f"stage '{object.__getattribute__(self, '_stage')}' asked for the whole scene "
                                     "(Scene.content()). Hint: read the keys it needs, and declare them")
        return _bound(Scene, name, self)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"the scene is read-only: cannot set {name}")

    def __reduce__(self):  # sent to other MPI ranks as the same view
        return (DeclaredScene, tuple(object.__getattribute__(self, k) for k in self.__slots__))

    def __repr__(self) -> str:
        return f"DeclaredScene({object.__getattribute__(self, '_scene').name!r}, stage " \
               f"{object.__getattribute__(self, '_stage')!r})"
