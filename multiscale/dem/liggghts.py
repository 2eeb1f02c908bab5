"""Running the LIGGGHTS decks of ``dem_inputs/``: values in through ``-var``, outputs read back.

Python never writes deck text: it derives the numbers (radius classes, timestep,
shear rate, servo speed, step counts) from the scene and passes them to
``dem_inputs/in.pack`` and ``dem_inputs/in.shear``, which a user can also run by hand.
:func:`run_deck` runs them in this process on the job's MPI ranks (:class:`Liggghts`, the
``library`` engine) or, with ``MULTISCALE_DEM_ENGINE=subprocess``, as a ``liggghts`` child.
"""

from __future__ import annotations

import ctypes
import dataclasses
import logging
import math
import os
import shlex
import shutil
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from multiscale._subprocess import mpi_free_env
from multiscale.atomic import write_text_atomic
from multiscale.dem import _library, _mpi, _progress
from multiscale.dem._errors import DemError
from multiscale.dem._library import Liggghts
from multiscale.scene import SEGMENT_STEPS, Scene, rayleigh_timestep, shear_steps, shear_timing

__all__ = ["DemError", "DemPlan", "Liggghts", "plan", "insertion_classes", "rayleigh_timestep", "run_deck",
           "deck_args", "hand_script", "default_engine", "dem_ranks", "on_root", "world", "DECKS", "ENGINE_VARIABLE"]

log = logging.getLogger(__name__)

from multiscale._shipped import DECKS  # noqa: E402 - dem_inputs/: in the installed package or the checkout


#: The sparse insertion box is the estimated packed box times GROW in each length.
GROW = 1.6
#: The servo's chunk budget per packing phase: at least MIN_PACK_CHUNKS, and PACK_CHUNKS_MARGIN times
#: the chunks it needs at its rate before the grains touch (stiff grains compact in more, shorter
#: steps: quartz, E = 7e10 Pa, at 100 kPa needs 606 of them and stopped at the fixed 400 before).
MIN_PACK_CHUNKS, PACK_CHUNKS_MARGIN = 400, 10.0
#: Largest-to-smallest radius ratio above which in.pack inserts the largest class first
#: (:func:`insertion_classes`; the shipped scenes, cu = 1.4, have 1.75).
LARGEST_FIRST_RATIO = 2.5
#: Porosity at the end of the fast compaction: loose enough that no frictionless packing has jammed.
LOOSE_POROSITY = 0.45
#: Integral (reset) time of the shear servo in platen response times H sigma / (M servo). The servo
#: lags a dilating specimen by about height x shear rate; on the demo's specimen (21 d50 tall) its
#: largest stray from sigma_n while shearing was 6.4 / 2.4 / 1.3 % at a reset of 20 / 5 / 2 response
#: times (I = 2e-3), 10.3 / 5.3 / 2.7 % at 2.8e-3 (the paper's height x 1e-3) and 30 / 19 / 12 % at
#: 5.6e-3, with no oscillation; peak and dilatancy within 1.0 %, the residual within its scatter.
#: For a first-order platen response a reset of 2 damps the loop to zeta = 0.71 (4 % overshoot).
#: At 2: the demo 6.8 / 1.3 / 1.5 / 0.9 / 0.5 % at I = 4 / 2 / 1 / 0.5 / 0.25 x 1e-3 (bench_dem_inertial),
#: the paper's specimen 4.6 % at 1e-3 (11.5 % at 20), tiny 0.46 % (0.81 %).
SERVO_RESET = 2.0
#: Inertial numbers I = rate d50 sqrt(rho / p) of the fast compaction and the servo's largest rate.
FAST_INERTIAL = 1e-2
SERVO_INERTIAL = 5e-3
#: Servo gain per chunk: the fraction of the pressure error removed in one chunk (0.3 settles
#: without overshoot on the tiny and demo scenes); the pressure tolerance of "settled"; the rms grain
#: speed of "at rest" in units of sqrt(p / rho).
SERVO_GAIN = 0.3
PRESSURE_SETTLED = 0.02
CALM_SETTLED = 1e-3
#: Relative error of the mean platen stress over one segment that ends the consolidation of in.shear.
STRESS_SETTLED = 0.02
#: Neighbour-list skin of both decks in d50 (lists rebuilt when a grain has moved half of it). On the
#: demo's decks (2 ranks, by hand) 0.05, 0.2 and 0.3 ran 0.88-1.10x as many steps per second, within
#: the host's noise (README, The LIGGGHTS decks).
SKIN_D50 = 0.1
#: The compaction drag's time: DRAG_STEPS steps of DRAG_FRACTION of the Rayleigh step (the shipped
#: scenes' shear step; written as that product so that they keep the same bits).
DRAG_STEPS, DRAG_FRACTION = 300, 0.2


