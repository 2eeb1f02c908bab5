"""LIGGGHTS as a library: ``libliggghts.so`` through ``ctypes`` on an mpi4py communicator.

Debian's ``libliggghts.so.3`` exports the LAMMPS C interface of its time (``lammps_open``,
``lammps_file``, ``lammps_command``, ``lammps_extract_*``, ``lammps_gather_atoms``,
``lammps_get_natoms``, ``lammps_close``). ctypes releases the GIL during each call, so a
Python thread (the progress tailer) runs while LIGGGHTS computes.

What cannot be caught: this LIGGGHTS has no C++ exceptions. ``ERROR:`` lines of collective
checks (``Error::all``) call ``MPI_Finalize`` and ``exit(1)`` on every rank; those of one rank
(``Error::one``) call ``MPI_Abort``. Either way the Python process ends inside the call. What
this module does about it: the deck is pre-checked for variables that nothing defines (the
commonest deck error), with its file and line; and while a call runs, a hook logs the ``ERROR``
line and the deck line it came from (LIGGGHTS echoes each command to the screen file) before the
process goes: an ``MPI_COMM_SELF`` attribute whose delete callback runs in the ``MPI_Finalize``
that precedes LIGGGHTS's ``exit``. After ``MPI_Abort`` only the screen and log files tell. The run directory stays resumable (stages are written to
``.tmp`` folders). When LIGGGHTS runs on fewer ranks than the job, the hook then aborts the job
(``MPI_Abort``): the other ranks would wait for the finalizing one for ever.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import re
import signal
import threading
from pathlib import Path

import numpy as np

from multiscale.dem._errors import DemError

__all__ = ["Liggghts", "library_path", "precheck_deck"]

log = logging.getLogger(__name__)

_NAMES = ("libliggghts.so.3", "libliggghts.so")
_lib = None
_active: dict = {}  # the one running call of this process (deck, screen path) for the finalize hook
_hook = None


def library_path() -> str | None:
    """Path or soname of the LIGGGHTS shared library, ``None`` when none can be loaded.

    Returns
    -------
    str or None
        The first of ``ctypes.util.find_library("liggghts")``, ``libliggghts.so.3`` and
        ``libliggghts.so`` that ``ctypes.CDLL`` loads (``RTLD_GLOBAL``), or ``None``.
    """
    found = ctypes.util.find_library("liggghts")
    for name in ((found,) if found else ()) + _NAMES:
        try:
            ctypes.CDLL(name, mode=ctypes.RTLD_GLOBAL)
            return name
        except OSError:
            continue
    return None


def _load() -> ctypes.CDLL:
    global _lib
    if _lib is not None:
        return _lib
    name = library_path()
    if name is None:
        raise DemError("the LIGGGHTS library (libliggghts.so.3) cannot be loaded. Hint: sudo apt-get install "
                       "libliggghts3 (Debian/Ubuntu), or set MULTISCALE_DEM_ENGINE=subprocess to run the "
                       "liggghts binary")
    lib = ctypes.CDLL(name, mode=ctypes.RTLD_GLOBAL)
    vp, cp = ctypes.c_void_p, ctypes.c_char_p
    lib.lammps_open.argtypes = [ctypes.c_int, ctypes.POINTER(cp), vp, ctypes.POINTER(vp)]
    lib.lammps_open.restype = None
    lib.lammps_close.argtypes = [vp]
    lib.lammps_file.argtypes = [vp, cp]
    lib.lammps_command.argtypes = [vp, cp]
    lib.lammps_command.restype = cp
    lib.lammps_extract_atom.argtypes = [vp, cp]
    lib.lammps_extract_atom.restype = vp
    lib.lammps_extract_global.argtypes = [vp, cp]
    lib.lammps_extract_global.restype = vp
    lib.lammps_extract_compute.argtypes = [vp, cp, ctypes.c_int, ctypes.c_int]
    lib.lammps_extract_compute.restype = vp
    lib.lammps_get_natoms.argtypes = [vp]
    lib.lammps_get_natoms.restype = ctypes.c_int
    lib.lammps_gather_atoms.argtypes = [vp, cp, ctypes.c_int, ctypes.c_int, vp]
    lib.lammps_gather_atoms.restype = None
    _lib = lib
    return lib


def _last_error(screen: Path, deck: Path) -> str:
    """The first ``ERROR`` line of a screen file and the deck line echoed before it."""
    try:
        lines = screen.read_text(errors="replace").splitlines()
    except OSError:
        return f"no screen file {screen}"
    errors = [k for k, line in enumerate(lines) if line.startswith("ERROR")]
    if not errors:
        return f"no ERROR line in {screen}"
    k = errors[0]
    where = ""
    try:
        source = deck.read_text(errors="replace").splitlines()
        for command in reversed(lines[:k]):
            if command.strip() and command.strip() in (s.strip() for s in source):
                number = [s.strip() for s in source].index(command.strip()) + 1
                where = f" at {deck.name} line {number}: {command.strip()}"
                break
    except OSError:
        pass
    return f"{lines[k].strip()}{where}"


#: Lines a second LIGGGHTS instance in one process prints to stderr for every contact model (its
#: style tables are static and registered again): about 240 lines of noise, dropped.
_NOISE = (b"collision detected!",)
_saved_stderr: list = []


class _FilteredStderr:
    """File descriptor 2 through a pipe whose reader thread drops :data:`_NOISE` lines."""

    def __enter__(self):
        self.saved = os.dup(2)
        read, write = os.pipe()
        os.dup2(write, 2)
        os.close(write)
        _saved_stderr.append(self.saved)
        self.thread = threading.Thread(target=self._pump, args=(read,), daemon=True, name="stderr-filter")
        self.thread.start()
        return self

    def _pump(self, read: int) -> None:
        partial = b""
        while True:
            chunk = os.read(read, 65536)
            if not chunk:
                break
            *lines, partial = (partial + chunk).split(b"\n")
            kept = b"".join(line + b"\n" for line in lines if not any(n in line for n in _NOISE))
            if b"\r" in partial:  # a progress bar's frame: on the terminal now, not at the next newline
                kept, partial = kept + partial, b""
            if kept:
                os.write(self.saved, kept)
        if partial:
            os.write(self.saved, partial)
        os.close(read)

    def __exit__(self, *exc) -> None:
        os.dup2(self.saved, 2)  # closes the pipe's write end: the reader sees its end
        self.thread.join(timeout=5)
        _saved_stderr.remove(self.saved)
        os.close(self.saved)


def _at_finalize(_comm, _key, _value) -> None:
    """Delete callback of an ``MPI_COMM_SELF`` attribute, run by ``MPI_Finalize``: when that happens
    inside a LIGGGHTS call, LIGGGHTS is about to ``exit(1)``; say why before the process ends."""
    if _saved_stderr:
        os.dup2(_saved_stderr[0], 2)  # the process ends before the filter thread would pass this on
    if _active.get("report"):
        log.critical("DemError: LIGGGHTS stops this process in %s: %s (screen %s). The run directory is "
                     "resumable: fix the cause and rerun the same command", _active["deck"].name,
                     _last_error(_active["screen"], _active["deck"]), _active["screen"])
        for handler in logging.getLogger().handlers:
            handler.flush()
    if _active.get("partial"):
        from mpi4py import MPI

        # the ranks outside LIGGGHTS's communicator never reach MPI_Finalize, and this rank's
        # finalize waits for them: without the abort the job hangs (MPI still works here, as
        # MPI_Finalize frees MPI_COMM_SELF's attributes first)
        MPI.COMM_WORLD.Abort(1)


def _install_hook() -> None:
    """Arm :func:`_at_finalize` once per process (Python stays alive until ``MPI_Finalize`` returns,
    unlike a C ``atexit`` hook, which would run after the interpreter's own shutdown)."""
    global _hook
    if _hook is None:
        from mpi4py import MPI

        _hook = MPI.COMM_SELF.Create_keyval(delete_fn=_at_finalize)
        MPI.COMM_SELF.Set_attr(_hook, True)


_DEFINED = re.compile(r"^\s*variable\s+(\w+)", re.M)
_USED = re.compile(r"\$\{(\w+)\}|\bv_(\w+)|\$([A-Za-z])\b")


def precheck_deck(deck: Path, variables: dict) -> None:
    """Raise :class:`DemError` naming the file and line of a variable that the deck (with its
    ``include`` files) uses and neither a ``variable`` command nor a ``-var`` value defines.

    Uses are ``${name}``, ``v_name`` and one-letter ``$x``, outside ``#`` comments; an
    ``include`` whose path holds ``${name}`` is resolved with ``variables``.

    Parameters
    ----------
    deck : Path
        The LIGGGHTS input deck.
    variables : dict
        The ``-var`` values the deck will be run with, by name.

    Raises
    ------
    DemError
        When the deck or an included file does not exist, or a used variable is defined nowhere
        (naming the file, the line number and the line).
    """
    defined = set(variables)
    files, texts = [Path(deck)], {}
    while files:
        path = files.pop()
        if not path.is_file():
            raise DemError(f"LIGGGHTS deck {path} does not exist. Hint: check deck_dir = {variables.get('deck_dir')}")
        texts[path] = path.read_text(errors="replace")
        defined |= set(_DEFINED.findall(texts[path]))
        for line in texts[path].splitlines():
            words = line.split("#")[0].split()
            if len(words) == 2 and words[0] == "include":
                name = re.sub(r"\$\{(\w+)\}", lambda m: str(variables.get(m.group(1), m.group(0))), words[1])
                files.append(Path(name))
    for path, text in texts.items():
        for number, line in enumerate(text.splitlines(), 1):
            for groups in _USED.findall(line.split("#")[0]):
                name = next(g for g in groups if g)
                if name not in defined:
                    raise DemError(f"{path.name} line {number}: variable '{name}' is neither a -var value nor "
                                   f"defined in the deck: {line.strip()}. Hint: pass -var {name} VALUE")


def _line_buffered(handle, world: int, paths: list[Path]) -> bool:
    """Make LIGGGHTS's screen and log files line-buffered, so that an ``MPI_Abort`` loses no line
    and the progress tailer reads the thermo lines as they come.

    The C interface has no access to these ``FILE *``: they are found in the ``LAMMPS`` object
    (its members ``world, infile, screen, logfile`` in this order, lammps.h) after the word equal
    to the communicator, and used only when their file descriptors name the files given.
    """
    words = (ctypes.c_void_p * 32).from_address(handle.value)  # the members come first (lammps.h: 14 pointers)
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    libc.fileno.argtypes = [ctypes.c_void_p]
    libc.setvbuf.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_size_t]
    for k in range(len(words) - 3):
        if words[k] != world:
            continue
        files = [words[k + 2], words[k + 3]]
        if not all(files):
            return False  # not rank 0: LIGGGHTS writes these files on rank 0 only
        try:
            names = [Path(os.readlink(f"/proc/self/fd/{libc.fileno(f)}")) for f in files]
        except OSError:
            return False
        if [n.resolve() for n in names] != [p.resolve() for p in paths]:
            return False
        for f in files:
            libc.setvbuf(f, None, 1, 0)  # 1 = _IOLBF
        return True
    return False


