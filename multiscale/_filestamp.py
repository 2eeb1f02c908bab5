"""Content digests of input files, cached so that a big dump is read once.

The SHA-256 of a file is streamed in 1 MiB blocks and remembered, in memory and in a small
JSON cache file, under the file's size, modification time, status-change time, inode and
device: a file replaced by other content of the same size and modification time (``cp`` onto
it, then ``touch -r``) still has a new status-change time, which no user call can set back, so
it is read again.  The cache is an optimisation only: a missing, unreadable or unwritable cache
file makes every digest a fresh read, never an error.

The cache file is ``$MULTISCALE_CACHE_DIR/sha256.json``, by default
``$XDG_CACHE_HOME/multiscale/`` (``~/.cache/multiscale/``).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
import time
from pathlib import Path

__all__ = ["file_sha256", "cache_file"]

log = logging.getLogger(__name__)

#: Entries kept in the cache file (the most recently used).
MAX_ENTRIES = 512
#: A file changed less than this long ago [ns] is hashed but not remembered: the file system's
#: clock ticks coarsely, so a second change within the same tick would leave every time as it was
#: (git's "racily clean" entries).
RACY_NS = 2_000_000_000
_BLOCK = 1 << 20
_memory: dict[str, tuple[tuple, str]] = {}


def cache_file() -> Path:
    """Where the digests are cached (see the module doc).

    Returns
    -------
    Path
        ``$MULTISCALE_CACHE_DIR/sha256.json``, else ``$XDG_CACHE_HOME/multiscale/sha256.json``,
        else ``~/.cache/multiscale/sha256.json`` (empty variables count as unset; nothing is created).
    """
    folder = os.environ.get("MULTISCALE_CACHE_DIR")
    if not folder:
        base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        folder = Path(base) / "multiscale"
    return Path(folder) / "sha256.json"


def _signature(st: os.stat_result) -> tuple:
    return (st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino, st.st_dev)


def _read_cache(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def _write_cache(path: Path, entries: dict) -> None:
    if len(entries) > MAX_ENTRIES:
        keep = sorted(entries, key=lambda k: entries[k].get("used", 0))[-MAX_ENTRIES:]
        entries = {k: entries[k] for k in keep}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".sha256.", dir=path.parent)
        with os.fdopen(fd, "w") as f:
            json.dump(entries, f)
        os.replace(tmp, path)
    except OSError as exc:  # a read-only home: digests are simply not remembered
        log.debug("digest cache %s not written: %s", path, exc)


def file_sha256(path: str | Path) -> str:
    """SHA-256 hex digest of a file's content, read at most once per version of the file.

    Parameters
    ----------
    path : str or Path
        A regular file.

    Returns
    -------
    str
        64 hexadecimal digits.

    Raises
    ------
    OSError
        The file cannot be read.
    """
    path = Path(path).resolve()
    key = str(path)
    st = path.stat()
    signature = _signature(st)
    racy = time.time_ns() - max(st.st_mtime_ns, st.st_ctime_ns) < RACY_NS
    remembered = _memory.get(key)
    if remembered is not None and remembered[0] == signature:
        return remembered[1]
    cache = cache_file()
    entries = _read_cache(cache)
    entry = entries.get(key)
    if isinstance(entry, dict) and tuple(entry.get("signature", ())) == signature and "sha256" in entry:
        digest = entry["sha256"]
    else:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            while block := f.read(_BLOCK):
                h.update(block)
        digest = h.hexdigest()
        log.debug("sha256 of %s (%d bytes): %s", path, st.st_size, digest)
        if racy:
            return digest
        entries[key] = {"signature": list(signature), "sha256": digest, "used": time.time()}
        _write_cache(cache, entries)
    _memory[key] = (signature, digest)
    return digest