@dataclass(frozen=True)
class PackServo:
    """Numbers of in.pack's compaction (names as the deck's ``-var``; SI units)."""

    loose: float       # box lengths at the end of the fast compaction / the estimated packed box
    fast_steps: int    # steps of the fast compaction to the loose box
    gain: float        # strain rate [1/s] per unit relative pressure error at the target stiffness
    max_rate: float    # largest true strain rate of the servo [1/s]
    chunk: int         # steps between two servo updates
    p_tol: float
    calm_tol: float
    max_chunks: int    # per phase (frictionless, then with friction)


def packing_bulk_modulus(scene: Scene, pressure: float) -> float:
    """Bulk modulus [Pa] of a dense Hertzian packing at ``pressure`` (effective-medium theory).

    K = (Z^2 phi^2 E*^2 p / (18 pi^2))^(1/3), E* = E / (2 (1 - nu^2)), with coordination Z = 6 and
    solid fraction phi = 0.64 (frictionless random close packing). Reference: Walton, K. (1987),
    The effective elastic moduli of a random packing of spheres, J. Mech. Phys. Solids 35, 213-226.

    Parameters
    ----------
    scene : Scene
        Its ``material`` gives Young's modulus E [Pa] and Poisson's ratio nu [-].
    pressure : float
        Confining pressure p [Pa].

    Returns
    -------
    float
        Bulk modulus K [Pa].

    Examples
    --------
    Glass beads (E = 70 GPa, nu = 0.25) at 100 kPa:

    >>> from multiscale.scene import Material, Scene
    >>> glass = Scene(None, Material(7e10, 0.25, 0.5, 0.9, 2500.0), None)
    >>> f"{packing_bulk_modulus(glass, 1e5):.4g}"
    '2.262e+08'
    """
    m = scene.material
    e_star = m.youngs_modulus / (2 * (1 - m.poisson**2))
    return (36 * 0.64**2 * e_star**2 * pressure / (18 * math.pi**2)) ** (1 / 3)


def _pack_servo(scene: Scene, box: tuple, dt: float) -> PackServo:
    spec, mat, load = scene.specimen, scene.material, scene.loading
    root = math.sqrt(mat.density / load.normal_stress)
    modulus = packing_bulk_modulus(scene, load.normal_stress)
    wave_steps = max(box) / math.sqrt(modulus / mat.density) / dt
    # the remap of fix deform strains every contact at once; a chunk of half a wave crossing
    # lets the non-affine part relax enough for the next pressure reading
    chunk = 100 * max(2, int(math.ceil(wave_steps / 200)))
    chunk_time = chunk * dt
    loose = ((1 - load.target_porosity) / (1 - LOOSE_POROSITY)) ** (1 / 3)
    fast_rate = FAST_INERTIAL / (spec.d50 * root)
    fast_steps = chunk * max(1, int(math.ceil(math.log(GROW / loose) / fast_rate / dt / chunk)))
    # a pressure error e changes the volumetric strain by 3 rate chunk_time, i.e. the pressure by
    # 3 K rate chunk_time: remove SERVO_GAIN of e per chunk
    gain = SERVO_GAIN * load.normal_stress / (3 * modulus * chunk_time)
    max_rate = SERVO_INERTIAL / (spec.d50 * root)
    # the chunks the servo needs from the loose box at its rate before the grains touch (the deck's
    # w at p = p_target / 1000); tiny, demo and the paper used 2.4-2.6 times these, 33-55
    untouched = 10 * gain * max_rate / (max_rate + 10 * gain)
    chunks = 3 * math.log(loose) / (untouched * chunk_time)
    return PackServo(loose=loose, fast_steps=fast_steps, gain=gain, max_rate=max_rate, chunk=chunk,
                     p_tol=PRESSURE_SETTLED, calm_tol=CALM_SETTLED,
                     max_chunks=max(MIN_PACK_CHUNKS, int(math.ceil(PACK_CHUNKS_MARGIN * chunks))))


