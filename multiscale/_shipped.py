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

import errno
import os
import stat
from pathlib import Path

from multiscale.errors import SceneError

__all__ = ["shipped_folder", "DECKS", "SCENES", "shipped_scenes", "find_scene", "path_kind"]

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


def path_kind(path: str | Path) -> str:
    """What a path is, in the words an error message uses.

    Parameters
    ----------
    path : str or Path
        Any path; links are followed.

    Returns
    -------
    str
        ``"file"`` (a regular file, or a link to one), ``"directory"``, ``"missing"``, or what else
        it is: ``"a character device"``, ``"a FIFO (named pipe)"``, ``"a socket"``, ``"a block
        device"``, ``"a symlink loop"``, ``"a symlink to 'x', which does not exist"``.

    Raises
    ------
    OSError
        The path cannot be looked at (a name too long, a folder without search permission).

    Examples
    --------
    >>> path_kind("/dev/null"), path_kind(SCENES), path_kind(SCENES / "tiny.toml"), path_kind(SCENES / "no")
    ('a character device', 'directory', 'file', 'missing')
    """
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "a symlink loop"
        if exc.errno not in (errno.ENOENT, errno.ENOTDIR):
            raise
        try:
            return f"a symlink to '{os.readlink(path)}', which does not exist"
        except OSError:
            return "missing"
    if stat.S_ISREG(mode):
        return "file"
    if stat.S_ISDIR(mode):
        return "directory"
    kinds = ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
             (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"))
    return next((words for test, words in kinds if test(mode)), "not a regular file")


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
        The path given when no preset has that name and it is missing or a directory (the scene
        loader reports it).

    Raises
    ------
    SceneError
        An empty name, a path that cannot be looked at (a name too long), or one that exists but
        is no regular file (a device, a FIFO, a symlink loop or a dangling link).
    """
    presets = shipped_scenes()
    hint = f"presets in scenes/: {', '.join(p.name for p in presets.values())}, or the path of a .toml file"
    if not name_or_path.strip():
        raise SceneError(f"scene file {name_or_path!r}: the name is empty. Hint: {hint}")
    path = Path(name_or_path)
    try:
        kind = path_kind(path)
    except OSError as exc:
        fix = "shorten it (a file system allows at most 255 characters in one name)" if \
            exc.errno == errno.ENAMETOOLONG else hint
        raise SceneError(f"scene file '{name_or_path}' cannot be looked up ({exc.strerror or exc}). "
                         f"Hint: {fix}") from None
    if kind == "file":
        return path
    stem = path.name[:-5] if path.name.endswith(".toml") else path.name
    if path.parent == Path(".") and stem in presets:
        return presets[stem]
    if kind not in ("missing", "directory"):
        tail = "" if kind.startswith("a symlink to") else ", not a regular file"
        raise SceneError(f"scene file '{name_or_path}' is {kind}{tail}. Hint: {hint}")
    return path