def _argv(values: list[str]) -> ctypes.Array:
    array = (ctypes.c_char_p * (len(values) + 1))()
    array[:-1] = [v.encode() for v in values]
    return array


class Liggghts:
    """One LIGGGHTS instance on an mpi4py communicator (a context manager; every rank of ``comm``
    calls every method, as LIGGGHTS's commands are collective).

    Parameters
    ----------
    comm : mpi4py.MPI.Comm
        The ranks LIGGGHTS runs on.
    log_path, screen_path : Path
        LIGGGHTS's log and screen files (``-screen none`` crashes ``fix insert/pack`` here).
    args : list of str
        More command-line arguments, e.g. ``["-var", "dt", "1e-6"]``, exactly as ``liggghts`` takes them.

    Raises
    ------
    DemError
        The library cannot be loaded.
    """

    def __init__(self, comm, log_path: Path, screen_path: Path, args: list[str] = ()):
        from mpi4py import MPI

        self.lib, self.comm = _load(), comm
        self._partial = comm.Get_size() < MPI.COMM_WORLD.Get_size()  # other ranks wait outside LIGGGHTS
        self.screen = Path(screen_path)
        _install_hook()
        argv = ["liggghts", "-echo", "screen", "-log", str(log_path), "-screen", str(screen_path), *args]
        self._argv = _argv(argv)  # LAMMPS keeps pointers into argv
        handle = ctypes.c_void_p()
        # OpenMPI's MPI_Comm is a pointer; mpi4py gives the address where it is stored
        comm_ptr = ctypes.c_void_p.from_address(MPI._addressof(comm))
        self._call(None, self.lib.lammps_open, len(argv), self._argv, comm_ptr, ctypes.byref(handle))
        self.handle = handle
        _line_buffered(handle, comm_ptr.value, [self.screen, Path(log_path)])

    def _call(self, deck, fn, *args):
        """One library call, with the finalize hook armed (its ``exit`` cannot be caught)."""
        _active.update(deck=Path(deck or "lammps_open"), screen=self.screen, report=self.comm.rank == 0,
                       partial=self._partial)
        # Python sees Ctrl-C (or SIGTERM) only when the call returns, maybe an hour later: let it end the process
        # at once instead (the run directory is resumable)
        main = threading.current_thread() is threading.main_thread()
        previous = [signal.signal(s, signal.SIG_DFL) for s in (signal.SIGINT, signal.SIGTERM)] if main else None
        try:
            with _FilteredStderr():
                return fn(*args)
        finally:
            _active.clear()
            if main:
                for s, handler in zip((signal.SIGINT, signal.SIGTERM), previous):
                    signal.signal(s, handler if handler is not None else signal.SIG_DFL)

    def __enter__(self) -> "Liggghts":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Delete the instance (its files are closed, the communicator stays the caller's)."""
        if getattr(self, "handle", None):
            self.lib.lammps_close(self.handle)
            self.handle = None

    def file(self, deck: Path) -> None:
        """Run a deck file (``jump SELF`` loops work as with ``-in``).

        Parameters
        ----------
        deck : Path
            The LIGGGHTS input deck, read by ``lammps_file``.
        """
        self._call(deck, self.lib.lammps_file, self.handle, str(deck).encode())

    def command(self, text: str) -> None:
        """Run one input command.

        Parameters
        ----------
        text : str
            One LIGGGHTS command line, e.g. ``"run 1000"``.
        """
        self._call(Path("command"), self.lib.lammps_command, self.handle, text.encode())

    @property
    def natoms(self) -> int:
        """Number of atoms in the simulation."""
        return int(self.lib.lammps_get_natoms(self.handle))

    def _gather(self, name: str, dtype, count: int) -> np.ndarray:
        out = np.zeros(self.natoms * count, dtype=dtype)
        kind = 0 if dtype == np.int32 else 1
        self.lib.lammps_gather_atoms(self.handle, name.encode(), kind, count, out.ctypes.data)
        return out.reshape(-1, count) if count > 1 else out

    def atoms(self, root: int = 0) -> dict | None:
        """Atoms by id (needs ``atom_modify map array`` and ids 1..N): ``id``, ``x`` [m], ``radius``
        [m], ``omega`` [rad/s], ``f`` [N] on rank ``root``, ``None`` on the others (collective).

        Parameters
        ----------
        root : int
            Rank of ``comm`` that receives the arrays.

        Returns
        -------
        dict or None
            On ``root``: ``id`` (N,) int64, ``x`` (N, 3) [m], ``radius`` (N,) [m], ``omega``
            (N, 3) [rad/s] and ``f`` (N, 3) [N], row k for atom id k + 1; ``None`` elsewhere.
        """
        out = {"id": self._gather("id", np.int32, 1).astype(np.int64), "x": self._gather("x", np.float64, 3),
               "radius": self._gather("radius", np.float64, 1), "omega": self._gather("omega", np.float64, 3),
               "f": self._gather("f", np.float64, 3)}
        return out if self.comm.rank == root else None

    def _local_array(self, name: str, rows: int, columns: int, dtype) -> np.ndarray:
        ptr = self.lib.lammps_extract_atom(self.handle, name.encode())
        if not ptr:
            raise DemError(f"LIGGGHTS has no per-atom '{name}'")
        if columns == 1:
            ctype = ctypes.c_int if dtype == np.int32 else ctypes.c_double
            return np.ctypeslib.as_array(ctypes.cast(ptr, ctypes.POINTER(ctype)), (rows,)).copy()
        first = ctypes.cast(ptr, ctypes.POINTER(ctypes.POINTER(ctypes.c_double)))[0]
        return np.ctypeslib.as_array(first, (rows, columns)).copy()

    def contacts(self, compute: str = "pairs", root: int = 0) -> np.ndarray | None:
        """Rows of a ``compute pair/gran/local pos id force`` (12 columns: x1 y1 z1 x2 y2 z2 id1 id2
        periodic fx fy fz) gathered to rank ``root`` (``None`` elsewhere); collective.

        The library does not export a local compute's row count, so each rank finds its rows by
        the compute's own rule (overlapping pairs of a local grain with a local one, or with a ghost
        of lower id, as with ``newton off``) and checks that the compute's rows hold exactly those
        pairs of ids.

        Parameters
        ----------
        compute : str
            ID of the ``compute pair/gran/local pos id force`` in the deck.
        root : int
            Rank of ``comm`` that receives the rows.

        Returns
        -------
        (M, 12) ndarray or None
            On ``root``: the rows of every rank (positions [m], ids, periodic flag, force [N]);
            ``None`` elsewhere.

        Raises
        ------
        DemError
            No such compute, or its rows are not the pairs counted (on every rank).
        """
        from mpi4py import MPI

        ptr = self.lib.lammps_extract_compute(self.handle, compute.encode(), 2, 2)
        if not ptr:
            raise DemError(f"LIGGGHTS has no local compute '{compute}' (compute pair/gran/local pos id force)")
        pairs = _local_pairs(self)
        first = ctypes.cast(ptr, ctypes.POINTER(ctypes.POINTER(ctypes.c_double)))[0]
        mine = np.ctypeslib.as_array(first, (len(pairs), 12)).copy() if len(pairs) else np.zeros((0, 12))
        ids = np.sort(mine[:, 6:8].astype(np.int64), axis=1)
        ok = bool(np.array_equal(ids[np.lexsort(ids.T[::-1])], pairs[np.lexsort(pairs.T[::-1])]))
        if not self.comm.allreduce(ok, op=MPI.LAND):
            raise DemError(f"compute {compute}: its rows are not the overlapping pairs this wrapper counts. "
                           "Hint: read the contacts from a dump local instead")
        parts = self.comm.gather(mine, root=root)
        return np.concatenate(parts) if self.comm.rank == root else None


def _local_pairs(lmp: Liggghts) -> np.ndarray:
    """Id pairs (sorted within each row) of this rank's ``compute pair/gran/local`` rows."""
    glob = lmp.lib.lammps_extract_global
    nlocal = ctypes.c_int.from_address(glob(lmp.handle, b"nlocal")).value
    nall = nlocal + ctypes.c_int.from_address(glob(lmp.handle, b"nghost")).value
    x = lmp._local_array("x", nall, 3, np.float64)
    radius = lmp._local_array("radius", nall, 1, np.float64)
    tag = lmp._local_array("id", nall, 1, np.int32).astype(np.int64)
    i, j = _overlapping(x, radius, nlocal)
    keep = (j < nlocal) | (tag[i] > tag[j])
    return np.sort(np.column_stack([tag[i[keep]], tag[j[keep]]]), axis=1).reshape(-1, 2)


def _overlapping(x: np.ndarray, radius: np.ndarray, nlocal: int) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i local, j any, i < j when both are local) of overlapping spheres, by a sweep along x."""
    order = np.argsort(x[:, 0], kind="stable")
    xs = x[order, 0]
    reach = 2 * float(radius.max()) if len(radius) else 0.0
    out_i, out_j = [], []
    for i in range(nlocal):
        lo, hi = np.searchsorted(xs, [x[i, 0] - reach, x[i, 0] + reach])
        j = order[lo:hi]
        j = j[(j > i) | (j >= nlocal)]
        d = x[i] - x[j]
        rsq = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
        hit = j[rsq < (radius[i] + radius[j]) ** 2]
        out_i.append(np.full(len(hit), i))
        out_j.append(hit)
    if not out_i:
        return np.zeros(0, int), np.zeros(0, int)
    return np.concatenate(out_i), np.concatenate(out_j)