def _primes(seed: int, count: int) -> list[int]:
    """``count`` primes above 10,000 picked by the scene seed (LIGGGHTS wants prime seeds)."""
    out, n = [], 10007 + (seed * 7919) % 1_000_000
    while len(out) < count:
        if n > 1 and all(n % p for p in range(2, int(n**0.5) + 1)):
            out.append(n)
        n += 2 if n % 2 else 1
    return out


@dataclass(frozen=True)
class DemPlan:
    """Numbers the decks need, derived from a scene (SI units)."""

    timestep: float         # of in.shear [s]
    critical_timestep: float
    shear_rate: float
    inertial_number: float
    box: tuple
    radii: tuple
    counts: tuple
    seeds: tuple
    servo_speed: float
    servo_reset_time: float  # integral time of the shear servo [s]
    pack: PackServo
    consolidate_segments: int
    shear_steps: tuple  # steps before each snapshot (multiples of SEGMENT_STEPS)
    snapshot_labels: tuple
    pack_timestep: float    # of in.pack [s]

    def pack_vars(self, scene: Scene, out: Path) -> dict:
        """The ``-var`` values of ``dem_inputs/in.pack``.

        Parameters
        ----------
        scene : Scene
            Material and loading (contact constants, target pressure [Pa]).
        out : Path
            Absolute folder the deck writes its packed file and dumps to.

        Returns
        -------
        dict
            Values by deck variable name (SI units; tuples for index variables), with the
            fields of :class:`PackServo` (the compaction servo).
        """
        m = scene.material
        return {"deck_dir": DECKS, "out": out, "E": m.youngs_modulus, "nu": m.poisson, "e": m.restitution,
                "mu": m.friction, "rho": m.density, "dt": self.pack_timestep, "skin": SKIN_D50 * scene.specimen.d50,
                "seeds": self.seeds, "lx": self.box[0], "ly": self.box[1], "lz": self.box[2], "grow": GROW,
                "radii": self.radii, "counts": self.counts, "damp": _damping(scene, self.critical_timestep),
                "p_target": scene.loading.normal_stress, **dataclasses.asdict(self.pack)}

    def shear_vars(self, scene: Scene, packed: Path, out: Path) -> dict:
        """The ``-var`` values of ``dem_inputs/in.shear``.

        Parameters
        ----------
        scene : Scene
            Material, specimen and loading (contact constants, d50 [m], normal stress [Pa]).
        packed : Path
            Absolute path of the packing written by ``in.pack``.
        out : Path
            Absolute folder the deck writes its snapshots and curves to.

        Returns
        -------
        dict
            Values by deck variable name (SI units; tuples for the snapshot labels and the
            shear steps before each snapshot).
        """
        m = scene.material
        return {"deck_dir": DECKS, "packed": packed, "out": out, "E": m.youngs_modulus, "nu": m.poisson,
                "e": m.restitution, "mu": m.friction, "dt": self.timestep, "skin": SKIN_D50 * scene.specimen.d50,
                "d50": scene.specimen.d50, "sigma": scene.loading.normal_stress, "rate": self.shear_rate,
                "servo_speed": self.servo_speed, "servo_ti": self.servo_reset_time, "consolidate": self.consolidate_segments,
                "stress_tol": STRESS_SETTLED, "seg": SEGMENT_STEPS,
                "snaps": self.snapshot_labels, "steps": self.shear_steps}


