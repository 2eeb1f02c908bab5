"""Where the shipped data lie: the LIGGGHTS decks (``dem_inputs/``) and the preset scenes (``scenes/``).

In the repository both folders sit at the top level, beside ``multiscale/``; an editable install
(``pip install -e .``) and ``PYTHONPATH=checkout`` import the package from the checkout and find
them there. A regular install (``pip install .``) copies them into the package as
``multiscale/dem_inputs`` and ``multiscale/scenes`` (``setup.py`` maps them). This module looks
inside the package first, then beside it.

Examples
--------
>>> (DECKS / "in.pack").is_file(), (SCENES / "tiny.toml").is_file()
(True, True)
"""

from __future__ import annotations

from pathlib import Path

from multiscale._paths import path_kind
from multiscale.errors import SceneError

__all__ = ["shipped_folder", "DECKS", "SCENES", "shipped_scenes", "find_scene"]

_PACKAGE = Path(__file__).resolve().parent


def shipped_folder(name: str) -> Path:
    """The folder ``name`` (``"dem_inputs"`` or ``"scenes"``) of this installation.

    Parameters
    ----------
    name : str
        Folder name as in the repository.

    Returns
    -------
    Path
        ``multiscale/<name>`` in a regular install, ``<checkout>/<name>`` otherwise (the installed
        location when neither exists, so that a missing file names where it was looked for).
    """
    inside, beside = _PACKAGE / name, _PACKAGE.parent / name
    return beside if not inside.is_dir() and beside.is_dir() else inside


#: The LIGGGHTS decks (in.pack, in.shear, settings.in).
DECKS = shipped_folder("dem_inputs")
#: The preset scenes (tiny, demo, paper, from_dump, rock_image) and their data (``data/``).
SCENES = shipped_folder("scenes")


def shipped_scenes() -> dict[str, Path]:
    """The preset scenes by name (file stem), sorted: ``{"demo": Path(.../demo.toml), ...}``.

    Returns
    -------
    dict of str to Path
        File stem -> ``*.toml`` file of :data:`SCENES`, in sorted order.

    Examples
    --------
    >>> scenes = shipped_scenes()
    >>> {"tiny", "demo", "paper"} <= set(scenes), scenes["tiny"].name
    (True, 'tiny.toml')
    """
    return {p.stem: p for p in sorted(SCENES.glob("*.toml"))}


def find_scene(name_or_path: str) -> Path:
    """A scene file: ``name_or_path`` itself when it is a file, else the preset of that name.

    ``tiny`` and ``tiny.toml`` name the preset ``scenes/tiny.toml`` wherever the command runs;
    a file of that name in the current folder wins.

    Parameters
    ----------
    name_or_path : str
        A path, or the name of a preset scene.

    Returns
    -------
    Path
        The path given when no preset has that name (:func:`multiscale.scene.load` says what is
        wrong with it, if anything).

    Raises
    ------
    SceneError
        An empty name.
    """
    if not name_or_path.strip():
        raise SceneError(f"scene file {name_or_path!r}: the name is empty. Hint: presets in scenes/: "
                         f"{', '.join(p.name for p in shipped_scenes().values())}, or the path of a .toml file")
    path = Path(name_or_path)
    stem = path.name[:-5] if path.name.endswith(".toml") else path.name
    presets = shipped_scenes()
    if path.parent != Path(".") or stem not in presets:
        return path
    try:
        return path if path_kind(path) == "file" else presets[stem]  # a file of that name here wins
    except OSError:
        return presets[stem]