def _damping(scene: Scene, critical: float) -> float:
    """Coefficient [kg/s] of the viscous drag ``-c v`` applied during compaction only: it takes the
    kinetic energy of a median grain away in :data:`DRAG_STEPS` steps of :data:`DRAG_FRACTION` of
    the Rayleigh step ``critical`` [s] (60 Rayleigh steps), so the packing settles. Its time scale is
    physics, whatever steps the decks take: a weaker drag lets the frictionless packing creep denser
    (README, The LIGGGHTS decks)."""
    mass = scene.material.density * math.pi / 6 * scene.specimen.d50**3
    return mass / (DRAG_STEPS * (DRAG_FRACTION * critical))


def plan(scene: Scene) -> DemPlan:
    """Derive the deck parameters from a scene.

    The time step of in.shear is ``loading.timestep_fraction`` and that of in.pack
    ``loading.packing_timestep_fraction`` of the Rayleigh step of the smallest grain
    (:func:`rayleigh_timestep`); the shear rate is ``loading.strain_rate`` or follows from the
    inertial number I = rate d50 sqrt(rho / sigma); the shear steps before each snapshot are
    whole multiples of :data:`SEGMENT_STEPS`.

    Parameters
    ----------
    scene : Scene
        A DEM scene (``specimen``, ``material`` and ``loading`` set).

    Returns
    -------
    DemPlan
        Time steps [s], shear rate [1/s], box [m], radius classes [m] and counts, prime seeds,
        servo settings and step counts of both decks.
    """
    spec, mat, load = scene.specimen, scene.material, scene.loading
    radii, counts = insertion_classes(spec)
    critical, dt, rate = shear_timing(scene)
    pack_dt = load.packing_timestep_fraction * critical
    inertial = rate * spec.d50 * math.sqrt(mat.density / load.normal_stress)
    box = scene.specimen_size()
    # servo speed: the platen's proportional answer to a stress error. Its stability limit scales
    # with sigma / sqrt(M rho), M = E^(2/3) sigma^(1/3) the Hertzian packing modulus: 2.5 times it
    # was measured stable on the tiny scene, 5.6 oscillates. The steady stress offset while the
    # specimen dilates, about (dilation rate) / servo, is taken up by an integral term (in.shear).
    packing_modulus = mat.youngs_modulus ** (2 / 3) * load.normal_stress ** (1 / 3)
    servo = 2.5 * load.normal_stress / math.sqrt(packing_modulus * mat.density)
    # the platen answers a stress error within H sigma / (M servo); the integral term resets over
    # SERVO_RESET of those
    reset_time = SERVO_RESET * box[2] * load.normal_stress / (packing_modulus * servo)
    wave_steps = box[2] / math.sqrt(packing_modulus / mat.density) / dt
    # at most 100 wave crossings of consolidation; it ends when the platen stress has settled
    consolidate = max(4, int(math.ceil(100 * wave_steps / SEGMENT_STEPS)))
    steps = shear_steps(load, rate, dt)
    labels = tuple(f"{s:g}" for s in load.snapshot_strains)
    return DemPlan(timestep=dt, critical_timestep=critical, shear_rate=rate, inertial_number=inertial, box=box,
                   radii=tuple(radii), counts=tuple(counts), seeds=tuple(_primes(spec.seed, 3 * len(radii))),
                   servo_speed=servo, servo_reset_time=reset_time, pack=_pack_servo(scene, box, pack_dt), consolidate_segments=consolidate,
                   shear_steps=tuple(steps), snapshot_labels=labels, pack_timestep=pack_dt)


def insertion_classes(spec) -> tuple[tuple[float, ...], tuple[int, ...]]:
    """The radius classes [m] and grain counts in the order in.pack inserts them.

    Classes that round to no grain are left out (LIGGGHTS refuses an insertion of none). Up to a
    largest-to-smallest radius ratio of :data:`LARGEST_FIRST_RATIO` the smallest class goes first,
    as in the shipped scenes' recorded runs; beyond it the largest does, since a large grain
    inserted last finds no room among the small ones (tiny's 1,500 grains: smallest first placed
    every grain at ratios 1.75 and 2.36, missed 11-24 from 3.18 to 34.5 (cu 2 to 4); largest first
    placed every grain from 1.75 to 34.5).

    Parameters
    ----------
    spec : Specimen
        ``grains`` and the grading (:meth:`~multiscale.scene.Specimen.grading`).

    Returns
    -------
    radii : tuple of float
        Class radii [m], in insertion order.
    counts : tuple of int
        Grains per class (summing to ``grains``).

    Examples
    --------
    >>> from multiscale.scene import Specimen
    >>> insertion_classes(Specimen(grains=100, d50=0.01, cu=1.0, radius_classes=1))
    ((0.005,), (100,))
    """
    radii, fractions = spec.grading()
    counts = [int(round(f * spec.grains)) for f in fractions]
    # the exact total: the rounding's remainder to the largest class (the recorded runs'), or to the
    # most numerous one where the largest cannot give it up
    remainder = spec.grains - sum(counts)
    counts[-1 if counts[-1] + remainder >= 0 else counts.index(max(counts))] += remainder
    classes = [(r, c) for r, c in zip(radii, counts) if c > 0]
    if classes[-1][0] > LARGEST_FIRST_RATIO * classes[0][0]:
        classes.reverse()
    return tuple(r for r, _ in classes), tuple(c for _, c in classes)


def _format(value) -> list[str]:
    if isinstance(value, (list, tuple)):
        return [_format(v)[0] for v in value]
    if isinstance(value, float):
        return [repr(value)]
    return [str(value)]


#: Environment variable choosing how the decks run: ``library`` (default: LIGGGHTS in this process,
#: on the job's MPI ranks) or ``subprocess`` (a ``liggghts`` child, under a nested ``mpirun`` for more
#: than one rank). The subprocess is kept because a LIGGGHTS ``ERROR`` there is a ``DemError`` the
#: caller can catch, while in the library it ends the process (see :mod:`multiscale.dem._library`).
ENGINE_VARIABLE = "MULTISCALE_DEM_ENGINE"
ENGINES = ("library", "subprocess")


def default_engine() -> str:
    """The engine ``run_deck`` uses when none is given: ``$MULTISCALE_DEM_ENGINE`` or ``library``.

    Returns
    -------
    str
        ``"library"`` or ``"subprocess"`` (an empty variable means ``"library"``).

    Raises
    ------
    DemError
        The variable holds another value.
    """
    value = os.environ.get(ENGINE_VARIABLE, "library").strip() or "library"
    if value not in ENGINES:
        raise DemError(f"{ENGINE_VARIABLE} = {value!r}: allowed {', '.join(ENGINES)}. Hint: unset it to run "
                       "LIGGGHTS in this process")
    return value


world = _mpi.world
on_root = _mpi.on_root


def check_dem_ranks(size: int, wanted: int, engine: str | None = None) -> None:
    """Refuse ``run.dem_ranks = wanted`` above a job of ``size`` ranks where LIGGGHTS runs in this
    process (the subprocess engine starts its own ``mpirun -n wanted``): before anything runs.

    Parameters
    ----------
    size : int
        The job's ranks.
    wanted : int
        ``run.dem_ranks``.
    engine : {"library", "subprocess"}, optional
        Default :func:`default_engine`.

    Raises
    ------
    InputDataError
        As :func:`multiscale.dem._mpi.check_ranks`.
    """
    if int(wanted) > size and (engine or default_engine()) != "subprocess":
        _mpi.check_ranks(size, wanted)


def dem_ranks(comm, wanted: int, engine: str | None = None) -> int:
    """The LIGGGHTS rank count for ``run.dem_ranks = wanted``: in this process the job must hold
    them (:func:`multiscale.dem._mpi.effective_ranks` refuses fewer), as asked for the subprocess
    engine's nested ``mpirun``.

    Parameters
    ----------
    comm : mpi4py.MPI.Comm
        The job's communicator.
    wanted : int
        ``run.dem_ranks``.
    engine : {"library", "subprocess"}, optional
        Default :func:`default_engine`.

    Returns
    -------
    int
        The ranks LIGGGHTS will run on.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> job = SimpleNamespace(size=2, rank=0)
    >>> dem_ranks(job, 4, engine="subprocess"), dem_ranks(job, 2, engine="library")
    (4, 2)
    """
    if (engine or default_engine()) == "subprocess":
        return int(wanted)
    return _mpi.effective_ranks(comm, wanted)


def deck_args(deck: str, variables: dict) -> list[str]:
    """``-var name value...`` arguments of a deck, exactly as the ``liggghts`` command line takes them.

    Parameters
    ----------
    deck : str
        File name of the deck in ``dem_inputs/`` (not used in the arguments).
    variables : dict
        Values by variable name; a list or tuple gives an index variable's values; floats are
        written with ``repr`` (no digits lost).

    Returns
    -------
    list of str
        ``["-var", name, value, ...]`` for every variable, in order.

    Examples
    --------
    >>> deck_args("in.pack", {"dt": 1e-6, "radii": (1e-3, 2e-3), "n": 3})
    ['-var', 'dt', '1e-06', '-var', 'radii', '0.001', '0.002', '-var', 'n', '3']
    """
    args = []
    for name, value in variables.items():
        args += ["-var", name, *_format(value)]
    return args


def hand_script(deck: str, variables: dict, work: Path, ranks: int = 1) -> str:
    """Text of a shell script that runs ``dem_inputs/<deck>`` by hand with the ``-var`` values a run gave it.

    The script writes the deck's outputs (and its log) into the folder it is started from, never into
    the run it was written for; files of that run that the deck reads (paths under ``work``'s parent,
    the DEM stage's folder: in.shear's packing) are named relative to the script's own place, so that
    the run's folder may be moved or renamed; other paths stay absolute.

    Parameters
    ----------
    deck : str
        File name in ``dem_inputs/``.
    variables : dict
        The ``-var`` values :func:`run_deck` was given (absolute paths).
    work : Path
        The folder the deck ran in (its ``out``), where the script is kept.
    ranks : int
        LIGGGHTS ranks of the run: ``mpirun -np ranks`` for more than one.

    Returns
    -------
    str
        The script (POSIX sh).
    """
    work = Path(work).resolve()
    lines = [(f"mpirun -np {int(ranks)} " if ranks > 1 else "") + f"liggghts -in {shlex.quote(str(DECKS / deck))} "
             f"-log {deck}.log"]
    for name, value in variables.items():  # one -var a line
        if isinstance(value, Path) and Path(value).resolve() == work:
            words = ["."]
        elif isinstance(value, Path) and work.parent in Path(value).resolve().parents:
            words = ['"$here"/' + shlex.quote(os.path.relpath(Path(value).resolve(), work))]
        else:
            words = [shlex.quote(w) for w in _format(str(value) if isinstance(value, Path) else value)]
        lines.append(f"    -var {name} " + " ".join(words))
    return ("#!/bin/sh\n"
            f"# The LIGGGHTS command multiscale ran here ({deck}, {int(ranks)} rank{'s' if ranks > 1 else ''}), to run or\n"
            f"# edit by hand: started from an empty folder (sh PATH/{deck}.sh), it writes the deck's outputs and\n"
            "# log there; this run's files are only read. The deck's header explains each value; for an\n"
            "# edited copy of the decks, change the -in and deck_dir paths.\n"
            'here=$(CDPATH= cd -- "$(dirname -- "$0")" && pwd)\n' + " \\\n".join(lines) + "\n")


def _write_hand_script(deck: str, variables: dict, work: Path, ranks: int) -> None:
    work.mkdir(parents=True, exist_ok=True)
    write_text_atomic(work / f"{deck}.sh", hand_script(deck, variables, work, ranks))


def run_deck(deck: str, variables: dict, work: Path, ranks: int = 1, done_marker: str = "",
             executable: str = "liggghts", comm=None, engine: str | None = None) -> float:
    """Run ``dem_inputs/<deck>`` with ``-var`` values in ``work``; return the wall time [s].

    Every rank of ``comm`` calls it. With the ``library`` engine LIGGGHTS runs in this process on
    the first ``ranks`` ranks of ``comm`` (refused above its size) while the others sleep; with the
    ``subprocess`` engine rank 0 starts ``[mpirun -n ranks] liggghts``. Both write
    ``work/<deck>.log``, ``work/<deck>.screen`` and ``work/<deck>.sh``, the command to run it by hand
    (:func:`hand_script`); rank 0 logs the progress as it runs.

    Parameters
    ----------
    deck : str
        File name in ``dem_inputs/``.
    variables : dict
        ``-var`` values (lists for index variables); paths must be absolute.
    work : Path
        Folder of the log and screen files (created).
    ranks : int
        LIGGGHTS ranks.
    done_marker : str
        Text the log must hold at the end (the deck's last ``print``).
    executable : str
        The binary of the subprocess engine.
    comm : mpi4py communicator, optional
        Default ``MPI.COMM_WORLD``.
    engine : {"library", "subprocess"}, optional
        Default :func:`default_engine`.

    Returns
    -------
    float
        Wall time of the LIGGGHTS run [s] (on every rank).

    Raises
    ------
    DemError
        LIGGGHTS is missing, a deck variable is undefined, LIGGGHTS exits non-zero (subprocess), or
        its log lacks ``done_marker``. A LIGGGHTS ``ERROR`` in the library ends the process (logged).
    """
    comm = comm if comm is not None else _mpi.world()
    engine = engine or default_engine()
    if engine not in ENGINES:
        raise DemError(f"engine = {engine!r}: allowed {', '.join(ENGINES)}")
    work = Path(work).resolve()  # LIGGGHTS resolves relative paths against the cwd
    if engine != "subprocess":
        ranks = _mpi.check_ranks(comm.size, max(1, int(ranks)))  # fewer ranks would be another run
    _mpi.on_root(comm, lambda: _write_hand_script(deck, variables, work, ranks))
    if engine == "subprocess":
        return _mpi.on_root(comm, lambda: _run_subprocess(deck, variables, work, ranks, done_marker, executable))
    _mpi.on_root(comm, lambda: _library.precheck_deck(DECKS / deck, variables))
    sub = _mpi.dem_communicator(comm, ranks)
    seconds, failure = 0.0, None
    if sub is not None:
        try:
            seconds = _run_library(deck, variables, work, sub)
        except Exception as exc:  # noqa: BLE001 - raised on every rank below
            failure = exc
        finally:
            sub.Free()
    _mpi.quiet_barrier(comm)
    failures = [f for f in comm.allgather(None if failure is None else f"{type(failure).__name__}: {failure}") if f]
    if failures:
        raise failure or DemError(f"LIGGGHTS {deck} failed on another rank: {failures[0]}")
    return _mpi.on_root(comm, lambda: _check_log(deck, work, done_marker, 0, "") or seconds)


def _run_library(deck: str, variables: dict, work: Path, comm) -> float:
    """The ``library`` engine on the ranks of ``comm``: the deck in this process; wall time [s]."""
    with _progress.watch(deck, work, variables, active=comm.rank == 0):
        start = time.perf_counter()
        if comm.rank == 0:
            log.info("LIGGGHTS: %s in this process (%d rank%s)", deck, comm.size, "s" if comm.size > 1 else "")
        with _library.Liggghts(comm, work / f"{deck}.log", work / f"{deck}.screen", deck_args(deck, variables)) as lmp:
            lmp.file(DECKS / deck)
        return time.perf_counter() - start


def _check_log(deck: str, work: Path, done_marker: str, returncode: int, output: str) -> None:
    """Raise :class:`DemError` with the log's last lines unless LIGGGHTS ended well."""
    logfile = work / f"{deck}.log"
    text = logfile.read_text(errors="replace") if logfile.is_file() else ""
    if returncode == 0 and (not done_marker or done_marker in text):
        return
    output = text + "\n" + output
    errors = [line for line in output.splitlines() if line.startswith("ERROR")]
    lines = [line for line in (text or output).strip().splitlines() if line.strip()][-12:]
    tail = "\n".join(errors[:1] + [line for line in lines if line not in errors[:1]])
    what = f"exited with status {returncode}" if returncode else "stopped before its end"
    raise DemError(f"LIGGGHTS {deck} {what} (log {logfile}). Last lines:\n{tail}")


def _run_subprocess(deck: str, variables: dict, work: Path, ranks: int, done_marker: str,
                    executable: str) -> float:
    """The ``subprocess`` engine (rank 0 only): ``[mpirun -n ranks] liggghts -in deck -var ...``."""
    binary = shutil.which(executable)
    if binary is None:
        raise DemError(f"LIGGGHTS ('{executable}') is not on PATH. Hint: sudo apt-get install liggghts, or "
                       "run scripts/install.sh")
    work.mkdir(parents=True, exist_ok=True)
    _library.precheck_deck(DECKS / deck, variables)
    logfile = work / f"{deck}.log"
    # screen output stays on stdout: LIGGGHTS aborts without flushing a screen file
    command = [binary, "-in", str(DECKS / deck), "-echo", "none", "-log", str(logfile), *deck_args(deck, variables)]
    if shutil.which("stdbuf"):  # unbuffered, so the error line survives LIGGGHTS's MPI_Abort
        command = ["stdbuf", "-o0", "-e0", *command]
    if ranks > 1:
        mpirun = shutil.which("mpirun")
        if mpirun is None:
            raise DemError("run.dem_ranks > 1 needs mpirun (OpenMPI). Hint: apt-get install openmpi-bin")
        command = [mpirun, "-n", str(ranks), *command]
    env = mpi_free_env({"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
                        "OMPI_MCA_btl_base_warn_component_unused": "0"})
    log.info("LIGGGHTS: %s as a subprocess (%d rank%s)", deck, ranks, "s" if ranks > 1 else "")
    log.debug("command: %s", " ".join(command))
    start = time.perf_counter()
    with open(work / f"{deck}.screen", "w", errors="replace") as screen:
        # its own process group, and SIGTERM to it when this process dies (Linux), so that neither
        # a kill of this process nor of its mpirun leaves LIGGGHTS ranks behind; started before the
        # progress thread (preexec_fn is unsafe while other threads run)
        child = subprocess.Popen(command, cwd=work, env=env, stdout=screen, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=_die_with_parent)
        try:
            with _progress.watch(deck, work, variables):
                returncode = child.wait()
        finally:
            if child.poll() is None:
                os.killpg(child.pid, signal.SIGTERM)
                child.wait()
    seconds = time.perf_counter() - start
    _check_log(deck, work, done_marker, returncode, (work / f"{deck}.screen").read_text(errors="replace"))
    return seconds


_PRCTL = getattr(ctypes.CDLL(None), "prctl", None)  # resolved here: the child must not load libraries


def _die_with_parent() -> None:
    """In the child before exec: ask Linux for SIGTERM when the parent dies (``PR_SET_PDEATHSIG``)."""
    if _PRCTL is not None:
        _PRCTL(1, signal.SIGTERM)  # 1 = PR_SET_PDEATHSIG
